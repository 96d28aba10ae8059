"""Metrics of a run, computed from its log alone (:class:`~coopctrl.sim.runner.ClosedChainLog`)
and the leader's trajectory, whatever plant produced it.

``_final`` quantities are the largest norm over the last quarter of the run; errors are split
into position [m] and orientation [rad] (rotation vectors, world axes).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ["estimation_errors", "final_norm", "run_metrics"]


def final_norm(values: np.ndarray) -> float:
    """Largest norm of the rows of ``values`` (K, d) over the last quarter of the run."""
    tail = values[3 * len(values) // 4 :]
    return float(np.max(np.linalg.norm(tail, axis=1)))


def estimation_errors(log, trajectory, follower: int) -> np.ndarray:
    """``x_dl (-) x_df`` (K, 6) of one follower: position [m] and rotation vector [rad], world
    axes, from its logged error ``x_o (-) x_df`` and the leader's trajectory ``x_dl``."""
    error = log.errors[:, follower]
    out = np.empty((log.t.size, 6))
    for k, t in enumerate(log.t):
        p_dl, R_dl, _, _ = trajectory.evaluate(t)
        p_df = log.p_o[k] - error[k, :3]
        R_df = pin.exp3(error[k, 3:]).T @ log.R_o[k]
        out[k, :3] = p_dl - p_df
        out[k, 3:] = pin.log3(R_dl @ R_df.T)
    return out


def run_metrics(log, trajectory, leader: int = 0) -> dict:
    """The metrics every scenario reports, from a log.

    Args:
        log: the run's log.
        trajectory: the leader's desired trajectory ``x_dl(t)``.
        leader: the leader's index.

    Returns:
        A JSON-ready dict: per follower (``followers``: index, ``max_abs_xi``, estimation errors
        final), the leader's tracking errors final, the largest grasp error, the peak wrench
        per robot, peak effort and saturation, joint-limit samples, sensor faults, the engine
        (``plant``) and the real-time factor. ``max_abs_xi`` and
        ``estimation_error_final_*`` at the top level are the worst follower's.
    """
    followers = []
    for i in range(log.errors.shape[1]):
        if i == leader:
            continue
        est = estimation_errors(log, trajectory, i)
        xi = np.abs(log.xi[:, i])
        followers.append(
            {
                "index": i,  # max |e/rho|: None for an estimator without performance bounds
                "max_abs_xi": float(np.nanmax(xi)) if np.isfinite(xi).any() else None,
                "estimation_error_final_position": final_norm(est[:, :3]),
                "estimation_error_final_orientation": final_norm(est[:, 3:]),
            }
        )
    lo, hi = log.joint_limits
    robots_q = log.q[:, : lo.size]
    outside = (robots_q < lo - 1e-9) | (robots_q > hi + 1e-9)
    track = log.errors[:, leader]
    duration = float(log.t[-1] - log.t[0]) if log.t.size > 1 else 0.0
    bounded = [f["max_abs_xi"] for f in followers if f["max_abs_xi"] is not None]
    return {
        "plant": log.engine,
        "followers": followers,
        "max_abs_xi": max(bounded) if bounded else None,
        "estimation_error_final_position": max(
            (f["estimation_error_final_position"] for f in followers), default=float("nan")
        ),
        "estimation_error_final_orientation": max(
            (f["estimation_error_final_orientation"] for f in followers), default=float("nan")
        ),
        "tracking_error_final_position": final_norm(track[:, :3]),
        "tracking_error_final_orientation": final_norm(track[:, 3:]),
        "constraint_error_max": float(np.nanmax(log.constraint_error)),
        "peak_wrench": [
            float(np.max(np.linalg.norm(log.wrench_true[:, i, :3], axis=1)))
            for i in range(log.wrench_true.shape[1])
        ],
        "peak_effort_ratio": float(log.peak_effort_ratio),
        "saturated_samples": int(log.saturated),
        "joint_limit_samples": int(np.count_nonzero(outside)),
        "sensor_faults": int(sum(f["dropouts"] + f["spikes"] for f in log.faults)),
        "realtime_factor": duration / log.wall_time_s if log.wall_time_s > 0 else float("nan"),
        "wall_time_s": log.wall_time_s,
    }
