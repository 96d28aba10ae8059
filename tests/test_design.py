"""The design step against simulation on both plants, its refusals and its command."""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from coopctrl import ConfigurationError
from coopctrl.config import load_config
from coopctrl.design import RHO0_FACTOR
from coopctrl.scenarios.design import read_spec, run_design
from coopctrl.scenarios.youbots3d import Youbots3DConfig

pytest.importorskip("mujoco")

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _spec(tmp_path, text: str):
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


def _ik_effort(keys, cfg, robots=None, object=None, shares=None) -> list[np.ndarray]:
    """Each robot's ``|tau_j|/limit_j`` per joint, the largest along the path's grasp IK
    (:func:`~coopctrl.design.path_joint_efforts` every 0.05 s to a second past the path's
    end, the squeeze included), on ``robots`` and ``object`` (default the scenario's believed
    ones) with the motion ``shares`` (default (15)'s)."""
    from coopctrl.design import path_joint_efforts
    from coopctrl.scenarios.design import _problem

    believed, team, q_start, trajectory = _problem(keys, cfg)
    times = np.arange(0.0, trajectory.end_time + 1.0, 0.05)
    F_int = team.internal_wrench_object_frame().reshape(len(believed), 6)
    efforts = path_joint_efforts(robots or believed, object or team.object, team.grasps, q_start,
                                 trajectory, team.c, times, motion_shares=shares)  # fmt: skip
    return [np.max([np.abs(e.offset + e.per_wrench @ F_int[i]) / e.limit for e in mine], axis=0)
            for i, mine in enumerate(efforts)]  # fmt: skip


@pytest.mark.filterwarnings("ignore:follower 1. estimation error at its barrier")
def test_a_design_the_tests_never_saw_holds_on_both_plants(tmp_path):
    """Another path, period-independent settings and tolerance than the scenario's defaults:
    on both plants the measured tracking and estimation errors, |e/rho| and the peak effort
    stay under the certificate's predictions, and no joint sample is clipped."""
    keys, cfg = read_spec(
        _spec(
            tmp_path,
            """
scenario = "youbots-3d"
dt = 0.001
tracking_tolerance = 0.008
convergence_time = 2.0

hold = 2.0
segment = 4.5
travel_x = 1.0
travel_y = -0.3
turn = -0.3
lift = 0.02
squeeze = 0.5
""",
        )
    )
    study = run_design(keys, cfg)
    cert = study.design.certificate
    assert set(cert) >= {"gains", "estimator", "edge", "margin", "predicted", "uncertified"}
    assert cert["estimator"]["k"][0] <= cert["margin"] * cert["edge"]["k"][0]
    assert cert["edge"]["k"][0] < cert["edge"]["k_instantaneous_readings"][0]
    verified = study.verify()
    assert set(verified) == {"pinocchio", "mujoco"}
    assert study.failures() == []
    for rows in verified.values():
        assert rows["saturated_samples"]["measured"] == 0
        # the effort bound (the prediction plus the stiffness at the certified errors) too
        assert rows["peak_effort_ratio"]["measured"] <= cert["predicted"]["peak_effort_bound"]
    # the designed settings are a config the scenario accepts as it is
    path = tmp_path / "config.toml"
    path.write_text(study.config_toml())
    assert load_config(Youbots3DConfig, path) == study.config


UNSEEN = {
    # a panda leading a youBot, another path and tolerance
    "heterogeneous": """
scenario = "heterogeneous"
dt = 0.001
tracking_tolerance = 0.004
convergence_time = 2.5
travel_x = 0.6
travel_y = -0.3
turn = -0.3
""",
    # three robots (beyond the paper), a looser tolerance, a level path (the documented row
    # has the scenario's 5 cm lift)
    "team": """
scenario = "team"
robots = 3
dt = 0.001
tracking_tolerance = 0.015
convergence_time = 2.0
lift = 0.0
""",
    # the youBots at 500 Hz, backwards, on a softer impedance (at K = 100 the effort bound
    # refuses every tolerance the 500 Hz loop reaches; on readings two samples old 25 mm was
    # certified before the static load entered the loop, and its grasps broke after 43.5 s)
    "youbots-3d": """
scenario = "youbots-3d"
dt = 0.002
tracking_tolerance = 0.02
K_position = 25.0
D_position = 10.0
K_orientation = 100.0
D_orientation = 20.0
convergence_time = 2.5
hold = 2.5
segment = 5.0
travel_x = -1.2
travel_y = 0.4
turn = 0.35
""",
}


@pytest.mark.filterwarnings("ignore:follower .* estimation error at its barrier")
@pytest.mark.parametrize("scenario", sorted(UNSEEN))
def test_designs_of_every_scenario_hold_on_both_plants(tmp_path, scenario):
    """Other scenarios, periods, delays, teams: measured under predicted on both plants, the
    errors from the convergence time on included; config.toml is what the scenario's command
    reads with --config."""
    from coopctrl.scenarios.teams import HETEROGENEOUS_DEFAULTS, TeamConfig

    keys, cfg = read_spec(_spec(tmp_path, UNSEEN[scenario]))
    study = run_design(keys, cfg)
    lag = study.design.certificate["predicted"]["sampled_loop_lag"]
    assert 0 < lag[0] < keys.tracking_tolerance  # the sampled loop lags the references
    cert = study.design.certificate
    assert all(row["agree"] for row in cert["modes"]["oracle"])
    hold = study.verify_duration() - cert["spec"]["path_end"]
    assert hold >= 60.0 and hold >= 3.0 / abs(cert["modes"]["slowest"]["rate"])
    study.verify()
    assert study.failures() == []
    for rows in study.verified.values():
        assert rows["saturated_samples"]["measured"] == 0
        assert rows["tracking_error_after_convergence_position"]["measured"] > 0
        # the still hold's slowest mode decays, within the tolerance of the certified one
        decay = rows["decay_rate"]
        assert decay["measured"] < 0 and decay["within"]
        assert not any(key.endswith("_final_position") for key in rows)
    path = tmp_path / "config.toml"
    path.write_text(study.config_toml())
    if scenario == "youbots-3d":
        assert load_config(Youbots3DConfig, path) == study.config
    else:
        defaults = HETEROGENEOUS_DEFAULTS if scenario == "heterogeneous" else None
        assert load_config(TeamConfig, path, defaults=defaults) == study.config
    assert study.command() in study.config_toml()
    assert "--out DIR" in study.command()  # the command runs as written


def test_a_task_mode_that_drags_the_bases_is_found_among_the_steps_self_motion(tmp_path):
    """The panda leading a youBot at 0.5 ms: the model's slowest mode, -4.263/s at 0 Hz, is
    the closed-loop step's too, but its eigenvector lies 0.991 in the robots' self-motion
    (it drags the bases along), so the step's slowest task-loop mode was -6.369/s and the
    design was refused for a disagreement. Found among the self-motion's modes it is the one
    compared; the design verifies on both plants, their hold decaying at the certified rate."""
    spec = _spec(tmp_path, 'scenario = "heterogeneous"\ndt = 0.0005\ntracking_tolerance = 0.006\n'
                           "convergence_time = 2.0\nturn = 0.5\nverify_hold = 10.0\n")  # fmt: skip
    keys, cfg = read_spec(spec)
    study = run_design(keys, cfg)
    cert = study.design.certificate
    certified = cert["modes"]["slowest"]["rate"]
    assert all(row["agree"] for row in cert["modes"]["oracle"])
    start = cert["modes"]["oracle"][0]
    assert start["closed_loop_step"]["rate"] == pytest.approx(start["model"]["rate"], abs=0.02)
    study.verify()
    assert study.failures() == []
    for rows in study.verified.values():
        assert rows["decay_rate"]["measured"] == pytest.approx(certified, abs=0.02)


def test_a_spec_that_cannot_be_met_is_refused_with_the_best_value(tmp_path):
    keys, cfg = read_spec(
        _spec(
            tmp_path,
            """
scenario = "youbots-3d"
dt = 0.001
tracking_tolerance = 0.0002
convergence_time = 1.0
""",
        )
    )
    with pytest.raises(ConfigurationError, match="best achievable tolerance is about") as err:
        run_design(keys, cfg)
    # the value named is achievable, and the design refuses a little less
    best = float(re.search(r"about ([0-9.e-]+) m", str(err.value)).group(1))
    run_design(dataclasses.replace(keys, tracking_tolerance=best * 1.01), cfg)
    with pytest.raises(ConfigurationError, match="best achievable"):
        run_design(dataclasses.replace(keys, tracking_tolerance=best * 0.9), cfg)
    keys, cfg = read_spec(
        _spec(
            tmp_path,
            """
scenario = "youbots-3d"
dt = 0.001
tracking_tolerance = 0.005
convergence_time = 3.0
squeeze = 40.0
""",
        )
    )
    with pytest.raises(
        ConfigurationError,
        match=r"effort: robot 1's joint follower/arm_joint_\d needs .* of its limit",
    ):
        run_design(keys, cfg)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            'scenario = "youbots-3d"\ndt = 0.001\nconvergence_time = 3.0',
            "tracking_tolerance: required",
        ),
        (
            'scenario = "youbots-3d"\ndt = 0.001\ntracking_tolerance = 0.005\n'
            "convergence_time = 3.0\nk = 2.0",
            "k: chosen by the design",
        ),
        (
            'scenario = "crane"\ndt = 0.001\ntracking_tolerance = 0.005\nconvergence_time = 3.0',
            "scenario",
        ),
        (
            'scenario = "youbots-3d"\ndt = 0.001\ntracking_tolerance = 0.005\n'
            "convergence_time = 3.0\nrobots = 3",
            "robots: only the team scenario",
        ),
        (
            'scenario = "team"\ndt = 0.001\ntracking_tolerance = 0.005\n'
            "convergence_time = 3.0\nrho_inf_position = 0.01",
            "rho_inf_position: chosen by the design",
        ),
        (
            'scenario = "youbots-3d"\ndt = 0.001\ntracking_tolerance = 0.005\n'
            "convergence_time = 3.0\nbogus = 1",
            "bogus: unknown key",
        ),
        (
            'scenario = "youbots-3d"\ndt = 0.001\ntracking_tolerance = 0.005\n'
            "convergence_time = 3.0\ndelay = 6",
            "delay: must be in [1, 5]",
        ),
        (
            'scenario = "heterogeneous"\ndt = 0.001\ntracking_tolerance = 0.005\n'
            "convergence_time = 3.0\ndelay = 2",
            "delay: the heterogeneous scenario reads one sample late",
        ),
        (  # overflowed to a LinAlgError, exit 1, three lines
            'scenario = "youbots-3d"\ndt = 0.001\ntracking_tolerance = 0.005\n'
            "convergence_time = 3.0\nrho0 = 1e300",
            "rho0: must be in [0, 10]",
        ),
        (  # a funnel that cannot close by the convergence time had s <= 0
            'scenario = "youbots-3d"\ndt = 0.001\ntracking_tolerance = 0.005\n'
            "convergence_time = 3.0\nrho0 = 0.005",
            "rho0 = 0.005 must exceed rho_inf = 0.01",
        ),
        (  # blamed the wrench filter or D, K
            'scenario = "youbots-3d"\ndt = 0.001\ntracking_tolerance = 1e-9\n'
            "convergence_time = 3.0",
            "tracking_tolerance: the trajectory needs k >=",
        ),
        (
            'scenario = "youbots-3d"\ndt = 0.001\ntracking_tolerance = 0.005\n'
            "convergence_time = 3.0\nmodel_error = 0.6",
            "model_error: must be in [0, 0.5)",
        ),
        (
            'scenario = "youbots-3d"\ndt = 0.001\ntracking_tolerance = 0.005\n'
            "convergence_time = 3.0\neffort_bound = 1",
            "effort_bound: expected bool",
        ),
        (  # advised "use k <= 0"
            'scenario = "youbots-3d"\ndt = 0.001\ntracking_tolerance = 0.005\n'
            "convergence_time = 3.0\nK_position = 1e12",
            "K = 1e+12 on axis 0 is unstable at the period 0.001 s by itself (the object's"
            " sampled motion under it grows with its references held, as the leader's does): use"
            " K < 3.96e+06",
        ),
        (
            'scenario = "team-file"\ndt = 0.001\ntracking_tolerance = 0.005\n'
            "convergence_time = 3.0",
            "team_file: required by the team-file scenario",
        ),
        (
            'scenario = "team-file"\nteam_file = "nowhere.toml"\ndt = 0.001\n'
            "tracking_tolerance = 0.005\nconvergence_time = 3.0",
            "cannot read",
        ),
        (
            f'scenario = "team-file"\nteam_file = "{EXAMPLES / "mixed_team.toml"}"\n'
            "dt = 0.001\ntracking_tolerance = 0.005\nconvergence_time = 3.0\nsqueeze = 5.0",
            "squeeze: a team-file design's settings are in its team file",
        ),
        (
            f'scenario = "youbots-3d"\nteam_file = "{EXAMPLES / "mixed_team.toml"}"\n'
            "dt = 0.001\ntracking_tolerance = 0.005\nconvergence_time = 3.0",
            "team_file: only the team-file scenario takes it",
        ),
    ],
)
def test_bad_specs_exit_2_in_one_line(tmp_path, text, message):
    spec = _spec(tmp_path, text)
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "coopctrl.cli",
            "design",
            "--spec",
            str(spec),
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and message in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


def test_the_command_writes_the_certificate_config_and_figure(tmp_path):
    spec = _spec(tmp_path, 'scenario = "youbots-3d"\ndt = 0.001\ntracking_tolerance = 0.005\n'
                           "convergence_time = 3.0\n")  # fmt: skip
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "coopctrl.cli", "design", "--spec", str(spec),
                        "--out", str(out), "--quiet"], capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0, r.stderr
    cert = json.loads((out / "certificate.json").read_text())
    for key in ("tracking_error_ultimate_m", "estimation_error_ultimate_m", "peak_effort_ratio"):
        assert key in cert["predicted"]
    assert (out / "certificate.png").stat().st_size > 10_000
    cfg = load_config(Youbots3DConfig, out / "config.toml")
    assert cfg.k == pytest.approx(cert["estimator"]["k"][0])


def test_a_path_that_nears_a_joint_limit_is_refused_naming_it(tmp_path):
    """The mixed team with the panda holding the box's end face from 0.85 m (the example holds
    it from above): its elbow starts 0.21 rad from its limit and, as the box rises 5 cm, comes
    within 0.05 rad of it along the grasp IK the posture task steers (the base carried with
    the box), which a margin of 0.1 rad refuses (joint, time, distance); a margin of 0.04 rad
    accepts it and the certificate says how close it came."""
    text = (EXAMPLES / "mixed_team.toml").read_text()
    text = re.sub(r"base_start = \[0.9,", "base_start = [0.85,", text)
    text = re.sub(r"\ngrasp = \{ position = \[0.15, 0.0, 0.05\].*\n",
                  "\ngrasp = { position = [0.2, 0.0, 0.0], rpy = [0.0, 1.5707963, 3.1415927] }\n",
                  text)  # fmt: skip
    assert "base_start = [0.85," in text and "[0.2, 0.0, 0.0]" in text
    (tmp_path / "team.toml").write_text(text)
    head = 'scenario = "team-file"\nteam_file = "team.toml"\ndt = 0.001\n'
    spec = head + "tracking_tolerance = 0.01\nconvergence_time = 3.0\n"
    keys, cfg = read_spec(_spec(tmp_path, spec))
    with pytest.raises(ConfigurationError, match=r"joint limits: robot 1's joint panda/panda_"
                       r"joint4 comes 0.0\d+ from its position limit at t = \d"):  # fmt: skip
        run_design(keys, cfg)
    keys, cfg = read_spec(_spec(tmp_path, spec + "joint_margin = 0.04\n"))
    closest = run_design(keys, cfg).design.certificate["predicted"]["closest_to_joint_limits"]
    assert 0.04 < min(v for c in closest for v in c if v is not None) < 0.1


def test_a_delay_range_is_certified_at_its_worst_age(tmp_path, monkeypatch):
    """delay 1 to 3: the loops of every age along the path are in the certificate, the edge is
    the lowest of them (the age-3 loop's), the filter designed for 3, and the delay-3 design
    alone has the same edge. The effort prediction runs the team along the path at every age
    and covers each run's peak (the prediction's: ``effort_bound = false``; the bound of this
    spec asks a wrist joint for 1.07 of its limit at the start)."""
    import coopctrl.sim.oracle as oracle

    base = """
scenario = "youbots-3d"
dt = 0.001
tracking_tolerance = 0.02
convergence_time = 2.5
effort_bound = false
"""
    runs, run = [], oracle.run_closed_chain

    def spy(plant, controllers, duration, delays=None, **options):
        log = run(plant, controllers, duration, delays=delays, **options)
        limits = [np.asarray(c.robot.effort_limit) for c in controllers]
        peak = max(np.max(np.abs(tau) / lim) for tau, lim in zip(log.tau, limits))
        runs.append((set(delays), peak))
        return log

    monkeypatch.setattr(oracle, "run_closed_chain", spy)
    keys, cfg = read_spec(_spec(tmp_path, base + "delay = 1\ndelay_max = 3\n"))
    cert = run_design(keys, cfg).design.certificate
    ages = {row["delay"] for row in cert["edge"]["loops"]}
    assert ages == {1, 2, 3} and cert["filter"]["delay"] == 3
    assert [delays for delays, _ in runs] == [{1}, {2}, {3}]
    predicted = cert["predicted"]["peak_effort_ratio"]
    assert all(peak * (1 + keys.effort_allowance) <= predicted + 1e-12 for _, peak in runs)
    monkeypatch.undo()
    worst = min(cert["edge"]["loops"], key=lambda row: row["k"][0])
    assert worst["delay"] == 3 and cert["edge"]["k"] == worst["k"]
    keys3, cfg3 = read_spec(_spec(tmp_path, base + "delay = 3\n"))
    assert run_design(keys3, cfg3).design.certificate["edge"]["k"] == pytest.approx(
        cert["edge"]["k"]
    )
    with pytest.raises(ConfigurationError, match="delay_max: must be 0 or >= delay"):
        read_spec(_spec(tmp_path, base + "delay = 2\ndelay_max = 1\n"))


def test_the_scenario_approach_run_count():
    """N is the smallest count with (1 - eps)^N <= beta: 135 for eps = 0.05, beta = 0.001."""
    from coopctrl.scenarios.design import monte_carlo_runs

    assert monte_carlo_runs(0.05, 0.999) == 135
    for eps, confidence in ((0.1, 0.99), (0.01, 0.95), (0.5, 0.75)):
        n, beta = monte_carlo_runs(eps, confidence), 1.0 - confidence
        assert (1 - eps) ** n <= beta * (1 + 1e-12) < (1 - eps) ** (n - 1)


@pytest.mark.filterwarnings("ignore:follower .* estimation error at its barrier")
def test_a_robust_design_holds_its_bounds_on_held_out_plants(tmp_path, monkeypatch):
    """model_error = payload_error = 0.05 (links' masses, inertias and centres of mass, the
    box's mass and inertia): the exact model's 5 mm is refused (the model set's offsets alone
    take 8 mm), 20 mm is certified over the set, names it and its margins, and its Monte-Carlo
    on held-out plants and Dask (risk 0.5, confidence 0.75: two runs) stays under every bound.
    The prediction is the peak effort's refusal here: it asks 0.96 of a wrist joint's limit
    0.2 s after the start, where the effort bound's stiffness torque does not fit (its own
    tests are below)."""
    base = """
scenario = "youbots-3d"
dt = 0.001
convergence_time = 3.0
model_error = 0.05
payload_error = 0.05
risk = 0.5
confidence = 0.75
effort_bound = false
"""
    keys, cfg = read_spec(_spec(tmp_path, base + "tracking_tolerance = 0.005\n"))
    with pytest.raises(ConfigurationError, match=r"lags 0\.00[5-9]"):
        run_design(keys, cfg)
    import coopctrl.scenarios.design as design_scenario

    runs, run = [], design_scenario.closed_chain_path_torques

    def spy(*args, plant_model=None, **options):  # the runs of the effort prediction
        t, torques = run(*args, plant_model=plant_model, **options)
        limits = [np.asarray(r.effort_limit) for r in args[0]]
        peak = max(np.max(np.abs(tau) / lim) for tau, lim in zip(torques, limits))
        runs.append((None if plant_model is None else plant_model.label, peak))
        return t, torques

    keys, cfg = read_spec(_spec(tmp_path, base + "tracking_tolerance = 0.02\n"))
    with monkeypatch.context() as patched:
        patched.setattr(design_scenario, "closed_chain_path_torques", spy)
        study = run_design(keys, cfg)
    robust = study.design.certificate["robust"]
    # the effort prediction ran the team along the path on the controllers' model and on the
    # set's two vertices as the plant, and covers each run's peak
    assert [label for label, _ in runs] == [None, "vertex +1", "vertex -1"]
    scale = 1.0 + keys.effort_allowance
    predicted = study.design.certificate["predicted"]["peak_effort_ratio"]
    assert all(scale * peak <= predicted + 1e-12 for _, peak in runs)
    assert robust["model_error"] == 0.05 and len(robust["plants"]) == 2 + keys.model_samples
    assert robust["margin_model_error"] > 0.05
    # the oracle ran the set's worst plant too, at the start, at the hold whose loop on a plant
    # binds the edge (7.65 s, the light vertex) and at the end: its step decays, slower than
    # the loop on that plant says (the posture torque a wrong inertia leaks into the task space
    # is not in that loop: uncertified)
    cert = study.design.certificate
    on_plants = [row for row in cert["modes"]["oracle"] if row["plant"] != "nominal"]
    binding = min((row["k"][0], row["t"]) for row in cert["edge"]["loops"]
                  if row["loop"].startswith("team on the plant"))[1]  # fmt: skip
    assert [row["t"] for row in on_plants] == sorted({0.0, binding, cert["spec"]["path_end"]})
    assert len(on_plants) == 3
    for row in on_plants:
        assert row["plant"] in robust["plants"]
        step, model = row["closed_loop_step"], row["model"]
        assert step["radius"] < 1.0 and model["rate"] < step["rate"] < model["rate"] + 0.06
    assert study.is_robust()
    # the predicted peak covers every plant of the set's inverse dynamics along the grasp IK
    # (not the controllers' model's alone: a plant 5 % heavier needs more)
    from coopctrl.design import DesignSpec, model_set
    from coopctrl.scenarios.design import _problem

    robots, team = _problem(keys, cfg)[:2]
    spec = DesignSpec(keys.dt, keys.tracking_tolerance, keys.convergence_time,
                      model_error=keys.model_error, payload_error=keys.payload_error,
                      model_samples=keys.model_samples)  # fmt: skip
    scale = 1.0 + keys.effort_allowance
    peak = np.array(cert["predicted"]["peak_effort_ratio_per_joint"])
    heaviest = 0.0
    for model in model_set(robots, team.object, spec):
        for i, on in enumerate(_ik_effort(keys, cfg, model.robots, model.object, np.ones(2))):
            assert np.all(scale * on <= peak[i] + 1e-9)
            heaviest = max(heaviest, float(on.max()))
    light = max(r.max() for r in _ik_effort(keys, cfg, shares=np.ones(2)))
    assert heaviest > light  # the set's heavy plants need more than the controllers' model
    mc = study.verify_monte_carlo(workers=1)
    assert mc["runs"] == 2 and [r["seed"] for r in mc["rows"]] == [10_000, 10_001]
    assert all(r["ok"] for r in mc["rows"]) and mc["violations"] == []
    assert "peak_effort_ratio" in mc["limits"]  # the largest over the set's plants
    # the set's slowest mode: every plant's loop and the worst plant's step, the slower; the
    # verifying hold lets it decay by e^-3
    on_set = cert["modes"]["slowest_over_model_set"]
    assert on_set["rate"] >= max(row["closed_loop_step"]["rate"] for row in on_plants)
    assert on_set["rate"] >= cert["modes"]["slowest"]["rate"]
    assert on_set["plant"] in robust["plants"]
    assert study.verify_duration() >= cert["spec"]["path_end"] + 3.0 / abs(on_set["rate"])
    for row in mc["rows"]:
        for key, limit in mc["limits"].items():
            assert 0 < row[key] <= limit
    study.write(tmp_path / "out")
    assert json.loads((tmp_path / "out" / "monte_carlo.json").read_text())["runs"] == 2


def test_a_path_too_fast_for_the_joints_is_refused(tmp_path):
    """The youBots in 1.8 s segments (both plants measured 1.009 of a limit with clipped joints
    when this was certified): the nominal split of (15), each hand its share of the object's
    inertial wrench, predicts under the limit; a hand carrying the whole of it (the followers'
    estimates lag an accelerating path) predicts over it, and the design is refused naming the
    joint."""

    text = """
scenario = "youbots-3d"
dt = 0.001
tracking_tolerance = 0.03
convergence_time = 2.0
travel_x = 1.2
travel_y = 0.4
turn = 0.5
segment = 1.8
"""
    keys, cfg = read_spec(_spec(tmp_path, text))
    with pytest.raises(ConfigurationError, match=r"effort: robot \d's joint \S+arm_joint_4 needs"
                       r" 1\.0\d+ of its limit"):  # fmt: skip
        run_design(keys, cfg)
    for shares, under in ((None, True), (np.ones(2), False)):
        peak = max(r.max() for r in _ik_effort(keys, cfg, shares=shares))
        assert (peak * 1.1 < 1.0) == under, peak


def test_the_peak_effort_covers_the_team_as_it_runs_along_the_path(tmp_path):
    """The youBots in 2.76 s segments: the inverse dynamics along the grasp IK predicts 0.873 of
    the shoulder's limit and both plants ask for 0.919 (the bases lag their hands under
    acceleration and the arms reach: the posture task's self-motion, which the IK path does not
    follow). The design runs its team along the path on the controllers' model: with a 2 %
    allowance its prediction covers what both plants measure, where the IK path's alone (x
    1.02) does not; with the default allowance (x 1.1) the path is refused naming the joint and
    the run; and a softer posture (the scenario's posture_kp, posture_kd), under which the bases
    lag further and the plants ask 1.06 of a limit, is refused though the IK path is the same.
    (The prediction alone: the effort bound, above it, is tested on its own below.)"""

    text = """
scenario = "youbots-3d"
dt = 0.001
tracking_tolerance = 0.02
convergence_time = 3.0
segment = 2.76
verify_hold = 10.0
effort_bound = false
"""
    keys, cfg = read_spec(_spec(tmp_path, text))
    refused = r"effort: robot 0's joint leader/arm_joint_(\d) needs (1\.\d+) of its limit along"
    with pytest.raises(ConfigurationError, match=refused + r" the path \(the designed team's run"):
        run_design(keys, cfg)
    keys, cfg = read_spec(_spec(tmp_path, text + "effort_allowance = 0.02\n"))
    study = run_design(keys, cfg)
    predicted = study.design.certificate["predicted"]["peak_effort_ratio"]
    along_ik = 1.02 * max(r.max() for r in _ik_effort(keys, cfg, shares=np.ones(2)))
    verified = study.verify()
    for engine, rows in verified.items():
        measured = rows["peak_effort_ratio"]["measured"]
        assert along_ik < measured <= predicted, (engine, along_ik, measured, predicted)
        assert rows["peak_effort_ratio"]["within"]
        assert rows["saturated_samples"]["measured"] == 0
    soft = text + "effort_allowance = 0.02\nposture_kp = 9.0\nposture_kd = 6.0\n"
    keys, cfg = read_spec(_spec(tmp_path, soft))
    with pytest.raises(ConfigurationError, match=refused) as refusal:
        run_design(keys, cfg)
    assert float(re.search(refused, str(refusal.value)).group(2)) > 1.05


def test_the_effort_bound_is_the_laws_largest_torque_over_the_certified_errors(tmp_path):
    """:func:`~coopctrl.design.effort_at_certified_errors` against the law as the controllers
    run it: the torque per unit of each error axis by differences of (17), (13)-(15) and (9)
    (``ImpedanceLaw.task_wrench_offset`` and ``wrench_to_torque``, everything else held at a
    random state), then the largest ``|Delta tau_j|`` over a ball per axis group (the leader)
    and a box per axis (a follower) is reached by the error that aligns with that row, and no
    random error within the set asks more."""
    from coopctrl.control import ImpedanceLaw, wrench_to_torque
    from coopctrl.design import effort_at_certified_errors, path_configurations
    from coopctrl.object import grasp_jacobian
    from coopctrl.scenarios.design import _problem

    text = 'scenario = "youbots-3d"\ndt = 0.001\ntracking_tolerance = 0.005\nconvergence_time = 3.0'
    robots, team, q_start, trajectory = _problem(*read_spec(_spec(tmp_path, text)))
    times = np.array([0.0, 6.0, 11.5])
    configurations = path_configurations(robots, team.grasps, q_start, trajectory, times)
    allowed = [
        np.array([[0.004, 0.007], [0.002, 0.005], [0.001, 0.003]]),
        np.array([[0.003] * 3 + [0.006] * 3, [0.002] * 6, [0.001] * 3 + [0.02] * 3]),
    ]
    bounds = effort_at_certified_errors(robots, team, configurations, times, trajectory, allowed)
    for bad, message in [
        (allowed[:1], r"allowed: one array per robot \(2\), got 1"),
        ([allowed[0], allowed[1][:, :3]], r"allowed\[1\] must have shape \(3, 2\) or \(3, 6\)"),
        ([allowed[0] * np.nan, allowed[1]], r"allowed\[0\]: error bounds must be finite and >= 0"),
        ([-allowed[0], allowed[1]], r"allowed\[0\]: error bounds must be finite and >= 0"),
    ]:
        with pytest.raises(ConfigurationError, match=message):
            effort_at_certified_errors(robots, team, configurations, times, trajectory, bad)
    rng = np.random.default_rng(3)
    for i, robot in enumerate(robots):
        law = ImpedanceLaw(team.D, team.K, team.c[i])
        for m, t in enumerate(times):
            terms = robot.update(configurations[i][m], rng.normal(size=robot.model.nv))
            R_o = trajectory.evaluate(float(t))[1]
            J_oi = grasp_jacobian(R_o @ team.grasps[i].translation)
            inv_M_o = team.object.inverse_inertia_world(R_o)
            held = [rng.normal(size=6) for _ in range(5)]  # xd_o, xd_d, xdd_d, f_int, bias_o
            tau_in = rng.normal(size=robot.model.nv)

            def torque(e, held=held, terms=terms, J_oi=J_oi, tau_in=tau_in, law=law, M=inv_M_o):
                xd_o, xd_d, xdd_d, f_int, bias_o = held
                U = law.task_wrench_offset(e, xd_o, xd_d, xdd_d, f_int, M,
                                           bias_o, terms.Lambda, J_oi, np.zeros(6),
                                           terms.mu + terms.p)  # fmt: skip
                return wrench_to_torque(terms, U, tau_in)

            base = torque(np.zeros(6))
            G = np.column_stack([torque(np.eye(6)[k]) - base for k in range(6)])
            box = allowed[i].shape[1] == 6
            for j in range(robot.model.nv):
                if box:
                    e = allowed[i][m] * np.sign(G[j])
                else:
                    e = np.zeros(6)
                    for g, sl in enumerate((slice(0, 3), slice(3, 6))):
                        norm = np.linalg.norm(G[j, sl])
                        e[sl] = allowed[i][m, g] * G[j, sl] / norm if norm > 0 else 0.0
                reached = abs(torque(e)[j] - base[j])
                assert reached == pytest.approx(bounds[i][m, j], rel=1e-9, abs=1e-12)
            for _ in range(50):
                if box:
                    e = allowed[i][m] * rng.uniform(-1, 1, 6)
                else:
                    e = rng.normal(size=6)
                    for g, sl in enumerate((slice(0, 3), slice(3, 6))):
                        e[sl] *= allowed[i][m, g] * rng.uniform() / np.linalg.norm(e[sl])
                assert np.all(np.abs(torque(e) - base) <= bounds[i][m] * (1 + 1e-9) + 1e-12)


def test_the_effort_bound_refuses_a_wide_funnel_and_certifies_the_default_one(tmp_path):
    """The effort bound is enforced by default. The youBots' 5 mm design with the paper's
    ``rho0 = 0.5`` is refused: the funnel lets the leader's tracking error reach centimetres at
    the start, whose stiffness torque is many times the base's limit; with ``effort_bound =
    false`` it designs and reports the bound above the limits. Without ``rho0`` the funnel
    starts at ``RHO0_FACTOR`` times the larger ``rho_inf``: the bound is under the limits,
    above the prediction at every joint and every instant, and the certificate names where
    it peaks."""
    text = ('scenario = "youbots-3d"\ndt = 0.001\ntracking_tolerance = 0.005\n'
            "convergence_time = 3.0\n")  # fmt: skip
    keys, cfg = read_spec(_spec(tmp_path, text + "rho0 = 0.5\n"))
    with pytest.raises(ConfigurationError, match=r"effort_bound: robot 0's joint leader/\S+ needs"
                       r" \d+(\.\d+)? of its limit at t = 0\.00 s with the errors the"
                       " certificate allows"):  # fmt: skip
        run_design(keys, cfg)
    keys, cfg = read_spec(_spec(tmp_path, text + "rho0 = 0.5\neffort_bound = false\n"))
    wide = run_design(keys, cfg).design.certificate["predicted"]
    assert wide["peak_effort_ratio"] <= 1.0 < wide["peak_effort_bound"]
    keys, cfg = read_spec(_spec(tmp_path, text))
    design = run_design(keys, cfg).design
    assert design.rho0 == pytest.approx(RHO0_FACTOR * design.rho_inf)
    p = design.certificate["predicted"]
    assert p["peak_effort_ratio"] < p["peak_effort_bound"] <= 1.0
    times, bounds = design.effort_bound_path
    _, ratios = design.effort_path
    assert all(np.all(b > r) for b, r in zip(bounds, ratios))
    at = p["peak_effort_bound_at"]
    assert at["joint"].startswith(("leader/", "follower/")[at["robot"]])
    assert p["peak_effort_bound"] == pytest.approx(
        max(p["peak_effort_bound_per_joint"][at["robot"]])
    )
    m = int(np.argmin(np.abs(times - at["t"])))
    assert bounds[at["robot"]][m].max() == pytest.approx(p["peak_effort_bound"])
    assert p["peak_effort_bound_after_convergence"] <= p["peak_effort_bound"]


def test_an_orientation_tolerance_that_binds_is_named_with_its_best_value(tmp_path):
    """A looser position and a tight orientation tolerance: the refusal names the orientation's
    key (it named tracking_tolerance) and its best achievable value in rad, which designs (at
    50 mm the run's torques exceed a limit there: the effort is refused, not the tolerance)."""
    keys, cfg = read_spec(
        _spec(
            tmp_path,
            """
scenario = "youbots-3d"
dt = 0.001
tracking_tolerance = 0.01
tracking_tolerance_orientation = 0.0005
convergence_time = 3.0
""",
        )
    )
    with pytest.raises(ConfigurationError, match=r"^tracking_tolerance_orientation: ") as err:
        run_design(keys, cfg)
    best = float(re.search(r"best achievable tolerance is about ([0-9.e-]+) rad", str(err.value))
                 .group(1))  # fmt: skip
    study = run_design(dataclasses.replace(keys, tracking_tolerance_orientation=best * 1.02), cfg)
    assert study.design.certificate["spec"]["tracking_tolerance_orientation"] == best * 1.02


@pytest.mark.filterwarnings("ignore:follower .* estimation error at its barrier")
@pytest.mark.parametrize(
    "name, tolerance, robust",
    [("two_arms_on_a_table.toml", 0.005, ""), ("mixed_team.toml", 0.01, ""),
     ("two_arms_on_a_table.toml", 0.012, "model_error = 0.02\nrisk = 0.5\nconfidence = 0.75\n")],
)  # fmt: skip
def test_a_team_file_is_designed_verified_and_its_designed_file_runs(
    tmp_path, name, tolerance, robust
):
    """``scenario = "team-file"``: the example teams (two fixed xArm 7; an xArm 7 and a panda on
    its base) designed from their team files, the task loop's slowest mode the closed-loop
    step's (the posture modes of the null space reported beside it), verified on both plants
    with no clipped joint, and team.toml the team file with the designed estimator, which
    ``simulate --team`` runs. With 2 % model error the two xArm 7 are certified at 12 mm (a lag
    computed on the start's loop alone refused anything under 155 mm: their hands turn from
    nearly free about their approach axes to held along the path) and a Monte-Carlo on
    held-out plants stays within the bounds; their hold's fast modes are fitted before the
    engines' rounding (MuJoCo's, fitted over 60 s, came out 0.6/s slow)."""
    from coopctrl.cli import main
    from coopctrl.scenarios.team_file import read_team_file

    spec = _spec(tmp_path, f'scenario = "team-file"\nteam_file = "{EXAMPLES / name}"\n'
                           f"dt = 0.001\ntracking_tolerance = {tolerance}\n"
                           "convergence_time = 3.0\n" + robust)  # fmt: skip
    out = tmp_path / "design"
    assert main(["design", "--spec", str(spec), "--out", str(out), "--verify", "--quiet"]) == 0
    cert = json.loads((out / "certificate.json").read_text())
    verified = json.loads((out / "verify.json").read_text())
    assert {p.name for p in out.iterdir()} == {
        "certificate.json", "team.toml", "certificate.png", "verify.json",
        *(["monte_carlo.json"] if robust else []),
    }  # fmt: skip
    if robust:
        mc = json.loads((out / "monte_carlo.json").read_text())
        assert mc["runs"] == 2 and mc["violations"] == [] and all(r["ok"] for r in mc["rows"])
    assert all(row["agree"] for row in cert["modes"]["oracle"])
    for row in cert["modes"]["oracle"]:  # the posture's s^2 + kd s + kp: s1 s2/(s1 + s2) = kp/kd
        assert row["self_motion"] is not None  # (on the exact model: a plant's inertia moves it)
        assert row["plant"] != "nominal" or -6.0 < row["self_motion"]["rate"] < -4.0
    for rows in verified.values():
        assert (
            all(r["within"] for r in rows.values()) and rows["saturated_samples"]["measured"] == 0
        )
    designed = read_team_file(out / "team.toml")
    assert designed.estimator["k"] == cert["estimator"]["k"][0]
    assert designed.estimator["rho_inf"] == (cert["estimator"]["rho_inf"][0],
                                             cert["estimator"]["rho_inf"][3])  # fmt: skip
    original = read_team_file(EXAMPLES / name)
    assert designed.settings(1).keys() >= {k for k in original.settings(1) if "estimator" not in k}
    assert main(["simulate", "--team", str(out / "team.toml"), "--duration", "2", "--out",
                 str(tmp_path / "run"), "--quiet"]) == 0  # fmt: skip


@pytest.mark.parametrize("dt, tolerance, convergence", [(0.001, 0.01, 2.0), (0.0005, 0.008, 3.0)])
def test_a_fast_hold_is_fitted_from_the_paths_end_without_its_offset(
    tmp_path, dt, tolerance, convergence
):
    """Two fixed xArm 7 whose loop decays at about -5/s. Fitted from two seconds after the
    path, their hold had decayed to 4e-10 m (10 mm in 2 s): the fit took a 5 s window, whose
    constant came out a mode at -4.4e-6/s on Pinocchio and -1.7e-6/s on MuJoCo; and to 6e-10 m
    (8 mm at 0.5 ms), where the engines' rounding kept the window open for 60 s and the fit
    made modes of it (-4.34 and -4.66/s against a certified -5.92/s). Both failed the
    verification. Fitted from the path's end, where the motion is 1e-4 m, with a mode that
    changes by a thousandth of itself over the window taken as the offset, both plants
    measure the certified mode."""
    team = EXAMPLES / "two_arms_on_a_table.toml"
    text = (f'scenario = "team-file"\nteam_file = "{team}"\ndt = {dt}\n'
            f"tracking_tolerance = {tolerance}\nconvergence_time = {convergence}\n")  # fmt: skip
    spec = _spec(tmp_path, text)
    keys, cfg = read_spec(spec)
    study = run_design(keys, cfg)
    certified = study.design.certificate["modes"]["slowest"]["rate"]
    study.verify()
    assert study.failures() == []
    for rows in study.verified.values():
        measured = rows["decay_rate"]["measured"]
        assert rows["decay_rate"]["within"] and abs(measured - certified) < 0.1, measured


def test_the_posture_modes_of_the_null_space_are_the_closed_forms_roots():
    """On the two fixed xArm 7 at their start, the closed-loop step's modes in the robots'
    self-motion are the posture task's: each pair of roots of ``s^2 + a kd s + a kp = 0`` (the
    closed chain scales the gains by ``a``, near 1) has ``s1 s2 / (s1 + s2) = -kp/kd`` whatever
    ``a``, and the task loop's slowest mode is the linearised loop's."""
    from coopctrl.design import DesignSpec, design_team
    from coopctrl.null_space import ObjectFollowingPosture
    from coopctrl.scenarios.team_file import read_team_file
    from coopctrl.sim.oracle import closed_chain_oracle

    team_file = read_team_file(EXAMPLES / "two_arms_on_a_table.toml")
    robots, team, q_start = team_file.offline_constants()
    seen = []

    def oracle(*args):
        step = closed_chain_oracle(*args)
        seen.append((step, args[2].model))
        return step

    spec = DesignSpec(dt=1e-3, tracking_tolerance=5e-3, convergence_time=3.0)
    design_team(robots, team, q_start, team_file.trajectory, spec, oracle=oracle)
    posture = ObjectFollowingPosture()
    for step, model in seen:
        task, self_motion = step.split_modes()
        assert abs(task[0].rate - model.rate) < 1e-3
        rates = sorted({round(m.rate, 4) for m in self_motion})  # one pair per robot, equal
        assert len(rates) == 2 and all(m.frequency == 0.0 for m in self_motion)
        s1, s2 = rates
        assert s1 * s2 / (s1 + s2) == pytest.approx(-posture.kp / posture.kd, rel=1e-3)
        assert (s1 + s2) == pytest.approx(-posture.kd, rel=0.02)


def test_a_path_through_a_singular_grasp_is_refused_at_design_time():
    """The design measures each robot's ``J M^-1 J^T`` along the path as its controller does
    (the reciprocal 1-norm condition number against ``singular_rcond``, below which the
    controller damps ``Lambda``): the certificate's smallest values are numpy's own
    ``1/cond(A, 1)`` of Pinocchio's CRBA and frame Jacobian at the path's configurations, and a
    robot whose threshold lies above its path's value is refused naming it and the time."""
    from coopctrl.design import DesignSpec, design_team, path_configurations
    from coopctrl.scenarios.team_file import read_team_file

    team_file = read_team_file(EXAMPLES / "two_arms_on_a_table.toml")
    robots, team, q_start = team_file.offline_constants()
    spec = DesignSpec(dt=1e-3, tracking_tolerance=5e-3, convergence_time=3.0)
    design = design_team(robots, team, q_start, team_file.trajectory, spec)
    measured = design.certificate["predicted"]["task_inertia_rcond_min"]
    times = np.arange(0.0, team_file.trajectory.end_time + 1.0 + 0.05, 0.05)
    configurations = path_configurations(robots, team.grasps, q_start, team_file.trajectory,
                                         times)  # fmt: skip
    for robot, qs, value in zip(robots, configurations, measured):
        model, data = robot.model, robot.model.createData()
        worst = np.inf
        for q in qs:
            M = pin.crba(model, data, q)
            M = np.triu(M) + np.triu(M, 1).T
            J = pin.computeFrameJacobian(model, data, q, robot.grasp_frame,
                                         pin.LOCAL_WORLD_ALIGNED)  # fmt: skip
            worst = min(worst, 1.0 / np.linalg.cond(J @ np.linalg.solve(M, J.T), 1))
        assert value == pytest.approx(worst, rel=1e-6)
        assert value > robot.singular_rcond
    robots[1].singular_rcond = 2.0 * measured[1]
    with pytest.raises(ConfigurationError, match=r"singular grasp: robot 1's J M\^-1 J\^T at t ="):
        design_team(robots, team, q_start, team_file.trajectory, spec)


def test_the_frozen_time_response_continues_each_hold_from_the_state_it_inherits():
    """The lag's response to a model-set plant's disturbance (``design._frozen_time_states``):
    with one hold it is that loop's ``reference_states`` under the disturbance; with two holds
    the first loop runs until the midpoint between them, then the second from the state it
    inherits: ``A_2^m z_s`` plus the second loop's response from rest to the rest of the
    disturbance (superposition, computed by the loop's own stepping)."""
    from coopctrl import RigidObject, grasp_jacobian
    from coopctrl.design import _frozen_time_states
    from coopctrl.loop import SampledLoop, hold_wrenches
    from coopctrl.sensing import loop_matrix, stable_filter_bound

    rng = np.random.default_rng(11)
    box = RigidObject.box(0.8, (0.3, 0.15, 0.1))
    J_ois = (grasp_jacobian(np.array([-0.15, 0, 0])), grasp_jacobian(np.array([0.15, 0, 0])))

    def loop(scale):
        Lambdas = []
        for _ in range(2):
            A = rng.normal(size=(6, 6))
            Lambdas.append(scale * (A @ A.T + 5.0 * np.eye(6)))
        M_o = np.diag([box.mass] * 3 + list(np.diag(box.inertia_body)))
        a = 0.5 * stable_filter_bound(loop_matrix(Lambdas, J_ois, np.linalg.inv(M_o)))
        x = SampledLoop(tuple(Lambdas), J_ois, M_o, np.array([0.5, 0.5]), np.full(6, 20.0),
                        np.full(6, 100.0), 1e-3, (1,), np.full(6, 0.01), np.full(2, a), 1,
                        hold_wrenches(J_ois, np.array([0.5, 0.5]), 0.8))  # fmt: skip
        assert x.radius(1.0) < 1.0
        return x

    first, second, dt, T = loop(1.0), loop(0.1), 1e-3, 600
    d = rng.normal(size=(T, 18))
    zero = np.zeros((T, 18))
    alone = _frozen_time_states([(0.0, first)], 1.0, d, dt)
    reference = first.reference_states(1.0, zero, d)
    assert np.abs(alone - reference).max() <= 1e-10 * np.abs(reference).max()
    both = _frozen_time_states([(0.0, first), (0.4, second)], 1.0, d, dt)
    n_s = 200  # the samples before the midpoint 0.2 s
    assert np.array_equal(both[:n_s], alone[:n_s])
    m = np.arange(1, T - n_s + 1)
    A_2 = second.matrix(1.0)
    free = np.array([np.linalg.matrix_power(A_2, int(j)) @ alone[n_s - 1] for j in m])
    forced = second.reference_states(1.0, zero[n_s:], d[n_s:])
    assert np.abs(both[n_s:] - free - forced).max() <= 1e-9 * np.abs(forced).max()
    assert not np.allclose(both[n_s:], alone[n_s:], rtol=1e-3)  # the second hold is another loop
