"""The team's closed loop as the controllers really run it, linearised at a still hold.

The paper's stability analysis is in continuous time with instantaneous wrench readings. The
controllers here run at a period ``dt`` on readings ``d`` samples old through the first-order
low-pass of :mod:`coopctrl.sensing`, and a follower advances its estimate by explicit Euler.
:class:`SampledLoop` is that loop, one sample at a time, in the order a step runs:

1. each robot reads ``r_i = F_i[k - d]`` and filters it, ``Ff_i = (1 - a) Ff_i + a r_i``;
2. a follower's (22)-(23) linearised at ``xi = 0, rho = rho_inf``: ``xd_df = Gamma (x_o -
   x_df)``, ``xdd_df = Gamma (xd_o - xd_df)``, ``Gamma = diag(2 k_j/((1 - w) rho_inf_j))``;
   the leader's reference is fixed;
3. (17) ``xdd_cmd_i``, and (13)-(15) at rest: ``U_i = -Ff_i + Lambda_i J_oi ((1 + c_i)
   xdd_cmd_i + M_o^-1 J_oi^T Ff_i)``;
4. the rigid chain: ``M_tot xdd_o = sum_i J_oi^T U_i``, ``M_tot = M_o + sum_i J_oi^T Lambda_i
   J_oi``, and the wrench on each hand ``F_i = Lambda_i J_oi xdd_o - U_i`` (the readings of the
   next samples);
5. semi-implicit Euler, as the plants integrate: ``xd_o += dt xdd_o``, ``x_o += dt xd_o``;
   the estimate ``x_df += dt xd_df``.

Driven by the leader's reference (:meth:`SampledLoop.reference_response`), the loop gives the
object's lag ``x_o - sum_i w_i x_di`` behind the weighted references, the ``Delta x_bar`` of
(20) and (31), which is zero in the paper's continuous loop started on the path, and not in
the loop as run: the filtered, late readings lag the accelerations, and the estimate's explicit
update (``Gamma dt`` is 0.8 at the youBots' defaults) puts ``x_df`` and the derivatives (23)
hands the impedance law out of step.

**The static load.** At a still hold every hand carries a wrench ``F_h,i`` (its share of the
weight and its internal-force setpoint, world axes), and it does not drop out of the
linearisation once readings are late. When the object turns by ``dtheta`` its grasp points
turn with it, so the hold forces' moment about the centre of mass changes by ``S_i dtheta``,
``S_i = [f_h,i]x [l_i]x`` (``dJ_oi^T F_h,i``, rotational rows), and the internal setpoint,
constant in object axes, turns with the box as each robot sees it: ``J_oi^T F_int,i`` changes by
``-[g_i]x dtheta`` per block, ``g_i = J_oi^T F_h,i + c_i G_o`` (``G_o = -sum_j J_oj^T F_h,j`` at
the hold). Step 3 then reads ``U_i = -Ff_i + Lambda_i J_oi V_i`` with
``V_i = (1 + c_i) xdd_cmd_i + M_o^-1 (J_oi^T Ff_i + (S_i + Q_i) dtheta)``, ``Q_i dtheta =
[g_i,f x dtheta; g_i,t x dtheta]``, and step 4 ``M_tot xdd_o = sum_i (J_oi^T U_i - S_i dtheta)``.
The controller's ``S_i dtheta`` is computed now from a reading ``d`` samples old, the object's
from the true wrench now: with instantaneous readings they cancel, and so do the ``Q_i``
(``sum_i J_oi^T F_int,i = 0`` at every pose), leaving (19); with late ones they do not, and a
lightly damped sideways/roll/yaw mode of two youBots holding a box grows where the loop without
them decays. Pass the hold wrenches (``hold_wrenches``, :func:`hold_wrenches`) to keep them;
``None`` is the loop without a static load (no gravity, no squeeze).

With instantaneous readings (``alpha = None``) steps 1 and 4 collapse into the paper's
``xdd_o = sum_i w_i xdd_cmd_i`` (19); the loop's spectral radius is then
:func:`~coopctrl.estimation.estimator_loop_radius` of its worst axis (a test checks it). The
bias terms (``mu_i``, ``p_i``, ``C_o``) are quadratic in the velocities or compensated by each
robot with its own ``q`` and drop out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from .errors import ConfigurationError
from .object import GRAVITY
from .sharing import impedance_weight

__all__ = ["SampledLoop", "Mode", "eigenvalue_modes", "hold_wrenches"]


@dataclass(frozen=True)
class Mode:
    """One mode: ``rate`` [1/s] (``Re(s)``: > 0 grows), ``frequency`` [Hz] (>= 0) and its
    ``amplitude`` (a fitted mode's in the signal at the window's start, normalised units; 1 for
    a model's)."""

    rate: float
    frequency: float
    amplitude: float

    def as_dict(self) -> dict:
        return {"rate": self.rate, "frequency": self.frequency, "amplitude": self.amplitude}


def eigenvalue_modes(eigenvalues: np.ndarray, dt: float) -> list[Mode]:
    """The modes of a sampled loop whose transition matrix has these eigenvalues, slowest
    first, one of each conjugate pair: ``s = ln(lambda)/dt`` (``amplitude`` 1: a model's modes
    have none); an eigenvalue at zero (a pure delay) is left out.

    Args:
        eigenvalues: the transition matrix's eigenvalues (n,). dt: its period [s].
    """
    lam = np.asarray(eigenvalues).astype(complex)
    s = np.log(lam[np.abs(lam) > 1e-12]) / dt
    found = {(round(float(x.real), 9), round(abs(float(x.imag)) / (2 * math.pi), 9))
             for x in s}  # fmt: skip
    return [Mode(r, f, 1.0) for r, f in sorted(found, key=lambda m: -m[0])]


def hold_wrenches(J_ois, c, mass: float, internal_wrenches=None) -> np.ndarray:
    """The wrenches ``F_h,i`` (N, 6) on the hands at a still hold, world axes [N, N m]: each
    robot's share of the weight and its internal-force setpoint, (15) at rest,
    ``F_h,i = F_int,i - c_i J_oi^-T G_o`` with ``G_o = [-m g; 0]``.

    Args:
        J_ois: each grasp's ``J_oi`` (6, 6) at the hold.
        c: the load shares (N,).
        mass: the object's mass [kg].
        internal_wrenches: each hand's internal-force setpoint ``F_int,i`` in world axes (N, 6)
            (torque about its grasp point), or ``None`` for none.
    """
    G_o = np.concatenate([-mass * GRAVITY, np.zeros(3)])
    out = np.zeros((len(J_ois), 6)) if internal_wrenches is None else np.array(
        internal_wrenches, dtype=float)  # fmt: skip
    for i, J in enumerate(J_ois):
        out[i] -= c[i] * np.linalg.solve(J.T, G_o)
    return out


@dataclass(frozen=True)
class SampledLoop:
    """The linearised sampled loop of a team (module docstring).

    Args:
        Lambdas: each robot's task-space inertia at its grasp frame, world axes (6, 6) [kg,
            kg m^2].
        J_ois: each grasp's ``J_oi`` of (6) (6, 6).
        M_o: the object's inertia ``blkdiag(m I, R I_b R^T)`` (6, 6).
        c: the load shares (N,) of (16).
        D, K: the impedance gains of (17) per axis (6,) [1/s], [1/s^2].
        dt: the control period [s].
        followers: the indices of the robots that estimate (the others follow a fixed
            reference).
        rho_inf: the followers' ultimate bounds per axis (6,) [m, rad].
        alpha: the wrench filter's coefficient of each robot (N,), or ``None`` for the paper's
            instantaneous readings.
        delay: the readings' age in samples, >= 1 (sampled readings only).
        hold_wrenches: the wrenches on the hands at the hold (N, 6), world axes [N, N m]
            (:func:`hold_wrenches`): the static load's terms (module docstring); ``None``
            leaves them out (a loop without gravity or squeeze).
        plant_Lambdas, plant_M_o: the plant's true task-space inertias and object inertia
            when they differ from what the controllers believe (``Lambdas``, ``M_o``, which
            their laws use): a model error (sampled readings only; the hold wrenches are then
            the plant's). ``None``: the controllers' model is the plant's.
    """

    Lambdas: tuple
    J_ois: tuple
    M_o: np.ndarray
    c: np.ndarray
    D: np.ndarray
    K: np.ndarray
    dt: float
    followers: tuple
    rho_inf: np.ndarray
    alpha: np.ndarray | None = None
    delay: int = 1
    hold_wrenches: np.ndarray | None = None
    plant_Lambdas: tuple | None = None
    plant_M_o: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.Lambdas)
        if len(self.J_ois) != n or np.shape(self.c) != (n,):
            raise ConfigurationError("Lambdas, J_ois and c must have one entry per robot")
        if self.plant_Lambdas is not None and len(self.plant_Lambdas) != n:
            raise ConfigurationError(f"plant_Lambdas must have one entry per robot ({n})")
        if self.plant_M_o is not None and np.shape(self.plant_M_o) != (6, 6):
            raise ConfigurationError("plant_M_o must be a (6, 6) inertia")
        if self.alpha is None and (self.plant_Lambdas is not None or self.plant_M_o is not None):
            raise ConfigurationError(
                "plant_Lambdas, plant_M_o: a model error needs sampled readings (alpha); the"
                " instantaneous loop is (19), the exact model's"
            )
        if self.hold_wrenches is not None:
            F_h = np.asarray(self.hold_wrenches, dtype=float)
            if F_h.shape != (n, 6) or not np.all(np.isfinite(F_h)):
                raise ConfigurationError(
                    f"hold_wrenches must be {n} finite wrenches (N, 6), got shape {F_h.shape}"
                )
        if self.alpha is not None and np.shape(self.alpha) != (n,):
            raise ConfigurationError(f"alpha must have one coefficient per robot ({n},)")
        if isinstance(self.delay, bool) or not isinstance(self.delay, int) or self.delay < 1:
            raise ConfigurationError(f"delay must be an integer >= 1, got {self.delay!r}")
        for name, least in (("D", 0.0), ("K", 0.0), ("rho_inf", np.nextafter(0.0, 1.0))):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (6,) or not np.all(np.isfinite(value)) or np.any(value < least):
                raise ConfigurationError(
                    f"{name} must be 6 finite values {'> 0' if least else '>= 0'}, got {value}"
                )
        if not (math.isfinite(self.dt) and self.dt > 0.0):
            raise ConfigurationError(f"dt must be a finite period > 0 [s], got {self.dt!r}")
        if not all(0 <= f < n for f in self.followers):
            raise ConfigurationError(f"followers must be robot indices in [0, {n})")

    @property
    def n_robots(self) -> int:
        return len(self.Lambdas)

    def on_plant(self, plant_Lambdas, plant_M_o: np.ndarray) -> SampledLoop:
        """This loop (the controllers' model) on a plant whose task-space inertias and object
        inertia are ``plant_Lambdas`` and ``plant_M_o``: the hold wrenches carry the plant's
        weight with the same shares and squeeze (:func:`hold_wrenches`)."""
        F_h = None
        if self.hold_wrenches is not None:
            mass, true_mass = float(self.M_o[0, 0]), float(np.asarray(plant_M_o)[0, 0])
            believed = hold_wrenches(self.J_ois, self.c, mass)  # the weight's part alone
            F_h = hold_wrenches(self.J_ois, self.c, true_mass,
                                np.asarray(self.hold_wrenches) - believed)  # fmt: skip
        return replace(self, plant_Lambdas=tuple(plant_Lambdas),
                       plant_M_o=np.asarray(plant_M_o, dtype=float), hold_wrenches=F_h)  # fmt: skip

    def static_load_terms(self) -> tuple[np.ndarray, np.ndarray]:
        """``(S, Q)`` (N, 6, 3): per robot, the object's and the controller's first-order terms
        in the object's rotation ``dtheta`` (module docstring): ``S_i = dJ_oi^T F_h,i`` (the
        hold forces' moment about the turning grasp points, rotational rows) and ``Q_i`` (the
        internal setpoint turning with the box). Zero without ``hold_wrenches``."""
        n = self.n_robots
        S, Q = np.zeros((n, 6, 3)), np.zeros((n, 6, 3))
        if self.hold_wrenches is None:
            return S, Q
        F_h = np.asarray(self.hold_wrenches, dtype=float)
        moments = np.array([J.T @ F for J, F in zip(self.J_ois, F_h)])  # J_oi^T F_h,i
        G_o = -moments.sum(axis=0)
        for i, J in enumerate(self.J_ois):
            l_cross = -J[:3, 3:]  # J_oi = [[I, -[l]x], [0, I]]
            S[i, 3:] = pin.skew(F_h[i, :3]) @ l_cross
            g = moments[i] + self.c[i] * G_o  # J_oi^T F_int,i
            Q[i, :3], Q[i, 3:] = pin.skew(g[:3]), pin.skew(g[3:])
        return S, Q

    def _sizes(self) -> tuple[int, int, int]:
        n, nf = self.n_robots, len(self.followers)
        filtered = 0 if self.alpha is None else 6 * n * (1 + self.delay)
        return n, nf, 12 + 6 * nf + filtered

    def matrix(self, k) -> np.ndarray:
        """The loop's transition matrix for the estimator gains ``k`` (scalar or (6,)).

        State: ``x_o, xd_o`` (12), each follower's ``x_df`` (6 each), then with sampled
        readings each robot's filtered wrench and its last ``d`` true wrenches (6 (1 + d)
        each).
        """
        _n, _nf, size = self._sizes()
        gain = np.broadcast_to(np.asarray(k, dtype=float), (6,))
        return self._step(np.eye(size), gain, np.zeros((18, size)))

    def disturbance_matrix(self, k) -> np.ndarray:
        """``E`` (size, 6 (N + 1)) of ``z[k+1] = A z[k] + B u[k] + E d[k]``: the response to
        wrenches ``d`` added to each robot's task-space equation (8) (6 each, world axes [N,
        N m]: ``Lambda_i xdd_i = U_i + F_i + d_i``) and, last, to the object's (11) (``M_o
        xdd_o = -sum_i J_oi^T F_i + d_o``): what a model error leaves of the terms the
        controllers compensate (gravity, the inertial and bias terms) along a path."""
        n, _nf, size = self._sizes()
        gain = np.broadcast_to(np.asarray(k, dtype=float), (6,))
        m = 6 * (n + 1)
        return self._step(np.zeros((size, m)), gain, np.zeros((18, m)), np.eye(m))

    def input_matrix(self, k) -> np.ndarray:
        """``B`` (size, 18) of ``z[k+1] = A z[k] + B u[k]``: the state's response to the
        leader's reference ``u = (x_dl, xd_dl, xdd_dl)`` (the robots that do not estimate)."""
        _n, _nf, size = self._sizes()
        gain = np.broadcast_to(np.asarray(k, dtype=float), (6,))
        return self._step(np.zeros((size, 18)), gain, np.eye(18))

    def reference_response(
        self, k, reference: np.ndarray, disturbance: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The loop from rest driven by the leader's reference samples.

        Args:
            k: the estimator gains (scalar or (6,)).
            reference: (T, 18) rows ``(x_dl, xd_dl, xdd_dl)`` at the loop's period, relative
                to the hold it is linearised at [m, rad; /s; /s^2].
            disturbance: optional (T, 6 (N + 1)) wrenches of :meth:`disturbance_matrix` at the
                same samples [N, N m].

        Returns:
            ``x_o`` (T, 6) and the followers' estimates ``x_df`` (T, nf, 6), each after its
            sample's step.
        """
        states = self.reference_states(k, reference, disturbance)
        nf = len(self.followers)
        return states[:, :6], states[:, 12 : 12 + 6 * nf].reshape(states.shape[0], nf, 6)

    def reference_states(
        self, k, reference: np.ndarray, disturbance: np.ndarray | None = None
    ) -> np.ndarray:
        """The states (T, size) of :meth:`reference_response` (layout of :meth:`matrix`)."""
        A, B = self.matrix(k), self.input_matrix(k)
        _n, _nf, size = self._sizes()
        drive = np.asarray(reference, dtype=float) @ B.T
        if disturbance is not None:
            drive = drive + np.asarray(disturbance, dtype=float) @ self.disturbance_matrix(k).T
        z = np.zeros(size)
        states = np.empty((drive.shape[0], size))
        for t, row in enumerate(drive):
            z = A @ z + row
            states[t] = z
        return states

    def _step(
        self, z: np.ndarray, k: np.ndarray, u: np.ndarray, d: np.ndarray | None = None
    ) -> np.ndarray:
        """One sample of the loop for the states ``z`` (size, m), references ``u`` (18, m) and
        disturbances ``d`` (6 (N + 1), m), column by column (the map is linear)."""
        n, nf, _size = self._sizes()
        dt, c = self.dt, self.c
        D, K = self.D[:, None], self.K[:, None]
        x_o, xd_o = z[:6], z[6:12]
        out = np.zeros_like(z)
        # references: the leader's u, each follower's (22)-(23) linearised
        x_d, xd_d, xdd_d = (np.zeros((n, 6, z.shape[1])) for _ in range(3))
        for i in range(n):
            if i not in self.followers:
                x_d[i], xd_d[i], xdd_d[i] = u[:6], u[6:12], u[12:]
        for f, i in enumerate(self.followers):
            gamma = (2.0 * k / ((1.0 - impedance_weight(c[i], n)) * self.rho_inf))[:, None]
            x_df = z[12 + 6 * f : 18 + 6 * f]
            x_d[i] = x_df
            xd_d[i] = gamma * (x_o - x_df)
            xdd_d[i] = gamma * (xd_o - xd_d[i])
            out[12 + 6 * f : 18 + 6 * f] = x_df + dt * xd_d[i]
        xdd_cmd = xdd_d - D * (xd_o - xd_d) - K * (x_o - x_d)  # (17), one block per robot
        if d is None:
            d = np.zeros((6 * (n + 1), z.shape[1]))
        if self.alpha is None:  # instantaneous readings: (19), the exact model's algebra
            w = np.array([impedance_weight(ci, n) for ci in c])
            xdd_o = np.einsum("i,ijm->jm", w, xdd_cmd)
            if np.any(d):
                raise ConfigurationError("disturbances need sampled readings (alpha)")
        else:
            base = 12 + 6 * nf
            block = 6 * (1 + self.delay)
            inv_M_o = np.linalg.inv(self.M_o)
            plant_Lambdas = self.Lambdas if self.plant_Lambdas is None else self.plant_Lambdas
            M_tot = (self.M_o if self.plant_M_o is None else np.asarray(self.plant_M_o)).copy()
            rhs = d[6 * n :].copy()
            U = []
            S, Q = self.static_load_terms()
            theta = x_o[3:]
            for i, (Lam, J) in enumerate(zip(self.Lambdas, self.J_ois)):
                s = base + block * i
                Ff, history = z[s : s + 6], z[s + 6 : s + block]
                reading = history[-6:]  # F[k - d]
                Ff = (1.0 - self.alpha[i]) * Ff + self.alpha[i] * reading
                moment = J.T @ Ff + (S[i] + Q[i]) @ theta  # the controller's, from its reading
                U_i = -Ff + Lam @ J @ ((1.0 + c[i]) * xdd_cmd[i] + inv_M_o @ moment)
                U.append(U_i + d[6 * i : 6 * i + 6])
                M_tot += J.T @ plant_Lambdas[i] @ J
                rhs += J.T @ U[i] - S[i] @ theta  # the object's, from the true wrench
                out[s : s + 6] = Ff
                out[s + 12 : s + block] = history[:-6]  # older readings move one place
            xdd_o = np.linalg.solve(M_tot, rhs)
            for i, (Lam, J) in enumerate(zip(plant_Lambdas, self.J_ois)):
                s = base + block * i
                out[s + 6 : s + 12] = Lam @ J @ xdd_o - U[i]  # F[k], the newest reading
        out[6:12] = xd_o + dt * xdd_o
        out[:6] = x_o + dt * out[6:12]
        return out

    def modes(self, k) -> list[Mode]:
        """The loop's modes at the gains ``k`` (:func:`eigenvalue_modes` of :meth:`matrix`)."""
        return eigenvalue_modes(np.linalg.eigvals(self.matrix(k)), self.dt)

    def radius(self, k) -> float:
        """The spectral radius of :meth:`matrix`: the loop is stable below one."""
        return float(np.max(np.abs(np.linalg.eigvals(self.matrix(k)))))

    def gain_edge(self, k) -> float:
        """The largest ``sigma`` with ``radius(sigma k) < 1`` (bisection to 0.1 %): the edge
        of the estimator gains along the direction ``k`` (scalar or (6,), > 0).

        Raises:
            ConfigurationError: the loop is unstable at any gain (the force loop's filter, or
                the impedance gains at this period and delay).
        """
        direction = np.broadcast_to(np.asarray(k, dtype=float), (6,))
        if not np.all(direction > 0.0):
            raise ConfigurationError(f"k must be > 0 on every axis, got {direction}")
        if replace(self, followers=()).radius(direction) >= 1.0:  # the filter and D, K alone
            raise ConfigurationError(
                "the sampled loop is unstable for any estimator gain: the wrench filter or"
                f" the impedance gains (D, K) do not hold at dt = {self.dt:g} s, delay ="
                f" {self.delay} samples"
            )
        lo = 1.0
        while self.radius(lo * direction) >= 1.0:  # stable near k = 0 (the estimates slow)
            lo *= 0.1
            if lo < 1e-300:
                raise ConfigurationError("the sampled loop is unstable at every estimator gain")
        hi = 2.0 * lo
        while self.radius(hi * direction) < 1.0:
            lo, hi = hi, 2.0 * hi
        while hi - lo > 1e-3 * hi:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self.radius(mid * direction) < 1.0 else (lo, mid)
        return lo
