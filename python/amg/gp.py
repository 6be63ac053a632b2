"""The crowd layer's Gaussian process alone: fit to answers, predict at points or on a
grid. A drop-in for the scikit-learn pattern::

    gpr = GaussianProcessRegressor(ConstantKernel(S, "fixed") * RBF(L, "fixed"),
                                   alpha=N, optimizer=None).fit(X, y)
    mean, std = gpr.predict(P, return_std=True)

is, with the same numbers (to 1e-9 and far faster on a map)::

    mean, var = amg.gp.predict(X[:, 0], X[:, 1], y, P,
                               length_scale=L, signal_var=S, noise_var=N)
    std = np.sqrt(var)

Both functions fit the exact (dense) GP, O(n³) in the answers, and predict with amg's
compact rule: answers that provably change no value by more than ``tolerance`` are
skipped place by place (``tolerance=None``: every answer everywhere). A space-time kernel
(``time_kernel="gaussian"`` or ``"exponential"``, ``time_scale`` ℓt seconds) weighs each
answer by its age at the prediction time ``at`` (the newest answer's by default): the
Gaussian equals scikit-learn's RBF on (x, y, t) with length scales (L, L, ℓt) at t = at.
"""

from __future__ import annotations

from typing import Optional, Sequence, Tuple

import numpy as np

from . import _amg
from ._checks import as_float_array, as_labels, as_point

__all__ = ["predict", "predict_grid"]

_D = dict(_amg.defaults())


def _fit_args(x, y, labels, t, length_scale, signal_var, noise_var, prior_mean, time_kernel,
              time_scale, at, tolerance):
    """The native functions' leading arguments: the answers, checked, and the GP's."""
    xs = as_float_array(x, "x", ndim=1)
    ys = as_float_array(y, "y", ndim=1, like=xs)
    if np.asarray(labels).dtype.kind in "USO":
        targets = as_labels(labels, len(xs))  # words, read by the engine
    else:
        targets = as_float_array(labels, "labels", ndim=1, like=xs)
    ts = None if t is None else as_float_array(t, "t", ndim=1, like=xs)
    if time_kernel != "static" and ts is None:
        raise ValueError(f"t is needed: the {time_kernel} time kernel weighs answers by their times")
    return (
        xs, ys, targets, ts,
        float(length_scale), float(signal_var), float(noise_var), float(prior_mean), str(time_kernel),
        _D["time_scale"] if time_scale is None else float(time_scale),
        None if at is None else float(at),
        None if tolerance is None else float(tolerance),
    )


def predict(
    x,
    y,
    labels,
    points,
    *,
    length_scale: float,
    signal_var: float,
    noise_var: float,
    prior_mean: float = 0.0,
    time_kernel: str = "static",
    t=None,
    time_scale: Optional[float] = None,
    at: Optional[float] = None,
    tolerance: Optional[float] = _D["tolerance"],
) -> Tuple[np.ndarray, np.ndarray]:
    """Posterior (mean, variance) at ``points``, an (m, 2) array of metres, of the GP fitted
    to answers at (``x``, ``y``) with ``labels`` (numbers, or "crowd"/"free" as 1/0).

    The kernel is σf²·exp(−d²/2ℓ²) (``signal_var``, ``length_scale``), the noise
    ``noise_var`` and the prior mean ``prior_mean``; under a time kernel every answer
    needs ``t`` (seconds). Returns two float64 arrays of length m (owning their memory).
    """
    args = _fit_args(x, y, labels, t, length_scale, signal_var, noise_var, prior_mean, time_kernel,
                     time_scale, at, tolerance)
    pts = as_float_array(points, "points")
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must be an (m, 2) array of (x, y), got shape {pts.shape}")
    return _amg.gp_predict(*args, pts)


def predict_grid(
    x,
    y,
    labels,
    *,
    shape: Tuple[int, int],
    resolution: float,
    origin: Sequence[float] = (0.0, 0.0),
    length_scale: float,
    signal_var: float,
    noise_var: float,
    prior_mean: float = 0.0,
    time_kernel: str = "static",
    t=None,
    time_scale: Optional[float] = None,
    at: Optional[float] = None,
    tolerance: Optional[float] = _D["tolerance"],
) -> Tuple[np.ndarray, np.ndarray]:
    """:func:`predict` at every cell centre of a grid of ``shape`` (h, w), ``resolution``
    metres a cell, lower-left corner ``origin``; row 0 at the top, as amg's layers (cell
    (r, c) is at x = ox + (c + ½)·res, y = oy + (h − r − ½)·res). Returns (mean, variance),
    float64 (h, w) each."""
    args = _fit_args(x, y, labels, t, length_scale, signal_var, noise_var, prior_mean, time_kernel,
                     time_scale, at, tolerance)
    if len(shape) != 2 or any(int(v) != v or v <= 0 for v in shape):
        raise ValueError(f"shape must be (h, w), two positive integers, got {shape!r}")
    return _amg.gp_predict_grid(*args, (int(shape[0]), int(shape[1])), float(resolution),
                                as_point(origin, "origin"))
