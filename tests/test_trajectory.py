"""Trajectories: derivatives against finite differences, waypoints, bad input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coopctrl import (
    ConfigurationError,
    ConstantVelocity,
    DimensionError,
    MinimumJerkSE3,
    NonFiniteInputError,
    SE3Sinusoid,
    Sinusoid,
)

H = 1e-5


def _fd_se3(traj, t):
    """Central differences of pose (twist) and twist (acceleration) at t."""
    p1, R1, v1, _ = traj.evaluate(t + H)
    p0, R0, v0, _ = traj.evaluate(t - H)
    twist = np.concatenate([(p1 - p0) / (2 * H), pin.log3(R1 @ R0.T) / (2 * H)])
    return twist, (v1 - v0) / (2 * H)


@given(t=st.floats(0.0, 20.0), seed=st.integers(0, 1000))
def test_vector_sinusoid_and_sum_derivatives(t, seed):
    rng = np.random.default_rng(seed)
    traj = Sinusoid(rng.normal(size=3), rng.uniform(0, 1, 3), rng.uniform(0, 3, 3)) + (
        ConstantVelocity(rng.normal(size=3), rng.normal(size=3))
    )
    _x, v, a = traj.evaluate(t)
    x1, v1, _ = traj.evaluate(t + H)
    x0, v0, _ = traj.evaluate(t - H)
    assert np.allclose(v, (x1 - x0) / (2 * H), atol=1e-6)
    assert np.allclose(a, (v1 - v0) / (2 * H), atol=1e-5)


def test_scalar_sinusoid_is_float():
    x, v, a = Sinusoid(0.1, 0.5, 1.0).evaluate(0.3)
    assert all(isinstance(val, float) for val in (x, v, a))


@settings(max_examples=40)
@given(t=st.floats(0.0, 20.0), seed=st.integers(0, 1000))
def test_se3_sinusoid_twist_and_acceleration(t, seed):
    rng = np.random.default_rng(seed)
    center = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3))
    traj = SE3Sinusoid(
        center,
        rng.uniform(0, 0.5, 3),
        rng.uniform(0, 2, 3),
        rng.uniform(0, 0.8, 3),
        rng.uniform(0, 2, 3),
        rng.uniform(0, 6, 3),
        rng.uniform(0, 6, 3),
    )
    _, R, twist, acc = traj.evaluate(t)
    fd_twist, fd_acc = _fd_se3(traj, t)
    assert np.allclose(twist, fd_twist, atol=1e-6)
    assert np.allclose(acc, fd_acc, atol=1e-5)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)


def test_minimum_jerk_through_waypoints():
    rng = np.random.default_rng(3)
    poses = [pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3)) for _ in range(4)]
    traj = MinimumJerkSE3(poses, [1.0, 2.0, 1.5], start_time=0.5)
    times = [0.5, 1.5, 3.5, 5.0]
    for pose, t in zip(poses, times):
        p, R, twist, acc = traj.evaluate(t)
        assert np.allclose(p, pose.translation) and np.allclose(R, pose.rotation)
        assert np.allclose(twist, 0.0) and np.allclose(acc, 0.0, atol=1e-9)
    for t in np.linspace(0.51, 4.99, 37):
        _, _, twist, acc = traj.evaluate(t)
        fd_twist, fd_acc = _fd_se3(traj, t)
        assert np.allclose(twist, fd_twist, atol=1e-6)
        assert np.allclose(acc, fd_acc, atol=1e-4)
    assert np.allclose(traj.evaluate(-1.0)[0], poses[0].translation)
    assert np.allclose(traj.evaluate(9.0)[0], poses[-1].translation)
    assert traj.end_time == pytest.approx(5.0)
    with pytest.raises(NonFiniteInputError, match="t must be finite"):
        traj.evaluate(float("nan"))


def test_bad_trajectory_input():
    with pytest.raises(ConfigurationError, match="amplitude"):
        Sinusoid(0.0, -1.0, 1.0)
    with pytest.raises(DimensionError, match="amplitude_position"):
        SE3Sinusoid(pin.SE3.Identity(), amplitude_position=(1.0, 2.0))
    with pytest.raises(ConfigurationError, match="at least two"):
        MinimumJerkSE3([pin.SE3.Identity()], [])
    with pytest.raises(ConfigurationError, match=r"durations\[0\]"):
        MinimumJerkSE3([pin.SE3.Identity()] * 2, [0.0])
