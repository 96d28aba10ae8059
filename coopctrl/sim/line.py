"""The 1-D plant of Fig. 5: point-mass robots and an object rigidly joined on a line.

Plant (true parameters)::

    m_i xdd = U_i + F_i          (each robot; F_i is the force the object exerts on robot i)
    m_o xdd = -sum_i F_i         (the object)

The grasps are rigid, so every body shares ``x_o`` up to a constant offset and the interaction
forces are whatever the constraint needs. This is the paper's continuous-time model: the force
readings are instantaneous, ``F_meas_i = s_i F_i + bias_i``. Each controller's output is affine
in its reading, ``U_i = alpha_i F_meas_i + beta_i`` (:meth:`coopctrl.control.ImpedanceLaw.
wrench_feedthrough`), so the linear loop of acceleration, forces and controls is solved exactly
at every evaluation::

    g_i = 1 + alpha_i s_i,   xdd = sum_i (beta_i + alpha_i bias_i)/g_i / (m_o + sum_i m_i/g_i)
    F_i = (m_i xdd - beta_i - alpha_i bias_i)/g_i

and the closed loop, with the followers' estimator states, is integrated by classical RK4 at the
sample period ``dt``. Controllers see only their own reading and the object's motion, which every
robot measures through its own joints (the grasp is rigid).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from .._validation import finite, positive
from ..control import ImpedanceLaw
from ..errors import ConfigurationError, SensorFaultError
from ..estimation import TrajectoryEstimator, check_follower_estimator
from ..trajectory import Trajectory

__all__ = [
    "LineController",
    "LineLeader",
    "LineFollower",
    "LinePlant",
    "LineResult",
]


class LineController(ABC):
    """Continuous-time impedance controller (13)-(17) of one robot on the line.

    The controller is built from offline constants only: its law (gains and ``c_i``), the masses
    it believes, and its internal-force setpoint. Its output is affine in its own force reading,
    ``U = alpha F_meas + beta``; it may carry a state (a follower's estimate) whose rate it returns.

    Args:
        law: the impedance law with this robot's ``c_i``.
        m_robot: the robot mass the controller believes [kg] (``Lambda_i`` in 1-D).
        m_object: the object mass the controller believes [kg] (``M_o`` in 1-D).
        f_int: internal-force setpoint ``F_int,i`` [N] (the paper: 0).
    """

    def __init__(self, law: ImpedanceLaw, m_robot: float, m_object: float, f_int: float = 0.0):
        if not isinstance(law, ImpedanceLaw):
            raise ConfigurationError(f"law must be an ImpedanceLaw, got {type(law).__name__}")
        self.law = law
        self.m_robot = positive("m_robot", m_robot)
        self.m_object = positive("m_object", m_object)
        self.f_int = finite("f_int", f_int)
        self._inv_m_object = 1.0 / self.m_object
        #: ``alpha = dU/dF_meas = m_robot/m_object - 1``, the force-loop gain.
        self.feedthrough = law.wrench_feedthrough(self.m_robot, 1.0, self._inv_m_object)

    #: Number of state entries the controller carries.
    state_size: int = 0

    def initial_state(self, t0: float, x_o0: float, xd_o0: float) -> list[float]:
        """The controller state at ``t0`` from its own first measurement."""
        return []

    def _offset(self, x_o: float, xd_o: float, x_d: float, xd_d: float, xdd_d: float) -> float:
        """``beta = U(F_meas = 0)`` for the reference ``(x_d, xd_d, xdd_d)``."""
        return self.law.task_wrench_offset(
            x_o - x_d, xd_o, xd_d, xdd_d, self.f_int, self._inv_m_object, 0.0, self.m_robot,
            1.0, 0.0, 0.0,
        )  # fmt: skip

    @abstractmethod
    def evaluate(self, t: float, state, x_o: float, xd_o: float):
        """Output and state rate at time ``t``.

        Returns:
            ``(beta, state_rate, x_ref)``: the control with a zero reading [N], the rate of the
            state (a list), and the desired position the controller is using [m].
        """


class LineLeader(LineController):
    """The leader: it knows the desired trajectory ``x_dl(t)``."""

    def __init__(self, law, m_robot, m_object, trajectory: Trajectory, f_int: float = 0.0):
        super().__init__(law, m_robot, m_object, f_int)
        if not isinstance(trajectory, Trajectory):
            raise ConfigurationError(
                f"trajectory must be a Trajectory, got {type(trajectory).__name__}"
            )
        self.trajectory = trajectory

    def evaluate(self, t, state, x_o, xd_o):
        """(13)-(17) on the desired trajectory; no state."""
        x_d, xd_d, xdd_d = self.trajectory.evaluate(t)
        return self._offset(x_o, xd_o, x_d, xd_d, xdd_d), [], x_d


class LineFollower(LineController):
    """A follower: (13)-(17) on its own estimate ``x_df`` of the leader's desired trajectory.

    Its state is ``[x_df]`` plus the estimator's auxiliary state, if any. An estimator that is
    told the leader's trajectory (:class:`~coopctrl.estimation.ExplicitReference`) is refused
    unless ``allow_communication=True``: it is a comparison, not a decentralized follower.
    """

    def __init__(
        self,
        law,
        m_robot,
        m_object,
        estimator: TrajectoryEstimator,
        f_int: float = 0.0,
        allow_communication: bool = False,
    ):
        super().__init__(law, m_robot, m_object, f_int)
        self.estimator = check_follower_estimator(estimator, allow_communication)
        self.state_size = 2 if estimator.has_aux else 1
        self._t0 = 0.0

    def initial_state(self, t0, x_o0, xd_o0):
        """``[x_df(t0)]`` (+ aux); refuses a start outside the estimator's bounds."""
        est = self.estimator
        self._t0 = float(t0)
        x_hat = float(est.initial_estimate(t0, x_o0))
        est.check_initial(t0, x_o0 - x_hat)
        return [x_hat] if not est.has_aux else [x_hat, float(est.initial_aux(xd_o0))]

    def evaluate(self, t, state, x_o, xd_o):
        """(22)-(23) (or the chosen estimator) feeding (13)-(17)."""
        x_hat = state[0]
        aux = state[1] if self.state_size == 2 else None
        xd_hat, xdd_hat, aux_rate = self.estimator.rates(t - self._t0, x_o - x_hat, xd_o, aux)
        beta = self._offset(x_o, xd_o, x_hat, xd_hat, xdd_hat)
        rate = [xd_hat] if aux_rate is None else [xd_hat, aux_rate]
        return beta, rate, x_hat


@dataclass(frozen=True)
class LineResult:
    """Sampled closed-loop signals, one row per sample ``t_k = k dt``.

    Attributes:
        t: times [s], shape (K,).
        x_o: object position [m], (K,).
        xd_o: object velocity [m/s], (K,).
        x_ref: the desired position each controller uses [m], (K, N): ``x_dl`` for the leader,
            the estimate ``x_df`` for a follower.
        U: control forces [N], (K, N).
        F: interaction forces on each robot (true, not the readings) [N], (K, N).
        F_read: the readings the controllers got [N], (K, N) (NaN: lost; the last one held).
        sensor_faults: per robot, the samples whose reading was lost and held, (N,).
    """

    t: np.ndarray
    x_o: np.ndarray
    xd_o: np.ndarray
    x_ref: np.ndarray
    U: np.ndarray
    F: np.ndarray
    sensor_faults: np.ndarray
    F_read: np.ndarray | None = None


class LinePlant:
    """Robots and object on a line with rigid grasps (Fig. 5), with the true parameters.

    Args:
        m_object: true object mass [kg].
        m_robots: true robot masses [kg], leader first.
        force_scales: each robot's force-sensor scale ``s_i`` (1 is exact); default all 1.
        force_biases: each robot's force-sensor bias [N]; default all 0.
        dropout_rate: the fraction of samples in which each robot's reading is lost (NaN), in
            [0, 1); the controller then holds its last finite reading over the sample (counted
            in :attr:`LineResult.sensor_faults`).
        seed: seed of the dropouts.
        hold_time: a robot whose readings are lost for longer than this [s] in a row has lost
            its sensor: the run stops (:class:`~coopctrl.errors.SensorFaultError`), as the 3-D
            controllers' safe mode stops theirs (``SafetyLimits.hold_time``).
    """

    def __init__(
        self,
        m_object: float,
        m_robots,
        force_scales=None,
        force_biases=None,
        dropout_rate: float = 0.0,
        seed: int = 0,
        hold_time: float = 0.05,
    ) -> None:
        self.m_object = positive("m_object", m_object)
        self.m_robots = [positive(f"m_robots[{i}]", m) for i, m in enumerate(m_robots)]
        n = len(self.m_robots)
        if n < 2:
            raise ConfigurationError(f"m_robots must list at least two robots, got {n}")
        scales = [1.0] * n if force_scales is None else list(force_scales)
        biases = [0.0] * n if force_biases is None else list(force_biases)
        if len(scales) != n or len(biases) != n:
            raise ConfigurationError(
                f"force_scales and force_biases must have one entry per robot ({n})"
            )
        self.force_scales = [positive(f"force_scales[{i}]", s) for i, s in enumerate(scales)]
        self.force_biases = [finite(f"force_biases[{i}]", b) for i, b in enumerate(biases)]
        self.dropout_rate = finite("dropout_rate", dropout_rate)
        if not 0.0 <= self.dropout_rate < 1.0:
            raise ConfigurationError(f"dropout_rate must be in [0, 1), got {dropout_rate!r}")
        self.seed = int(seed)
        self.hold_time = positive("hold_time", hold_time)

    def simulate(
        self,
        controllers: list[LineController],
        duration: float,
        dt: float,
        x_o0: float,
        xd_o0: float = 0.0,
    ) -> LineResult:
        """Integrate the closed loop from rest at ``x_o0`` with RK4 at step ``dt``.

        Args:
            controllers: one per robot, in the order of ``m_robots``.
            duration: simulated time [s] > 0.
            dt: sample period and RK4 step [s] > 0.
            x_o0: initial object position [m].
            xd_o0: initial object velocity [m/s].

        Returns:
            The sampled signals at ``t_k = k dt``, ``k = 0 .. round(duration/dt)``.

        Raises:
            ConfigurationError: bad arguments, or a controller whose force loop makes the
                interaction forces undetermined (``1 + alpha_i s_i = 0``).
            EstimatorBoundsError: a follower's start breaks its estimator's bounds.
            SensorFaultError: a robot's readings lost for longer than :attr:`hold_time`.
        """
        duration = positive("duration", duration)
        dt = positive("dt", dt)
        x_o0, xd_o0 = finite("x_o0", x_o0), finite("xd_o0", xd_o0)
        n = len(self.m_robots)
        if len(controllers) != n:
            raise ConfigurationError(f"controllers must have one entry per robot ({n})")
        steps = round(duration / dt)
        if steps < 1:
            raise ConfigurationError(f"duration must be at least one step dt={dt}, got {duration}")

        m_o, masses = self.m_object, self.m_robots
        # Per robot, with a live reading U = alpha (s F + bias) + beta: g = 1 + alpha s. With a
        # held reading F_h (a dropout), U = alpha F_h + beta: g = 1.
        gains, slots, start = [], [], 2
        for i, ctrl in enumerate(controllers):
            g = 1.0 + ctrl.feedthrough * self.force_scales[i]
            if abs(g) < 1e-9:
                raise ConfigurationError(
                    f"controller {i}: force loop 1 + alpha*s = {g:.3g} leaves the forces"
                    " undetermined"
                )
            gains.append(g)
            slots.append((start, start + ctrl.state_size))
            start += ctrl.state_size
        rng = np.random.default_rng(self.seed)
        held = [None] * n  # the last finite reading of each robot
        faults = np.zeros(n, dtype=int)

        def loop_plan(dropped):
            """Per robot (ctrl, slot, constant term, 1/g) and 1/denominator for this sample."""
            plan, denom = [], m_o
            for i, ctrl in enumerate(controllers):
                if dropped[i]:
                    const, inv_g = ctrl.feedthrough * held[i], 1.0
                else:
                    const, inv_g = ctrl.feedthrough * self.force_biases[i], 1.0 / gains[i]
                plan.append((ctrl, *slots[i], const, inv_g))
                denom += masses[i] * inv_g
            return plan, 1.0 / denom

        def closed_loop(t, y, plan, inv_denom):
            """State rate of the closed loop at (t, y), with each robot's offset and reference."""
            x_o, xd_o = y[0], y[1]
            rate = [xd_o, 0.0]
            offsets, refs = [], []
            acc = 0.0
            for ctrl, a, b, const, inv_g in plan:
                beta, ctrl_rate, x_ref = ctrl.evaluate(t, y[a:b], x_o, xd_o)
                offset = beta + const
                acc += offset * inv_g
                offsets.append(offset)
                refs.append(x_ref)
                rate += ctrl_rate
            rate[1] = acc * inv_denom
            return rate, refs, offsets

        y = [x_o0, xd_o0]
        for ctrl in controllers:
            y.extend(ctrl.initial_state(0.0, x_o0, xd_o0))
        rows = []
        half = 0.5 * dt
        sixth = dt / 6.0
        none_dropped = [False] * n
        plan, inv_denom = loop_plan(none_dropped)
        lost = [0] * n  # readings lost in a row, per robot
        lost_limit = self.hold_time / dt
        for k in range(steps + 1):
            t = k * dt
            if self.dropout_rate:
                dropped = [k > 0 and held[i] is not None and rng.random() < self.dropout_rate
                           for i in range(n)]  # fmt: skip
                faults += dropped
                lost = [m + 1 if d else 0 for m, d in zip(lost, dropped)]
                if max(lost) > lost_limit:
                    i = lost.index(max(lost))
                    raise SensorFaultError(
                        f"robot {i}'s force readings were lost for {lost[i] * dt:.3g} s in a row"
                        f" at t = {t:.3f} s (more than hold_time = {self.hold_time:g} s): its"
                        " sensor is lost, the run stops"
                    )
                plan, inv_denom = loop_plan(dropped)
            else:
                dropped = none_dropped
            k1, refs, offsets = closed_loop(t, y, plan, inv_denom)
            acc = k1[1]
            forces, controls, reads = [], [], []
            for i, (ctrl, *_, inv_g) in enumerate(plan):
                force = (masses[i] * acc - offsets[i]) * inv_g
                if dropped[i]:
                    controls.append(offsets[i])
                    reads.append(np.nan)
                else:
                    reading = self.force_scales[i] * force + self.force_biases[i]
                    held[i] = reading
                    controls.append(ctrl.feedthrough * self.force_scales[i] * force + offsets[i])
                    reads.append(reading)
                forces.append(force)
            rows.append((t, y[0], y[1], *refs, *controls, *forces, *reads))
            if k == steps:
                break
            k2 = closed_loop(t + half, [a + half * b for a, b in zip(y, k1)], plan, inv_denom)[0]
            k3 = closed_loop(t + half, [a + half * b for a, b in zip(y, k2)], plan, inv_denom)[0]
            k4 = closed_loop(t + dt, [a + dt * b for a, b in zip(y, k3)], plan, inv_denom)[0]
            y = [
                a + sixth * (b1 + 2.0 * (b2 + b3) + b4)
                for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4)
            ]
        data = np.array(rows)
        return LineResult(
            t=data[:, 0],
            x_o=data[:, 1],
            xd_o=data[:, 2],
            x_ref=data[:, 3 : 3 + n],
            U=data[:, 3 + n : 3 + 2 * n],
            F=data[:, 3 + 2 * n : 3 + 3 * n],
            sensor_faults=faults,
            F_read=data[:, 3 + 3 * n : 3 + 4 * n],
        )
