"""Beyond the paper: heterogeneous robots and teams of N around one object, with load sharing.

The paper proves the two-robot case only; for N > 2 coopctrl shows numerical evidence. Every
robot knows N and every ``c_i`` (offline constants); the follower normalisation is
``1/(1 - w_i)``, ``w_i = (1 + c_i)/(N + 1)`` (docs/design.md Sec. 3).

Robots stand on a ring around the object, each facing its centre, and hold it by the top face at
a point of a circle, the gripper pointing at the centre and tilted down. The load shares follow
the robots' payloads (:data:`PAYLOAD`), so a stronger robot carries more.

* :func:`run_heterogeneous`: a youBot and a panda on a holonomic base, ``c`` from their payloads.
* :func:`run_team`: N = 2..6 mixed arms (panda, ur5, kinova, in turn) around a larger box.

Sensing: ``TeamConfig.sensing`` is ``"sampled"`` by default (each controller filters its
one-sample-late reading with the low-pass it designs at its first step); ``"ideal"`` solves the
paper's instantaneous loop exactly. With the team's nominal task-space inertias shared offline
(``share_inertias``, the default) every robot designs its filter for the team's exact force loop,
and teams of two to six converge under sampled sensing; without them a robot assumes the others
are like itself, over-filters in a mixed team, and teams of four to six oscillate slowly and grow
(0.1 m after 24 s for N = 4, measured).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .. import _io
from ..config import check_run_size, option, positive
from ..controllers import FollowerController, LeaderController
from ..errors import ConfigurationError
from ..estimation import ExponentialPerformance, PrescribedPerformanceEstimator
from ..ik import solve_grasp_ik
from ..null_space import ObjectFollowingPosture
from ..object import RigidObject
from ..robot import MobileManipulator, joint_limit_distance
from ..robots import (
    _SHIPPED_FOOTPRINTS,
    ARM_BASE,
    ROBOT_NAMES,
    _base_footprint,
    _footprints_overlap,
    load_robot,
)
from ..sim.engines import make_plant
from ..sim.metrics import run_metrics
from ..sim.plant import MAX_DT, Plant
from ..sim.runner import ClosedChainLog, run_closed_chain
from ..team import TeamConstants, grasp_frame_inertia
from ..trajectory import MinimumJerkSE3
from ._report import record_run, write_foxglove_layout

__all__ = [
    "PAYLOAD",
    "TeamConfig",
    "TeamRun",
    "ring_grasp",
    "build_team",
    "team_setup",
    "run_team",
    "run_heterogeneous",
    "HETEROGENEOUS_KINDS",
    "HETEROGENEOUS_DEFAULTS",
    "team_kinds",
    "TEAM_RUN_METRICS",
]

#: Rated payloads [kg]: the youBot arm's datasheet; panda, UR5 and Kinova Jaco2 manufacturers'.
PAYLOAD = {"youbot": 0.5, "panda": 3.0, "ur5": 5.0, "kinova": 2.6}

HETEROGENEOUS_KINDS = ("panda", "youbot")
#: The heterogeneous scenario's own defaults (a lighter, smaller box).
HETEROGENEOUS_DEFAULTS = {"box_mass": 1.0, "box_size": 0.5, "lift": 0.02}


def team_kinds(n: int) -> tuple[str, ...]:
    """``n`` arms on bases, panda, ur5 and kinova in turn."""
    return tuple(("panda", "ur5", "kinova")[i % 3] for i in range(n))


@dataclass(frozen=True)
class TeamConfig:
    """Settings of the team scenarios (none come from the paper)."""

    duration: float = option(12.0, "simulated time [s]", positive, "> 0")
    dt: float = option(1e-3, "plant step [s]", lambda x: 0 < x <= MAX_DT, f"in (0, {MAX_DT}]")
    box_mass: float = option(2.0, "box mass [kg]", positive, "> 0")
    box_size: float = option(0.6, "side of the square box top [m]", positive, "> 0")
    box_height: float = option(0.1, "box height [m]", positive, "> 0")
    height: float = option(0.55, "height of the box centre at the start [m]", positive, "> 0")
    tilt: float = option(1.2, "gripper tilt below horizontal [rad]", lambda x: 0 <= x < 1.6,
                         "in [0, 1.6)")  # fmt: skip
    hold: float = option(2.0, "time held still before moving [s]", lambda x: x >= 0, ">= 0")
    segment: float = option(6.0, "duration of the motion [s]", positive, "> 0")
    travel_x: float = option(0.8, "displacement along x [m]")
    travel_y: float = option(0.4, "displacement along y [m]")
    lift: float = option(0.05, "lift [m]")
    turn: float = option(0.4, "yaw of the box at the goal [rad]")
    k: float = option(2.0, "estimator gain k", positive, "> 0")
    rho0_position: float = option(0.5, "rho(0) of position [m]", positive, "> 0")
    rho_inf_position: float = option(0.01, "rho_inf of position [m]", positive, "> 0")
    rho0_orientation: float = option(0.5, "rho(0) of orientation [rad]", positive, "> 0")
    rho_inf_orientation: float = option(0.02, "rho_inf of orientation [rad]", positive, "> 0")
    s: float = option(1.0, "convergence rate of rho(t) [1/s]", positive, "> 0")
    filter_margin: float = option(0.85, "sampled sensing: filter at this fraction of 2/(1+g)",
                                  lambda x: 0 < x < 1, "in (0, 1)")  # fmt: skip
    sensing: str = option("sampled", "'sampled' wrist readings (one sample late, filtered) or "
                          "'ideal' (instantaneous, the paper's assumption)",
                          lambda x: x in ("ideal", "sampled"), "'ideal' or 'sampled'")  # fmt: skip
    share_inertias: bool = option(
        True,
        "robots share their nominal task-space inertias "
        "offline, so each computes the team's force loop exactly",
    )
    max_steps: int = option(2_000_000, "largest duration/dt of a run (time and memory bound)",
                            lambda x: x >= 1, ">= 1")  # fmt: skip

    def __post_init__(self) -> None:
        for axis in ("position", "orientation"):
            if getattr(self, f"rho_inf_{axis}") >= getattr(self, f"rho0_{axis}"):
                raise ConfigurationError(
                    f"rho_inf_{axis}: must be < rho0_{axis} = {getattr(self, f'rho0_{axis}')}"
                )
        check_run_size(self.duration, self.dt, self.max_steps)


def ring_grasp(theta: float, radius: float, top: float, tilt: float) -> pin.SE3:
    """A grasp on the object's top at angle ``theta`` on a circle of ``radius`` [m], the
    gripper's approach axis (z) pointing at the centre and tilted ``tilt`` [rad] down."""
    inward = -np.array([math.cos(theta), math.sin(theta), 0.0])
    z = inward * math.cos(tilt) - np.array([0.0, 0.0, 1.0]) * math.sin(tilt)
    y = np.array([math.sin(theta), -math.cos(theta), 0.0])  # as a youBot wrist holds it
    R = np.column_stack([np.cross(y, z), y, z])
    return pin.SE3(R, np.array([radius * math.cos(theta), radius * math.sin(theta), top]))


def _youbot_guess(theta: float, grasp_world: pin.SE3) -> np.ndarray:
    from .youbots3d import ARM_POSTURE, _arm_reach

    reach, _ = _arm_reach()
    p = grasp_world.translation
    yaw = math.atan2(-math.sin(theta), -math.cos(theta))
    return np.array([p[0] - reach * math.cos(yaw), p[1] - reach * math.sin(yaw), yaw, *ARM_POSTURE])


#: An arm on a base stands on the ring this far at most beyond the nearest distance at which
#: the bases clear each other and the box [m], searched every :data:`_RING_STEP`; its joints
#: stay this far from their limits at the start [rad or m].
_RING_DEPTH, _RING_STEP, _RING_JOINT_MARGIN = 0.6, 0.05, 0.2


def _footprint_of(robot: MobileManipulator, q: np.ndarray) -> np.ndarray:
    size = _SHIPPED_FOOTPRINTS.get(robot.name, ARM_BASE.size[:2])
    return _base_footprint(size, q[:3])


def _ring_clearance(n: int, box_half: float) -> float:
    """The nearest distance [m] of a ring's arm bases (:data:`~coopctrl.robots.ARM_BASE`,
    each facing the centre) at which their footprints clear each other's and the box's."""
    box = _base_footprint((2 * box_half, 2 * box_half), np.zeros(3))
    thetas = [math.pi + 2 * math.pi * i / n for i in range(n)]
    for dist in np.arange(box_half, box_half + 3.0, 0.01):
        feet = [box] + [
            _base_footprint(ARM_BASE.size[:2], np.array([dist * math.cos(t), dist * math.sin(t),
                                                         math.atan2(-math.sin(t), -math.cos(t))]))
            for t in thetas
        ]  # fmt: skip
        if not any(_footprints_overlap(a, b) for i, a in enumerate(feet) for b in feet[:i]):
            return float(dist)
    raise ConfigurationError(f"no ring of {n} bases clears a box of side {2 * box_half:g} m")


def _ring_start(robot: MobileManipulator, theta: float, target: pin.SE3, nearest: float):
    """An arm on a holonomic base on the ring at angle ``theta``: the base faces the box's
    centre, at the distance from ``nearest`` to ``nearest +`` :data:`_RING_DEPTH` where the
    grasp IK with the base held there leaves the arm best conditioned (the largest inverse
    condition number ``sigma_min / sigma_max`` of the arm's columns of the grasp Jacobian,
    world axes; the panda stands at 1.15 m, the UR5 at 1.0, the Kinova at 0.65 for the default
    box) with every joint at least
    :data:`_RING_JOINT_MARGIN` from its limits. The IK left free moved the bases off the ring:
    a team of four stood 0.42 m apart, their 0.7 x 0.5 m footprints overlapping.

    Raises:
        ConfigurationError: no distance reaches the grasp so.
    """
    model, data = robot.model, robot.model.createData()
    best, best_score = None, -1.0
    for dist in np.arange(nearest, nearest + _RING_DEPTH + 1e-9, _RING_STEP):
        guess = robot.q_home.copy()
        guess[:3] = (dist * math.cos(theta), dist * math.sin(theta),
                     math.atan2(-math.sin(theta), -math.cos(theta)))  # fmt: skip
        try:
            q = solve_grasp_ik(robot, target, guess, held=(0, 1, 2))
        except ConfigurationError:
            continue
        if joint_limit_distance(robot.model, q).min() < _RING_JOINT_MARGIN:
            continue
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J = pin.getFrameJacobian(model, data, robot.grasp_frame, pin.LOCAL_WORLD_ALIGNED)[:, 3:]
        sigma = np.linalg.svd(J, compute_uv=False)
        score = float(sigma[-1] / sigma[0])
        if score > best_score:
            best, best_score = q, score
    if best is None:
        raise ConfigurationError(
            f"{robot.name}: no base distance on the ring from {nearest:.2f} to"
            f" {nearest + _RING_DEPTH:.2f} m reaches its grasp with its joints"
            f" {_RING_JOINT_MARGIN} from their limits; change height, tilt or box_size"
        )
    return best


def team_setup(kinds, cfg: TeamConfig, plant: str = "pinocchio"):
    """The plant of a ring team at its start, the models its controllers believe, its offline
    constants and the leader's trajectory (what :func:`build_team` and the design step use).

    Returns:
        ``(plant, believed, team, trajectory)``.
    """
    kinds = tuple(kinds)
    n = len(kinds)
    if n < 2:
        raise ConfigurationError(f"a team needs at least two robots, got {n}")
    for kind in kinds:
        if kind not in ROBOT_NAMES:
            raise ConfigurationError(f"unknown robot {kind!r}; known: {', '.join(ROBOT_NAMES)}")
    has_youbot = "youbot" in kinds
    side = cfg.box_size
    box = RigidObject.box(cfg.box_mass, (side, 0.5 * side if n == 2 else side, cfg.box_height))
    radius = 0.5 * side - 0.04
    top = 0.5 * cfg.box_height
    from .youbots3d import GRIPPER_TILT, _arm_reach

    # the youBot reaches low: the box then goes where its arm posture holds it
    height = _arm_reach()[1] - top if has_youbot else cfg.height
    start = pin.SE3(np.eye(3), np.array([0.0, 0.0, height]))
    nearest = _ring_clearance(n, 0.5 * side)
    grasps, guesses, plant_robots, believed = [], [], [], []
    for i, kind in enumerate(kinds):
        theta = math.pi + 2 * math.pi * i / n
        tilt = (math.pi / 2 - GRIPPER_TILT) if kind == "youbot" else cfg.tilt
        grasp = ring_grasp(theta, radius, top, tilt)
        grasps.append(grasp)
        believed.append(load_robot(kind, f"r{i}_{kind}/"))
        plant_robots.append(load_robot(kind, f"r{i}_{kind}/"))
        if kind == "youbot":
            guesses.append(_youbot_guess(theta, start * grasp))
        else:
            guesses.append(_ring_start(believed[-1], theta, start * grasp, nearest))
    payload = np.array([PAYLOAD[k] for k in kinds])
    c = payload / payload.sum()
    plant = make_plant(plant, plant_robots, box, grasps, cfg.dt)
    plant.initial_state(start, guesses, shares=c)
    feet = [_footprint_of(r, plant.robot_state(i)[0]) for i, r in enumerate(believed)]
    for i, a in enumerate(feet):
        for j, b in enumerate(feet[:i]):
            if _footprints_overlap(a, b):
                raise ConfigurationError(
                    f"robots {j} ({kinds[j]}) and {i} ({kinds[i]}) would stand on each other's"
                    " bases at the start; a larger box_size spreads the ring"
                )
    plant.check_hold_efforts()  # a start no robot can hold is bad input, on every engine
    goal = pin.SE3(
        pin.exp3(np.array([0.0, 0.0, cfg.turn])),
        np.array([cfg.travel_x, cfg.travel_y, height + cfg.lift]),
    )
    trajectory = MinimumJerkSE3([start, goal], [cfg.segment], cfg.hold)
    # each robot shares its nominal task-space inertia at the start (an offline constant), so
    # that every robot can compute the team's sampled force loop exactly
    inertias = [
        grasp_frame_inertia(robot, plant.robot_state(i)[0]) for i, robot in enumerate(believed)
    ]
    team = TeamConstants(
        box,
        grasps,
        D=[20.0] * 3 + [40.0] * 3,
        K=[100.0] * 3 + [400.0] * 3,
        c=c,
        task_inertias=inertias if cfg.share_inertias else None,
    )
    return plant, believed, team, trajectory


def build_team(kinds, cfg: TeamConfig, leader: int = 0, plant: str = "pinocchio"):
    """The plant, controllers and trajectory of a ring team.

    Args:
        kinds: robot kinds, one per robot (see :data:`~coopctrl.robots.ROBOT_NAMES`).
        cfg: the settings.
        leader: index of the leader.
        plant: the engine (:data:`~coopctrl.sim.engines.ENGINES`).

    Returns:
        ``(plant, controllers, trajectory, c)``.
    """
    plant, believed, team, trajectory = team_setup(kinds, cfg, plant)
    n, c = len(believed), team.c
    perf = ExponentialPerformance(
        [cfg.rho0_position] * 3 + [cfg.rho0_orientation] * 3,
        [cfg.rho_inf_position] * 3 + [cfg.rho_inf_orientation] * 3,
        cfg.s,
    )
    options = {"period": cfg.dt}
    if cfg.sensing == "ideal":
        options["sensing"] = "instantaneous"
    else:
        options["filter_margin"] = cfg.filter_margin
    controllers = []
    for i in range(n):
        posture = ObjectFollowingPosture()
        if i == leader:
            ctrl = LeaderController(believed[i], team, i, trajectory, posture, **options)
        else:
            est = PrescribedPerformanceEstimator(perf, cfg.k, c=float(c[i]), n_robots=n)
            ctrl = FollowerController(believed[i], team, i, est, posture, **options)
        controllers.append(ctrl)
    return plant, controllers, trajectory, c


@dataclass
class TeamRun:
    """A team run: the robots, the load shares, the log, the plant, the metrics."""

    kinds: tuple
    c: np.ndarray
    log: ClosedChainLog
    plant: Plant
    trajectory: MinimumJerkSE3
    leader: int
    metrics: dict
    config: TeamConfig

    def write(self, out_dir: str | Path, animation: bool = True, record: int | None = None):
        """Write ``metrics.json``, the figures and ``animation.html``; with ``record`` (every
        how many log rows) the run as a recording ``run.mcap`` (:mod:`coopctrl.sim.recording`) and
        a Foxglove layout for it (``foxglove_layout.json``)."""
        from ..viz.figures import close_figure, team_figures

        out = Path(out_dir)
        written = [_io.write_json(out / "metrics.json", self.metrics)]
        if record is not None:
            written.append(record_run(out / "run.mcap", self, self.metrics, self.config, record))
            written.append(write_foxglove_layout(out, self.plant, self.leader))
        for filename, fig in team_figures(self).items():
            written.append(_io.write_figure(out / filename, fig))
            close_figure(fig)
        if animation:
            from ..viz.meshcat_view import color_robots, write_animation_html

            model, visual_model = self.plant.scene()
            prefixes = [r.model.names[1].split("/")[0] + "/" for r in self.plant.robots]
            visual_model = color_robots(visual_model, prefixes)  # robot i in PALETTE[i]
            written.append(
                write_animation_html(
                    out / "animation.html", model, visual_model, self.log.t, self.log.q
                )
            )
        return written

    def load_shares_measured(self, window: slice | None = None) -> np.ndarray:
        """Each robot's share of the vertical load, ``F_iz / sum_j F_jz``, averaged over the
        samples of ``window`` (default: the still hold before the motion)."""
        log = self.log
        if window is None:
            end = max(2, int(0.9 * self.config.hold / self.config.dt))
            window = slice(1, end)
        Fz = log.wrench_true[window, :, 2]
        return (Fz / Fz.sum(axis=1, keepdims=True)).mean(axis=0)

    def summary_table(self) -> str:
        """One row per follower, then the team's figures."""
        rows = [f"{'robot':<16}{'c':>7}{'load share':>12}{'max|e/rho|':>12}{'est.pos[m]':>12}"]
        shares = self.metrics["load_share_measured"]
        for i, kind in enumerate(self.kinds):
            role = "leader" if i == self.leader else "follower"
            f = next((f for f in self.metrics["followers"] if f["index"] == i), None)
            xi = f"{f['max_abs_xi']:12.3f}" if f else f"{'-':>12}"
            est = f"{f['estimation_error_final_position']:12.2e}" if f else f"{'-':>12}"
            rows.append(f"{role + ' ' + kind:<16}{self.c[i]:7.3f}{shares[i]:12.3f}{xi}{est}")
        m = self.metrics
        rows.append(
            f"tracking error final {m['tracking_error_final_position']:.2e} m; grasp error max "
            f"{m['constraint_error_max']:.1e} m; peak effort {m['peak_effort_ratio']:.2f}"
            f" ({m['saturated_samples']} saturated joint samples); "
            f"{m['realtime_factor']:.2f} x real time"
        )
        return "\n".join(rows)


#: The figures of :func:`~coopctrl.sim.metrics.run_metrics` a team run reports.
TEAM_RUN_METRICS = (
    "tracking_error_final_position",
    "tracking_error_final_orientation",
    "constraint_error_max",
    "peak_effort_ratio",
    "saturated_samples",
    "joint_limit_samples",
    "sensor_faults",
    "realtime_factor",
)


def _run(kinds, cfg: TeamConfig, leader=0, progress=None, plant="pinocchio") -> TeamRun:
    plant, controllers, trajectory, c = build_team(kinds, cfg, leader, plant)
    log = run_closed_chain(plant, controllers, cfg.duration, progress=progress)
    m = run_metrics(log, trajectory, leader)
    for f, fault in zip(m["followers"], (log.faults[f["index"]] for f in m["followers"])):
        i = f["index"]
        f.update(name=f"follower {i}", robot=kinds[i], c=float(c[i]))
        f["sensor_faults"] = fault["dropouts"] + fault["spikes"]
    run = TeamRun(tuple(kinds), c, log, plant, trajectory, leader, {}, cfg)
    shares = run.load_shares_measured()
    run.metrics = {
        "plant": m["plant"],
        "robots": list(kinds),
        "leader": {"index": leader, "robot": kinds[leader], "c": float(c[leader])},
        "followers": m["followers"],
        "c": [float(x) for x in c],
        "load_share_measured": [float(x) for x in shares],
        **{key: m[key] for key in TEAM_RUN_METRICS},
        "sensing": cfg.sensing,
        "loop_gain": [None if g is None else float(g) for g in log.loop_gains],
        "config": dataclasses.asdict(cfg),
    }
    return run


def run_heterogeneous(
    cfg: TeamConfig | None = None, progress=None, plant: str = "pinocchio"
) -> TeamRun:
    """A panda on a base (leader, ``c`` from its 3 kg payload) and a youBot (follower, 0.5 kg)
    carry a box together, on the engine ``plant``."""
    cfg = cfg or TeamConfig(**HETEROGENEOUS_DEFAULTS)
    return _run(HETEROGENEOUS_KINDS, cfg, 0, progress, plant)


def run_team(
    n_robots: int, cfg: TeamConfig | None = None, progress=None, plant: str = "pinocchio"
) -> TeamRun:
    """``n_robots`` (2..6) mixed arms on bases around a box, one leader, the rest followers, on
    the engine ``plant``."""
    if isinstance(n_robots, bool) or int(n_robots) != n_robots or not 2 <= n_robots <= 6:
        raise ConfigurationError(f"robots must be an integer in [2, 6], got {n_robots!r}")
    start = time.perf_counter()
    run = _run(team_kinds(int(n_robots)), cfg or TeamConfig(), 0, progress, plant)
    run.metrics["wall_time_s"] = time.perf_counter() - start
    return run
