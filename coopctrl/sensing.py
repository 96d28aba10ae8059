"""Sampled wrist-wrench sensing: the force loop and the low-pass filter that makes it stable.

The law (13)-(14) feeds the wrist reading back through ``alpha_i = dU_i/dF_i = Lambda_i J_oi
M_o^-1 J_oi^T - I`` (:meth:`~coopctrl.controllers.CooperativeController.wrench_feedthrough`).
In a rigid chain, a change ``dU_j`` of robot j's task wrench changes robot i's grasp wrench by::

    dF_i = Lambda_i J_oi M_tot^-1 J_oj^T dU_j - delta_ij dU_j,
    M_tot = M_o + sum_k J_ok^T Lambda_k J_ok

(every hand moves with the object; the object and the hands share the effort), so with readings
used one sample late the wrenches obey ``F_k = a + K F_{k-1}`` with the loop matrix
``K_ij = (Lambda_i J_oi M_tot^-1 J_oj^T - delta_ij) alpha_j`` (:func:`loop_matrix`). When the
hands look much heavier than the object, ``K`` has eigenvalues far below -1 and the loop
diverges at any rate (docs/design.md Sec. 4.1; -25.64 for two youBots holding a 0.8 kg box).

A first-order low-pass ``F_f += a (F_read - F_f)`` turns each eigenvalue ``lambda`` of ``K`` into
``1 - a (1 - lambda)``: stable if and only if ``a < 2 Re(1 - lambda)/|1 - lambda|^2`` for every
``lambda``, which for real ``lambda = -g`` is the window ``a < 2/(1 + g)``
(:func:`stable_filter_bound`). A robot knows its own ``Lambda_i``, the object and every grasp
(offline constants) but not the other robots' inertias: it estimates ``K`` assuming each other
robot holds the object as it does (its own ``Lambda_i`` carried to their grasps by the relative
grasp rotations), which is exact for a team of identical robots placed symmetrically
(:meth:`~coopctrl.controllers.CooperativeController.estimated_loop_matrix`). A very small ``a``
is stable for the force loop but slows the wrench the impedance law sees; it is warned about.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .errors import ConfigurationError

__all__ = [
    "loop_matrix",
    "loop_gain",
    "stable_filter_bound",
    "WrenchFilter",
    "WrenchLowPass",
]


def loop_matrix(Lambdas, J_ois, inv_M_o) -> np.ndarray:
    """The sampled force loop ``K`` (6N, 6N) of a rigid chain: ``F_k = a + K F_{k-1}``.

    Args:
        Lambdas: each hand's task-space inertia (6, 6), world axes.
        J_ois: each grasp's ``J_oi`` (6, 6).
        inv_M_o: the object's ``M_o^-1`` (6, 6).
    """
    n = len(Lambdas)
    M_tot = np.linalg.inv(inv_M_o)
    alphas = []
    for Lam, J in zip(Lambdas, J_ois):
        M_tot = M_tot + J.T @ Lam @ J
        alphas.append(Lam @ J @ inv_M_o @ J.T - np.eye(6))
    inv_M_tot = np.linalg.inv(M_tot)
    K = np.zeros((6 * n, 6 * n))
    for i, (Lam_i, J_i) in enumerate(zip(Lambdas, J_ois)):
        for j, (J_j, a_j) in enumerate(zip(J_ois, alphas)):
            block = Lam_i @ J_i @ inv_M_tot @ J_j.T
            if i == j:
                block = block - np.eye(6)
            K[6 * i : 6 * i + 6, 6 * j : 6 * j + 6] = block @ a_j
    return K


def stable_filter_bound(K: np.ndarray, delay: int = 1) -> float:
    """The largest stable low-pass coefficient for the loop ``K`` read ``delay`` samples late.

    With the reading used at step k the true wrench of step ``k - delay`` and the low-pass
    ``Ff_k = (1 - a) Ff_{k-1} + a F_{k-delay}``, each eigenvalue ``lambda`` of ``K`` (``F_k =
    lambda Ff_k``) gives the characteristic polynomial

        z^d - (1 - a) z^(d-1) - a lambda = 0,    d = delay,

    stable when all its roots lie inside the unit circle. For ``d = 1`` this is the closed form
    ``a < 2 Re(1 - lambda)/|1 - lambda|^2`` (``2/(1 + g)`` for ``lambda = -g``); for ``d > 1``
    the edge is found numerically (a scan, then bisection to 1e-6). A longer delay narrows the
    window: for two youBots (``g`` = 25.6) the edge is 0.0751 at one sample, 0.0390 at two,
    0.0244 at three.

    Args:
        K: the loop matrix (:func:`loop_matrix`).
        delay: the reading's age in samples, >= 1 (1: the previous sample).

    Returns:
        The edge in (0, 1]; 1 means the loop is stable unfiltered.

    Raises:
        ConfigurationError: a bad ``delay``, or an eigenvalue no low-pass stabilises.
    """
    if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or delay < 1:
        raise ConfigurationError(f"delay must be an integer >= 1 (samples), got {delay!r}")
    eig = np.linalg.eigvals(np.asarray(K, dtype=float))
    d = 1.0 - eig
    if np.any(d.real <= 0.0):
        raise ConfigurationError("the force loop has an eigenvalue with Re >= 1: no filter helps")
    one_sample = float(min(1.0, np.min(2.0 * d.real / np.abs(d) ** 2)))
    if delay == 1:
        return one_sample

    def stable(a: float) -> bool:
        for lam in eig:
            coeffs = np.zeros(delay + 1, dtype=complex)
            coeffs[0], coeffs[1], coeffs[-1] = 1.0, -(1.0 - a), -a * lam
            if np.max(np.abs(np.roots(coeffs))) >= 1.0:
                return False
        return True

    grid = one_sample * np.geomspace(1e-4, 1.0, 200)  # a delay only narrows the window
    stable_below = 0.0
    for a in grid:
        if not stable(a):
            break
        stable_below = a
    else:
        return one_sample
    lo, hi = stable_below, a
    while hi - lo > 1e-6 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def loop_gain(K: np.ndarray) -> float:
    """The loop gain ``g`` with ``stable_filter_bound(K) = 2/(1 + g)``: about the magnitude of
    the most negative eigenvalue of ``K`` (0 when the loop is stable unfiltered)."""
    return max(0.0, 2.0 / stable_filter_bound(K) - 1.0)


class WrenchFilter:
    """A filter of the wrist reading run by a controller at each step.

    A controller calls :meth:`propose` with each accepted reading and :meth:`commit` once its
    step has succeeded, so that a step it refuses leaves the filter as it was. The first
    reading a filter sees (or :meth:`reset`) sets its state.
    """

    def __init__(self) -> None:
        self._state: np.ndarray | None = None
        self._proposed: np.ndarray | None = None  # output of the last propose
        self._spare: np.ndarray | None = None  # a buffer for the next output

    @property
    def state(self) -> np.ndarray | None:
        """The filtered wrench of the last committed step (6,), or ``None`` before the first."""
        return self._state

    def reset(self, wrench: np.ndarray) -> None:
        """Start the filter at ``wrench`` (6,)."""
        self._state = np.array(wrench, dtype=float)
        self._proposed = self._spare = None

    def propose(self, wrench: np.ndarray, feedthrough: np.ndarray) -> np.ndarray:
        """The filtered wrench for this (finite) reading, without changing the state.

        Args:
            wrench: the reading (6,) [N, N m].
            feedthrough: the controller's ``dU/dF`` (6, 6) at the current state (some filters
                use it).
        """
        raise NotImplementedError

    def commit(self) -> None:
        """Make the last proposed output the filter's state."""
        if self._proposed is not None:
            self._spare, self._state, self._proposed = self._state, self._proposed, None


class WrenchLowPass(WrenchFilter):
    """First-order low-pass of a wrench reading: ``F_f += alpha (F_read - F_f)``.

    Args:
        alpha: coefficient in (0, 1]; 1 passes the reading through.
        gain: the robot's force-loop gain ``g``; if given, ``alpha`` must lie inside the
            one-sample window ``alpha < 2/(1 + g)``.
        bound: the stable edge of ``alpha`` (:func:`stable_filter_bound`, any delay); if given,
            ``alpha`` must lie below it (it replaces the window ``gain`` gives).

    Raises:
        ConfigurationError: ``alpha`` outside (0, 1] or outside the stable window.
    """

    def __init__(self, alpha: float, gain: float | None = None, bound: float | None = None):
        super().__init__()
        alpha = float(alpha)
        if not (math.isfinite(alpha) and 0.0 < alpha <= 1.0):
            raise ConfigurationError(f"alpha must be in (0, 1], got {alpha!r}")
        self.gain = None if gain is None else float(gain)
        if bound is None and self.gain is not None:
            bound = min(1.0, 2.0 / (1.0 + self.gain))
        self.bound = None if bound is None else float(bound)
        if self.bound is not None:
            if alpha >= self.bound and self.bound < 1.0:
                what = (
                    f"alpha < 2/(1 + g) = {self.bound:.4g} for the force-loop gain g ="
                    f" {self.gain:.3g}"
                    if gain is not None
                    else f"alpha < {self.bound:.4g}"
                )
                raise ConfigurationError(f"alpha = {alpha:.4g} is outside the stable window {what}")
            if alpha < 0.1 * self.bound:
                warnings.warn(
                    f"alpha = {alpha:.3g} is far inside the stable window ({self.bound:.3g}):"
                    " the filtered wrench lags, which can destabilise the impedance loop",
                    stacklevel=2,
                )
        self.alpha = alpha

    @classmethod
    def design_for_loop(cls, K: np.ndarray, margin: float = 0.8, delay: int = 1) -> WrenchLowPass:
        """The filter at ``margin`` of the stable edge of the loop ``K`` read ``delay`` samples
        late (:func:`stable_filter_bound`)."""
        if not 0.0 < margin < 1.0:
            raise ConfigurationError(f"margin must be in (0, 1), got {margin!r}")
        bound = stable_filter_bound(K, delay)
        return cls(margin * bound, loop_gain(K), bound=bound)

    def propose(self, wrench: np.ndarray, feedthrough: np.ndarray | None = None) -> np.ndarray:
        """``F_f + alpha (F_read - F_f)`` (the reading itself before the first step)."""
        out = self._proposal_buffer()
        if self._state is None:
            out[:] = wrench
        else:
            np.subtract(wrench, self._state, out=out)
            out *= self.alpha
            out += self._state
        self._proposed = out
        return out

    def _proposal_buffer(self) -> np.ndarray:
        """Where the next proposal goes: the last proposal's array, or the state before the
        last commit (the filter keeps two), never the current state. A controller's compiled
        step writes the proposal there itself and hands it back by :meth:`_set_proposal`."""
        out = self._proposed if self._proposed is not None else self._spare
        return np.empty(6) if out is None else out

    def _set_proposal(self, out: np.ndarray) -> None:
        self._proposed = out

    def __call__(self, wrench: np.ndarray, feedthrough: np.ndarray | None = None) -> np.ndarray:
        """Filter one (finite) reading and commit it: ``propose`` then ``commit``."""
        out = self.propose(wrench, feedthrough)
        self.commit()
        return out

    def __repr__(self) -> str:
        return f"WrenchLowPass(alpha={self.alpha:.4g}, gain={self.gain}, bound={self.bound})"
