"""The impedance law (13)-(17) with load sharing (16), written once for any task-space dimension.

The law of robot ``i`` in end-effector terms (docs/design.md Sec. 3)::

    xdd_cmd = xdd_d - D (xd_o - xd_d) - K (x_o (-) x_d)                        (17)
    F_d     = F_int - J_oi^-T c (C_o xd_o + G_o + M_o xdd_cmd)                 (15)
    V       = xdd_cmd + M_o^-1 J_oi^T (F - F_d)                                (14)
    U       = -F + Lambda (J_oi V + dJ_oi xd_o) + mu + p                       (13)

Substituting (15) in (14) gives the form evaluated here, with ``f = J_oi^T F`` the wrench the
robot's hand feels referred to the object's centre of mass and ``b_o = C_o xd_o + G_o``::

    V = (1 + c) xdd_cmd + M_o^-1 (J_oi^T (F - F_int) + c b_o)

In 1-D every matrix is a number (``J_oi = 1``, ``Lambda`` = the robot mass, ``b_o = 0`` on a
horizontal line) and the law runs on floats; in 6-D on numpy arrays. The equations are written
once, in the C++ core (:mod:`coopctrl._kernels`), which takes either.

``U`` is affine in the measured wrench ``F``: ``dU/dF = Lambda J_oi M_o^-1 J_oi^T - I``
(:meth:`ImpedanceLaw.wrench_feedthrough`), the gain of the force loop of docs/design.md Sec. 4.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from . import _algebra as alg
from . import _kernels as kern
from ._validation import positive, positive_vector
from .errors import ConfigurationError

if TYPE_CHECKING:
    from .robot import MobileManipulator, TaskSpaceTerms

__all__ = ["ImpedanceLaw", "wrench_to_torque", "posture_torque", "DEFAULT_NULL_DAMPING"]

#: Damping [1/s] of the default null-space torque of :func:`wrench_to_torque`.
DEFAULT_NULL_DAMPING = 10.0


class ImpedanceLaw:
    """The impedance law (13)-(17) of one robot, with its load share ``c_i``.

    Args:
        D: damping gain, diagonal of ``D`` > 0 [1/s]: a scalar (1-D, or the same on every
            axis) or one entry per axis. Equal on all robots (Sec. IV-A).
        K: stiffness gain, diagonal of ``K`` > 0 [1/s^2], as ``D``.
        c: this robot's load-sharing coefficient ``c_i`` in (0, 1), (16).

    Raises:
        ConfigurationError: a gain is not positive definite or ``c`` is outside (0, 1).
    """

    def __init__(self, D, K, c: float) -> None:
        d = positive_vector("D", D)
        k = positive_vector("K", K)
        if d.size != k.size and 1 not in (d.size, k.size):
            raise ConfigurationError(f"D and K must have as many axes, got {d.size} and {k.size}")
        self.D = alg.as_param(d[0] if np.ndim(D) == 0 else d)
        self.K = alg.as_param(k[0] if np.ndim(K) == 0 else k)
        self.c = positive("c", c)
        if self.c >= 1.0:
            raise ConfigurationError(f"c must be in (0, 1), got {c!r}")

    def commanded_acceleration(self, error, xd_o, xd_d, xdd_d):
        """(17): ``xdd_cmd = xdd_d - D (xd_o - xd_d) - K error``.

        Args:
            error: ``x_o (-) x_d`` (position difference; ``log3(R_o R_d^T)`` for orientation).
            xd_o: object velocity ``[v_o; w_o]`` (world axes) [m/s, rad/s].
            xd_d: desired velocity, same units.
            xdd_d: desired acceleration [m/s^2, rad/s^2].
        """
        return kern.commanded_acceleration(error, xd_o, xd_d, xdd_d, self.D, self.K)

    def object_acceleration(self, xdd_cmd, wrench_obj, wrench_int_obj, inv_M_o, bias_o):
        """(14) with (15) substituted: the object acceleration ``V`` this robot demands.

        ``V = (1 + c) xdd_cmd + M_o^-1 (f - f_int + c b_o)``.

        Args:
            xdd_cmd: commanded acceleration (17).
            wrench_obj: ``f = J_oi^T F``, the measured wrench on the end effector referred to
                the object's centre of mass [N, N m].
            wrench_int_obj: ``J_oi^T F_int``, the internal-force setpoint referred likewise.
            inv_M_o: ``M_o^-1`` (matrix; a number in 1-D) [1/kg, 1/(kg m^2)].
            bias_o: ``b_o = C_o xd_o + G_o`` of (11) [N, N m].
        """
        return kern.object_acceleration(
            xdd_cmd, wrench_obj, wrench_int_obj, inv_M_o, bias_o, self.c
        )

    @staticmethod
    def task_wrench(V, wrench, Lambda, J_oi, drift_ee, bias_ee):
        """(13) in end-effector terms: ``U = -F + Lambda (J_oi V + dJ_oi xd_o) + mu + p``.

        Args:
            V: object acceleration demand (14).
            wrench: ``F``, the measured wrench the object exerts on the end effector [N, N m].
            Lambda: task-space inertia ``Lambda_i`` of (8) (a number in 1-D).
            J_oi: the object-to-end-effector Jacobian (6) (1 in 1-D).
            drift_ee: ``dJ_oi xd_o`` of (7) [m/s^2, rad/s^2].
            bias_ee: ``mu_i + p_i`` of (8) [N, N m].
        """
        return kern.task_wrench(V, wrench, Lambda, J_oi, drift_ee, bias_ee)

    def task_wrench_offset(
        self, error, xd_o, xd_d, xdd_d, wrench_int_obj, inv_M_o, bias_o, Lambda, J_oi, drift_ee,
        bias_ee,
    ):  # fmt: skip
        """``U0 = U(F = 0)``: (17), (14)-(15) and (13) in one call, with a zero reading.

        ``U`` is affine in the reading, ``U = U0 + dU/dF F`` (:meth:`wrench_feedthrough`).
        Arguments as :meth:`commanded_acceleration`, :meth:`object_acceleration` and
        :meth:`task_wrench`.
        """
        return kern.task_wrench_offset(
            error, xd_o, xd_d, xdd_d, self.D, self.K, self.c, wrench_int_obj, inv_M_o, bias_o,
            Lambda, J_oi, drift_ee, bias_ee,
        )  # fmt: skip

    @staticmethod
    def wrench_feedthrough(Lambda, J_oi, inv_M_o):
        """``dU/dF = Lambda J_oi M_o^-1 J_oi^T - I``: the force-loop gain of docs/design.md Sec. 4.

        A robot whose hand looks much heavier than the object has a large gain; with a wrench
        read one sample late the loop is then unstable, which is why sampled sensing needs a
        filter chosen from this gain.
        """
        return kern.wrench_feedthrough(Lambda, J_oi, inv_M_o)


def wrench_to_torque(terms: TaskSpaceTerms, U: np.ndarray, tau_in: np.ndarray | None = None):
    """(9) in Khatib's form: ``tau = J^T U + N^T tau_in``, ``N = I - Jbar J``.

    The paper prints ``tau = Jbar^T U + (I - J^T Jbar^-T) tau_in``, which is dimensionally
    inconsistent; this is the operational-space mapping the paper cites. ``N^T tau_in`` produces
    no grasp-frame acceleration (``J M^-1 N^T = 0``), so ``tau_in`` shapes self-motion only.
    It is applied as ``tau_in - J^T (Jbar^T tau_in)``, without forming ``N``.

    Args:
        terms: the robot's task-space terms at the current state.
        U: task-space wrench (6,) [N, N m], e.g. from (13).
        tau_in: null-space torque (nv,) [N, N m]. Default ``h - d M v`` with
            ``d = DEFAULT_NULL_DAMPING``: compensates the nonlinear effects the task-space terms
            leave in the null space and damps self-motion, so it stays still. For a posture
            that also holds position use :func:`posture_torque`.

    Returns:
        Joint torques (nv,) [N, N m].
    """
    if tau_in is None:
        tau_in = _default_null_space_torque(terms)
    tau = np.empty(terms.J.shape[1])
    kern.joint_torque(terms.J, terms.JbarT, U, tau_in, tau)
    return tau


def _default_null_space_torque(terms: TaskSpaceTerms, out: np.ndarray | None = None) -> np.ndarray:
    """``h - d M v`` with ``d = DEFAULT_NULL_DAMPING`` (nv,) [N, N m]: the default ``tau_in``,
    into ``out`` when given."""
    tau_in = np.empty(terms.v.shape[0]) if out is None else out
    zero = np.zeros(terms.v.shape[0])
    kern.null_space_torque(terms.h, terms.M, terms.v, zero, zero, 0.0, DEFAULT_NULL_DAMPING, tau_in)
    return tau_in


def posture_torque(robot: MobileManipulator, q_ref: np.ndarray, kp: float, kd: float):
    """A null-space torque that holds a posture: ``tau_in = h + M (kp (q_ref (-) q) - kd v)``.

    Gains act per unit of inertia (they are scaled by ``M``), so one pair serves the heavy base
    and the light wrist joints alike (docs/design.md Sec. 4: a posture on the arm joints alone does
    not hold a mobile manipulator's self-motion; the same gain on every joint does).

    Args:
        robot: the robot, already updated at the current state.
        q_ref: reference configuration (nq,).
        kp: stiffness > 0 [1/s^2].
        kd: damping > 0 [1/s].

    Returns:
        ``tau_in`` (nv,) [N, N m], for :func:`wrench_to_torque`.
    """
    t = robot.terms
    error = pin.difference(robot.model, t.q, q_ref)
    tau_in = np.empty(robot.nv)
    kern.null_space_torque(t.h, t.M, t.v, error, np.zeros(robot.nv), kp, kd, tau_in)
    return tau_in
