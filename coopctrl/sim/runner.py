"""Run decentralized controllers on the closed-chain plant, with sampled or ideal sensing.

Each controller receives only its own robot's ``q, v`` (copies of the plant's state) and its own
wrist reading, and may run at its own rate (a divider of the plant rate; torques are held in
between).

Sensing modes:

* ``"sampled"`` (realistic): at step k a controller reads the true wrench of step k-1 through its
  :class:`~coopctrl.sim.closed_chain.WristSensor`; its controller low-pass filters the reading
  with a filter designed from its own force-loop gain (:mod:`coopctrl.sensing`).
* ``"ideal"`` (the paper's assumption, a test oracle): the reading is instantaneous; the
  algebraic loop ``F = lambda(tau(F))`` is solved exactly at every step. ``tau`` is affine in the
  reading and the constraint wrench affine in ``tau``, so ``6N + 1`` evaluations of the
  constraint dynamics give the loop's matrix and one linear solve its answer. Only the sensors'
  scale and bias apply in this mode.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validation import positive
from ..controllers import CooperativeController, FollowerController
from ..errors import ConfigurationError
from ..sensing import WrenchFilter, WrenchLowPass, loop_gain
from .closed_chain import ClosedChainPlant, WristSensor

__all__ = ["ClosedChainLog", "run_closed_chain", "force_loop_matrix", "SENSING_MODES"]

SENSING_MODES = ("sampled", "ideal")


@dataclass
class ClosedChainLog:
    """Signals of a closed-chain run, one row per plant step.

    Attributes:
        t: times (K,) [s].
        q: whole configuration (K, nq).
        p_o: object CoM position (K, 3) [m]; R_o: rotation (K, 3, 3).
        xd_o: object twist (K, 6), world axes.
        wrench_true: true grasp wrenches ``F_i`` (K, N, 6) [N, N m], world axes, of the step
            before each row (what the sensors read at that row; at row 0 the exact solution).
        wrench_read: the readings the controllers got (K, N, 6) (NaN for a dropout).
        tau: applied joint torques, per robot a (K, nv_i) array [N, N m].
        errors: each controller's pose error ``x_o (-) x_di`` (K, N, 6).
        xi: the followers' normalized estimation errors ``e/rho`` (K, N, 6) (NaN for the
            leader).
        constraint_error: largest grasp position error (K,) [m].
        loop_gains: each robot's estimate of the force-loop gain at the start
            (:func:`~coopctrl.sensing.loop_gain`); filters: the filters used.
        wall_time_s: wall time of the run [s].
    """

    t: np.ndarray
    q: np.ndarray
    p_o: np.ndarray
    R_o: np.ndarray
    xd_o: np.ndarray
    wrench_true: np.ndarray
    wrench_read: np.ndarray
    tau: list
    errors: np.ndarray
    xi: np.ndarray
    constraint_error: np.ndarray
    loop_gains: list = field(default_factory=list)
    filters: list = field(default_factory=list)
    wall_time_s: float = 0.0


def force_loop_matrix(plant: ClosedChainPlant, controllers) -> tuple[np.ndarray, np.ndarray]:
    """The plant's true wrenches as an affine function of the readings, ``F = F0 + K F_read``,
    at the controllers' prepared states (6N + 1 evaluations of the constraint dynamics).

    ``tau`` is affine in the reading (:meth:`~coopctrl.controllers.CooperativeController.
    torque_affine`) and the constraint wrench affine in ``tau``, so finite differences with unit
    steps are exact. ``K`` is also the loop matrix of sampled sensing (:mod:`coopctrl.sensing`).

    Returns:
        ``(F0, K)``: (6N,) and (6N, 6N).
    """
    n = plant.n_robots
    affine = [c.torque_affine() for c in controllers]
    tau0 = plant.full_torque([a[0] for a in affine])
    plant.accelerations(tau0)
    F0 = plant.wrenches().reshape(-1)
    K = np.empty((6 * n, 6 * n))
    for i, (_, T) in enumerate(affine):
        sl = plant.velocity_slice(i)
        for j in range(6):
            tau = tau0.copy()
            tau[sl] += T[:, j]
            plant.accelerations(tau)
            K[:, 6 * i + j] = plant.wrenches().reshape(-1) - F0
    return F0, K


def _solve_loop(plant: ClosedChainPlant, controllers, sensors) -> np.ndarray:
    """True wrenches (N, 6) with instantaneous readings ``s F + b``, the loop solved exactly."""
    n = plant.n_robots
    scale = np.concatenate([s.scale for s in sensors])
    bias = np.concatenate([s.bias for s in sensors])
    F0, K = force_loop_matrix(plant, controllers)
    # F = F0 + K (S F + b)
    F = np.linalg.solve(np.eye(6 * n) - K * scale, F0 + K @ bias)
    return F.reshape(n, 6)


def run_closed_chain(
    plant: ClosedChainPlant,
    controllers: list[CooperativeController],
    duration: float,
    sensors: list[WristSensor] | None = None,
    sensing: str = "sampled",
    filters: list | None = None,
    filter_margin: float = 0.8,
    dividers: list[int] | None = None,
    progress=None,
    record_every: int = 1,
) -> ClosedChainLog:
    """Run the controllers on the plant from its current state for ``duration`` seconds.

    Args:
        plant: the closed chain, in its initial state (e.g. after
            :meth:`~coopctrl.sim.closed_chain.ClosedChainPlant.initial_state`).
        controllers: one per robot, each built on the robot model its robot believes.
        duration: simulated time [s].
        sensors: one wrist sensor per robot; default exact sensors.
        sensing: ``"sampled"`` or ``"ideal"`` (see the module docstring).
        filters: sampled sensing: each controller's :class:`~coopctrl.sensing.WrenchFilter`, or
            a float ``alpha`` for a :class:`~coopctrl.sensing.WrenchLowPass` checked against the
            robot's own loop gain (refused outside the stable window); default a
            :class:`~coopctrl.sensing.WrenchLowPass` designed with ``filter_margin``.
        filter_margin: fraction of the stable bound ``2/(1 + g)`` used when designing.
        dividers: sampled sensing: each controller runs every ``dividers[i]`` plant steps
            (default 1), its torques held in between; ideal sensing runs every controller at
            every step (the loop is solved at the plant rate).
        progress: optional callable ``progress(fraction)``, called about a hundred times.
        record_every: keep one row of the log every this many steps (long runs).

    Returns:
        The log of the run.
    """
    import time

    duration = positive("duration", duration)
    if sensing not in SENSING_MODES:
        raise ConfigurationError(f"sensing must be one of {SENSING_MODES}, got {sensing!r}")
    n = plant.n_robots
    if len(controllers) != n:
        raise ConfigurationError(f"controllers must have one entry per robot ({n})")
    sensors = sensors or [WristSensor(seed=i) for i in range(n)]
    dividers = dividers or [1] * n
    if len(sensors) != n or len(dividers) != n:
        raise ConfigurationError(f"sensors and dividers must have one entry per robot ({n})")
    if any(int(d) != d or d < 1 for d in dividers):
        raise ConfigurationError(f"dividers must be integers >= 1, got {dividers}")
    if isinstance(record_every, bool) or int(record_every) != record_every or record_every < 1:
        raise ConfigurationError(f"record_every must be an integer >= 1, got {record_every!r}")
    dt = plant.dt
    steps = round(duration / dt)
    check_every = max(10, int(record_every))
    start = time.perf_counter()

    # Step 0: every controller prepares on its own state; the loop is solved once exactly so
    # that the first readings (and the filters) start consistent.
    for i, ctrl in enumerate(controllers):
        ctrl.prepare(0.0, *plant.robot_state(i))
    F_prev = _solve_loop(plant, controllers, sensors)
    gains = [loop_gain(c.estimated_loop_matrix()) for c in controllers]
    used = []
    if sensing == "sampled":
        for i, ctrl in enumerate(controllers):
            flt = None if filters is None else filters[i]
            if flt is None:
                flt = WrenchLowPass.design(gains[i], filter_margin)
            elif not isinstance(flt, WrenchFilter):
                flt = WrenchLowPass(flt, gains[i])
            flt.reset(sensors[i].scale * F_prev[i] + sensors[i].bias)
            ctrl.wrench_filter = flt
            used.append(flt)
    else:
        for ctrl in controllers:
            ctrl.wrench_filter = None

    taus = [None] * n
    rec = {k: [] for k in ("t", "q", "p", "R", "xd", "Ft", "Fr", "err", "xi", "cerr")}
    rec_tau = [[] for _ in range(n)]
    report = max(1, steps // 100)
    for k in range(steps + 1):
        t = k * dt
        reads = np.full((n, 6), np.nan)
        if sensing == "ideal":
            for i, ctrl in enumerate(controllers):
                if k > 0:
                    ctrl.prepare(t, *plant.robot_state(i))
            F_now = _solve_loop(plant, controllers, sensors) if k > 0 else F_prev
            for i, ctrl in enumerate(controllers):
                reads[i] = sensors[i].scale * F_now[i] + sensors[i].bias
                taus[i] = ctrl.torque(reads[i])
                ctrl.commit()
        else:
            for i, ctrl in enumerate(controllers):
                if k % dividers[i]:
                    continue
                if k == 0:  # the start: the exact, consistent reading (as the filters start)
                    reads[i] = sensors[i].scale * F_prev[i] + sensors[i].bias
                    taus[i] = ctrl.torque(reads[i])
                    ctrl.commit()
                    continue
                reads[i] = sensors[i].read(F_prev[i])
                taus[i] = ctrl.step(t, *plant.robot_state(i), reads[i])
        if k % record_every == 0 or k == steps:
            rec["t"].append(t)
            rec["q"].append(plant.q.copy())
            T_o = plant.object_pose()
            rec["p"].append(T_o.translation)
            rec["R"].append(T_o.rotation)
            rec["xd"].append(plant.object_twist())
            rec["Fr"].append(reads)
            rec["Ft"].append(F_prev)  # the wrench of the last step (read at this one)
            rec["err"].append(np.array([c.last_error for c in controllers]))
            rec["xi"].append(
                np.array(
                    [
                        c.normalized_error()
                        if isinstance(c, FollowerController)
                        else np.full(6, np.nan)
                        for c in controllers
                    ]
                )
            )
            rec["cerr"].append(plant.constraint_error() if k % check_every == 0 else np.nan)
            for i in range(n):
                rec_tau[i].append(taus[i])
        if k == steps:
            break
        F_prev = plant.step(taus)
        if progress is not None and k % report == 0:
            progress(k / steps)
    cerr = np.array(rec["cerr"])
    # fill the constraint error between evaluations with the previous value
    idx = np.where(np.isfinite(cerr), np.arange(cerr.size), 0)
    cerr = cerr[np.maximum.accumulate(idx)]
    return ClosedChainLog(
        t=np.array(rec["t"]),
        q=np.array(rec["q"]),
        p_o=np.array(rec["p"]),
        R_o=np.array(rec["R"]),
        xd_o=np.array(rec["xd"]),
        wrench_true=np.array(rec["Ft"]),
        wrench_read=np.array(rec["Fr"]),
        tau=[np.array(x) for x in rec_tau],
        errors=np.array(rec["err"]),
        xi=np.array(rec["xi"]),
        constraint_error=cerr,
        loop_gains=gains,
        filters=used,
        wall_time_s=time.perf_counter() - start,
    )
