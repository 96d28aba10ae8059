"""Control-rate timing of coopctrl, with the Pinocchio floor measured in the same run.

Times, per call after warm-up (median, p95, p99, max in microseconds): the task-space terms
(``MobileManipulator.update``), the estimator law, the internal forces (closed form, proxsuite QP
cold and warm), a full leader and a full follower step; the Pinocchio floor for the same robot and
state (``computeAllTerms`` + ``Lambda`` from Pinocchio's constraint Cholesky); the closed-chain
plant step and the real-time factor of the two-youBot 3-D simulation with both controllers at
1 kHz; the wall time of the whole ``paper-1d`` study; what a new process pays before its first
step (importing coopctrl against importing numpy and pinocchio, the first steps).

    .venv/bin/python benchmarks/bench_control.py [--quick] [--robot youbot] [--json PATH]
    .venv/bin/python benchmarks/bench_control.py --compare A.json B.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import machine, time_calls, time_interleaved, write_json
from bench_terms import pinocchio_floor

import coopctrl as cc
from coopctrl.grasp import InternalForceQP, grasp_matrix, internal_forces


def _team_for(robot_name: str):
    """Two robots of one kind holding a box (for timing the steps; not simulated)."""
    box = cc.RigidObject.box(0.8, (0.3, 0.15, 0.1))
    down = pin.exp3(np.array([0.0, np.pi - 0.4, 0.0]))
    grasps = [
        pin.SE3(down, np.array([-0.12, 0.0, 0.05])),
        pin.SE3(pin.exp3(np.array([0.0, 0.0, np.pi])) @ down, np.array([0.12, 0.0, 0.05])),
    ]
    team = cc.TeamConstants(box, grasps, D=20.0, K=100.0, c=[0.5, 0.5])
    start = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.12]))
    goal = pin.SE3(pin.exp3(np.array([0.0, 0.0, 0.4])), np.array([1.0, 0.3, 0.12]))
    path = cc.MinimumJerkSE3([start, goal], [40.0], 2.0)  # in motion over all timed steps
    rho = cc.ExponentialPerformance(0.5, [0.01] * 3 + [0.02] * 3, 1.0)
    leader = cc.LeaderController(
        cc.load_robot(robot_name, "l/"), team, 0, path, cc.ObjectFollowingPosture()
    )
    follower = cc.FollowerController(
        cc.load_robot(robot_name, "f/"),
        team,
        1,
        cc.PrescribedPerformanceEstimator(rho, 2.0, c=0.5),
        cc.ObjectFollowingPosture(),
    )
    return leader, follower


def _step_timer(ctrl, q, v, wrench):
    """One step per call on a clock advancing by 1 ms; the reading alternates by 1 uN, as a
    live sensor's does (a reading that never changes while the object moves is a stuck sensor,
    and the controller would be timed in its safe mode)."""
    clock = [3.0]
    readings = [wrench.copy(), wrench + 1e-6]

    def step():
        clock[0] += 1e-3
        ctrl.step(clock[0], q, v, readings[int(clock[0] * 1e3) & 1])

    return step


_FIRST_STEP = """
import json, sys, time
t0 = time.perf_counter()
import numpy as np
import coopctrl
t1 = time.perf_counter()
sys.path.insert(0, {here!r})
from bench_control import _team_for
leader, follower = _team_for({robot!r})
q, v, wrench = leader.robot.q_home.copy(), np.zeros(leader.robot.nv), np.zeros(6)
leader.step(0.0, q, v, wrench)
follower.step(0.0, q, v, wrench)
t2 = time.perf_counter()
print(json.dumps({{"import_s": t1 - t0, "first_steps_s": t2 - t1}}))
"""
_BASE_IMPORT = """
import json, time
t0 = time.perf_counter()
import numpy, pinocchio
print(json.dumps({"import_s": time.perf_counter() - t0}))
"""


def startup(robot_name: str) -> dict:
    """What a new process pays before its first step (medians of five processes): importing
    coopctrl (and, for scale, numpy and pinocchio alone), then building a leader and a follower
    and stepping each once (nothing compiles at first use: the core is built at installation).
    Python's bytecode cache is on, as in a user's environment (``PYTHONDONTWRITEBYTECODE``
    unset; a first process writes it), so the import times modules, not their compilation."""
    import os
    import subprocess

    code = _FIRST_STEP.format(here=str(Path(__file__).resolve().parent), robot=robot_name)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}

    def run(source: str) -> dict:
        out = subprocess.run([sys.executable, "-c", source], capture_output=True, text=True,
                             check=True, env=env)  # fmt: skip
        return json.loads(out.stdout.strip().splitlines()[-1])

    run(code)  # writes the bytecode cache
    runs = [run(code) for _ in range(5)]
    base = float(np.median([run(_BASE_IMPORT)["import_s"] for _ in range(5)]))
    imported = float(np.median([r["import_s"] for r in runs]))
    return {
        "import_s": imported,
        "import_numpy_pinocchio_s": base,
        "import_over_numpy_pinocchio": imported / base,
        "first_steps_s": float(np.median([r["first_steps_s"] for r in runs])),
    }


def bench(robot_name: str, quick: bool) -> dict:
    n = 2000 if quick else 20000
    robot = cc.load_robot(robot_name)
    q = robot.q_home.copy()
    v = np.random.default_rng(0).uniform(-0.3, 0.3, robot.nv)
    result = {"robot": robot_name, **machine(), "quick": quick}

    perf = cc.ExponentialPerformance(0.5, [0.01] * 3 + [0.02] * 3, 1.0)
    est = cc.PrescribedPerformanceEstimator(perf, 2.0, c=0.5)
    err, xd = np.full(6, 0.002), np.full(6, 0.05)
    result["estimator_us"] = time_calls(lambda: est.rates(2.0, err, xd, None), n)

    G = grasp_matrix([[0.12, 0.0, 0.05], [-0.12, 0.0, 0.05]])
    F_hat = np.random.default_rng(1).normal(size=12)
    qp = InternalForceQP(2)
    qp.solve(G, F_hat, -5.0, 5.0)
    result["internal_forces_us"] = {
        "closed_form": time_calls(lambda: internal_forces(G, F_hat), n),
        "qp_cold": time_calls(
            lambda: InternalForceQP(2).solve(G, F_hat, -5.0, 5.0), max(200, n // 20)
        ),
        "qp_warm": time_calls(lambda: qp.solve(G, F_hat, -5.0, 5.0), max(500, n // 5)),
    }

    # the floor, the terms and the steps in alternating rounds: their ratios are the targets
    leader, follower = _team_for(robot_name)
    wrench = np.array([0.0, 0.0, -3.9, 0.0, 0.4, 0.0])
    q_l, v_l = leader.robot.q_home.copy(), v.copy()
    # the follower still: with a moving object frozen in place its estimate would run off to
    # the barrier (the cost is the same, the warning is not)
    timed = time_interleaved(
        {
            "floor": pinocchio_floor(robot, q, v),
            "terms": lambda: robot.update(q, v),
            "leader": _step_timer(leader, q_l, v_l, wrench),
            "follower": _step_timer(follower, q_l, np.zeros_like(v_l), wrench),
        },
        n,
    )
    for ctrl in (leader, follower):  # timed on the regular path, not the safe mode's
        if ctrl.faults.safe_mode or ctrl.faults.replaced:
            raise RuntimeError(f"the timed {type(ctrl).__name__} saw faults: {ctrl.faults}")
    result["floor_us"], result["terms_us"] = timed["floor"], timed["terms"]
    result["controller_step_us"] = {"leader": timed["leader"], "follower": timed["follower"]}
    for role in ("leader", "follower"):
        result[f"{role}_over_floor"] = (
            result["controller_step_us"][role]["median"] / result["floor_us"]["median"]
        )

    # the two-youBot closed loop at 1 kHz (always the youBots: it is the paper's Fig. 10)
    from coopctrl.scenarios.youbots3d import Youbots3DConfig, build
    from coopctrl.sim.runner import run_closed_chain

    duration = 2.0 if quick else 10.0
    cfg = Youbots3DConfig(duration=duration)
    warm = build(cfg, "exact")  # first calls load compiled code: that is in "startup"
    run_closed_chain(warm.plant, warm.controllers, 0.2, warm.sensors)
    setup = build(cfg, "exact")
    plant = setup.plant
    log = run_closed_chain(
        plant, setup.controllers, duration, setup.sensors, record_every=cfg.log_every
    )
    result["realtime_factor"] = duration / log.wall_time_s
    # a simulated millisecond (plant + both controllers), in microseconds and in floors
    result["sim_ms_us"] = 1e6 * log.wall_time_s / (duration / 1e-3)
    result["sim_ms_over_floor"] = result["sim_ms_us"] / result["floor_us"]["median"]

    # one plant step per engine, timed in alternating rounds (same state, the still hold's
    # torques, held): the Pinocchio closed chain and, when installed, MuJoCo
    steps = {}
    for engine in ("pinocchio", "mujoco"):
        try:
            still = build(Youbots3DConfig(hold=100.0), "exact", plant=engine)
        except cc.CoopCtrlError:  # mujoco not installed: the extra is optional
            continue
        F = still.plant.last_wrenches
        taus = [c.step(0.0, *still.plant.robot_state(i), F[i])
                for i, c in enumerate(still.controllers)]  # fmt: skip
        steps[engine] = lambda p=still.plant, t=taus: p.step(t)
    timed_steps = time_interleaved(steps, max(500, n // 10))
    result["sim_step_us"] = timed_steps["pinocchio"]
    if "mujoco" in timed_steps:
        result["mujoco_step_us"] = timed_steps["mujoco"]
        result["mujoco_over_pinocchio_step"] = (
            timed_steps["mujoco"]["median"] / timed_steps["pinocchio"]["median"]
        )

    from coopctrl.scenarios.paper1d import Paper1DConfig, run_paper_1d

    start = time.perf_counter()
    run_paper_1d(Paper1DConfig(duration=5.0) if quick else Paper1DConfig())
    result["paper_1d_s"] = time.perf_counter() - start
    result["paper_1d_duration_s"] = 5.0 if quick else 20.0
    result["startup"] = startup(robot_name)
    result["bars"] = bars(result)
    return result


#: The targets of the step-speed work: (quantity, bar, unit); ratios are to the floor.
BARS = (
    ("leader_over_floor", 1.2, "x floor"),
    ("follower_over_floor", 1.3, "x floor"),
    ("sim_ms_over_floor", 5.0, "x floor"),
    ("first_steps_s", 1.0, "s"),
    ("import_over_numpy_pinocchio", 1.5, "x import numpy, pinocchio"),
)


def bars(result: dict) -> dict:
    """Each target with the measured value and whether it is met."""
    values = {**result, **result["startup"]}
    return {key: {"bar": bar, "unit": unit, "value": values[key], "met": values[key] <= bar}
            for key, bar, unit in BARS}  # fmt: skip


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[key] = float(v)
    return out


def compare(a_path: Path, b_path: Path) -> int:
    """Print B/A for every number the two runs share."""
    a = _flatten(json.loads(a_path.read_text()))
    b = _flatten(json.loads(b_path.read_text()))
    print(f"{'quantity':<44}{'A':>12}{'B':>12}{'B/A':>8}")
    for key in sorted(set(a) & set(b)):
        if key.endswith(".n") or a[key] == 0:
            continue
        print(f"{key:<44}{a[key]:12.4g}{b[key]:12.4g}{b[key] / a[key]:8.2f}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", choices=cc.ROBOT_NAMES, default="youbot")
    parser.add_argument("--quick", action="store_true", help="fewer calls: under a minute")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"),
                        help="print the ratios of two saved runs and exit")  # fmt: skip
    args = parser.parse_args(argv)
    if args.compare:
        return compare(*args.compare)
    result = bench(args.robot, args.quick)
    for key in ("floor_us", "terms_us", "estimator_us", "sim_step_us"):
        s = result[key]
        print(f"{key:<22} median {s['median']:8.2f} us  p95 {s['p95']:8.2f}  p99 {s['p99']:8.2f}")
    for key, s in result["internal_forces_us"].items():
        print(f"internal forces {key:<6} median {s['median']:8.2f} us  p95 {s['p95']:8.2f}")
    for key, s in result["controller_step_us"].items():
        print(f"{key} step{'':<13} median {s['median']:8.2f} us  p95 {s['p95']:8.2f}"
              f"  ({result[key + '_over_floor']:.2f} x floor)")  # fmt: skip
    print(
        f"realtime factor (two youBots, 1 kHz) {result['realtime_factor']:.2f}; a simulated"
        f" ms {result['sim_ms_us']:.1f} us = {result['sim_ms_over_floor']:.1f} x floor"
    )
    print(f"paper-1d ({result['paper_1d_duration_s']:g} s runs) {result['paper_1d_s']:.2f} s")
    s = result["startup"]
    print(f"new process: import {s['import_s']:.2f} s ({s['import_over_numpy_pinocchio']:.2f} x"
          f" numpy and pinocchio's {s['import_numpy_pinocchio_s']:.2f} s), building + stepping a"
          f" leader and a follower {s['first_steps_s']:.2f} s")  # fmt: skip
    for key, b in result["bars"].items():
        print(f"bar {key:<22} {b['value']:8.3g} <= {b['bar']:g} {b['unit']}:"
              f" {'met' if b['met'] else 'NOT met'}")  # fmt: skip
    if args.json:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
