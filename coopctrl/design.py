"""Controller design from a specification, with a certificate for the loop that really runs.

:func:`design_team` takes a team (the robots' models, the offline constants
:class:`~coopctrl.team.TeamConstants`: object, grasps, impedance gains, load shares,
squeeze; where the robots start; the leader's trajectory) and a :class:`DesignSpec` (period,
readings' age, wanted tracking bound and convergence time) and returns a :class:`Design`: the
estimator ``k, rho_0, rho_inf, s`` and the wrench filter, with a certificate of four parts:

1. **The sampled loop's edge.** The estimator gains are placed on the loop the controllers run
   (:class:`~coopctrl.loop.SampledLoop`: readings ``delay`` samples late through the designed
   filter, the estimate's explicit update, the object, and the static load: the hold forces'
   moment about the turning grasp points), built by the follower itself at its first step
   (:meth:`~coopctrl.controllers.FollowerController.sampled_loop`), the same computation by
   which a follower refuses a gain, and the team's with every robot's own inertia, at still
   holds at the start, a third, two thirds and the end of the path, for every readings' age
   from ``delay`` to ``delay_max``. ``k`` is at most
   :data:`~coopctrl.estimation.STABLE_GAIN_MARGIN` of the lowest edge. **The oracle**
   (``oracle=``, :func:`coopctrl.sim.oracle.closed_chain_oracle`): the Jacobian of one step
   of the Pinocchio closed chain with the designed controllers, by central differences on the
   grasp constraints, at each of those holds and ages; the design is refused when the step
   grows (spectral radius of one or more), when the model's slowest mode is not one of the
   step's (within :data:`ORACLE_TOLERANCE`), or when the step has a task-loop mode slower
   than it.
   A path whose grasp inverse kinematics comes within ``joint_margin`` of a joint's limit is
   refused (:func:`check_joint_limits`). With ``model_error`` or ``payload_error`` the team's
   loop on each plant of the set (:func:`model_set`, :meth:`~coopctrl.loop.SampledLoop.
   on_plant`) at each of those holds enters the edge, and each plant's disturbance along the
   path (what it leaves of the compensated terms, :meth:`~coopctrl.loop.SampledLoop.
   disturbance_matrix`) the lag, through the plant's loops at holds every 0.15 s, each from
   the midpoints between holds on (frozen time: the disturbance at a configuration meets that
   configuration's task-space inertias). The certificate's ``modes`` hold the nominal loop's
   slowest mode (``slowest``, what ``--verify`` on the controllers' model compares with) and
   the slowest over the set (``slowest_over_model_set``: each plant's loop and, where the
   oracle ran the worst plant, its step, the slower), which the verifying runs' still hold
   lets decay by ``e^-3``.
2. **The paper's bounds for that choice.** Theorem 2 with (29)-(30): with ``U_j`` bounding
   ``|xd_dl_j| + 3 |dDelta_j/dt|/(c_l + 1) + |xi_j rhod_j|`` (the trajectory's speed, the
   sampled loop's lag rate over ``w_l`` as (26) has it, plus ``s (rho_0 - rho_inf)``; the
   start is at rest on the path with ``x_df(0) = x_o(0)``, so ``e(0) = 0`` and the transient of
   (19) is zero), ``eps_bar = U_j/k_j`` and ``|e_j| <= xi_bar rho_j(t)``, ``xi_bar =
   tanh(eps_bar/2)``. Corollary 1 (31) and Corollary 2 then bound the estimation error by
   ``xi_bar rho_inf`` and the tracking error by ``(c_f + 1)/3 xi_bar rho_inf`` per axis
   (``rho_inf`` is chosen so that Corollary 2's ``(c_f + 1)/3 rho_inf`` meets the tolerance);
   from the convergence time ``T`` on, the same with ``rho(T)`` (along the rest of the path).
   With ``N > 2`` robots (beyond the paper) every follower gets the same ``k, rho``, the edge is
   the lowest of the team's loop (every follower estimating) and of each follower's own, and
   ``x_o - x_dl = -sum_f w_f e_f`` (the exact-model form of (19)-(20), ``w_f = (1 + c_f)/(N +
   1)``) puts ``sum_f w_f`` where Corollary 2 has ``(c_f + 1)/3``.
   The loop as run lags behind the weighted references (the ``Delta x_bar`` of (20), (31),
   zero in the paper's loop started on the path): :meth:`~coopctrl.loop.SampledLoop.
   reference_response` along the path gives it, ``lag``, and it enters both bounds:
   ``|x_dl - x_df| <= lag/w_l + ...``, ``|x_o - x_dl| <= lag/w_l + ...``; ``rho_inf`` leaves it
   room in the tolerance.
3. **The predicted peak effort** of every joint along the trajectory, times ``1 +
   effort_allowance``, the larger at every instant of (a) the inverse dynamics of each robot
   along its grasp inverse kinematics with the wrench its hand carries, its share of the
   weight, the internal-force setpoint and **the whole object's inertial and bias wrench**
   (while the followers' estimates lag behind an accelerating path the leader pulls what they
   do not: (15)'s share ``c_i`` of it under-predicted fast paths by up to 4.5 %), the largest
   over the controllers' model and each plant of a model set, and (b) given a ``path_run``,
   **the torques the designed team asks for as it runs along the path** on the controllers'
   model (one run for each age of the readings the certificate covers, the largest torque of
   any), plus the largest change a plant of the set makes to the inverse dynamics there, and
   on a model set the same runs on each of its two vertices as the plant. (b)
   holds what (a) cannot see: the robots' self-motion under the posture task (a youBot's base
   lags its hand under acceleration and the arm reaches; on a 2.76 s segment the shoulder
   needed 0.919 of its limit where (a) gave 0.873) and the errors of the loop as run.
   **The effort bound** adds to that prediction, at every instant, the largest torque each
   robot's stiffness asks for a reference error within what the certificate allows there
   (:func:`effort_at_certified_errors`: the leader's tracking error within ``lag/w_l + a
   sqrt(3) xi_bar rho(t)`` per axis group, each follower's ``x_o (-) x_df`` within ``(1 -
   w_f) xi_bar rho(t)`` per axis, Theorem 2), ``peak_effort_bound``; the design is refused
   when it exceeds a limit (``effort_bound``, the default; ``False`` refuses on the prediction
   alone). It is a bound over the position and orientation errors Theorem 2 allows; the
   velocity errors (the damping's wrench) are the run's, which no bound of the certificate
   covers. It is far above the prediction while ``rho(t)`` is wide, so the funnel starts at
   :data:`RHO0_FACTOR` times ``rho_inf`` (per axis group) unless ``rho0`` is given: the
   youBots' 5 mm design bounds 0.886 of the limits against a prediction of 0.830, where the
   paper's ``rho0 = 0.5`` bounds 13.3 x at the start (0.22 m of tracking error allowed there).
4. **What it does not certify**, said plainly (:data:`UNCERTIFIED`).

Where a specification cannot be met it raises :class:`~coopctrl.errors.ConfigurationError`
naming the item and the best achievable value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from .controllers import FollowerController, LeaderController
from .errors import ConfigurationError, DimensionError
from .estimation import (
    STABLE_GAIN_MARGIN,
    ExponentialPerformance,
    PrescribedPerformanceEstimator,
    check_impedance,
)
from .friction import JointEfforts
from .ik import solve_grasp_ik
from .loop import Mode
from .null_space import ObjectFollowingPosture, posture_reference
from .object import RigidObject, grasp_jacobian, perturbed_object
from .robot import MobileManipulator, joint_limit_distance
from .robots import perturbed
from .sharing import impedance_weight
from .team import TeamConstants
from .trajectory import MinimumJerkSE3, SE3Trajectory

__all__ = [
    "DesignSpec", "Design", "design_team", "path_configurations", "path_joint_efforts",
    "check_task_conditioning", "check_joint_limits", "model_set", "PlantModel", "HoldPoint",
    "designed_controllers", "effort_at_certified_errors", "ORACLE_TOLERANCE",
    "MODEL_SET_SEED", "RHO0_FACTOR", "UNCERTIFIED", "XI_TARGET",
]  # fmt: skip

#: The normalized error ``|e/rho|`` Theorem 2 must keep the estimator under along the
#: trajectory: the smallest gain that does so is the design's lower end for ``k``.
XI_TARGET = 0.5

#: Without a given ``rho0`` the funnel starts at this multiple of ``rho_inf`` (per axis group:
#: position, orientation): the start has ``e(0) = 0``, so its width buys nothing Theorem 2
#: uses, and the errors it allows are what the effort bound must carry (the youBots' 5 mm
#: design with the paper's ``rho0 = 0.5`` allows 0.22 m of tracking error at the start, 13 x
#: a joint's limit).
RHO0_FACTOR = 2.0

#: The seed of a specification's model set (:func:`model_set`).
MODEL_SET_SEED = 0

#: The largest difference [1/s] between the linearised loop's slowest rate and the closed-loop
#: step's (the oracle's) for the certificate to hold.
ORACLE_TOLERANCE = 0.02

#: What the certificate does not cover.
UNCERTIFIED = (
    "model errors outside the specification's set (model_error, payload_error; with none the"
    " controllers' inertial parameters are taken as the plant's: a 5 mm design measured above"
    " its bounds from 4 % link mass and inertia error); within it the set's vertices and"
    " samples are checked, not every member",
    "readings older than delay_max, and readings whose age varies within the range (jitter)",
    "sensor noise, bias, dropouts and spikes of the wrist readings",
    "Theorem 2 and its corollaries are continuous-time results: on the sampled loop they are"
    " verified by simulation (--verify), not proved",
    "the loop's edge is that of the loop linearised at still holds at the start, a third, two"
    " thirds and the end of the path (where the oracle differentiates the step as run), not"
    " at speed",
    "on the model set's plants, the posture torque a wrong joint-space inertia leaks into the"
    " task space (the linearised loop on a plant changes its task-space and object inertias and"
    " weight, not that): the step as run on the 0.05 set's worst plant decayed up to 0.05/s"
    " slower than that loop; the oracle checks the worst plant's step decays, the Monte-Carlo"
    " of --verify the set",
    "the null-space motion along the path in the joint-limit check (it follows the grasp inverse"
    " kinematics, not the posture task; the effort prediction runs the team along the path)",
    "the predicted peak effort is the team as run along the path (the Pinocchio closed chain,"
    " a run at each age of the readings, on the controllers' model and on the model set's two"
    " vertices), not over what a sampled plant of the model set adds beyond its inverse"
    " dynamics' change, nor over a delay that changes from step to step within the range:"
    " there the Monte-Carlo of --verify counts a run above it as a violation; effort_allowance"
    " covers what else differs (MuJoCo measured up to 0.1 % above Pinocchio, friction, sensor"
    " noise). The effort bound (peak_effort_bound, refused on unless effort_bound is false)"
    " adds the stiffness's torque at the position and orientation errors Theorem 2 allows, not"
    " the damping's at velocity errors, which the certificate does not bound",
    "the sampled loop's lag behind the weighted references (sampled_loop_lag) is that of the"
    " loop linearised at the start driven by the path (measured within 20 % in position on the"
    " youBots; its orientation part is under-predicted, up to 4 x, which Theorem 2's margin"
    " covered in every verified case), plus on the model set's plants their disturbance through"
    " the plant's loops at holds every 0.15 s along the path, frozen in time (on two xArm 7 within"
    " 5 % of the plant's)",
    "teams of more than two robots (the paper proves N = 2; the N-robot bounds here follow the"
    " same steps)",
)


@dataclass(frozen=True)
class DesignSpec:
    """What the design must achieve (the team's constants are given to :func:`design_team`).

    Args:
        dt: control period [s].
        tracking_tolerance: the wanted ultimate bound of the object's position tracking error
            ``|x_o - x_dl|`` (norm over the three axes) [m].
        convergence_time: by this time [s] from the start the performance bound ``rho(t)`` is
            within 10 % of ``rho_inf``.
        tracking_tolerance_orientation: the same for the rotation vector [rad]; default twice
            ``tracking_tolerance`` in rad per m.
        delay: the readings' age in samples (>= 1).
        rho0: ``rho(0)`` on every axis [m, rad] (> 1.1 ``rho_inf`` on an axis group, so that
            the funnel closes by ``convergence_time``); default :data:`RHO0_FACTOR` times the
            designed ``rho_inf`` of each axis group (the start has ``e(0) = 0``: a wider start
            buys nothing Theorem 2 uses and widens the errors, and the effort, it allows).
        filter_margin: the wrench filter at this fraction of its stable edge.
        effort_allowance: the predicted peak effort (module docstring, item 3) is multiplied
            by ``1 +`` this, for what the prediction leaves out.
        effort_bound: refuse the design when the effort bound (the prediction plus the torque
            the stiffness asks at the errors Theorem 2 allows, module docstring, item 3)
            exceeds a joint's limit (the default); ``False`` refuses on the prediction alone.
        delay_max: the readings' largest age in samples (>= ``delay``; default ``delay``):
            the loop is certified for every age from ``delay`` to this one, and the
            controllers designed for the largest (their filter's edge).
        joint_margin: a path whose grasp inverse kinematics comes closer than this to a
            joint's position limit is refused [rad or m].
        model_error: the plant's link masses, rotational inertias and centres of mass may
            each be off by up to this fraction of the controllers' (:func:`model_set`).
        payload_error: the object's mass and inertia likewise.
        model_samples: random plants of the set beside its two vertices.
        posture_kp, posture_kd: the gains of the robots' posture task in the null space
            (:class:`~coopctrl.null_space.ObjectFollowingPosture`) [1/s^2], [1/s], as the
            scenario runs it: the oracle and the run behind the effort prediction use them (a
            softer posture lets a base lag its hand further: on the youBots' 2.76 s segment
            ``kp = 9, kd = 6`` asked for 1.06 of a joint's limit where the default asks 0.919).
    """

    dt: float
    tracking_tolerance: float
    convergence_time: float
    tracking_tolerance_orientation: float | None = None
    delay: int = 1
    rho0: float | None = None
    filter_margin: float = 0.8
    effort_allowance: float = 0.1
    effort_bound: bool = True
    delay_max: int | None = None
    joint_margin: float = 0.1
    model_error: float = 0.0
    payload_error: float = 0.0
    model_samples: int = 8
    posture_kp: float = 25.0
    posture_kd: float = 10.0

    def __post_init__(self) -> None:
        for name in (
            "dt",
            "tracking_tolerance",
            "convergence_time",
            "posture_kp",
            "posture_kd",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigurationError(f"{name} must be a finite number > 0, got {value!r}")
        if self.rho0 is not None and not (
            isinstance(self.rho0, (int, float)) and math.isfinite(self.rho0) and self.rho0 > 0
        ):
            raise ConfigurationError(f"rho0 must be a finite number > 0, got {self.rho0!r}")
        tol_r = self.tracking_tolerance_orientation
        if tol_r is not None and not (math.isfinite(tol_r) and tol_r > 0):
            raise ConfigurationError(f"tracking_tolerance_orientation must be > 0, got {tol_r!r}")
        if isinstance(self.delay, bool) or not isinstance(self.delay, int) or self.delay < 1:
            raise ConfigurationError(f"delay must be an integer >= 1 (samples), got {self.delay!r}")
        top = self.delay if self.delay_max is None else self.delay_max
        if isinstance(top, bool) or not isinstance(top, int) or top < self.delay:
            raise ConfigurationError(
                f"delay_max must be an integer >= delay ({self.delay}) [samples], got {top!r}"
            )
        for name in ("model_error", "payload_error"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value < 0.5):
                raise ConfigurationError(f"{name} must be in [0, 0.5) (a fraction), got {value!r}")
        if (
            isinstance(self.model_samples, bool)
            or not isinstance(self.model_samples, int)
            or not (0 <= self.model_samples <= 64)
        ):
            raise ConfigurationError(
                f"model_samples must be an integer in [0, 64], got {self.model_samples!r}"
            )
        if not (math.isfinite(self.joint_margin) and self.joint_margin >= 0.0):
            raise ConfigurationError(f"joint_margin must be >= 0, got {self.joint_margin!r}")
        if not isinstance(self.effort_bound, bool):
            raise ConfigurationError(
                f"effort_bound must be true or false, got {self.effort_bound!r}"
            )
        if not 0.0 <= self.effort_allowance < 10.0:
            raise ConfigurationError(
                f"effort_allowance must be in [0, 10), got {self.effort_allowance!r}"
            )

    @property
    def delays(self) -> range:
        """The readings' ages the certificate covers [samples]."""
        return range(self.delay, (self.delay if self.delay_max is None else self.delay_max) + 1)

    @property
    def tolerances(self) -> np.ndarray:
        """The tolerance per axis group: ``(position [m], orientation [rad])``."""
        tol_r = self.tracking_tolerance_orientation
        return np.array([self.tracking_tolerance, 2.0 * self.tracking_tolerance if tol_r is None
                         else tol_r])  # fmt: skip


@dataclass
class Design:
    """The designed constants and their certificate.

    Attributes:
        team: the offline constants it was designed for.
        k, rho0, rho_inf: the estimator per axis (6,); s its rate [1/s].
        filter_alpha: the wrench filter's coefficient; loop_gain: the force loop's ``g``.
        certificate: a JSON-ready dict (module docstring): ``gains``, ``estimator``,
            ``edge``, ``margin``, ``predicted``, ``uncertified``.
        radius_curve: ``(k, radius)`` arrays: the sampled loop's largest eigenvalue modulus
            against the gain (one for every axis; the figure of the certificate).
        effort_path: ``(t, ratios)``: each robot's predicted ``|tau_j|/limit_j`` along the
            path, a list of (T, nv_i) arrays.
        effort_bound_path: ``(t, ratios)``: the same for the effort bound (the prediction
            plus the stiffness's torque at the certified errors); empty in a draft.
    """

    team: TeamConstants
    k: np.ndarray
    rho0: np.ndarray
    rho_inf: np.ndarray
    s: float
    filter_alpha: float
    loop_gain: float
    certificate: dict
    radius_curve: tuple
    effort_path: tuple
    effort_bound_path: tuple = ()


def _group_max(values: np.ndarray) -> np.ndarray:
    """Per axis group (position, orientation) the largest entry of a (..., 6) array."""
    v = np.abs(np.asarray(values))
    return np.array([v[..., :3].max(), v[..., 3:].max()])


def _group_norm_max(values: np.ndarray) -> np.ndarray:
    """Per axis group (position, orientation) the largest norm over three axes of the rows of
    a (T, 6) array: the measure of the bounds and the measured errors."""
    v = np.asarray(values)
    return np.array([np.linalg.norm(v[:, :3], axis=1).max(),
                     np.linalg.norm(v[:, 3:], axis=1).max()])  # fmt: skip


def _per_axis(groups) -> np.ndarray:
    return np.repeat(np.asarray(groups, dtype=float), 3)


def _sampled_times(trajectory: SE3Trajectory, step: float = 0.05) -> np.ndarray:
    end = getattr(trajectory, "end_time", None)
    if end is None or not math.isfinite(end):
        raise ConfigurationError("trajectory: the design needs one with a finite end_time")
    return np.arange(0.0, end + 1.0 + step, step)


def path_configurations(robots, grasps, q_start, trajectory, times) -> list[np.ndarray]:
    """Each robot's configuration (T, nq) along its grasp inverse kinematics on the path at
    ``times`` [s], as the controllers' posture task steers it: each solve starts from (and
    stays near, in the grasp's null space) the posture's reference there
    (:func:`~coopctrl.null_space.posture_reference`: a planar base carried with the box, the
    arm at ``q_start``), or for a robot without a planar base from the solve before."""
    out = []
    start = trajectory.pose(0.0)
    for robot, grasp, q in zip(robots, grasps, q_start):
        guess, qs = np.asarray(q, dtype=float), []
        for t in times:
            pose = trajectory.pose(float(t))
            if robot.has_planar_base:
                guess = posture_reference(robot, q, start, pose)
            guess = solve_grasp_ik(robot, pose * grasp, guess)
            qs.append(guess)
        out.append(np.array(qs))
    return out


def check_joint_limits(robots, configurations, times, margin: float) -> np.ndarray:
    """Each robot's closest approach (nq,) to its joints' position limits along the path
    [rad or m] (joints without finite limits, and unbounded revolute joints: ``inf``).

    Raises:
        ConfigurationError: a path that comes within ``margin`` of a limit, naming the robot,
            the joint, the time and the distance.
    """
    closest = []
    for i, (robot, qs) in enumerate(zip(robots, configurations)):
        distance = joint_limit_distance(robot.model, qs)
        closest.append(distance.min(axis=0))
        n, j = np.unravel_index(int(np.argmin(distance)), distance.shape)
        if distance[n, j] < margin:
            joint = _joint_of_coordinate(robot.model, int(j))
            raise ConfigurationError(
                f"joint limits: robot {i}'s joint {joint} comes {distance[n, j]:.3g} from its"
                f" position limit at t = {times[n]:.2f} s along the path's grasp inverse"
                f" kinematics (joint_margin {margin:g}); move the path, the start or the grasps"
            )
    return closest


def check_task_conditioning(robots, configurations, times) -> list[float]:
    """Each robot's smallest reciprocal 1-norm condition number of ``J M^-1 J^T`` (the inverse
    of its task-space inertia ``Lambda``, (8)) along the path, the controller's own measure of
    a singular grasp (:attr:`~coopctrl.robot.MobileManipulator.singular_rcond`).

    Raises:
        ConfigurationError: a configuration where the controller would damp ``Lambda`` (its
            grasp Jacobian near singular), naming the robot, the time and the value.
    """
    worst = []
    for i, (robot, qs) in enumerate(zip(robots, configurations)):
        zero, smallest = np.zeros(robot.nv), math.inf
        for n, q in enumerate(qs):
            terms = robot.update(q, zero)
            rcond = 0.0
            if not terms.singular:  # Lambda = A^-1 undamped
                A = terms.J @ np.linalg.solve(terms.M, terms.J.T)
                rcond = float(1.0 / (np.linalg.norm(A, 1) * np.linalg.norm(terms.Lambda, 1)))
            if not rcond >= robot.singular_rcond:
                raise ConfigurationError(
                    f"singular grasp: robot {i}'s J M^-1 J^T at t = {times[n]:.2f} s along the"
                    f" path's grasp inverse kinematics has a reciprocal condition number"
                    f" {rcond:.3g}, below its singular_rcond {robot.singular_rcond:g} (its"
                    " controller would damp Lambda there); move the path, the start or the grasps"
                )
            smallest = min(smallest, rcond)
        worst.append(smallest)
    return worst


def _joint_of_coordinate(model: pin.Model, index_q: int) -> str:
    for j in range(1, model.njoints):
        joint = model.joints[j]
        if joint.idx_q <= index_q < joint.idx_q + joint.nq:
            return model.names[j]
    return f"q[{index_q}]"


def path_joint_efforts(robots, object, grasps, q_start, trajectory, c, times,
                       configurations=None, motion_shares=None):  # fmt: skip
    """Each robot's joint torques along its grasp IK on the path, as functions of its block of
    the internal wrench (module docstring, item 3): at each instant ``tau = rnea(q, qd, qdd) -
    J^T F_i`` with ``F_i = R_o F_hat_i - J_oi^-T (c_i G_o + s_i (M_o xdd_o + C_o xd_o))``
    (world axes; ``s_i = c_i``, the nominal split of (15), unless ``motion_shares``), ``qd,
    qdd`` by central differences of the IK.

    Args:
        robots: the robot models. object: the object. grasps: the grasps ``T_oi``.
        q_start: each robot's configuration at the start (the IK's first guess).
        trajectory: the object's path. c: the load shares. times: the instants [s] (evenly
            spaced).
        configurations: the IK along the path at ``times`` if known
            (:func:`path_configurations`).
        motion_shares: each hand's share ``s_i`` of the object's inertial and bias wrench
            (default ``c``): 1 for every hand bounds the hand that carries it all while the
            others' estimates lag (what :func:`design_team` predicts).

    Returns:
        Per robot, one :class:`~coopctrl.friction.JointEfforts` per instant.
    """
    poses = [trajectory.evaluate(float(t)) for t in times]
    if configurations is None:
        configurations = path_configurations(robots, grasps, q_start, trajectory, times)
    shares = c if motion_shares is None else motion_shares
    G_o = object.bias(np.eye(3), np.zeros(3))  # [-m g; 0]
    out = []
    for i, (robot, grasp) in enumerate(zip(robots, grasps)):
        model, data = robot.model, robot.model.createData()
        efforts = []
        states = _path_derivatives(model, configurations[i], times)
        for (q, qd, qdd), (_, R, xd, xdd) in zip(states, poses):
            # the wrench (15) asks of this hand at the path's state, world axes
            f_motion = _object_wrench(object, R, xd, xdd) - G_o
            J_oi = grasp_jacobian(R @ grasp.translation)
            F_share = -np.linalg.solve(J_oi.T, c[i] * G_o + shares[i] * f_motion)
            tau = pin.rnea(model, data, q, qd, qdd)
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            J = pin.getFrameJacobian(model, data, robot.grasp_frame, pin.LOCAL_WORLD_ALIGNED)
            efforts.append(JointEfforts(tau - J.T @ F_share, -J.T @ np.kron(np.eye(2), R),
                                        robot.effort_limit))  # fmt: skip
        out.append(efforts)
    return out


def _path_effort(robots, team, q_start, trajectory, spec, models, times, configurations,
                 path_run, draft, alphas) -> tuple[list, list]:  # fmt: skip
    """Each robot's predicted ``|tau_j|/limit_j`` along the path (per robot (T, nv_i) at
    ``times``) and its peak per joint, times ``1 + effort_allowance`` (module docstring, item 3):
    at every instant the larger of

    - the inverse dynamics along the grasp IK with the whole object's inertial wrench on the
      robot's hand (:func:`path_joint_efforts`), the largest over the controllers' model and
      every plant of the model set, and
    - with ``path_run``, the torques the designed team asks for as it runs along the path on
      the controllers' model (the null-space motion and the errors of the loop as run), plus
      the largest change a plant of the set makes to the inverse dynamics there, and as it
      runs on each vertex of the model set (every mass and inertia at its bound).

    Raises:
        ConfigurationError: a joint needs more than its limit, naming it.
    """
    n = len(robots)
    F_int = team.internal_wrench_object_frame().reshape(n, 6)
    signed = []  # per model (the controllers' first), per robot: the torques (T, nv_i)
    for plant_robots, plant_object in [(robots, team.object),
                                       *((m.robots, m.object) for m in models)]:  # fmt: skip
        efforts = path_joint_efforts(plant_robots, plant_object, team.grasps, q_start,
                                     trajectory, team.c, times, configurations,
                                     np.ones(n))  # fmt: skip
        signed.append([np.array([e.offset + e.per_wrench @ F_int[i] for e in mine])
                       for i, mine in enumerate(efforts)])  # fmt: skip
    limits = [np.asarray(r.effort_limit, dtype=float) for r in robots]
    scale = 1.0 + spec.effort_allowance
    ratios = [scale * np.max([np.abs(m[i]) for m in signed], axis=0) / limits[i]
              for i in range(n)]  # fmt: skip
    peaks = [r.max(axis=0) for r in ratios]
    _refuse_effort(
        robots, peaks, scale, "the inverse dynamics with the object's inertial wrench on its hand"
    )
    if path_run is None:
        return ratios, peaks
    t_run, torques = path_run(robots, team, q_start, trajectory, draft, spec, alphas)
    # the model set's vertices (every mass and inertia at its bound) run as the plant too
    vertices = [path_run(robots, team, q_start, trajectory, draft, spec, alphas, plant_model=m)[1]
                for m in models if m.label.startswith("vertex")]  # fmt: skip
    cell = np.clip(np.searchsorted(times, t_run, side="right") - 1, 0, len(times) - 1)
    for i in range(n):
        change = np.max([np.abs(m[i] - signed[0][i]) for m in signed], axis=0)
        change_run = np.column_stack([np.interp(t_run, times, change[:, j])
                                      for j in range(change.shape[1])])  # fmt: skip
        on_run = np.max([np.abs(torques[i]) + change_run,
                         *(np.abs(v[i]) for v in vertices)], axis=0)  # fmt: skip
        on_run = scale * on_run / limits[i]
        peaks[i] = np.maximum(peaks[i], on_run.max(axis=0))
        pooled = np.zeros_like(ratios[i])  # the run's largest within each interval
        np.maximum.at(pooled, cell, on_run)
        ratios[i] = np.maximum(ratios[i], pooled)
    ran = "the designed team's run along the path, plus the model set's change to the torques"
    _refuse_effort(robots, peaks, scale, ran)
    return ratios, peaks


def effort_at_certified_errors(robots, team, configurations, times, trajectory,
                               allowed) -> list[np.ndarray]:  # fmt: skip
    """The largest torque each robot's stiffness asks for a reference error within ``allowed``
    at each of ``times``, everything else held (module docstring, item 3): with ``e = x_o (-)
    x_d`` (17) asks ``-K e`` of the acceleration, (14)-(15) make it ``V = (1 + c_i) xdd_cmd +
    ...`` and (13) and (9) ``tau = J_i^T Lambda_i J_oi V + ...``, so ``Delta tau = G e`` with
    ``G = -(1 + c_i) J_i^T Lambda_i J_oi K``; its largest ``|Delta tau_j|`` is ``r_p |G_j,p| +
    r_o |G_j,o|`` for an error within norms ``(r_p, r_o)`` over the position and orientation
    axes, ``sum_k |G_jk| E_k`` within ``E`` per axis.

    Args:
        robots: the controllers' models (their task-space inertias ``Lambda_i``).
        team: the offline constants (grasps, stiffness ``K``, load shares ``c``).
        configurations: each robot's configurations at ``times`` (:func:`path_configurations`).
        times: the instants [s]. trajectory: the object's path (its rotation gives ``J_oi``).
        allowed: per robot, a (T, 2) array of norms over the three position [m] and the three
            orientation axes [rad] its error stays within at ``times``, or a (T, 6) array of
            bounds per axis.

    Returns:
        Per robot, ``(T, nv_i)``: the largest ``|Delta tau_j|`` [N, N m] at each instant.

    Raises:
        DimensionError: ``allowed`` is not one (T, 2) or (T, 6) array per robot.
        ConfigurationError: a bound in it is negative or not finite.
    """
    T = len(times)
    if len(allowed) != len(robots):
        raise DimensionError(f"allowed: one array per robot ({len(robots)}), got {len(allowed)}")
    bounds = [np.asarray(a, dtype=float) for a in allowed]
    for i, bound in enumerate(bounds):
        if bound.ndim != 2 or bound.shape[0] != T or bound.shape[1] not in (2, 6):
            raise DimensionError(f"allowed[{i}] must have shape ({T}, 2) or ({T}, 6), got"
                                 f" {bound.shape}")  # fmt: skip
        if not np.all(np.isfinite(bound) & (bound >= 0.0)):
            raise ConfigurationError(f"allowed[{i}]: error bounds must be finite and >= 0")
    K = np.broadcast_to(np.asarray(team.K, dtype=float), (6,))
    out = []
    for i, (robot, bound) in enumerate(zip(robots, bounds)):
        rows = []
        for m, t in enumerate(times):
            terms = robot.update(configurations[i][m], np.zeros(robot.model.nv))
            R_o = trajectory.evaluate(float(t))[1]
            J_oi = grasp_jacobian(R_o @ team.grasps[i].translation)
            G = -(1.0 + team.c[i]) * (terms.J.T @ terms.Lambda @ J_oi) * K
            if bound.shape[1] == 2:
                rows.append(bound[m, 0] * np.linalg.norm(G[:, :3], axis=1)
                            + bound[m, 1] * np.linalg.norm(G[:, 3:], axis=1))  # fmt: skip
            else:
                rows.append(np.abs(G) @ bound[m])
        out.append(np.array(rows))
    return out


def _effort_bound(robots, team, configurations, times, trajectory, ratios, spec, allowed):
    """The effort bound (module docstring, item 3): per robot ``(T, nv_i)`` the predicted
    ``|tau_j|/limit_j`` plus the stiffness's torque at the certified errors, times ``1 +
    effort_allowance``; the certificate's entries for it.

    Raises:
        ConfigurationError: with ``spec.effort_bound``, a joint whose bound exceeds its limit,
            naming it and the time.
    """
    scale = 1.0 + spec.effort_allowance
    extra = effort_at_certified_errors(robots, team, configurations, times, trajectory, allowed)
    bounds = [r + scale * x / np.asarray(robot.effort_limit, dtype=float)
              for r, x, robot in zip(ratios, extra, robots)]  # fmt: skip
    i = int(np.argmax([b.max() for b in bounds]))
    m, j = np.unravel_index(int(np.argmax(bounds[i])), bounds[i].shape)
    after = times >= spec.convergence_time
    entries = {
        "peak_effort_bound": float(bounds[i][m, j]),
        "peak_effort_bound_per_joint": [b.max(axis=0).tolist() for b in bounds],
        "peak_effort_bound_after_convergence": (
            float(max(b[after].max() for b in bounds)) if after.any() else None
        ),
        "peak_effort_bound_at": {
            "robot": i,
            "joint": robots[i].joint_name(int(j)),
            "t": float(times[m]),
        },
    }
    if spec.effort_bound and bounds[i][m, j] > 1.0:
        raise ConfigurationError(
            f"effort_bound: robot {i}'s joint {robots[i].joint_name(int(j))} needs"
            f" {bounds[i][m, j]:.3g} of its limit at t = {times[m]:.2f} s with the errors the"
            f" certificate allows there (the prediction {ratios[i][m, j]:.3g} plus the"
            f" stiffness's torque at them, x {scale:g}); narrow rho0 (what is allowed before"
            " convergence), the tolerance or the stiffness K, or set effort_bound = false to"
            " refuse on the prediction alone"
        )
    return bounds, entries


def _refuse_effort(robots, peaks, scale: float, what: str) -> None:
    worst = int(np.argmax([p.max() for p in peaks]))
    if peaks[worst].max() > 1.0:
        j = int(np.argmax(peaks[worst]))
        raise ConfigurationError(
            f"effort: robot {worst}'s joint {robots[worst].joint_name(j)} needs"
            f" {peaks[worst][j]:.3f} of its limit along the path ({what}, x {scale:g}, squeeze"
            " included); lower the squeeze, the payload, the path's accelerations or the"
            " effort_allowance"
        )


def _path_derivatives(model: pin.Model, qs: np.ndarray, times: np.ndarray) -> list[tuple]:
    """``(q, qd, qdd)`` at each of ``times`` (evenly spaced) from the configurations ``qs``
    by central differences (one-sided at the ends, with zero acceleration)."""
    h, last, out = times[1] - times[0], len(times) - 1, []
    for n, q in enumerate(qs):
        a, b = max(n - 1, 0), min(n + 1, last)
        qd = pin.difference(model, qs[a], qs[b]) / ((b - a) * h)
        qdd = (pin.difference(model, q, qs[b]) - pin.difference(model, qs[a], q)) / h**2
        if a == n or b == n:
            qdd[:] = 0.0
        out.append((q, qd, qdd))
    return out


def _object_wrench(object: RigidObject, R, xd, xdd) -> np.ndarray:
    """``M_o xdd_o + C_o xd_o + G_o`` (11) at a pose's rotation and twist (world axes)."""
    return object.inertia_world(R) @ xdd + object.bias(R, xd[3:])


@dataclass(frozen=True)
class PlantModel:
    """One member of a specification's model set: the plant's robots and object (what the
    plant is, where the controllers believe the nominal models)."""

    robots: tuple
    object: RigidObject
    label: str


def model_set(robots, object, spec: DesignSpec) -> list[PlantModel]:
    """The plants a robust design is certified over (:attr:`DesignSpec.model_error`,
    ``payload_error``): the two vertices (every link's mass, rotational inertia and centre of
    mass, and the object's mass and inertia, all at ``1 + x`` or all at ``1 - x``), then
    ``model_samples`` plants with each factor uniform in ``1 +- x`` (seed
    :data:`MODEL_SET_SEED`: a verification's Monte-Carlo draws other seeds). Empty for an exact
    model."""

    x, y = spec.model_error, spec.payload_error
    if x == 0.0 and y == 0.0:
        return []
    out = [PlantModel(tuple(perturbed(r, x, None, com=True, sign=sign) for r in robots),
                      perturbed_object(object, y, None, sign), f"vertex {sign:+g}")
           for sign in (1.0, -1.0)]  # fmt: skip
    rng = np.random.default_rng(MODEL_SET_SEED)
    for j in range(spec.model_samples):
        plant_robots = tuple(perturbed(r, x, rng, com=True) for r in robots)
        out.append(PlantModel(plant_robots, perturbed_object(object, y, rng), f"sample {j}"))
    return out


def _task_inertias(robots, qs) -> tuple:
    """Each robot's task-space inertia ``Lambda`` (6, 6) at rest at its configuration in
    ``qs``, world axes [kg, kg m^2]."""
    return tuple(r.update(np.asarray(q, dtype=float), np.zeros(r.nv)).Lambda.copy()
                 for r, q in zip(robots, qs))  # fmt: skip


def _plant_loop(loop, model: PlantModel, qs, R_o):
    """``loop`` (the controllers' model at configurations ``qs``, object rotation ``R_o``) on
    the plant ``model``: its task-space inertias, object inertia and hold wrenches."""
    return loop.on_plant(_task_inertias(model.robots, qs), model.object.inertia_world(R_o))


def _model_disturbance(robots, object, model: PlantModel, configurations, times, trajectory,
                       samples: np.ndarray) -> np.ndarray:  # fmt: skip
    """What the plant ``model`` leaves of the terms the controllers compensate along the path,
    as the wrenches of :meth:`~coopctrl.loop.SampledLoop.disturbance_matrix` (T, 6 (N + 1))
    at the times ``samples`` [s] (linear between the path's ``times``): on robot ``i``
    ``-Jbar_i^T (rnea_plant - rnea_believed)(q, qd, qdd)`` along its grasp IK (gravity, bias
    and inertia), on the object ``-(plant - believed)`` of (11) along the path."""
    n = len(robots)
    d = np.zeros((len(times), 6 * (n + 1)))
    for i, (believed, plant) in enumerate(zip(robots, model.robots)):
        data_b, data_p = believed.model.createData(), plant.model.createData()
        for m, (q, qd, qdd) in enumerate(_path_derivatives(believed.model, configurations[i],
                                                           times)):  # fmt: skip
            dtau = (pin.rnea(plant.model, data_p, q, qd, qdd)
                    - pin.rnea(believed.model, data_b, q, qd, qdd))  # fmt: skip
            d[m, 6 * i : 6 * i + 6] = -believed.update(q, qd).JbarT @ dtau
    for m, t in enumerate(times):
        _p, R, xd, xdd = trajectory.evaluate(float(t))
        d[m, 6 * n :] = -(_object_wrench(model.object, R, xd, xdd)
                          - _object_wrench(object, R, xd, xdd))  # fmt: skip
    return np.stack([np.interp(samples, times, column) for column in d.T], axis=1)


@dataclass(frozen=True)
class _Estimator:
    """One pass of the estimator's design for a given ``rho_inf`` (:func:`design_team`)."""

    k: np.ndarray
    rho0: np.ndarray  # per axis group
    s: float
    U: np.ndarray
    k_xi: np.ndarray
    direction: np.ndarray
    sigma: float
    edge: float
    edges: list
    flt: object
    loops: list
    alphas: np.ndarray
    plant_loops: list

    def team_loops(self) -> list:
        """``(t, delay, loop)`` of the team's loop (every follower estimating)."""
        return [(t, d, loop) for t, d, who, loop in self.loops if who == "team"]


#: The specification's key of each axis group's tolerance.
_TOLERANCE_KEYS = ("tracking_tolerance", "tracking_tolerance_orientation")


class _UnreachableError(Exception):
    """A tolerance the design cannot reach (what limits it; ``group``: which tolerance binds,
    0 position, 1 orientation)."""

    def __init__(self, message: str, group: int) -> None:
        super().__init__(message)
        self.group = group


def _best_tolerance(attempt, tol: np.ndarray, largest: float, group) -> np.ndarray | None:
    """``tol`` with the smallest multiple (to 2 %) of its entries ``group`` (an index or a
    slice) that ``attempt`` reaches, up to ``largest``; the other tolerance as given."""

    def scaled(factor: float) -> np.ndarray:
        out = np.array(tol, dtype=float)
        out[group] *= factor
        return out

    def reaches(factor: float) -> bool:
        try:
            attempt(scaled(factor))
        except (_UnreachableError, ConfigurationError):
            return False
        return True

    lo, hi = 1.0, largest
    if hi <= lo or not reaches(hi):
        return None
    while hi / lo > 1.02:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if reaches(mid) else (mid, hi)
    return scaled(hi)


def _estimator(robots, team, points, spec, rho_inf_g, drive, followers, models=(),
               poses=()) -> _Estimator:  # fmt: skip
    """``rho0`` per axis group (the specification's, or :data:`RHO0_FACTOR` times ``rho_inf``),
    ``s`` from the convergence time, the smallest ``k`` of Theorem 2 for ``XI_TARGET``, the
    sampled loops' edge along it, and the chosen ``k`` (module docstring, item 1).

    Args:
        points: the linearisation points ``(t, q per robot)``, the start first (where the
            followers design their filters, as at their first step).
        drive: the bound of (26)'s drive without its ``xi rhod`` term, per axis group: the
            path's speed plus the lag's rate over ``w_l``.
        models: the model set (:func:`model_set`): the team's loop on each of its plants at
            every point too.
        poses: the object's pose at each point.
    """
    rho0 = RHO0_FACTOR * rho_inf_g if spec.rho0 is None else np.full(2, float(spec.rho0))
    if np.any(rho_inf_g >= rho0) or np.all(rho0 <= 1.1 * rho_inf_g):
        raise ConfigurationError(
            f"rho0 = {rho0[0]:g} must exceed rho_inf = {rho_inf_g.max():.4g} (from the"
            " tolerance) and 1.1 rho_inf on one axis group (the funnel must close to within 10 %"
            " by convergence_time); raise rho0, tighten tracking_tolerance or leave rho0 out"
        )
    # s: rho(T) - rho_inf = 0.1 rho_inf at the convergence time
    s = float(np.max(np.log(10.0 * (rho0 - rho_inf_g) / rho_inf_g))) / spec.convergence_time
    U = drive + s * (rho0 - rho_inf_g)  # Theorem 2's bound of the drive of (26)
    # the smallest k (one for every axis) keeping |e/rho| <= XI_TARGET on every axis
    k_xi = np.full(2, U.max() / (2.0 * math.atanh(XI_TARGET)))
    rho_inf = _per_axis(rho_inf_g)
    # the sampled loop as each follower builds it (itself estimating: the loop by which it
    # refuses a gain), and the team's, every follower estimating, at every point and age of
    # the readings; the filters are designed at the start, as at the first step (a tiny k at
    # construction: the gain is what is being designed)
    direction = _per_axis(k_xi)
    filters, loops, plant_loops = {}, [], []
    for m, (t, qs) in enumerate(points):
        own = []
        for i in followers:
            follower = _prepared_follower(robots, team, spec, i, qs, rho_inf, s)
            if i not in filters:
                filters[i] = follower.design_wrench_filter()
            own.append(follower.sampled_loop(spec.dt, filters[i].alpha))
        if 0 not in filters:  # the leader's own filter, designed at its first step too
            leader = _leader(robots[0], team, spec, None)
            leader.prepare(0.0, np.asarray(qs[0], dtype=float), np.zeros(robots[0].nv))
            filters[0] = leader.design_wrench_filter()
        alphas = np.array([filters[j].alpha for j in range(len(qs))])
        team_loop = _team_loop(own[0], robots, qs, followers, alphas)
        on_plants = [(j, _plant_loop(team_loop, model, qs, poses[m].rotation))
                     for j, model in enumerate(models)]  # fmt: skip
        for d in spec.delays:
            for who, x in [("team", team_loop),
                           *((f"follower {i}", o) for i, o in zip(followers, own))]:  # fmt: skip
                loops.append((t, d, who, replace(x, delay=d)))
            for j, x in on_plants:
                plant_loops.append((t, d, j, replace(x, delay=d)))
                loops.append((t, d, f"team on the plant {models[j].label}", plant_loops[-1][3]))
    edges = [(loop.gain_edge(direction), t, d, who) for t, d, who, loop in loops]  # raises
    sigma_edge, t_edge, d_edge, who_edge = min(edges)
    k_max = STABLE_GAIN_MARGIN * sigma_edge * direction
    if np.any(direction > k_max):
        raise _UnreachableError(
            f"the trajectory needs k >= {k_xi[0]:.4g} to keep |e/rho| <= {XI_TARGET} (Theorem"
            f" 2), the sampled loop accepts at most {k_max[0]:.4g} (its edge: the {who_edge}"
            f" loop at t = {t_edge:.2f} s, readings {d_edge} samples old)",
            # the group whose drive asks the most gain per unit of its funnel's width (the
            # sampled loop's gain on an axis is about k / rho_inf)
            int(np.argmax(U / rho_inf_g)),
        )
    sigma = min(max(1.0, 0.5 * sigma_edge), STABLE_GAIN_MARGIN * sigma_edge)
    return _Estimator(sigma * direction, rho0, s, U, k_xi, direction, sigma, sigma_edge, edges,
                      filters[followers[0]], loops, alphas, plant_loops)  # fmt: skip


def _linearisation_points(times: np.ndarray, trajectory: SE3Trajectory) -> list[int]:
    """Indices into ``times`` of the loop's linearisation points: the start, then a third, two
    thirds and the end of the motion (from ``start_time``, where the trajectory has one)."""
    begin = float(getattr(trajectory, "start_time", 0.0))
    end = float(trajectory.end_time)
    wanted = [0.0] + [begin + f * (end - begin) for f in (1 / 3, 2 / 3, 1.0)]
    return sorted({int(np.argmin(np.abs(times - t))) for t in wanted})


#: The spacing [s] of the holds through which a model-set plant's disturbance along the path
#: drives the loop (:func:`_lag`).
_LAG_HOLD_SPACING = 0.15


def _prepared_follower(robots, team, spec, i, qs, rho_inf, s: float = 1.0):
    """Follower ``i`` as designed (``rho_inf``, ``s``) but with a tiny ``k`` (the gain is what
    is being designed), prepared at rest at the configurations ``qs``: its
    :meth:`~coopctrl.controllers.FollowerController.sampled_loop` is the loop there (which
    ``rho_inf`` enters, not ``rho0``)."""
    rho0 = RHO0_FACTOR * np.asarray(rho_inf, dtype=float)
    follower = _follower(robots[i], team, i, rho0, rho_inf, s,
                         np.full(6, 1e-9), np.asarray(team.c), spec)  # fmt: skip
    follower.prepare(0.0, np.asarray(qs[i], dtype=float), np.zeros(robots[i].nv))
    return follower


def _team_loop(own, robots, qs, followers, alphas):
    """The team's loop from a follower's ``own``: every follower estimating, every robot's own
    task-space inertia at ``qs`` (the designer knows them; a follower assumes the others are
    like itself unless they were shared) and each robot's filter ``alphas``."""
    return replace(own, followers=followers, Lambdas=_task_inertias(robots, qs), alpha=alphas)


def _lag_holds(robots, team, spec, followers, models, configurations, times, trajectory):
    """Per plant of the model set, ``(t, loop)`` every :data:`_LAG_HOLD_SPACING` along the
    path: the team's loop at the path's configurations there (the controllers' model, on that
    plant); its ``rho_inf``, filters and readings' age are the estimator pass's (:func:`_lag`
    sets them)."""
    if not models:
        return []
    step = max(1, round(_LAG_HOLD_SPACING / float(times[1] - times[0])))
    picked = sorted({*range(0, len(times), step), len(times) - 1})
    holds = [[] for _ in models]
    placeholder = np.full(6, 0.25)  # rho_inf and the filters: set by _lag
    for m in picked:
        qs = [np.asarray(q[m], dtype=float) for q in configurations]
        follower = _prepared_follower(robots, team, spec, followers[0], qs, placeholder)
        x = _team_loop(follower.sampled_loop(spec.dt, 0.5), robots, qs, followers,
                       np.full(len(robots), 0.5))  # fmt: skip
        R_o = trajectory.pose(float(times[m])).rotation
        for j, model in enumerate(models):
            holds[j].append((float(times[m]), _plant_loop(x, model, qs, R_o)))
    return holds


def _lag(est: _Estimator, reference: np.ndarray, w, followers, dt: float, disturbances=(),
         lag_holds=()):  # fmt: skip
    """The sampled loop's lag ``x_o - sum_i w_i x_di`` behind the weighted references along
    the path (the ``Delta x_bar`` of (20), (31)), the largest over the readings' ages and the
    model set's plants, and its rate: per axis group the largest norm over three axes [m, rad;
    /s].

    The path drives the loop linearised at the start; on a plant of the set its disturbance
    along the path (:func:`_model_disturbance`) is added through that plant's loops along the
    path (``lag_holds``, :func:`_lag_holds`), each from the midpoints between holds on (frozen
    time): the disturbance at a configuration meets the task-space inertias of that
    configuration (a fixed arm's hand that turns with the box is nearly free about its
    approach axis at one hold and held at another: driving the start's loop with the path's
    disturbance predicted a turn of 0.15 rad on two xArm 7 at 2 % model error where the plant
    turned 1.8 mrad; the frozen-time loop comes within 5 % of the plant's)."""
    start, oldest = est.loops[0][0], max(d for _t, d, _who, _loop in est.loops)
    rho_inf = est.loops[0][3].rho_inf
    weights, n_f = w[list(followers)], len(followers)

    def delta(x_o, x_df):
        return x_o - np.einsum("i,tij->tj", weights, x_df) - w[0] * reference[:, :6]

    deltas = [delta(*loop.reference_response(est.k, reference))
              for t, _d, loop in est.team_loops() if t == start]  # fmt: skip
    for j, (disturbance, holds) in enumerate(zip(disturbances, lag_holds)):
        x_o, x_df = next(loop for t, d, plant, loop in est.plant_loops
                         if t == start and d == oldest and plant == j).reference_response(
                             est.k, reference)  # fmt: skip
        holds = [(t, replace(x, rho_inf=rho_inf, alpha=est.alphas, delay=oldest))
                 for t, x in holds]  # fmt: skip
        z = _frozen_time_states(holds, est.k, disturbance, dt)
        x_df = x_df + z[:, 12 : 12 + 6 * n_f].reshape(z.shape[0], n_f, 6)
        deltas.append(delta(x_o + z[:, :6], x_df))
    lag, rate = np.zeros(2), np.zeros(2)
    for d in deltas:
        lag = np.maximum(lag, _group_norm_max(d))
        rate = np.maximum(rate, _group_norm_max(np.gradient(d, dt, axis=0)))
    return lag, rate


def _frozen_time_states(holds, k, disturbance: np.ndarray, dt: float) -> np.ndarray:
    """The states (T, size) of the loops ``holds`` (``(t, loop)`` in time order, one layout)
    from rest, driven by ``disturbance`` (T, 6 (N + 1)) sampled every ``dt`` from 0: each
    hold's transition from the midpoint before it to the midpoint after it."""
    times = np.array([t for t, _loop in holds])
    switch = np.concatenate([[-np.inf], 0.5 * (times[1:] + times[:-1]), [np.inf]])
    samples = np.arange(disturbance.shape[0]) * dt
    states = z = None
    for m, (_t, loop) in enumerate(holds):
        A, E = loop.matrix(k), loop.disturbance_matrix(k)
        if states is None:
            states, z = np.empty((disturbance.shape[0], A.shape[0])), np.zeros(A.shape[0])
        for n in np.flatnonzero((samples >= switch[m]) & (samples < switch[m + 1])):
            z = A @ z + E @ disturbance[n]
            states[n] = z
    return states


def _reference_samples(trajectory: SE3Trajectory, dt: float) -> np.ndarray:
    """The leader's reference ``(x_dl, xd_dl, xdd_dl)`` (T, 18) every ``dt`` to a second past
    its end, relative to its first pose (position, rotation vector in world axes)."""
    p0, R0, _, _ = trajectory.evaluate(0.0)
    times = np.arange(0.0, trajectory.end_time + 1.0, dt)
    out = np.empty((times.size, 18))
    for n, t in enumerate(times):
        p, R, xd, xdd = trajectory.evaluate(float(t))
        out[n, :3], out[n, 3:6] = p - p0, pin.log3(R @ R0.T)
        out[n, 6:12], out[n, 12:] = xd, xdd
    return out


def design_team(
    robots: list[MobileManipulator],
    team: TeamConstants,
    q_start: list[np.ndarray],
    trajectory: SE3Trajectory,
    spec: DesignSpec,
    oracle=None,
    path_run=None,
) -> Design:
    """Design a team's estimators for ``spec`` and certify them (module docstring).

    Args:
        robots: the models the controllers will believe; robot 0 leads, the others follow.
        team: the offline constants: object, grasps, impedance gains, load shares, squeeze
            and (optionally) the shared task-space inertias.
        q_start: each robot's configuration at the start (its grasp at ``trajectory``'s
            first pose, at rest).
        trajectory: the leader's desired trajectory (finite ``end_time``).
        spec: what to achieve.
        oracle: ``oracle(robots, team, hold, design, spec)``, the loop as it runs at a
            :class:`HoldPoint` (an object with its ``modes``, slowest first, and its spectral
            ``radius``), checked against the linearised loop's at every hold of the path and
            readings' age: :func:`coopctrl.sim.oracle.closed_chain_oracle`, the closed-loop
            step's Jacobian (what ``coopctrl design`` passes); ``None`` leaves it out
            (``modes.oracle`` says "not run").
        path_run: ``path_run(robots, team, q_start, trajectory, design, spec, alphas,
            plant_model=None)``, the torques the designed team asks for along the path as it
            runs on the controllers' model (or on ``plant_model``, a plant of the model set),
            ``(t, per robot (K, nv_i))``: the peak effort covers them
            (:func:`coopctrl.sim.oracle.closed_chain_path_torques`, what ``coopctrl design``
            passes); ``None``: the inverse dynamics along the grasp IK alone.

    Raises:
        ConfigurationError: naming what cannot be met and the best achievable value.
    """
    if not isinstance(team, TeamConstants):
        raise ConfigurationError(f"team must be a TeamConstants, got {type(team).__name__}")
    n = len(team.c)
    if not len(robots) == len(q_start) == n:
        raise ConfigurationError(
            f"robots, q_start: one per robot of the team ({n}), got {len(robots)}, {len(q_start)}"
        )
    object, grasps, c = team.object, team.grasps, np.asarray(team.c, dtype=float)
    D, K = np.broadcast_to(team.D, (6,)), np.broadcast_to(team.K, (6,))
    for j in range(6):
        check_impedance(D[j], K[j], spec.dt, j)
    followers = tuple(range(1, n))
    w = np.array([impedance_weight(ci, n) for ci in c])
    # with Delta = x_o - sum_i w_i x_di (the lag of (20), (31)) and Theorem 2's e_f =
    # (x_o - x_df)/(1 - w_f): w_l (x_o - x_dl) = Delta - sum_f w_f (1 - w_f) e_f, and
    # x_dl - x_df = (x_dl - x_o) + (1 - w_f) e_f. Per unit of |e|:
    a_track = float(sum(w[f] * (1.0 - w[f]) for f in followers)) / w[0]  # (c_f + 1)/3, N = 2
    a_est = a_track + float(max(1.0 - w[f] for f in followers))  # 1 for N = 2
    times = _sampled_times(trajectory)
    speed = _group_max([trajectory.evaluate(float(t))[2] for t in times])
    reference = _reference_samples(trajectory, spec.dt)
    configurations = path_configurations(robots, grasps, q_start, trajectory, times)
    closest_to_limits = check_joint_limits(robots, configurations, times, spec.joint_margin)
    conditioning = check_task_conditioning(robots, configurations, times)
    points = [(float(times[m]), [qs[m] for qs in configurations])
              for m in _linearisation_points(times, trajectory)]  # fmt: skip
    poses = [trajectory.pose(t) for t, _ in points]
    models = model_set(robots, object, spec)
    samples = np.arange(reference.shape[0]) * spec.dt
    disturbances = [_model_disturbance(robots, object, m, configurations, times, trajectory,
                                       samples) for m in models]  # fmt: skip
    lag_holds = _lag_holds(robots, team, spec, followers, models, configurations, times,
                           trajectory)  # fmt: skip

    def attempt(tol):
        # rho_inf: Corollary 2's ultimate bound (c_f + 1)/3 rho_inf per axis, its norm over
        # three axes, at the tolerance less the sampled loop's lag (a second pass, once known);
        # the lag's rate enters (26)'s drive
        lag = lag_rate = np.zeros(2)
        for _ in range(2):
            room = tol - lag / w[0]
            if np.any(room <= 0.0):
                raise _UnreachableError(
                    f"the sampled loop alone lags {lag[0]:.3g} m / {lag[1]:.3g} rad behind the"
                    " weighted references along this path",
                    int(np.argmin(room)),
                )
            rho_inf_g = room / (a_track * math.sqrt(3.0))
            drive = speed + lag_rate / w[0]
            est = _estimator(robots, team, points, spec, rho_inf_g, drive, followers, models,
                             poses)  # fmt: skip
            lag, lag_rate = _lag(est, reference, w, followers, spec.dt, disturbances,
                                 lag_holds)  # fmt: skip
        return rho_inf_g, est, lag, lag_rate

    tol = spec.tolerances
    try:
        rho_inf_g, est, lag, lag_rate = attempt(tol)
    except _UnreachableError as exc:
        # the binding tolerance alone, or (the orientation's following the position's, or
        # that alone reaching nothing) both by one factor; the search ends where rho_inf
        # would reach 0.9 of a given rho0, or at 100 x the tolerance
        group = exc.group
        largest = (np.full(2, 100.0) if spec.rho0 is None
                   else 0.9 * spec.rho0 * a_track * math.sqrt(3.0) / tol)  # fmt: skip
        best = None
        if spec.tracking_tolerance_orientation is not None:
            best = _best_tolerance(attempt, tol, float(largest[group]), group)
        if best is None:
            best = _best_tolerance(attempt, tol, float(np.min(largest)), slice(None))
            what = None if best is None else f"about {best[0]:.3g} m / {best[1]:.3g} rad"
        else:
            what = f"about {best[group]:.3g} {('m', 'rad')[group]}"
        reachable = what or (
            "none up to 100 x the tolerance"
            if spec.rho0 is None
            else f"none with rho0 = {spec.rho0:g} (raise it)"
        )
        raise ConfigurationError(
            f"{_TOLERANCE_KEYS[exc.group]}: {exc} (dt = {spec.dt:g} s, delay = {spec.delay}); the"
            f" best achievable tolerance is {reachable} (or a shorter dt, a slower or"
            " shorter-converging spec)"
        ) from None
    k, s, flt, sigma, sigma_edge = est.k, est.s, est.flt, est.sigma, est.edge
    loop = est.team_loops()[0][2]  # the team's at the start, the readings' first age
    rho_inf, rho0 = _per_axis(rho_inf_g), _per_axis(est.rho0)
    direction = est.direction
    edge = sigma_edge * direction
    eps_bar = est.U / (sigma * est.k_xi)  # (29) with eps(0) = 0
    xi_bar = np.tanh(0.5 * eps_bar)  # (30) with eps(0) = 0
    # |e| <= xi_bar rho(t) for all t: from the convergence time on, rho(T) bounds rho(t)
    rho_T = rho_inf_g + (est.rho0 - rho_inf_g) * math.exp(-s * spec.convergence_time)
    e_ult, e_after = math.sqrt(3.0) * xi_bar * rho_inf_g, math.sqrt(3.0) * xi_bar * rho_T
    track_ult, track_after = lag / w[0] + a_track * e_ult, lag / w[0] + a_track * e_after
    est_ult, est_after = lag / w[0] + a_est * e_ult, lag / w[0] + a_est * e_after
    draft = Design(team, k, rho0, rho_inf, s, float(flt.alpha), float(flt.gain), {}, (), ())
    ratios, peak_joint = _path_effort(robots, team, q_start, trajectory, spec, models, times,
                                      configurations, path_run, draft, est.alphas)  # fmt: skip
    peak = float(max(p.max() for p in peak_joint))
    # the errors Theorem 2 allows along the path: the leader's tracking error per axis group,
    # each follower's x_o (-) x_df = (1 - w_f) e_f per axis
    rho_t = rho_inf_g + (est.rho0 - rho_inf_g) * np.exp(-s * times)[:, None]
    allowed = [lag / w[0] + a_track * math.sqrt(3.0) * xi_bar * rho_t]
    allowed += [np.repeat((1.0 - w[f]) * xi_bar * rho_t, 3, axis=1) for f in followers]
    bounds, bound_entries = _effort_bound(robots, team, configurations, times, trajectory,
                                          ratios, spec, allowed)  # fmt: skip
    scales = np.linspace(0.05, 1.2, 47) * sigma_edge
    radius = np.array([loop.radius(x * direction) for x in scales])
    radius_curve = (scales * direction[0], radius)
    # the slowest mode of the team's loop at every point and age, and the oracle's
    slowest, holds = [], []
    for t, d, team_loop in est.team_loops():
        mode = team_loop.modes(k)[0]
        slowest.append({"t": t, "delay": d, "rate": mode.rate, "frequency": mode.frequency})
        m = [pt for pt, _ in points].index(t)
        holds.append(HoldPoint(t, poses[m], points[m][1], d, mode, team_loop.radius(k),
                               est.alphas))  # fmt: skip
    # on a model set, the oracle also runs the worst plant's (the largest radius at k) at the
    # start, the end and the hold whose loop on a plant has the lowest edge, readings at their
    # oldest
    binding = min(((e, t) for e, t, _d, who in est.edges if who.startswith("team on the plant")),
                  default=None)  # fmt: skip
    plant_times = {points[0][0], points[-1][0]} | (set() if binding is None else {binding[1]})
    for t in sorted({t for t, _d, _j, _x in est.plant_loops} & plant_times):
        on = [(x.radius(k), j, x) for t_, d, j, x in est.plant_loops
              if t_ == t and d == spec.delays[-1]]  # fmt: skip
        r, j, worst = max(on, key=lambda row: row[0])
        m = [pt for pt, _ in points].index(t)
        holds.append(HoldPoint(t, poses[m], points[m][1], spec.delays[-1], worst.modes(k)[0], r,
                               est.alphas, models[j]))  # fmt: skip
    design = Design(team, k, rho0, rho_inf, s, float(flt.alpha), float(flt.gain), {},
                    radius_curve, (times, ratios), (times, bounds))  # fmt: skip
    checked = None if oracle is None else _check_oracle(oracle, robots, team, holds, design, spec)
    on_set = _slowest_over_model_set(est, k, models, checked)
    certificate = {
        "gains": {
            "D": D.tolist(),
            "K": K.tolist(),
            "c": c.tolist(),
            "internal_wrench": team.internal_wrench.tolist(),
        },
        "estimator": {
            "k": k.tolist(),
            "rho0": rho0.tolist(),
            "rho_inf": rho_inf.tolist(),
            "s": s,
        },
        "filter": {
            "alpha": float(flt.alpha),
            "loop_gain": float(flt.gain),
            "delay": spec.delays[-1],
        },
        "edge": {
            "k": edge.tolist(),
            "k_instantaneous_readings": (
                replace(loop, alpha=None).gain_edge(direction) * direction
            ).tolist(),
            "k_without_static_load": (
                replace(loop, hold_wrenches=None).gain_edge(direction) * direction
            ).tolist(),
            "loops": [
                {"t": t, "delay": d, "loop": who, "k": (e * direction).tolist()}
                for e, t, d, who in est.edges
            ],
            "radius_at_k": max(x.radius(k) for _t, _d, _w, x in est.loops),
            "fraction_of_edge": float(sigma / sigma_edge),
        },
        "modes": {
            "slowest": max(slowest, key=lambda m: m["rate"]),
            "along_path": slowest,
            "slowest_over_model_set": on_set,
            "oracle": checked if checked is not None else "not run",
        },
        "margin": STABLE_GAIN_MARGIN,
        "predicted": {
            "trajectory_speed_max": speed.tolist(),
            "theorem2_U": est.U.tolist(),
            "sampled_loop_lag": lag.tolist(),
            "theorem2_xi_bar": xi_bar.tolist(),
            "max_abs_xi": float(xi_bar.max()),
            "estimation_error_ultimate_m": float(est_ult[0]),
            "estimation_error_ultimate_rad": float(est_ult[1]),
            "tracking_error_ultimate_m": float(track_ult[0]),
            "tracking_error_ultimate_rad": float(track_ult[1]),
            "estimation_error_after_convergence_m": float(est_after[0]),
            "estimation_error_after_convergence_rad": float(est_after[1]),
            "tracking_error_after_convergence_m": float(track_after[0]),
            "tracking_error_after_convergence_rad": float(track_after[1]),
            "corollary2_tracking_bound_m": float(tol[0]),
            "peak_effort_ratio": peak,
            "peak_effort_ratio_per_joint": [p.tolist() for p in peak_joint],
            **bound_entries,
        },
        "spec": {
            "dt": spec.dt,
            "delay": spec.delay,
            "tracking_tolerance": float(tol[0]),
            "tracking_tolerance_orientation": float(tol[1]),
            "convergence_time": spec.convergence_time,
            "effort_allowance": spec.effort_allowance,
            "effort_bound": spec.effort_bound,
        },
        "uncertified": list(UNCERTIFIED),
    }
    certificate["robust"] = _robust_section(est, spec, models, robots, object, points, poses)
    certificate["predicted"]["sampled_loop_lag_rate"] = lag_rate.tolist()
    certificate["predicted"]["task_inertia_rcond_min"] = conditioning  # per robot, > singular_rcond
    certificate["predicted"]["closest_to_joint_limits"] = [  # null: a joint without limits
        [float(v) if math.isfinite(v) else None for v in x] for x in closest_to_limits
    ]
    certificate["spec"]["delay_max"] = spec.delays[-1]
    certificate["spec"]["joint_margin"] = spec.joint_margin
    certificate["spec"]["posture"] = {"kp": spec.posture_kp, "kd": spec.posture_kd}
    certificate["spec"]["path_end"] = float(trajectory.end_time)
    design.certificate = certificate
    return design


def _robust_section(est, spec, models, robots, object, points, poses) -> dict:
    """The model set the certificate holds for and its margins: the largest ``x`` at which the
    team's loop at the start is still stable on both vertices of ``+-x`` (links and object
    alike), and the largest number of samples the readings may be older than ``delay_max``."""

    t0, qs = points[0]
    nominal = next(loop for t, d, loop in est.team_loops() if t == t0 and d == spec.delays[-1])

    def stable_at(x: float) -> bool:
        for sign in (1.0, -1.0):
            model = PlantModel(tuple(perturbed(r, x, None, com=True, sign=sign) for r in robots),
                               perturbed_object(object, x, None, sign), "")  # fmt: skip
            if _plant_loop(nominal, model, qs, poses[0].rotation).radius(est.k) >= 1.0:
                return False
        return True

    lo, hi = 0.0, 0.49
    if stable_at(hi):
        lo = hi
    while hi - lo > 0.005:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable_at(mid) else (lo, mid)
    extra = 0
    while extra < 20 and replace(nominal, delay=spec.delays[-1] + extra + 1).radius(est.k) < 1.0:
        extra += 1
    worst = min(((e, who) for e, _t, _d, who in est.edges if who.startswith("team on")),
                default=(None, None))  # fmt: skip
    return {
        "model_error": spec.model_error,
        "payload_error": spec.payload_error,
        "plants": [m.label for m in models],
        "seed": MODEL_SET_SEED,
        "edge_worst_plant": None if worst[0] is None else (worst[0] * est.direction).tolist(),
        "worst_plant": worst[1],
        "margin_model_error": lo,
        "margin_extra_delay_samples": extra,
        "delays": list(spec.delays),
    }


@dataclass(frozen=True)
class HoldPoint:
    """A still hold at which an oracle checks the linearised loop (:func:`design_team`).

    Attributes:
        t: the path's time [s]. pose: the object's pose there. q: each robot's configuration.
        delay: the readings' age [samples]. model: the linearised loop's slowest mode there;
        radius: its spectral radius at the designed gains.
        alphas: each robot's wrench filter, as designed at the start.
        plant: the plant of a model set the loop runs on (:func:`model_set`), or ``None``:
            the controllers' models are the plant's.
    """

    t: float
    pose: pin.SE3
    q: list
    delay: int
    model: Mode
    radius: float
    alphas: np.ndarray
    plant: PlantModel | None = None


def _same_mode(step: Mode, model: Mode) -> bool:
    """Whether a mode of the closed-loop step is the model's: the rate within
    :data:`ORACLE_TOLERANCE`, the frequency within 5 % and 0.02 Hz."""
    close = abs(step.frequency - model.frequency) <= 0.05 * model.frequency + 0.02
    return abs(step.rate - model.rate) <= ORACLE_TOLERANCE and close


def _slowest_over_model_set(est, k: np.ndarray, models, checked) -> dict | None:
    """The slowest mode of the loops the certificate covers on a model set's plants (``None``
    without a model set): each plant's linearised loop at every point and age, at the gains
    ``k``, and where the oracle ran a plant's closed-loop step (the worst plant), the step's;
    the slowest of all (a wrong inertia's posture torque leaks into the task space and slows
    the step beyond the plant's loop: -0.047/s where the loop says -0.070/s on a 3 % set of the
    youBots, whose nominal slowest is -0.202/s)."""
    if not models:
        return None
    rows = []
    for t, d, j, loop in est.plant_loops:
        mode = loop.modes(k)[0]
        rows.append({"t": t, "delay": d, "plant": models[j].label, "rate": mode.rate,
                     "frequency": mode.frequency, "from": "linearised loop"})  # fmt: skip
    for row in checked or ():
        if row["plant"] != "nominal":
            step = row["closed_loop_step"]
            rows.append({"t": row["t"], "delay": row["delay"], "plant": row["plant"],
                         "rate": step["rate"], "frequency": step["frequency"],
                         "from": "closed-loop step"})  # fmt: skip
    return max(rows, key=lambda m: m["rate"])


def _check_oracle(oracle, robots, team, holds, design, spec) -> list[dict]:
    """Each hold's closed-loop step as the oracle gives it (``oracle(robots, team, hold,
    design, spec)``: a :class:`~coopctrl.sim.oracle.StepJacobian`, its spectral ``radius`` and
    its modes split into the task loop's and the robots' self-motion's) beside the linearised
    loop's.

    The linearised loop is the task loop's (the object, the filters, the estimators, the
    readings in flight); the posture task in each robot's null space is not in it. Its modes,
    ``s^2 + kd s + kp = 0`` per self-motion direction for the posture's gains (a double root at
    ``-5``/s for :class:`~coopctrl.null_space.ObjectFollowingPosture`'s; the closed chain
    splits it, -4.67 and -5.38/s measured on two fixed xArm 7), are the step's own: compared
    with nothing, certified by the step's radius, reported (``self_motion``). The model's
    slowest mode must be one of the step's (a task-loop mode that drags the bases along can
    lie in the self-motion: found there, it is the one compared) and no task-loop mode of the
    step slower than it.

    On a model set's plant the linearised loop leaves out the posture torque a wrong inertia
    leaks into the task space (:data:`UNCERTIFIED`): there the step must decay, and the two
    are compared (``agree``) without refusing.

    Raises:
        ConfigurationError: the step as run grows (a radius of one or more), or, on the
            controllers' own model, the model's slowest mode is not one of the step's or a
            task-loop mode of the step is slower than it by more than
            :data:`ORACLE_TOLERANCE`, naming both (the model does not describe the loop that
            runs: nothing is certified).
    """
    checked = []
    for hold in holds:
        measured = oracle(robots, team, hold, design, spec)
        task, posture = measured.split_modes()
        if not task:
            raise ConfigurationError(
                f"the oracle saw no mode of the task loop at t = {hold.t:.2f} s"
            )
        model = hold.model
        # the model's slowest mode as the step has it: among the task loop's modes, or among
        # the self-motion's when the mode drags the bases along (-4.263/s in both on the
        # heterogeneous pair at 0.5 ms, its eigenvector 0.991 in the self-motion)
        same = [m for m in (*task, *posture) if _same_mode(m, model)]
        plant = min(same, key=lambda m: abs(m.rate - model.rate)) if same else task[0]
        posture = [m for m in posture if m is not plant]
        label = "nominal" if hold.plant is None else hold.plant.label
        row = {"t": hold.t, "delay": hold.delay, "plant": label,
               "model": {"rate": model.rate, "frequency": model.frequency,
                         "radius": hold.radius},
               "closed_loop_step": {"rate": plant.rate, "frequency": plant.frequency,
                                    "radius": measured.radius},
               "self_motion": None if not posture else {
                   "rate": posture[0].rate, "frequency": posture[0].frequency},
               # the model's slowest is the step's, and no task mode of the step is slower
               "agree": bool(same) and task[0].rate <= model.rate + ORACLE_TOLERANCE}  # fmt: skip
        where = (f"at t = {hold.t:.2f} s (readings {hold.delay} sample"
                 f"{'s' * (hold.delay > 1)} old, the {label} plant)")  # fmt: skip
        if not measured.radius < 1.0:
            raise ConfigurationError(
                f"the closed-loop step as run grows {where}: spectral radius"
                f" {measured.radius:.6f} (the model's {hold.radius:.6f}), its slowest mode"
                f" {plant.rate:+.3f}/s at {plant.frequency:.2f} Hz; nothing is certified"
            )
        if not row["agree"] and hold.plant is None:
            slowest = task[0] if task[0].rate > model.rate + ORACLE_TOLERANCE else plant
            raise ConfigurationError(
                f"the linearised loop and the closed-loop step disagree {where}: the model's"
                f" slowest mode {model.rate:+.3f}/s at {model.frequency:.2f} Hz, the step's"
                f" {slowest.rate:+.3f}/s at {slowest.frequency:.2f} Hz (tolerance"
                f" {ORACLE_TOLERANCE:g}/s); nothing is certified"
            )
        checked.append(row)
    return checked


def _follower(robot, team, index, rho0, rho_inf, s, k, c, spec, alpha=None):
    perf = ExponentialPerformance(rho0, rho_inf, s)
    estimator = PrescribedPerformanceEstimator(perf, k, c=float(c[index]), n_robots=len(c))
    posture = ObjectFollowingPosture(spec.posture_kp, spec.posture_kd)
    return FollowerController(robot, team, index, estimator, posture,
                              period=spec.dt, delay=spec.delays[-1], wrench_filter=alpha,
                              filter_margin=spec.filter_margin)  # fmt: skip


def designed_controllers(robots, team, trajectory, design: Design, spec: DesignSpec,
                         alphas=None, rho0=None) -> list:  # fmt: skip
    """The designed team's controllers, leader first, built on ``robots`` (the models they
    believe: give each its own copy, not the plant's), the leader on ``trajectory``, the
    followers with the designed estimator (``rho0`` instead of the designed one if given), the
    period and the readings' largest age of ``spec``, each with its filter ``alphas[i]`` or
    designing its own at its first step."""
    n = len(robots)
    alphas = [None] * n if alphas is None else [float(a) for a in alphas]
    rho0 = design.rho0 if rho0 is None else rho0
    c = np.asarray(team.c)
    followers = [_follower(robots[i], team, i, rho0, design.rho_inf, design.s, design.k, c,
                           spec, alphas[i]) for i in range(1, n)]  # fmt: skip
    return [_leader(robots[0], team, spec, alphas[0], trajectory), *followers]


def _leader(robot, team, spec, alpha, path=None) -> LeaderController:
    """The leader on ``path`` (default: held still at the identity; its filter design does not
    depend on it)."""
    path = MinimumJerkSE3([pin.SE3.Identity()] * 2, [1.0]) if path is None else path
    posture = ObjectFollowingPosture(spec.posture_kp, spec.posture_kd)
    return LeaderController(robot, team, 0, path, posture, period=spec.dt,
                            delay=spec.delays[-1], wrench_filter=alpha,
                            filter_margin=spec.filter_margin)  # fmt: skip
