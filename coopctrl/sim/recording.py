"""Runs recorded as MCAP files of ROS 2 messages, which Foxglove, PlotJuggler, rerun and
``ros2 bag`` open, and read back into the arrays of a run's log.

A recording is one ``.mcap`` file of the ``ros2`` profile (rosbag2's default storage): ROS 2
standard messages where they exist, coopctrl's own (``coopctrl_msgs``, their definitions in
``coopctrl/msg/``) for what has none, stamped with the simulated time. Per robot, ``<ns>`` its
name prefix without the slash (``leader/`` gives ``leader``; ``robot<i>`` without a prefix):

* ``/<ns>/joint_states`` (``sensor_msgs/msg/JointState``): ``q`` [m, rad], ``v`` and the
  commanded torque as effort [N, N m];
* ``/<ns>/wrench/measured`` and ``/<ns>/wrench/true`` (``geometry_msgs/msg/WrenchStamped``): the
  wrist reading as the controller got it (NaN: a dropout) and the true grasp wrench;
* ``/<ns>/desired_pose`` (``geometry_msgs/msg/PoseStamped``): the leader's path ``x_dl``, a
  follower's estimate ``x_df``;
* ``/<ns>/controller_state`` (``coopctrl_msgs/msg/ControllerState``): the pose error, the
  desired pose exactly, ``e/rho``, ``rho``, the effort ratio, the sensor faults, the safe mode;
* ``/object/state`` (``coopctrl_msgs/msg/ObjectState``): the simulated time, the object's pose,
  twist and grasp error, exactly;
* ``/tf`` (``tf2_msgs/msg/TFMessage``): ``world -> object`` and ``world -> <ns>/base`` of
  holonomic bases; ``/tf_static``: ``object -> <ns>/grasp``.

Wrenches and twists are world axes (``frame_id`` ``world``). The metadata record ``coopctrl``
holds the robots (names, joints), the leader and the run's own numbers (engine, effort limits,
peak effort, saturation, faults, wall time); attachments hold the run's files (``metrics.json``,
its config, a design's certificate). :func:`load_run` gives back the log
(:class:`~coopctrl.sim.runner.ClosedChainLog`) bit for bit (a continuous joint's ``cos, sin``
excepted: its angle is recorded) and the leader's path at the recorded times, so that
:func:`~coopctrl.sim.metrics.run_metrics` recomputes a run's metrics from its recording.

Writing is vectorized (:mod:`coopctrl._cdr`, :mod:`coopctrl._mcap`): a run is recorded from its
log once it has ended, in a small fraction of the time it took to simulate (``benchmarks/
bench_recording.py``).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import pinocchio as pin

from .. import _io
from .._cdr import CdrLayout
from ..errors import ConfigurationError, DimensionError, RecordingError
from ..trajectory import SE3Trajectory
from .metrics import run_metrics
from .runner import ClosedChainLog, _Rows

__all__ = [
    "MESSAGE_DEFINITIONS",
    "foxglove_layout",
    "ROS_DISTRO",
    "RecordedPath",
    "RecordedRun",
    "Recorder",
    "RobotTopics",
    "load_run",
    "recording_topics",
    "write_recording",
]

#: The ROS 2 distribution whose standard message definitions a recording's schemas carry.
ROS_DISTRO = "jazzy"
#: coopctrl's own message types: name -> the ``.msg`` file shipped in ``coopctrl/msg/``.
MESSAGE_DEFINITIONS = {
    "coopctrl_msgs/msg/ControllerState": "ControllerState.msg",
    "coopctrl_msgs/msg/ObjectState": "ObjectState.msg",
}
_FORMAT = "coopctrl-run/1"
_QOS = (
    "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 0\n"
    "    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: 1\n"
    "  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions:"
    " false\n"
)
_QOS_STATIC = _QOS.replace("durability: 2", "durability: 1")  # transient local, as tf_static


@cache
def typestore():
    """rosbags' type store of :data:`ROS_DISTRO` with coopctrl's message types added."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(getattr(Stores, f"ROS2_{ROS_DISTRO.upper()}"))
    folder = Path(__file__).parent.parent / "msg"
    types = {}
    for name, filename in MESSAGE_DEFINITIONS.items():
        types.update(get_types_from_msg((folder / filename).read_text(), name))
    store.register(types)
    return store


# -- what a recording holds -----------------------------------------------------------------


@dataclass(frozen=True)
class RobotTopics:
    """What a recording says about one robot: the namespace of its topics and frames, its
    joints (one name per velocity coordinate: the JointState's names), its sizes.

    Attributes:
        namespace: ``<ns>`` of ``/<ns>/joint_states`` and of the frames ``<ns>/grasp``,
            ``<ns>/base``.
        joints: the joint names, one per velocity coordinate.
        nq, nv: the configuration's and the velocity's sizes.
        angles: ``(q index of cos, v index)`` of each continuous joint (its ``cos, sin`` are
            recorded as its angle).
        planar_base: whether ``q[:3]`` are a holonomic base's ``x, y, yaw`` (``/tf`` has
            ``world -> <ns>/base``).
    """

    namespace: str
    joints: list
    nq: int
    nv: int
    angles: list
    planar_base: bool

    @staticmethod
    def of(robot, index: int) -> RobotTopics:
        """A robot model's (:class:`~coopctrl.robot.MobileManipulator`; ``index`` its place in
        the team, for a name when it has no prefix).

        Raises:
            RecordingError: a joint a JointState cannot hold (neither one axis nor continuous).
        """
        if isinstance(robot, RobotTopics):
            return robot
        model = robot.model
        prefix = model.frames[robot.grasp_frame].name[: -len("grasp")]
        namespace = prefix.rstrip("/") or f"robot{index}"
        joints, angles = [], []
        for j in range(1, model.njoints):
            nq, nv = model.nqs[j], model.nvs[j]
            if (nq, nv) == (2, 1):
                angles.append((model.idx_qs[j], model.idx_vs[j]))
            elif nq != nv or nv != 1:
                raise RecordingError(
                    f"robot {index}: joint {model.names[j]!r} ({model.joints[j].shortname()})"
                    " has no JointState coordinates; record robots of one-axis joints"
                )
            joints.append(model.names[j])
        return RobotTopics(namespace, joints, model.nq, model.nv, angles, robot.has_planar_base)

    @staticmethod
    def on_a_line(namespace: str) -> RobotTopics:
        """A point-mass robot of the 1-D plant (:class:`~coopctrl.sim.line.LinePlant`): one
        prismatic joint ``<ns>/x`` along the world's x axis."""
        return RobotTopics(namespace, [f"{namespace}/x"], 1, 1, [], False)

    def positions(self, q: np.ndarray) -> np.ndarray:
        """Per-axis positions (K, nv) of configurations (K, nq) (a continuous joint's angle)."""
        if not self.angles:
            return q
        keep = np.ones(self.nq, bool)
        out = np.empty((q.shape[0], self.nv))
        for iq, _ in self.angles:
            keep[iq + 1] = False
        out[:] = q[:, keep]
        for iq, iv in self.angles:
            out[:, iv] = np.arctan2(q[:, iq + 1], q[:, iq])
        return out

    def configurations(self, positions: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`positions`."""
        if not self.angles:
            return positions
        keep = np.ones(self.nq, bool)
        for iq, _ in self.angles:
            keep[iq + 1] = False
        q = np.empty((positions.shape[0], self.nq))
        q[:, keep] = positions
        for iq, iv in self.angles:
            q[:, iq], q[:, iq + 1] = np.cos(positions[:, iv]), np.sin(positions[:, iv])
        return q


def _tf_layout(transforms: list[tuple[str, str]]) -> CdrLayout:
    layout = CdrLayout().count(len(transforms))
    for j, (parent, child) in enumerate(transforms):
        layout.header(f"t{j}_", parent).string(child).float64(f"t{j}_pose", 7)
    return layout


def _layouts(robots: list[RobotTopics]) -> dict[str, tuple[str, CdrLayout]]:
    """Every topic of a recording: topic -> (message type, layout), in publishing order."""
    out = {}
    for r in robots:
        ns = r.namespace
        out[f"/{ns}/joint_states"] = ("sensor_msgs/msg/JointState", CdrLayout().header("", "")
            .strings(r.joints).float64("q", r.nv, True).float64("v", r.nv, True)
            .float64("tau", r.nv, True))  # fmt: skip
        wrench = CdrLayout().header("", "world").float64("w", 6)
        for which in ("measured", "true"):
            out[f"/{ns}/wrench/{which}"] = ("geometry_msgs/msg/WrenchStamped", wrench)
        pose = CdrLayout().header("", "world").float64("pose", 7)
        out[f"/{ns}/desired_pose"] = ("geometry_msgs/msg/PoseStamped", pose)
        out[f"/{ns}/controller_state"] = ("coopctrl_msgs/msg/ControllerState", CdrLayout()
            .header("", "world").float64("error", 6).float64("p_d", 3).float64("R_d", 9)
            .float64("xi", 6).float64("rho", 6)
            .float64("effort", 1).uint32("faults").boolean("safe"))  # fmt: skip
    out["/object/state"] = ("coopctrl_msgs/msg/ObjectState", CdrLayout().header("", "world")
        .float64("time").float64("p", 3).float64("R", 9).float64("xd", 6)
        .float64("grasp_error"))  # fmt: skip
    moving = [("world", "object")] + [("world", f"{r.namespace}/base") for r in robots
                                      if r.planar_base]  # fmt: skip
    out["/tf"] = ("tf2_msgs/msg/TFMessage", _tf_layout(moving))
    return out


def _static_layout(robots: list[RobotTopics]) -> CdrLayout:
    return _tf_layout([("object", f"{r.namespace}/grasp") for r in robots])


def recording_topics(robots) -> dict[str, str]:
    """The topics a recording of these robots has: topic -> message type.

    Args:
        robots: the team's robot models (:class:`~coopctrl.robot.MobileManipulator`), in order.
    """
    infos = [RobotTopics.of(r, i) for i, r in enumerate(robots)]
    topics = {topic: kind for topic, (kind, _) in _layouts(infos).items()}
    topics["/tf_static"] = "tf2_msgs/msg/TFMessage"
    return topics


def _plot(title: str, series: list[tuple[str, str]]) -> dict:
    return {
        "title": title,
        "paths": [{"value": path, "label": label, "enabled": True,
                   "timestampMethod": "receiveTime"} for path, label in series],
        "showLegend": True, "legendDisplay": "floating", "showXAxisLabels": True,
        "showYAxisLabels": True, "isSynced": True, "xAxisVal": "timestamp",
    }  # fmt: skip


def foxglove_layout(robots, leader: int = 0) -> dict:
    """A Foxglove layout (import it in Foxglove: Layouts, Import from file) for recordings of
    these robots: the 3-D scene from TF (world frame), the leader's tracking error, every
    follower's ``e/rho`` and ``rho``, the true grasp forces and the effort ratios.

    Args:
        robots: the team's robot models, in order. leader: the leader's index.

    Returns:
        The layout, JSON-ready.
    """
    infos = [RobotTopics.of(r, i) for i, r in enumerate(robots)]
    lead = infos[leader].namespace
    followers = [r.namespace for i, r in enumerate(infos) if i != leader]
    every = [r.namespace for r in infos]
    axes = ("x [m]", "y [m]", "z [m]", "roll [rad]", "pitch [rad]", "yaw [rad]")
    tracking = [(f"/{lead}/controller_state.pose_error[{k}]", axes[k]) for k in range(3)]
    xi = [
        (f"/{ns}/controller_state.xi[{k}]", f"{ns} {axes[k].split()[0]}")
        for ns in followers
        for k in range(6)
    ]
    rho = [
        (f"/{ns}/controller_state.rho[{k}]", f"{ns} {axes[k]}") for ns in followers for k in (0, 3)
    ]
    force = [(f"/{ns}/wrench/true.wrench.force.z", ns) for ns in every]
    effort = [(f"/{ns}/controller_state.effort_ratio", ns) for ns in every]
    scene = {"followTf": "world", "followMode": "follow-pose", "topics": {"/tf": {"visible": True}}}
    panels = {
        "3D!scene": scene,
        "Plot!tracking": _plot(f"tracking error x_o (-) x_dl ({lead})", tracking),
        "Plot!xi": _plot("e/rho of the followers (|e/rho| < 1: Theorem 2)", xi),
        "Plot!rho": _plot("rho(t) of the followers [m, rad]", rho),
        "Plot!wrenches": _plot("true grasp force, vertical [N]", force),
        "Plot!effort": _plot("effort ratio max |tau_j|/limit_j", effort),
    }
    bottom = {"direction": "row", "first": "Plot!wrenches", "second": "Plot!effort"}
    column = {
        "direction": "column",
        "first": {"direction": "column", "first": "Plot!tracking", "second": "Plot!xi"},
        "second": {"direction": "column", "first": "Plot!rho", "second": bottom},
    }
    return {
        "configById": panels,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": {
            "direction": "row",
            "first": "3D!scene",
            "second": column,
            "splitPercentage": 40,
        },
    }


# -- rotations, many at once (the viewers' quaternions; the exact matrices travel too) ------


def _quaternions(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(x, y, z, w)`` (K, 4) of rotation matrices (K, 3, 3)."""
    d0, d1, d2 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    q = 0.5 * np.sqrt(np.maximum(0.0, np.stack(
        [1 + d0 - d1 - d2, 1 - d0 + d1 - d2, 1 - d0 - d1 + d2, 1 + d0 + d1 + d2], axis=1
    )))  # fmt: skip
    q[:, 0] = np.copysign(q[:, 0], R[:, 2, 1] - R[:, 1, 2])
    q[:, 1] = np.copysign(q[:, 1], R[:, 0, 2] - R[:, 2, 0])
    q[:, 2] = np.copysign(q[:, 2], R[:, 1, 0] - R[:, 0, 1])
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _exp3(w: np.ndarray) -> np.ndarray:
    """Rotation matrices (K, 3, 3) of rotation vectors (K, 3) (Rodrigues)."""
    theta = np.linalg.norm(w, axis=1)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    K = np.zeros((w.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


def _pose7(p: np.ndarray, R: np.ndarray) -> np.ndarray:
    return np.hstack([p, _quaternions(R)])


# -- writing --------------------------------------------------------------------------------


def _jsonable(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (tuple, list)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def _run_values(log) -> dict:
    """The log's run-level numbers (JSON floats keep every bit)."""
    return {
        "engine": log.engine,
        "wall_time_s": log.wall_time_s,
        "nq_robots": _jsonable(log.nq_robots),
        "joint_limits": _jsonable(list(log.joint_limits)),
        "effort_limits": _jsonable(log.effort_limits),
        "peak_effort_ratio": float(log.peak_effort_ratio),
        "saturated": int(log.saturated),
        "faults": log.faults,
        "loop_gains": [None if g is None else float(g) for g in log.loop_gains],
        "filters": [repr(f) for f in log.filters],
    }


def _check_options(every, compression) -> None:
    """Refuse a decimation or a compression a recording cannot be written with."""
    from .._mcap import COMPRESSIONS

    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise ConfigurationError(f"every must be an integer >= 1 (rows), got {every!r}")
    if compression not in COMPRESSIONS:
        raise ConfigurationError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")


def write_recording(
    path,
    log,
    robots,
    grasps,
    trajectory: SE3Trajectory | None = None,
    leader: int = 0,
    attachments: dict[str, bytes] | None = None,
    every: int = 1,
    compression: str = "zstd",
) -> Path:
    """Record a run's log as an MCAP file (written atomically: a temporary file, renamed).

    Args:
        path: the file to write (``.mcap``).
        log: the run's :class:`~coopctrl.sim.runner.ClosedChainLog`.
        robots: the plant's robot models, in the log's order (their names and joints), or
            their :class:`RobotTopics`.
        grasps: each robot's grasp ``pin.SE3`` in the object frame (``/tf_static``).
        trajectory: the leader's path ``x_dl(t)``: its pose at each row is recorded as the
            leader's desired pose (exactly what :func:`~coopctrl.sim.metrics.run_metrics`
            evaluates); without it the leader's desired pose is ``x_o (-) error``.
        leader: the leader's index.
        attachments: files to attach (name -> bytes: ``metrics.json``, a config).
        every: record every this many rows of the log (decimation; 1: every row).
        compression: the chunks' compression: ``zstd`` (default), ``lz4`` or ``none``.

    Returns:
        The path written.

    Raises:
        ConfigurationError: a bad ``every``, ``compression``, ``leader`` or robot count.
        RecordingError: a robot with joints a JointState cannot hold.
    """
    from .._mcap import RowWriter

    _check_options(every, compression)
    n = log.errors.shape[1]
    if len(robots) != n or len(grasps) != n:
        raise ConfigurationError(f"robots and grasps must have one entry per robot ({n})")
    if leader not in range(n):
        raise ConfigurationError(f"leader must be a robot index 0..{n - 1}, got {leader!r}")
    infos = [RobotTopics.of(r, i) for i, r in enumerate(robots)]
    rows = slice(None, None, int(every))  # views of the log's arrays
    t = log.t[rows]
    ns = np.round(t * 1e9).astype(np.int64)
    if ns.size and ns[0] < 0:
        raise ConfigurationError(f"log: a recording starts at t >= 0, got {t[0]!r}")
    stamp = {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}
    store = typestore()
    layouts = _layouts(infos)
    p_o, R_o = log.p_o[rows], log.R_o[rows]
    columns = {}
    q_off = v_off = 0
    for i, r in enumerate(infos):
        ns_ = r.namespace
        tau = log.tau[i][rows]
        columns[f"/{ns_}/joint_states"] = {
            **stamp, "q": r.positions(log.q[rows, q_off : q_off + r.nq]),
            "v": log.v[rows, v_off : v_off + r.nv], "tau": tau,
        }  # fmt: skip
        q_off, v_off = q_off + r.nq, v_off + r.nv
        columns[f"/{ns_}/wrench/measured"] = {**stamp, "w": log.wrench_read[rows, i]}
        columns[f"/{ns_}/wrench/true"] = {**stamp, "w": log.wrench_true[rows, i]}
        error = log.errors[rows, i]
        if i == leader and trajectory is not None:
            p_d, R_d = trajectory.poses(t)
        else:  # x_d = x_o (-) error: p_o - e_p, exp3(e_R)^T R_o
            p_d = p_o - error[:, :3]
            R_d = np.swapaxes(_exp3(error[:, 3:]), 1, 2) @ R_o
        columns[f"/{ns_}/desired_pose"] = {**stamp, "pose": _pose7(p_d, R_d)}
        limit = np.asarray(log.effort_limits[i], float)
        columns[f"/{ns_}/controller_state"] = {
            **stamp, "error": error, "xi": log.xi[rows, i], "rho": log.rho[rows, i],
            "effort": np.max(np.abs(tau) / limit, axis=1) if tau.size else 0.0,
            "faults": log.sensor_faults[rows, i], "safe": log.safe_mode[rows, i],
            "p_d": p_d, "R_d": R_d.reshape(-1, 9),
        }  # fmt: skip
    nq_all = log.q.shape[1]
    columns["/object/state"] = {
        **stamp, "time": t, "p": p_o, "R": R_o.reshape(-1, 9), "xd": log.xd_o[rows],
        "grasp_error": log.constraint_error[rows],
    }  # fmt: skip
    tf = {"t0_sec": stamp["sec"], "t0_nanosec": stamp["nanosec"],
          "t0_pose": log.q[rows, nq_all - 7 :]}  # fmt: skip
    q_off, j = 0, 1
    for r in infos:
        if r.planar_base:
            x, y, yaw = (log.q[rows, q_off + k] for k in range(3))
            z = np.zeros_like(x)
            tf.update({f"t{j}_sec": stamp["sec"], f"t{j}_nanosec": stamp["nanosec"],
                       f"t{j}_pose": np.stack([x, y, z, z, z, np.sin(yaw / 2), np.cos(yaw / 2)],
                                              axis=1)})  # fmt: skip
            j += 1
        q_off += r.nq
    columns["/tf"] = tf
    static = _static_layout(infos)
    static_columns = {}
    for j, g in enumerate(grasps):
        static_columns[f"t{j}_sec"], static_columns[f"t{j}_nanosec"] = (
            stamp["sec"][:1],
            stamp["nanosec"][:1],
        )
        static_columns[f"t{j}_pose"] = pin.SE3ToXYZQUAT(g)[None]
    run = {
        "format": _FORMAT,
        "ros_distro": ROS_DISTRO,
        "leader": leader,
        "every": int(every),
        "robots": [dataclasses.asdict(r) for r in infos],
        "run": _run_values(log),
    }

    def write(handle) -> None:
        from .. import __version__

        out = RowWriter(handle, f"coopctrl-{__version__}", compression)
        ids = {}
        for topic, (kind, _layout) in layouts.items():
            ids[topic] = out.channel(
                topic, kind, store.generate_msgdef(kind, ros_version=2)[0], _QOS
            )
        tf_type = "tf2_msgs/msg/TFMessage"
        static_id = out.channel(
            "/tf_static", tf_type, store.generate_msgdef(tf_type, ros_version=2)[0], _QOS_STATIC
        )
        if t.size:
            out.rows(ns[:1], [(static_id, static, static_columns)])
            out.rows(ns, [(ids[tp], layout, columns[tp]) for tp, (_, layout) in layouts.items()])
        out.metadata("coopctrl", {"run": json.dumps(run)})
        for name, data in (attachments or {}).items():
            out.attachment(name, _media_type(name), bytes(data))
        out.finish()

    return _io.write_stream(Path(path), write)


def _media_type(name: str) -> str:
    suffix = Path(name).suffix
    return {".json": "application/json", ".toml": "application/toml", ".md": "text/markdown",
            ".png": "image/png"}.get(suffix, "application/octet-stream")  # fmt: skip


class Recorder:
    """Record a loop of your own (a simulator's, a driver's) as :func:`write_recording` does,
    one :meth:`record` per step::

        with cc.Recorder("run.mcap", plant, trajectory=path) as rec:
            for k in range(steps):
                torques = [c.step(t, *plant.robot_state(i), readings[i]) for ...]
                rec.record(t, controllers, readings, torques)
                wrenches = plant.step(torques)

    The rows are kept in memory (what :func:`~coopctrl.sim.runner.run_closed_chain` keeps) and
    written when the block ends; a block that ends by an exception writes nothing.

    Args:
        path: the ``.mcap`` file to write.
        plant: the :class:`~coopctrl.sim.plant.Plant` the controllers run on (its state, its
            true wrenches, its robots and grasps).
        trajectory: the leader's path (its desired pose, exactly; see :func:`write_recording`).
        leader: the leader's index.
        every: write every this many rows (calls of :meth:`record`).
        compression: ``zstd``, ``lz4`` or ``none``.
        attachments: files to attach (name -> bytes).

    Raises:
        ConfigurationError: a bad ``every`` or ``compression`` (here, before the loop runs).
        RecordingError: a robot with joints a JointState cannot hold.
    """

    def __init__(self, path, plant, trajectory=None, leader: int = 0, every: int = 1,
                 compression: str = "zstd", attachments=None) -> None:  # fmt: skip
        self.path = Path(path)
        self.plant = plant
        self._options = dict(trajectory=trajectory, leader=leader, every=every,
                             compression=compression, attachments=attachments)  # fmt: skip
        _check_options(every, compression)  # bad options, and robots that cannot be recorded,
        for i, robot in enumerate(plant.robots):  # before the loop runs
            RobotTopics.of(robot, i)
        self._rows = _Rows(plant.n_robots)
        self._controllers = None

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if kind is None:
            self.close()

    def record(self, t: float, controllers, readings, torques) -> None:
        """One row at time ``t`` [s]: the plant's state (before its step), the readings each
        controller got (N, 6) [N, N m], world axes, and the torques they returned."""
        n = self.plant.n_robots
        if len(controllers) != n or len(torques) != n:
            raise ConfigurationError(f"controllers and torques must have one entry per robot ({n})")
        reads = np.array(readings, dtype=float)
        if reads.shape != (n, 6):
            raise DimensionError(f"readings must be one wrench (6,) per robot, ({n}, 6), got"
                                 f" shape {reads.shape}")  # fmt: skip
        self._rows.append(float(t), self.plant, controllers, reads,
                          self.plant.last_wrenches.copy(), [np.array(x) for x in torques],
                          self.plant.grasp_error())  # fmt: skip
        self._controllers = controllers

    @property
    def log(self):
        """The rows recorded so far, as a :class:`~coopctrl.sim.runner.ClosedChainLog`."""
        return self._rows.log(self.plant, self._controllers or [], 0.0)

    def close(self) -> Path:
        """Write the recording; returns its path."""
        plant = self.plant
        return write_recording(self.path, self.log, plant.robots, plant.grasps, **self._options)


# -- reading --------------------------------------------------------------------------------


class RecordedPath(SE3Trajectory):
    """The leader's desired poses at a recording's times, as a trajectory that
    :func:`~coopctrl.sim.metrics.run_metrics` evaluates (at those times only: a recording
    keeps poses, not the path between them; the twist and acceleration are NaN).

    Args:
        t: the recorded times (K,) [s], increasing. p: positions (K, 3) [m]. R: (K, 3, 3).
    """

    def __init__(self, t: np.ndarray, p: np.ndarray, R: np.ndarray) -> None:
        self.t, self.p, self.R = np.asarray(t), np.asarray(p), np.asarray(R)
        self._nan = np.full(6, np.nan)

    def evaluate(self, t: float):
        k = int(np.searchsorted(self.t, t))
        if k >= self.t.size or self.t[k] != t:
            raise RecordingError(f"the recording has no row at t = {t!r} s")
        return self.p[k].copy(), self.R[k].copy(), self._nan.copy(), self._nan.copy()


@dataclass
class RecordedRun:
    """A run read back from its recording (:func:`load_run`).

    Attributes:
        log: the run's :class:`~coopctrl.sim.runner.ClosedChainLog` (its ``filters`` are the
            filters' descriptions).
        trajectory: the leader's desired poses (:class:`RecordedPath`).
        leader: the leader's index.
        topics: topic -> message type.
        attachments: the run's files, name -> bytes.
    """

    log: object
    trajectory: RecordedPath
    leader: int
    topics: dict
    attachments: dict

    def metrics(self) -> dict:
        """:func:`~coopctrl.sim.metrics.run_metrics` of the recorded run."""
        return run_metrics(self.log, self.trajectory, leader=self.leader)


def load_run(path) -> RecordedRun:
    """Read a recording written by :func:`write_recording` (or a :class:`Recorder`).

    Args:
        path: the ``.mcap`` file.

    Returns:
        The run: its log, the leader's path at the recorded times, its attachments.

    Raises:
        RecordingError: naming the file, when it is not an MCAP file coopctrl wrote or a topic
            is missing or of another layout.
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"recording {str(path)!r}: no such file")
    data: dict[str, list[bytes]] = {}
    attachments, run = {}, None
    try:
        with path.open("rb") as handle:
            reader = make_reader(handle)
            for record in reader.iter_metadata():
                if record.name == "coopctrl":
                    run = json.loads(record.metadata["run"])
            for attachment in reader.iter_attachments():
                attachments[attachment.name] = bytes(attachment.data)
            for _, channel, message in reader.iter_messages(log_time_order=False):
                data.setdefault(channel.topic, []).append(message.data)
    except (McapError, OSError, ValueError, KeyError, EOFError) as exc:
        raise RecordingError(f"recording {str(path)!r}: not an MCAP file ({exc})") from None
    if run is None or run.get("format") != _FORMAT:
        raise RecordingError(f"recording {str(path)!r}: no coopctrl metadata ({_FORMAT})")
    infos = [RobotTopics(**{**r, "angles": [tuple(a) for a in r["angles"]]}) for r in run["robots"]]
    layouts = _layouts(infos)

    def topic(name: str) -> np.ndarray:
        _, layout = layouts[name]
        chunks = data.get(name)
        if not chunks:
            raise RecordingError(f"recording {str(path)!r}: no messages on {name}")
        raw = np.frombuffer(b"".join(chunks), np.uint8)
        if raw.size != len(chunks) * layout.size:
            raise RecordingError(f"recording {str(path)!r}: {name}: messages of another size")
        return layout.decode(raw.reshape(-1, layout.size), f"recording {str(path)!r}: {name}")

    obj = topic("/object/state")
    tf = topic("/tf")
    joints = [topic(f"/{r.namespace}/joint_states") for r in infos]
    states = [topic(f"/{r.namespace}/controller_state") for r in infos]
    wrench = {w: np.stack([topic(f"/{r.namespace}/wrench/{w}")["w"] for r in infos], axis=1)
              for w in ("measured", "true")}  # fmt: skip
    values = run["run"]
    leader = int(run["leader"])
    q_robots = [r.configurations(np.array(j["q"])) for r, j in zip(infos, joints)]
    log = ClosedChainLog(
        t=np.array(obj["time"]),
        q=np.hstack([*q_robots, np.array(tf["t0_pose"])]),
        p_o=np.array(obj["p"]),
        R_o=np.array(obj["R"]).reshape(-1, 3, 3),
        xd_o=np.array(obj["xd"]),
        wrench_true=wrench["true"],
        wrench_read=wrench["measured"],
        tau=[np.array(j["tau"]) for j in joints],
        errors=np.stack([s["error"] for s in states], axis=1),
        xi=np.stack([s["xi"] for s in states], axis=1),
        constraint_error=np.array(obj["grasp_error"]),
        v=np.hstack([np.array(j["v"]) for j in joints]),
        rho=np.stack([s["rho"] for s in states], axis=1),
        safe_mode=np.stack([s["safe"].astype(bool) for s in states], axis=1),
        sensor_faults=np.stack([s["faults"].astype(np.int64) for s in states], axis=1),
        loop_gains=values["loop_gains"],
        filters=values["filters"],
        wall_time_s=values["wall_time_s"],
        engine=values["engine"],
        nq_robots=values["nq_robots"],
        joint_limits=tuple(np.array(x, dtype=float) for x in values["joint_limits"]),
        effort_limits=[np.array(x, dtype=float) for x in values["effort_limits"]],
        peak_effort_ratio=values["peak_effort_ratio"],
        saturated=values["saturated"],
        faults=values["faults"],
    )
    lead = states[leader]
    path_ = RecordedPath(log.t, np.array(lead["p_d"]), np.array(lead["R_d"]).reshape(-1, 3, 3))
    topics = {name: kind for name, (kind, _) in layouts.items()}
    topics["/tf_static"] = "tf2_msgs/msg/TFMessage"
    return RecordedRun(log, path_, leader, topics, attachments)
