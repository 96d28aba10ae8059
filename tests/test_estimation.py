"""Estimators: the law (22)-(23) against finite differences, bounds, barrier, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from coopctrl import (
    ConfigurationError,
    EstimatorBoundsError,
    ExplicitReference,
    ExponentialPerformance,
    KosugeBaseline,
    PrescribedPerformanceEstimator,
    Sinusoid,
)


def _rk4(f, t, y, h, steps):
    for _ in range(steps):
        k1 = f(t, y)
        k2 = f(t + h / 2, y + h / 2 * k1)
        k3 = f(t + h / 2, y + h / 2 * k2)
        k4 = f(t + h, y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
    return y


@given(
    rho0=st.floats(0.2, 1.0),
    frac=st.floats(0.01, 0.5),
    s=st.floats(0.1, 3.0),
    t=st.floats(1e-3, 5.0),
)
def test_performance_rate_is_the_derivative_of_the_value(rho0, frac, s, t):
    perf = ExponentialPerformance(rho0, frac * rho0, s)
    h = 1e-5
    fd = (perf.value(t + h) - perf.value(t - h)) / (2 * h)
    assert perf.rate(t) == pytest.approx(fd, rel=1e-6, abs=1e-9)
    assert perf.value(0.0) == pytest.approx(rho0)
    assert perf.final == pytest.approx(frac * rho0)


@given(
    k=st.floats(0.2, 2.0),
    c_f=st.floats(0.1, 0.9),
    xi0=st.floats(-0.9, 0.9),
    t0=st.floats(0.0, 4.0),
    amp=st.floats(0.0, 1.0),
    omega=st.floats(0.1, 3.0),
)
def test_acceleration_23_is_the_time_derivative_of_velocity_22(k, c_f, xi0, t0, amp, omega):
    """(23) at t equals the central difference of (22) along the estimator's own motion."""
    perf = ExponentialPerformance(0.5, 0.02, 1.0)
    est = PrescribedPerformanceEstimator(perf, k, c=c_f)
    one_minus_w = 1.0 - (1.0 + c_f) / 3.0

    def xd_o(t):
        return amp * omega * math.cos(omega * t)

    # The raw error x_o - x_df evolves as d/dt = xd_o - xd_df(22).
    def f(t, y):
        return np.array([xd_o(t) - est.rates(t, float(y[0]), xd_o(t))[0]])

    err0 = xi0 * perf.value(t0) * one_minus_w
    h = 1e-6  # stiff near rho_inf (gain ~ 2k/((1-w) rho)): keep h^2 gain^2 small
    err_plus = float(_rk4(f, t0, np.array([err0]), h / 10, 10)[0])
    err_minus = float(_rk4(f, t0, np.array([err0]), -h / 10, 10)[0])
    v_plus = est.rates(t0 + h, err_plus, xd_o(t0 + h))[0]
    v_minus = est.rates(t0 - h, err_minus, xd_o(t0 - h))[0]
    fd = (v_plus - v_minus) / (2 * h)
    _, xdd, _ = est.rates(t0, err0, xd_o(t0))
    assert xdd == pytest.approx(fd, rel=1e-5, abs=1e-6)


def test_law_on_arrays_equals_the_law_per_axis():
    perf_vec = ExponentialPerformance([0.5, 0.4, 0.3], [0.01, 0.02, 0.03], 1.5)
    est_vec = PrescribedPerformanceEstimator(perf_vec, [0.5, 1.0, 2.0], c=0.4, n_robots=3)
    err = np.array([0.05, -0.1, 0.02])
    xd = np.array([0.3, -0.2, 0.1])
    v, a, _ = est_vec.rates(0.7, err, xd)
    for j, (r0, ri, k) in enumerate([(0.5, 0.01, 0.5), (0.4, 0.02, 1.0), (0.3, 0.03, 2.0)]):
        est = PrescribedPerformanceEstimator(ExponentialPerformance(r0, ri, 1.5), k, 0.4, 3)
        vj, aj, _ = est.rates(0.7, float(err[j]), float(xd[j]))
        assert v[j] == pytest.approx(vj, rel=1e-12)
        assert a[j] == pytest.approx(aj, rel=1e-12)


def test_normalisation_is_the_papers_for_two_robots():
    """e = 3 (x_o - x_df)/(c_l + 1) for N = 2 (Sec. IV-B)."""
    c_l = 0.3
    est = PrescribedPerformanceEstimator(ExponentialPerformance(0.5, 0.01, 1.0), 0.5, c=1 - c_l)
    err, t = 0.02, 1.3
    xi = est.normalized_error(t, err)
    assert xi == pytest.approx(3 * err / (c_l + 1) / est.performance.value(t), rel=1e-12)


def test_start_outside_the_bounds_is_refused():
    est = PrescribedPerformanceEstimator(ExponentialPerformance(0.5, 0.01, 1.0), 0.5, c=0.5)
    est.check_initial(0.0, 0.2)  # |e| = 0.4 < 0.5
    with pytest.raises(EstimatorBoundsError, match=r"\|e\(0\)\| < rho\(0\)"):
        est.check_initial(0.0, 0.3)  # |e| = 0.6


@pytest.mark.parametrize("xi", [0.9995, 1.0, 3.0, -1.0, -50.0])
def test_barrier_never_gives_nan_or_inf(xi):
    perf = ExponentialPerformance(0.5, 0.01, 1.0)
    est = PrescribedPerformanceEstimator(perf, 0.5, c=0.5)
    err = xi * perf.value(2.0) * (1 - est.weight)
    v, a, _ = est.rates(2.0, err, 0.3)
    assert math.isfinite(v) and math.isfinite(a)
    assert abs(v) == pytest.approx(0.5 * math.log(1.999 / 0.001), rel=1e-9)
    assert a == 0.0  # the saturated law's derivative


def test_kosuge_filter_tracks_a_ramp_and_uses_zero_acceleration():
    base = KosugeBaseline(2.0, 1.0)
    v, a, vd = base.rates(0.0, 0.1, 0.5, 0.3)
    assert v == 0.3 and a == 0.0
    assert vd == pytest.approx(2.0 * (0.5 - 0.3) + 1.0 * 0.1)
    ff = KosugeBaseline(2.0, 1.0, acceleration_feedforward=True)
    assert ff.rates(0.0, 0.1, 0.5, 0.3)[1] == pytest.approx(vd)


def test_explicit_reference_returns_the_told_trajectory():
    traj = Sinusoid(0.1, 0.5, 2.0)
    ref = ExplicitReference(traj)
    x, v, a = traj.evaluate(1.1)
    assert ref.initial_estimate(1.1, 123.0) == x
    # rates are given the time since the start: 0.4 s after a start at 1.1 s is t = 1.5 s
    _, v, a = traj.evaluate(1.5)
    assert ref.rates(0.4, 9.0, 9.0, None)[:2] == (v, a)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rho0": 0.5, "rho_inf": 0.5, "s": 1.0}, "rho_inf must be smaller"),
        ({"rho0": 0.5, "rho_inf": 0.0, "s": 1.0}, "rho_inf"),
        ({"rho0": 0.5, "rho_inf": 0.01, "s": -1.0}, "s must be"),
        ({"rho0": float("nan"), "rho_inf": 0.01, "s": 1.0}, "rho0"),
    ],
)
def test_bad_performance_parameters(kwargs, match):
    with pytest.raises(ConfigurationError, match=match):
        ExponentialPerformance(**kwargs)


def test_bad_estimator_parameters():
    perf = ExponentialPerformance(0.5, 0.01, 1.0)
    with pytest.raises(ConfigurationError, match="k must"):
        PrescribedPerformanceEstimator(perf, 0.0, c=0.5)
    with pytest.raises(ConfigurationError, match="c must be in"):
        PrescribedPerformanceEstimator(perf, 0.5, c=1.0)
    with pytest.raises(ConfigurationError, match="n_robots"):
        PrescribedPerformanceEstimator(perf, 0.5, c=0.5, n_robots=1)
    with pytest.raises(ConfigurationError, match="performance must be"):
        PrescribedPerformanceEstimator(0.5, 0.5, c=0.5)
    with pytest.raises(ConfigurationError, match="a must"):
        KosugeBaseline(0.0, 1.0)


@given(
    st.floats(0.5, 200.0),  # D [1/s]
    st.floats(1e-4, 5e-3),  # dt [s]
    st.floats(0.0, 0.9),  # the follower's weight
)
@example(D=74.0, dt=0.00390625, w=0.8125)  # a follower's estimate holds 1.01 x the edge at k > 0
def test_the_impedances_edge_is_the_estimator_loops_at_a_vanishing_gain(D, dt, w):
    """The closed form (4 - 2 D dt)/dt^2 against the eigenvalues of the estimator loop
    (estimator_loop_radius) at a vanishing gain, where the estimate is held as the leader's
    reference is: just below it the loop decays, just above it grows (the design used to advise
    "use k <= 0" there). (A heavily weighted follower's estimate at some k can hold the 1-D loop
    a fraction of a percent above it: hypothesis found 1.01 x the edge at radius 0.99996 for
    w = 0.81.)"""
    from coopctrl import largest_stable_stiffness
    from coopctrl.estimation import estimator_loop_radius

    K_edge = largest_stable_stiffness(D, dt)
    if D * dt >= 2.0 or K_edge * dt**2 < 1e-3:
        return
    rho_inf = 0.01
    k_small = 1e-6 * rho_inf * (1.0 - w) / dt
    assert estimator_loop_radius(k_small, rho_inf, w, D, 0.99 * K_edge, dt) < 1.0
    assert estimator_loop_radius(k_small, rho_inf, w, D, 1.01 * K_edge, dt) > 1.0


def test_an_impedance_unstable_at_the_period_is_named_not_the_gain():
    est = PrescribedPerformanceEstimator(ExponentialPerformance(0.5, 0.01, 1.0), 1.0, 0.5)
    with pytest.raises(ConfigurationError, match=r"impedance D = 20, K = 1e\+08 on axis 0 is"):
        est.check_period(1e-3, [20.0], [1e8])
    with pytest.raises(ConfigurationError, match=r"D dt = 2.4 >= 2: use D < 2000"):
        est.check_period(1e-3, [2400.0], [100.0])
    est.check_period(1e-3, [20.0], [100.0])
    from coopctrl import largest_stable_stiffness

    with pytest.raises(ConfigurationError, match="dt"):
        largest_stable_stiffness(20.0, 0.0)
    with pytest.raises(ConfigurationError, match="D"):
        largest_stable_stiffness(float("nan"), 1e-3)
