"""Two KUKA youBots carry a box in 3-D (the paper's Fig. 10), on the closed-chain plant.

The robots face each other across the box and hold it by its top edges, grippers tilted 0.4 rad
from vertical towards the box (pointing straight down makes the youBot's grasp Jacobian lose
rank: every joint axis is then vertical or parallel to the pitch axis). The leader knows the
trajectory: a hold while the follower's performance bound tightens, then minimum-jerk motion
through waypoints that move the bases by metres and turn the box by tens of degrees, then a
hold. The follower estimates it.

Runs: ``exact`` (sampled sensing, plant = controllers' model, exact sensors), ``deviated``
(sampled sensing, every plant link and the box off by up to ``deviation`` in mass and inertia,
noisy sensors), ``ideal`` (the paper's instantaneous sensing, exact model).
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
from ..errors import ConfigurationError, CoopCtrlError
from ..estimation import (
    ExplicitReference,
    ExponentialPerformance,
    KosugeBaseline,
    PrescribedPerformanceEstimator,
)
from ..friction import pad_normals
from ..null_space import ObjectFollowingPosture
from ..object import RigidObject
from ..robots import load_robot
from ..safety import SafetyLimits
from ..sim.closed_chain import WristSensor, perturbed, perturbed_object
from ..sim.engines import make_plant
from ..sim.metrics import estimation_errors, run_metrics
from ..sim.plant import MAX_DT, Plant
from ..sim.runner import ClosedChainLog, run_closed_chain
from ..team import TeamConstants
from ..trajectory import MinimumJerkSE3
from ._report import metrics_table, record_run, write_foxglove_layout

__all__ = [
    "RUNS",
    "RUN_GRID",
    "Youbots3DConfig",
    "Youbots3DSetup",
    "Youbots3DRun",
    "Youbots3DStudy",
    "build",
    "build_controller",
    "check_gain",
    "FOLLOWER_CONSTANTS",
    "LEADER_PATH",
    "controller_settings",
    "follower_constants",
    "follower_sampled_loop",
    "run_one",
    "squeeze_setpoint",
    "team_constants",
    "run_youbots_3d",
]

#: The runs: the proposed estimator with an exact model, with deviations, and with the paper's
#: instantaneous sensing; then the reconstructed baseline [14] and explicit communication, each
#: with the exact and the deviated model (the 1-D study's grid, in 3-D).
#: A youBot base's speed limit [m/s] (datasheet, robots/README.md).
YOUBOT_BASE_SPEED = 0.8
#: Peak speed of a minimum-jerk segment per unit of distance and time: 15/8.
_MIN_JERK_PEAK = 1.875

RUNS = (
    "exact",
    "deviated",
    "ideal",
    "baseline-exact",
    "baseline-deviated",
    "explicit-exact",
    "explicit-deviated",
)
#: Each run's follower estimator and model.
RUN_GRID = {
    "exact": ("proposed", "exact"),
    "deviated": ("proposed", "deviated"),
    "ideal": ("proposed", "exact"),
    "baseline-exact": ("baseline", "exact"),
    "baseline-deviated": ("baseline", "deviated"),
    "explicit-exact": ("explicit", "exact"),
    "explicit-deviated": ("explicit", "deviated"),
}


@dataclass(frozen=True)
class Youbots3DConfig:
    """Settings of the two-youBot scenario (none are given by the paper; see the README)."""

    duration: float = option(20.0, "simulated time of each run [s]", positive, "> 0")
    dt: float = option(1e-3, "plant step and control period [s]", lambda x: 0 < x <= MAX_DT,
                       f"in (0, {MAX_DT}]")  # fmt: skip
    box_mass: float = option(0.8, "box mass [kg] (youBot payload 0.5 kg per arm)", positive, "> 0")
    box_x: float = option(0.3, "box length between the grippers [m]", positive, "> 0")
    box_y: float = option(0.15, "box width [m]", positive, "> 0")
    box_z: float = option(0.1, "box height [m]", positive, "> 0")
    c_leader: float = option(0.5, "leader's load share c_l; c_f = 1 - c_l",
                             lambda x: 0 < x < 1, "in (0, 1)")  # fmt: skip
    D_position: float = option(20.0, "damping of the position axes [1/s]", positive, "> 0")
    K_position: float = option(100.0, "stiffness of the position axes [1/s^2]", positive, "> 0")
    D_orientation: float = option(40.0, "damping of the orientation axes [1/s]", positive, "> 0")
    K_orientation: float = option(
        400.0, "stiffness of the orientation axes [1/s^2]", positive, "> 0"
    )
    k: float = option(2.0, "estimator gain k of (22) on every axis", positive, "> 0")
    rho0_position: float = option(0.5, "rho(0) of the position axes [m]", positive, "> 0")
    rho_inf_position: float = option(0.01, "rho_inf of the position axes [m]", positive, "> 0")
    rho0_orientation: float = option(0.5, "rho(0) of the orientation axes [rad]", positive, "> 0")
    rho_inf_orientation: float = option(
        0.02, "rho_inf of the orientation axes [rad]", positive, "> 0"
    )
    s: float = option(1.0, "convergence rate of rho(t) [1/s]", positive, "> 0")
    baseline_a: float = option(2.0, "baseline [14] (reconstruction): velocity gain a [1/s]",
                               positive, "> 0")  # fmt: skip
    baseline_b: float = option(1.0, "baseline [14] (reconstruction): position gain b [1/s^2]",
                               positive, "> 0")  # fmt: skip
    hold: float = option(3.0, "time the box is held still before it moves [s]",
                         lambda x: x >= 0, ">= 0")  # fmt: skip
    travel_x: float = option(2.0, "final base/box displacement along x [m]")
    travel_y: float = option(0.6, "largest displacement along y [m]")
    turn: float = option(0.5, "largest yaw of the box [rad]")
    lift: float = option(0.04, "lift of the box at the middle waypoint [m]")
    segment: float = option(7.0, "duration of each of the two motion segments [s]", positive, "> 0")
    deviation: float = option(0.05, "deviated run: plant-vs-controller inertial error",
                              lambda x: 0 <= x < 1, "in [0, 1)")  # fmt: skip
    force_noise: float = option(0.05, "deviated run: F/T force noise std [N]",
                                lambda x: x >= 0, ">= 0")  # fmt: skip
    torque_noise: float = option(0.005, "deviated run: F/T torque noise std [N m]",
                                 lambda x: x >= 0, ">= 0")  # fmt: skip
    squeeze: float = option(0.0, "internal-force setpoint: each hand squeezes the box by this"
                            " force along the line between the grasps [N]",
                            lambda x: x >= 0, ">= 0")  # fmt: skip
    internal_wrench: tuple = option((), "internal-force setpoint F_hat instead of the squeeze:"
                                    " 12 numbers, each hand's wrench (object on hand) [N, N m]"
                                    " in object axes, in the grasp matrix's null space",
                                    lambda x: len(x) in (0, 12), "empty or 12 numbers")  # fmt: skip
    filter_margin: float = option(0.8, "sampled sensing: filter at this fraction of 2/(1+g)",
                                  lambda x: 0 < x < 1, "in (0, 1)")  # fmt: skip
    posture_kp: float = option(25.0, "null-space posture stiffness [1/s^2]", positive, "> 0")
    posture_kd: float = option(10.0, "null-space posture damping [1/s]", positive, "> 0")
    log_every: int = option(10, "keep one log row every this many steps (10: 100 Hz)",
                            lambda x: x >= 1, ">= 1")  # fmt: skip
    seed: int = option(0, "seed of the plant deviations and sensor noise", lambda x: x >= 0, ">= 0")
    max_steps: int = option(2_000_000, "largest duration/dt of a run (time and memory bound)",
                            lambda x: x >= 1, ">= 1")  # fmt: skip

    def __post_init__(self) -> None:
        for axis in ("position", "orientation"):
            if getattr(self, f"rho_inf_{axis}") >= getattr(self, f"rho0_{axis}"):
                raise ConfigurationError(
                    f"rho_inf_{axis}: must be < rho0_{axis} = {getattr(self, f'rho0_{axis}')}"
                )
        check_run_size(self.duration, self.dt, self.max_steps)
        if self.internal_wrench and self.squeeze:
            raise ConfigurationError(
                "squeeze, internal_wrench: give one internal-force setpoint, not both"
            )
        # the bases carry the box: its path must be within their speed (a youBot: 0.8 m/s);
        # each segment goes (travel_x/2, +-travel_y) in the plane
        speed = _MIN_JERK_PEAK * math.hypot(0.5 * self.travel_x, self.travel_y) / self.segment
        if speed > YOUBOT_BASE_SPEED:
            raise ConfigurationError(
                f"travel_x, travel_y, segment: the path needs {speed:.2f} m/s of the bases, a"
                f" youBot's reaches {YOUBOT_BASE_SPEED} m/s; shorten the travel or lengthen"
                " segment"
            )

    @property
    def c_follower(self) -> float:
        """``c_f = 1 - c_l``."""
        return 1.0 - self.c_leader


#: The settings a follower's controller is built from, its offline constants: the period, the
#: box and its grasps, the impedance gains and shares, the squeeze, its estimator (the proposed
#: one's and the baseline's), wrench filter and posture. Not the leader's path (``hold``,
#: ``travel_x``, ``travel_y``, ``turn``, ``lift``, ``segment``), nor the run's settings
#: (``duration``, the plant's deviations and noise, logging, seed).
FOLLOWER_CONSTANTS = (
    "dt", "box_mass", "box_x", "box_y", "box_z", "c_leader",
    "D_position", "K_position", "D_orientation", "K_orientation",
    "k", "rho0_position", "rho_inf_position", "rho0_orientation", "rho_inf_orientation", "s",
    "baseline_a", "baseline_b", "squeeze", "internal_wrench", "filter_margin", "posture_kp",
    "posture_kd",
)  # fmt: skip


def follower_constants(cfg: Youbots3DConfig) -> dict:
    """``cfg``'s :data:`FOLLOWER_CONSTANTS`: all a follower's process is handed."""
    return {name: getattr(cfg, name) for name in FOLLOWER_CONSTANTS}


#: The leader's path: what the leader knows beyond the followers' constants.
LEADER_PATH = ("hold", "travel_x", "travel_y", "turn", "lift", "segment")


def controller_settings(cfg: Youbots3DConfig, index: int) -> dict:
    """The settings robot ``index``'s controller is built from (:func:`build_controller`): a
    follower's offline constants, and for the leader its path too. What a robot process
    presents to the plant server before the first step."""
    names = FOLLOWER_CONSTANTS + (LEADER_PATH if index == 0 else ())
    return {name: getattr(cfg, name) for name in names}


GRIPPER_TILT = 0.4  # rad from vertical, towards the box
#: arm joints 1-5 at the start: pitch sum pi - GRIPPER_TILT, joint 4 well inside its +-1.78 rad
ARM_POSTURE = (0.0, 0.45, 1.25, 1.04, 0.0)


def _arm_reach() -> tuple[float, float]:
    """Where the youBot's grasp point is at ARM_POSTURE: (ahead of the base centre, height) [m]."""
    robot = load_robot("youbot")
    q = np.zeros(robot.nq)
    q[3:] = ARM_POSTURE
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    x, _, z = data.oMf[robot.grasp_frame].translation
    return float(x), float(z)


def _box_and_grasps(cfg) -> tuple[RigidObject, list[pin.SE3]]:
    """The box and the grasps ``T_oi`` (from the box keys only: a follower knows them)."""
    box = RigidObject.box(cfg.box_mass, (cfg.box_x, cfg.box_y, cfg.box_z))
    down = pin.exp3(np.array([0.0, np.pi - GRIPPER_TILT, 0.0]))
    edge = 0.5 * cfg.box_x - 0.03
    top = 0.5 * cfg.box_z
    grasp_leader = pin.SE3(down, np.array([-edge, 0.0, top]))
    grasp_follower = pin.SE3(pin.exp3(np.array([0.0, 0.0, np.pi])) @ down, np.array([edge, 0, top]))
    return box, [grasp_leader, grasp_follower]


def scenario_geometry(cfg: Youbots3DConfig):
    """The box, the grasps ``T_oi``, the robots' start guesses and the leader's trajectory."""
    box, grasps = _box_and_grasps(cfg)
    edge, top = -grasps[0].translation[0], grasps[0].translation[2]
    # place the box and each base so that ARM_POSTURE reaches the grasps (the IK barely moves)
    reach, grasp_height = _arm_reach()
    height = grasp_height - top  # of the box centre
    start = pin.SE3(np.eye(3), np.array([0.0, 0.0, height]))
    guess_leader = np.array([-edge - reach, 0.0, 0.0, *ARM_POSTURE])
    guess_follower = np.array([edge + reach, 0.0, np.pi, *ARM_POSTURE])
    middle = pin.SE3(
        pin.exp3(np.array([0.0, 0.0, cfg.turn])),
        np.array([0.5 * cfg.travel_x, cfg.travel_y, height + cfg.lift]),
    )
    end = pin.SE3(
        pin.exp3(np.array([0.0, 0.0, -0.5 * cfg.turn])),
        np.array([cfg.travel_x, 0.0, height]),
    )
    trajectory = MinimumJerkSE3([start, middle, end], [cfg.segment, cfg.segment], cfg.hold)
    return box, grasps, [guess_leader, guess_follower], trajectory


def squeeze_setpoint(grasps, squeeze: float) -> np.ndarray:
    """The internal-force setpoint ``F_hat`` (6N,) of a squeeze: on each hand a force of
    ``squeeze`` [N] along the line from the grasps' centroid to its grasp, pointing away from
    the object (the ``F_i`` convention: the object pushes each hand outwards, each hand pushes
    the object towards its centre), in object axes."""
    F_hat = np.zeros((len(grasps), 6))
    F_hat[:, :3] = squeeze * pad_normals(grasps)
    return F_hat.ravel()


def team_constants(cfg: Youbots3DConfig) -> TeamConstants:
    """The offline constants of the scenario: box, grasps, gains, shares and the internal-force
    setpoint (``internal_wrench``, or else the ``squeeze``)."""
    box, grasps = _box_and_grasps(cfg)
    D = [cfg.D_position] * 3 + [cfg.D_orientation] * 3
    K = [cfg.K_position] * 3 + [cfg.K_orientation] * 3
    return TeamConstants(
        box, grasps, D=D, K=K, c=[cfg.c_leader, cfg.c_follower],
        internal_wrench=np.array(cfg.internal_wrench) if cfg.internal_wrench
        else squeeze_setpoint(grasps, cfg.squeeze),
    )  # fmt: skip


@dataclass
class Youbots3DRun:
    """One run: its log, the plant it ran on, the leader's trajectory and its metrics."""

    name: str
    log: ClosedChainLog
    plant: Plant
    trajectory: MinimumJerkSE3
    metrics: dict

    def estimation_errors(self):
        """``x_dl (-) x_df`` (K, 6): position [m] and rotation vector [rad], world axes."""
        return estimation_errors(self.log, self.trajectory, 1)

    def tracking_errors(self):
        """``x_o (-) x_dl`` (K, 6)."""
        return self.log.errors[:, 0]


def _metrics(cfg: Youbots3DConfig, run: Youbots3DRun, sensing: str) -> dict:
    log = run.log
    m = run_metrics(log, run.trajectory, leader=0)
    del m["followers"]  # one follower: its figures are the top-level ones
    peak = m.pop("peak_wrench")
    m.update(
        {
            "tracking_bound_position": (cfg.c_follower + 1.0) / 3.0 * cfg.rho_inf_position,
            "peak_wrench_leader": peak[0],
            "peak_wrench_follower": peak[1],
            "sensing": {
                "mode": sensing,
                "loop_gain": [None if g is None else float(g) for g in log.loop_gains],
                "filters": [repr(f) for f in log.filters],
                "filter_alpha": [getattr(f, "alpha", None) for f in log.filters],
            },
        }
    )
    return m


@dataclass
class Youbots3DSetup:
    """Everything a run needs, before it runs: the plant in its initial state, the two
    controllers (on the robot models they believe), the wrist sensors and the sensing mode."""

    plant: Plant
    controllers: list
    sensors: list[WristSensor]
    trajectory: MinimumJerkSE3
    sensing: str


def build_controller(
    cfg: Youbots3DConfig, name: str, index: int, safety: SafetyLimits | None = None, delay: int = 1
):
    """Robot ``index``'s controller for one of :data:`RUNS`, from the offline constants only
    (what a robot's own computer builds: no plant, no other robot's model). A follower reads
    only the settings :data:`FOLLOWER_CONSTANTS` of ``cfg`` (the ``explicit`` run's is told the
    path too: it is the run that communicates).

    Args:
        cfg: the settings. name: the run. index: 0 (the leader) or 1 (the follower).
        safety: the controller's limits. delay: its reading's age in samples (sampled runs).
    """
    if name not in RUNS:
        raise ConfigurationError(f"run must be one of {RUNS}, got {name!r}")
    if index not in (0, 1):
        raise ConfigurationError(f"index must be 0 (leader) or 1 (follower), got {index!r}")
    estimator_kind, _ = RUN_GRID[name]
    team = team_constants(cfg)
    options = {"period": cfg.dt, "safety": safety}
    if name == "ideal":
        options["sensing"] = "instantaneous"
    else:
        options.update(filter_margin=cfg.filter_margin, delay=delay)
    posture = ObjectFollowingPosture(cfg.posture_kp, cfg.posture_kd)
    if index == 0:
        trajectory = scenario_geometry(cfg)[3]
        return LeaderController(load_robot("youbot", "leader/"), team, 0, trajectory, posture,
                                **options)  # fmt: skip
    perf = ExponentialPerformance(
        [cfg.rho0_position] * 3 + [cfg.rho0_orientation] * 3,
        [cfg.rho_inf_position] * 3 + [cfg.rho_inf_orientation] * 3,
        cfg.s,
    )
    if estimator_kind == "proposed":
        estimator = PrescribedPerformanceEstimator(perf, cfg.k, c=cfg.c_follower, n_robots=2)
    elif estimator_kind == "baseline":
        estimator = KosugeBaseline(cfg.baseline_a, cfg.baseline_b)
    else:  # told the leader's path: the run that communicates, for comparison
        estimator = ExplicitReference(scenario_geometry(cfg)[3])
    return FollowerController(
        load_robot("youbot", "follower/"),
        team,
        1,
        estimator,
        posture,
        allow_communication=estimator_kind == "explicit",
        **options,
    )


def build(
    cfg: Youbots3DConfig,
    name: str,
    safety: SafetyLimits | None = None,
    plant: str = "pinocchio",
    delay: int = 1,
    **plant_options,
) -> Youbots3DSetup:
    """Build the plant, controllers and sensors of one of :data:`RUNS`.

    Args:
        cfg: the settings. name: the run.
        safety: the controllers' limits (default :class:`~coopctrl.safety.SafetyLimits()`).
        plant: the engine (:data:`~coopctrl.sim.engines.ENGINES`).
        delay: the age in samples of the wrist readings the controllers are told (sampled runs).
        plant_options: the engine's own options (e.g. ``compliance`` for MuJoCo).
    """
    if name not in RUNS:
        raise ConfigurationError(f"run must be one of {RUNS}, got {name!r}")
    box, grasps, guesses, trajectory = scenario_geometry(cfg)
    rng = np.random.default_rng(cfg.seed)
    _, model_kind = RUN_GRID[name]
    believed = [load_robot("youbot", "leader/"), load_robot("youbot", "follower/")]
    if model_kind == "deviated":
        plant_robots = [perturbed(r, cfg.deviation, rng) for r in believed]
        plant_box = perturbed_object(box, cfg.deviation, rng)
        noise = (cfg.force_noise,) * 3 + (cfg.torque_noise,) * 3
        sensors = [WristSensor(noise_std=noise, seed=cfg.seed + 1 + i) for i in range(2)]
    else:
        plant_robots = [load_robot("youbot", "leader/"), load_robot("youbot", "follower/")]
        plant_box = box
        sensors = [WristSensor(), WristSensor()]
    engine = plant
    plant = make_plant(engine, plant_robots, plant_box, grasps, cfg.dt, **plant_options)
    internal = team_constants(cfg).internal_wrench_object_frame().reshape(2, 6)
    plant.initial_state(trajectory.pose(0.0), guesses, [cfg.c_leader, cfg.c_follower], internal)
    plant.check_hold_efforts()  # a start no robot can hold is bad input, on every engine
    sensing = "ideal" if name == "ideal" else "sampled"
    controllers = [build_controller(cfg, name, i, safety, delay) for i in range(2)]
    return Youbots3DSetup(plant, controllers, sensors, trajectory, sensing)


def follower_sampled_loop(cfg: Youbots3DConfig, delay: int = 1):
    """The follower's sampled loop at the start (readings ``delay`` samples old), as it builds
    it at its first step (:meth:`~coopctrl.controllers.FollowerController.sampled_loop`)."""
    setup = build(cfg, "exact", delay=delay)
    follower = setup.controllers[1]
    follower.prepare(0.0, *setup.plant.robot_state(1))
    follower.design_wrench_filter()
    return follower.sampled_loop()


def check_gain(cfg: Youbots3DConfig, delay: int = 1) -> None:
    """Refuse, before anything runs, a ``k`` the follower would refuse at its first step with
    readings ``delay`` samples old (:meth:`PrescribedPerformanceEstimator.check_loop`).

    Raises:
        ConfigurationError: naming ``k`` and the largest accepted gain.
    """
    setup = build(cfg, "exact")
    setup.controllers[1].estimator.check_loop(follower_sampled_loop(cfg, delay))


def run_one(
    cfg: Youbots3DConfig,
    name: str,
    progress=None,
    plant: str = "pinocchio",
    observer=None,
    delay: int = 1,
    **plant_options,
) -> Youbots3DRun:
    """Build and run one of :data:`RUNS` on the engine ``plant`` with readings ``delay``
    samples old (``observer``: see :func:`~coopctrl.sim.runner.run_closed_chain`)."""
    setup = build(cfg, name, plant=plant, delay=delay, **plant_options)
    try:
        log = run_closed_chain(
            setup.plant,
            setup.controllers,
            cfg.duration,
            setup.sensors,
            progress=progress,
            record_every=cfg.log_every,
            observer=observer,
            delays=[delay, delay],
        )
    except CoopCtrlError as exc:  # which run, on which engine
        exc.args = (f"run {name!r} on {setup.plant.engine}: {exc}",)
        raise
    run = Youbots3DRun(name, log, setup.plant, setup.trajectory, {})
    run.metrics = _metrics(cfg, run, setup.sensing)
    return run


@dataclass
class Youbots3DStudy:
    """The runs of the scenario and its configuration."""

    config: Youbots3DConfig
    runs: dict[str, Youbots3DRun]
    wall_time_s: float

    def metrics(self) -> dict:
        """``{"runs": {name: metrics}, "config": ...}``."""
        return {
            "runs": {name: run.metrics for name, run in self.runs.items()},
            "config": dataclasses.asdict(self.config),
            "wall_time_s": self.wall_time_s,
        }

    def write(self, out_dir: str | Path, animation: bool = True, record: int | None = None):
        """Write ``metrics.json``, the figures and (from the ``exact`` run, or the first)
        ``animation.html`` into ``out_dir``; with ``record`` (every how many log rows) each run
        as a recording ``<run>.mcap`` (:mod:`coopctrl.sim.recording`), with a Foxglove layout for
        them (``foxglove_layout.json``)."""
        from ..viz.figures import close_figure, youbots_3d_figures

        out = Path(out_dir)
        written = [_io.write_json(out / "metrics.json", self.metrics())]
        if record is not None:
            for name, run in self.runs.items():
                path = out / f"{name}.mcap"
                written.append(record_run(path, run, run.metrics, self.config, record))
            first = next(iter(self.runs.values()))
            written.append(write_foxglove_layout(out, first.plant))
        for filename, fig in youbots_3d_figures(self).items():
            written.append(_io.write_figure(out / filename, fig))
            close_figure(fig)
        if animation:
            from ..viz.meshcat_view import write_animation_html

            run = self.runs.get("exact") or next(iter(self.runs.values()))
            model, visual_model = run.plant.scene()
            written.append(
                write_animation_html(
                    out / "animation.html", model, visual_model, run.log.t, run.log.q
                )
            )
        return written

    def summary_table(self) -> str:
        """One row per run."""
        cols = [
            ("max_abs_xi", "max|e/rho|", "{:10.3f}"),
            ("estimation_error_final_position", "est.pos[m]", "{:10.2e}"),
            ("estimation_error_final_orientation", "est.rot[rad]", "{:12.2e}"),
            ("tracking_error_final_position", "track.pos[m]", "{:12.2e}"),
            ("constraint_error_max", "grasp.err[m]", "{:12.2e}"),
            ("peak_effort_ratio", "effort", "{:6.2f}"),
            ("saturated_samples", "saturated", "{:9d}"),
            ("realtime_factor", "x realtime", "{:10.2f}"),
        ]
        return metrics_table({n: r.metrics for n, r in self.runs.items()}, cols, 18)


def run_youbots_3d(
    config: Youbots3DConfig | None = None,
    runs=RUNS,
    progress=None,
    plant: str = "pinocchio",
    observer=None,
    **plant_options,
) -> Youbots3DStudy:
    """Run the scenario.

    Args:
        config: the settings (defaults when ``None``).
        runs: which of :data:`RUNS` to run.
        progress: optional ``progress(run_name, fraction)``.
        plant: the engine (:data:`~coopctrl.sim.engines.ENGINES`); plant_options its options.
        observer: called at every logged row of every run (a live view).
    """
    cfg = config or Youbots3DConfig()
    start = time.perf_counter()
    out = {}
    for name in runs:
        cb = None if progress is None else (lambda f, n=name: progress(n, f))
        out[name] = run_one(cfg, name, cb, plant, observer, **plant_options)
    return Youbots3DStudy(cfg, out, time.perf_counter() - start)
