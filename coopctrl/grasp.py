"""The grasp matrix (12) and internal forces in its null space (Remark 1).

``G = [J_o1^T ... J_oN^T]`` (6 x 6N) maps the robots' wrenches ``F = [F_1; ...; F_N]`` (each
the wrench the object exerts on an end effector, about its origin, world axes) to the wrench
``-G F`` they apply to the object about its centre of mass. Wrenches in the null space of ``G``
squeeze the object without moving it: the internal forces.

:func:`internal_forces` returns the internal wrench closest to a setpoint ``F_hat``::

    min_F ||F - F_hat||^2   s.t.  G F = 0   [, lower <= F <= upper]

without bounds in closed form, ``F = (I - G^# G) F_hat`` with ``G^# = G^T (G G^T)^-1`` the right
pseudo-inverse; with bounds as a dense QP solved by proxsuite (warm-started when called again
with the same sizes). Both agree without bounds.
"""

from __future__ import annotations

import numpy as np

from .errors import DimensionError, InfeasibleQPError, NonFiniteInputError
from .object import grasp_jacobian

__all__ = [
    "grasp_matrix",
    "grasp_pseudo_inverse",
    "internal_force_projector",
    "internal_forces",
    "InternalForceQP",
]


def grasp_matrix(offsets) -> np.ndarray:
    """``G = [J_o1^T ... J_oN^T]`` (12), (6, 6N).

    Args:
        offsets: the grasp offsets ``l_i = p_i - p_o`` (N, 3) in world axes [m].

    Raises:
        DimensionError: not N x 3. NonFiniteInputError: NaN or inf.
    """
    L = np.asarray(offsets, dtype=float)
    if L.ndim != 2 or L.shape[1] != 3 or L.shape[0] < 1:
        raise DimensionError(f"offsets must have shape (N, 3), got {L.shape}")
    if not np.all(np.isfinite(L)):
        raise NonFiniteInputError("offsets must be finite")
    return np.hstack([grasp_jacobian(l).T for l in L])


def grasp_pseudo_inverse(G: np.ndarray) -> np.ndarray:
    """Right pseudo-inverse ``G^# = G^T (G G^T)^-1`` (6N, 6); ``G G^# = I``.

    ``G`` always has full row rank: each block ``J_oi^T`` is invertible.
    """
    return G.T @ np.linalg.inv(G @ G.T)


def internal_force_projector(G: np.ndarray) -> np.ndarray:
    """``P = I - G^# G`` (6N, 6N): the orthogonal projector onto the null space of ``G``."""
    return np.eye(G.shape[1]) - grasp_pseudo_inverse(G) @ G


def _check(G, F_hat, lower, upper):
    G = np.asarray(G, dtype=float)
    F_hat = np.asarray(F_hat, dtype=float)
    if G.ndim != 2 or G.shape[0] != 6 or G.shape[1] % 6:
        raise DimensionError(f"G must have shape (6, 6N), got {G.shape}")
    n = G.shape[1]
    if F_hat.shape != (n,):
        raise DimensionError(f"F_hat must have shape ({n},), got {F_hat.shape}")
    if not (np.all(np.isfinite(G)) and np.all(np.isfinite(F_hat))):
        raise NonFiniteInputError("G and F_hat must be finite")
    bounds = []
    for name, b, default in (("lower", lower, -np.inf), ("upper", upper, np.inf)):
        if b is None:
            bounds.append(np.full(n, default))
            continue
        b = np.broadcast_to(np.asarray(b, dtype=float), (n,)).copy()
        if np.any(np.isnan(b)):
            raise NonFiniteInputError(f"{name} must not hold NaN")
        bounds.append(b)
    lo, hi = bounds
    if np.any(lo > hi):
        j = int(np.argmax(lo > hi))
        raise InfeasibleQPError(f"lower[{j}] = {lo[j]} exceeds upper[{j}] = {hi[j]}")
    return G, F_hat, lo, hi


#: proxsuite's primal and dual infeasibility tolerances for :class:`InternalForceQP`.
INFEASIBILITY_TOLERANCE = 1e-12
#: A closest-feasible answer that breaks ``G F = 0`` or a bound by more than this (relative to
#: its largest entry) proves the bounded problem infeasible.
FEASIBILITY_TOLERANCE = 1e-9


class InternalForceQP:
    """The internal-force QP of Remark 1 on proxsuite's dense solver, warm-started.

    ``min ||F - F_hat||^2 s.t. G F = 0, lower <= F <= upper``. The first :meth:`solve` sets the
    problem up; later calls update it and start from the previous solution, and set it up anew
    (cold) whenever the warm start does not end solved.

    Args:
        n_robots: team size N (the QP has 6N variables and 6 equalities).
        eps_abs: absolute tolerance of the solver.
    """

    def __init__(self, n_robots: int, eps_abs: float = 1e-11) -> None:
        from proxsuite import proxqp  # imported here: keep `import coopctrl` light

        self._proxqp = proxqp
        self.n = 6 * int(n_robots)
        self._qp = proxqp.dense.QP(self.n, 6, self.n)
        self._qp.settings.eps_abs = eps_abs
        self._qp.settings.eps_rel = 0.0
        self._qp.settings.max_iter = 1000
        # proxsuite declares infeasibility at a certificate of 1e-4 by default, which refused
        # feasible tight boxes (12 of 300 in tests/test_object_grasp.py): ask for a certificate
        # at the solution's own tolerance
        self._qp.settings.eps_primal_inf = INFEASIBILITY_TOLERANCE
        self._qp.settings.eps_dual_inf = INFEASIBILITY_TOLERANCE
        self._H = np.eye(self.n)
        self._C = np.eye(self.n)
        self._b = np.zeros(6)
        self._ready = False

    def solve(self, G, F_hat, lower=None, upper=None) -> np.ndarray:
        """The internal wrench closest to ``F_hat`` within the bounds (6N,) [N, N m].

        Raises:
            InfeasibleQPError: no internal wrench satisfies the bounds.
        """
        G, F_hat, lo, hi = _check(G, F_hat, lower, upper)
        if G.shape[1] != self.n:
            raise DimensionError(f"G must have {self.n} columns for this QP, got {G.shape[1]}")
        # proxsuite wants finite bounds: replace infinities by a large magnitude
        big = 1e20
        lo, hi = np.maximum(lo, -big), np.minimum(hi, big)
        qp, out = self._qp, self._proxqp.QPSolverOutput
        if self._ready:  # warm: from the previous solution, the problem updated in place
            qp.settings.initial_guess = self._proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            qp.update(g=-F_hat, A=G, l=lo, u=hi)
            qp.solve()
            if qp.results.info.status == out.PROXQP_SOLVED:
                return qp.results.x.copy()
        # cold: set the problem up anew. A warm start after the problem changed can end on a
        # false infeasibility (measured: 13-17 of 60 random feasible problems), so a warm
        # failure is always retried cold before anything is raised.
        status = self._solve_cold(G, F_hat, lo, hi, closest=False)
        if status == out.PROXQP_PRIMAL_INFEASIBLE:
            # proxsuite's infeasibility certificate is not conclusive on tight boxes (it refused
            # 2 of 300 feasible ones even at a 1e-12 tolerance): solve for the closest feasible
            # problem, and refuse only when its answer really breaks the bounds or G F = 0
            self._solve_cold(G, F_hat, lo, hi, closest=True)
            x = qp.results.x
            violation = max(np.abs(G @ x).max(), np.max(lo - x), np.max(x - hi))
            scale = 1.0 + np.abs(x).max()
            if not violation <= FEASIBILITY_TOLERANCE * scale:
                raise InfeasibleQPError(
                    "no internal wrench satisfies the bounds with G F = 0 (the closest one "
                    f"breaks them by {violation:.3g})"
                )
            status = out.PROXQP_SOLVED
        self._ready = status == out.PROXQP_SOLVED
        if status != out.PROXQP_SOLVED:
            raise InfeasibleQPError(f"internal-force QP not solved: {status}")
        return qp.results.x.copy()

    def _solve_cold(self, G, F_hat, lo, hi, closest: bool):
        qp = self._qp
        qp.settings.primal_infeasibility_solving = closest
        qp.settings.initial_guess = (
            self._proxqp.InitialGuess.NO_INITIAL_GUESS
            if closest
            else self._proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        )
        qp.init(self._H, -F_hat, G, self._b, self._C, lo, hi)
        qp.solve()
        status = qp.results.info.status
        qp.settings.primal_infeasibility_solving = False
        return status


_QP_CACHE: dict[int, InternalForceQP] = {}


def internal_forces(G, F_hat, lower=None, upper=None) -> np.ndarray:
    """The internal wrench ``F`` closest to ``F_hat`` with ``G F = 0`` (Remark 1).

    Without bounds: the closed form ``(I - G^# G) F_hat``. With bounds: the QP of
    :class:`InternalForceQP` (one warm-started solver per team size is kept between calls).

    Args:
        G: grasp matrix (6, 6N).
        F_hat: setpoint (6N,) [N, N m].
        lower, upper: optional bounds on each entry of ``F`` (scalars or (6N,)).

    Returns:
        ``F`` (6N,), with ``G F = 0``.

    Raises:
        DimensionError, NonFiniteInputError: bad input. InfeasibleQPError: bounds that no
            internal wrench satisfies.
    """
    if lower is None and upper is None:
        G, F_hat, _, _ = _check(G, F_hat, None, None)
        return F_hat - grasp_pseudo_inverse(G) @ (G @ F_hat)
    n_robots = np.shape(G)[1] // 6
    qp = _QP_CACHE.get(n_robots)
    if qp is None:
        qp = _QP_CACHE[n_robots] = InternalForceQP(n_robots)
    return qp.solve(G, F_hat, lower, upper)
