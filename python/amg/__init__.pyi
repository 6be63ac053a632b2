"""Type stubs for amg (the Python package of the Abstraction Map Generator)."""

import os
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

from . import gp as gp

DEFAULTS: Dict[str, Any]

class AmgError(Exception): ...

class PlanError(AmgError):
    endpoint: str
    cell: Optional[Tuple[int, int]]

class OutsideError(PlanError):
    point: Tuple[float, float]

class BlockedError(PlanError): ...

class UnreachableError(PlanError):
    start: Tuple[int, int]

class AnswerError(AmgError):
    index: int
    cell: Optional[Tuple[int, int]]

class MapError(AmgError): ...

_Floats = Union[float, Sequence[float], npt.NDArray[np.floating[Any]]]
_Labels = Union[str, int, float, Sequence[Union[str, int, float]], npt.NDArray[Any]]
_Path = Union[str, os.PathLike[str]]

class Map:
    def __init__(self, occupied: npt.NDArray[np.bool_], resolution: float, origin: Sequence[float] = ...) -> None: ...
    @classmethod
    def read(cls, path: _Path) -> "Map": ...
    @property
    def shape(self) -> Tuple[int, int]: ...
    @property
    def resolution(self) -> float: ...
    @property
    def origin(self) -> Tuple[float, float]: ...
    def occupied(self) -> npt.NDArray[np.bool_]: ...

class Route:
    cells: npt.NDArray[np.int64]
    points: npt.NDArray[np.float64]
    cost: float
    units: int
    length: float
    def __len__(self) -> int: ...

class Session:
    def __init__(
        self,
        map: Union[_Path, Map],
        *,
        backend: str = ...,
        weights: Sequence[float] = ...,
        risk: float = ...,
        inflation_radius: float = ...,
        inscribed_radius: float = ...,
        cost_scaling: float = ...,
        length_scale: float = ...,
        signal_var: float = ...,
        noise_var: float = ...,
        prior_mean: float = ...,
        time_kernel: str = ...,
        time_scale: float = ...,
        tolerance: Optional[float] = ...,
    ) -> None: ...
    def observe(self, x: _Floats, y: _Floats, label: _Labels, t: Optional[_Floats] = ..., *, accept_time_jump: bool = ...) -> int: ...
    def plan(self, start: Sequence[float], goal: Sequence[float], t: Optional[float] = ...) -> Route: ...
    def layer(self, i: int = ...) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    def cost_map(self) -> npt.NDArray[np.uint8]: ...
    def status(self) -> Dict[str, Any]: ...
    def save(self, prefix: _Path) -> List[str]: ...
    def __len__(self) -> int: ...
