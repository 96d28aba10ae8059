"""Controller design from a specification, with a certificate for the loop that really runs.

:func:`design_team` takes a team (robot models, object, grasps, where the robots start, the
leader's trajectory) and a :class:`DesignSpec` (period, readings' age, wanted tracking bound
and convergence time, impedance gains, squeeze) and returns a :class:`Design`: the estimator
``k, rho_0, rho_inf, s``, the load shares, the internal-force setpoint and the wrench filter,
with a certificate of four parts:

1. **The sampled loop's edge.** The estimator gains are placed on the loop the controllers run
   (:class:`~coopctrl.loop.SampledLoop`: readings ``delay`` samples late through the designed
   filter, the estimate's explicit update, the object), built by the follower itself at its
   first step (:meth:`~coopctrl.controllers.FollowerController.sampled_loop`), the same
   computation by which a follower refuses a gain. ``k`` is at most
   :data:`~coopctrl.estimation.STABLE_GAIN_MARGIN` of that edge.
2. **The paper's bounds for that choice.** Theorem 2 with (29)-(30): with ``U_j`` bounding
   ``|xd_dl_j| + |xi_j rhod_j|`` (the trajectory's speed plus ``s (rho_0 - rho_inf)``; the
   start is at rest on the path with ``x_df(0) = x_o(0)``, so ``e(0) = 0`` and the transient of
   (19) is zero), ``eps_bar = U_j/k_j`` and ``|e_j| <= xi_bar rho_j(t)``, ``xi_bar =
   tanh(eps_bar/2)``. Corollary 1 (31) and Corollary 2 then bound the estimation error by
   ``xi_bar rho_inf`` and the tracking error by ``(c_f + 1)/3 xi_bar rho_inf`` per axis
   (``rho_inf`` is chosen so that Corollary 2's ``(c_f + 1)/3 rho_inf`` meets the tolerance).
3. **The predicted peak effort** of every joint along the trajectory: inverse dynamics of each
   robot along its grasp inverse kinematics with the wrench (15) asks of its hand at the path's
   acceleration, the internal-force setpoint included, times ``1 + effort_allowance`` for the
   transients.
4. **What it does not certify**, said plainly (:data:`UNCERTIFIED`).

Where a specification cannot be met it raises :class:`~coopctrl.errors.ConfigurationError`
naming the item and the best achievable value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from .controllers import FollowerController, ObjectFollowingPosture, TeamConstants
from .errors import ConfigurationError
from .estimation import STABLE_GAIN_MARGIN, ExponentialPerformance, PrescribedPerformanceEstimator
from .ik import solve_grasp_ik
from .object import GRAVITY, RigidObject, grasp_jacobian
from .robot import MobileManipulator
from .trajectory import SE3Trajectory

__all__ = ["DesignSpec", "Design", "design_team", "UNCERTIFIED", "XI_TARGET"]

#: The normalized error ``|e/rho|`` Theorem 2 must keep the estimator under along the
#: trajectory: the smallest gain that does so is the design's lower end for ``k``.
XI_TARGET = 0.5

#: What the certificate does not cover.
UNCERTIFIED = (
    "model errors: the bounds assume the controllers' inertial parameters are the plant's",
    "sensor noise, bias, dropouts and spikes of the wrist readings",
    "Theorem 2 and its corollaries are continuous-time results: on the sampled loop they are"
    " verified by simulation (--verify), not proved",
    "the loop's edge is that of the loop linearised at the start's still hold; the "
    "configuration changes along the path",
    "joint position limits and the null-space motion along the path (the effort prediction "
    "follows the grasp inverse kinematics, not the posture task)",
    "readings whose age varies (jitter) and teams of more than two robots (the paper proves N = 2)",
)


@dataclass(frozen=True)
class DesignSpec:
    """What the design must achieve.

    Args:
        dt: control period [s].
        tracking_tolerance: the wanted ultimate bound of the object's position tracking error
            ``|x_o - x_dl|`` (norm over the three axes) [m].
        convergence_time: by this time [s] from the start the performance bound ``rho(t)`` is
            within 10 % of ``rho_inf``.
        tracking_tolerance_orientation: the same for the rotation vector [rad]; default twice
            ``tracking_tolerance`` in rad per m.
        delay: the readings' age in samples (>= 1).
        D, K: the impedance gains of (17) per axis (6,) [1/s], [1/s^2].
        c: the load shares (16), one per robot; the leader is robot 0.
        rho0: ``rho(0)`` on every axis [m, rad] (> ``rho_inf``; the start has ``e(0) = 0``).
        squeeze: the internal-force setpoint ``F_hat`` (6N,) in object axes [N, N m], or
            ``None``.
        filter_margin: the wrench filter at this fraction of its stable edge.
        effort_allowance: the predicted peak effort is the inverse dynamics' times ``1 +``
            this, for the transients.
    """

    dt: float
    tracking_tolerance: float
    convergence_time: float
    tracking_tolerance_orientation: float | None = None
    delay: int = 1
    D: tuple = (20.0,) * 3 + (40.0,) * 3
    K: tuple = (100.0,) * 3 + (400.0,) * 3
    c: tuple = (0.5, 0.5)
    rho0: float = 0.5
    squeeze: np.ndarray | None = field(default=None)
    filter_margin: float = 0.8
    effort_allowance: float = 0.1

    def __post_init__(self) -> None:
        for name in ("dt", "tracking_tolerance", "convergence_time", "rho0"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigurationError(f"{name} must be a finite number > 0, got {value!r}")
        tol_r = self.tracking_tolerance_orientation
        if tol_r is not None and not (math.isfinite(tol_r) and tol_r > 0):
            raise ConfigurationError(f"tracking_tolerance_orientation must be > 0, got {tol_r!r}")
        if isinstance(self.delay, bool) or not isinstance(self.delay, int) or self.delay < 1:
            raise ConfigurationError(f"delay must be an integer >= 1 (samples), got {self.delay!r}")
        if not 0.0 <= self.effort_allowance < 10.0:
            raise ConfigurationError(
                f"effort_allowance must be in [0, 10), got {self.effort_allowance!r}"
            )
        if len(self.c) != 2:
            raise ConfigurationError(
                f"c: the design covers two robots (a leader and a follower), got {len(self.c)}"
            )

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
        team: the offline constants (:class:`~coopctrl.controllers.TeamConstants`).
        k, rho0, rho_inf: the estimator per axis (6,); s its rate [1/s].
        filter_alpha: the wrench filter's coefficient; loop_gain: the force loop's ``g``.
        certificate: a JSON-ready dict (module docstring): ``gains``, ``estimator``,
            ``edge``, ``margin``, ``predicted``, ``uncertified``.
        radius_curve: ``(k, radius)`` arrays: the sampled loop's largest eigenvalue modulus
            against the gain (one for every axis; the figure of the certificate).
        effort_path: ``(t, ratios)``: each robot's predicted ``|tau_j|/limit_j`` along the
            path, a list of (T, nv_i) arrays.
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


def _group_max(values: np.ndarray) -> np.ndarray:
    """Per axis group (position, orientation) the largest entry of a (..., 6) array."""
    v = np.abs(np.asarray(values))
    return np.array([v[..., :3].max(), v[..., 3:].max()])


def _per_axis(groups) -> np.ndarray:
    return np.repeat(np.asarray(groups, dtype=float), 3)


def _sampled_times(trajectory: SE3Trajectory, step: float = 0.05) -> np.ndarray:
    end = getattr(trajectory, "end_time", None)
    if end is None or not math.isfinite(end):
        raise ConfigurationError("trajectory: the design needs one with a finite end_time")
    return np.arange(0.0, end + 1.0 + step, step)


def _predicted_efforts(robots, object, grasps, q_start, trajectory, c, F_int_obj, times):
    """Each robot's ``|tau|/limit`` (T, nv) along its grasp IK on the path (module docstring,
    item 3): ``tau = rnea(q, qd, qdd) - J^T F_i``, ``F_i = F_int_i - J_oi^-T c_i (M_o xdd_o +
    C_o xd_o + G_o)`` in world axes, ``qd, qdd`` by central differences of the IK."""
    poses = [trajectory.evaluate(float(t)) for t in times]
    ratios = []
    for i, (robot, grasp) in enumerate(zip(robots, grasps)):
        model, data = robot.model, robot.model.createData()
        qs, guess = [], np.asarray(q_start[i], dtype=float)
        for p, R, _, _ in poses:
            guess = solve_grasp_ik(robot, pin.SE3(R, p) * grasp, guess)
            qs.append(guess)
        h = times[1] - times[0]
        out = np.zeros((len(times), robot.nv))
        for n, (_, R, xd, xdd) in enumerate(poses):
            a, b = max(n - 1, 0), min(n + 1, len(times) - 1)
            q = qs[n]
            qd = pin.difference(model, qs[a], qs[b]) / ((b - a) * h)
            qdd = (pin.difference(model, q, qs[b]) - pin.difference(model, qs[a], q)) / h**2
            if a == n or b == n:
                qdd[:] = 0.0
            # the wrench (15) asks of this hand at the path's state, world axes
            w = xd[3:]
            I_w = R @ object.inertia_body @ R.T
            f_obj = np.concatenate([object.mass * (xdd[:3] - GRAVITY),
                                    I_w @ xdd[3:] + np.cross(w, I_w @ w)])  # fmt: skip
            J_oi = grasp_jacobian(R @ grasp.translation)
            F = -c[i] * np.linalg.solve(J_oi.T, f_obj)
            F[:3] += R @ F_int_obj[i, :3]
            F[3:] += R @ F_int_obj[i, 3:]
            tau = pin.rnea(model, data, q, qd, qdd)
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            J = pin.getFrameJacobian(model, data, robot.grasp_frame, pin.LOCAL_WORLD_ALIGNED)
            out[n] = np.abs(tau - J.T @ F) / robot.effort_limit
        ratios.append(out)
    return ratios


def design_team(
    robots: list[MobileManipulator],
    object: RigidObject,
    grasps: list[pin.SE3],
    q_start: list[np.ndarray],
    trajectory: SE3Trajectory,
    spec: DesignSpec,
) -> Design:
    """Design a leader-follower pair for ``spec`` and certify it (module docstring).

    Args:
        robots: the leader's and the follower's models (what the controllers will believe).
        object: the object's model. grasps: ``T_oi`` of each robot.
        q_start: each robot's configuration at the start (its grasp at ``trajectory``'s
            first pose, at rest).
        trajectory: the leader's desired trajectory (finite ``end_time``).
        spec: what to achieve.

    Raises:
        ConfigurationError: naming what cannot be met and the best achievable value.
    """
    if len(robots) != 2 or len(grasps) != 2 or len(q_start) != 2:
        raise ConfigurationError("robots, grasps, q_start: the design covers two robots")
    c = np.asarray(spec.c, dtype=float)
    D, K = np.asarray(spec.D, dtype=float), np.asarray(spec.K, dtype=float)
    F_hat = None if spec.squeeze is None else np.asarray(spec.squeeze, dtype=float)
    team = TeamConstants(object, grasps, D=D, K=K, c=c, internal_wrench=F_hat)
    times = _sampled_times(trajectory)
    speed = _group_max([trajectory.evaluate(float(t))[2] for t in times])
    # rho_inf: Corollary 2's ultimate bound (c_f + 1)/3 rho_inf per axis, its norm over three
    # axes at the tolerance; s: rho(T) - rho_inf = 0.1 rho_inf at the convergence time
    tol = spec.tolerances
    rho_inf_g = tol * 3.0 / ((c[1] + 1.0) * math.sqrt(3.0))
    if np.any(rho_inf_g >= spec.rho0):
        raise ConfigurationError(
            f"rho0 = {spec.rho0:g} must exceed rho_inf = {rho_inf_g.max():.4g} (from the "
            "tolerance); raise rho0 or tighten tracking_tolerance"
        )
    s = float(np.max(np.log(10.0 * (spec.rho0 - rho_inf_g) / rho_inf_g))) / spec.convergence_time
    U = speed + s * (spec.rho0 - rho_inf_g)  # Theorem 2's bound of the drive of (26)
    # the smallest k (one for every axis) keeping |e/rho| <= XI_TARGET on every axis
    k_xi = np.full(2, U.max() / (2.0 * math.atanh(XI_TARGET)))
    rho_inf, rho0 = _per_axis(rho_inf_g), np.full(6, spec.rho0)
    # the sampled loop, as the follower builds it at its first step
    # (a tiny k at construction: the gain is what is being designed)
    follower = _follower(robots[1], team, rho0, rho_inf, s, np.full(6, 1e-9), c, spec)
    follower.prepare(0.0, np.asarray(q_start[1], dtype=float), np.zeros(robots[1].nv))
    flt = follower.design_wrench_filter()
    loop = follower.sampled_loop(spec.dt, flt.alpha)
    direction = _per_axis(k_xi)
    sigma_edge = loop.gain_edge(direction)  # raises if no gain is stable
    edge = sigma_edge * direction
    k_max = STABLE_GAIN_MARGIN * edge
    if np.any(direction > k_max):
        # the edge scales with rho_inf, k_xi hardly: the tolerance at which they meet
        best = tol * float(np.max(direction / k_max))
        raise ConfigurationError(
            f"tracking_tolerance: the trajectory needs k >= {k_xi[0]:.4g} to keep"
            f" |e/rho| <= {XI_TARGET} (Theorem 2), the sampled loop accepts at most"
            f" {k_max[0]:.4g} (dt = {spec.dt:g} s, delay = "
            f"{spec.delay}); the best achievable tolerance is about {best[0]:.3g} m /"
            f" {best[1]:.3g} rad (or a shorter dt, a slower or shorter-converging spec)"
        )
    sigma = min(max(1.0, 0.5 * sigma_edge), STABLE_GAIN_MARGIN * sigma_edge)
    k = sigma * direction
    eps_bar = U / (sigma * k_xi)  # (29) with eps(0) = 0
    xi_bar = np.tanh(0.5 * eps_bar)  # (30) with eps(0) = 0
    est_ult = math.sqrt(3.0) * xi_bar * rho_inf_g  # Corollary 1 with Theorem 2's xi_bar
    track_ult = (c[1] + 1.0) / 3.0 * est_ult
    # effort along the path
    F_int_obj = team.internal_wrench_object_frame().reshape(2, 6)
    ratios = _predicted_efforts(robots, object, grasps, q_start, trajectory, c, F_int_obj, times)
    peak_joint = [r.max(axis=0) * (1.0 + spec.effort_allowance) for r in ratios]
    peak = float(max(p.max() for p in peak_joint))
    if peak > 1.0:
        i = int(np.argmax([p.max() for p in peak_joint]))
        j = int(np.argmax(peak_joint[i]))
        name = _joint_name(robots[i], j)
        raise ConfigurationError(
            f"effort: robot {i}'s joint {name} needs {peak:.3g} of its limit along the path"
            f" (inverse dynamics x {1 + spec.effort_allowance:g}, squeeze included); lower the"
            " squeeze, the payload or the path's accelerations"
        )
    scales = np.linspace(0.05, 1.2, 47) * sigma_edge
    radius = np.array([loop.radius(x * direction) for x in scales])
    radius_curve = (scales * direction[0], radius)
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
            "delay": spec.delay,
        },
        "edge": {
            "k": edge.tolist(),
            "k_instantaneous_readings": (
                replace(loop, alpha=None).gain_edge(direction) * direction
            ).tolist(),
            "radius_at_k": loop.radius(k),
            "fraction_of_edge": float(sigma / sigma_edge),
        },
        "margin": STABLE_GAIN_MARGIN,
        "predicted": {
            "trajectory_speed_max": speed.tolist(),
            "theorem2_U": U.tolist(),
            "theorem2_xi_bar": xi_bar.tolist(),
            "max_abs_xi": float(xi_bar.max()),
            "estimation_error_ultimate_m": float(est_ult[0]),
            "estimation_error_ultimate_rad": float(est_ult[1]),
            "tracking_error_ultimate_m": float(track_ult[0]),
            "tracking_error_ultimate_rad": float(track_ult[1]),
            "corollary2_tracking_bound_m": float(tol[0]),
            "peak_effort_ratio": peak,
            "peak_effort_ratio_per_joint": [p.tolist() for p in peak_joint],
        },
        "spec": {
            "dt": spec.dt,
            "delay": spec.delay,
            "tracking_tolerance": float(tol[0]),
            "tracking_tolerance_orientation": float(tol[1]),
            "convergence_time": spec.convergence_time,
            "effort_allowance": spec.effort_allowance,
        },
        "uncertified": list(UNCERTIFIED),
    }
    return Design(team, k, rho0, rho_inf, s, float(flt.alpha), float(flt.gain), certificate,
                  radius_curve, (times, ratios))  # fmt: skip


def _follower(robot, team, rho0, rho_inf, s, k, c, spec) -> FollowerController:
    perf = ExponentialPerformance(rho0, rho_inf, s)
    estimator = PrescribedPerformanceEstimator(perf, k, c=float(c[1]), n_robots=2)
    return FollowerController(robot, team, 1, estimator, ObjectFollowingPosture(),
                              period=spec.dt, delay=spec.delay,
                              filter_margin=spec.filter_margin)  # fmt: skip


def _joint_name(robot: MobileManipulator, v_index: int) -> str:
    model = robot.model
    for j in range(1, model.njoints):
        if model.joints[j].idx_v <= v_index < model.joints[j].idx_v + model.joints[j].nv:
            return model.names[j]
    return f"velocity index {v_index}"
