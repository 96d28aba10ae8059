"""Per-robot controller cost and plant step cost against the team size and the arm.

Decentralization claim: a robot's controller does the same work whatever the team size, so its
cost must stay flat from 2 to 8 robots; the plant (one Pinocchio model with N constraints) grows.

    .venv/bin/python benchmarks/bench_scaling.py [--quick] [--json PATH]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import machine, time_calls, write_json

from coopctrl.scenarios.teams import TeamConfig, build_team


def bench(arms, sizes, n_calls: int) -> dict:
    rows = []
    for arm in arms:
        for n in sizes:
            # k within every team's sampled edge (two youBots on this ring: 0.12; timing only);
            # a box each team can hold at the start (youBots: 0.5 kg payload per arm)
            mass = 0.3 if arm == "youbot" else 0.5 * n
            cfg = TeamConfig(box_size=0.25 * n + 0.3, box_mass=mass, k=0.1)
            plant, controllers, _, _ = build_team([arm] * n, cfg)
            costs = []
            wrenches = np.zeros((n, 6))
            for i, ctrl in enumerate(controllers):
                q, v = plant.robot_state(i)

                def step(ctrl=ctrl, q=q, v=v, F=wrenches[i], clock=[3.0]):  # noqa: B006
                    clock[0] += 1e-3
                    ctrl.step(clock[0], q, v, F)

                step()  # first step: the follower's estimate starts
                costs.append(time_calls(step, n_calls, warmup=200)["median"])
            state = (plant.q.copy(), plant.v.copy())
            zero = [np.zeros(r.nv) for r in plant.robots]

            def plant_step(plant=plant, state=state, zero=zero):
                plant.set_state(*state)
                plant.step(zero)

            rows.append(
                {
                    "arm": arm,
                    "robots": n,
                    "controller_step_us_per_robot": float(np.mean(costs)),
                    "leader_step_us": float(costs[0]),
                    "follower_step_us": float(np.mean(costs[1:])),
                    "plant_step_us": time_calls(plant_step, n_calls, warmup=100)["median"],
                }
            )
            r = rows[-1]
            print(f"{arm:<7} N={n}  leader {r['leader_step_us']:6.1f} us  follower "
                  f"{r['follower_step_us']:6.1f} us (mean of {n - 1})  plant "
                  f"{r['plant_step_us']:7.1f} us")  # fmt: skip
    growth = {}
    for arm in arms:
        per = [r["follower_step_us"] for r in rows if r["arm"] == arm]
        growth[arm] = per[-1] / per[0] - 1.0
    # the mean over the robots grows with N only because followers (which also run the
    # estimator) outnumber the leader more and more: compare role by role
    return {**machine(), "rows": rows, "follower_growth_first_to_last": growth}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer sizes and calls")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    sizes = (2, 4, 8) if args.quick else (2, 3, 4, 5, 6, 7, 8)
    result = bench(("ur5", "panda", "youbot"), sizes, 300 if args.quick else 2000)
    for arm, g in result["follower_growth_first_to_last"].items():
        print(f"{arm}: follower step cost from N = {sizes[0]} to {sizes[-1]}: {100 * g:+.1f} %")
    if args.json:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
