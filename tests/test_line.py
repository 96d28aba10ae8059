"""The 1-D plant of Fig. 5 in closed loop: the paper's theorems and the integration accuracy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from coopctrl import (
    ConfigurationError,
    ConstantVelocity,
    CoopCtrlError,
    EstimatorBoundsError,
    ExponentialPerformance,
    ImpedanceLaw,
    KosugeBaseline,
    PrescribedPerformanceEstimator,
    Sinusoid,
)
from coopctrl.sim import LineFollower, LineLeader, LinePlant


def _team(traj, est, c_l=0.5, m=(2.0, 10.0, 10.0), believed=None, D=2.0, K=1.0):
    believed = believed or m
    leader = LineLeader(ImpedanceLaw(D, K, c_l), believed[1], believed[0], traj)
    follower = LineFollower(ImpedanceLaw(D, K, 1 - c_l), believed[2], believed[0], est)
    return [leader, follower]


def _solve_19(D, K, y0, yd0, t):
    """Exact solution of (19), y'' + D y' + K y = 0, sampled on the uniform grid ``t``.

    The state transition over one sample is ``expm(A dt)``, from its Taylor series (``A dt`` is
    tiny, so 20 terms are exact to rounding).
    """
    A = np.array([[0.0, 1.0], [-K, -D]]) * (t[1] - t[0])
    phi, term = np.eye(2), np.eye(2)
    for n in range(1, 21):
        term = term @ A / n
        phi = phi + term
    out = np.empty_like(t)
    y = np.array([y0, yd0])
    for i in range(t.size):
        out[i] = y[0]
        y = phi @ y
    return out


@settings(max_examples=8)
@given(
    amp=st.floats(0.0, 0.8),
    omega=st.floats(0.2, 2.0),
    phase=st.floats(0.0, 6.28),
    amp2=st.floats(0.0, 0.2),
    omega2=st.floats(0.5, 3.0),
    k=st.floats(0.4, 2.0),
    c_l=st.floats(0.2, 0.8),
    rho_inf=st.floats(0.01, 0.05),
    s=st.floats(0.5, 2.0),
    D=st.floats(1.5, 4.0),
    K=st.floats(0.5, 3.0),
    m_o=st.floats(0.5, 5.0),
    m_r=st.floats(2.0, 30.0),
)
def test_theorem_2_and_corollaries_on_random_smooth_trajectories(
    amp, omega, phase, amp2, omega2, k, c_l, rho_inf, s, D, K, m_o, m_r
):
    """Exact model: |e_j| < rho_j at every sample (Thm. 2); (31) and Cor. 2; (19) holds."""
    speed = amp * omega + amp2 * omega2
    assume(speed < 2.5 * k)  # keep |xi| clear of 1 so the sampled law stays accurate
    traj = Sinusoid(0.0, amp, omega, phase) + Sinusoid(0.0, amp2, omega2)
    perf = ExponentialPerformance(0.6, rho_inf, s)
    est = PrescribedPerformanceEstimator(perf, k, c=1 - c_l)
    x0 = traj.evaluate(0.0)[0]
    r = LinePlant(m_o, [m_r, 1.3 * m_r]).simulate(
        _team(traj, est, c_l, (m_o, m_r, 1.3 * m_r), D=D, K=K), 12.0, 1e-3, x0
    )
    w_l, w_f = (1 + c_l) / 3, (2 - c_l) / 3
    x_dl, x_df = r.x_ref[:, 0], r.x_ref[:, 1]
    rho = perf.value(r.t)
    e = (r.x_o - x_df) / (1 - w_f)
    assert np.max(np.abs(e) / rho) < 1.0  # Theorem 2

    dxbar = r.x_o - (w_l * x_dl + w_f * x_df)
    assert np.all(np.abs(x_dl - x_df) < rho + np.abs(dxbar) / (1 - w_f) + 1e-9)  # (31)
    assert np.all(np.abs(r.x_o - x_dl) <= w_f * np.abs(x_dl - x_df) + np.abs(dxbar) + 1e-9)

    # (19): the closed-loop object error is the free response of y'' + D y' + K y = 0.
    xd_dl0 = traj.evaluate(0.0)[1]
    ref = _solve_19(D, K, 0.0, -w_l * xd_dl0, r.t)
    assert np.max(np.abs(dxbar - ref)) < 1e-6 + 1e-4 * np.max(np.abs(ref))
    # so the ultimate bounds: estimation rho_inf, tracking (c_f + 1)/3 rho_inf
    tail = r.t > 10.0
    slack = np.max(np.abs(dxbar[tail])) / (1 - w_f)
    assert np.max(np.abs(x_dl - x_df)[tail]) < rho[tail].max() + slack
    assert np.max(np.abs(r.x_o - x_dl)[tail]) < w_f * (rho[tail].max() + slack) + slack


@pytest.mark.parametrize("n_followers", [1, 2, 3])
def test_object_converges_to_the_weighted_mean_of_the_references(n_followers):
    """x_o -> sum_i w_i x_di, w_i = (1 + c_i)/(N + 1), for any masses (docs/design.md Sec. 3)."""
    n = n_followers + 1
    rng = np.random.default_rng(n)
    c = rng.uniform(0.5, 1.5, n)
    c /= c.sum()
    masses = rng.uniform(3.0, 20.0, n)
    traj = Sinusoid(0.2, 0.4, 0.8)
    perf = ExponentialPerformance(0.6, 0.02, 1.0)
    ctrls = [LineLeader(ImpedanceLaw(2.0, 1.0, c[0]), masses[0], 1.5, traj)]
    for i in range(1, n):
        est = PrescribedPerformanceEstimator(perf, 0.8, c=c[i], n_robots=n)
        ctrls.append(LineFollower(ImpedanceLaw(2.0, 1.0, c[i]), masses[i], 1.5, est))
    r = LinePlant(1.5, masses).simulate(ctrls, 15.0, 1e-3, traj.evaluate(0.0)[0])
    w = (1 + c) / (n + 1)
    dxbar = r.x_o - r.x_ref @ w
    assert np.max(np.abs(dxbar[r.t > 12])) < 1e-4
    for i in range(1, n):
        xi = (r.x_o - r.x_ref[:, i]) / (1 - w[i]) / perf.value(r.t)
        assert np.max(np.abs(xi)) < 1.0


def test_rk4_at_dt_agrees_with_a_tenth_of_the_step_to_a_millimetre():
    """The sampled trajectories are accurate, the estimator stiff as it is (docs/design.md 4)."""
    traj = Sinusoid(0.0, 0.5, 1.0)
    perf = ExponentialPerformance(0.5, 0.01, 1.0)
    runs = {}
    for dt in (1e-3, 1e-4):
        est = PrescribedPerformanceEstimator(perf, 0.5, c=0.5)
        believed = (2.1, 9.5, 10.5)
        runs[dt] = LinePlant(2.0, [10.0, 10.0], force_scales=[1.05, 0.95]).simulate(
            _team(traj, est, believed=believed), 20.0, dt, 0.0
        )
    coarse, fine = runs[1e-3], runs[1e-4]
    for name in ("x_o", "xd_o"):
        diff = getattr(coarse, name) - getattr(fine, name)[::10]
        assert np.max(np.abs(diff)) < 1e-3, name
    assert np.max(np.abs(coarse.x_ref - fine.x_ref[::10])) < 1e-3
    # far better than a millimetre in fact; the naive Euler of docs/design.md is off by 0.13 m
    assert np.max(np.abs(coarse.x_o - fine.x_o[::10])) < 1e-6


def test_baseline_converges_on_a_ramp_and_not_on_a_sinusoid():
    errors = {}
    for name, traj in (("ramp", ConstantVelocity(0.0, 0.3)), ("sine", Sinusoid(0.0, 0.5, 1.0))):
        r = LinePlant(2.0, [10.0, 10.0]).simulate(
            _team(traj, KosugeBaseline(2.0, 1.0)), 30.0, 1e-3, 0.0
        )
        tail = r.t > 22.5
        errors[name] = np.max(np.abs(r.x_ref[tail, 0] - r.x_ref[tail, 1]))
    assert errors["ramp"] < 1e-3
    assert errors["sine"] > 0.2


def test_the_loop_is_solved_exactly_forces_balance_the_object():
    traj = Sinusoid(0.0, 0.5, 1.0)
    est = PrescribedPerformanceEstimator(ExponentialPerformance(0.5, 0.01, 1.0), 0.5, c=0.5)
    r = LinePlant(2.0, [10.0, 12.0], force_scales=[1.05, 0.97]).simulate(
        _team(traj, est, believed=(1.9, 10.5, 11.0)), 3.0, 1e-3, 0.0
    )
    acc = np.gradient(r.xd_o, r.t)
    inner = slice(5, -5)
    # m_o xdd = -(F_l + F_f) and m_i xdd = U_i + F_i, at every sample
    assert np.allclose(2.0 * acc[inner], -(r.F[inner, 0] + r.F[inner, 1]), atol=2e-3)
    assert np.allclose(10.0 * acc[inner], r.U[inner, 0] + r.F[inner, 0], atol=1e-2)
    assert np.allclose(12.0 * acc[inner], r.U[inner, 1] + r.F[inner, 1], atol=1e-2)


def test_start_outside_the_bounds_is_refused():
    class OffsetStart(PrescribedPerformanceEstimator):
        def initial_estimate(self, t0, x_o0):
            return x_o0 + 0.3  # |e(0)| = 0.6 > rho(0) = 0.5

    traj = Sinusoid(0.0, 0.5, 1.0)
    est = OffsetStart(ExponentialPerformance(0.5, 0.01, 1.0), 0.5, c=0.5)
    with pytest.raises(EstimatorBoundsError, match="rho"):
        LinePlant(2.0, [10.0, 10.0]).simulate(_team(traj, est), 1.0, 1e-3, 0.0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"duration": 0.0}, "duration"),
        ({"dt": -1e-3}, "dt"),
        ({"x_o0": float("nan")}, "x_o0"),
    ],
)
def test_bad_simulation_arguments(kwargs, match):
    """Each a CoopCtrlError naming the argument (NaN: NonFiniteInputError)."""
    traj = Sinusoid(0.0, 0.5, 1.0)
    est = KosugeBaseline(2.0, 1.0)
    args = {"duration": 1.0, "dt": 1e-3, "x_o0": 0.0} | kwargs
    with pytest.raises(CoopCtrlError, match=match):
        LinePlant(2.0, [10.0, 10.0]).simulate(_team(traj, est), **args)


def test_bad_plant_arguments():
    with pytest.raises(ConfigurationError, match="m_object"):
        LinePlant(0.0, [1.0, 1.0])
    with pytest.raises(ConfigurationError, match="at least two"):
        LinePlant(1.0, [1.0])
    with pytest.raises(ConfigurationError, match=r"force_scales\[1\]"):
        LinePlant(1.0, [1.0, 1.0], force_scales=[1.0, -1.0])
