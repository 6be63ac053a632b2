"""amg.gp against scikit-learn's GaussianProcessRegressor: static and space-time kernels,
at points and on a grid, to 1e-9; and the arrays it takes and gives."""

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel

import amg
from conftest import answers

S, L, N = 0.25, 3.0, 0.05
#: amg and scikit-learn fit the same dense GP in f64: only rounding separates them.
TOL = 1e-9


def sklearn_fit(X, y, length_scale, prior_mean=0.0):
    k = ConstantKernel(S, "fixed") * RBF(length_scale, "fixed")
    return GaussianProcessRegressor(k, alpha=N, optimizer=None).fit(X, y - prior_mean)


@pytest.mark.parametrize("tolerance", [None, amg.DEFAULTS["tolerance"]])
def test_predict_at_points_matches_sklearn(tolerance):
    x, y, lab = answers(1, 300, (60.0, 60.0))
    pts = np.random.default_rng(2).uniform(-5, 65, (5000, 2))
    for prior in (0.0, 0.3):
        mean, var = amg.gp.predict(x, y, lab, pts, length_scale=L, signal_var=S, noise_var=N,
                                   prior_mean=prior, tolerance=tolerance)
        gpr = sklearn_fit(np.c_[x, y], lab, L, prior)
        m_ref, s_ref = gpr.predict(pts, return_std=True)
        dm = np.abs(mean - (m_ref + prior)).max()
        ds = np.abs(np.sqrt(var) - s_ref).max()
        print(f"tolerance {tolerance} prior {prior}: max |dmu| {dm:.2e}, max |dsigma| {ds:.2e}")
        assert dm <= TOL and ds <= TOL


def test_predict_grid_matches_sklearn_at_the_cell_centres():
    x, y, lab = answers(3, 200, (40.0, 30.0))
    h, w, res, origin = 70, 90, 0.5, (-1.0, -2.0)
    mean, var = amg.gp.predict_grid(x, y, lab, shape=(h, w), resolution=res, origin=origin,
                                    length_scale=L, signal_var=S, noise_var=N)
    assert mean.shape == (h, w) and var.shape == (h, w)
    r, c = np.mgrid[0:h, 0:w]
    cx = origin[0] + (c + 0.5) * res
    cy = origin[1] + (h - r - 0.5) * res  # row 0 at the top
    m_ref, s_ref = sklearn_fit(np.c_[x, y], lab, L).predict(np.c_[cx.ravel(), cy.ravel()], return_std=True)
    dm = np.abs(mean.ravel() - m_ref).max()
    ds = np.abs(np.sqrt(var).ravel() - s_ref).max()
    print(f"grid {h}x{w}: max |dmu| {dm:.2e}, max |dsigma| {ds:.2e}")
    assert dm <= TOL and ds <= TOL


def test_space_time_gaussian_matches_an_rbf_on_x_y_t():
    x, y, lab = answers(4, 250, (50.0, 50.0))
    t = np.random.default_rng(5).uniform(0, 1200, 250)
    ts, at = 480.0, 1300.0
    pts = np.random.default_rng(6).uniform(0, 50, (3000, 2))
    mean, var = amg.gp.predict(x, y, lab, pts, length_scale=L, signal_var=S, noise_var=N,
                               time_kernel="gaussian", t=t, time_scale=ts, at=at, tolerance=None)
    k = ConstantKernel(S, "fixed") * RBF([L, L, ts], "fixed")
    gpr = GaussianProcessRegressor(k, alpha=N, optimizer=None).fit(np.c_[x, y, t], lab)
    m_ref, s_ref = gpr.predict(np.c_[pts, np.full(len(pts), at)], return_std=True)
    dm = np.abs(mean - m_ref).max()
    ds = np.abs(np.sqrt(var) - s_ref).max()
    print(f"space-time: max |dmu| {dm:.2e}, max |dsigma| {ds:.2e}")
    assert dm <= TOL and ds <= TOL
    # The default prediction time is the newest answer's.
    m_new, _ = amg.gp.predict(x, y, lab, pts, length_scale=L, signal_var=S, noise_var=N,
                              time_kernel="gaussian", t=t, time_scale=ts, tolerance=None)
    m_ref, _ = gpr.predict(np.c_[pts, np.full(len(pts), t.max())], return_std=True)
    assert np.abs(m_new - m_ref).max() <= TOL


def test_string_labels_are_crowd_one_and_free_zero():
    x, y, lab = answers(7, 50, (20.0, 20.0), crowd=((10.0, 10.0, 5.0),))
    words = np.where(lab == 1.0, "crowd", "free")
    pts = np.array([[10.0, 10.0], [1.0, 1.0]])
    a = amg.gp.predict(x, y, lab, pts, length_scale=L, signal_var=S, noise_var=N)
    b = amg.gp.predict(x, y, list(words), pts, length_scale=L, signal_var=S, noise_var=N)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_results_own_the_engines_buffers():
    x, y, lab = answers(8, 40, (20.0, 20.0))
    mean, var = amg.gp.predict_grid(x, y, lab, shape=(16, 24), resolution=1.0,
                                    length_scale=L, signal_var=S, noise_var=N)
    # Moved out of the engine: NumPy does not own the data (a Rust container does), and
    # nothing else shares it.
    for a in (mean, var):
        assert a.dtype == np.float64 and a.flags["C_CONTIGUOUS"] and a.flags["WRITEABLE"]
        assert not a.flags["OWNDATA"] and a.base is not None
    assert not np.shares_memory(mean, var)


@pytest.mark.parametrize(
    "change, words",
    [
        (dict(x=np.array(["a", "b", "c"])), "x must be numbers"),
        (dict(y=np.array([1.0, 2.0])), "y has shape (2,)"),
        (dict(x=np.array([1.0, np.nan, 2.0])), "x[1] is nan"),
        (dict(labels=np.array([1.0, 0.5, 0.0])), None),
        (dict(labels=["crowd", "maybe", "free"]), "labels[1]"),
        (dict(points=np.zeros((4, 3))), "points must be an (m, 2)"),
        (dict(points=np.array([[0.0, np.inf]])), "points[(0, 1)] is inf"),
        (dict(length_scale=-1.0), "length"),
        (dict(time_kernel="gaussian"), "t is needed"),
        (dict(time_kernel="weekly", t=np.zeros(3)), "time_kernel"),
    ],
)
def test_bad_arguments_raise_value_error_naming_them(change, words):
    args = dict(x=np.array([1.0, 2.0, 3.0]), y=np.array([1.0, 2.0, 3.0]),
                labels=np.array([1.0, 0.0, 1.0]), points=np.zeros((2, 2)),
                length_scale=L, signal_var=S, noise_var=N)
    args.update(change)
    if words is None:
        # Numbers other than 0/1 are targets as scikit-learn takes them, not an error.
        amg.gp.predict(args.pop("x"), args.pop("y"), args.pop("labels"), args.pop("points"), **args)
        return
    with pytest.raises(ValueError) as e:
        amg.gp.predict(args.pop("x"), args.pop("y"), args.pop("labels"), args.pop("points"), **args)
    assert words in str(e.value), str(e.value)
