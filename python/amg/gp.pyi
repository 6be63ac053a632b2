"""Type stubs for amg.gp."""

from typing import Any, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

_Floats = Union[float, Sequence[float], npt.NDArray[np.floating[Any]]]
_Labels = Union[Sequence[Union[str, int, float]], npt.NDArray[Any]]

def predict(
    x: _Floats,
    y: _Floats,
    labels: _Labels,
    points: npt.ArrayLike,
    *,
    length_scale: float,
    signal_var: float,
    noise_var: float,
    prior_mean: float = ...,
    time_kernel: str = ...,
    t: Optional[_Floats] = ...,
    time_scale: Optional[float] = ...,
    at: Optional[float] = ...,
    tolerance: Optional[float] = ...,
) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...

def predict_grid(
    x: _Floats,
    y: _Floats,
    labels: _Labels,
    *,
    shape: Tuple[int, int],
    resolution: float,
    origin: Sequence[float] = ...,
    length_scale: float,
    signal_var: float,
    noise_var: float,
    prior_mean: float = ...,
    time_kernel: str = ...,
    t: Optional[_Floats] = ...,
    time_scale: Optional[float] = ...,
    at: Optional[float] = ...,
    tolerance: Optional[float] = ...,
) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
