"""The design's oracle, the Jacobian of the closed-loop step (coopctrl.sim.oracle): it steps as
the runner steps, its coordinates lie on the grasp constraints and read back what placed them,
and a design whose oracle disagrees with its model, or grows, is refused. Its agreement with the
linearised loop and with the closed chain's free response, growing and decaying, with and
without gravity, is in tests/test_loop.py."""

from __future__ import annotations

import copy

import numpy as np
import pinocchio as pin
import pytest
from _youbots import youbots_at_start

from coopctrl import ConfigurationError
from coopctrl.design import Design, designed_controllers
from coopctrl.sim import oracle
from coopctrl.sim.closed_chain import ClosedChainPlant
from coopctrl.sim.runner import run_closed_chain
from coopctrl.trajectory import MinimumJerkSE3

RHO = np.array([0.02] * 3 + [0.05] * 3)


@pytest.fixture(scope="module")
def youbots():
    """Two youBots at the scenario's start, a designed filter and estimator at 1 kHz, readings
    two samples old."""
    delay = 2
    robots, team, q, pose, spec, _follower, alpha = youbots_at_start(1e-3, delay, RHO)
    design = Design(team, np.full(6, 1.0), np.full(6, 0.5), RHO, 1.0, alpha, 0.0, {}, (), ())
    return robots, team, q, pose, design, spec, delay, [alpha] * 2


def _team_on(youbots, path):
    robots, team, q, pose, design, spec, _delay, alphas = youbots
    plant = ClosedChainPlant([copy.deepcopy(r) for r in robots], team.object, team.grasps,
                             dt=spec.dt)  # fmt: skip
    plant.initial_state(pose, q, team.c, team.internal_wrench_object_frame().reshape(2, 6))
    controllers = designed_controllers([copy.deepcopy(r) for r in robots], team, path, design,
                                       spec, alphas, 1.1 * RHO)  # fmt: skip
    return plant, controllers


def test_the_oracle_steps_as_the_runner_runs(youbots):
    """The oracle's hold, stepped 300 times along a small excursion, is the runner's run of the
    same team to the bit: the oracle differentiates the loop the simulations run."""
    pose, delay = youbots[3], youbots[6]
    excursion = pin.SE3(pin.exp3(np.array([0.0, 0.0, 0.01])), np.array([0.005, -0.003, 0.004]))
    path = MinimumJerkSE3([pose, excursion * pose], [0.2])
    plant, controllers = _team_on(youbots, path)
    log = run_closed_chain(plant, controllers, 0.3, delays=[delay, delay])
    plant, controllers = _team_on(youbots, path)
    hold = oracle._Hold(plant, controllers, delay)
    for _ in range(300):
        hold.step()
    assert np.array_equal(plant.scene_configuration(), log.q[-1])
    assert np.linalg.norm(log.p_o[-1] - log.p_o[0]) > 1e-3  # it moved


def test_the_chart_lies_on_the_grasps_and_reads_back_what_placed_it(youbots):
    """Random coordinates of 1e-6 (of each unit) place a state whose grasps hold to second
    order, and reading that state gives the coordinates back; the unperturbed state reads 0."""
    plant, controllers = _team_on(youbots, MinimumJerkSE3([youbots[3]] * 2, [1.0]))
    hold = oracle._Hold(plant, controllers, youbots[6])
    for _ in range(50):
        hold.step()
    chart = oracle._Chart(hold)
    assert np.max(np.abs(chart.read(chart.place(hold, np.zeros(chart.size))))) < 1e-15
    rng = np.random.default_rng(3)
    for _ in range(5):
        z = 1e-6 * chart.units * rng.standard_normal(chart.size)
        moved = chart.place(hold, z)
        assert np.allclose(chart.read(moved), z, rtol=0.0, atol=1e-12 * chart.units.max())
        assert plant.grasp_error() < 1e-10  # the grasps' error is second order in z
    # and a state off the grasps by that much would show it
    q = plant.scene_configuration()
    q[0] += 1e-6
    plant.set_state(q)
    assert plant.grasp_error() > 5e-7


def _design_with(monkeypatch, factor):
    """The unseen youBot spec of the design tests, its oracle's Jacobian scaled by ``factor``
    (every mode's rate moved by ln(factor)/dt)."""
    from coopctrl.scenarios import design as scenario

    def scaled(*args):
        step = oracle.closed_chain_oracle(*args)
        return oracle.StepJacobian(factor * step.matrix, step.layout, step.dt, step.residual)

    monkeypatch.setattr(scenario, "closed_chain_oracle", scaled)
    keys = scenario.DesignKeys(scenario="youbots-3d", dt=1e-3, tracking_tolerance=0.02,
                               convergence_time=3.0)  # fmt: skip
    return scenario.run_design(keys, scenario.Youbots3DConfig())


def test_a_design_whose_oracle_disagrees_or_grows_is_refused(monkeypatch):
    """The same design passes with its own oracle, and is refused, naming both modes, when the
    step's modes are 0.05/s faster than the model's, and, naming the radius, when they grow."""
    certified = _design_with(monkeypatch, 1.0).design.certificate["modes"]["oracle"]
    assert len(certified) == 4 and all(row["agree"] for row in certified)
    for row in certified:
        step, model = row["closed_loop_step"], row["model"]
        assert step["rate"] == pytest.approx(model["rate"], abs=1e-4)
        assert step["radius"] == pytest.approx(model["radius"], abs=1e-7)
    dt = 1e-3
    with pytest.raises(ConfigurationError, match=r"disagree at t = 0.00 s .* the model's slowest"
                       r" mode -[0-9.]+/s .* the step's -[0-9.]+/s"):  # fmt: skip
        _design_with(monkeypatch, np.exp(-0.05 * dt))
    with pytest.raises(ConfigurationError, match=r"step as run grows .* spectral radius 1\.0"):
        _design_with(monkeypatch, np.exp(2.0 * dt))


def test_bad_arguments_are_refused_naming_them(youbots):
    """A bad step, settle or delay is refused naming it, and a step so large that a perturbed
    step clips a torque (a derivative of the clipping, not of the loop) is refused as such."""
    robots, team, q, pose, design, spec, _delay, alphas = youbots
    for kwargs, name in [({"step": 0.0}, "step"), ({"step": float("nan")}, "step"),
                         ({"settle": -1.0}, "settle"), ({"delay": 0}, "delay"),
                         ({"delay": 1.5}, "delay"), ({"step": 1e-3}, "effort limit")]:  # fmt: skip
        args = {"delay": 2, **kwargs}
        with pytest.raises(ConfigurationError, match=name):
            oracle.closed_loop_jacobian(robots, team, q, pose, design, spec, alphas=alphas,
                                        **args)  # fmt: skip
