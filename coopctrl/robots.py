"""Loaders of the mobile manipulators coopctrl knows: ``load_robot(name, prefix="")``.

* ``youbot``: the KUKA youBot of ``robots/youbot/youbot.urdf`` (written for coopctrl from the
  datasheet and public descriptions; ``robots/README.md`` gives every number's source).
* ``panda``, ``ur5``, ``kinova``: arms of example-robot-data (mesh-free dynamics model) on a
  generic holonomic base (:data:`ARM_BASE`). The panda's two finger joints are locked.

Every robot has the base joints ``base_x``, ``base_y`` (prismatic, world axes) and ``base_yaw``
(revolute about z), so ``q[:3] = (x, y, yaw)`` of the base and the base Jacobian columns are
constant; and a frame named ``grasp`` at the tool point. ``prefix`` is prepended to every joint
and frame name so that several robots can be appended into one Pinocchio model.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ._validation import nonnegative
from .errors import ConfigurationError, UnknownRobotError
from .robot import MobileManipulator

__all__ = [
    "perturbed",
    "ROBOT_NAMES",
    "ARM_BASE",
    "ARM_COLORS",
    "BaseSpec",
    "load_robot",
    "free_flying_hand",
    "robots_dir",
]

ROBOT_NAMES = ("youbot", "panda", "ur5", "kinova")


@dataclass(frozen=True)
class BaseSpec:
    """A holonomic base drawn as a box, carried by PX, PY, RZ joints.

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


def _example_robot_urdf(loader_name: str) -> Path:
    from example_robot_data import robots_loader

    loader = getattr(robots_loader, loader_name)
    sub = os.path.join(loader.path, loader.urdf_subpath, loader.urdf_filename)
    return Path(robots_loader.getModelPath(sub)) / sub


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


def _load_arm_on_base(name: str) -> tuple[pin.Model, pin.GeometryModel, np.ndarray]:
    _, tool, _, home = _ARMS[name]
    parsed, parsed_geom = _arm_parts(name)
    arm, arm_geom = pin.Model(parsed), pin.GeometryModel(parsed_geom)
    arm.addFrame(
        pin.Frame(
            "grasp",
            arm.frames[arm.getFrameId(tool)].parentJoint,
            arm.getFrameId(tool),
            arm.frames[arm.getFrameId(tool)].placement,
            pin.FrameType.OP_FRAME,
        )
    )
    base, base_geom = _base_model(ARM_BASE)
    model, geom = pin.appendModel(
        base, arm, base_geom, arm_geom, base.getFrameId("arm_mount"), pin.SE3.Identity()
    )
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
        UnknownRobotError: ``name`` is not one of :data:`ROBOT_NAMES` (the message lists them).
    """
    if name not in ROBOT_NAMES:
        raise UnknownRobotError(f"unknown robot {name!r}; known robots: {', '.join(ROBOT_NAMES)}")
    model, geom, q_home = _load_youbot() if name == "youbot" else _load_arm_on_base(name)
    model.name = prefix + name
    _rename(model, prefix)
    _rename_geometry(geom, prefix)
    return MobileManipulator(model, prefix + "grasp", name=name, visual_model=geom, q_home=q_home)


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
