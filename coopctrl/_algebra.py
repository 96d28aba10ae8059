"""Elementary operations that serve a plain float and a numpy array alike (private).

The control laws of coopctrl are written once for any task-space dimension. In 1-D every quantity
is a Python float, which is about thirty times cheaper per operation than a one-element numpy
array; in 3-D the same code runs on numpy arrays. These helpers pick the float or the numpy
routine by the type of their argument so the laws need not care.
"""

from __future__ import annotations

import math

import numpy as np


def apply(linear_map, x):
    """``A @ x`` for a matrix ``A``; ``A * x`` when ``A`` is a scalar (the 1-D case)."""
    if type(linear_map) is float or linear_map.ndim < 2:
        return linear_map * x
    return linear_map @ x


def atanh(x):
    """Inverse hyperbolic tangent of a float or, elementwise, of an array."""
    return math.atanh(x) if type(x) is float else np.arctanh(x)


def exp(x):
    """Exponential of a float or, elementwise, of an array."""
    return math.exp(x) if type(x) is float else np.exp(x)


def sin(x):
    """Sine of a float or, elementwise, of an array."""
    return math.sin(x) if type(x) is float else np.sin(x)


def cos(x):
    """Cosine of a float or, elementwise, of an array."""
    return math.cos(x) if type(x) is float else np.cos(x)


def clip(x, bound: float):
    """Clip a float or an array to ``[-bound, bound]``."""
    if type(x) is float:
        return bound if x > bound else (-bound if x < -bound else x)
    return np.minimum(np.maximum(x, -bound), bound)  # np.clip costs ~5 us on small arrays


def max_abs(x) -> float:
    """Largest absolute entry of a float or an array."""
    return abs(x) if type(x) is float else float(np.max(np.abs(x)))


def as_param(value):
    """A parameter as the laws store it: a float when scalar, else a float array (a copy)."""
    arr = np.asarray(value, dtype=float)
    return float(arr) if arr.ndim == 0 else arr.copy()
