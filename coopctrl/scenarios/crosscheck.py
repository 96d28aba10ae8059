"""One scenario on both engines, side by side: the two-youBot runs (or a team file's team) on
Pinocchio's closed chain and on MuJoCo, the same controllers, configurations, seeds and sensors.

The table compares every metric of :func:`~coopctrl.sim.metrics.run_metrics` (relative
difference against the Pinocchio run; a team's worst follower and each robot's peak wrench);
the figure shows the differences over time of the box pose and of each robot's grasp wrench.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .. import _io
from ..sim.engines import ENGINES
from ._report import record_run, recording_name, write_foxglove_layout
from .team_file import TeamFile, run_team_file
from .youbots3d import Youbots3DConfig, Youbots3DRun, run_one

__all__ = ["COMPARED", "compared_values", "Crosscheck", "run_crosscheck"]

#: The metrics compared, with the relative agreement the engines are held to (None: reported
#: only): 1 %, orientation included (the weakest channel, about a milliradian).
COMPARED = {
    "max_abs_xi": 0.01,
    "estimation_error_final_position": 0.01,
    "tracking_error_final_position": 0.01,
    "peak_effort_ratio": 0.01,
    "peak_wrench_leader": 0.01,
    "peak_wrench_follower": 0.01,
    "estimation_error_final_orientation": 0.01,
    "tracking_error_final_orientation": 0.01,
    "constraint_error_max": None,
    "realtime_factor": None,
}


def compared_values(run) -> dict[str, tuple[float, float | None]]:
    """A run's compared metrics and their bars, ``{metric: (value, bar)}``: :data:`COMPARED`
    for the two youBots; for a team file's team (a
    :class:`~coopctrl.scenarios.teams.TeamRun`) the worst follower's ``max |e/rho|`` and final
    estimation errors, the team's tracking errors and peak effort, and each robot's peak wrench
    (``peak_wrench_<name>``), each at its :data:`COMPARED` bar."""
    m = run.metrics
    if "followers" not in m:  # the two youBots' metrics hold COMPARED's keys
        return {key: (m[key], bar) for key, bar in COMPARED.items()}
    per_follower = ("max_abs_xi", "estimation_error_final_position",
                    "estimation_error_final_orientation")  # fmt: skip
    worst = {key: max(f[key] for f in m["followers"]) for key in per_follower}
    out = {}
    for key, bar in COMPARED.items():
        if key.startswith("peak_wrench_"):
            continue
        out[key] = (worst[key] if key in worst else m[key], bar)
    for robot, peak in zip(m["robots"], m["peak_wrench"]):
        out[f"peak_wrench_{robot['name']}"] = (peak, COMPARED["peak_wrench_leader"])
    return out


@dataclass
class Crosscheck:
    """Both engines' runs of the scenario: ``runs[engine][name]`` (a team file's: one run,
    ``exact``)."""

    config: Youbots3DConfig | TeamFile
    runs: dict[str, dict]
    wall_time_s: float

    def rows(self) -> list[dict]:
        """One row per (run, metric): both values, the relative difference, the bar."""
        out = []
        pin_runs, mj_runs = self.runs["pinocchio"], self.runs["mujoco"]
        for name in pin_runs:
            theirs = compared_values(mj_runs[name])
            for key, (a, bar) in compared_values(pin_runs[name]).items():
                b = theirs[key][0]
                rel = abs(b - a) / abs(a) if a else float("inf") if b else 0.0
                out.append(
                    {
                        "run": name,
                        "metric": key,
                        "pinocchio": a,
                        "mujoco": b,
                        "relative_difference": rel,
                        "bar": bar,
                        "within_bar": None if bar is None else bool(rel <= bar),
                    }
                )
        return out

    def differences(self, name: str) -> dict[str, np.ndarray]:
        """Over time, MuJoCo minus Pinocchio for run ``name``: the box position [m] and
        rotation [rad] distances, and each robot's grasp-force distance [N]."""
        a, b = self.runs["pinocchio"][name].log, self.runs["mujoco"][name].log
        rot = np.array([np.linalg.norm(pin.log3(Ra @ Rb.T)) for Ra, Rb in zip(a.R_o, b.R_o)])
        return {
            "t": a.t,
            "position": np.linalg.norm(a.p_o - b.p_o, axis=1),
            "rotation": rot,
            "force": np.linalg.norm(a.wrench_true[:, :, :3] - b.wrench_true[:, :, :3], axis=2),
        }

    def summary_table(self) -> str:
        """The side-by-side table (Markdown)."""
        lines = [
            "| run | metric | pinocchio | mujoco | relative difference | bar |",
            "|---|---|---|---|---|---|",
        ]
        for r in self.rows():
            bar = (
                "-"
                if r["bar"] is None
                else f"{r['bar']:.0%} {'ok' if r['within_bar'] else 'MISSED'}"
            )
            lines.append(
                f"| {r['run']} | {r['metric']} | {r['pinocchio']:.4g} | {r['mujoco']:.4g} |"
                f" {r['relative_difference']:.2%} | {bar} |"
            )
        return "\n".join(lines)

    def write(self, out_dir: str | Path, record: int | None = None) -> list[Path]:
        """``crosscheck.json``, ``crosscheck.md`` and ``crosscheck.png`` into ``out_dir``; with
        ``record`` (every how many log rows) each run as ``<engine>-<run>.mcap``, the two
        engines' recordings of one run side by side."""
        from ..viz.figures import close_figure, crosscheck_figure

        out = Path(out_dir)
        config = (
            self.config.values
            if isinstance(self.config, TeamFile)
            else dataclasses.asdict(self.config)
        )
        summary = {
            "rows": self.rows(),
            "config": config,
            "wall_time_s": self.wall_time_s,
        }
        written = [
            _io.write_json(out / "crosscheck.json", summary),
            _io.write_text(out / "crosscheck.md", self.summary_table() + "\n"),
        ]
        if record is not None:
            for engine, runs in self.runs.items():
                for name, run in runs.items():
                    path = out / recording_name(f"{engine} {name}")
                    written.append(record_run(path, run, run.metrics, self.config, record))
            first = next(iter(self.runs["pinocchio"].values()))
            written.append(write_foxglove_layout(out, first.plant, getattr(first, "leader", 0)))
        fig = crosscheck_figure({name: self.differences(name) for name in self.runs["pinocchio"]})
        written.append(_io.write_figure(out / "crosscheck.png", fig))
        close_figure(fig)
        return written


def run_crosscheck(
    config: Youbots3DConfig | TeamFile | None = None, runs=("exact", "deviated"), progress=None
) -> Crosscheck:
    """Run the two-youBot scenario's ``runs`` on both engines, or a team file's team.

    Args:
        config: the settings (defaults when ``None``; every run logs at the same rate), or a
            team file (:func:`~coopctrl.scenarios.team_file.read_team_file`: its one run,
            ``exact``, the controllers' models the plant's).
        runs: which of the scenario's runs (not for a team file).
        progress: optional ``progress(label, fraction)``.
    """
    cfg = config or Youbots3DConfig()
    if isinstance(cfg, TeamFile):
        runs = ("exact",)
    start = time.perf_counter()
    out: dict[str, dict[str, Youbots3DRun]] = {}
    for engine in ENGINES:
        out[engine] = {}
        for name in runs:
            label = f"{engine} {name}"
            cb = None if progress is None else (lambda f, n=label: progress(n, f))
            if isinstance(cfg, TeamFile):
                out[engine][name] = run_team_file(cfg, engine, cb)
            else:
                out[engine][name] = run_one(cfg, name, cb, plant=engine)
    return Crosscheck(cfg, out, time.perf_counter() - start)
