"""Write the README's timing table from saved benchmark JSON (between its bench markers).

.venv/bin/python benchmarks/report.py results/bench_control.json [results/bench_scaling.json]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

START, END = "<!-- bench:start -->", "<!-- bench:end -->"


def table(control: dict, scaling: dict | None) -> str:
    floor = control["floor_us"]["median"]
    rows = [
        f"Measured by `benchmarks/bench_control.py{' --quick' if control.get('quick') else ''}`"
        f" on {control['cpu']} ({control['cores']} cores; its Pinocchio floor"
        f" {floor:.1f} us: scale the timings by yours), robot `{control['robot']}`;"
        " microseconds per call after warm-up.",
        "",
        "| quantity | median [us] | p95 [us] | / Pinocchio floor |",
        "|---|---|---|---|",
        f"| Pinocchio floor (computeAllTerms + Lambda by Cholesky) | {floor:.1f} |"
        f" {control['floor_us']['p95']:.1f} | 1.00 |",
    ]

    def row(label, s):
        rows.append(f"| {label} | {s['median']:.1f} | {s['p95']:.1f} | {s['median'] / floor:.2f} |")

    row("task-space terms `update` (8)", control["terms_us"])
    row("estimator (22)-(23), six axes", control["estimator_us"])
    for key, label in (("closed_form", "closed form"), ("qp_cold", "QP cold"),
                       ("qp_warm", "QP warm")):  # fmt: skip
        row(f"internal forces, {label}", control["internal_forces_us"][key])
    row("leader step", control["controller_step_us"]["leader"])
    row("follower step", control["controller_step_us"]["follower"])
    row("closed-chain plant step (two youBots + box), Pinocchio", control["sim_step_us"])
    if "mujoco_step_us" in control:
        row("the same plant step, MuJoCo (welds)", control["mujoco_step_us"])
    rows += [
        "",
        f"Two-youBot 3-D simulation with both controllers at 1 kHz: "
        f"**{control['realtime_factor']:.1f} x real time**"
        + (
            f"; a simulated millisecond (plant and both controllers) costs"
            f" {control['sim_ms_us']:.0f} us = **{control['sim_ms_over_floor']:.1f} x the floor**"
            if "sim_ms_us" in control
            else ""
        )
        + f". The `paper-1d` study "
        f"({control.get('paper_1d_duration_s', 20):g} s runs): {control['paper_1d_s']:.2f} s.",
    ]
    if "startup" in control:
        s = control["startup"]
        rows += [
            "",
            f"A new process: `import coopctrl` {s['import_s']:.2f} s"
            f" ({s['import_over_numpy_pinocchio']:.2f} x `import numpy, pinocchio`,"
            f" {s['import_numpy_pinocchio_s']:.2f} s); building a leader and a follower and"
            f" stepping each once {s['first_steps_s']:.2f} s (nothing compiles at first use).",
        ]
    if "bars" in control:
        rows += ["", "| target | bar | measured | met |", "|---|---|---|---|"]
        labels = {"leader_over_floor": "leader step / floor",
                  "follower_over_floor": "follower step / floor",
                  "sim_ms_over_floor": "a simulated ms (two youBots) / floor",
                  "first_steps_s": "first steps of a new process [s]",
                  "import_over_numpy_pinocchio":
                      "`import coopctrl` / `import numpy, pinocchio`"}  # fmt: skip
        for key, b in control["bars"].items():
            rows.append(f"| {labels.get(key, key)} | <= {b['bar']:g} | {b['value']:.3g} |"
                        f" {'yes' if b['met'] else 'no'} |")  # fmt: skip
    if scaling:
        rows += ["", "Per-robot cost against the team size (`benchmarks/bench_scaling.py`):", "",
                 "| arm | robots | leader step [us] | follower step [us] | plant step [us] |",
                 "|---|---|---|---|---|"]  # fmt: skip
        for r in scaling["rows"]:
            rows.append(f"| {r['arm']} | {r['robots']} | {r['leader_step_us']:.1f} |"
                        f" {r['follower_step_us']:.1f} | {r['plant_step_us']:.1f} |")  # fmt: skip
        growth = scaling["follower_growth_first_to_last"]
        growth = ", ".join(f"{arm} {100 * g:+.1f} %" for arm, g in growth.items())
        rows += ["", f"Follower step from the smallest to the largest team: {growth}."]
    return "\n".join(rows)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print(__doc__.strip())
        return 2
    control = json.loads(Path(argv[0]).read_text())
    scaling = json.loads(Path(argv[1]).read_text()) if len(argv) > 1 else None
    readme = Path(__file__).resolve().parent.parent / "docs" / "speed.md"
    text = readme.read_text()
    if START not in text or END not in text:
        print(f"docs/speed.md has no {START} ... {END} section", file=sys.stderr)
        return 1
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    readme.write_text(f"{head}{START}\n{table(control, scaling)}\n{END}{tail}")
    print(f"updated {readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
