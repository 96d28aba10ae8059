"""The same robots and object in MuJoCo: a second engine behind the :class:`~coopctrl.sim.plant.
Plant` protocol (``pip install coopctrl[mujoco]``).

**Model.** Each robot's MuJoCo bodies are written with ``mujoco.MjSpec`` from the plant's own
robot model (:class:`~coopctrl.robot.MobileManipulator`, i.e. from the same URDF or
example-robot-data description, with any seeded inertia deviation of
:func:`~coopctrl.sim.closed_chain.perturbed`): one body per moving link with the link's mass,
centre of mass and full inertia; prismatic joints as slides, revolute ones as hinges (a
continuous joint, ``(cos, sin)`` in Pinocchio's ``q``, is an unlimited hinge); a massless link
(the planar base's x and y links) gets :data:`MASSLESS` mass and inertia, since MuJoCo refuses a
massless moving body. A site marks the grasp frame. The object is a free body at its centre of mass.
Joint order and velocity layout are the robot model's, so ``v_i`` and torques map one to one.
Tests check ``mj_fullM``, the bias forces and the site Jacobian against
:meth:`~coopctrl.robot.MobileManipulator.update` for every robot kind.

**Grasps.** One weld equality per grasp between the robot's grasp site and a site on the object
at ``T_oi``. A weld in MuJoCo is a soft constraint, a spring-damper of time constant
``timeconst`` and damping ratio ``dampratio`` (``solref``) whose impedance ramps to ``impedance``
(``solimp``): :class:`GraspCompliance`. The default is as rigid as MuJoCo allows (``solref =
(0.002, 1)``, ``solimp`` 0.9999: grasp drift in nanometres); :meth:`GraspCompliance.mujoco_default`
is MuJoCo's own weld (``(0.02, 1)``, 0.9/0.95, compliant: sub-millimetre and tens of mrad).
With ``grasp="contact"`` there are no welds: each hand holds a box tab of the object by friction
through pads of four spheres at the corners of a square (:class:`~coopctrl.friction.FrictionPads`):
a two-finger gripper's two pads, one on each face of the tab, its fingers rigid on the hand and
closed past the tab by the depth that makes each press with ``grip`` (calibrated when the team
is placed), or one pad on the tab's outer face pressed on by the team's internal force alone;
contacts then are on, between pads and tabs only, with elliptic cones, ``impratio`` 10 and the
no-slip pass (:data:`PAD_SOLREF` and the measurements beside it), and :meth:`MujocoPlant.slips`
says how far each hand slid.

**Solver** (``MujocoPlant`` arguments, fixed): semi-implicit Euler (``mjINT_EULER``) at ``dt``
like the Pinocchio plant; Newton solver, tolerance 1e-12, 100 iterations; dense constraint
Jacobian; ``diagexact`` (the exact diagonal of the constraint inertia in the regulariser: the
default approximation gave a 1.4 % wrench error on the light box); contacts (but the pads'),
joint limits, friction loss and passive springs off (the Pinocchio plant has none).

**Wrenches.** ``F_i`` comes from the weld's constraint force: its six ``efc`` rows ``J_e``,
``f_e`` give the generalized force ``J_e^T f_e`` the weld applies on the object's free joint
(force in world axes, torque in body axes about the CoM); negated, rotated to world axes and moved
to the grasp point it is ``F_i`` (compiled, :func:`coopctrl._kernels.weld_wrench`). A test checks
it from the robot side (``J_i^T F_i`` is the weld's generalized force on robot i). With pads,
``F_i`` is the wrist sensor's reading: the pads' contact forces (a test sums ``mj_contactForce``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .. import _kernels as kern
from .._validation import positive
from ..errors import ConfigurationError, SimulationDivergedError
from ..friction import FrictionPads, pad_axes, pad_normals
from ..object import RigidObject
from ..robot import MobileManipulator
from .plant import Plant

__all__ = ["GRASPS", "GraspCompliance", "MujocoPlant", "import_mujoco", "robot_spec"]

#: The kinds of grasp of :class:`MujocoPlant`: rigid welds, or pads held on by friction.
GRASPS = ("weld", "contact")

# The pads' contacts (``grasp="contact"``), chosen by measurement on the two youBots carrying a
# 0.2 kg box along the youbots-3d path with the setpoint of
# :func:`~coopctrl.friction.friction_setpoint` (the controllers' force loop at 1 kHz):
# - MuJoCo's default contact softness (``solref`` 0.02 s, ``solimp`` 0.9-0.95): about 0.4 mm
#   of compression at a 4 N squeeze, like a firm rubber pad. Stiffer pads (0.002-0.01 s, 0.99)
#   compress by micrometres, a corner then loses contact at a tilt of 1e-4 rad, and the
#   on-off corners set a rocking that grew until the grasp broke (at 1.3-4.8 s).
# - Elliptic cones with ``impratio`` 10 and the no-slip pass: pyramidal cones let a pad creep
#   about 2 mm/s inside its cone (MuJoCo's soft friction), and without ``impratio`` it still
#   crept 0.1 mm/s; with both the slip over the whole 16 s path is 0.05 mm.
PAD_SOLREF = (0.02, 1.0)
PAD_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)
PAD_IMPRATIO = 10.0
PAD_NOSLIP_ITERATIONS = 30


#: MuJoCo's last warnings: its handler here keeps them instead of printing them on stdout;
#: the plant turns the one that matters (an unstable step) into its error.
_MUJOCO_WARNINGS: list[str] = []


def _keep_warning(message: str) -> None:
    del _MUJOCO_WARNINGS[:-4]
    _MUJOCO_WARNINGS.append(str(message).strip())


def import_mujoco():
    """The ``mujoco`` module, or a one-line :class:`~coopctrl.errors.ConfigurationError` naming
    the extra to install."""
    try:
        import mujoco
    except ImportError:
        raise ConfigurationError(
            "the MuJoCo plant needs the mujoco package: pip install 'coopctrl[mujoco]'"
        ) from None
    if mujoco.get_mju_user_warning() is None:  # a handler of the caller's own is kept
        mujoco.set_mju_user_warning(_keep_warning)
    return mujoco


@dataclass(frozen=True)
class GraspCompliance:
    """The weld of a grasp in MuJoCo's soft-constraint terms (``solref``, ``solimp``).

    MuJoCo solves a weld for the force that makes the violation ``r`` follow ``r'' = -b r' - k
    r`` with ``b = 2/(d timeconst)``, ``k = d/(d^2 timeconst^2 dampratio^2)``, and keeps only
    the fraction ``d`` (the impedance) of that force: the rest is a regulariser ``R = (1 - d)/d``
    times the constraint's inverse inertia ``1/m_eff``. Under a steady force ``F`` the weld
    deflects by ``r = R F/k``, a stiffness ``k_eff = m_eff/((1 - d) timeconst^2 dampratio^2)``
    [N/m] (:meth:`stiffness`). Measured on the two youBots' still hold, the deflection equals
    ``F/k_eff`` to 0.1 % with ``d`` = ``impedance`` (MuJoCo's default weld included, whose
    ``solimp`` ramps from 0.9: the regulariser used 0.95).

    Attributes:
        timeconst: ``solref[0]`` [s]; MuJoCo keeps it at least twice the step.
        dampratio: ``solref[1]``, 1 is critical.
        impedance: ``solimp[1]`` in (0, 1); 0.9999 is MuJoCo's most rigid.
        impedance_min: ``solimp[0]``, default ``impedance``.
    """

    timeconst: float = 0.002
    dampratio: float = 1.0
    impedance: float = 0.9999
    impedance_min: float | None = None

    def __post_init__(self) -> None:
        positive("timeconst", self.timeconst)
        positive("dampratio", self.dampratio)
        low = self.impedance if self.impedance_min is None else self.impedance_min
        for name, value in (("impedance", self.impedance), ("impedance_min", low)):
            if not 0.0 < value < 1.0:
                raise ConfigurationError(f"{name} must be in (0, 1), got {value!r}")
        object.__setattr__(self, "impedance_min", float(low))

    @classmethod
    def mujoco_default(cls) -> GraspCompliance:
        """MuJoCo's default weld: ``solref (0.02, 1)``, ``solimp (0.9, 0.95, 0.001)``."""
        return cls(0.02, 1.0, 0.95, 0.9)

    def natural_frequency(self) -> float:
        """``1/(timeconst dampratio)`` [rad/s] of the violation's spring-damper."""
        return 1.0 / (self.timeconst * self.dampratio)

    def stiffness(self, mass: float) -> float:
        """Translational stiffness [N/m] of the weld for an effective ``mass`` [kg] (class
        docstring): ``mass natural_frequency^2/(1 - impedance)``."""
        return mass * self.natural_frequency() ** 2 / (1.0 - self.impedance)

    def solref(self) -> list[float]:
        """MuJoCo's ``solref``."""
        return [self.timeconst, self.dampratio]

    def solimp(self) -> list[float]:
        """MuJoCo's ``solimp``: the impedance ramps over 1 mm of violation."""
        return [self.impedance_min, self.impedance, 0.001, 0.5, 2.0]


def _quat_wxyz(R: np.ndarray) -> list[float]:
    x, y, z, w = pin.Quaternion(R).coeffs()
    return [w, x, y, z]


def _set_inertial(body, mass: float, com, inertia: np.ndarray) -> None:
    """Give an ``MjSpec`` body its mass [kg], centre of mass (body frame) [m] and inertia about
    it (body axes) [kg m^2] as principal moments in the frame ``iquat``.

    The principal axes are computed here (``inertia = R diag(moments) R^T``) instead of handing
    MuJoCo a ``fullinertia``: MuJoCo 3.x sorts the moments of a *diagonal* full inertia but
    leaves ``iquat`` at identity, which swapped Ixx and Izz of the box (rotation metrics 6-9 %
    off the Pinocchio plant's).
    """
    moments, R = np.linalg.eigh(0.5 * (inertia + inertia.T))
    if np.linalg.det(R) < 0.0:  # a proper rotation for the quaternion
        R[:, 0] = -R[:, 0]
    body.mass = float(mass)
    body.ipos = [float(c) for c in com]
    body.inertia = moments.tolist()
    body.iquat = _quat_wxyz(R)
    body.explicitinertial = True


#: Mass [kg] and principal inertia [kg m^2] given to a massless link (MuJoCo needs them > 0):
#: it changes the joint-space inertia by about this much.
MASSLESS = 1e-12

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def robot_spec(mujoco, spec, robot: MobileManipulator, prefix: str = "") -> dict:
    """Write ``robot``'s bodies, joints, grasp site and wrist force/torque sensors into the
    world of the ``mujoco.MjSpec`` ``spec``.

    Returns:
        ``{"joints": [(mj joint name, kind)], "site": grasp site name}``; ``kind`` is
        ``"scalar"`` (one ``q`` entry, the same in both engines) or ``"unbounded"`` (Pinocchio's
        ``(cos, sin)``, MuJoCo's angle).

    Raises:
        ConfigurationError: a joint type the builder does not know.
    """
    model = robot.model
    bodies = {0: spec.worldbody}
    joints = []
    for j in range(1, model.njoints):
        short = model.joints[j].shortname()
        placement = model.jointPlacements[j]
        body = bodies[model.parents[j]].add_body()
        body.name = f"{prefix}{model.names[j]}_body"
        body.pos = placement.translation.tolist()
        body.quat = _quat_wxyz(placement.rotation)
        inertia = model.inertias[j]
        if inertia.mass > 0.0:
            _set_inertial(body, inertia.mass, inertia.lever, inertia.inertia)
        else:  # MuJoCo refuses a massless moving body (the planar base's x, y links)
            _set_inertial(body, MASSLESS, np.zeros(3), MASSLESS * np.eye(3))
        bodies[j] = body
        joint = body.add_joint()
        joint.name = f"{prefix}{model.names[j]}"
        if short in ("JointModelPX", "JointModelPY", "JointModelPZ"):
            joint.type, kind = mujoco.mjtJoint.mjJNT_SLIDE, "scalar"
            joint.axis = _AXES[short[-1]]
        elif short in ("JointModelRX", "JointModelRY", "JointModelRZ"):
            joint.type, kind = mujoco.mjtJoint.mjJNT_HINGE, "scalar"
            joint.axis = _AXES[short[-1]]
        elif short in ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ"):
            joint.type, kind = mujoco.mjtJoint.mjJNT_HINGE, "unbounded"
            joint.axis = _AXES[short[-1]]
        else:
            raise ConfigurationError(
                f"joint {model.names[j]!r} of {robot.name}: type {short} is not supported by the"
                " MuJoCo builder (PX/PY/PZ, RX/RY/RZ, RUBX/RUBY/RUBZ are)"
            )
        joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        joints.append((joint.name, kind))
    # the grasp frame: a massless body fixed to its link, so that a force/torque sensor at its
    # site measures exactly what the weld transmits (the wrist F/T sensor)
    frame = model.frames[robot.grasp_frame]
    sensor_body = bodies[frame.parentJoint].add_body()
    sensor_body.name = f"{prefix}{frame.name}_ft"
    sensor_body.pos = frame.placement.translation.tolist()
    sensor_body.quat = _quat_wxyz(frame.placement.rotation)
    site = sensor_body.add_site()
    site.name = f"{prefix}{frame.name}"
    for kind, suffix in ((mujoco.mjtSensor.mjSENS_FORCE, "force"),
                         (mujoco.mjtSensor.mjSENS_TORQUE, "torque")):  # fmt: skip
        sensor = spec.add_sensor()
        sensor.type, sensor.objtype = kind, mujoco.mjtObj.mjOBJ_SITE
        sensor.objname, sensor.name = site.name, f"{site.name}_{suffix}"
    return {"joints": joints, "site": site.name}


class MujocoPlant(Plant):
    """Robots and a free object held by weld constraints, simulated by MuJoCo (module docstring).

    Args:
        robots: the plant's robots (each a :class:`MobileManipulator` with a unique prefix).
        object: the plant's object.
        grasps: ``T_oi``, each robot's grasp frame in the object's CoM frame.
        dt: the step [s] (1 kHz by default).
        compliance: the welds' softness (:class:`GraspCompliance`); default the most rigid.
        clip_efforts: clip each robot's torques at its effort limits (and count it).
        grasp: ``"weld"`` (rigid grasps) or ``"contact"`` (pads held on by friction, closed
            by grippers or pressed by the team's squeeze: :class:`~coopctrl.friction.
            FrictionPads`, :meth:`slips`, :meth:`pad_normal_forces`).
        pads: the pads of ``grasp="contact"`` (default :class:`FrictionPads()`).
    """

    engine = "mujoco"

    def __init__(
        self,
        robots: list[MobileManipulator],
        object: RigidObject,
        grasps: list[pin.SE3],
        dt: float = 1e-3,
        compliance: GraspCompliance | None = None,
        clip_efforts: bool = True,
        grasp: str = "weld",
        pads: FrictionPads | None = None,
    ) -> None:
        mujoco = import_mujoco()
        super().__init__(robots, object, grasps, dt, clip_efforts)
        self.compliance = compliance or GraspCompliance()
        if not isinstance(self.compliance, GraspCompliance):
            raise ConfigurationError("compliance must be a GraspCompliance")
        if grasp not in GRASPS:
            raise ConfigurationError(f"grasp must be one of {', '.join(GRASPS)}, got {grasp!r}")
        self.grasp = grasp
        self.pads = pads or FrictionPads()
        if not isinstance(self.pads, FrictionPads):
            raise ConfigurationError("pads must be FrictionPads")
        self._mj = mujoco
        spec = mujoco.MjSpec()
        spec.modelname = "coopctrl"
        opt = spec.option
        opt.timestep = self.dt
        opt.gravity = [0.0, 0.0, -9.81]
        opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
        opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
        opt.tolerance = 1e-12
        opt.iterations = 100
        if grasp == "contact":
            opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
            opt.impratio = PAD_IMPRATIO
            opt.noslip_iterations = PAD_NOSLIP_ITERATIONS
        opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
        off = mujoco.mjtDisableBit
        flags = off.mjDSBL_LIMIT | off.mjDSBL_FRICTIONLOSS | off.mjDSBL_SPRING
        opt.disableflags = int(flags if grasp == "contact" else flags | off.mjDSBL_CONTACT)
        opt.enableflags = int(mujoco.mjtEnableBit.mjENBL_DIAGEXACT)
        layouts = [robot_spec(mujoco, spec, r) for r in self.robots]
        box = spec.worldbody.add_body()
        box.name = "object"
        _set_inertial(box, object.mass, np.zeros(3), object.inertia_body)
        box.add_freejoint().name = "object_free"
        self._normals_object = pad_normals(self.grasps)  # u_i, object axes
        for i, (grasp, layout) in enumerate(zip(self.grasps, layouts)):
            site = box.add_site()
            site.name = f"object_grasp_{i}"
            site.pos = grasp.translation.tolist()
            site.quat = _quat_wxyz(grasp.rotation)
            if self.grasp == "contact":
                self._add_pads(spec, box, grasp, self._normals_object[i], layout)
                continue
            weld = spec.add_equality()
            weld.name = f"grasp_{i}"
            weld.type = mujoco.mjtEq.mjEQ_WELD
            weld.objtype = mujoco.mjtObj.mjOBJ_SITE
            weld.name1, weld.name2 = layout["site"], site.name
            weld.solref = self.compliance.solref()
            weld.solimp = self.compliance.solimp()
        self.spec = spec
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        # each robot's joints: qpos address, kind; its dofs are contiguous, in the robot's order
        self._joints = []
        for layout in layouts:
            self._joints.append(
                [(int(m.jnt_qposadr[m.joint(name).id]), kind) for name, kind in layout["joints"]]
            )
        free = m.joint("object_free").id
        self._obj_q = int(m.jnt_qposadr[free])
        self._obj_v = int(m.jnt_dofadr[free])
        if self._obj_v != self._limit.size:
            raise ConfigurationError("internal: the object's dofs must follow the robots'")
        self._grasp_sites = [m.site(layout["site"]).id for layout in layouts]
        if self.grasp == "contact":
            self._index_pads(layouts)
        self._sensor_adr = [
            tuple(
                int(m.sensor_adr[m.sensor(f"{layout['site']}_{k}").id]) for k in ("force", "torque")
            )
            for layout in layouts
        ]
        self._object_sites = [m.site(f"object_grasp_{i}").id for i in range(self.n_robots)]
        self._offsets_body = np.array([g.translation for g in self.grasps])
        self._efc_force = self.data.efc_force
        self._bad_qacc = int(self._mj.mjtWarning.mjWARN_BADQACC)
        self._wrenches = np.zeros((self.n_robots, 6))
        self.set_configuration([pin.neutral(r.model) for r in self.robots], pin.SE3.Identity())
        self._placed = False  # a neutral pose is not a grasp: initial_state places the team

    def _add_pads(self, spec, box, grasp: pin.SE3, u: np.ndarray, layout: dict) -> None:
        """The tab on the object and the pads on the hand of one grasp (``FrictionPads``). The
        tab's outer face is the plane through the grasp point normal to ``u``; a pad is four
        spheres of diameter ``thickness`` at the corners of its square, so that it touches the
        tab at exactly four points (the cone of :class:`~coopctrl.friction.ContactWrenchCone`;
        a box-on-box pair gave two points that jumped from edge to edge of the pad). A gripper
        (``grip``) has a second pad on the tab's inner face; both close on the tab by the depth
        :meth:`_close_fingers` sets."""
        mj, pads = self._mj, self.pads
        radius = 0.5 * pads.thickness
        axes = pad_axes(u)  # object axes
        n, t1, t2 = axes.T
        tab_size = [radius, 1.5 * pads.half_size, 1.5 * pads.half_size]  # half sizes
        geoms = [("tab", box, grasp.translation - radius * n, axes, tab_size,
                  mj.mjtGeom.mjGEOM_BOX)]  # fmt: skip
        hand_body = spec.body(layout["site"] + "_ft")  # its frame is the grasp's
        for pad, side in self._pad_faces():
            offset = radius if side > 0 else -3.0 * radius  # the inner one: past the tab
            for k, (a, b) in enumerate(((-1, -1), (-1, 1), (1, -1), (1, 1))):
                centre = offset * n + pads.half_size * (a * t1 + b * t2)
                geoms.append((f"{pad}{k}", hand_body, grasp.rotation.T @ centre, np.eye(3),
                              [radius], mj.mjtGeom.mjGEOM_SPHERE))  # fmt: skip
        for name, body, centre, rotation, size, kind in geoms:
            geom = body.add_geom()
            geom.name = f"{layout['site']}_{name}"
            geom.type = kind
            geom.size = size + [0.0] * (3 - len(size))
            geom.pos = [float(c) for c in centre]
            geom.quat = _quat_wxyz(rotation)
            geom.friction = [pads.mu, 0.0, 0.0]
            geom.condim = 3
            geom.solref, geom.solimp = list(PAD_SOLREF), list(PAD_SOLIMP)
            geom.margin, geom.gap = 0.0, 0.0
            # pads touch tabs only (contype & conaffinity), never each other
            geom.contype, geom.conaffinity = (2, 1) if name == "tab" else (1, 2)
            geom.density = 0.0

    def _pad_faces(self) -> tuple[tuple[str, float], ...]:
        """Each hand's pads: their geoms' name and the side of the tab they press from (+1 the
        outer face; -1 the inner, a gripper's second finger)."""
        faces = (("pad", 1.0), ("finger", -1.0))
        return faces if self.pads.grip is not None else faces[:1]

    def _index_pads(self, layouts) -> None:
        """Each hand's pad geoms: their ids, their positions on the hand before closing, the
        side of the tab they press from (+1 outer, -1 inner), and the outer pad's normal."""
        m = self.model
        faces = self._pad_faces()
        self._pad_geoms, self._pad_sides, self._pad_pos, self._pad_normals_hand = [], [], [], []
        for i, layout in enumerate(layouts):
            ids = [m.geom(f"{layout['site']}_{pad}{k}").id for pad, _ in faces for k in range(4)]
            sides = [side for _, side in faces for _ in range(4)]
            self._pad_geoms.append(np.array(ids))
            self._pad_sides.append(np.array(sides))
            self._pad_pos.append(m.geom_pos[ids].copy())
            self._pad_normals_hand.append(self.grasps[i].rotation.T @ self._normals_object[i])
        # each pad geom's hand and column of pad_normal_forces (0 outer, 1 inner)
        self._pad_of_geom = {
            int(g): (i, 0 if side > 0 else 1)
            for i, (ids, sides) in enumerate(zip(self._pad_geoms, self._pad_sides))
            for g, side in zip(ids, sides)
        }

    def pad_normal_forces(self) -> np.ndarray:
        """Each hand's pads' normal forces on the tab at the last evaluation (N, 2) [N]: the
        outer pad's and the inner pad's (a gripper's second finger; 0 without one)."""
        d, m = self.data, self.model
        out = np.zeros((self.n_robots, 2))
        force = np.zeros(6)
        for k in range(d.ncon):
            contact = d.contact[k]
            for geom in (int(contact.geom1), int(contact.geom2)):
                pad = self._pad_of_geom.get(geom)
                if pad is not None:
                    self._mj.mj_contactForce(m, d, k, force)
                    out[pad] += force[0]
        return out

    def _close_fingers(self) -> None:
        """Close each gripper on its tab so that its fingers press with ``pads.grip`` each at
        the configuration just set: the depth the pads move in by (half from each side) is
        found by bisection on MuJoCo's contact forces (the pads' compliance is MuJoCo's soft
        contact, so the depth is about 0.1 mm a newton). A hand whose pads do not reach its
        tab (not at its grasp) is left open."""
        grip = self.pads.grip
        n = self.n_robots
        deepest = 0.5 * self.pads.thickness  # a sphere's radius: never through the tab
        lo, hi = np.zeros(n), np.full(n, deepest)
        for _ in range(40):
            depth = 0.5 * (lo + hi)
            self._set_finger_depths(depth)
            self._mj.mj_forward(self.model, self.data)
            squeezed = self.pad_normal_forces().mean(axis=1) > grip
            hi, lo = np.where(squeezed, depth, hi), np.where(squeezed, lo, depth)
        reached = hi < deepest
        self._set_finger_depths(np.where(reached, 0.5 * (lo + hi), 0.0))
        self._mj.mj_forward(self.model, self.data)

    def _set_finger_depths(self, depth: np.ndarray) -> None:
        for i in range(self.n_robots):
            shift = 0.5 * depth[i] * self._pad_sides[i][:, None] * self._pad_normals_hand[i]
            self.model.geom_pos[self._pad_geoms[i]] = self._pad_pos[i] - shift

    # -- state -------------------------------------------------------------------------------
    def _check_contact_settings(self) -> None:
        """Refuse friction grasps on contact settings other than the ones they were validated
        with (changed on ``model.opt`` after the build): measured with pyramidal cones or
        MuJoCo's defaults the QP-held box dropped at every mu (0.1-2.6 s), without the no-slip
        pass it slipped 1.4-4.2 mm."""
        opt, mj = self.model.opt, self._mj
        shipped = {"cone": int(mj.mjtCone.mjCONE_ELLIPTIC), "impratio": PAD_IMPRATIO,
                   "noslip_iterations": PAD_NOSLIP_ITERATIONS}  # fmt: skip
        for name, value in shipped.items():
            if getattr(opt, name) != value:
                raise ConfigurationError(
                    f"model.opt.{name} = {getattr(opt, name)!r}: friction grasps are validated"
                    " with elliptic cones, impratio 10 and 30 no-slip iterations only (with"
                    " pyramidal cones or MuJoCo's defaults the box dropped at every mu)"
                )

    def set_configuration(self, q_robots, object_pose: pin.SE3) -> None:
        """Every robot's ``q_i`` and the object's pose, at rest (then ``mj_forward``).

        Raises:
            ConfigurationError: friction grasps on contact settings changed after the build
                (:meth:`_check_contact_settings`).
        """
        if self.grasp == "contact":
            self._check_contact_settings()
        d = self.data
        d.qvel[:] = 0.0
        d.qacc_warmstart[:] = 0.0
        for q, joints in zip(q_robots, self._joints):
            k = 0
            for adr, kind in joints:
                if kind == "scalar":
                    d.qpos[adr] = q[k]
                    k += 1
                else:
                    d.qpos[adr] = math.atan2(q[k + 1], q[k])
                    k += 2
        d.qpos[self._obj_q : self._obj_q + 3] = object_pose.translation
        d.qpos[self._obj_q + 3 : self._obj_q + 7] = _quat_wxyz(object_pose.rotation)
        self._mj.mj_forward(self.model, d)
        self._placed = True
        if self.grasp == "contact" and self.pads.grip is not None:
            self._close_fingers()
        self.last_wrenches = self.hold_wrenches()

    def robot_state(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Robot ``i``'s ``(q_i, v_i)`` (copies) in its model's layout."""
        self._require_placed("robot_state")
        i = self._index(i)
        robot, d = self.robots[i], self.data
        q = np.empty(robot.nq)
        k = 0
        for adr, kind in self._joints[i]:
            if kind == "scalar":
                q[k] = d.qpos[adr]
                k += 1
            else:
                q[k], q[k + 1] = math.cos(d.qpos[adr]), math.sin(d.qpos[adr])
                k += 2
        return q, d.qvel[self._v_slices[i]].copy()

    def object_pose(self) -> pin.SE3:
        """The object's CoM pose."""
        self._require_placed("object_pose")
        x = self.data.qpos[self._obj_q : self._obj_q + 7]
        return pin.SE3(pin.Quaternion(x[3], x[4], x[5], x[6]).matrix(), x[:3].copy())

    def object_twist(self) -> np.ndarray:
        """``[v; w]`` (6,), world axes (MuJoCo's free joint: linear world, angular body)."""
        self._require_placed("object_twist")
        v = self.data.qvel[self._obj_v : self._obj_v + 6]
        R = self.object_pose().rotation
        return np.concatenate([v[:3], R @ v[3:]])

    def grasp_error(self) -> float:
        """Largest distance [m] between a grasp site and its site on the object (the welds'
        compliance and drift) at the last evaluation."""
        self._require_placed("grasp_error")
        x = self.data.site_xpos
        return float(
            max(np.linalg.norm(x[a] - x[b]) for a, b in zip(self._grasp_sites, self._object_sites))
        )

    # -- dynamics ----------------------------------------------------------------------------
    def _weld_wrenches(self) -> np.ndarray:
        """``F_i`` (N, 6) from the welds' constraint forces at the last evaluation."""
        d = self.data
        R = d.xmat[self.model.body("object").id].reshape(3, 3)
        efc_J = d.efc_J.reshape(-1, self.model.nv)
        kern.weld_wrenches(efc_J, d.efc_force, self._obj_v, R, self._offsets_body, self._wrenches)
        return self._wrenches.copy()

    def sensor_wrenches(self) -> np.ndarray:
        """``F_i`` (N, 6) read by the wrist force/torque sensors at the grasp sites (MuJoCo's
        ``force``/``torque`` sensors, in site axes), rotated to world axes: a second way to the
        same wrenches as the welds' constraint forces (tests compare them)."""
        d, out = self.data, np.empty((self.n_robots, 6))
        for i, (site, (f_adr, t_adr)) in enumerate(zip(self._grasp_sites, self._sensor_adr)):
            R = d.site_xmat[site].reshape(3, 3)
            out[i, :3] = -R @ d.sensordata[f_adr : f_adr + 3]
            out[i, 3:] = -R @ d.sensordata[t_adr : t_adr + 3]
        return out

    def _grasp_wrenches(self) -> np.ndarray:
        """``F_i`` (N, 6) at the last evaluation: the welds' constraint forces, or with pads
        the wrist sensors (the pad's contact wrench; the sensor body is massless)."""
        return self._weld_wrenches() if self.grasp == "weld" else self.sensor_wrenches()

    def slips(self) -> np.ndarray:
        """How far each hand has slid on the object (N, 2): the grasp site's offset from its
        site on the object in the contact plane [m] (the part along ``u_i``, the pads'
        compression, left out), and the angle between the two sites' frames [rad]. With
        welds, the welds' drift."""
        d = self.data
        R_o = self.object_pose().rotation
        out = np.empty((self.n_robots, 2))
        for i, (a, b) in enumerate(zip(self._grasp_sites, self._object_sites)):
            offset = d.site_xpos[a] - d.site_xpos[b]
            u = R_o @ self._normals_object[i]
            out[i, 0] = np.linalg.norm(offset - u * (u @ offset))
            R_ab = d.site_xmat[a].reshape(3, 3).T @ d.site_xmat[b].reshape(3, 3)
            out[i, 1] = math.acos(max(-1.0, min(1.0, 0.5 * (np.trace(R_ab) - 1.0))))
        return out

    def wrenches_for(self, torques) -> np.ndarray:
        """``F_i`` (N, 6) at the current state with these torques, without stepping."""
        self._require_placed("wrenches_for")
        self.data.qfrc_applied[: self._limit.size] = self.full_torque(torques)
        self._mj.mj_forward(self.model, self.data)
        return self._grasp_wrenches()

    def _advance(self, tau: np.ndarray) -> np.ndarray:
        d = self.data
        d.qfrc_applied[: self._limit.size] = tau
        warned = d.warning[self._bad_qacc].number
        self._mj.mj_step(self.model, d)
        if d.warning[self._bad_qacc].number != warned:
            # MuJoCo has reset its data to the model's default pose (and printed a warning):
            # what follows would be the reset, not the physics
            said = f": {_MUJOCO_WARNINGS[-1]}" if _MUJOCO_WARNINGS else ""
            raise SimulationDivergedError(
                f"the MuJoCo plant diverged at t = {self.time + self.dt:.4f} s (MuJoCo found"
                f" huge or non-finite accelerations and reset the simulation{said})"
            )
        F = self._grasp_wrenches()  # the constraint forces of the step just taken
        if not (math.isfinite(d.qacc.dot(d.qacc)) and math.isfinite(F[0, 0])):
            raise SimulationDivergedError("the MuJoCo plant diverged (non-finite accelerations)")
        return F
