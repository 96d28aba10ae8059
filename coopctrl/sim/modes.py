"""The modes of a run, fitted from its log: how fast the loop as run decays or grows.

A linearised loop (:class:`~coopctrl.loop.SampledLoop`) predicts each mode's rate ``Re(s)``
[1/s] and frequency ``|Im(s)|/(2 pi)`` [Hz], ``s = ln(lambda)/dt`` for an eigenvalue ``lambda``
of its transition matrix. :func:`fit_modes` measures the same from a run's object motion (its
position and rotation vector) during a still hold, by dynamic mode decomposition of a delay
embedding: a least-squares linear map from ``lags`` past samples to the next, whose eigenvalues
are the modes the motion shows. It is the closed chain's answer (the code as it runs: plant,
sensors, delays, filters, controllers), which a model can be checked against.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ..errors import ConfigurationError
from ..loop import Mode

__all__ = [
    "fit_modes",
    "object_motion",
    "dominant_modes",
    "until_decayed",
    "DECAY_FLOOR",
    "OFFSET_CHANGE",
]

#: The fraction of its largest excursion at which a hold's motion counts as decayed
#: (:func:`until_decayed`): 1e-4 of a 1e-8 m motion is 1e-12 m, near the engines' rounding.
DECAY_FLOOR = 1e-4
#: A non-oscillating fitted mode that changes by less than this fraction of itself over the
#: fitted window, ``|rate| T``, is the hold's offset (:func:`dominant_modes`): no window can tell
#: it from a constant. Measured: two fixed xArm 7 fitted from 2 s after their path (4e-10 m of
#: motion left): their 5 s hold's offset came out a mode at -4.4e-6/s on Pinocchio, -1.7e-6/s
#: on MuJoCo (``|rate| T`` = 2e-5), which failed the verification against a certified -4.74/s.
OFFSET_CHANGE = 1e-3


def object_motion(log, start: float, end: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The object's position and rotation vector (T, 6) [m, rad] in a log's window, relative to
    its pose at the window's start (world axes), with the times (T,) [s]."""
    end = log.t[-1] if end is None else end
    rows = (log.t >= start) & (log.t <= end)
    if np.count_nonzero(rows) < 2:
        raise ConfigurationError(f"object_motion: no rows of the log in [{start:g}, {end:g}] s")
    R0 = log.R_o[rows][0]
    rot = np.array([pin.log3(R @ R0.T) for R in log.R_o[rows]])
    return log.t[rows], np.hstack([log.p_o[rows] - log.p_o[rows][0], rot])


def until_decayed(
    t: np.ndarray, signal: np.ndarray, floor: float = DECAY_FLOOR, least: float = 5.0
) -> tuple[np.ndarray, np.ndarray]:
    """The window of ``(t, signal)`` (T,), (T, m) up to the last sample whose excursion from
    the window's last sample (the largest over channels) exceeds ``floor`` of the largest, and
    at least ``least`` [s]: a mode that has decayed to the engines' rounding leaves samples
    that carry no dynamics (a -4.57/s mode of two xArm 7, fitted over 60 s of MuJoCo hold,
    came out -4.04/s; over its first 3 to 27 s, -4.573/s as on the Pinocchio plant). The
    least window keeps the hold's offset a constant (over 2 s a -5/s hold's offset was fitted
    as a mode at -1e-5/s). A motion that grows or decays slowly keeps its whole window."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(signal, dtype=float)
    if t.ndim != 1 or t.size == 0 or y.ndim != 2 or y.shape[0] != t.size:
        raise ConfigurationError(
            f"signal must be (T, m) with T = {t.size} >= 1 rows of t, got {y.shape}"
        )
    if not (0.0 < floor < 1.0 and least >= 0.0):
        raise ConfigurationError(
            f"floor must be in (0, 1) and least >= 0 [s], got floor={floor!r}, least={least!r}"
        )
    excursion = np.abs(y - y[-1]).max(axis=1)
    above = np.flatnonzero(excursion > floor * excursion.max())
    end = max(int(above[-1]) if above.size else 0, int(np.searchsorted(t, t[0] + least)))
    return t[: end + 1], y[: end + 1]


def fit_modes(
    t: np.ndarray, signal: np.ndarray, step: float = 0.01, lags: int = 10, rank: int = 16
) -> list[Mode]:
    """The modes of ``signal`` (T, m) sampled at the evenly spaced times ``t`` (T,) [s], the
    largest at the window's start first.

    Each channel is centred and scaled to unit spread, resampled every ``step`` [s] (a mode
    faster than ``1/(2 step)`` Hz folds back; a still hold's slow modes are far below), and
    embedded with ``lags`` past samples; a constant row takes the offset of the hold. The map
    from each embedded sample to the next is fitted by least squares on ``rank`` singular
    directions (exact dynamic mode decomposition).

    Raises:
        ConfigurationError: too few samples for the embedding, or a signal that does not move.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(signal, dtype=float)
    if y.ndim != 2 or y.shape[0] != t.size:
        raise ConfigurationError(f"signal must be (T, m) with T = {t.size} rows, got {y.shape}")
    h = float(t[1] - t[0])
    if not (h > 0.0 and np.allclose(np.diff(t), h, rtol=1e-6, atol=0.0)):
        raise ConfigurationError("fit_modes: t must be evenly spaced and increasing")
    every = max(1, round(step / h))
    y, h = y[::every], h * every
    if y.shape[0] < 4 * lags:
        raise ConfigurationError(
            f"fit_modes: {y.shape[0]} samples after resampling at {h:g} s; at least {4 * lags}"
        )
    y = y - y.mean(axis=0)
    spread = y.std(axis=0)
    if not np.any(spread > 0.0):
        raise ConfigurationError("fit_modes: the signal does not move")
    moving = spread > 1e-12 * spread.max()
    y = y[:, moving] / spread[moving]
    rows = y.shape[0]
    H = np.hstack([y[lags - 1 - j : rows - j] for j in range(lags)])  # y_k, y_k-1, ...
    X = np.vstack([H[:-1].T, np.ones(rows - lags)])
    X_next = np.vstack([H[1:].T, np.ones(rows - lags)])
    U, S, Vt = np.linalg.svd(X, full_matrices=False)
    r = int(min(rank, np.count_nonzero(S[0] * 1e-10 < S)))
    U, S, Vt = U[:, :r], S[:r], Vt[:r]
    A = U.T @ X_next @ Vt.T / S
    eigenvalues, W = np.linalg.eig(A)
    modes_shape = U @ W
    b = np.linalg.lstsq(modes_shape, X[:, 0], rcond=None)[0]
    amplitude = np.abs(b) * np.linalg.norm(modes_shape, axis=0)
    s = np.log(eigenvalues.astype(complex)) / h
    found = [Mode(float(si.real), abs(float(si.imag)) / (2.0 * math.pi), float(a))
             for si, a in zip(s, amplitude)]  # fmt: skip
    return sorted(found, key=lambda m: -m.amplitude)


def dominant_modes(
    modes: list[Mode], share: float = 0.05, window: float | None = None
) -> list[Mode]:
    """The modes with at least ``share`` of the largest mode's amplitude, slowest first, one of
    each conjugate pair, without the offset (the constant of the hold: frequency 0 and a rate below
    1e-6/s, or, given the fitted ``window`` [s], one that changes by less than
    :data:`OFFSET_CHANGE` of itself over it) and without the quadratic harmonics of an
    oscillating mode (rate ``2 r`` at 0 or ``2 f`` Hz for a mode of rate ``r`` and frequency
    ``f > 0``: the loop's nonlinear terms on a growing mode, not a mode)."""
    if window is not None and not (math.isfinite(window) and window > 0.0):
        raise ConfigurationError(f"window must be a finite length > 0 [s], got {window!r}")
    still = 1e-6 if window is None else max(1e-6, OFFSET_CHANGE / window)
    modes = [m for m in modes if not (abs(m.rate) < still and m.frequency < 1e-6)]
    top = max((m.amplitude for m in modes), default=0.0)
    kept, seen = [], set()
    for m in modes:
        key = (round(m.rate, 9), round(m.frequency, 9))
        if m.amplitude < share * top or key in seen:
            continue
        seen.add(key)
        kept.append(m)

    def harmonic(m: Mode, of: Mode) -> bool:
        close = abs(m.rate - 2.0 * of.rate) <= 0.05 * abs(of.rate) + 1e-3
        twice = 0.05 * of.frequency + 1e-3
        return (
            of.frequency > 0
            and close
            and (m.frequency < twice or abs(m.frequency - 2.0 * of.frequency) < twice)
        )

    modes_only = [m for m in kept if not any(harmonic(m, o) for o in kept if o is not m)]
    return sorted(modes_only, key=lambda m: -m.rate)
