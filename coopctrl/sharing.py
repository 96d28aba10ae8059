"""Load sharing (16) and the closed-loop weights it gives each robot.

Every robot knows the whole vector ``c`` (an offline constant, Remark 3), so each can compute
its own weight ``w_i`` without communication.
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigurationError

__all__ = ["load_shares", "impedance_weight", "impedance_weights"]

_SUM_TOLERANCE = 1e-9


def load_shares(c) -> np.ndarray:
    """Validate load-sharing coefficients, (16): ``c_i > 0`` and ``sum_i c_i = 1``.

    Args:
        c: one coefficient per robot (the paper: ``c_l``, ``c_f``; N >= 2 here).

    Returns:
        ``c`` as a float array.

    Raises:
        ConfigurationError: fewer than two robots, a non-finite or non-positive entry, or a sum
            that differs from one by more than 1e-9.
    """
    arr = np.asarray(c, dtype=float)
    if arr.ndim != 1 or arr.size < 2:
        raise ConfigurationError(f"c must list one coefficient per robot (>= 2), got {c!r}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise ConfigurationError(f"c must have finite entries > 0, got {arr.tolist()}")
    if abs(arr.sum() - 1.0) > _SUM_TOLERANCE:
        raise ConfigurationError(f"c must sum to 1 (16), got sum {arr.sum():.12g}")
    return arr


def impedance_weight(c: float, n_robots: int) -> float:
    """Weight of robot i in the closed-loop object motion, ``w_i = (1 + c_i)/(N + 1)``.

    With an exact model, (13)-(17) make the object obey ``xdd_o = sum_i w_i xdd_cmd_i``, so
    ``x_o -> sum_i w_i x_di``: the N-robot form of (19)-(20), which for N = 2 is the paper's
    ``((c_l + 1) x_dl + (c_f + 1) x_df)/3``.

    Args:
        c: the robot's load-sharing coefficient ``c_i`` in (0, 1), (16).
        n_robots: the team size ``N`` >= 2.

    Returns:
        ``w_i``, dimensionless.
    """
    try:
        c = float(c)
    except (TypeError, ValueError):
        raise ConfigurationError(f"c must be a number in (0, 1), got {c!r}") from None
    if not 0.0 < c < 1.0:
        raise ConfigurationError(f"c must be in (0, 1), got {c!r}")
    if isinstance(n_robots, bool) or int(n_robots) != n_robots or n_robots < 2:
        raise ConfigurationError(f"n_robots must be an integer >= 2, got {n_robots!r}")
    return (1.0 + c) / (int(n_robots) + 1.0)


def impedance_weights(c) -> np.ndarray:
    """All weights ``w_i = (1 + c_i)/(N + 1)`` of a team; they sum to one."""
    shares = load_shares(c)
    return (1.0 + shares) / (shares.size + 1.0)
