"""Time ``MobileManipulator.update`` (the task-space terms (8)) against the Pinocchio floor.

The floor, measured in the same run on the same robot and state: ``computeAllTerms`` plus the
operational-space inertia from Pinocchio's constraint Cholesky (crba included), the cheapest way
Pinocchio itself offers to get ``Lambda``.

    .venv/bin/python benchmarks/bench_terms.py [--robot youbot] [--json results/bench_terms.json]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import machine, time_calls, write_json

from coopctrl import ROBOT_NAMES, load_robot


def pinocchio_floor(robot, q, v):
    """A callable doing computeAllTerms + Lambda via Pinocchio's Cholesky at the grasp frame."""
    model, data = robot.model, robot.model.createData()
    frame = model.frames[robot.grasp_frame]
    cm = pin.RigidConstraintModel(
        pin.ContactType.CONTACT_6D, model, frame.parentJoint, frame.placement, pin.LOCAL
    )
    cms = pin.StdVec_RigidConstraintModel()
    cms.append(cm)
    cds = pin.StdVec_RigidConstraintData()
    cds.append(cm.createData())
    chol = pin.ContactCholeskyDecomposition(model, data, cms, cds)

    def floor():
        pin.computeAllTerms(model, data, q, v)
        cm.calc(model, data, cds[0])  # without it the factorisation is silently wrong
        chol.compute(model, data, cms, cds, 1e-12)
        return chol.getOperationalSpaceInertiaMatrix()

    return floor


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", choices=ROBOT_NAMES, default="youbot")
    parser.add_argument("--n", type=int, default=20000, help="timed calls per measurement")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args(argv)

    robot = load_robot(args.robot)
    q = robot.q_home.copy()
    v = np.random.default_rng(0).uniform(-0.5, 0.5, robot.nv)
    floor = pinocchio_floor(robot, q, v)
    result = {
        "robot": args.robot,
        **machine(),
        "floor_us": time_calls(floor, args.n),
        "terms_us": time_calls(lambda: robot.update(q, v), args.n),
    }
    result["terms_over_floor"] = result["terms_us"]["median"] / result["floor_us"]["median"]
    for key in ("floor_us", "terms_us"):
        s = result[key]
        print(f"{key:<10} median {s['median']:6.2f} us  p95 {s['p95']:6.2f}  p99 {s['p99']:6.2f}")
    print(f"update / floor = {result['terms_over_floor']:.2f}")
    if args.json:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
