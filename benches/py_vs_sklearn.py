#!/usr/bin/env python3
"""amg.gp (the Python package) against scikit-learn's GaussianProcessRegressor, in one run.

The input of benches/vs_sklearn.py's acceptance case: a 1024 x 1024 map of 0.1 m cells
(a 102.4 m square) and 500 crowd/free answers (seeded uniform positions; crowd inside two
discs), S = 0.25, L = 3 m, N = 0.05. Timed, best of --repeat each:

- amg.gp.predict at the 1,048,576 cell centres given as an (m, 2) array of points;
- amg.gp.predict_grid on the same grid (shape, resolution, origin);
- scikit-learn: GaussianProcessRegressor(ConstantKernel(S, "fixed") * RBF(L, "fixed"),
  alpha=N, optimizer=None).fit(X, y), then predict(P, return_std=True) in batches of
  65,536 points (once: about 20 s here).

Both amg calls include their fit (amg fits inside every call); scikit-learn's fit is
timed apart. The maps are compared cell by cell (limit 1e-9 on mean and std).

Run (after `pip install ./python`): python benches/py_vs_sklearn.py [--side 1024] [--obs 500]
"""
import argparse
import time

import numpy as np
import sklearn
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel

import amg

S, L, N = 0.25, 3.0, 0.05
RES = 0.1
BATCH = 65536
LIMIT = 1e-9


def best(f, repeat):
    out, t = None, float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = f()
        t = min(t, time.perf_counter() - t0)
    return out, t


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--side", type=int, default=1024)
    ap.add_argument("--obs", type=int, default=500)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    side = a.side
    rng = np.random.default_rng(2025)
    side_m = side * RES
    pts = rng.uniform(0, side_m, size=(a.obs, 2))
    crowds = np.array([[0.3, 0.6], [0.7, 0.25]]) * side_m
    d = np.min(np.linalg.norm(pts[:, None] - crowds[None], axis=2), axis=1)
    y = (d < 0.08 * side_m).astype(float)
    r, c = np.divmod(np.arange(side * side), side)
    cells = np.column_stack([(c + 0.5) * RES, (side - 1 - r + 0.5) * RES])
    kw = dict(length_scale=L, signal_var=S, noise_var=N)

    (mu_p, var_p), t_points = best(lambda: amg.gp.predict(pts[:, 0], pts[:, 1], y, cells, **kw), a.repeat)
    (mu_g, var_g), t_grid = best(
        lambda: amg.gp.predict_grid(pts[:, 0], pts[:, 1], y, shape=(side, side), resolution=RES, **kw), a.repeat)

    gpr = GaussianProcessRegressor(ConstantKernel(S, "fixed") * RBF(L, "fixed"), alpha=N, optimizer=None)
    t0 = time.perf_counter()
    gpr.fit(pts, y)
    t_fit = time.perf_counter() - t0
    mu = np.empty(side * side)
    sd = np.empty(side * side)
    t0 = time.perf_counter()
    for s in range(0, side * side, BATCH):
        mu[s:s + BATCH], sd[s:s + BATCH] = gpr.predict(cells[s:s + BATCH], return_std=True)
    t_sk = time.perf_counter() - t0

    dp = (np.abs(mu_p - mu).max(), np.abs(np.sqrt(var_p) - sd).max())
    dg = (np.abs(mu_g.ravel() - mu).max(), np.abs(np.sqrt(var_g).ravel() - sd).max())
    print(f"scikit-learn {sklearn.__version__}, numpy {np.__version__}, amg {amg.__name__}; "
          f"{side}² cells of {RES} m, {a.obs} answers; S={S} L={L} N={N}")
    print(f"scikit-learn: fit {t_fit * 1e3:.1f} ms, predict(return_std=True) {t_sk:.3f} s")
    print(f"amg.gp.predict (points, fit included): {t_points:.3f} s -> {t_sk / t_points:.1f}x; "
          f"max |dmu| {dp[0]:.1e}, max |dsigma| {dp[1]:.1e}")
    print(f"amg.gp.predict_grid (fit included): {t_grid:.3f} s -> {t_sk / t_grid:.1f}x; "
          f"max |dmu| {dg[0]:.1e}, max |dsigma| {dg[1]:.1e}")
    if max(dp + dg) > LIMIT:
        raise SystemExit(f"amg differs from scikit-learn by more than {LIMIT}")


if __name__ == "__main__":
    main()
