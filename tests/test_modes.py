"""The mode fit of coopctrl.sim.modes against signals whose modes are known in closed form."""

from __future__ import annotations

import numpy as np
import pytest

from coopctrl import ConfigurationError
from coopctrl.sim.modes import dominant_modes, fit_modes


def _signal(modes, t, rng, noise=0.0):
    """Six channels, each a random mix of damped sinusoids ``exp(r t) cos(2 pi f t + phase)``
    and an offset (the hold's)."""
    y = np.zeros((t.size, 6)) + rng.normal(size=6)
    for rate, freq in modes:
        mix = rng.normal(size=6)
        y += np.outer(np.exp(rate * t) * np.cos(2 * np.pi * freq * t + rng.uniform(0, 6)), mix)
    return y + noise * rng.normal(size=y.shape)


@pytest.mark.parametrize(
    "modes",
    [[(-0.58, 1.37), (-4.2, 0.66)], [(-0.093, 0.906), (-0.87, 0.0), (-3.0, 1.35)],
     [(0.12, 0.96), (-2.8, 1.35)]],
)  # fmt: skip
def test_the_fit_recovers_known_rates_and_frequencies(modes):
    """Damped (and one growing) modes of the kinds the youBots show, sampled at 200 Hz for 20 s
    with 1e-6 noise: the dominant fitted modes are the true ones within 0.005/s and 0.005 Hz,
    slowest first, and the offset is not a mode."""
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 20.0, 0.005)
    fitted = dominant_modes(fit_modes(t, _signal(modes, t, rng, 1e-6)), share=1e-3)
    assert len(fitted) == len(modes)
    for (rate, freq), mode in zip(sorted(modes, key=lambda m: -m[0]), fitted):
        assert mode.rate == pytest.approx(rate, abs=0.005)
        assert mode.frequency == pytest.approx(freq, abs=0.005)


def test_a_growing_modes_quadratic_harmonics_are_not_modes():
    """A growing 0.96 Hz mode and its square (what the loop's nonlinear terms make of it: rate
    2r at 0 and at 2f Hz): only the mode is kept."""
    rng = np.random.default_rng(8)
    t = np.arange(0.0, 15.0, 0.005)
    r, f = 0.12, 0.96
    base = np.exp(r * t) * np.cos(2 * np.pi * f * t)
    y = np.outer(base, rng.normal(size=6)) + 0.3 * np.outer(base**2, rng.normal(size=6))
    fitted = dominant_modes(fit_modes(t, y))
    assert fitted[0].rate == pytest.approx(r, abs=0.005)
    assert fitted[0].frequency == pytest.approx(f, abs=0.005)
    assert all(abs(m.rate - 2 * r) > 0.01 for m in fitted)


def test_a_mode_no_window_can_tell_from_the_offset_is_the_offset():
    """Two fixed xArm 7 fitted from 2 s after their path (4e-10 m left): the 5 s hold's offset
    came out a mode at -4.4e-6/s and failed the verification against a certified -4.74/s. An offset
    that drifts at -4e-6/s beside a -4.76/s mode and a -0.05/s one: given the window, the
    drift (|rate| T = 2e-5) is the offset and the slow mode (0.25) is kept; without it, the
    drift is the slowest mode."""
    t = np.arange(0.0, 5.0, 0.001)
    rng = np.random.default_rng(11)
    y = np.outer(3.0 * np.exp(-4e-6 * t), rng.normal(size=6))
    y += np.outer(np.exp(-4.76 * t) * np.cos(2 * np.pi * 3.32 * t), rng.normal(size=6))
    y += np.outer(0.5 * np.exp(-0.05 * t) * np.cos(2 * np.pi * 0.7 * t), rng.normal(size=6))
    fitted = fit_modes(t, y)
    assert dominant_modes(fitted)[0].rate == pytest.approx(-4e-6, rel=0.05)
    kept = dominant_modes(fitted, window=5.0)
    assert [round(m.rate, 3) for m in kept] == [-0.05, -4.76]
    with pytest.raises(ConfigurationError, match="window must be"):
        dominant_modes(fitted, window=0.0)


def test_bad_signals_are_refused():
    t = np.arange(0.0, 1.0, 0.01)
    with pytest.raises(ConfigurationError, match="does not move"):
        fit_modes(t, np.ones((t.size, 6)))
    with pytest.raises(ConfigurationError, match="evenly spaced"):
        fit_modes(t**2, np.random.default_rng(0).normal(size=(t.size, 6)))
    with pytest.raises(ConfigurationError, match="signal must be"):
        fit_modes(t, np.zeros(t.size))


def test_the_window_ends_where_the_motion_has_decayed_and_a_growing_one_is_kept_whole():
    """until_decayed: a -4.6/s mode of 1e-8 decays to 1e-4 of its largest excursion after
    ln(1e4)/4.6 = 2.0 s, so the window is the least 5 s; a mode of -0.09/s (the youBots' slow
    one) and a growing one keep the whole 60 s."""
    from coopctrl.sim.modes import until_decayed

    rng = np.random.default_rng(9)
    t = np.arange(0.0, 60.0, 0.001)
    fast = _signal([(-4.6, 3.3)], t, rng) * 1e-8
    window, y = until_decayed(t, fast)
    assert window[-1] == pytest.approx(5.0, abs=0.002) and y.shape == (window.size, 6)
    assert until_decayed(t, fast, least=1.0)[0][-1] == pytest.approx(
        np.log(1e4) / 4.6, abs=0.4
    )  # the last excursion above the floor: a cosine's peak near 2.0 s
    for rate in (-0.09, 0.05):
        assert until_decayed(t, _signal([(rate, 0.9)], t, rng))[0][-1] > 59.0
    with pytest.raises(ConfigurationError, match="floor must be in"):
        until_decayed(t, fast, floor=0.0)
    with pytest.raises(ConfigurationError, match="signal must be"):
        until_decayed(t, fast[:-1])
