"""Robot models: the mobile manipulators coopctrl ships, and your own from a URDF.

* :func:`load_robot` ``(name, prefix="")``, the shipped robots of :data:`ROBOT_NAMES`:
  ``youbot``, the KUKA youBot of ``robots/youbot/youbot.urdf`` (written for coopctrl from the
  datasheet and public descriptions; ``robots/README.md`` gives every number's source), and
  ``panda``, ``ur5``, ``kinova``, arms of example-robot-data (mesh-free dynamics model) on a
  generic holonomic base (:data:`ARM_BASE`); the panda's two finger joints are locked. Their
  base joints are ``base_x``, ``base_y`` (prismatic, world axes) and ``base_yaw`` (revolute about
  z), so ``q[:3] = (x, y, yaw)`` of the base.
* :func:`robot_from_urdf`: any arm described by a URDF (:func:`example_robot_urdf` finds those
  of example-robot-data), on a :class:`FixedBase` (bolted at a pose in the world: a table, a
  wall) or on a holonomic base (:class:`BaseSpec`), with its tool frame, a grasp offset from it,
  joints to lock and limits where the URDF has none.

Every robot has a frame named ``grasp`` at the point where it holds the object; ``prefix`` is
prepended to every joint, frame and geometry name, so that several robots can be appended into
one Pinocchio model (a plant's scene, a closed chain).
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from ._validation import nonnegative
from .errors import ConfigurationError, UnknownFrameError, UnknownRobotError
from .robot import MobileManipulator

__all__ = [
    "perturbed",
    "ROBOT_NAMES",
    "ARM_BASE",
    "ARM_COLORS",
    "BaseSpec",
    "FixedBase",
    "load_robot",
    "robot_from_urdf",
    "example_robot_urdf",
    "SUPPORTED_JOINTS",
    "free_flying_hand",
    "robots_dir",
]

ROBOT_NAMES = ("youbot", "panda", "ur5", "kinova")


@dataclass(frozen=True)
class FixedBase:
    """An arm bolted to the world (a table, a wall, a ceiling).

    Attributes:
        pose: the arm's root link frame in the world (``T_world_root``).
    """

    pose: pin.SE3 = field(default_factory=pin.SE3.Identity)

    def __post_init__(self) -> None:
        if not isinstance(self.pose, pin.SE3):
            raise ConfigurationError(
                f"FixedBase.pose must be a pinocchio.SE3, got {type(self.pose).__name__}"
            )


@dataclass(frozen=True)
class BaseSpec:
    """A holonomic base drawn as a box, carried by PX, PY, RZ joints (``base_x``, ``base_y``,
    ``base_yaw``: ``q[:3]``); the arm stands on it at ``mount``.

    Attributes:
        mass: base mass [kg].
        size: box size (x, y, z) [m]; the inertia is that of a uniform box.
        height: height of the box centre above the ground [m].
        mount: arm mount point in the base frame [m].
        effort: effort limits of (base_x, base_y, base_yaw) [N, N, N m].
        velocity: velocity limits [m/s, m/s, rad/s].
        travel: position limits +- [m] of base_x/base_y (finite, so that random configurations
            are finite).
    """

    mass: float
    size: tuple[float, float, float]
    height: float
    mount: tuple[float, float, float]
    effort: tuple[float, float, float] = (400.0, 400.0, 200.0)
    velocity: tuple[float, float, float] = (1.0, 1.0, 2.0)
    travel: float = 20.0


#: The base under the example-robot-data arms: a generic omnidirectional platform, 60 kg,
#: 0.7 x 0.5 x 0.3 m, its centre 0.25 m above the ground, the arm on top 0.2 m ahead of centre.
ARM_BASE = BaseSpec(mass=60.0, size=(0.7, 0.5, 0.3), height=0.25, mount=(0.2, 0.0, 0.15))

#: A shipped robot's base footprint (length, width) [m]: the youBot's platform (its datasheet),
#: else :data:`ARM_BASE`'s.
_SHIPPED_FOOTPRINTS = {"youbot": (0.58, 0.38)}


def _base_footprint(size, q: np.ndarray) -> np.ndarray:
    """The corners (4, 2) of a base's box of ``size`` (length, width) at ``q[:3]`` [m]."""
    a, b = 0.5 * size[0], 0.5 * size[1]
    c, s = math.cos(q[2]), math.sin(q[2])
    local = np.array([[a, b], [-a, b], [-a, -b], [a, -b]])
    return q[:2] + local @ np.array([[c, s], [-s, c]])


def _footprints_overlap(p: np.ndarray, q: np.ndarray) -> bool:
    """Whether two convex polygons overlap (separating axes: the edges' normals)."""
    for poly in (p, q):
        for k in range(len(poly)):
            edge = poly[(k + 1) % len(poly)] - poly[k]
            n = np.array([-edge[1], edge[0]])
            a, b = p @ n, q @ n
            if a.max() <= b.min() or b.max() <= a.min():
                return False
    return True


# arm: (loader class in example_robot_data, tool frame, joints to lock, home posture of the arm)
_ARMS = {
    "panda": (
        "PandaLoader",
        "panda_hand_tcp",
        ("panda_finger_joint1", "panda_finger_joint2"),
        (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785),
    ),
    "ur5": ("UR5Loader", "tool0", (), (0.0, -1.3, 1.6, -1.9, -1.57, 0.0)),
    # the SRDF's "arm_up" with joint 3 wrapped by 2 pi into its range [0.33, 5.95] rad
    "kinova": (
        "KinovaLoader",
        "j2s6s200_end_effector",
        (),
        (9.63e-05, 1.0, 2.618, 4.7124, -1.0, 9.27e-05, 2.618, 1.0, 0.0),
    ),
}


def robots_dir() -> Path:
    """The folder of robot descriptions: ``robots/`` of the source tree, or ``COOPCTRL_ROBOTS``."""
    env = os.environ.get("COOPCTRL_ROBOTS")
    return Path(env) if env else Path(__file__).resolve().parent.parent / "robots"


def _box_inertia(mass: float, size) -> pin.Inertia:
    a, b, c = size
    diag = np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * mass / 12.0
    return pin.Inertia(mass, np.zeros(3), diag)


def _base_model(spec: BaseSpec) -> tuple[pin.Model, pin.GeometryModel]:
    """PX, PY, RZ joints from the world and a box body; the frame ``arm_mount`` on top."""
    model = pin.Model()
    model.name = "base"
    lim = spec.travel
    jx = model.addJoint(
        0,
        pin.JointModelPX(),
        pin.SE3.Identity(),
        "base_x",
        np.array([spec.effort[0]]),
        np.array([spec.velocity[0]]),
        np.array([-lim]),
        np.array([lim]),
    )
    jy = model.addJoint(
        jx,
        pin.JointModelPY(),
        pin.SE3.Identity(),
        "base_y",
        np.array([spec.effort[1]]),
        np.array([spec.velocity[1]]),
        np.array([-lim]),
        np.array([lim]),
    )
    lift = pin.SE3(np.eye(3), np.array([0.0, 0.0, spec.height]))
    jz = model.addJoint(
        jy,
        pin.JointModelRZ(),
        lift,
        "base_yaw",
        np.array([spec.effort[2]]),
        np.array([spec.velocity[2]]),
        np.array([-2 * np.pi]),
        np.array([2 * np.pi]),
    )
    frame = 0
    for joint in (jx, jy, jz):
        frame = model.addJointFrame(joint, frame)
    model.appendBodyToJoint(jz, _box_inertia(spec.mass, spec.size), pin.SE3.Identity())
    body = model.addBodyFrame("mobile_base", jz, pin.SE3.Identity(), frame)
    model.addFrame(
        pin.Frame(
            "arm_mount", jz, body, pin.SE3(np.eye(3), np.array(spec.mount)), pin.FrameType.OP_FRAME
        )
    )
    geom = pin.GeometryModel()
    box = pin.GeometryObject("mobile_base_box", jz, body, pin.SE3.Identity(), _coal_box(spec.size))
    box.meshColor = np.array([0.35, 0.35, 0.38, 1.0])
    geom.addGeometryObject(box)
    return model, geom


def _coal_box(size):
    import coal  # Pinocchio's collision library (hpp-fcl's successor), shipped with pin

    return coal.Box(*size)


def _loader_urdf(loader) -> Path:
    from example_robot_data import robots_loader

    sub = os.path.join(loader.path, loader.urdf_subpath, loader.urdf_filename)
    return Path(robots_loader.getModelPath(sub)) / sub


def _example_robot_urdf(loader_name: str) -> Path:
    from example_robot_data import robots_loader

    return _loader_urdf(getattr(robots_loader, loader_name))


def example_robot_urdf(name: str) -> Path:
    """The URDF file of example-robot-data's robot ``name`` (``"xarm7"``, ``"ur10"``, ``"z1"``,
    ...: the keys of ``example_robot_data.robots_loader.ROBOTS``), for :func:`robot_from_urdf`.

    Raises:
        UnknownRobotError: ``name`` is not an example-robot-data robot (the message lists them).
    """
    from example_robot_data import robots_loader

    if name not in robots_loader.ROBOTS:
        known = ", ".join(sorted(robots_loader.ROBOTS))
        raise UnknownRobotError(f"{name!r} is not an example-robot-data robot; known: {known}")
    return _loader_urdf(robots_loader.ROBOTS[name])


def _rename(model: pin.Model, prefix: str) -> None:
    if not prefix:
        return
    for i in range(1, model.njoints):
        model.names[i] = prefix + model.names[i]
    for frame in model.frames:
        if frame.name != "universe":
            frame.name = prefix + frame.name


def _rename_geometry(geom: pin.GeometryModel, prefix: str) -> None:
    if prefix:
        for obj in geom.geometryObjects:
            obj.name = prefix + obj.name


def _load_youbot() -> tuple[pin.Model, pin.GeometryModel, np.ndarray]:
    urdf = robots_dir() / "youbot" / "youbot.urdf"
    model = pin.buildModelFromUrdf(str(urdf))
    geom = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.VISUAL)
    q_home = np.zeros(model.nq)
    q_home[3:] = (0.0, 0.6, 1.0, 1.2, 0.0)  # reaching forward, gripper pointing down-forward
    return model, geom, q_home


#: The colour an arm from example-robot-data is drawn in (RGBA): its meshes are drawn in one
#: colour, so that a view tells the robots apart.
ARM_COLORS = {
    "panda": (0.92, 0.92, 0.95, 1.0),
    "ur5": (0.35, 0.55, 0.85, 1.0),
    "kinova": (0.25, 0.25, 0.3, 1.0),
}


def _arm_geometry(urdf: Path, arm: pin.Model, name: str, tool: str) -> pin.GeometryModel:
    """What draws the arm, in its colour: the panda's collision meshes from example-robot-data
    (STL, light enough to inline in a standalone page); for the UR5, whose collision STLs draw
    black in three.js, and the Kinova, whose meshes are Collada files of 7 MB (40 MB of page for
    a team of six), a capsule along each link of its kinematic chain."""
    if name in ("ur5", "kinova"):
        geom = _chain_capsules(arm, arm.getFrameId(tool), radius=0.04)
    else:
        package_dir = urdf.resolve().parents[4]  # .../share holds example-robot-data/robots/
        geom = pin.buildGeomFromUrdf(
            arm, str(urdf), pin.GeometryType.COLLISION, package_dirs=[str(package_dir)]
        )
    for obj in geom.geometryObjects:
        obj.meshColor = np.array(ARM_COLORS[name])
        obj.overrideMaterial = True
    return geom


def _chain_capsules(model: pin.Model, tool_frame: int, radius: float) -> pin.GeometryModel:
    """A capsule from each joint to each of its children (and the last to the tool frame)."""
    import coal

    geom = pin.GeometryModel()
    ends = {j: [] for j in range(model.njoints)}
    for j in range(1, model.njoints):
        ends[model.parents[j]].append(model.jointPlacements[j].translation)
    tool = model.frames[tool_frame]
    ends[tool.parentJoint].append(tool.placement.translation)
    for j in range(1, model.njoints):
        for k, end in enumerate(ends[j]):
            length = float(np.linalg.norm(end))
            if length < 1e-6:
                continue
            z = end / length
            x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
            x /= np.linalg.norm(x)
            R = np.column_stack([x, np.cross(z, x), z])
            obj = pin.GeometryObject(
                f"{model.names[j]}_link_{k}", j, 0, pin.SE3(R, 0.5 * end),
                coal.Capsule(radius, length),
            )  # fmt: skip
            geom.addGeometryObject(obj)
    return geom


@functools.cache
def _arm_parts(name: str) -> tuple[pin.Model, pin.GeometryModel]:
    """The arm's model and geometry, parsed once per process (the Kinova's meshes take half a
    second); callers copy them."""
    loader, _, locked, _ = _ARMS[name]
    urdf = _example_robot_urdf(loader)
    arm = pin.buildModelFromUrdf(str(urdf))
    arm_geom = _arm_geometry(urdf, arm, name, _ARMS[name][1])
    if locked:
        ids = [arm.getJointId(j) for j in locked]
        arm, arm_geom = pin.buildReducedModel(arm, arm_geom, ids, pin.neutral(arm))
    return arm, arm_geom


def _unique_frame_names(model: pin.Model) -> None:
    """A fixed joint named like a link (Unitree's Z1 has both ``gripperStator``) renamed
    ``<name>_joint``: Pinocchio appends a model only when each frame name is unique."""
    names = [f.name for f in model.frames]
    for frame in model.frames:
        if frame.type == pin.FrameType.FIXED_JOINT and names.count(frame.name) > 1:
            frame.name += "_joint"


def _on_base(
    arm: pin.Model, arm_geom: pin.GeometryModel, tool: str, base, grasp_offset: pin.SE3
) -> tuple[pin.Model, pin.GeometryModel]:
    """The arm (copied) with its frame ``grasp`` at ``tool * grasp_offset``, on ``base``: a
    :class:`FixedBase` (its root placed in the world) or a :class:`BaseSpec` (the arm on the
    holonomic base's ``arm_mount``)."""
    arm, arm_geom = pin.Model(arm), pin.GeometryModel(arm_geom)
    _unique_frame_names(arm)
    tool_id = arm.getFrameId(tool)
    frame = arm.frames[tool_id]
    arm.addFrame(
        pin.Frame(
            "grasp", frame.parentJoint, tool_id, frame.placement * grasp_offset,
            pin.FrameType.OP_FRAME,
        )
    )  # fmt: skip
    if isinstance(base, FixedBase):
        world = pin.Model()
        return pin.appendModel(world, arm, pin.GeometryModel(), arm_geom, 0, base.pose)
    base_model, base_geom = _base_model(base)
    return pin.appendModel(
        base_model, arm, base_geom, arm_geom, base_model.getFrameId("arm_mount"),
        pin.SE3.Identity(),
    )  # fmt: skip


def _load_arm_on_base(name: str) -> tuple[pin.Model, pin.GeometryModel, np.ndarray]:
    _, tool, _, home = _ARMS[name]
    model, geom = _on_base(*_arm_parts(name), tool, ARM_BASE, pin.SE3.Identity())
    q_home = pin.neutral(model)
    if home is not None:
        q_home[3:] = home
    return model, geom, q_home


def load_robot(name: str, prefix: str = "") -> MobileManipulator:
    """Load one of the mobile manipulators of :data:`ROBOT_NAMES`.

    Args:
        name: ``"youbot"``, ``"panda"``, ``"ur5"`` or ``"kinova"``.
        prefix: prepended to every joint, frame and geometry name (e.g. ``"leader/"``).

    Returns:
        The robot with its ``grasp`` frame (``prefix + "grasp"``) and a home configuration.

    Raises:
        UnknownRobotError: ``name`` is not one of :data:`ROBOT_NAMES` (the message lists them
            and says how to build another arm: :func:`robot_from_urdf`).
    """
    if name not in ROBOT_NAMES:
        from example_robot_data import robots_loader

        other = (
            f"; {name!r} is example-robot-data's: robot_from_urdf(example_robot_urdf({name!r}),"
            " tool_frame, base=...) builds it"
            if name in robots_loader.ROBOTS
            else "; any other arm: robot_from_urdf(urdf, tool_frame, base=...)"
        )
        raise UnknownRobotError(
            f"unknown robot {name!r}; known robots: {', '.join(ROBOT_NAMES)}{other}"
        )
    model, geom, q_home = _load_youbot() if name == "youbot" else _load_arm_on_base(name)
    model.name = prefix + name
    _rename(model, prefix)
    _rename_geometry(geom, prefix)
    return MobileManipulator(model, prefix + "grasp", name=name, visual_model=geom, q_home=q_home)


#: The joint types a robot of :func:`robot_from_urdf` may have (one degree of freedom each,
#: about or along an axis of its frame; ``RUB*`` are URDF ``continuous`` joints): what every
#: engine and the controllers' configuration difference take.
SUPPORTED_JOINTS = tuple(f"JointModel{kind}{axis}" for kind in ("R", "P", "RUB") for axis in "XYZ")


def _named_values(what: str, values, joints: Sequence[str]) -> dict[str, float]:
    """``values`` (a mapping joint name -> number) checked: known joints, finite numbers."""
    if values is None:
        return {}
    if not isinstance(values, Mapping):
        raise ConfigurationError(f"{what} must map joint names to numbers, got {values!r}")
    out = {}
    for name, value in values.items():
        if name not in joints:
            raise ConfigurationError(
                f"{what}: no joint {name!r} in the model; joints: {', '.join(joints)}"
            )
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigurationError(f"{what}[{name!r}] must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigurationError(f"{what}[{name!r}] must be finite, got {value!r}")
        out[name] = float(value)
    return out


def _positions(model: pin.Model, values: Mapping[str, float]) -> np.ndarray:
    """The neutral configuration with the named joints at ``values`` (a continuous joint's
    angle as its ``(cos, sin)``)."""
    q = pin.neutral(model)
    for joint, value in values.items():
        j = model.getJointId(joint)
        at = model.idx_qs[j]
        if model.nqs[j] == 2:
            q[at : at + 2] = (math.cos(value), math.sin(value))
        else:
            q[at] = value
    return q


def _urdf_geometry(
    model: pin.Model, urdf: Path, visuals: str, tool: str, package_dirs: list[str]
) -> pin.GeometryModel:
    if visuals == "none":
        return pin.GeometryModel()
    if visuals == "capsules":
        return _chain_capsules(model, model.getFrameId(tool), radius=0.04)
    try:
        return pin.buildGeomFromUrdf(
            model, str(urdf), pin.GeometryType.VISUAL, package_dirs=package_dirs
        )
    except (ValueError, RuntimeError, OSError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigurationError(
            f"visuals: the meshes of {urdf} cannot be loaded ({first}); give package_dirs, or"
            " visuals='capsules' or 'none'"
        ) from None


def robot_from_urdf(
    urdf: str | os.PathLike,
    tool_frame: str,
    *,
    base: FixedBase | BaseSpec | None = None,
    grasp_offset: pin.SE3 | None = None,
    prefix: str = "",
    name: str | None = None,
    package_dirs: Sequence[str | os.PathLike] = (),
    locked_joints: Sequence[str] = (),
    effort_limits: Mapping[str, float] | None = None,
    velocity_limits: Mapping[str, float] | None = None,
    q_home: Mapping[str, float] | Sequence[float] | None = None,
    visuals: str = "urdf",
    color: Sequence[float] | None = None,
) -> MobileManipulator:
    """A robot from a URDF: an arm on a fixed or a holonomic base, with its grasp frame.

    The URDF's chain from its root link is the arm. Every joint left must move the tool frame
    (a wheel, a finger, a head or a second arm must be locked) and be one of
    :data:`SUPPORTED_JOINTS` (a floating or planar root is refused: describe the base with
    ``base``). Every joint needs effort and velocity limits (the safety guards clip at them):
    those the URDF has, or ``effort_limits``/``velocity_limits``.

    Args:
        urdf: the URDF file (:func:`example_robot_urdf` gives example-robot-data's).
        tool_frame: the frame of the URDF at the tool (a link or joint name).
        base: :class:`FixedBase` (default: the root at the world's origin) or a holonomic
            :class:`BaseSpec` (joints ``base_x``, ``base_y``, ``base_yaw`` before the arm's).
        grasp_offset: the grasp frame in the tool frame, ``T_tool_grasp`` (default identity).
        prefix: prepended to every joint, frame and geometry name (``"left/"``).
        name: the robot's label (default the URDF's file name without extension).
        package_dirs: folders where ``package://`` meshes are found (the URDF's own folders
            are searched too).
        locked_joints: joints held at their ``q_home`` value (else 0) and removed.
        effort_limits: ``{joint: limit}`` [N, N m], over the URDF's.
        velocity_limits: ``{joint: limit}`` [m/s, rad/s], over the URDF's.
        q_home: the arm's reference posture: ``{joint: position}`` (others 0; a locked joint's
            value is where it is locked) or the arm's configuration after locking (its ``nq``
            numbers); the base's part is zero.
        visuals: ``"urdf"`` (the URDF's visual meshes), ``"capsules"`` (one along each link,
            light in a standalone page) or ``"none"``.
        color: RGBA in [0, 1] every visual is drawn in (default the meshes' own).

    Returns:
        The robot, its grasp frame ``prefix + "grasp"``.

    Raises:
        ConfigurationError: a missing or unreadable file, a joint the robot cannot have (named,
            with what to do), a missing limit (named), a bad ``q_home``, ``base`` or option.
        UnknownFrameError: ``tool_frame`` is not a frame of the URDF.
    """
    path = Path(urdf)
    if not path.is_file():
        raise ConfigurationError(f"urdf: no file {str(path)!r}")
    if visuals not in ("urdf", "capsules", "none"):
        raise ConfigurationError(f"visuals must be 'urdf', 'capsules' or 'none', got {visuals!r}")
    base = FixedBase() if base is None else base
    if not isinstance(base, (FixedBase, BaseSpec)):
        raise ConfigurationError(
            f"base must be a FixedBase or a BaseSpec, got {type(base).__name__}"
        )
    grasp_offset = pin.SE3.Identity() if grasp_offset is None else grasp_offset
    if not isinstance(grasp_offset, pin.SE3):
        raise ConfigurationError(
            f"grasp_offset must be a pinocchio.SE3, got {type(grasp_offset).__name__}"
        )
    try:
        arm = pin.buildModelFromUrdf(str(path))
    except (ValueError, RuntimeError) as exc:
        raise ConfigurationError(f"urdf: {path} is not a URDF Pinocchio reads ({exc})") from None
    if not arm.existFrame(tool_frame):
        frames = ", ".join(f.name for f in arm.frames if f.type == pin.FrameType.BODY)
        raise UnknownFrameError(f"tool_frame {tool_frame!r} is not in {path.name}; links: {frames}")
    joints = [arm.names[j] for j in range(1, arm.njoints)]
    locked = list(locked_joints)
    for joint in locked:
        if joint not in joints:
            raise ConfigurationError(
                f"locked_joints: no joint {joint!r} in {path.name}; joints: {', '.join(joints)}"
            )
    if isinstance(q_home, Mapping):
        home_of = _named_values("q_home", q_home, joints)
    elif q_home is None:
        home_of = {}
    else:
        home_of = None
    q_lock = _positions(arm, home_of or {})
    dirs = [str(d) for d in package_dirs] + [str(d) for d in path.resolve().parents]
    geom = _urdf_geometry(arm, path, visuals, tool_frame, dirs)
    if locked:
        arm, geom = pin.buildReducedModel(arm, geom, [arm.getJointId(j) for j in locked], q_lock)
    chain = set(arm.supports[arm.frames[arm.getFrameId(tool_frame)].parentJoint])
    efforts = _named_values("effort_limits", effort_limits, joints)
    velocities = _named_values("velocity_limits", velocity_limits, joints)
    for joint in list(efforts) + list(velocities):
        if joint in locked:
            raise ConfigurationError(
                f"effort_limits, velocity_limits: joint {joint!r} is locked (no limit needed)"
            )
    idle = [arm.names[j] for j in range(1, arm.njoints) if j not in chain]
    if idle:
        listed = ", ".join(repr(x) for x in idle[:8]) + (
            f" and {len(idle) - 8} more" if len(idle) > 8 else ""
        )
        raise ConfigurationError(
            f"joint{'s' * (len(idle) > 1)} {listed} of {path.name} do{'es' * (len(idle) == 1)}"
            f" not move the tool frame {tool_frame!r} (wheels, fingers, a head?): lock"
            f" {'them' if len(idle) > 1 else 'it'} (locked_joints)"
        )
    for j in range(1, arm.njoints):
        joint, kind = arm.names[j], arm.joints[j].shortname()
        if kind not in SUPPORTED_JOINTS:
            raise ConfigurationError(
                f"joint {joint!r} of {path.name} is a {kind}: a robot's joints are revolute,"
                " continuous or prismatic about an axis of their frame (a floating or planar"
                " root: describe the base with base=; else lock it: locked_joints)"
            )
        v = arm.idx_vs[j]
        if joint in efforts:
            arm.effortLimit[v] = efforts[joint]
        if joint in velocities:
            arm.velocityLimit[v] = velocities[joint]
        for what, limit in (("effort_limits", arm.effortLimit), ("velocity_limits",
                                                                 arm.velocityLimit)):  # fmt: skip
            if not (math.isfinite(limit[v]) and limit[v] > 0.0):
                raise ConfigurationError(
                    f"{what}: joint {joint!r} of {path.name} has none (the URDF says"
                    f" {limit[v]:g}); give {what}={{{joint!r}: ...}}"
                )
    if color is not None:
        rgba = np.asarray(color, dtype=float)
        if rgba.shape != (4,) or not np.all((rgba >= 0.0) & (rgba <= 1.0)):
            raise ConfigurationError(f"color must be RGBA in [0, 1], got {color!r}")
        for obj in geom.geometryObjects:
            obj.meshColor, obj.overrideMaterial = rgba.copy(), True
    model, geom = _on_base(arm, geom, tool_frame, base, grasp_offset)
    home = pin.neutral(model)
    offset = model.nq - arm.nq  # the holonomic base's three coordinates come first
    if home_of is None:
        try:
            q_arm = np.asarray(q_home, dtype=float)
        except (TypeError, ValueError):
            q_arm = np.empty(0)
        if q_arm.shape != (arm.nq,) or not np.all(np.isfinite(q_arm)):
            raise ConfigurationError(
                f"q_home must be {arm.nq} finite numbers (the arm's configuration), or a mapping"
                f" joint -> position; got {q_home!r}"
            )
        home[offset:] = q_arm
    else:
        home[offset:] = _positions(arm, {k: v for k, v in home_of.items() if k not in locked})
    label = path.stem if name is None else str(name)
    model.name = prefix + label
    _rename(model, prefix)
    _rename_geometry(geom, prefix)
    return MobileManipulator(model, prefix + "grasp", name=label, visual_model=geom, q_home=home)


def free_flying_hand(mass: float, inertia, prefix: str = "") -> MobileManipulator:
    """A free-flying rigid body whose frame ``grasp`` is its centre of mass.

    The "perfect task-space robot" of an ideal plant: its task-space inertia ``Lambda`` is its
    spatial inertia in world axes and its Jacobian (world-aligned) ``blkdiag(R, R)`` is never
    singular, so (8)-(9) hold with nothing hidden in a null space.

    Args:
        mass: mass [kg] > 0.
        inertia: principal moments (3,) about the centre of mass [kg m^2].
        prefix: prepended to joint and frame names.
    """
    from ._validation import positive, positive_vector

    model = pin.Model()
    model.name = prefix + "hand"
    joint = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), prefix + "hand")
    inertia = positive_vector("inertia", inertia, 3)
    model.appendBodyToJoint(
        joint,
        pin.Inertia(positive("mass", mass), np.zeros(3), np.diag(inertia)),
        pin.SE3.Identity(),
    )
    frame = model.addJointFrame(joint, 0)
    model.addFrame(
        pin.Frame(prefix + "grasp", joint, frame, pin.SE3.Identity(), pin.FrameType.OP_FRAME)
    )
    return MobileManipulator(model, prefix + "grasp", name="hand")


def perturbed(
    robot: MobileManipulator,
    deviation: float,
    rng: np.random.Generator | None,
    com: bool = False,
    sign: float | None = None,
):
    """A copy of ``robot`` whose every link mass and rotational inertia is scaled by its own
    random factor ``1 + u``, ``u`` uniform in ``[-deviation, deviation]``, and with ``com`` each
    link's centre of mass moved likewise (each coordinate of its lever scaled by ``1 + u``).

    Args:
        robot: the nominal robot (what the controller believes).
        deviation: largest relative deviation, in [0, 1).
        rng: the random generator (seeded by the caller); ``None`` with ``sign``.
        com: whether the centres of mass move too (else they are kept).
        sign: instead of random factors, every factor ``1 + sign * deviation`` (a vertex of the
            set: ``+1`` or ``-1``).
    """
    deviation = nonnegative("deviation", deviation)
    if deviation >= 1.0:
        raise ConfigurationError(f"deviation must be in [0, 1), got {deviation}")
    if (rng is None) == (sign is None):
        raise ConfigurationError("perturbed: give either rng or sign")
    model = pin.Model(robot.model)
    for i in range(1, model.njoints):
        inertia = model.inertias[i]
        if inertia.mass <= 0.0:
            continue
        if sign is None:
            fm, fi, *fc = 1.0 + rng.uniform(-deviation, deviation, 5 if com else 2)
        else:
            fm = fi = 1.0 + float(sign) * deviation
            fc = [fm] * 3 if com else []
        lever = inertia.lever * np.asarray(fc) if com else inertia.lever
        model.inertias[i] = pin.Inertia(fm * inertia.mass, lever, fi * inertia.inertia)
    return MobileManipulator(
        model,
        robot.model.frames[robot.grasp_frame].name,
        name=robot.name,
        visual_model=robot.visual_model,
        q_home=robot.q_home,
    )
