"""Estimators of the leader's desired trajectory, run by a follower on its own measurements.

A follower never learns the leader's desired trajectory ``x_dl(t)``. With an exact model the
object obeys ``x_o -> sum_i w_i x_di`` (docs/design.md Sec. 3), so the follower's view of the
object error ``x_o (-) x_df`` carries ``x_dl - x_df`` scaled by ``1 - w_f``: that is the
implicit communication the paper exploits.

Every estimator here is a *law*: given the time, the error ``x_o (-) x_hat`` between the
measured object pose and the current estimate, the measured object velocity and the estimator's
auxiliary state, it returns the estimate's velocity and acceleration and the rate of the
auxiliary state. Integrating the estimate is the holder's job (a vector sum in 1-D, the
exponential map on SO(3) in 6-D), so one law serves both. Laws take floats (1-D) or numpy arrays.

Contents:
    * :class:`PerformanceFunction`, :class:`ExponentialPerformance`: ``rho(t)`` of (21).
    * :class:`PrescribedPerformanceEstimator`: the paper's estimator (21)-(23).
    * :class:`KosugeBaseline`: a *reconstruction* of the baseline of [14] (its equations are not
      published with the paper), a constant-velocity tracking filter of the object motion.
    * :class:`ExplicitReference`: the follower is told ``x_dl`` (explicit communication), the
      best any implicit scheme can do; a reference for comparisons, not a decentralized method.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from . import _algebra as alg
from . import _kernels as kern
from ._validation import nonnegative, positive, positive_vector
from .errors import ConfigurationError, EstimatorBoundsError
from .sharing import impedance_weight
from .trajectory import SE3Trajectory, Trajectory

__all__ = [
    "PerformanceFunction",
    "ExponentialPerformance",
    "TrajectoryEstimator",
    "PrescribedPerformanceEstimator",
    "KosugeBaseline",
    "ExplicitReference",
    "check_follower_estimator",
    "check_impedance",
    "estimator_loop_radius",
    "largest_stable_gain",
    "largest_stable_stiffness",
    "STABLE_GAIN_MARGIN",
]

#: A follower refuses an estimator gain above this fraction of its loop's edge: of
#: :func:`largest_stable_gain` once its period is known (instantaneous readings), and of the
#: sampled loop it really runs (:class:`~coopctrl.loop.SampledLoop`: readings ``delay`` samples
#: old through its designed filter) once its filter is designed at its first step. The margin
#: is the one at which the largest accepted gain is clean on the two-youBot chain (no clipped
#: joint sample, no ringing; tests/test_safety.py).
STABLE_GAIN_MARGIN = 0.9


def estimator_loop_radius(k: float, rho_inf: float, weight: float, D: float, K: float,
                          dt: float) -> float:  # fmt: skip
    """Spectral radius of one axis of the sampled follower loop, linearised at steady state.

    The follower's estimate advances by explicit Euler, ``x_df += dt xd_df``, with (22)-(23)
    linearised at ``xi = 0, rho = rho_inf``: ``xd_df = gamma (x_o - x_df)`` and ``xdd_df = gamma
    (xd_o - xd_df)``, ``gamma = 2 k/((1 - w) rho_inf)``. The object obeys ``xdd_o = sum_i w_i
    xdd_cmd_i`` (exact model, (19)) with the follower's (17) on its estimate and the other
    robots' on fixed references, and is integrated semi-implicitly at the same ``dt`` (as the
    plants here do). The loop is stable when the radius is below one.

    Args:
        k: the estimator gain of (22) on this axis [unit/s].
        rho_inf: the ultimate bound of this axis [unit].
        weight: the follower's weight ``w = (1 + c_f)/(N + 1)``.
        D, K: the impedance gains of this axis [1/s], [1/s^2].
        dt: the control period [s].
    """
    gamma = 2.0 * k / ((1.0 - weight) * rho_inf)
    # state (x_o, xd_o, x_df); each row: a linear function of the state
    xd_df = np.array([gamma, 0.0, -gamma])
    xdd_df = gamma * (np.array([0.0, 1.0, 0.0]) - xd_df)
    a_follower = xdd_df - D * (np.array([0.0, 1.0, 0.0]) - xd_df) - K * np.array([1.0, 0.0, -1.0])
    a_others = np.array([-K, -D, 0.0])
    xdd_o = weight * a_follower + (1.0 - weight) * a_others
    A = np.empty((3, 3))
    A[1] = np.array([0.0, 1.0, 0.0]) + dt * xdd_o
    A[0] = np.array([1.0, 0.0, 0.0]) + dt * A[1]
    A[2] = np.array([0.0, 0.0, 1.0]) + dt * xd_df
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def largest_stable_stiffness(D: float, dt: float) -> float:
    """The edge of the impedance itself at the period: the supremum of ``K`` [1/s^2] for which
    the object's motion under ``xdd = -D xd - K x`` sampled at ``dt`` [s] (the semi-implicit
    Euler step of :func:`estimator_loop_radius` with the estimate held) decays.

    One step maps ``(x, xd)`` by ``[[1 - K dt^2, dt (1 - D dt)], [-K dt, 1 - D dt]]``: its
    determinant is ``1 - D dt`` and its trace ``2 - D dt - K dt^2``, so by Jury's test the loop
    is stable for ``0 < D dt < 2`` and ``K < (4 - 2 D dt)/dt^2`` (0 when ``D dt >= 2``: no
    stiffness is). The leader's own loop is this one (its reference held by its trajectory), so
    a team is not designed on a stiffness at or above it, whatever a follower's estimate does
    (which, weighted heavily, can move the edge of the 1-D loop by a fraction of a percent).

    Raises:
        ConfigurationError: ``D`` negative or ``dt`` not positive (naming it).
    """
    D, dt = nonnegative("D", D), positive("dt", dt)
    return max(0.0, (4.0 - 2.0 * D * dt) / dt**2)


def largest_stable_gain(rho_inf: float, weight: float, D: float, K: float, dt: float) -> float:
    """The largest ``k`` for which :func:`estimator_loop_radius` stays below one (bisection to
    0.1 %): the edge of the explicit estimator update for this axis and period."""
    lo, hi = 0.0, rho_inf * (1.0 - weight) / dt  # gamma dt = 2 at hi: Euler alone at its edge
    while estimator_loop_radius(hi, rho_inf, weight, D, K, dt) < 1.0:
        lo, hi = hi, 2.0 * hi
    while hi - lo > 1e-3 * hi:
        mid = 0.5 * (lo + hi)
        if estimator_loop_radius(mid, rho_inf, weight, D, K, dt) < 1.0:
            lo = mid
        else:
            hi = mid
    return lo


def check_impedance(D: float, K: float, dt: float, axis: int) -> None:
    """Refuse impedance gains ``D`` [1/s], ``K`` [1/s^2] of ``axis`` that are unstable at the
    period ``dt`` [s] on their own (:func:`largest_stable_stiffness`): the object's sampled motion
    under them grows with their references held (the leader's loop).

    Raises:
        ConfigurationError: naming the axis, the gains and the largest stable ``K``.
    """
    stiffness_edge = largest_stable_stiffness(D, dt)
    if D > 0.0 and stiffness_edge > K:
        return
    if D <= 0.0:
        advice = "D must be > 0 (an undamped impedance does not decay)"
    elif D * dt >= 2.0:
        advice = f"D dt = {D * dt:.3g} >= 2: use D < {2.0 / dt:.4g} or a shorter period"
    else:
        advice = f"use K < {stiffness_edge:.4g} ((4 - 2 D dt)/dt^2) or a shorter period"
    raise ConfigurationError(
        f"the impedance D = {D:.4g}, K = {K:.4g} on axis {axis} is unstable at the period"
        f" {dt:.4g} s by itself (the object's sampled motion under it grows with its references"
        f" held, as the leader's does): {advice}"
    )


class PerformanceFunction(ABC):
    """A performance function ``rho(t)`` of (1) and (21): smooth, bounded, positive.

    Subclasses return floats for scalar parameters and arrays (one entry per axis) otherwise.
    """

    @abstractmethod
    def value(self, t: float):
        """``rho(t)``, in the unit of the error it bounds."""

    @abstractmethod
    def rate(self, t: float):
        """``d rho/dt`` at ``t``, in that unit per second."""

    @property
    @abstractmethod
    def final(self):
        """``rho_inf = lim_{t -> inf} rho(t)`` > 0, the ultimate bound."""

    def value_and_rate(self, t: float):
        """``(rho(t), d rho/dt)`` together (subclasses may share work)."""
        return self.value(t), self.rate(t)


class ExponentialPerformance(PerformanceFunction):
    """The exponential performance function of the paper (Sec. II-A):

    ``rho(t) = (rho_0 - rho_inf) exp(-s t) + rho_inf``.

    Args:
        rho0: ``rho_0 = rho(0)``, larger than ``|e(0)|``; a scalar or one value per axis.
        rho_inf: ultimate bound ``rho_inf``, with ``0 < rho_inf < rho_0``; scalar or per axis.
        s: convergence rate ``s`` > 0 [1/s].

    Raises:
        ConfigurationError: a value is not finite and positive, or ``rho_inf >= rho0``.
    """

    def __init__(self, rho0, rho_inf, s: float) -> None:
        r0 = positive_vector("rho0", rho0)
        rinf = positive_vector("rho_inf", rho_inf)
        if r0.size != rinf.size and 1 not in (r0.size, rinf.size):
            raise ConfigurationError(
                f"rho0 and rho_inf must have the same number of axes, got {r0.size} and {rinf.size}"
            )
        if np.any(rinf >= r0):
            raise ConfigurationError(
                f"rho_inf must be smaller than rho0, got rho_inf={rinf.tolist()} rho0={r0.tolist()}"
            )
        self.s = positive("s", s)
        self.rho0 = alg.as_param(r0[0] if np.ndim(rho0) == 0 else r0)
        self.rho_inf = alg.as_param(rinf[0] if np.ndim(rho_inf) == 0 else rinf)
        self._span = self.rho0 - self.rho_inf

    def value(self, t: float):
        """``rho(t)`` (``t`` a time or an array of times [s])."""
        return self.value_and_rate(t)[0]

    def rate(self, t: float):
        """``d rho/dt = -s (rho_0 - rho_inf) exp(-s t)``."""
        return self.value_and_rate(t)[1]

    @property
    def final(self):
        """``rho_inf``."""
        return self.rho_inf

    def value_and_rate(self, t: float):
        """``rho(t)`` and its rate from one exponential
        (:func:`coopctrl._kernels.exponential_performance`, which the compiled follower step
        calls too)."""
        return kern.exponential_performance(self._span, self.rho_inf, self.s, t)

    def __repr__(self) -> str:
        return f"ExponentialPerformance(rho0={self.rho0!r}, rho_inf={self.rho_inf!r}, s={self.s!r})"


class TrajectoryEstimator(ABC):
    """A follower's law for its estimate ``x_hat`` of the leader's desired trajectory.

    The estimate is a point of the task space (a position on a line, a pose in 6-D) that the
    holder integrates with the velocity :meth:`rates` returns. An estimator may also carry an
    auxiliary state (a vector the holder integrates additively).
    """

    #: Whether the auxiliary state has one entry per task-space axis (``False``: none).
    has_aux: bool = False
    #: Whether the estimator is told the leader's trajectory (explicit communication).
    #: Followers refuse such an estimator unless asked to allow it.
    uses_communication: bool = False

    def initial_estimate(self, t0: float, x_o0):
        """The estimate at the holder's first step, time ``t0`` [s]: a position on a line, a
        ``pin.SE3`` in 6-D. Default: the measured object pose ``x_o(t0)`` (so ``e(0) = 0``)."""
        return x_o0

    def initial_aux(self, xd_o0):
        """The auxiliary state at the start, or ``None`` for an estimator without one."""
        return None

    def check_initial(self, t0: float, error0) -> None:  # noqa: B027 - optional hook
        """Raise :class:`EstimatorBoundsError` if the start breaks the estimator's premise."""

    def check_period(self, period: float, D, K) -> None:  # noqa: B027 - optional hook
        """Raise :class:`~coopctrl.errors.ConfigurationError` if the holder's explicit update at
        ``period`` [s] is unstable with the impedance gains ``D``, ``K`` (per axis)."""

    def check_loop(self, loop) -> None:  # noqa: B027 - optional hook
        """Raise :class:`~coopctrl.errors.ConfigurationError` if the team's sampled loop as the
        holder runs it (a :class:`~coopctrl.loop.SampledLoop`: its readings' age, its filter)
        leaves too little margin for this estimator's gains."""

    @abstractmethod
    def rates(self, t: float, error, xd_o, aux):
        """Velocity and acceleration of the estimate, and the auxiliary state's rate.

        Args:
            t: time since the estimate started [s] (its holder's first step).
            error: ``x_o (-) x_hat``, the measured object pose minus the estimate (world axes).
            xd_o: measured object velocity (world axes).
            aux: the auxiliary state, or ``None``.

        Returns:
            ``(xd_hat, xdd_hat, aux_rate)``; ``aux_rate`` is ``None`` without auxiliary state.
        """


def check_follower_estimator(estimator, allow_communication: bool) -> TrajectoryEstimator:
    """What a follower accepts as its estimator: a :class:`TrajectoryEstimator` that is not told
    the leader's trajectory, unless ``allow_communication`` (a comparison, not a method).

    Raises:
        ConfigurationError: not an estimator, or an explicit-communication one not allowed.
    """
    if not isinstance(estimator, TrajectoryEstimator):
        raise ConfigurationError(
            f"estimator must be a TrajectoryEstimator, got {type(estimator).__name__}"
        )
    if estimator.uses_communication and not allow_communication:
        raise ConfigurationError(
            "estimator is told the leader's trajectory (explicit communication); pass"
            " allow_communication=True to use it as a reference"
        )
    return estimator


class PrescribedPerformanceEstimator(TrajectoryEstimator):
    """The paper's prescribed-performance estimator (21)-(23), on any number of axes.

    With ``w = (1 + c_f)/(N + 1)`` the follower's weight and the normalized error
    ``e = (x_o (-) x_df)/(1 - w)`` (the paper's ``3 (x_o - x_df)/(c_l + 1)`` for N = 2), each
    axis ``j`` follows

    * (22): ``xd_df_j = k_j ln((1 + xi_j)/(1 - xi_j))``, ``xi_j = e_j/rho_j(t)`` (24);
    * (23): ``xdd_df_j = 2 k_j/(1 - xi_j^2) (ed_j rho_j - e_j rhod_j)/rho_j^2``, with
      ``ed = (xd_o - xd_df)/(1 - w)`` from the measured object velocity.

    Theorem 2: if ``|e_j(0)| < rho_j(0)`` then ``|e_j(t)| < rho_j(t)`` for all t.

    Barrier: the theorem keeps ``|xi_j| < 1``; a sampled implementation, a disturbance or a too
    tight ``rho_inf`` can reach it. On an axis with ``|xi_j| >= xi_max`` (default 0.999) the law
    saturates: (22) uses ``xi_j`` clipped to ``+-xi_max`` (a velocity of ``7.6 k_j``) and (23),
    the derivative of the saturated law, is zero. It never returns NaN or inf and recovers once
    the error is back inside; :meth:`normalized_error` reports the unclipped value so that a
    caller can count the events.

    Args:
        performance: ``rho(t)`` per axis.
        k: gain ``k_j`` > 0 of (22) [unit of x per second]; scalar or per axis.
        c: this follower's load-sharing coefficient ``c_f`` in (0, 1).
        n_robots: team size ``N`` >= 2 (the paper: 2).
        xi_max: clip of ``|xi_j|`` used at the barrier, in (0, 1).
    """

    def __init__(
        self,
        performance: PerformanceFunction,
        k,
        c: float,
        n_robots: int = 2,
        xi_max: float = 0.999,
    ) -> None:
        if not isinstance(performance, PerformanceFunction):
            raise ConfigurationError(
                f"performance must be a PerformanceFunction, got {type(performance).__name__}"
            )
        self.performance = performance
        k_arr = positive_vector("k", k)
        self.k = alg.as_param(k_arr[0] if np.ndim(k) == 0 else k_arr)
        self.weight = impedance_weight(c, n_robots)
        self.xi_max = positive("xi_max", xi_max)
        if self.xi_max >= 1.0:
            raise ConfigurationError(f"xi_max must be in (0, 1), got {xi_max!r}")
        self._inv_one_minus_w = 1.0 / (1.0 - self.weight)
        #: ``max_j |e_j/rho_j|`` (unclipped) at the last :meth:`rates` call: a diagnostic.
        self.last_max_abs_xi = 0.0

    def normalized_error(self, t: float, error):
        """``xi = e/rho(t)`` (24), with ``e = error/(1 - w)``; not clipped."""
        return error * self._inv_one_minus_w / self.performance.value(t)

    def check_initial(self, t0: float, error0) -> None:
        """Refuse a start with ``|e_j(t0)| >= rho_j(t0)`` (Theorem 2 needs it strict)."""
        xi0 = self.normalized_error(t0, error0)
        if alg.max_abs(xi0) >= 1.0:
            raise EstimatorBoundsError(
                "initial estimation error breaks |e(0)| < rho(0): "
                f"|e/rho| = {alg.max_abs(xi0):.3g}; raise rho0 or start the estimate closer"
            )

    def check_period(self, period: float, D, K) -> None:
        """Refuse a gain ``k_j`` above :data:`STABLE_GAIN_MARGIN` times the
        :func:`largest_stable_gain` of its axis at ``period``.

        The holder integrates the estimate by explicit Euler; near steady state the estimator's
        gain is ``2 k/((1 - w) rho_inf)`` (hundreds per second for the paper's values), so the
        period bounds ``k``. The simple Euler bound ``k < (1 - w) rho_inf/dt`` is not
        conservative: the object follows the estimate through (17) and (23), which moves the
        edge (measured on the two-youBot scenario, dt = 1 ms, rho_inf = 0.01 m, w = 0.5,
        D = 20, K = 100: predicted 3.91, simulated between 3.7 and 3.85; the Euler bound says 5).

        Raises:
            ConfigurationError: naming the axis, ``k`` and the largest gain accepted.
        """
        D = np.atleast_1d(np.asarray(D, dtype=float))
        K = np.broadcast_to(np.asarray(K, dtype=float), D.shape)
        k = np.broadcast_to(np.asarray(self.k, dtype=float), D.shape)
        rho_inf = np.broadcast_to(np.asarray(self.performance.final, dtype=float), D.shape)
        for j in range(D.size):
            check_impedance(D[j], K[j], period, j)
            k_max = largest_stable_gain(rho_inf[j], self.weight, D[j], K[j], period)
            if k[j] > STABLE_GAIN_MARGIN * k_max:
                raise ConfigurationError(
                    f"k = {k[j]:.4g} on axis {j} makes the estimate's explicit update unstable at"
                    f" the period {period:.4g} s (rho_inf = {rho_inf[j]:.4g}, w = "
                    f"{self.weight:.3g}, D = {D[j]:.4g}, K = {K[j]:.4g}): the edge is k ="
                    f" {k_max:.4g}; use k <= {STABLE_GAIN_MARGIN * k_max:.4g}"
                    f" ({STABLE_GAIN_MARGIN:g} of it), a larger rho_inf or a shorter period"
                )

    def check_loop(self, loop) -> None:
        """Refuse gains ``k`` above :data:`STABLE_GAIN_MARGIN` of the edge of the sampled
        ``loop`` (a :class:`~coopctrl.loop.SampledLoop`) along ``k``'s own direction.

        Raises:
            ConfigurationError: naming ``k``, the edge and the largest gain accepted.
        """
        k = np.broadcast_to(np.asarray(self.k, dtype=float), (6,))
        if loop.radius(k / STABLE_GAIN_MARGIN) < 1.0:
            return
        sigma = loop.gain_edge(k)
        edge = ", ".join(f"{x:.4g}" for x in sigma * k)
        raise ConfigurationError(
            f"k = {self.k} is {1.0 / sigma:.3g} of the edge of the sampled loop this follower"
            f" runs (dt = {loop.dt:.4g} s, readings {loop.delay} sample(s) old through its"
            f" filter, alpha = {float(np.max(loop.alpha)):.4g}): the edge is k = [{edge}]; use"
            f" k <= {STABLE_GAIN_MARGIN:g} of it, a larger rho_inf or a shorter period"
        )

    def rates(self, t: float, error, xd_o, aux=None):
        """(22) and (23); see the class docstring. ``aux`` is unused."""
        rho, rho_rate = self.performance.value_and_rate(t)
        xd_df, xdd_df, self.last_max_abs_xi = kern.prescribed_performance_rates(
            error, xd_o, rho, rho_rate, self.k, self._inv_one_minus_w, self.xi_max
        )
        return xd_df, xdd_df, None


class KosugeBaseline(TrajectoryEstimator):
    """RECONSTRUCTION of the baseline estimator of Kosuge et al. [14]; not their published law.

    The paper compares against [14] without giving its equations; it says the follower estimates
    the leader's desired motion from the object's motion assuming constant velocity. This is a
    second-order tracking filter of the measured object motion with gains ``a`` (velocity) and
    ``b`` (position)::

        xd_hat = v_hat,    vd_hat = a (xd_o - v_hat) + b (x_o (-) x_hat)

    The follower then uses ``(x_hat, v_hat, 0)`` as its desired trajectory: zero desired
    acceleration is the constant-velocity premise of [14]. In 6-D the same law runs on SE(3):
    ``x_o (-) x_hat`` is the pose error ``[p_o - p_hat; log3(R_o R_hat^T)]``, ``v_hat`` a twist
    (world axes) and the holder integrates ``x_hat`` with it on SE(3), as every estimate here
    (a reconstruction too: [14] is planar). The alternative, feeding the filter's
    own ``vd_hat`` into (17), makes the follower passive when ``a = D, b = K`` (its commanded
    acceleration vanishes identically, docs/design.md Sec. 3); it is one argument away
    (``acceleration_feedforward=True``).

    Args:
        a: velocity gain ``a`` > 0 [1/s] (the paper: 2).
        b: position gain ``b`` > 0 [1/s^2] (the paper: 1).
        acceleration_feedforward: use the filter's acceleration instead of zero.
    """

    has_aux = True

    def __init__(self, a: float, b: float, acceleration_feedforward: bool = False) -> None:
        self.a = positive("a", a)
        self.b = positive("b", b)
        self.acceleration_feedforward = bool(acceleration_feedforward)

    def initial_aux(self, xd_o0):
        """``v_hat(0) = xd_o(0)``: the filter starts on the measured object velocity."""
        return xd_o0

    def rates(self, t: float, error, xd_o, aux):
        """Velocity ``v_hat``, acceleration (0 or ``vd_hat``), and ``vd_hat``."""
        v_hat = aux
        vd_hat = self.a * (xd_o - v_hat) + self.b * error
        return v_hat, (vd_hat if self.acceleration_feedforward else 0.0 * vd_hat), vd_hat


class ExplicitReference(TrajectoryEstimator):
    """Explicit communication: the follower is told the leader's desired trajectory.

    Not an estimator and not decentralized; it bounds what any implicit scheme can reach. The
    estimate starts on ``x_dl(t0)`` and moves with ``xd_dl``, so it equals ``x_dl`` up to the
    holder's integration error (first order in the period). Works on a line (a
    :class:`~coopctrl.trajectory.Trajectory`) and in 6-D (an :class:`~coopctrl.trajectory.
    SE3Trajectory`: the estimate starts on the pose ``x_dl(t0)``, the holder integrates the
    twist on SE(3)).

    Args:
        trajectory: the leader's desired trajectory ``x_dl(t)``.
    """

    uses_communication = True

    def __init__(self, trajectory: Trajectory | SE3Trajectory) -> None:
        if not isinstance(trajectory, (Trajectory, SE3Trajectory)):
            raise ConfigurationError(
                "trajectory must be a Trajectory or an SE3Trajectory, got"
                f" {type(trajectory).__name__}"
            )
        self.trajectory = trajectory
        self._t0 = 0.0

    def initial_estimate(self, t0: float, x_o0):
        """``x_dl(t0)`` (a ``pin.SE3`` for an SE(3) trajectory); ``t0`` is remembered, since
        :meth:`rates` is given the time since the start."""
        self._t0 = float(t0)
        if isinstance(self.trajectory, SE3Trajectory):
            return self.trajectory.pose(t0)
        return self.trajectory.evaluate(t0)[0]

    def rates(self, t: float, error, xd_o, aux=None):
        """``xd_dl`` and ``xdd_dl`` at ``t0 + t``, whatever the measurements."""
        out = self.trajectory.evaluate(self._t0 + t)
        return out[-2], out[-1], None
