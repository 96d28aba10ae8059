"""Run decentralized controllers on a plant (:class:`~coopctrl.sim.plant.Plant`: Pinocchio's
closed chain, MuJoCo), with sampled or ideal sensing.

Each controller receives only its own robot's ``q, v`` (copies of the plant's state) and its own
wrist reading, and may run at its own rate (a divider of the plant rate; torques are held in
between).

Sensing modes:

* ``"sampled"`` (realistic; controllers built with ``sensing="sampled"``, the default): at step
  k a controller reads the true wrench of step k-1 through its
  :class:`~coopctrl.sim.closed_chain.WristSensor`; the controller filters the reading itself
  (:mod:`coopctrl.sensing`): the runner only steps controllers and plant.
* ``"ideal"`` (the paper's assumption, a test oracle; controllers built with
  ``sensing="instantaneous"``): the reading is instantaneous; the
  algebraic loop ``F = lambda(tau(F))`` is solved exactly at every step. ``tau`` is affine in the
  reading and the constraint wrench affine in ``tau``, so ``6N + 1`` evaluations of the
  constraint dynamics give the loop's matrix and one linear solve its answer. Only the sensors'
  scale and bias apply in this mode.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from .._validation import positive
from ..controllers import CooperativeController, FollowerController
from ..errors import ConfigurationError, CoopCtrlError, SensorFaultError, SimulationDivergedError
from .closed_chain import WristSensor
from .plant import Plant

__all__ = ["ClosedChainLog", "DivergenceLimits", "run_closed_chain", "force_loop_matrix"]


@dataclass
class ClosedChainLog:
    """Signals of a closed-chain run, one row per plant step.

    Attributes:
        t: times (K,) [s].
        q: the scene's configuration (K, nq): every robot's ``q_i`` then the object's position
            and quaternion (:func:`~coopctrl.sim.plant.scene_configuration`).
        p_o: object CoM position (K, 3) [m]; R_o: rotation (K, 3, 3).
        xd_o: object twist (K, 6), world axes.
        wrench_true: true grasp wrenches ``F_i`` (K, N, 6) [N, N m], world axes, of the step
            before each row (what the sensors read at that row; at row 0 the exact solution).
        wrench_read: the readings the controllers got (K, N, 6) (NaN for a dropout).
        v: the robots' velocities (K, nv): every robot's ``v_i`` in turn.
        tau: applied joint torques, per robot a (K, nv_i) array [N, N m].
        errors: each controller's pose error ``x_o (-) x_di`` (K, N, 6).
        xi: the followers' normalized estimation errors ``e/rho`` (K, N, 6) (NaN for the
            leader and for estimators without performance bounds).
        rho: the followers' performance bounds ``rho(t)`` (K, N, 6) [m, rad] (NaN likewise).
        safe_mode: whether each controller was in its safe mode (K, N).
        sensor_faults: each controller's readings replaced so far (dropouts and spikes) (K, N).
        constraint_error: largest grasp position error (K,) [m].
        loop_gains: each controller's force-loop gain its filter was designed for
            (:func:`~coopctrl.sensing.loop_gain`; ``None`` for instantaneous sensing); filters:
            the controllers' wrench filters at the end of the run.
        wall_time_s: wall time of the run after its first step [s] (the first step compiles
            the kernels on an empty cache), so that ``duration/wall_time_s`` is the real-time
            factor.
        engine: the plant's engine (``"pinocchio"``, ``"mujoco"``).
        nq_robots: each robot's nq (its ``q_i`` is the next block of ``q``).
        joint_limits: the robots' position limits ``(lower, upper)``, in the layout of the
            robots' part of ``q``.
        effort_limits: each robot's effort limits (nv_i,) [N, N m].
        peak_effort_ratio: the largest ``|tau_j|/limit_j`` the controllers asked for.
        saturated: (step, joint) pairs clipped at their effort limit.
        faults: each controller's :class:`~coopctrl.safety.Faults` at the end, as a dict.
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
    v: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))
    rho: np.ndarray = field(default_factory=lambda: np.empty((0, 0, 6)))
    safe_mode: np.ndarray = field(default_factory=lambda: np.empty((0, 0), bool))
    sensor_faults: np.ndarray = field(default_factory=lambda: np.empty((0, 0), int))
    loop_gains: list = field(default_factory=list)
    filters: list = field(default_factory=list)
    wall_time_s: float = 0.0
    engine: str = ""
    nq_robots: list = field(default_factory=list)
    joint_limits: tuple = ()
    effort_limits: list = field(default_factory=list)
    peak_effort_ratio: float = 0.0
    saturated: int = 0
    faults: list = field(default_factory=list)


def force_loop_matrix(plant: Plant, controllers) -> tuple[np.ndarray, np.ndarray]:
    """The plant's true wrenches as an affine function of the readings, ``F = F0 + K F_read``,
    at the controllers' prepared states (6N + 1 evaluations of
    :meth:`~coopctrl.sim.plant.Plant.wrenches_for`).

    ``tau`` is affine in the reading (:meth:`~coopctrl.controllers.CooperativeController.
    torque_affine`) and a rigid chain's constraint wrench affine in ``tau``, so finite
    differences with unit steps are exact. ``K`` is also the loop matrix of sampled sensing
    (:mod:`coopctrl.sensing`).

    Returns:
        ``(F0, K)``: (6N,) and (6N, 6N).
    """
    n = plant.n_robots
    affine = [c.torque_affine() for c in controllers]
    tau0 = [a[0] for a in affine]
    F0 = plant.wrenches_for(tau0).reshape(-1)
    K = np.empty((6 * n, 6 * n))
    for i, (_, T) in enumerate(affine):
        for j in range(6):
            taus = list(tau0)
            taus[i] = tau0[i] + T[:, j]
            K[:, 6 * i + j] = plant.wrenches_for(taus).reshape(-1) - F0
    return F0, K


def _solve_loop(plant: Plant, controllers, sensors) -> np.ndarray:
    """True wrenches (N, 6) with instantaneous readings ``s F + b``, the loop solved exactly."""
    n = plant.n_robots
    scale = np.concatenate([s.scale for s in sensors])
    bias = np.concatenate([s.bias for s in sensors])
    F0, K = force_loop_matrix(plant, controllers)
    # F = F0 + K (S F + b)
    F = np.linalg.solve(np.eye(6 * n) - K * scale, F0 + K @ bias)
    return F.reshape(n, 6)


@dataclass(frozen=True)
class DivergenceLimits:
    """When a run counts as diverged (:class:`~coopctrl.errors.SimulationDivergedError`).

    Attributes:
        grasp_error: largest grasp position error [m] (the plants hold grasps to micrometres;
            a broken grasp shows up as millimetres).
        pose_error: largest distance [m] between the object and where any robot's reference
            puts it, ``|p_o - p_di|``.
    """

    grasp_error: float = 5e-3
    pose_error: float = 0.5

    def __post_init__(self) -> None:
        positive("grasp_error", self.grasp_error)
        positive("pose_error", self.pose_error)


def _sensing_of(controllers) -> str:
    modes = {c.sensing for c in controllers}
    if len(modes) != 1:
        raise ConfigurationError(
            "the controllers must all sense the same way (sampled or instantaneous), got"
            f" {sorted(modes)}"
        )
    return "ideal" if modes == {"instantaneous"} else "sampled"


def _normalized_error(ctrl) -> np.ndarray:
    """A follower's ``e/rho`` (6,), or NaN (the leader, an estimator without bounds); any
    controller with a ``normalized_error()`` (a remote one) is asked."""
    ask = isinstance(ctrl, FollowerController) or (
        not isinstance(ctrl, CooperativeController) and hasattr(ctrl, "normalized_error")
    )
    xi = ctrl.normalized_error() if ask else None
    return np.full(6, np.nan) if xi is None else xi


def _performance_bound(ctrl) -> np.ndarray:
    """A follower's ``rho(t)`` (6,), or NaN (the leader, an estimator without bounds)."""
    bound = getattr(ctrl, "performance_bound", None)
    rho = bound() if bound is not None else None
    return np.full(6, np.nan) if rho is None else rho


def _check_faults(controllers, sensors, t: float) -> None:
    """Raise if a controller is in its safe mode: a sensor fault, or, where the readings are
    exact, the physics the readings show (divergence)."""
    for i, ctrl in enumerate(controllers):
        if ctrl.faults.safe_mode:
            if type(sensors[i]) is WristSensor and sensors[i].is_exact():  # no sensor model
                raise SimulationDivergedError(
                    f"the run diverged at t = {t:.3f} s: robot {i}'s exact wrist readings left"
                    f" what its model can balance ({ctrl.faults.reason})"
                )
            raise SensorFaultError(
                f"robot {i} stopped the run at t = {t:.3f} s: {ctrl.faults.reason}; its"
                " controller is in its safe mode (holding and braking)"
            )


def _check_divergence(controllers, t: float, limits: DivergenceLimits, grasp_error: float):
    """Raise if the run left the limits."""
    if not grasp_error <= limits.grasp_error:
        raise SimulationDivergedError(
            f"the grasps broke at t = {t:.3f} s: grasp error {grasp_error:.3g} m >"
            f" {limits.grasp_error:g} m"
        )
    for i, ctrl in enumerate(controllers):
        e = ctrl.last_error[:3]
        if not math.sqrt(e @ e) <= limits.pose_error:
            raise SimulationDivergedError(
                f"the object is {math.sqrt(e @ e):.3g} m from robot {i}'s reference at"
                f" t = {t:.3f} s (limit {limits.pose_error:g} m)"
            )


def run_closed_chain(
    plant: Plant,
    controllers: list[CooperativeController],
    duration: float,
    sensors: list[WristSensor] | None = None,
    dividers: list[int] | None = None,
    delays: list[int] | None = None,
    jitter: int = 0,
    progress=None,
    record_every: int = 1,
    limits: DivergenceLimits | None = None,
    observer=None,
) -> ClosedChainLog:
    """Run the controllers on the plant from its current state for ``duration`` seconds.

    The sensing follows the controllers' own (:class:`~coopctrl.controllers.
    CooperativeController` ``sensing``): sampled controllers get at step k the reading of the
    plant's wrenches of step k-1 (at step 0 the plant's initial wrenches,
    :attr:`~coopctrl.sim.closed_chain.ClosedChainPlant.last_wrenches`) through their sensors;
    instantaneous controllers get the exact solution of the algebraic loop.

    Args:
        plant: the closed chain, in its initial state (e.g. after
            :meth:`~coopctrl.sim.closed_chain.ClosedChainPlant.initial_state`).
        controllers: one per robot, each built on the robot model its robot believes, all
            sampled or all instantaneous.
        duration: simulated time [s].
        sensors: one wrist sensor per robot; default exact sensors.
        dividers: sampled sensing: each controller runs every ``dividers[i]`` plant steps
            (default 1), its torques held in between; instantaneous sensing runs every
            controller at every step (the loop is solved at the plant rate).
        delays: sampled sensing: the age in plant steps of each robot's reading (default 1, the
            last step's wrench; a larger one models a slow bus or a middleware). Give each
            controller the same ``delay`` so that it designs its filter for it.
        jitter: sampled sensing: each reading is up to this many steps older still, drawn
            uniformly per robot and step (seeded by the sensor's seed); design the controllers
            for ``delay + jitter``.
        progress: optional callable ``progress(fraction)``, called about a hundred times.
        record_every: keep one row of the log every this many steps (long runs).
        limits: when the run counts as diverged; default :class:`DivergenceLimits()`.
        observer: optional ``observer(plant, t, q_row)`` called at every logged row with the
            scene's configuration (e.g. a :class:`~coopctrl.viz.meshcat_view.LiveView`).

    Returns:
        The log of the run.

    Raises:
        SimulationDivergedError: non-finite states, broken grasps, or the object far from the
            robots' references (checked every ``max(10, record_every)`` steps).
        SensorFaultError: a controller entered its safe mode (a persistent sensor fault).
        CoopCtrlError: any failure carries the rows logged so far as ``partial_log``.
    """
    import time

    duration = positive("duration", duration)
    n = plant.n_robots
    if len(controllers) != n:
        raise ConfigurationError(f"controllers must have one entry per robot ({n})")
    sensing = _sensing_of(controllers)
    sensors = sensors or [WristSensor(seed=i) for i in range(n)]
    dividers = dividers or [1] * n
    delays = delays or [1] * n
    limits = limits or DivergenceLimits()
    if len(delays) != n or any(
        isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 1 for d in delays
    ):
        raise ConfigurationError(f"delays must be one integer >= 1 per robot ({n}), got {delays}")
    if isinstance(jitter, bool) or not isinstance(jitter, (int, np.integer)) or jitter < 0:
        raise ConfigurationError(f"jitter must be an integer >= 0 (steps), got {jitter!r}")
    if len(sensors) != n or len(dividers) != n:
        raise ConfigurationError(f"sensors and dividers must have one entry per robot ({n})")
    jitters = [np.random.default_rng(10_000 + s.seed) for s in sensors]
    if any(int(d) != d or d < 1 for d in dividers):
        raise ConfigurationError(f"dividers must be integers >= 1, got {dividers}")
    if sensing == "ideal" and (any(d != 1 for d in dividers) or jitter):
        raise ConfigurationError("dividers and jitter apply to sampled sensing only")
    if isinstance(record_every, bool) or int(record_every) != record_every or record_every < 1:
        raise ConfigurationError(f"record_every must be an integer >= 1, got {record_every!r}")
    dt = plant.dt
    steps = round(duration / dt)
    check_every = max(10, int(record_every))
    start = time.perf_counter()

    F_prev = plant.last_wrenches.copy()
    # the true wrenches of the last max(delays) + jitter steps, newest first (at first: the hold)
    history = [F_prev.copy() for _ in range(max(delays) + jitter)]
    taus = [None] * n
    rows = _Rows(n)
    report = max(1, steps // 100)
    try:
        for k in range(steps + 1):
            if k == 1:  # the first step compiles what it needs: time the run after it
                start = time.perf_counter()
            t = k * dt
            reads = np.empty((n, 6))  # NaN for a robot that does not step at k (dividers)
            reads.fill(np.nan)
            if sensing == "ideal":
                for i, ctrl in enumerate(controllers):
                    ctrl.prepare(t, *plant.robot_state(i))
                F_prev = _solve_loop(plant, controllers, sensors)
                for i, ctrl in enumerate(controllers):
                    reads[i] = sensors[i].scale * F_prev[i] + sensors[i].bias
                    taus[i] = ctrl.torque(reads[i])
                    ctrl.commit()
            else:
                for i, ctrl in enumerate(controllers):
                    if k % dividers[i] == 0:
                        late = int(jitters[i].integers(0, jitter + 1)) if jitter else 0
                        reads[i] = sensors[i].read(history[delays[i] + late - 1][i])
                        taus[i] = ctrl.step(t, *plant.robot_state(i), reads[i])
            _check_faults(controllers, sensors, t)
            grasp_error = plant.grasp_error() if k % check_every == 0 else np.nan
            if k % check_every == 0:
                _check_divergence(controllers, t, limits, grasp_error)
            if k % record_every == 0 or k == steps:
                rows.append(t, plant, controllers, reads, F_prev, taus, grasp_error)
                if observer is not None:
                    observer(plant, t, rows.q[-1])
            if k == steps:
                break
            F_prev = plant.step(taus)
            history.insert(0, F_prev)
            history.pop()
            if progress is not None and k % report == 0:
                progress(k / steps)
        _check_divergence(controllers, steps * dt, limits, plant.grasp_error())
    except CoopCtrlError as exc:  # keep what was logged: a failure explains itself with it
        if rows.t:
            exc.partial_log = rows.log(plant, controllers, time.perf_counter() - start)
        raise
    return rows.log(plant, controllers, time.perf_counter() - start)


class _Rows:
    """The rows of a log as they are recorded (the runner's and a
    :class:`~coopctrl.sim.recording.Recorder`'s): one :meth:`append` per row, then :meth:`log`."""

    _KEYS = ("t", "q", "v", "p", "R", "xd", "Ft", "Fr", "err", "xi", "rho", "safe", "faults",
             "cerr")  # fmt: skip

    def __init__(self, n_robots: int) -> None:
        for key in self._KEYS:
            setattr(self, key, [])
        self.tau = [[] for _ in range(n_robots)]

    def append(self, t, plant, controllers, reads, wrenches_true, taus, grasp_error) -> None:
        """One row: the plant's state at ``t``, the readings the controllers got, the true
        wrenches they read, their torques, and the grasp error (NaN: not evaluated)."""
        n = len(controllers)
        self.t.append(t)
        self.q.append(plant.scene_configuration())
        self.v.append(np.concatenate([plant.robot_state(i)[1] for i in range(n)]))
        T_o = plant.object_pose()
        self.p.append(T_o.translation)
        self.R.append(T_o.rotation)
        self.xd.append(plant.object_twist())
        self.Fr.append(reads)
        self.Ft.append(wrenches_true)  # the wrench read at this row (sampled: of the last step)
        self.err.append(np.array([c.last_error for c in controllers]))
        self.xi.append(np.array([_normalized_error(c) for c in controllers]))
        self.rho.append(np.array([_performance_bound(c) for c in controllers]))
        self.safe.append([c.faults.safe_mode for c in controllers])
        self.faults.append([c.faults.dropouts + c.faults.spikes for c in controllers])
        self.cerr.append(grasp_error)
        for i in range(n):
            self.tau[i].append(taus[i])

    def log(self, plant, controllers, wall_time_s: float) -> ClosedChainLog:
        """The log of the rows recorded so far (a row cut by a failure left out)."""
        rows = len(self.t)
        rec = {key: getattr(self, key)[:rows] for key in self._KEYS}
        rec_tau = [values[:rows] for values in self.tau]
        cerr = np.array(rec["cerr"], dtype=float)
        # fill the constraint error between evaluations with the previous value
        idx = np.where(np.isfinite(cerr), np.arange(cerr.size), 0)
        cerr = cerr[np.maximum.accumulate(idx)] if cerr.size else cerr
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
            v=np.array(rec["v"]),
            rho=np.array(rec["rho"]),
            safe_mode=np.array(rec["safe"], dtype=bool),
            sensor_faults=np.array(rec["faults"], dtype=np.int64),
            loop_gains=[c.loop_gain for c in controllers],
            filters=[c.wrench_filter for c in controllers],
            wall_time_s=wall_time_s,
            engine=plant.engine,
            nq_robots=[r.nq for r in plant.robots],
            joint_limits=plant.joint_limits(),
            effort_limits=[r.effort_limit.copy() for r in plant.robots],
            peak_effort_ratio=plant.peak_effort_ratio,
            saturated=plant.saturated,
            faults=[dataclasses.asdict(c.faults) for c in controllers],
        )
