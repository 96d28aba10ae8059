"""A controller's compiled regular step: when it applies, and the one call that takes it.

A :class:`~coopctrl.controllers.CooperativeController` steps in one compiled call
(``kern.ControlStep``: the robot's terms, the object's state, the reference, the law, the
reading's checks and filter, (9) and the clock, reading and writing the controller's buffers)
whenever its state and configuration are ones that call takes: the period known, a steady
reading, no safe mode, a built-in reference (a minimum-jerk path or a compiled estimate), a
:class:`~coopctrl.null_space.DampedNullSpace` or a started
:class:`~coopctrl.null_space.ObjectFollowingPosture`, and no filter or a started
:class:`~coopctrl.sensing.WrenchLowPass`. Otherwise every step goes through the controller's
Python path (``prepare``, ``torque``, ``commit``), which computes the same arithmetic with the
same kernels in three calls and holds every guard's rare branch.

:class:`CompiledStep` holds the built call and what it was built on, so a controller whose
configuration did not change keeps it from step to step.
"""

from __future__ import annotations

import numpy as np

from . import _kernels as kern
from .control import DEFAULT_NULL_DAMPING
from .null_space import DampedNullSpace, NullSpaceTask, ObjectFollowingPosture
from .safety import WristMonitor
from .sensing import WrenchFilter, WrenchLowPass

__all__ = ["CompiledStep", "step_constants"]


def step_constants(law, object, grasp, f_int_obj_body: np.ndarray, safety) -> tuple:
    """The constants of one controller's compiled step (``kern.CONSTANTS_LAYOUT``): the law's
    gains and share, the object's mass, weight and inertia, the grasp, the internal setpoint and
    the reading checks' thresholds; and the reading's jump bound.

    Args:
        law: the robot's :class:`~coopctrl.control.ImpedanceLaw`.
        object: the object's model.
        grasp: this robot's grasp ``T_oi`` (``pin.SE3``).
        f_int_obj_body: ``J_oi^T F_int`` in object axes (6,) [N, N m].
        safety: the controller's :class:`~coopctrl.safety.SafetyLimits`.

    Returns:
        ``(constants, jump)``: the buffer (``kern.CONSTANTS_SIZE``,) and the jump bound (6,)
        [N, N m] (:attr:`~coopctrl.safety.SafetyLimits.jump_factor`: the object's weight on the
        force axes, its weight at the grasp's lever on the torque axes).
    """
    constants = np.zeros(kern.CONSTANTS_SIZE)
    k = kern.buffer_views(constants, kern.CONSTANTS_LAYOUT)
    weight = object.weight()
    k["D"][:], k["K"][:], k["c"][:] = law.D, law.K, law.c
    k["inv_mass"][:], k["weight"][:] = 1.0 / object.mass, weight
    k["inertia"][:], k["inertia_inv"][:] = object.inertia_body, object.inertia_body_inv
    k["f_int"][:], k["has_f_int"][:] = f_int_obj_body, float(np.any(f_int_obj_body))
    k["R_oi_T"][:], k["l_body"][:] = grasp.rotation.T, grasp.translation
    k["wrench_bound"][:], k["spike_factor"][:] = safety.wrench_bound, safety.spike_factor
    k["stuck_tolerance"][:], k["moving_speed"][:] = safety.stuck_tolerance, safety.moving_speed
    force, lever = float(np.linalg.norm(weight)), float(np.linalg.norm(grasp.translation))
    jump = safety.jump_factor * np.repeat([max(force, 1.0), max(force * lever, 0.1)], 3)
    k["jump"][:] = jump
    return constants, jump


class CompiledStep:
    """The compiled regular step of one controller (module docstring).

    Args:
        core: the robot's compiled model (``MobileManipulator._core``).
        buffers: the controller's step, constants and clock buffers (``kern.STEP_LAYOUT``,
            ``kern.CONSTANTS_LAYOUT``, ``kern.CLOCK_LAYOUT``), read and written in place.
        v_plausible: the largest plausible joint speeds (nv,) [rad/s, m/s].
        tau_in: the null-space torque's array (nv,), written by the step.
        monitor: the controller's wrist monitor (its previous and last good readings).
    """

    def __init__(
        self,
        core,
        buffers: tuple[np.ndarray, np.ndarray, np.ndarray],
        v_plausible: np.ndarray,
        tau_in: np.ndarray,
        monitor: WristMonitor,
    ) -> None:
        self._core, self._buffers = core, buffers
        self._v_plausible, self._tau_in, self._monitor = v_plausible, tau_in, monitor
        #: The call to take, ``None`` when the controller's state or configuration is not one it
        #: takes (then every step goes through the Python path).
        self.current = None
        self._built = self._key = None

    def invalidate(self) -> None:
        """The configuration changed: no compiled step until the next :meth:`refresh`."""
        self.current = None

    def refresh(
        self,
        *,
        ready: bool,
        reference: tuple[np.ndarray, np.ndarray] | None,
        wrench_filter: WrenchFilter | None,
        reading: np.ndarray | None,
        null_space: NullSpaceTask,
    ) -> None:
        """Build (or keep) the call for the controller's state after a committed step.

        Args:
            ready: the period is known and the controller is not in its safe mode.
            reference: ``(path, estimate)`` tables of a built-in reference, or ``None``.
            wrench_filter: sampled sensing: the controller's filter; ``None`` with
                ``reading`` given for instantaneous sensing.
            reading: instantaneous sensing: the step buffer's reading view (the reading is
                used as it is); ``None`` for sampled sensing.
            null_space: the controller's self-motion task.
        """
        self.current = None
        monitor = self._monitor
        if not ready or reference is None or not monitor.steady:
            return
        if reading is None:
            flt = wrench_filter
            if type(flt) is not WrenchLowPass or flt.state is None:
                return
            filter_state, alpha = flt.state, flt.alpha
        else:
            filter_state, alpha = reading, 0.0
        ns = null_space
        if type(ns) is DampedNullSpace:
            posture = (None, None, None, None, None, 0.0, DEFAULT_NULL_DAMPING)
        elif type(ns) is ObjectFollowingPosture and ns._q_ref is not None:
            posture = (ns._joints, ns._base_in_object, ns._q_ref, ns._v_ref, ns._error, ns.kp,
                       ns.kd)  # fmt: skip
        else:
            return
        good = monitor.last_good
        key = (filter_state, alpha, good, ns, *posture)
        if self._key is not None and all(a is b for a, b in zip(key, self._key)):
            self.current = self._built
            return
        step, constants, clock = self._buffers
        path, estimate = reference
        self._built = kern.ControlStep(
            self._core, step, constants, path, estimate, clock, self._v_plausible, self._tau_in,
            monitor.previous, good, monitor.effort_limit, filter_state, alpha, *posture,
        )  # fmt: skip
        self.current, self._key = self._built, key

    def step(self, t, q, v, wrench, tau: np.ndarray) -> bool:
        """Take a regular step into ``tau`` (nv,); ``False`` when it is not one (nothing
        changed: the controller's Python path takes it).

        Raises:
            ValueError: the robot's model or data changed under the built call.
        """
        return self.current is not None and self.current.step(t, q, v, wrench, tau) == 0

    def answer(self, message: bytes, after_step: float) -> bytes | None:
        """A robot process's answer to the plant server's state message of a step after
        ``after_step`` (``ControlStep.answer``, which reads and writes the process protocol's
        layouts), or ``None``: the process then takes the message through the controller's
        ``step`` and its own checks."""
        return None if self.current is None else self.current.answer(message, after_step)
