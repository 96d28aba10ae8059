"""Input checks shared by the public entry points (private)."""

from __future__ import annotations

import math

import numpy as np

from .errors import ConfigurationError, DimensionError, NonFiniteInputError


def positive(name: str, value: float) -> float:
    """Return ``value`` as a float if it is finite and > 0, else raise naming ``name``."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be a positive number, got {value!r}") from None
    if not math.isfinite(x) or x <= 0.0:
        raise ConfigurationError(f"{name} must be a finite number > 0, got {value!r}")
    return x


def nonnegative(name: str, value: float) -> float:
    """Return ``value`` as a float if it is finite and >= 0, else raise naming ``name``."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be a number >= 0, got {value!r}") from None
    if not math.isfinite(x) or x < 0.0:
        raise ConfigurationError(f"{name} must be a finite number >= 0, got {value!r}")
    return x


def finite(name: str, value: float) -> float:
    """Return ``value`` as a float if it is finite, else raise naming ``name``."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be a finite number, got {value!r}") from None
    if not math.isfinite(x):
        raise NonFiniteInputError(f"{name} must be finite, got {value!r}")
    return x


def positive_vector(name: str, value, size: int | None = None) -> np.ndarray:
    """Return ``value`` as a float array whose entries are all finite and > 0.

    A scalar is broadcast to ``size`` entries when ``size`` is given.
    """
    arr = np.array(value, dtype=float, ndmin=1)
    if arr.ndim != 1:
        raise DimensionError(f"{name} must be a scalar or a 1-D array, got shape {arr.shape}")
    if size is not None:
        if arr.size == 1:
            arr = np.full(size, arr[0])
        elif arr.size != size:
            raise DimensionError(f"{name} must have {size} entries, got {arr.size}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise ConfigurationError(f"{name} must have finite entries > 0, got {arr.tolist()}")
    return arr


#: The measurement arrays a step takes (q, v, the wrench; the README's input policy): numpy
#: arrays of the right shape whose values float64 holds exactly are taken, converted to native
#: float64 where they are not already (another byte order, float32, float16, integers); complex,
#: boolean, string, object arrays, ``None`` and anything not a numpy array are refused.
MEASUREMENT_KINDS = "fiu"


def measurement(name: str, x, n: int) -> np.ndarray:
    """``x`` as a native float64 array of shape ``(n,)`` (:data:`MEASUREMENT_KINDS`), or
    :class:`~coopctrl.errors.DimensionError` naming ``name`` and what is allowed."""
    if isinstance(x, np.ndarray) and x.shape == (n,) and x.dtype.kind in MEASUREMENT_KINDS:
        if x.dtype.kind in "iu" and x.size and int(np.max(np.abs(x))) > 2**53:
            raise DimensionError(f"{name}: integers beyond 2^53 have no exact float64")
        return x if x.dtype == np.float64 and x.dtype.isnative else x.astype(np.float64)
    got = type(x).__name__
    if isinstance(x, np.ndarray):
        got += f" of shape {x.shape} and dtype {x.dtype}"
    raise DimensionError(
        f"{name} must be a numpy array of shape ({n},) of real numbers (float64 as it is; other"
        f" float or integer dtypes and byte orders are converted), got {got}"
    )
