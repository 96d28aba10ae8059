"""An ideal 6-D plant for the algebra: a rigid object held by perfect task-space robots.

Each robot is a free-flying hand (:func:`~coopctrl.robots.free_flying_hand`) rigidly attached
to the object at its grasp, so the whole team is one rigid body. The wrist readings are
instantaneous, as in the paper: at every step the linear loop of object acceleration, grasp
wrenches and torques is solved exactly::

    hand i:  xdd_i = J_i M_i^-1 (tau_i + J_i^T F_i - h_i) + dJv_i,    tau_i = tau0_i + T_i s_i F_i
    grasp:   xdd_i = J_oi xdd_o + dJ_oi xd_o                                          (7)
    object:  M_o xdd_o + C_o xd_o + G_o = -sum_i J_oi^T F_i                           (11)

with ``tau0_i``, ``T_i`` the controller's torque at a zero reading and its feedthrough. The
object then moves by semi-implicit Euler on SE(3). The plant's hands and object are its own
(true) models, independent of those the controllers believe.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .._validation import positive
from ..controllers import CooperativeController
from ..errors import ConfigurationError
from ..object import RigidObject, grasp_drift, grasp_jacobian
from ..robot import MobileManipulator

__all__ = ["IdealPlant", "IdealResult"]


@dataclass(frozen=True)
class IdealResult:
    """Sampled signals of an ideal-plant run, one row per step.

    Attributes:
        t: times (K,) [s].
        p_o: object CoM position (K, 3) [m].
        R_o: object rotation (K, 3, 3).
        xd_o: object twist (K, 6) [m/s, rad/s], world axes.
        wrenches: true grasp wrenches on each hand (K, N, 6) [N, N m], world axes.
        errors: each controller's pose error ``x_o (-) x_di`` (K, N, 6).
    """

    t: np.ndarray
    p_o: np.ndarray
    R_o: np.ndarray
    xd_o: np.ndarray
    wrenches: np.ndarray
    errors: np.ndarray


class IdealPlant:
    """A rigid object held by free-flying hands with rigid grasps and ideal sensing.

    Args:
        object: the true object.
        hands: the true hands (free-flying :class:`~coopctrl.robot.MobileManipulator`), one per
            robot, their ``grasp`` frame at the grasp point.
        grasps: ``T_oi``, each grasp frame in the object's CoM frame (``pin.SE3``).
        force_scales: per robot, the scale of its wrist sensor (1 = exact).
    """

    def __init__(
        self,
        object: RigidObject,
        hands: list[MobileManipulator],
        grasps: list[pin.SE3],
        force_scales=None,
    ) -> None:
        if len(hands) != len(grasps) or len(hands) < 2:
            raise ConfigurationError("hands and grasps must have one entry per robot (>= 2)")
        self.object = object
        self.hands = list(hands)
        self.grasps = [pin.SE3(g) for g in grasps]
        n = len(hands)
        scales = [1.0] * n if force_scales is None else list(force_scales)
        if len(scales) != n:
            raise ConfigurationError(f"force_scales must have {n} entries")
        self.force_scales = [positive(f"force_scales[{i}]", s) for i, s in enumerate(scales)]

    def hand_state(self, i: int, T_o: pin.SE3, xd_o: np.ndarray):
        """``(q_i, v_i)`` of hand ``i`` rigidly attached to the object at ``(T_o, xd_o)``."""
        T_i = T_o * self.grasps[i]
        l = T_i.translation - T_o.translation
        w = xd_o[3:]
        v_i = xd_o[:3] + pin.skew(w) @ l
        R_i = T_i.rotation
        q = np.concatenate([T_i.translation, pin.Quaternion(R_i).coeffs()])
        return q, np.concatenate([R_i.T @ v_i, R_i.T @ w])

    def simulate(
        self,
        controllers: list[CooperativeController],
        duration: float,
        dt: float,
        pose0: pin.SE3,
        twist0=None,
    ) -> IdealResult:
        """Run the closed loop from ``pose0`` (object CoM pose) for ``duration`` at step ``dt``.

        Args:
            controllers: one per robot, in the order of ``hands``.
            duration, dt: [s], > 0.
            pose0: initial object pose. twist0: initial object twist (6,), default zero.
        """
        duration, dt = positive("duration", duration), positive("dt", dt)
        n = len(self.hands)
        if len(controllers) != n:
            raise ConfigurationError(f"controllers must have one entry per robot ({n})")
        if any(c.sensing != "instantaneous" for c in controllers):
            raise ConfigurationError(
                "the ideal plant solves the loop of readings exactly: build the controllers with"
                ' sensing="instantaneous"'
            )
        steps = round(duration / dt)
        obj = self.object
        T_o = pin.SE3(pose0)
        xd_o = np.zeros(6) if twist0 is None else np.asarray(twist0, dtype=float).copy()
        size = 6 * (n + 1)
        rows_t, rows_p, rows_R, rows_xd, rows_F, rows_e = [], [], [], [], [], []
        for k in range(steps + 1):
            t = k * dt
            A = np.zeros((size, size))
            rhs = np.zeros(size)
            R_o = T_o.rotation
            A[:6, :6] = obj.inertia_world(R_o)
            rhs[:6] = -obj.bias(R_o, xd_o[3:])
            tau0 = []
            for i, (ctrl, hand) in enumerate(zip(controllers, self.hands)):
                q, v = self.hand_state(i, T_o, xd_o)
                ctrl.prepare(t, q, v)
                tau_zero, T = ctrl.torque_affine()
                tau0.append(tau_zero)
                terms = hand.update(q, v)  # the plant's true hand
                l = R_o @ self.grasps[i].translation
                J_oi = grasp_jacobian(l)
                JMinv = np.linalg.solve(terms.M, terms.J.T).T
                rows = slice(6 * (i + 1), 6 * (i + 2))
                cols = slice(6 * (i + 1), 6 * (i + 2))
                # J_oi xdd_o - J M^-1 (T s + J^T) F_i = J M^-1 (tau0 - h) + dJv - dJ_oi xd_o
                A[rows, :6] = J_oi
                A[rows, cols] = -JMinv @ (T * self.force_scales[i] + terms.J.T)
                rhs[rows] = JMinv @ (tau0[i] - terms.h) + terms.dJv - grasp_drift(l, xd_o[3:])
                A[:6, cols] = J_oi.T  # the object feels -F_i
            sol = np.linalg.solve(A, rhs)
            xdd_o = sol[:6]
            F = sol[6:].reshape(n, 6)
            for i, ctrl in enumerate(controllers):
                ctrl.torque(self.force_scales[i] * F[i])  # the controller sees its true reading
                ctrl.commit()
            rows_t.append(t)
            rows_p.append(T_o.translation.copy())
            rows_R.append(R_o.copy())
            rows_xd.append(xd_o.copy())
            rows_F.append(F.copy())
            rows_e.append(np.array([c.last_error for c in controllers]))
            if k == steps:
                break
            xd_o = xd_o + dt * xdd_o
            T_o = pin.SE3(pin.exp3(dt * xd_o[3:]) @ R_o, T_o.translation + dt * xd_o[:3])
        return IdealResult(
            np.array(rows_t),
            np.array(rows_p),
            np.array(rows_R),
            np.array(rows_xd),
            np.array(rows_F),
            np.array(rows_e),
        )
