"""Elementary operations that serve a plain float and a numpy array alike (private).

Parameters such as performance functions and trajectories are floats in 1-D (a Python float is
about thirty times cheaper per operation than a one-element numpy array) and arrays otherwise.
These helpers pick the float or the numpy routine by the type of their argument. (The control
laws themselves are compiled for either type in :mod:`coopctrl._kernels`.)
"""

from __future__ import annotations

import math

import numpy as np


def exp(x):
    """Exponential of a float or, elementwise, of an array."""
    return math.exp(x) if type(x) is float else np.exp(x)


def sin(x):
    """Sine of a float or, elementwise, of an array."""
    return math.sin(x) if type(x) is float else np.sin(x)


def cos(x):
    """Cosine of a float or, elementwise, of an array."""
    return math.cos(x) if type(x) is float else np.cos(x)


def max_abs(x) -> float:
    """Largest absolute entry of a float or an array."""
    return abs(x) if type(x) is float else float(np.max(np.abs(x)))


def as_param(value):
    """A parameter as the laws store it: a float when scalar, else a float array (a copy)."""
    arr = np.asarray(value, dtype=float)
    return float(arr) if arr.ndim == 0 else arr.copy()
