"""The design's oracle: the team's loop as the code runs it, linearised at a still hold.

:func:`closed_loop_jacobian` is the Jacobian of one closed-loop step as the code takes it (the
Pinocchio closed chain, the wrist readings ``delay`` samples old, the designed filters and
estimators, both controllers' compiled steps), by central differences around a still hold, in
coordinates on the grasp constraints: the object's pose and twist, each robot's self-motion
(the null space of its grasp Jacobian) and its rate, each controller's filtered wrench and each
follower's estimate, and the readings in flight. Its eigenvalues are the loop's modes,
``s = ln(lambda)/dt``. :func:`closed_chain_oracle` is the form
:func:`~coopctrl.design.design_team` takes (``oracle=``), which compares them with the
linearised loop's (:class:`~coopctrl.loop.SampledLoop`) and refuses the design when they
disagree.

:func:`closed_chain_modes` identifies the same modes another way, from the closed chain's free
response after an excitation (:mod:`coopctrl.sim.modes`): a check of the nonlinear loop the
tests hold both against.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from .._validation import nonnegative, positive
from ..controllers import FollowerController
from ..design import Design, DesignSpec, HoldPoint, PlantModel, designed_controllers
from ..errors import ConfigurationError, CoopCtrlError
from ..loop import Mode, eigenvalue_modes
from ..sensing import WrenchLowPass
from ..trajectory import MinimumJerkSE3
from .closed_chain import ClosedChainPlant
from .modes import fit_modes, object_motion
from .plant import scene_configuration
from .runner import run_closed_chain

__all__ = [
    "ORACLE_DURATION",
    "StepJacobian",
    "closed_loop_jacobian",
    "closed_chain_modes",
    "closed_chain_oracle",
    "closed_chain_path_torques",
]

#: The closed chain's still hold of :func:`closed_chain_modes` [s].
ORACLE_DURATION = 25.0
#: The still hold before :func:`closed_loop_jacobian` differentiates the step [s].
SETTLE_DURATION = 1.0
#: The box's speed [m/s, rad/s] below which the hold counts as at rest, and the longest
#: hold to wait for it [s] (a plant other than the controllers' model sags to its own rest).
REST_SPEED, MAX_SETTLE = 1e-9, 60.0
#: The central differences' step, per unit of each coordinate (m, rad, m/s, rad/s; N, N m
#: times :data:`_WRENCH_UNIT`). Measured on the youBots (delay 3), the heterogeneous pair and
#: the team of 3: the modes agree with the model's to 2e-5/s from 1e-8 to 1e-5; at 1e-4 the
#: perturbed torques reach the effort limits (refused, see :func:`closed_loop_jacobian`).
FD_STEP = 1e-6
_WRENCH_UNIT = 100.0
#: A mode of the step whose eigenvector lies this much (or more) in the robots' self-motion
#: coordinates is the posture task's in the null space, not the task loop's
#: (:meth:`StepJacobian.split_modes`). Measured: the posture modes 1.000 (two fixed xArm 7,
#: an xArm 7 and a panda on its base); a task-loop mode that drags a holonomic base along
#: 0.755 (the mixed team's slowest, -0.696/s at 2.72 Hz, the model's to 1e-6/s).
SELF_MOTION_SHARE = 0.9


@dataclass(frozen=True)
class StepJacobian:
    """The Jacobian of one closed-loop step at a still hold (:func:`closed_loop_jacobian`).

    Attributes:
        matrix: ``dx_{k+1}/dx_k`` (n, n) in the coordinates of :attr:`layout`.
        layout: ``(name, size)`` of each block of coordinates, in order.
        dt: the step [s].
        residual: how far the hold is from rest: the largest change of a coordinate in one
            unperturbed step (units of the coordinates).
    """

    matrix: np.ndarray
    layout: tuple
    dt: float
    residual: float

    @cached_property
    def _eigen(self) -> tuple[np.ndarray, np.ndarray]:
        """The eigenvalues and eigenvectors, from one decomposition (so that each value's
        vector is its own: :meth:`self_motion_share` indexes the values by the vectors)."""
        return np.linalg.eig(self.matrix)

    @property
    def eigenvalues(self) -> np.ndarray:
        return self._eigen[0]

    @property
    def radius(self) -> float:
        """The spectral radius: the loop as run is stable at the hold below one."""
        return float(np.max(np.abs(self.eigenvalues)))

    @property
    def modes(self) -> list[Mode]:
        """The step's modes, slowest first (:func:`~coopctrl.loop.eigenvalue_modes`)."""
        return eigenvalue_modes(self.eigenvalues, self.dt)

    def self_motion_share(self) -> np.ndarray:
        """Each eigenvalue's share (n,) in [0, 1] of its eigenvector in the robots' self-motion
        coordinates (``robot i self-motion`` and its rate, in :attr:`layout`'s units): near 1
        a posture mode of the null space, near 0 a mode of the task loop."""
        vectors = self._eigen[1]
        mask = np.concatenate([np.full(m, "self-motion" in name) for name, m in self.layout])
        weight = np.abs(vectors) ** 2
        return weight[mask].sum(axis=0) / weight.sum(axis=0)

    def split_modes(self) -> tuple[list[Mode], list[Mode]]:
        """The task loop's modes and the self-motion's (eigenvectors in the robots' null
        spaces, :meth:`self_motion_share` above :data:`SELF_MOTION_SHARE`), each slowest
        first."""
        share = self.self_motion_share()
        task = eigenvalue_modes(self.eigenvalues[share <= SELF_MOTION_SHARE], self.dt)
        posture = eigenvalue_modes(self.eigenvalues[share > SELF_MOTION_SHARE], self.dt)
        return task, posture


class _Hold:
    """The closed chain and the designed team at a still hold, stepped as
    :func:`~coopctrl.sim.runner.run_closed_chain` steps sampled controllers with exact sensors
    (each reads the true wrench ``delay`` steps old); its state is the plant's ``(q, v)``, the
    controllers and the readings in flight."""

    def __init__(self, plant, controllers, delay: int) -> None:
        self.plant, self.controllers, self.delay = plant, controllers, delay
        self.history = [plant.last_wrenches.copy() for _ in range(delay)]  # newest first
        self.k = 0

    def step(self) -> None:
        plant, t = self.plant, self.k * self.plant.dt
        read = self.history[self.delay - 1]
        taus = [c.step(t, *plant.robot_state(i), read[i].copy())
                for i, c in enumerate(self.controllers)]  # fmt: skip
        self.history.insert(0, plant.step(taus))
        self.history.pop()
        self.k += 1

    def copy(self) -> _Hold:
        """A copy to perturb (the plant's state is saved by the caller: a plant does not copy)."""
        other = copy.copy(self)
        other.controllers = copy.deepcopy(self.controllers)
        other.history = [F.copy() for F in self.history]
        return other


class _Chart:
    """Coordinates on the grasp constraints around the hold ``at`` (module docstring).

    A robot's joint displacement is ``dq_i = J_i^+ dg_i + N_i s_i``: ``dg_i`` the grasp
    frame's displacement the object's implies, ``N_i`` an orthonormal basis of the null space of
    its grasp Jacobian ``J_i`` (world-aligned) at the hold, ``s_i`` its self-motion; to first
    order every state of the chart satisfies the grasps, and ``s_i = N_i^T dq_i`` reads it back.
    """

    def __init__(self, at: _Hold) -> None:
        plant = at.plant
        self.v0 = plant.v.copy()
        T_o = plant.object_pose()
        self.p_o, self.R_o = T_o.translation.copy(), T_o.rotation.copy()
        self.q_robots = [plant.robot_state(i)[0] for i in range(plant.n_robots)]
        self.arms = [self.R_o @ g.translation for g in plant.grasps]
        self.pinv, self.null = [], []
        for robot, q in zip(plant.robots, self.q_robots):
            J = pin.computeFrameJacobian(robot.model, robot.data, q, robot.grasp_frame,
                                         pin.LOCAL_WORLD_ALIGNED)  # fmt: skip
            _, sv, Vt = np.linalg.svd(J)
            if sv[-1] < 1e-9 * sv[0]:
                raise ConfigurationError(
                    f"closed_loop_jacobian: robot {robot.name}'s grasp Jacobian is singular at"
                    " the hold"
                )
            self.pinv.append(np.linalg.pinv(J))
            self.null.append(Vt[6:].T)
        for c in at.controllers:
            if type(c.wrench_filter) is not WrenchLowPass or c.wrench_filter.state is None:
                raise ConfigurationError(
                    "closed_loop_jacobian: every controller must run a started low-pass filter"
                )
        self.followers = [i for i, c in enumerate(at.controllers)
                          if isinstance(c, FollowerController)]  # fmt: skip
        self.R_df = {i: at.controllers[i]._reference.R_df.copy() for i in self.followers}
        n = plant.n_robots
        layout = [("object pose", 6), ("object twist", 6)]
        for i, N in enumerate(self.null):
            layout += [(f"robot {i} self-motion", N.shape[1]), (f"robot {i} self-motion rate",
                                                                N.shape[1])]  # fmt: skip
        layout += [(f"robot {i} filtered wrench", 6) for i in range(n)]
        layout += [(f"robot {i} estimate", 12) for i in self.followers]
        layout += [(f"readings {d + 1} steps old", 6 * n) for d in range(at.delay)]
        self.layout = tuple(layout)
        self.origin = self._values(at)  # every coordinate is read from the hold's own values
        self.size = sum(m for _, m in layout)
        units = [np.full(m, _WRENCH_UNIT if "wrench" in name or "readings" in name else 1.0)
                 for name, m in layout]  # fmt: skip
        self.units = np.concatenate(units)

    def place(self, at: _Hold, z: np.ndarray) -> _Hold:
        """A copy of the hold moved to the coordinates ``z``, its plant set there."""
        out = at.copy()
        plant = at.plant
        v = self.v0.copy()
        dp, dtheta, dv_o, dw_o = z[0:3], z[3:6], z[6:9], z[9:12]
        R = pin.exp3(dtheta) @ self.R_o
        twist = self.origin[6:12] + z[6:12]  # the hold's own (at rest: zero) and the change
        v[-6:] = np.concatenate([R.T @ twist[:3], R.T @ twist[3:]])  # the object's, its axes
        q_robots, at_ = [], 12
        for i, robot in enumerate(plant.robots):
            m = self.null[i].shape[1]
            s, ds = z[at_ : at_ + m], z[at_ + m : at_ + 2 * m]
            at_ += 2 * m
            l = self.arms[i]
            dg = np.concatenate([dp + np.cross(dtheta, l), dtheta])
            dV_g = np.concatenate([dv_o + np.cross(dw_o, l), dw_o])
            dq = self.pinv[i] @ dg + self.null[i] @ s
            q_robots.append(pin.integrate(robot.model, self.q_robots[i], dq))
            v[plant.velocity_slice(i)] += self.pinv[i] @ dV_g + self.null[i] @ ds
        for c in out.controllers:
            c.wrench_filter.state[:] += z[at_ : at_ + 6]
            at_ += 6
        for i in self.followers:
            ref = out.controllers[i]._reference  # the follower's estimate
            ref.p_df[:] += z[at_ : at_ + 3]
            ref.R_df[:] = pin.exp3(z[at_ + 3 : at_ + 6]) @ ref.R_df
            ref.xd_df[:] += z[at_ + 6 : at_ + 12]
            at_ += 12
        n = plant.n_robots
        for d in range(at.delay):
            out.history[d] = out.history[d] + z[at_ : at_ + 6 * n].reshape(n, 6)
            at_ += 6 * n
        plant.set_state(scene_configuration(q_robots, pin.SE3(R, self.p_o + dp)), v)
        return out

    def read(self, at: _Hold) -> np.ndarray:
        """The coordinates of the hold ``at`` (its plant's current state): its differences
        from the hold the chart was made at."""
        return self._values(at) - self.origin

    def _values(self, at: _Hold) -> np.ndarray:
        """The box's displacement from the chart's hold and twist, each robot's self-motion
        and its rate, the filtered wrenches, the estimates (their rotation from the chart's)
        and the readings in flight."""
        plant = at.plant
        T_o = plant.object_pose()
        out = [T_o.translation - self.p_o, pin.log3(T_o.rotation @ self.R_o.T),
               plant.object_twist()]  # fmt: skip
        for i, robot in enumerate(plant.robots):
            q, v = plant.robot_state(i)
            dq = pin.difference(robot.model, self.q_robots[i], q)
            out += [self.null[i].T @ dq, self.null[i].T @ v]
        out += [c.wrench_filter.state.copy() for c in at.controllers]
        for i in self.followers:
            ref = at.controllers[i]._reference  # the follower's estimate
            out += [ref.p_df.copy(), pin.log3(ref.R_df @ self.R_df[i].T), ref.xd_df.copy()]
        out += [F.reshape(-1) for F in at.history]
        return np.concatenate(out)


def _designed_team(robots, team, q, pose, design, spec, alphas, path, rho0, plant_model=None):
    """The closed chain at a still hold at ``pose`` (on ``plant_model``'s robots and object if
    given, else copies of ``robots``) and the designed controllers on copies of ``robots``, the
    leader on ``path``, the followers from ``rho0``."""
    plant_robots, plant_object = ((robots, team.object) if plant_model is None else
                                  (plant_model.robots, plant_model.object))  # fmt: skip
    plant = ClosedChainPlant([copy.deepcopy(r) for r in plant_robots], plant_object,
                             team.grasps, dt=spec.dt)  # fmt: skip
    plant.initial_state(pose, q, team.c,
                        team.internal_wrench_object_frame().reshape(len(robots), 6))  # fmt: skip
    believed = [copy.deepcopy(r) for r in robots]
    return plant, designed_controllers(believed, team, path, design, spec, alphas, rho0)


def closed_loop_jacobian(robots, team, q, pose: pin.SE3, design: Design, spec: DesignSpec,
                         delay: int, alphas=None, plant_model: PlantModel | None = None,
                         settle: float = SETTLE_DURATION,
                         step: float = FD_STEP) -> StepJacobian:  # fmt: skip
    """The Jacobian of the designed team's closed-loop step at a still hold at ``pose``
    (module docstring), by central differences.

    The leader's reference holds ``pose``; the followers start at ``rho0`` a millionth above
    ``rho_inf`` (the loop is linearised at ``rho_inf``). After ``settle`` seconds of the hold,
    and longer until the box is still (:data:`REST_SPEED`, at most :data:`MAX_SETTLE`),
    every coordinate is perturbed by ``+-step`` (its unit), one step is taken from each
    perturbed copy (the controllers copied, the plant set there), and the difference of the two
    outcomes is the coordinate's column.

    Args:
        robots: the models (copied for the plant and for each controller).
        team: the offline constants.
        q: each robot's configuration at the hold (its grasp at ``pose``).
        pose: the object's pose at the hold.
        design: the designed estimator. spec: its specification (period, filter margin, the
            controllers' delay).
        delay: the readings' age in samples.
        alphas: each robot's wrench filter (N,), as designed at the start; default each
            designs its own at its first step, at this hold.
        plant_model: the plant's robots and object when they differ from the models the
            controllers believe (a member of a model set, :func:`~coopctrl.design.model_set`);
            the hold then settles where that plant rests.
        settle: the still hold before the differences [s].
        step: the differences' step per unit of each coordinate.

    Raises:
        ConfigurationError: a bad ``step``, ``settle`` or ``delay``; a step so large that a
            perturbed step clipped a joint's torque (the derivative would be the clipping's);
            a singular grasp Jacobian or a controller without a started low-pass filter.
    """
    settle, step = nonnegative("settle", settle), positive("step", step)
    if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or delay < 1:
        raise ConfigurationError(f"delay: the readings' age, an integer >= 1, got {delay!r}")
    rho_inf = np.broadcast_to(np.asarray(design.rho_inf, dtype=float), (6,))
    plant, controllers = _designed_team(robots, team, q, pose, design, spec, alphas,
                                        MinimumJerkSE3([pose, pose], [1.0]),
                                        (1.0 + 1e-6) * rho_inf, plant_model)  # fmt: skip
    hold = _Hold(plant, controllers, delay)
    for _ in range(max(1, round(settle / spec.dt))):
        hold.step()
    # a plant the controllers do not know rests elsewhere: hold on until the box is still
    chunk, waited = max(1, round(0.5 / spec.dt)), settle
    while np.max(np.abs(plant.object_twist())) > REST_SPEED and waited < MAX_SETTLE:
        for _ in range(chunk):
            hold.step()
        waited += chunk * spec.dt
    chart = _Chart(hold)
    nominal = chart.place(hold, np.zeros(chart.size))
    start = chart.read(nominal)
    nominal.step()
    residual = float(np.max(np.abs(chart.read(nominal) - start) / chart.units))
    clipped = plant.saturated
    A = np.empty((chart.size, chart.size))
    for j in range(chart.size):
        h = step * chart.units[j]
        ends = []
        for sign in (1.0, -1.0):
            z = np.zeros(chart.size)
            z[j] = sign * h
            moved = chart.place(hold, z)
            moved.step()
            ends.append(chart.read(moved))
        A[:, j] = (ends[0] - ends[1]) / (2.0 * h)
    if plant.saturated > clipped:  # the plant's effort clipping: not the loop's linear part
        raise ConfigurationError(
            f"closed_loop_jacobian: step = {step:g} drove a joint to its effort limit in a"
            " perturbed step (the follower's estimate takes about (2k/rho_inf)^2 times it as an"
            " acceleration); use a smaller step"
        )
    return StepJacobian(A, chart.layout, spec.dt, residual)


def closed_chain_modes(robots, team, q, pose: pin.SE3, design: Design, spec: DesignSpec,
                       delay: int, alphas=None,
                       duration: float = ORACLE_DURATION) -> list[Mode]:  # fmt: skip
    """The modes of the designed team's closed loop at a still hold at ``pose``, the largest
    first (:func:`~coopctrl.sim.modes.fit_modes` of the object's motion).

    The followers start at ``rho = 1.1 rho_inf`` (the loop is linearised at ``rho_inf``), the
    leader's reference makes a small excursion (``0.3 rho_inf`` on every axis, world axes, in
    0.5 s) and holds; the motion from a second after it is fitted.

    The arguments are :func:`closed_loop_jacobian`'s (the controllers' models are the
    plant's), and ``duration``, the simulated hold [s].
    """
    rho_inf = np.broadcast_to(np.asarray(design.rho_inf, dtype=float), (6,))
    step = 0.3 * rho_inf * np.array([1.0, -1.0, 1.0, 1.0, -1.0, 1.0])
    excursion = pin.SE3(pin.exp3(step[3:]), step[:3]) * pose
    path = MinimumJerkSE3([pose, excursion, pose], [0.25, 0.25], start_time=0.1)
    plant, controllers = _designed_team(robots, team, q, pose, design, spec, alphas, path,
                                        1.1 * rho_inf)  # fmt: skip
    log = run_closed_chain(plant, controllers, duration, delays=[delay] * len(robots),
                           record_every=max(1, round(0.005 / spec.dt)))  # fmt: skip
    t, y = object_motion(log, path.end_time + 1.0)
    return fit_modes(t, y)


def closed_chain_oracle(robots, team, hold: HoldPoint, design: Design,
                        spec: DesignSpec) -> StepJacobian:  # fmt: skip
    """:func:`~coopctrl.design.design_team`'s ``oracle``: the closed-loop step's Jacobian at
    ``hold`` (:func:`closed_loop_jacobian`), on its plant."""
    return closed_loop_jacobian(robots, team, hold.q, hold.pose, design, spec, hold.delay,
                                hold.alphas, hold.plant)  # fmt: skip


def closed_chain_path_torques(robots, team, q_start, trajectory, design: Design,
                              spec: DesignSpec, alphas=None,
                              plant_model: PlantModel | None = None) -> tuple:  # fmt: skip
    """:func:`~coopctrl.design.design_team`'s ``path_run``: the joint torques the designed team
    asks for along the path as the code runs it on the controllers' model, or on
    ``plant_model`` (a plant of a model set) when given (the Pinocchio closed chain from
    ``q_start`` at rest, the designed filters and estimators, the posture task in each robot's
    null space), to a second past the path's end: one run for each age of
    the readings the certificate covers (:attr:`~coopctrl.design.DesignSpec.delays`), and at
    each instant the torque of largest magnitude among them.

    What the inverse dynamics along the grasp IK cannot see is in it: the robots' self-motion
    under the posture task (a youBot's base lags its hand under acceleration and the arm
    reaches: on a 3 s segment the follower's shoulder asked 0.78 of its limit where the IK
    path's needs 0.60), the followers' estimates lagging and the tracking errors of the loop
    as run.

    Args:
        robots: the controllers' models (copied for the plant and the controllers).
        team: the offline constants. q_start: each robot's configuration at the start.
        trajectory: the leader's path. design: the designed estimator. spec: its
            specification. alphas: each robot's wrench filter (N,) as designed, or ``None``.
        plant_model: the plant's robots and object (:func:`~coopctrl.design.model_set`), or
            ``None``: the controllers' models are the plant's.

    Returns:
        ``(t, torques)``: the control instants (K,) [s] and per robot the torques asked for
        (K, nv_i) [N, N m], before any clipping, each entry the largest in magnitude over the
        runs.

    Raises:
        ConfigurationError: the run failed (its grasps broke, or a controller stopped),
            naming why.
    """
    duration = float(trajectory.end_time) + 1.0
    t, largest = None, None
    for age in spec.delays:  # every age the certificate covers: the largest torque of any
        plant, controllers = _designed_team(robots, team, q_start, trajectory.pose(0.0), design,
                                            spec, alphas, trajectory, design.rho0,
                                            plant_model)  # fmt: skip
        try:
            log = run_closed_chain(plant, controllers, duration, delays=[age] * len(robots))
        except CoopCtrlError as exc:
            on = "the controllers' model" if plant_model is None else plant_model.label
            raise ConfigurationError(
                f"effort: the designed team's run along the path on {on} (readings {age}"
                f" samples old) failed ({type(exc).__name__}: {exc})"
            ) from None
        torques = [np.asarray(tau) for tau in log.tau]
        if largest is None:
            t, largest = log.t, torques
        else:
            largest = [np.where(np.abs(a) >= np.abs(b), a, b) for a, b in zip(largest, torques)]
    return t, largest
