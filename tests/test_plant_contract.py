"""The plant contract, the same cases on every engine and on a minimal third plant written
here: no step before the team is placed, torques of each robot's shape and finite (no
broadcasting), the plant unchanged by a refused call, robot indices checked, ``dt`` bounded,
one prefix per robot, and an engine that cannot take a step says so instead of carrying on
from a state it did not reach."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from coopctrl import ConfigurationError, DimensionError, FrictionPads, SimulationDivergedError
from coopctrl.robots import load_robot
from coopctrl.scenarios.youbots3d import Youbots3DConfig, build, scenario_geometry
from coopctrl.sim.engines import make_plant
from coopctrl.sim.plant import MAX_DT, Plant


class FreeArms(Plant):
    """The least a plant must do: each robot a double integrator, the object carried along
    rigidly by robot 0's base, no wrenches. It inherits the contract from :class:`Plant`."""

    engine = "free-arms"

    def __init__(self, robots, object, grasps, dt=1e-3):
        super().__init__(robots, object, grasps, dt, clip_efforts=True)
        self._q = [pin.neutral(r.model) for r in robots]
        self._v = [np.zeros(r.nv) for r in robots]
        self._pose = pin.SE3.Identity()

    def robot_state(self, i):
        i = self._index(i)
        return self._q[i].copy(), self._v[i].copy()

    def object_pose(self):
        return self._pose.copy()

    def object_twist(self):
        return np.zeros(6)

    def grasp_error(self):
        return 0.0

    def set_configuration(self, q_robots, object_pose):
        self._q = [np.array(q, dtype=float) for q in q_robots]
        self._v = [np.zeros(r.nv) for r in self.robots]
        self._pose = object_pose.copy()
        self._placed = True

    def _advance(self, tau):
        for i, (robot, sl) in enumerate(zip(self.robots, self._v_slices)):
            self._v[i] = self._v[i] + self.dt * tau[sl]
            self._q[i] = pin.integrate(robot.model, self._q[i], self.dt * self._v[i])
        return np.zeros((self.n_robots, 6))


ENGINES = ["pinocchio", "mujoco", "mujoco-grippers", "free-arms"]


def _plant(engine, robots=None, dt=1e-3):
    box, grasps, guesses, trajectory = scenario_geometry(Youbots3DConfig())
    robots = robots or [load_robot("youbot", "a/"), load_robot("youbot", "b/")]
    if engine == "free-arms":
        plant = FreeArms(robots, box, grasps, dt)
    elif engine == "mujoco-grippers":  # frictional grasps: two-finger grippers
        pytest.importorskip("mujoco")
        plant = make_plant("mujoco", robots, box, grasps, dt, grasp="contact",
                           pads=FrictionPads(mu=0.6, grip=3.0))  # fmt: skip
    else:
        if engine == "mujoco":
            pytest.importorskip("mujoco")
        plant = make_plant(engine, robots, box, grasps, dt)
    return plant, trajectory.pose(0.0), guesses


def _snapshot(plant):
    pose = plant.object_pose()
    return ([np.concatenate(plant.robot_state(i)) for i in range(plant.n_robots)],
            pose.translation.copy(), plant.time, plant.peak_effort_ratio)  # fmt: skip


@pytest.mark.parametrize("engine", ENGINES)
def test_every_engine_keeps_the_plant_contract(engine):
    plant, start, guesses = _plant(engine)
    nv = [r.nv for r in plant.robots]
    zeros = [np.zeros(n) for n in nv]
    with pytest.raises(ConfigurationError, match="not placed yet"):
        plant.step(zeros)
    plant.initial_state(start, guesses)
    plant.step(zeros)
    before = _snapshot(plant)
    bad_calls = [
        (5.0, DimensionError, "one array per robot"),
        (np.full(2, 5.0), DimensionError, "one array per robot"),
        ([np.full(1, 5.0), np.full(1, 5.0)], DimensionError, r"torques\[0\]: robot 0 takes"),
        ([zeros[0], np.zeros(nv[1] + 1)], DimensionError, r"torques\[1\]"),
        ([zeros[0]], DimensionError, "one array per robot"),
        ([zeros[0], np.r_[0.0, np.nan, np.zeros(nv[1] - 2)]], SimulationDivergedError,
         r"robot 1's joint b/\w+ is given nan at t = 0\.0010 s"),
    ]  # fmt: skip
    for torques, error, message in bad_calls:
        with pytest.raises(error, match=message):
            plant.step(torques)
        after = _snapshot(plant)
        assert all(np.array_equal(x, y) for x, y in zip(before[0], after[0])), torques
        assert np.array_equal(before[1], after[1]) and before[2:] == after[2:], torques
    for i in (-1, 2, True, 0.0):
        with pytest.raises(ConfigurationError, match=r"i: a robot index in \[0, 2\)"):
            plant.robot_state(i)
    assert plant.step(zeros).shape == (2, 6) and plant.time == pytest.approx(2e-3)


@pytest.mark.parametrize("engine", ENGINES)
def test_every_engine_refuses_a_long_step_and_a_shared_prefix(engine):
    with pytest.raises(ConfigurationError, match=rf"dt: a plant step must be in \(0, {MAX_DT}\]"):
        _plant(engine, dt=1.0)
    same = [load_robot("youbot", "r/"), load_robot("youbot", "r/")]
    with pytest.raises(ConfigurationError, match="robot 1 and robot 0 both have a joint 'r/"):
        _plant(engine, robots=same)


def test_mujoco_reports_its_reset_as_divergence_at_the_step_that_caused_it(capfd):
    """A box no youBot can hold (1e6 kg): MuJoCo finds huge accelerations after about 0.3 s
    and resets its data to the default pose (printing a warning on stdout). The plant stops at
    that step, naming the time and MuJoCo's words, never reports the reset pose, and nothing
    is printed."""
    pytest.importorskip("mujoco")
    from coopctrl.object import RigidObject

    box, grasps, guesses, trajectory = scenario_geometry(Youbots3DConfig())
    robots = [load_robot("youbot", "a/"), load_robot("youbot", "b/")]
    heavy = RigidObject.box(1e6, box.box_size)
    plant = make_plant("mujoco", robots, heavy, grasps, 1e-3)
    plant.initial_state(trajectory.pose(0.0), guesses)
    zeros = [np.zeros(r.nv) for r in robots]
    heights = []
    with pytest.raises(SimulationDivergedError, match=r"diverged at t = 0\.\d{4} s .*QACC"):
        for _ in range(2000):
            plant.step(zeros)
            heights.append(plant.object_pose().translation[2])
    assert 0.1 < plant.time < 1.0
    assert np.all(np.diff(heights) <= 1e-9)  # it only fell: no jump back to a reset pose
    assert capfd.readouterr().out == ""


def test_the_hold_torques_are_a_static_equilibrium_of_the_closed_chain():
    """The start check's torques (g - J^T F_hold) hold the team still: the constrained dynamics
    (Pinocchio's constraintDynamics, another algorithm) give zero accelerations under them, and
    the same torques minus 1 N m on one joint do not."""
    plant, start, guesses = _plant("pinocchio")
    plant.initial_state(start, guesses, shares=[0.5, 0.5])
    torques = plant.hold_torques()
    a = plant.accelerations(plant.full_torque(torques))
    assert np.abs(a).max() < 1e-6
    torques[1][4] -= 1.0
    assert np.abs(plant.accelerations(plant.full_torque(torques))).max() > 1e-2
    assert all(r.max() < 1.0 for r in plant.hold_effort_ratios())


@pytest.mark.parametrize("engine", ["pinocchio", "mujoco"])
def test_the_brake_stops_a_moving_team_on_every_engine(engine):
    """The torques a plant server applies to a silent team (``Plant.brake_torques``): at rest
    they are the still hold, and applied to the two youBots carrying the box at 0.24 m/s
    mid-path they stop it (under the effort limits) within 0.2 s, the grasps held."""
    cfg = Youbots3DConfig(duration=2.0, hold=0.5, segment=1.5, travel_x=0.3, travel_y=0.1)
    setup = build(cfg, "exact", plant=engine)
    plant = setup.plant
    for i, hold in enumerate(plant.hold_torques()):  # at rest: the still hold
        np.testing.assert_allclose(plant.brake_torques()[i], hold, atol=1e-12)
    with pytest.raises(ConfigurationError, match="time_constant"):
        plant.brake_torques(0.0)
    for _ in range(1250):
        states = [plant.robot_state(i) for i in range(2)]
        plant.step([c.step(plant.time, q, v, F) for c, (q, v), F
                    in zip(setup.controllers, states, plant.last_wrenches)])  # fmt: skip
    moving = np.linalg.norm(plant.object_twist()[:3])
    assert moving > 0.2
    for _ in range(200):
        plant.step(plant.brake_torques())
        assert plant.grasp_error() < 1e-3
    assert np.linalg.norm(plant.object_twist()[:3]) < 0.02 * moving
    assert max(np.abs(plant.robot_state(i)[1]).max() for i in range(2)) < 0.02


@pytest.mark.parametrize("engine", ["pinocchio", "mujoco", "mujoco-grippers"])
def test_a_plant_not_placed_answers_no_query(engine):
    """Before initial_state a plant's state is no grasp (a neutral pose): its queries are
    refused as its step is (wrenches_for answered up to 6e10 N there), and answered once
    placed."""
    plant, pose, guesses = _plant(engine)
    zero = [np.zeros(r.nv) for r in plant.robots]
    queries = {
        "robot_state": lambda: plant.robot_state(0),
        "object_pose": plant.object_pose,
        "object_twist": plant.object_twist,
        "grasp_error": plant.grasp_error,
        "wrenches_for": lambda: plant.wrenches_for(zero),
        "step": lambda: plant.step(zero),
    }
    for name, query in queries.items():
        with pytest.raises(ConfigurationError, match=f"{name}: the plant is not placed yet"):
            query()
    plant.initial_state(pose, guesses)
    for query in queries.values():
        query()


def test_the_closed_chain_state_is_read_only_and_set_through_set_state():
    """``plant.q = new`` replaced the array the compiled step writes and desynchronised the
    plant silently; q and v are read-only views now, set with set_state."""
    plant, pose, guesses = _plant("pinocchio")
    plant.initial_state(pose, guesses)
    q = plant.q.copy()
    with pytest.raises(ConfigurationError, match="set_state"):
        plant.q = q
    with pytest.raises(ConfigurationError, match="set_state"):
        plant.v = np.zeros(plant.model.nv)
    with pytest.raises(ValueError, match="read-only"):
        plant.q[0] = 1.0
    plant.step([np.zeros(r.nv) for r in plant.robots])
    assert not np.array_equal(plant.q, q) or np.any(plant.v)  # the view follows the plant
    plant.set_state(q)
    assert np.array_equal(plant.q, q) and not np.any(plant.v)


@pytest.mark.parametrize("engine", ["pinocchio", "mujoco"])
def test_torques_follow_the_measurements_input_policy(engine):
    """Torques given as strings were converted; complex, strings and None are refused naming
    the robot, and a refused step leaves the plant as it was; lists and float32 are taken."""
    plant, pose, guesses = _plant(engine)
    plant.initial_state(pose, guesses)
    before = _snapshot(plant)
    nv = [r.nv for r in plant.robots]
    for bad in ([np.zeros(nv[0]).astype(str), np.zeros(nv[1])],
                [np.zeros(nv[0]), np.zeros(nv[1], dtype=complex)],
                [[None] * nv[0], np.zeros(nv[1])]):  # fmt: skip
        with pytest.raises(DimensionError, match=r"torques\[\d\]: real numbers"):
            plant.step(bad)
    after = _snapshot(plant)
    assert all(np.array_equal(a, b) for a, b in zip(before[0], after[0])) and after[2] == before[2]
    plant.step([[0.0] * nv[0], np.zeros(nv[1], dtype=np.float32)])
