"""The grasp inverse kinematics every plant starts from and the design step plans with."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .errors import ConfigurationError, DimensionError
from .robot import MobileManipulator

__all__ = ["solve_grasp_ik"]


def solve_grasp_ik(
    robot: MobileManipulator,
    target: pin.SE3,
    q_guess: np.ndarray,
    posture_weight: float = 0.1,
    iterations: int = 500,
    tolerance: float = 1e-9,
    held: tuple[int, ...] = (),
) -> np.ndarray:
    """A configuration whose grasp frame is at ``target``: Gauss-Newton from ``q_guess``,
    pulled towards ``q_guess`` in the null space of the task (a pull that fades over the
    iterations) and kept inside the joint limits. It needs only the robot model, so every
    plant starts from the same configurations.

    Args:
        held: velocity indices whose joints stay at ``q_guess`` (one-coordinate joints: a
            holonomic base standing where it was put, ``(0, 1, 2)``).

    Raises:
        ConfigurationError: no configuration within ``tolerance`` (target out of reach).
    """
    model, data, fid = robot.model, robot.model.createData(), robot.grasp_frame
    q_guess = np.array(q_guess, dtype=float)
    if q_guess.shape != (model.nq,):
        raise DimensionError(f"q_guess must have shape ({model.nq},), got {q_guess.shape}")
    moving = np.ones(model.nv)
    for index in held:
        if (
            isinstance(index, bool)
            or not isinstance(index, (int, np.integer))
            or not (0 <= index < model.nv)
        ):
            raise ConfigurationError(f"held: velocity indices in [0, {model.nv}), got {held!r}")
        moving[index] = 0.0
    q = q_guess.copy()
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    err = np.inf
    for iteration in range(iterations):
        pin.framesForwardKinematics(model, data, q)
        current = data.oMf[fid]
        e = np.concatenate(
            [
                target.translation - current.translation,
                pin.log3(target.rotation @ current.rotation.T),
            ]
        )
        err = float(np.linalg.norm(e))
        if err < tolerance:
            return q
        pin.computeJointJacobians(model, data, q)
        J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED) * moving
        damping = 1e-9 if err < 1e-3 else 1e-4  # damped far from the target, exact near it
        J_pinv = J.T @ np.linalg.inv(J @ J.T + damping * np.eye(6))
        weight = posture_weight * 0.95**iteration  # fades so it never stalls the task
        toward_guess = weight * moving * pin.difference(model, q, q_guess)
        dq = J_pinv @ e + toward_guess - J_pinv @ (J @ toward_guess)  # posture in the null space
        norm = float(np.linalg.norm(dq))
        if norm > 0.3:  # keep Gauss-Newton steps small far from the solution
            dq *= 0.3 / norm
        q = np.clip(pin.integrate(model, q, dq), lo, hi)
    raise ConfigurationError(
        f"grasp IK did not converge for {robot.name} (target out of reach?): residual {err:.3g}"
    )
