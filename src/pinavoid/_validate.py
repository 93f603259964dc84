"""Input validation shared by the constructors (never ``assert`` on user input)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import InvalidInput


def finite_vector(name: str, value: Any, size: int | tuple[int, ...] | None = None) -> np.ndarray:
    """Return ``value`` as a new finite float vector, checking its size.

    Args:
        name: argument name used in the error message.
        value: anything :func:`numpy.asarray` accepts.
        size: the required length, a tuple of accepted lengths, or ``None`` for any.

    Raises:
        InvalidInput: not a 1-D array of numbers of an accepted size, or not finite.
    """
    try:
        arr = np.array(value, dtype=float).reshape(-1) if np.ndim(value) <= 1 else None
    except (TypeError, ValueError) as exc:
        raise InvalidInput(name, f"expected a vector of numbers, got {value!r}") from exc
    if arr is None:
        raise InvalidInput(name, f"expected a 1-D vector, got shape {np.shape(value)}")
    if size is not None:
        sizes = (size,) if isinstance(size, int) else size
        if arr.size not in sizes:
            want = " or ".join(str(s) for s in sizes)
            raise InvalidInput(name, f"expected {want} entries, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInput(name, f"must be finite, got {arr.tolist()}")
    return arr


def point3(name: str, value: Any) -> np.ndarray:
    """Return a finite 3-D point; 2-D input is padded with z = 0 (planar scenes)."""
    arr = finite_vector(name, value, (2, 3))
    if arr.size == 2:
        arr = np.array([arr[0], arr[1], 0.0])
    return arr


def finite_float(name: str, value: Any) -> float:
    """Return ``value`` as a finite float."""
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(name, f"expected a number, got {value!r}") from exc
    except OverflowError as exc:  # an int beyond the float range
        raise InvalidInput(name, "must be finite, got an integer beyond the float range") from exc
    if isinstance(value, bool):
        raise InvalidInput(name, f"expected a number, got {value!r}")
    if not math.isfinite(out):
        raise InvalidInput(name, f"must be finite, got {out}")
    return out


def positive(name: str, value: Any, allow_zero: bool = False) -> float:
    """Return ``value`` as a finite float > 0 (or >= 0 with ``allow_zero``)."""
    out = finite_float(name, value)
    if out < 0 or (out == 0 and not allow_zero):
        raise InvalidInput(name, f"must be {'>= 0' if allow_zero else '> 0'}, got {out}")
    return out
