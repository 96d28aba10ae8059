"""Your own team in one TOML file: robots (any URDF, example-robot-data arm or shipped robot, on
a fixed or a holonomic base), the object, the grasps, the leader's path, gains and estimator.

``coopctrl simulate --team FILE`` runs it (:func:`run_team_file`), ``coopctrl design`` designs
its estimator (``scenario = "team-file"``) and ``coopctrl team-processes team-file`` runs it
as one process per robot (a follower's given the file without its path,
:meth:`TeamFile.constants_values`); the API reads it with :func:`read_team_file`. Every key,
its default and its meaning is in :data:`TEAM_FILE_KEYS` (what ``coopctrl simulate --help``
prints). A file is checked whole before anything runs: an
unknown or missing key, a file or frame that is not there, a joint a robot cannot have, a grasp
the robot cannot reach, a start it cannot hold or two bases that overlap is one error naming
the robot and the key.

Positions are in metres, angles in radians, poses ``{ position = [x, y, z], rpy = [roll,
pitch, yaw] }`` (``R = Rz(yaw) Ry(pitch) Rx(roll)``), both optional (zero).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..config import read_config_file, tables_toml
from ..controllers import FollowerController, LeaderController
from ..errors import ConfigurationError, CoopCtrlError
from ..estimation import ExponentialPerformance, PrescribedPerformanceEstimator
from ..ik import solve_grasp_ik
from ..null_space import ObjectFollowingPosture
from ..object import RigidObject, perturbed_object
from ..robot import MobileManipulator
from ..robots import (
    _SHIPPED_FOOTPRINTS,
    ARM_BASE,
    ROBOT_NAMES,
    FixedBase,
    _base_footprint,
    _footprints_overlap,
    example_robot_urdf,
    load_robot,
    perturbed,
    robot_from_urdf,
)
from ..sim.engines import make_plant
from ..sim.plant import MAX_DT
from ..sim.runner import run_closed_chain
from ..team import TeamConstants, grasp_frame_inertia
from ..trajectory import MinimumJerkSE3

__all__ = [
    "TEAM_FILE_KEYS",
    "REQUIRED_KEYS",
    "RobotEntry",
    "TeamFile",
    "read_team_file",
    "REQUIRED_TABLES",
    "run_team_file",
    "team_run",
    "describe_team_file",
]

#: Every key of a team file: ``{table: {key: (default, meaning)}}``, the default ``None`` for
#: a key without one (required where :data:`REQUIRED_KEYS` says so, else as its meaning says);
#: ``robot`` is the ``[[robot]]`` array's table (one per robot).
TEAM_FILE_KEYS = {
    "run": {
        "duration": (10.0, "simulated time [s]"),
        "dt": (1e-3, f"plant step and control period [s], in (0, {MAX_DT}]"),
        "sensing": ("sampled", "'sampled' (readings one sample late, filtered) or 'ideal'"),
    },
    "object": {
        "mass": (None, "mass [kg]"),
        "size": (None, "a uniform box's sides [m] (x, y, z); or inertia"),
        "inertia": (
            None,
            "the inertia about the centre of mass [kg m^2]: 3 principal moments"
            " or a 3 x 3 matrix; or size",
        ),
        "start": ({}, "its centre-of-mass frame in the world at the start (a pose)"),
    },
    "path": {
        "hold": (1.0, "still at the start before moving [s]"),
        "waypoints": (
            None,
            "the leader's goals after the start: [{ position, rpy, duration"
            " [s] }, ...] (minimum-jerk segments)",
        ),
    },
    "gains": {
        "D": ([20.0] * 3 + [40.0] * 3, "impedance damping (17), 6 values [1/s]"),
        "K": ([100.0] * 3 + [400.0] * 3, "impedance stiffness (17), 6 values [1/s^2]"),
    },
    "estimator": {
        "k": (2.0, "the followers' gain k of (22)"),
        "rho0": (0.5, "rho(0) on every axis [m, rad], or of position [m] and orientation [rad]"),
        "rho_inf": ([0.01, 0.02], "rho_inf of position [m] and orientation [rad]"),
        "s": (1.0, "convergence rate of rho(t) [1/s]"),
        "filter_margin": (0.85, "each wrench filter at this fraction of its stable edge"),
    },
    "robot": {
        "name": (None, "its name, and the prefix 'name/' of its joints and frames"),
        "robot": (
            None,
            "a shipped robot (" + ", ".join(ROBOT_NAMES) + ") or an"
            " example-robot-data name (xarm7, ur10, z1, ...); or urdf",
        ),
        "urdf": (None, "a URDF file (relative to the team file); or robot"),
        "package_dirs": ([], "folders where the URDF's package:// meshes are"),
        "tool_frame": (None, "the URDF's frame at the tool (not for a shipped robot)"),
        "grasp_offset": ({}, "the grasp frame in the tool frame (a pose)"),
        "grasp": (
            None,
            "the grasp frame in the object's frame (a pose): where it holds it; or q_start",
        ),
        "q_start": (
            {},
            "{ joint = position }: its configuration at the start, its hand on the object;"
            " without grasp, the grasp is found from it (the grasp frame there, in the"
            " object's start frame)",
        ),
        "base": (
            "fixed",
            "'fixed' (bolted at base_pose) or 'holonomic' (planar x, y, yaw"
            " joints; shipped robots are)",
        ),
        "base_pose": ({}, "a fixed base's root link in the world (a pose)"),
        "base_start": (None, "a holonomic base's [x, y, yaw] at the start (where it stands)"),
        "footprint": (
            None,
            "its base's box [length, width] [m], centred on the base and turned with it, that"
            " no other robot's may overlap (a holonomic base's default: its platform's; a"
            " fixed base is checked only when given)",
        ),
        "locked_joints": ([], "joints held at their q_home value (fingers, a torso)"),
        "effort_limits": ({}, "{ joint = limit } [N, N m], where the URDF has none"),
        "velocity_limits": ({}, "{ joint = limit } [m/s, rad/s], likewise"),
        "q_home": ({}, "{ joint = position }: the posture the grasp IK starts from"),
        "visuals": ("urdf", "'urdf' meshes, 'capsules' or 'none'"),
        "role": ("follower", "'leader' (exactly one: it knows the path) or 'follower'"),
        "c": (None, "its load share (16); all or none given (none: equal shares)"),
    },
}
#: The keys a table must have.
REQUIRED_KEYS = {"object": ("mass",), "path": ("waypoints",), "robot": ("name",)}
#: The tables a team file must have.
REQUIRED_TABLES = ("object", "path", "robot")
_POSE_KEYS = ("position", "rpy")


class _Where:
    """Where in the file a value is: says it in every error."""

    def __init__(self, file: Path) -> None:
        self.file = file

    def error(self, where: str, what: str) -> ConfigurationError:
        return ConfigurationError(f"{self.file.name}: {where}: {what}")

    def table(self, value, where: str, known, required=()) -> dict:
        if not isinstance(value, dict):
            raise self.error(where, f"a table expected, got {value!r}")
        for key in value:
            if key not in known:
                raise self.error(where, f"unknown key {key!r} (known: {', '.join(known)})")
        for key in required:
            if key not in value:
                raise self.error(f"{where}.{key}", "required")
        return value

    def number(self, value, where: str, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(where, f"a number expected, got {value!r}")
        if not math.isfinite(value) or (positive and value <= 0):
            raise self.error(
                where, f"{'> 0 and ' if positive else ''}finite expected, got {value!r}"
            )
        return float(value)

    def vector(self, value, where: str, n: int, positive: bool = False) -> np.ndarray:
        if not isinstance(value, list) or len(value) != n:
            raise self.error(where, f"{n} numbers expected, got {value!r}")
        return np.array([self.number(x, f"{where}[{i}]", positive) for i, x in enumerate(value)])

    def pose(self, value, where: str) -> pin.SE3:
        self.table(value, where, _POSE_KEYS)
        p = self.vector(value.get("position", [0.0] * 3), f"{where}.position", 3)
        rpy = self.vector(value.get("rpy", [0.0] * 3), f"{where}.rpy", 3)
        return pin.SE3(pin.rpy.rpyToMatrix(*rpy), p)

    def choice(self, value, where: str, allowed) -> str:
        if value not in allowed:
            raise self.error(
                where, f"one of {', '.join(map(repr, allowed))} expected, got {value!r}"
            )
        return value


@dataclass(frozen=True)
class RobotEntry:
    """One robot of a team file, checked: :meth:`build` makes its model (a fresh one per call:
    the plant and each controller hold their own)."""

    name: str
    source: str  # a shipped robot's name, or the URDF's path
    options: dict  # robot_from_urdf's keyword arguments (empty for a shipped robot)
    base_start: tuple | None
    grasp: pin.SE3 | None  # None until found from q_start (read_team_file)
    role: str
    c: float | None
    q_start: dict = dataclasses.field(default_factory=dict)  # {joint: position}, unprefixed
    footprint: tuple | None = None  # (length, width) [m]

    def build(self) -> MobileManipulator:
        """The robot's model, its prefix ``name/``."""
        if not self.options:
            robot = load_robot(self.source, f"{self.name}/")
            robot.name = self.name
            return robot
        return robot_from_urdf(self.source, prefix=f"{self.name}/", name=self.name, **self.options)

    @property
    def kind(self) -> str:
        """The shipped robot's name, or the URDF's file name without extension."""
        return Path(self.source).stem if self.options else self.source

    def start_guess(self, robot: MobileManipulator) -> np.ndarray:
        """The configuration the grasp IK starts from: ``q_home``, the base at ``base_start``,
        the joints of ``q_start`` at their positions."""
        q = robot.q_home.copy()
        if self.base_start is not None:
            q[:3] = self.base_start
        model = robot.model
        for joint, value in self.q_start.items():
            j = model.getJointId(f"{self.name}/{joint}")
            at = model.idx_qs[j]
            if model.nqs[j] == 2:  # a continuous joint: (cos, sin)
                q[at : at + 2] = (math.cos(value), math.sin(value))
            else:
                q[at] = value
        return q


@dataclass(frozen=True)
class TeamFile:
    """A team file, read and checked (:func:`read_team_file`); the leader is ``robots[0]``."""

    path: Path
    robots: tuple
    object: RigidObject
    start: pin.SE3
    trajectory: MinimumJerkSE3 | None  # None in a follower's file
    D: np.ndarray
    K: np.ndarray
    c: np.ndarray
    estimator: dict
    run: dict
    values: dict  # the file as read

    def offline_constants(self):
        """What every robot's computer computes from the file alone before the task (no plant,
        no message): the models the robots believe, their start configurations (each holding
        the object at ``start``: :func:`~coopctrl.ik.solve_grasp_ik`, a holonomic base standing
        at its ``base_start``) and the offline constants, each robot's task inertia at its
        start among them (:func:`~coopctrl.team.grasp_frame_inertia`).

        Returns:
            ``(believed, team, q_start)``.

        Raises:
            ConfigurationError: an unreachable grasp, naming the robot.
        """
        where = _Where(self.path)
        believed = [r.build() for r in self.robots]
        q_start = []
        for entry, robot in zip(self.robots, believed):
            held = (0, 1, 2) if entry.base_start is not None else ()  # the base stands there
            try:
                q_start.append(
                    solve_grasp_ik(
                        robot, self.start * entry.grasp, entry.start_guess(robot), held=held
                    )
                )
            except CoopCtrlError as exc:
                stand = " from its base_start" if held else ""
                raise where.error(
                    f"robot '{entry.name}'.grasp", f"not reached{stand}: {exc}"
                ) from None
        inertias = [grasp_frame_inertia(m, q) for m, q in zip(believed, q_start)]
        grasps = [r.grasp for r in self.robots]
        team = TeamConstants(
            self.object, grasps, D=self.D, K=self.K, c=self.c, task_inertias=inertias
        )
        return believed, team, q_start

    def setup(self, plant: str = "pinocchio", model_error: float = 0.0, rng=None):
        """The plant at the start (every robot holding the object at ``start``, at rest), the
        models the controllers believe, and the offline constants (:meth:`offline_constants`).

        Args:
            plant: the engine (:data:`~coopctrl.sim.engines.ENGINES`).
            model_error: the plant's every link mass and inertia, and the object's mass and
                inertia, each scaled by its own factor ``1 + u``, ``u`` uniform in ``+-`` this
                (:func:`~coopctrl.robots.perturbed`), drawn from ``rng``; the controllers
                believe the file's.
            rng: a ``numpy.random.Generator`` (with ``model_error``).

        Returns:
            ``(plant, believed, team)``.

        Raises:
            ConfigurationError: an unreachable grasp, a start a robot cannot hold, two bases
                that overlap (naming the robots).
        """
        where = _Where(self.path)
        believed, team, q_start = self.offline_constants()
        plant_robots = [r.build() for r in self.robots]
        body = self.object
        if model_error:
            plant_robots = [perturbed(r, model_error, rng) for r in plant_robots]
            body = perturbed_object(body, model_error, rng)
        grasps = [r.grasp for r in self.robots]
        sim = make_plant(plant, plant_robots, body, grasps, self.run["dt"])
        sim.initial_state(self.start, q_start, shares=self.c)  # the plant's IK starts there
        try:
            sim.check_hold_efforts()
        except CoopCtrlError as exc:
            raise where.error("object.start", f"{exc}") from None
        _check_footprints(where, self.robots, believed, sim)
        return sim, believed, team

    def controller(self, index: int, believed: MobileManipulator, team, delay: int = 1):
        """Robot ``index``'s controller (the leader's for 0, else a follower's), built from the
        offline constants and its own model only.

        Args:
            index: the robot (``robots[index]``). believed: its model. team: the offline
                constants (:meth:`offline_constants`). delay: its readings' age in samples
                (sampled sensing; a process team's robots are told theirs).

        Raises:
            ConfigurationError: the leader's controller from a follower's file (no path).
        """
        est, n = self.estimator, len(self.robots)
        options = {"period": self.run["dt"]}
        if self.run["sensing"] == "ideal":
            options["sensing"] = "instantaneous"
        else:
            options.update(filter_margin=est["filter_margin"], delay=delay)
        if index == 0:
            if self.trajectory is None:
                raise _Where(self.path).error(
                    "path", "the leader's controller needs the path (a follower's file has none)"
                )
            return LeaderController(
                believed, team, 0, self.trajectory, ObjectFollowingPosture(), **options
            )
        rho0 = [est["rho0"][0]] * 3 + [est["rho0"][1]] * 3
        rho_inf = [est["rho_inf"][0]] * 3 + [est["rho_inf"][1]] * 3
        perf = ExponentialPerformance(rho0, rho_inf, est["s"])
        estimator = PrescribedPerformanceEstimator(
            perf, est["k"], c=float(self.c[index]), n_robots=n
        )
        return FollowerController(
            believed, team, index, estimator, ObjectFollowingPosture(), **options
        )

    def controllers(self, believed, team) -> list:
        """The leader's and the followers' controllers (:meth:`controller`), each built from
        the offline constants and its own model only."""
        return [self.controller(i, m, team) for i, m in enumerate(believed)]

    def constants_values(self, index: int) -> dict:
        """What robot ``index``'s controller is built from, as the file's values: a follower's
        offline constants (the file without ``[path]`` or ``run.duration``: no follower is told
        the leader's path), the leader's with ``[path]``; the URDFs and ``package_dirs`` as
        absolute paths (what a follower's process is handed, :func:`read_team_file` with
        ``follower=True`` reads it back)."""
        folder = self.path.resolve().parent
        out = {}
        for table, body in self.values.items():
            if table == "path" and index != 0:
                continue
            if table == "run":
                body = {k: v for k, v in body.items() if k != "duration"}
            if table == "robot":
                body = [_absolute(folder, entry) for entry in body]
            out[table] = body
        return out

    def replaced(self, *, run: dict | None = None, estimator: dict | None = None) -> TeamFile:
        """This team with some ``[run]`` or ``[estimator]`` keys replaced (in :attr:`values`
        too: what :meth:`toml` writes), e.g. the estimator a design chose."""
        values = {k: dict(v) if isinstance(v, dict) else v for k, v in self.values.items()}
        for table, given in (("run", run or {}), ("estimator", estimator or {})):
            unknown = sorted(set(given) - set(TEAM_FILE_KEYS[table]))
            if unknown:
                raise ConfigurationError(f"{table}: unknown key {unknown[0]!r}")
            if given:
                values[table] = {**values.get(table, {}), **_plain(given)}
        return dataclasses.replace(
            self,
            run={**self.run, **(run or {})},
            estimator={**self.estimator, **(estimator or {})},
            values=values,
        )

    def toml(self) -> str:
        """The team file's text (:attr:`values`), its URDFs and ``package_dirs`` as absolute
        paths: a file :func:`read_team_file` reads back to this team wherever it is written."""
        folder = self.path.resolve().parent
        values = dict(self.values)
        values["robot"] = [_absolute(folder, entry) for entry in self.values["robot"]]
        return tables_toml(values)

    def settings(self, index: int) -> dict:
        """:meth:`constants_values` flat, a key a value (``"robot[1].grasp.rpy"``): what a
        robot's process presents to the plant server before the first step."""
        return dict(_flat(self.constants_values(index)))


def _plain(value):
    """A value as TOML takes it: tuples and arrays as lists, numpy scalars as Python's."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (tuple, list, np.ndarray)):
        return [_plain(x) for x in value]
    return value.item() if isinstance(value, np.generic) else value


def _absolute(folder: Path, entry) -> dict:
    """A ``[[robot]]`` table with its ``urdf`` and ``package_dirs`` made absolute."""
    if not isinstance(entry, dict):
        return entry
    entry = dict(entry)
    if isinstance(entry.get("urdf"), str):
        entry["urdf"] = str((folder / entry["urdf"]).resolve())
    if isinstance(entry.get("package_dirs"), list):
        entry["package_dirs"] = [str((folder / d).resolve()) for d in entry["package_dirs"]]
    return entry


def _flat(value, key: str = ""):
    """``(dotted key, value)`` pairs of nested tables and arrays of tables."""
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _flat(v, f"{key}.{k}" if key else k)
    elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        for i, v in enumerate(value):
            yield from _flat(v, f"{key}[{i}]")
    else:
        yield key, value


def _check_footprints(where: _Where, entries, robots, plant) -> None:
    """Refuse two bases whose boxes overlap at the start: a holonomic base's at the IK's
    configuration (its ``footprint``, else its platform's), a fixed base's at its
    ``base_pose`` when its ``footprint`` is given (a URDF does not say what an arm is bolted
    on)."""
    boxes = []
    for i, (entry, robot) in enumerate(zip(entries, robots)):
        if robot.has_planar_base:
            size = entry.footprint or (
                entry.options["base"].size[:2]
                if entry.options
                else _SHIPPED_FOOTPRINTS.get(entry.source, ARM_BASE.size[:2])
            )
            at, key = plant.robot_state(i)[0][:3], "base_start"
        elif entry.footprint is not None:
            pose = entry.options["base"].pose
            yaw = math.atan2(pose.rotation[1, 0], pose.rotation[0, 0])
            size, at, key = entry.footprint, np.array([*pose.translation[:2], yaw]), "base_pose"
        else:
            continue
        boxes.append((entry.name, key, _base_footprint(size, at)))
    for i, (name_a, key, a) in enumerate(boxes):
        for name_b, _, b in boxes[:i]:
            if _footprints_overlap(a, b):
                raise where.error(
                    f"robot '{name_a}'.{key}",
                    f"its base overlaps robot '{name_b}''s at the start; stand them apart",
                )


def describe_team_file() -> str:
    """Every key of a team file, its default and meaning (``--help``'s text)."""
    lines = []
    for table, keys in TEAM_FILE_KEYS.items():
        lines.append(
            f"[[{table}]] (one per robot, two or more)" if table == "robot" else f"[{table}]"
        )
        for key, (default, meaning) in keys.items():
            if key in REQUIRED_KEYS.get(table, ()):
                shown = "required"
            else:
                shown = "no default" if default is None else f"default {default!r}"
            lines.append(f"  {key}: {meaning} ({shown})")
    return "\n".join(lines)


def _robot_entry(where: _Where, value, i: int, folder: Path) -> RobotEntry:
    known = TEAM_FILE_KEYS["robot"]
    name = value.get("name") if isinstance(value, dict) else None
    named = isinstance(name, str) and bool(name) and "/" not in name and name.isprintable()
    label = f"robot '{name}'" if named else f"robot[{i}]"
    where.table(value, label, known, REQUIRED_KEYS["robot"])
    if not named:
        raise where.error(f"{label}.name", f"a non-empty name without '/' expected, got {name!r}")
    if ("robot" in value) == ("urdf" in value):
        raise where.error(label, "give robot (a name) or urdf (a file), one of them")
    if ("grasp" in value) == ("q_start" in value):
        raise where.error(label, "give grasp (a pose) or q_start (the grasp found from it), one")
    grasp = where.pose(value["grasp"], f"{label}.grasp") if "grasp" in value else None
    q_start = value.get("q_start", {})
    if not isinstance(q_start, dict):
        raise where.error(
            f"{label}.q_start", f"a table {{ joint = position }} expected, got {q_start!r}"
        )
    for joint, position in q_start.items():
        where.number(position, f"{label}.q_start.{joint}")
    footprint = None
    if "footprint" in value:
        footprint = tuple(where.vector(value["footprint"], f"{label}.footprint", 2, True))
    role = where.choice(value.get("role", "follower"), f"{label}.role", ("leader", "follower"))
    c = None if "c" not in value else where.number(value["c"], f"{label}.c", positive=True)
    base = where.choice(value.get("base", "fixed"), f"{label}.base", ("fixed", "holonomic"))
    start = None
    if "base_start" in value:
        if base != "holonomic" and value.get("robot") not in ROBOT_NAMES:
            raise where.error(f"{label}.base_start", "only a holonomic base has one")
        start = tuple(where.vector(value["base_start"], f"{label}.base_start", 3))
    if value.get("robot") in ROBOT_NAMES:
        for key in value:
            if key not in ("name", "robot", "grasp", "q_start", "role", "c", "base_start",
                           "footprint"):  # fmt: skip
                raise where.error(f"{label}.{key}", f"not for a shipped robot ({value['robot']})")
        entry = RobotEntry(name, value["robot"], {}, start, grasp, role, c, q_start, footprint)
        _check_q_start(where, label, entry, entry.build())
        return entry
    if "tool_frame" not in value:
        raise where.error(f"{label}.tool_frame", "required")
    if base == "holonomic" and start is None:
        raise where.error(f"{label}.base_start", "required for a holonomic base")
    if base == "holonomic" and "base_pose" in value:
        raise where.error(f"{label}.base_pose", "a holonomic base stands at base_start")
    try:
        source = (
            str(example_robot_urdf(value["robot"]))
            if "robot" in value
            else str((folder / value["urdf"]).resolve())
        )
    except CoopCtrlError as exc:
        raise where.error(f"{label}.robot", str(exc)) from None
    for key in ("locked_joints", "package_dirs"):
        names = value.get(key, [])
        if not isinstance(names, list) or not all(isinstance(x, str) for x in names):
            raise where.error(f"{label}.{key}", f"a list of strings expected, got {names!r}")
    options = {
        "tool_frame": value["tool_frame"],
        "base": (
            FixedBase(where.pose(value.get("base_pose", {}), f"{label}.base_pose"))
            if base == "fixed"
            else ARM_BASE
        ),
        "grasp_offset": where.pose(value.get("grasp_offset", {}), f"{label}.grasp_offset"),
        "package_dirs": [str((folder / d).resolve()) for d in value.get("package_dirs", [])],
        "locked_joints": tuple(value.get("locked_joints", [])),
        "effort_limits": value.get("effort_limits", {}),
        "velocity_limits": value.get("velocity_limits", {}),
        "q_home": value.get("q_home", {}),
        "visuals": value.get("visuals", "urdf"),
    }
    entry = RobotEntry(name, source, options, start, grasp, role, c, q_start, footprint)
    try:
        robot = entry.build()  # every URDF-side check, now, naming the robot
    except CoopCtrlError as exc:
        raise where.error(label, str(exc)) from None
    _check_q_start(where, label, entry, robot)
    return entry


def _check_q_start(where: _Where, label: str, entry: RobotEntry, robot: MobileManipulator) -> None:
    """Refuse a ``q_start`` joint the robot's arm does not have (a holonomic base starts at
    ``base_start``), or a position outside its limits."""
    model = robot.model
    base = 3 if robot.has_planar_base else 0  # the planar base's x, y, yaw joints come first
    arm = [model.names[j].split("/", 1)[1] for j in range(1 + base, model.njoints)]
    for joint, value in entry.q_start.items():
        if joint not in arm:
            raise where.error(
                f"{label}.q_start.{joint}",
                f"no such joint of its arm ({', '.join(arm)}; a holonomic base's start is"
                " base_start)",
            )
        j = model.getJointId(f"{entry.name}/{joint}")
        if model.nqs[j] == 1:
            at = model.idx_qs[j]
            lo, hi = model.lowerPositionLimit[at], model.upperPositionLimit[at]
            if not lo <= value <= hi:
                raise where.error(
                    f"{label}.q_start.{joint}", f"{value!r} outside its limits [{lo:.4g}, {hi:.4g}]"
                )


def _grasp_from_start(entry: RobotEntry, start: pin.SE3) -> pin.SE3:
    """The grasp frame in the object's frame with the robot at its start configuration and the
    object at ``start``: ``T_oi = T_o^-1 T_i(q_start)``."""
    robot = entry.build()
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, entry.start_guess(robot))
    return start.actInv(data.oMf[robot.grasp_frame])


def _path(where: _Where, value, start: pin.SE3) -> MinimumJerkSE3:
    """The leader's path of a ``[path]`` table, from ``start``."""
    path_table = where.table(value, "path", TEAM_FILE_KEYS["path"], REQUIRED_KEYS["path"])
    hold = where.number(path_table.get("hold", 1.0), "path.hold")
    if hold < 0:
        raise where.error("path.hold", f">= 0 expected, got {hold!r}")
    waypoints, durations = [start], []
    points = path_table["waypoints"]
    if not isinstance(points, list) or not points:
        raise where.error("path.waypoints", "a list of at least one waypoint expected")
    for k, point in enumerate(points):
        label = f"path.waypoints[{k}]"
        where.table(point, label, (*_POSE_KEYS, "duration"), ("duration",))
        durations.append(where.number(point["duration"], f"{label}.duration", positive=True))
        waypoints.append(where.pose({p: point[p] for p in _POSE_KEYS if p in point}, label))
    return MinimumJerkSE3(waypoints, durations, hold)


def read_team_file(path, *, follower: bool = False) -> TeamFile:
    """Read and check a team file (module docstring; keys in :data:`TEAM_FILE_KEYS`).

    Args:
        path: the file.
        follower: a follower's file, its offline constants only
            (:meth:`TeamFile.constants_values`): no ``[path]`` (it is refused), and the
            :class:`TeamFile`'s ``trajectory`` is ``None``.

    Raises:
        ConfigurationError: one line naming the file, the robot (or table) and the key.
    """
    file = Path(path)
    where = _Where(file)
    values = read_config_file(file)
    tables = (*TEAM_FILE_KEYS,)
    where.table(values, "the file", tables, ("object", "robot") if follower else REQUIRED_TABLES)
    if follower and "path" in values:
        raise where.error(
            "path", "a follower is built from its offline constants only, not the leader's path"
        )
    run = {k: v[0] for k, v in TEAM_FILE_KEYS["run"].items()}
    run.update(where.table(values.get("run", {}), "run", TEAM_FILE_KEYS["run"]))
    run["duration"] = where.number(run["duration"], "run.duration", positive=True)
    run["dt"] = where.number(run["dt"], "run.dt", positive=True)
    if run["dt"] > MAX_DT:
        raise where.error("run.dt", f"in (0, {MAX_DT}] expected, got {run['dt']!r}")
    where.choice(run["sensing"], "run.sensing", ("sampled", "ideal"))
    obj = where.table(values["object"], "object", TEAM_FILE_KEYS["object"], REQUIRED_KEYS["object"])
    mass = where.number(obj["mass"], "object.mass", positive=True)
    if ("size" in obj) == ("inertia" in obj):
        raise where.error("object", "give size (a box) or inertia, one of them")
    if "size" in obj:
        size = where.vector(obj["size"], "object.size", 3, True)
    else:
        inertia = obj["inertia"]
        if isinstance(inertia, list) and inertia and isinstance(inertia[0], list):
            if len(inertia) != 3:
                raise where.error("object.inertia", f"3 rows expected, got {inertia!r}")
            moments = np.array([where.vector(row, "object.inertia", 3) for row in inertia])
        else:
            moments = where.vector(inertia, "object.inertia", 3, True)
    try:
        body = RigidObject.box(mass, size) if "size" in obj else RigidObject(mass, moments)
    except CoopCtrlError as exc:  # an inertia that is not positive definite
        raise where.error("object", str(exc)) from None
    start = where.pose(obj.get("start", {}), "object.start")
    trajectory = None if follower else _path(where, values["path"], start)
    gains = {k: v[0] for k, v in TEAM_FILE_KEYS["gains"].items()}
    gains.update(where.table(values.get("gains", {}), "gains", TEAM_FILE_KEYS["gains"]))
    D = where.vector(gains["D"], "gains.D", 6, positive=True)
    K = where.vector(gains["K"], "gains.K", 6, positive=True)
    est = {k: v[0] for k, v in TEAM_FILE_KEYS["estimator"].items()}
    est.update(where.table(values.get("estimator", {}), "estimator", TEAM_FILE_KEYS["estimator"]))
    for key in ("k", "s", "filter_margin"):
        est[key] = where.number(est[key], f"estimator.{key}", positive=True)
    if isinstance(est["rho0"], list):
        est["rho0"] = tuple(float(x) for x in where.vector(est["rho0"], "estimator.rho0", 2, True))
    else:
        est["rho0"] = (where.number(est["rho0"], "estimator.rho0", positive=True),) * 2
    est["rho_inf"] = tuple(where.vector(est["rho_inf"], "estimator.rho_inf", 2, True))
    if any(r >= r0 for r, r0 in zip(est["rho_inf"], est["rho0"])):
        raise where.error(
            "estimator.rho_inf",
            "below rho0 = [{:g}, {:g}] (each group's) expected".format(*est["rho0"]),
        )
    if est["filter_margin"] >= 1.0:
        raise where.error("estimator.filter_margin", "in (0, 1) expected")
    listed = values["robot"]
    if not isinstance(listed, list) or len(listed) < 2:
        raise where.error("robot", "at least two [[robot]] tables expected")
    folder = file.resolve().parent
    entries = [_robot_entry(where, value, i, folder) for i, value in enumerate(listed)]
    entries = [
        e if e.grasp is not None else dataclasses.replace(e, grasp=_grasp_from_start(e, start))
        for e in entries
    ]
    names = [e.name for e in entries]
    for i, name in enumerate(names):
        if name in names[:i]:
            raise where.error(f"robot[{i}].name", f"{name!r} is another robot's too")
    leaders = [e for e in entries if e.role == "leader"]
    if len(leaders) != 1:
        raise where.error("robot.role", f"exactly one leader expected, got {len(leaders)}")
    given = [e.c is not None for e in entries]
    if any(given) and not all(given):
        missing = next(e.name for e in entries if e.c is None)
        raise where.error(f"robot '{missing}'.c", "all robots' c or none expected")
    entries = leaders + [e for e in entries if e.role == "follower"]  # the leader first
    c = np.array([e.c for e in entries]) if all(given) else np.full(len(entries), 1 / len(entries))
    if abs(c.sum() - 1.0) > 1e-9:
        raise where.error("robot.c", f"the load shares must sum to 1, got {c.sum():.6g}")
    return TeamFile(file, tuple(entries), body, start, trajectory, D, K, c, est, run, values)


def run_team_file(team_file: TeamFile, plant: str = "pinocchio", progress=None, duration=None):
    """Simulate a team file's team on ``plant``.

    Returns:
        A :class:`~coopctrl.scenarios.teams.TeamRun` (its ``kinds`` are the robots' names).
    """
    wall = time.perf_counter()
    if team_file.trajectory is None:
        raise _Where(team_file.path).error("path", "required (a follower's file has none)")
    sim, believed, team = team_file.setup(plant)
    controllers = team_file.controllers(believed, team)
    seconds = team_file.run["duration"] if duration is None else float(duration)
    log = run_closed_chain(sim, controllers, seconds, progress=progress)
    return team_run(team_file, sim, log, seconds, time.perf_counter() - wall)


def team_run(team_file: TeamFile, plant, log, duration: float, wall_time_s: float):
    """A team file's run (:class:`~coopctrl.scenarios.teams.TeamRun`) with its metrics, from
    the log of its team on ``plant`` (in one process, :func:`run_team_file`, or as robot
    processes, :func:`~coopctrl.scenarios.processes.serve_plant`)."""
    from ..sim.metrics import run_metrics
    from .teams import TEAM_RUN_METRICS, TeamConfig, TeamRun

    m = run_metrics(log, team_file.trajectory, 0)
    names = tuple(r.name for r in team_file.robots)
    for f in m["followers"]:
        i = f["index"]
        f.update(name=names[i], robot=team_file.robots[i].kind, c=float(team_file.c[i]))
        f["sensor_faults"] = log.faults[i]["dropouts"] + log.faults[i]["spikes"]
    run, est = team_file.run, team_file.estimator
    config = TeamConfig(
        duration=duration,
        dt=run["dt"],
        hold=team_file.trajectory.start_time,
        k=est["k"],
        rho0_position=est["rho0"][0],
        rho0_orientation=est["rho0"][1],
        rho_inf_position=est["rho_inf"][0],
        rho_inf_orientation=est["rho_inf"][1],
        s=est["s"],
        filter_margin=est["filter_margin"],
        sensing=run["sensing"],
    )
    out = TeamRun(names, team_file.c, log, plant, team_file.trajectory, 0, {}, config)
    shares = out.load_shares_measured()  # over the hold (its first sample without one)
    out.metrics = {
        "team_file": str(team_file.path),
        "plant": m["plant"],
        "robots": [
            {"name": r.name, "robot": r.kind, "c": float(c)}
            for r, c in zip(team_file.robots, team_file.c)
        ],
        "leader": {"index": 0, "name": names[0], "c": float(team_file.c[0])},
        "followers": m["followers"],
        "load_share_measured": [float(x) for x in shares],
        "peak_wrench": m["peak_wrench"],  # each robot's, in robots' order [N]
        **{key: m[key] for key in TEAM_RUN_METRICS},
        "wall_time_s": wall_time_s,
        "config": team_file.values,
    }
    return out
