"""Frictional grasps: a pad's contact wrench cone, and the internal-force setpoint that keeps
every hand inside its cone along the object's path (Remark 1 carried past rigid grasps).

A hand holds the object through a flat square pad pressed on it (:class:`FrictionPads`), the
pad's face in the plane through the grasp point normal to ``u_i``, the direction from the
grasps' centroid to grasp ``i`` (:func:`pad_normals`). The wrench ``w_c`` the pad can exert on
the object, about the grasp point in object axes, is the cone spanned by Coulomb's pyramid at
the pad's four corners (:class:`ContactWrenchCone`)::

    w_c = sum_kj lambda_kj [e_j; (p_k - p_i) x e_j],   lambda_kj >= 0,
    e_j in {-u_i +- mu t_1, -u_i +- mu t_2}

which bounds the friction (``|f_t1| + |f_t2| <= mu f_n``, inscribed in the circular cone of
MuJoCo's pads), the centre of pressure (inside the pad) and the torsion together. Its faces
``A w_c <= 0`` come from the generators offline.

A two-finger gripper (``FrictionPads(grip=...)``) holds a tab of the object between two such
pads, normals ``u_i`` and ``-u_i``, its fingers pressing with ``g`` each. The rows of
:meth:`FrictionPads.hand_faces` give each pad half the hand's wrench plus the grip (``f/2 -+ g
u``), so that a hand's wrench must satisfy ``A w_c <= g b``: linear in ``(w_c, g)``, and the
grip becomes a variable of the QP below (``x = [F_hat; g]``, ``0 <= g <= pads.grip``).

With the load shared as in (15), hand ``i`` exerts on the object its share of the wrench the
object's motion needs plus the internal wrench: ``w_c,i = c_i J_oi^-T w_o - F_hat_i`` (object
axes; ``F_hat`` in the convention of ``F``, the object on the hand). The shares alone do not
fit a pad: each hand's share of the weight, moved from the centre of mass to a grasp beside it,
carries a moment ``c_i l_i x m g`` a pad can only give by its centre of pressure.
:func:`friction_setpoint` finds the constant ``F_hat`` (an offline constant, as in Remark 1)::

    min ||F_hat||^2 + g^2   s.t.   G F_hat = 0,
                                   A_i(sigma) (c_i J_oi^-T w_o(t_k) - F_hat_i) <= g b_i(sigma)
                                   for all i, k   (g = 0, b = 0 without fingers)

over samples ``t_k`` of the leader's path, with the cone of a pad ``sigma = 1 - margin``
smaller (friction ``sigma mu``, pad ``sigma`` times as wide). Because ``F_hat`` is constant,
the samples enter only through ``max_k A_i w_o(t_k)``: one row per face and hand. Two more
terms make it hold on the loop that runs: a box of deviations of each hand's wrench from its
share (the followers' disagreement, :func:`disagreement_bound`) kept inside the cone at its
worst, and the arms' joint torques (:class:`JointEfforts`) within their limits.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ._validation import nonnegative, positive
from .errors import ConfigurationError, FrictionConeError
from .grasp import grasp_matrix
from .object import RigidObject
from .sharing import load_shares
from .trajectory import SE3Trajectory

__all__ = [
    "ContactWrenchCone",
    "FrictionPads",
    "FrictionSetpoint",
    "JointEfforts",
    "disagreement_bound",
    "friction_setpoint",
    "object_wrenches",
    "pad_axes",
    "pad_normals",
]

#: A solution breaking ``G x = 0`` or a face by more than this (relative) is not one.
_FEASIBILITY_TOLERANCE = 1e-7


@dataclass(frozen=True)
class FrictionPads:
    """The flat square pads by which the hands hold the object.

    Two kinds of hand: with ``grip=None`` one pad per hand, on the outer face of a tab of the
    object, pressed on by the team's internal force alone (the arms squeeze); with a ``grip``,
    a two-finger gripper per hand, a pad on each face of the tab, its fingers closed on it with
    ``grip`` newtons each (the fingers held at their closed position, like the youBot's
    gripper: :class:`~coopctrl.sim.mujoco_plant.MujocoPlant` calibrates how far they close).
    To :func:`friction_setpoint` a gripper's ``grip`` is the most its fingers may press; the
    setpoint says how much they should (:attr:`FrictionSetpoint.grip`).

    Attributes:
        mu: the friction coefficient of pad on object (Coulomb, > 0).
        half_size: the pad's half width along each tangent [m].
        thickness: of the pad (and of the tab it presses on, in the MuJoCo plant) [m].
        grip: each finger's closing force on the tab [N] (>= 0; 0: the fingers touch it
            and no more), or ``None``: no fingers.
    """

    mu: float = 0.6
    half_size: float = 0.02
    thickness: float = 0.01
    grip: float | None = None

    def __post_init__(self) -> None:
        _check_friction(self.mu)
        positive("half_size", self.half_size)
        positive("thickness", self.thickness)
        if self.grip is not None:
            nonnegative("grip", self.grip)

    def hand_faces(self, u, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """The wrenches ``w`` (about the grasp point, object axes) a hand can exert on the
        object through its pads when its fingers press with ``g`` [N]: ``A w <= g b``, rows
        ``A`` (m, 6) and ``b`` (m,).

        One pad (``grip=None``): its :class:`ContactWrenchCone`, ``b = 0``. A gripper: the
        outer pad (normal ``u``, on the tab's face through the grasp point) and the inner one
        (normal ``-u``, a tab's thickness ``d`` inward) each carry half the hand's wrench plus
        the grip, ``f_o,i = f/2 -+ g u``, ``m_o,i = m/2 + (d/4) u x f`` about each pad's centre
        (the two pads' normal forces ``g -+ u.f/2`` sum to the fingers' ``2 g`` whatever the
        arm pushes), and each stays in its pad's cone. That is one way of sharing the wrench
        between the pads, so the rows are sufficient, not necessary: the pads' couple of
        opposite tangential forces is left to the margin.

        Args:
            u: the outer pad's normal ``u_i`` (3,), object axes.
            scale: the cone's friction and pad size times this (a margin: ``1 - margin``).
        """
        u = np.asarray(u, dtype=float) / np.linalg.norm(u)
        outer = ContactWrenchCone(u, scale * self.mu, scale * self.half_size)
        if self.grip is None:
            return outer.faces, np.zeros(outer.faces.shape[0])
        inner = ContactWrenchCone(-u, scale * self.mu, scale * self.half_size)
        half = np.zeros((6, 6))  # the pad's wrench per unit of the hand's
        half[:3, :3] = half[3:, 3:] = 0.5 * np.eye(3)
        half[3:, :3] = 0.25 * self.thickness * pin.skew(u)
        rows, per_grip = [], []
        for cone, sign in ((outer, -1.0), (inner, 1.0)):  # the grip presses along -u, +u
            rows.append(cone.faces @ half)
            per_grip.append(-sign * (cone.faces[:, :3] @ u))
        return np.vstack(rows), np.concatenate(per_grip)


def pad_normals(grasps) -> np.ndarray:
    """``u_i`` (N, 3): the unit direction from the grasps' centroid to each grasp, object axes;
    pad ``i`` presses along ``-u_i``.

    Raises:
        ConfigurationError: a grasp at the centroid (no direction to press along).
    """
    points = np.array([np.asarray(g.translation, dtype=float) for g in grasps])
    offsets = points - points.mean(axis=0)
    norms = np.linalg.norm(offsets, axis=1)
    if norms.min() < 1e-6:
        raise ConfigurationError(
            f"grasps: grasp {int(np.argmin(norms))} is at the grasps' centroid, a pad there has"
            " no direction to press along"
        )
    return offsets / norms[:, None]


def pad_axes(u: np.ndarray) -> np.ndarray:
    """The pad's axes ``[u, t_1, t_2]`` (3, 3), columns in object axes: ``t_1`` horizontal
    (``u x z``, or ``y`` when ``u`` is vertical), ``t_2 = u x t_1``."""
    u = np.asarray(u, dtype=float)
    t1 = np.cross(u, [0.0, 0.0, 1.0])
    n1 = np.linalg.norm(t1)
    t1 = t1 / n1 if n1 > 1e-9 else np.array([0.0, 1.0, 0.0])
    return np.column_stack([u, t1, np.cross(u, t1)])


#: The narrowest friction cone taken (the cone's edges ``-n +- mu t`` must differ by more than
#: the facet search's 1e-9, also for the QP's margin, which narrows it): below it a pad is
#: refused, not taken as one that holds anything (at mu = 1e-12 the search found no face, and
#: the QP returned a zero setpoint).
MIN_FRICTION = 1e-6


class ContactWrenchCone:
    """The wrenches (about the pad's centre, object axes) a pad pressed along ``-u`` can exert.

    Args:
        u: the pad's outward normal ``u_i`` (3,), object axes (normalised here).
        mu: friction coefficient.
        half_size: the pad's half width [m].

    Attributes:
        generators: (6, 16) the cone's edges ``[e_j; p_k x e_j]``, one per corner and edge of
            the pyramid (``e_j`` unit).
        faces: (m, 6) unit rows ``a`` with ``a . w <= 0`` for every ``w`` in the cone.
    """

    def __init__(self, u, mu: float, half_size: float) -> None:
        _check_friction(mu)
        positive("half_size", half_size)
        u = np.asarray(u, dtype=float)
        if u.shape != (3,) or not np.all(np.isfinite(u)) or np.linalg.norm(u) < 1e-9:
            raise ConfigurationError(f"u must be a finite nonzero 3-vector, got {u!r}")
        n, t1, t2 = pad_axes(u / np.linalg.norm(u)).T
        corners = [half_size * (a * t1 + b * t2) for a in (-1, 1) for b in (-1, 1)]
        edges = [-n + s * mu * t for t in (t1, t2) for s in (-1, 1)]
        gens = [np.concatenate([e, np.cross(p, e)]) for p in corners for e in edges]
        G = np.array(gens).T
        self.generators = G / np.linalg.norm(G, axis=0)
        self.faces = _cone_faces(self.generators)
        if self.faces.shape[0] < 6:  # a pointed cone in 6-D has at least six facets
            raise ConfigurationError(
                f"the contact wrench cone of mu = {mu!r}, half_size = {half_size!r} has"
                f" {self.faces.shape[0]} resolved faces: too narrow a pad or cone"
            )

    def contains(self, wrench: np.ndarray, tolerance: float = 1e-9) -> bool:
        """Whether ``wrench`` (6,) is in the cone (each face within ``tolerance`` [N])."""
        return bool(np.max(self.faces @ np.asarray(wrench, dtype=float)) <= tolerance)


def _check_friction(mu) -> float:
    """``mu`` as a float in ``[MIN_FRICTION, inf)``, else :class:`ConfigurationError`."""
    mu = positive("mu", mu)
    if mu < MIN_FRICTION:
        raise ConfigurationError(
            f"mu must be >= {MIN_FRICTION:g} (a cone narrower has no resolved faces), got {mu!r}"
        )
    return mu


def _cone_faces(generators: np.ndarray) -> np.ndarray:
    """The facets of the pointed cone spanned by the columns of ``generators`` (6, m): every
    hyperplane through five independent generators with all the others on one side."""
    dim, m = generators.shape
    subsets = np.array(list(itertools.combinations(range(m), dim - 1)))
    _, sv, vt = np.linalg.svd(generators.T[subsets])  # (S, 5, 6): one normal per subset
    normals = vt[:, -1, :][sv[:, -1] > 1e-9]  # the five span a hyperplane
    side = normals @ generators
    upper, lower = side.max(axis=1) <= 1e-9, side.min(axis=1) >= -1e-9
    faces = np.vstack([normals[upper], -normals[lower & ~upper]])
    # each facet is found once per five of its generators: keep one of each
    _, first = np.unique(np.round(faces, 9) + 0.0, axis=0, return_index=True)
    return faces[np.sort(first)]


def object_wrenches(object: RigidObject, trajectory: SE3Trajectory, times) -> np.ndarray:
    """``w_o(t_k)`` (K, 6): the wrench the hands must apply together on the object (about its
    centre of mass, object axes) to move it along ``trajectory``: ``M_o xdd_d + b_o`` of (11),
    rotated into the object's axes [N, N m]."""
    out = np.empty((len(times), 6))
    for k, t in enumerate(times):
        _, R, xd, xdd = trajectory.evaluate(float(t))
        w = object.inertia_world(R) @ xdd + object.bias(R, xd[3:])
        out[k, :3], out[k, 3:] = R.T @ w[:3], R.T @ w[3:]
    return out


@dataclass(frozen=True)
class FrictionSetpoint:
    """An internal-force setpoint that keeps every pad inside its friction cone.

    Attributes:
        internal_wrench: ``F_hat`` (6N,), each hand's block in object axes, the convention of
            ``F`` (the object on the hand): ``TeamConstants(internal_wrench=...)``.
        squeeze: each hand's normal force from ``F_hat`` alone (N,) [N] (``u_i . F_hat_i``).
        margin: the margin it was designed with (the cone of a pad ``1 - margin`` smaller).
        times: the instants of the path it holds at (K,) [s].
        grip: with grippers, how hard their fingers should press [N] (the QP's, which
            minimises ``||F_hat||^2 + grip^2``; at most the pads' ``grip``):
            ``FrictionPads(..., grip=setpoint.grip)``; ``None`` without fingers.
    """

    internal_wrench: np.ndarray
    squeeze: np.ndarray
    margin: float
    times: np.ndarray
    grip: float | None = None


@dataclass(frozen=True)
class JointEfforts:
    """One robot's joint torques as an affine function of its block of the internal wrench,
    ``tau = offset + per_wrench @ F_hat_i``, and their limits ``|tau| <= limit`` (e.g. the still
    hold at the start: :meth:`~coopctrl.sim.plant.Plant.hold_joint_efforts`).

    Attributes:
        offset: (nv,) the torques without an internal wrench [N, N m].
        per_wrench: (nv, 6) their change per unit of ``F_hat_i`` (object axes).
        limit: (nv,) the effort limits (> 0).
    """

    offset: np.ndarray
    per_wrench: np.ndarray
    limit: np.ndarray

    def __post_init__(self) -> None:
        offset = np.asarray(self.offset, dtype=float)
        per_wrench = np.asarray(self.per_wrench, dtype=float)
        limit = np.asarray(self.limit, dtype=float)
        nv = offset.size
        if offset.shape != (nv,) or per_wrench.shape != (nv, 6) or limit.shape != (nv,):
            raise ConfigurationError(
                f"efforts: offset (nv,), per_wrench (nv, 6), limit (nv,), got {offset.shape},"
                f" {per_wrench.shape}, {limit.shape}"
            )
        if not (np.all(np.isfinite(offset)) and np.all(np.isfinite(per_wrench))) or not np.all(
            limit > 0
        ):
            raise ConfigurationError("efforts: finite torques and limits > 0")
        for name, value in (("offset", offset), ("per_wrench", per_wrench), ("limit", limit)):
            object.__setattr__(self, name, value)


def _hand_shares(grasps, shares, w_o: np.ndarray) -> np.ndarray:
    """``c_i J_oi^-T w_o`` (K, N, 6): each hand's share of ``w_o`` about its grasp point."""
    out = np.empty((w_o.shape[0], len(grasps), 6))
    for i, g in enumerate(grasps):
        r = np.asarray(g.translation, dtype=float)
        out[:, i, :3] = shares[i] * w_o[:, :3]
        out[:, i, 3:] = shares[i] * (w_o[:, 3:] - np.cross(r, w_o[:, :3]))
    return out


def _solve(G: np.ndarray, A_rows: np.ndarray, b_rows: np.ndarray):
    """``min ||x||^2 s.t. G x = 0, A x >= b`` (proxsuite); ``None`` when infeasible."""
    from proxsuite import proxqp  # imported here: keep `import coopctrl` light

    n = G.shape[1]
    qp = proxqp.dense.QP(n, G.shape[0], A_rows.shape[0])
    qp.settings.eps_abs = 1e-10
    qp.settings.eps_rel = 0.0
    qp.settings.max_iter = 500
    qp.settings.max_iter_in = 100  # an infeasible problem took 10 min with the default 1500
    qp.init(
        np.eye(n), np.zeros(n), G, np.zeros(G.shape[0]), A_rows, b_rows, np.full(len(b_rows), 1e20)
    )
    qp.solve()
    x = np.array(qp.results.x)
    scale = 1.0 + np.abs(b_rows).max()
    ok = (
        np.all(np.isfinite(x))
        and np.abs(G @ x).max() <= _FEASIBILITY_TOLERANCE * scale
        and (b_rows - A_rows @ x).max() <= _FEASIBILITY_TOLERANCE * scale
    )
    return x if ok else None


def _constraints(hands, needs, spread, columns: int):
    """Rows ``A x >= b`` of every hand's pads ``a . w <= g c`` (:meth:`FrictionPads.hand_faces`)
    for ``w = share_i(t_k) - F_hat_i``, ``x = [F_hat; g]`` (``columns`` wide; no ``g`` without
    fingers, where ``c = 0``): ``a . F_hat_i + c g >= max_k a . share_i(t_k) + |a| .
    spread_i`` (the worst deviation within the box ``spread_i``, (N, 6))."""
    A, b, hand = [], [], []
    for i, (faces, per_grip) in enumerate(hands):
        rows = np.zeros((faces.shape[0], columns))
        rows[:, 6 * i : 6 * i + 6] = faces
        if columns > 6 * len(hands):
            rows[:, -1] = per_grip
        A.append(rows)
        b.append((needs[:, i, :] @ faces.T).max(axis=0) + np.abs(faces) @ spread[i])
        hand += [i] * faces.shape[0]
    return np.vstack(A), np.concatenate(b), np.array(hand)


def disagreement_bound(object: RigidObject, grasps, shares, K, rho, leader: int = 0) -> np.ndarray:
    """How far (at most) each hand's wrench strays from its share when the followers' estimates
    are off by ``rho`` (N, 6), about each grasp point in object axes [N, N m].

    With exact models, (13)-(17) give hand ``i`` the wrench on the object ``c_i (M_o xdd_o +
    b_o) - J_oi^T F_hat_i + (1 + c_i) M_o (xdd_o - xdd_cmd,i)`` (referred to the centre of
    mass; docs/design.md Sec. 7), with ``xdd_o = sum_j w_j xdd_cmd,j``: the robots' commanded
    accelerations (17) differ by ``K (x_dj - x_di)`` and the derivatives' terms. This bound
    keeps the first term only, with each follower's estimate within ``rho`` of the leader's
    ``x_dl`` per axis (the prescribed performance, eq. 23, at its steady ``rho_inf``; the
    leader's own error is zero): ``|dev_i| <= (1 + c_i) |M_o| K sum_j w_j |x_dj - x_di|``,
    moved to the grasp point.

    Args:
        object: the object. grasps: the grasps ``T_oi``. shares: ``c_i`` of (16).
        K: the stiffness of (17) (6,) or a number [1/s^2].
        rho: the followers' error bound per axis (6,) or a number [m, rad].
        leader: the index of the leader (its estimate is its own path).
    """
    from .sharing import impedance_weights

    c = load_shares(shares)
    w = impedance_weights(c)
    n = c.size
    K6 = np.broadcast_to(np.asarray(K, dtype=float), (6,))
    rho6 = np.broadcast_to(np.asarray(rho, dtype=float), (6,))
    if np.any(K6 < 0) or np.any(rho6 < 0) or not np.all(np.isfinite(K6 * rho6)):
        raise ConfigurationError("K and rho must be finite and >= 0")
    M_abs = np.abs(object.inertia_world(np.eye(3)))  # object axes
    out = np.empty((n, 6))
    for i, g in enumerate(grasps):
        # sum_j w_j |x_dj - x_di|: rho for a pair with the leader, 2 rho between followers
        pairs = sum(w[j] * (1.0 if leader in (i, j) else 2.0) for j in range(n) if j != i)
        dev = (1.0 + c[i]) * M_abs @ (K6 * rho6) * pairs  # at the centre of mass
        r = np.abs(np.asarray(g.translation, dtype=float))
        cross = np.array([[0, r[2], r[1]], [r[2], 0, r[0]], [r[1], r[0], 0]])
        out[i, :3] = dev[:3]
        out[i, 3:] = dev[3:] + cross @ dev[:3]  # m - r x f, each axis at its worst
    return out


def friction_setpoint(
    object: RigidObject,
    grasps,
    trajectory: SE3Trajectory,
    shares,
    pads: FrictionPads,
    margin: float = 0.2,
    duration: float | None = None,
    samples: int = 200,
    spread=None,
    efforts=None,
) -> FrictionSetpoint:
    """The smallest internal wrench (and with grippers the grip) that keeps every pad inside its
    friction cone along the leader's path, with a margin (module docstring). An offline
    constant: it is computed from the path before the run, and a follower is handed it as it
    is handed its share.

    Args:
        object: the object. grasps: the grasps ``T_oi``.
        trajectory: the leader's path ``x_dl(t)``.
        shares: the load shares ``c_i`` of (16).
        pads: the pads (:class:`FrictionPads`); a gripper's ``grip`` is the most its
            fingers may press, the setpoint's ``grip`` what they should.
        margin: in [0, 1): design for a cone ``1 - margin`` smaller in friction and size.
        duration: the path is sampled on ``[0, duration]`` [s]; default its ``end_time``.
        samples: how many instants of the path to keep inside the cones (>= 2).
        spread: how far each hand's wrench may stray from its share (N, 6), about its grasp
            point in object axes [N, N m], kept inside the cone at its worst (e.g.
            :func:`disagreement_bound`); default none.
        efforts: per hand a :class:`JointEfforts`, or a sequence of them (instants of the
            path: :func:`~coopctrl.design.path_joint_efforts`): the setpoint keeps every one
            within its limits, ``spread`` included (with opposed pads any friction is reached
            by squeezing harder; the arms' effort limits are what bound it). Default: unbounded.

    Raises:
        FrictionConeError: no setpoint exists; names the hands whose cones bind and how much
            wider they would have to be.
        ConfigurationError: bad arguments.
    """
    if not isinstance(pads, FrictionPads):
        raise ConfigurationError(f"pads must be FrictionPads, got {type(pads).__name__}")
    if not (isinstance(margin, (int, float)) and 0.0 <= margin < 1.0):
        raise ConfigurationError(f"margin must be in [0, 1), got {margin!r}")
    if isinstance(samples, bool) or int(samples) != samples or samples < 2:
        raise ConfigurationError(f"samples must be an integer >= 2, got {samples!r}")
    if duration is None:
        duration = getattr(trajectory, "end_time", None)
        if duration is None:
            raise ConfigurationError("duration: this trajectory has no end_time, give one [s]")
    positive("duration", duration)
    grasps = [pin.SE3(g) for g in grasps]
    c = load_shares(shares)
    if c.size != len(grasps):
        raise ConfigurationError(f"shares: one per grasp ({len(grasps)}), got {c.size}")
    times = np.linspace(0.0, float(duration), int(samples))
    needs = _hand_shares(grasps, c, object_wrenches(object, trajectory, times))
    spread = np.zeros((c.size, 6)) if spread is None else np.asarray(spread, dtype=float)
    if spread.shape != (c.size, 6) or not np.all(np.isfinite(spread)) or np.any(spread < 0):
        raise ConfigurationError(f"spread must be a finite ({c.size}, 6) array >= 0")
    if efforts is not None:
        efforts = [[e] if isinstance(e, JointEfforts) else list(e) for e in efforts]
        if len(efforts) != c.size or not all(
            mine and all(isinstance(e, JointEfforts) for e in mine) for mine in efforts
        ):
            raise ConfigurationError(
                f"efforts: per hand ({c.size}) a JointEfforts or a sequence of them"
            )
    normals = pad_normals(grasps)
    fingers = pads.grip is not None
    columns = 6 * c.size + int(fingers)  # x = [F_hat; g]: the grip is the QP's with fingers
    G = np.zeros((6, columns))
    G[:, : 6 * c.size] = grasp_matrix([g.translation for g in grasps])
    A_effort, b_effort, hand_effort = _effort_rows(efforts, spread, columns)

    def attempt(scale: float, strongest: float | None = pads.grip):
        hands = [pads.hand_faces(u, scale) for u in normals]
        A, b, hand = _constraints(hands, needs, spread, columns)
        A, b = np.vstack([A, A_effort]), np.concatenate([b, b_effort])
        # the hand of each row; an effort row's is marked negative (-1 - hand)
        hand = np.concatenate([hand, -1 - hand_effort])
        if fingers:  # 0 <= g <= strongest (no upper bound: None), marked as robot N's
            A_grip = np.zeros((2, columns))
            A_grip[:, -1] = (1.0, -1.0)
            bound = -1e20 if strongest is None else -strongest
            A, b = np.vstack([A, A_grip]), np.concatenate([b, (0.0, bound)])
            hand = np.concatenate([hand, (-1 - c.size, -1 - c.size)])
        return _solve(G, A, b), A, b, hand

    sigma = 1.0 - margin
    x = attempt(sigma)[0]
    if x is None:
        _refuse(attempt, sigma, pads, margin)
    squeeze = np.array([normals[i] @ x[6 * i : 6 * i + 3] for i in range(len(grasps))])
    grip = float(max(x[-1], 0.0)) if fingers else None
    return FrictionSetpoint(x[: 6 * c.size], squeeze, float(margin), times, grip)


def _effort_rows(efforts, spread: np.ndarray, columns: int):
    """``A x >= b`` of ``-limit <= offset + per_wrench (F_hat_i + d) <= limit`` for every robot
    and every deviation ``d`` of the hand's wrench within the box ``spread_i`` (it loads the
    joints too: ``|per_wrench| spread_i`` off each limit)."""
    if efforts is None:
        return np.zeros((0, columns)), np.zeros(0), np.zeros(0, dtype=int)
    A, b, hand = [], [], []
    for i, mine in enumerate(efforts):
        P = np.vstack([e.per_wrench for e in mine])
        offset = np.concatenate([e.offset for e in mine])
        limit = np.concatenate([e.limit for e in mine]) - np.abs(P) @ spread[i]
        for sign in (1.0, -1.0):  # sign (offset + P x) <= limit
            rows = np.zeros((limit.size, columns))
            rows[:, 6 * i : 6 * i + 6] = -sign * P
            A.append(rows)
            b.append(sign * offset - limit)
            hand += [i] * limit.size
    return np.vstack(A), np.concatenate(b), np.array(hand)


#: The widest cone (as a multiple of the pad's) a refusal looks for a setpoint in.
_WIDEST_SCALE = 1e3


def _refuse(attempt, sigma: float, pads: FrictionPads, margin: float):
    """Raise :class:`FrictionConeError` for a cone scale ``sigma`` with no setpoint: find by
    bisection the narrowest cone with one (feasibility grows with the cone), and the hands
    whose faces bind there."""
    lo, hi = sigma, sigma
    while attempt(hi)[0] is None:
        lo, hi = hi, 2.0 * hi
        if hi > _WIDEST_SCALE:
            raise FrictionConeError(
                f"pads: no internal-force setpoint keeps the hands inside their friction cones"
                f" and their joints within their effort limits, even with cones"
                f" {_WIDEST_SCALE:g} x wider: the arms cannot hold this object still by"
                " friction; lighten it or move the grasps"
            )
    while hi - lo > 1e-3 * sigma:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if attempt(mid)[0] is not None else (mid, hi)
    x, A, b, hand = attempt(hi)
    slack = (A @ x - b) / np.maximum(1.0, np.abs(A).sum(axis=1))
    tight = slack <= 1e-6
    n = int(hand.max()) + 1  # the hands; the grip's rows are marked as a robot n's
    binding = sorted({int(h) for h in hand[tight & (hand >= 0)]})
    at_limit = sorted({int(-1 - h) for h in hand[tight & (hand < 0)]} - {n})
    need = hi / sigma
    limits = (
        f"; robot{'s' if len(at_limit) > 1 else ''} {', '.join(map(str, at_limit))} at an"
        " effort limit there"
        if at_limit
        else ""
    )
    if pads.grip is not None and attempt(sigma, strongest=None)[0] is not None:
        limits += f"; or fingers that press harder than their strongest grip ({pads.grip:g} N)"
    raise FrictionConeError(
        f"pads: no internal-force setpoint keeps hand{'s' if len(binding) > 1 else ''}"
        f" {', '.join(map(str, binding))} inside the friction cone (mu = {pads.mu}, pad half"
        f" size {pads.half_size} m) with margin {margin}: it needs cones {need:.3g} x wider"
        f" (mu >= {need * pads.mu:.3g} with pads {need:.3g} x larger{limits}), a lighter"
        " object or a slower path"
    )
