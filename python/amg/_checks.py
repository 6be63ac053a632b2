"""Argument checks for the Python half: dtypes, shapes and NaN, each error naming its
argument. Arrays already contiguous float64 pass through without a copy."""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np


def as_float_array(
    value,
    name: str,
    *,
    ndim: Optional[int] = None,
    like: Optional[np.ndarray] = None,
    allow_nan: bool = False,
) -> np.ndarray:
    """``value`` as a contiguous float64 array (a scalar becomes one value), or
    ValueError naming ``name``: not numbers, the wrong shape, NaN or infinite."""
    arr = np.asarray(value)
    if arr.dtype == np.bool_ or not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise ValueError(f"{name} must be numbers (float64), got dtype {arr.dtype}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if ndim == 1 and arr.ndim == 0:
        arr = arr.reshape(1)
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must be a {ndim}-D array, got shape {arr.shape}")
    if like is not None and arr.shape != like.shape:
        raise ValueError(f"{name} has shape {arr.shape}, x has {like.shape}: they must match")
    bad = ~np.isfinite(arr) if not allow_nan else np.isinf(arr)
    if bad.any():
        i = tuple(int(k) for k in np.argwhere(bad)[0])
        at = i[0] if len(i) == 1 else i
        raise ValueError(f"{name}[{at}] is {arr[i]}: every value must be finite")
    return arr


def as_point(value, name: str) -> Tuple[float, float]:
    """``value`` as a finite (x, y) pair, or ValueError naming ``name``."""
    arr = as_float_array(value, name, ndim=1)
    if arr.shape != (2,):
        raise ValueError(f"{name} must be (x, y), got {arr.shape[0]} values")
    return float(arr[0]), float(arr[1])


def as_labels(value, n: int):
    """Labels as strings (a list of str) or values (float64 array), ``n`` of them; the
    engine reads the strings (crowd, free, unknown) and judges the values."""
    arr = np.asarray(value)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1 or arr.shape[0] != n:
        raise ValueError(f"label has shape {arr.shape}, x has ({n},): they must match")
    if arr.dtype.kind in "UO" or arr.dtype.kind == "S":
        out = []
        for i, v in enumerate(arr.tolist()):
            if isinstance(v, bytes):
                v = v.decode("utf-8", "replace")
            if not isinstance(v, str):
                raise ValueError(f"label[{i}] is {v!r}: a label is \"crowd\", \"free\" or \"unknown\", or 1/0")
            out.append(v)
        return out
    if arr.dtype == np.bool_:
        return np.ascontiguousarray(arr, dtype=np.float64)
    # Values: which ones a label may take is the engine's to say (1 and 0 for a layer's
    # answers, any number for amg.gp's targets).
    return as_float_array(arr, "label", ndim=1)
