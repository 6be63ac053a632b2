"""amg, the Abstraction Map Generator, from Python.

A robot's camera answers ``crowd`` or ``free`` every few metres; amg turns those answers
into a continuous crowd map by Gaussian-process regression (mean and variance), fuses it
with the geometric map into a 0-255 cost map, and plans the least-cost route on it. This
package is a thin client of amg's engine (Rust): the same session ``amg live`` and
``amg ros`` keep, NumPy in and out.

- :class:`Session`: the live session (a map, its crowd layer, the fused cost map, the
  planner). ``observe`` answers, ``plan`` routes, read ``layer()`` and ``cost_map()``.
- :mod:`amg.gp`: the crowd layer's Gaussian process alone, ``predict`` at points and
  ``predict_grid`` on a grid: a drop-in for scikit-learn's ``GaussianProcessRegressor``
  with an RBF kernel.
- :class:`Map`: an occupancy grid from a bool array; or give a session a map_server YAML
  or a Moving AI ``.map`` path.
- Errors: :class:`AmgError` and below it :class:`PlanError` (:class:`OutsideError`,
  :class:`BlockedError`, :class:`UnreachableError`, each with ``.cell``),
  :class:`AnswerError` (``.index``), :class:`MapError`. Bad arrays (dtype, shape, NaN)
  raise ``ValueError`` naming the argument.

Grids follow amg's convention: row 0 is the *top* of the map (the image's first row),
x grows with the column and y with the distance from the bottom row; ``origin`` is the
lower-left corner in metres, as in a map_server YAML.

Arrays: inputs are read in place where they already are contiguous float64 (else
converted once); every array returned owns its memory, moved out of the engine without a
copy (``gp.predict``, ``gp.predict_grid``, ``Route.points``). ``Session.layer()`` and
``Session.cost_map()`` are snapshots: the session keeps its own state, which later
answers change, so each call hands over a fresh copy of it.
"""

from __future__ import annotations

import json
import os
from typing import Optional, Sequence, Tuple, Union

import numpy as np

# Mesa's Vulkan device-select layer prints "XDG_RUNTIME_DIR is invalid" where there is no
# display, each time the GPU backend looks for adapters; the amg binary switches it off
# for itself the same way (before the engine opens any device).
os.environ.setdefault("NODEVICE_SELECT", "1")

from . import _amg  # noqa: E402
from ._amg import (
    AmgError,
    AnswerError,
    BlockedError,
    MapError,
    OutsideError,
    PlanError,
    UnreachableError,
)
from . import gp
from ._checks import as_float_array, as_labels, as_point

__all__ = [
    "Session",
    "Map",
    "Route",
    "gp",
    "AmgError",
    "PlanError",
    "OutsideError",
    "BlockedError",
    "UnreachableError",
    "AnswerError",
    "MapError",
    "DEFAULTS",
]

#: The engine's defaults, the same as the ``amg`` CLI's.
DEFAULTS = dict(_amg.defaults())


class Map:
    """An occupancy grid: ``occupied`` a bool array (h, w), True where occupied.

    Row 0 is the top of the map; ``resolution`` is metres a cell and ``origin`` the
    lower-left corner (x, y) in metres. ``Map.read(path)`` reads a map_server YAML
    (+ PGM/PNG) or a Moving AI ``.map`` (1 m cells).
    """

    def __init__(self, occupied, resolution: float, origin: Sequence[float] = (0.0, 0.0)):
        occ = np.asarray(occupied)
        if occ.ndim != 2:
            raise ValueError(f"occupied must be a 2-D array (h, w), got shape {occ.shape}")
        if occ.dtype != np.bool_:
            raise ValueError(f"occupied must be a bool array, got dtype {occ.dtype}")
        self._native = _amg.Map(np.ascontiguousarray(occ), float(resolution), as_point(origin, "origin"))

    @classmethod
    def read(cls, path: Union[str, os.PathLike]) -> "Map":
        """Reads a map_server YAML (+ PGM/PNG) or a Moving AI ``.map``; MapError if it cannot."""
        m = cls.__new__(cls)
        m._native = _amg.Map.read(os.fspath(path))
        return m

    @property
    def shape(self) -> Tuple[int, int]:
        """(rows, columns)."""
        return self._native.shape

    @property
    def resolution(self) -> float:
        """Metres a cell."""
        return self._native.resolution

    @property
    def origin(self) -> Tuple[float, float]:
        """The lower-left corner (x, y), metres."""
        return self._native.origin

    def occupied(self) -> np.ndarray:
        """The occupancy, bool (h, w), row 0 at the top (a copy)."""
        return self._native.occupied()

    def __repr__(self) -> str:
        h, w = self.shape
        return f"amg.Map({w}x{h} cells of {self.resolution} m, origin {self.origin})"


class Route:
    """A route: ``points`` (n, 2) float64 metres (cell centres, start first), ``cells``
    (n, 2) int64 (row, col), ``cost`` (the sum of step costs), ``units`` (that sum as the
    planner's exact integer: equal routes have equal units on either backend) and
    ``length`` (metres)."""

    __slots__ = ("cells", "points", "cost", "units", "length")

    def __init__(
        self, cells: np.ndarray, points: np.ndarray, cost: float, units: int, length: float
    ):
        self.cells = cells
        self.points = points
        self.cost = cost
        self.units = units
        self.length = length

    def __len__(self) -> int:
        return len(self.cells)

    def __repr__(self) -> str:
        return f"amg.Route({len(self.cells)} cells, length {self.length:.2f} m, cost {self.cost:.1f})"


class Session:
    """The live session: a geometric map, one crowd layer, the fused cost map, the planner.

    ``map`` is a map_server YAML path, a Moving AI ``.map`` path, or an :class:`amg.Map`.
    Every keyword defaults to the ``amg`` CLI's default (``amg.DEFAULTS``):

    - ``backend``: ``"auto"`` (a hardware GPU when there is one, else the CPU), ``"gpu"``
      (any adapter, software ones included) or ``"cpu"``.
    - ``weights``: (geometric, crowd) fusion weights, 1:2 by default (the crowd replay's
      choice); ``risk`` κ: the crowd enters as clamp(μ + κσ, 0, 1).
    - ``inflation_radius``, ``inscribed_radius`` (metres), ``cost_scaling`` (1/metres):
      the geometric layer's inflation, as nav2's.
    - ``length_scale`` (m), ``signal_var``, ``noise_var``, ``prior_mean``: the RBF GP;
      ``time_kernel`` ``"static"``, ``"gaussian"`` (default) or ``"exponential"`` on the
      answers' times, with ``time_scale`` (seconds); ``tolerance`` τ of the compact
      prediction (``None``: exact).

    Methods: ``observe`` answers, ``plan`` a route, ``layer`` (mean, variance),
    ``cost_map``, ``status``, ``save``. Each releases Python's GIL while the engine works,
    so threads can share a session (calls on one session run one at a time).

    Example::

        s = amg.Session("site.yaml")
        s.observe([10.0, 10.5], [8.5, 9.0], ["crowd", "crowd"], t=[0.0, 1.0])
        route = s.plan((2.0, 5.0), (18.0, 5.0))
        mean, var = s.layer()
    """

    def __init__(
        self,
        map,
        *,
        backend: str = "auto",
        weights: Sequence[float] = (1.0, DEFAULTS["crowd_weight"]),
        risk: float = DEFAULTS["risk"],
        inflation_radius: float = DEFAULTS["inflation_radius"],
        inscribed_radius: float = DEFAULTS["inscribed_radius"],
        cost_scaling: float = DEFAULTS["cost_scaling"],
        length_scale: float = DEFAULTS["length_scale"],
        signal_var: float = DEFAULTS["signal_var"],
        noise_var: float = DEFAULTS["noise_var"],
        prior_mean: float = DEFAULTS["prior_mean"],
        time_kernel: str = DEFAULTS["time_kernel"],
        time_scale: float = DEFAULTS["time_scale"],
        tolerance: Optional[float] = DEFAULTS["tolerance"],
    ):
        if isinstance(map, Map):
            native_map = map._native
        elif isinstance(map, (str, os.PathLike)):
            native_map = _amg.Map.read(os.fspath(map))
        else:
            raise ValueError(f"map must be a path or an amg.Map, got {type(map).__name__}")
        w = as_float_array(weights, "weights")
        if w.shape != (2,):
            raise ValueError(f"weights must be (geometric, crowd), got {len(w)} values")
        self._native = _amg.NativeSession(
            native_map,
            str(backend),
            float(w[0]),
            float(w[1]),
            float(risk),
            float(inflation_radius),
            float(inscribed_radius),
            float(cost_scaling),
            float(length_scale),
            float(signal_var),
            float(noise_var),
            float(prior_mean),
            str(time_kernel),
            float(time_scale),
            None if tolerance is None else float(tolerance),
        )

    def observe(self, x, y, label, t=None, *, accept_time_jump: bool = False) -> int:
        """Takes answers at (x, y) metres: arrays or scalars of one length.

        ``label``: strings ``"crowd"``/``"free"`` (``"unknown"`` is held, never fitted) or
        1/0. ``t``: the answers' times in seconds (needed under a time kernel; NaN or None
        for none). Returns the number accepted. Raises AnswerError (``.index``) and takes
        none of the batch when one cannot enter: outside the map, no time under a time
        kernel, or a time more than a week from the newest answer's (unless
        ``accept_time_jump``).
        """
        xs = as_float_array(x, "x", ndim=1)
        ys = as_float_array(y, "y", ndim=1, like=xs)
        labels = as_labels(label, len(xs))
        ts = None if t is None else as_float_array(t, "t", ndim=1, like=xs, allow_nan=True)
        return self._native.observe(xs, ys, labels, ts, bool(accept_time_jump))

    def plan(self, start: Sequence[float], goal: Sequence[float], t: Optional[float] = None) -> Route:
        """The least-cost route from ``start`` to ``goal`` (x, y metres) at time ``t``
        (seconds; the newest answer's when None). Raises OutsideError, BlockedError or
        UnreachableError (subclasses of PlanError) with ``.cell`` (row, col)."""
        s, g = as_point(start, "start"), as_point(goal, "goal")
        if t is not None and not np.isfinite(t):
            raise ValueError(f"t must be a finite number of seconds, got {t}")
        cells, points, cost, units, length = self._native.plan(
            s, g, None if t is None else float(t)
        )
        return Route(cells, points, cost, units, length)

    def layer(self, i: int = 0) -> Tuple[np.ndarray, np.ndarray]:
        """Crowd layer ``i``'s (mean, variance), float64 (h, w) each, row 0 at the top:
        a snapshot of the session's layer (a copy; the session keeps its own)."""
        return self._native.layer(int(i))

    def cost_map(self) -> np.ndarray:
        """The fused cost map, uint8 (h, w), 0 free … 252 crowd/inflation, 253 inscribed,
        254 lethal, 255 unknown; row 0 at the top (a snapshot)."""
        return self._native.cost_map()

    def status(self) -> dict:
        """Where the session stands (the dict ``amg live``'s ``status`` answers): answers
        held, the grid, the backend and device, the prediction time, the last update's
        dirty window, fusion and per-layer report."""
        return json.loads(self._native.status_json())

    def save(self, prefix: Union[str, os.PathLike]) -> list:
        """Writes the crowd layer as ``amg map`` does (``PREFIX_crowd_mean.npy``,
        ``_crowd_var.npy``, ``_crowd.yaml``, ``.pgm``, ``.png``) and the cost map as
        ``amg cost`` (``PREFIX_cost.yaml``, ``.pgm``, ``.png``); returns the paths."""
        return [os.fspath(p) for p in self._native.save(os.fspath(prefix))]

    def __len__(self) -> int:
        """Answers the crowd layer holds."""
        return self._native.answers()

    def __repr__(self) -> str:
        st = self.status()
        return (
            f"amg.Session({st['width']}x{st['height']} cells of {st['resolution']} m, "
            f"{st['answers']} answers, backend {st['backend']})"
        )
