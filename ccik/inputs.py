"""Checking numeric arguments: real arrays of a given shape, or a ValueError naming the argument.

Bool, complex, string, dict and other non-numeric input is refused rather than converted: numpy
would turn `["0.3"]` into 0.3, `True` into 1.0 and drop the imaginary part of complex input
without a word.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

_KIND_NAMES = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes", "M": "datetimes",
               "m": "timedeltas", "V": "structured values", "O": "objects"}


def real_array(value, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """`value` as a float64 array, or ValueError naming `name`.

    Accepts ints, floats and numpy integer or floating arrays. `shape` entries of -1 match any
    size; None skips the shape check. A float64 ndarray is returned as is (no copy).
    """
    if type(value) is np.ndarray and value.dtype.char == "d":
        arr = value
    else:
        arr = _convert(value, name)
    if shape is not None and (arr.ndim != len(shape) or any(s not in (-1, a) for s, a in zip(shape, arr.shape))):
        want = ", ".join("N" if s == -1 else str(s) for s in shape)
        raise ValueError(f"{name} must have shape ({want}{',' if len(shape) == 1 else ''}), got {arr.shape}")
    return arr


def _convert(value, name: str) -> np.ndarray:
    if isinstance(value, (str, bytes, dict, set, frozenset)) or value is None:
        raise ValueError(f"{name} must be an array of real numbers, got {type(value).__name__} {_short(value)}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nesting, unconvertible objects
        raise ValueError(f"{name} must be an array of real numbers ({' '.join(str(exc).split())})") from None
    kind = arr.dtype.kind
    if kind == "O":
        flat = arr.ravel()
        for v in flat:
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
                raise ValueError(f"{name} must be an array of real numbers, got {type(v).__name__} {_short(v)}")
        try:
            return np.array([float(v) for v in flat], dtype=float).reshape(arr.shape)
        except OverflowError:  # a Python int beyond the float range
            raise ValueError(f"{name} has a value too large for a float (beyond 1.8e308)") from None
    if kind not in "iuf":
        raise ValueError(f"{name} must be an array of real numbers, got {_KIND_NAMES.get(kind, arr.dtype)}")
    if isinstance(value, (list, tuple)) and _has_bool(value):
        raise ValueError(f"{name} must be an array of real numbers, got a boolean among them")
    return arr.astype(float, copy=False)


def _has_bool(seq) -> bool:
    for v in seq:
        if isinstance(v, (bool, np.bool_)):
            return True
        if isinstance(v, (list, tuple)) and _has_bool(v):
            return True
        if isinstance(v, np.ndarray) and v.dtype.kind == "b":
            return True
    return False


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def positive_number(name: str, value, *, integer: bool = False, allow_zero: bool = False, unit: str = ""):
    """`value` as a float (an int with integer=True) that is finite and positive (or zero with
    allow_zero), or ValueError naming `name` (and its unit, e.g. "m/rad"). Booleans are refused."""
    u = f" [{unit}]" if unit else ""
    kind = "whole number" if integer else "number"
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a {kind}{u}, got {value!r}")
    try:
        v = int(value) if integer else float(value)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name} must be a {kind}{u}, got {value!r}") from None
    if integer and v != value:
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if not (math.isfinite(v) and (v >= 0 if allow_zero else v > 0)):
        raise ValueError(f"{name} must be {'non-negative' if allow_zero else 'positive'} and finite{u}, got {value!r}")
    return v
