"""How rigid must a grasp be? The two-youBot scenario on MuJoCo with welds from MuJoCo's default
(compliant) to its most rigid.

The paper assumes rigid grasps: each robot infers the object's pose and velocity from its own
gripper through the constant grasp transform (5)-(6). A compliant grasp breaks that premise by
its deflection, and the implicit communication reads the deflection as object motion. For each
weld the study reports the tracking and estimation errors, the largest grasp deflection, the
distance between the true box and where the follower's own gripper puts it, and the load
share the follower carries during the still hold.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .. import _io
from ..sim.mujoco_plant import GraspCompliance
from ._report import record_run, recording_name, write_foxglove_layout
from .youbots3d import Youbots3DConfig, Youbots3DRun, run_one

__all__ = ["WELDS", "ComplianceStudy", "run_compliance_study"]

#: The welds studied, from MuJoCo's default to its most rigid.
WELDS = {
    "mujoco default": GraspCompliance.mujoco_default(),
    "tc 20 ms": GraspCompliance(0.02),
    "tc 10 ms": GraspCompliance(0.01),
    "tc 5 ms": GraspCompliance(0.005),
    "tc 2 ms (most rigid)": GraspCompliance(0.002),
}


def _follower_view_error(run: Youbots3DRun) -> tuple[float, float]:
    """Largest distance between the true box and where the follower's own gripper puts it
    (``T_f T_of^-1``, (5)): position [m], rotation [rad]."""
    robot, grasp, log = run.plant.robots[1], run.plant.grasps[1], run.log
    data = robot.model.createData()
    start = log.nq_robots[0]
    worst_p = worst_r = 0.0
    for k in range(log.t.size):
        pin.framesForwardKinematics(robot.model, data, log.q[k, start : start + robot.nq])
        seen = data.oMf[robot.grasp_frame] * grasp.inverse()
        worst_p = max(worst_p, float(np.linalg.norm(seen.translation - log.p_o[k])))
        worst_r = max(worst_r, float(np.linalg.norm(pin.log3(seen.rotation @ log.R_o[k].T))))
    return worst_p, worst_r


def _row(name: str, weld: GraspCompliance, run: Youbots3DRun, cfg: Youbots3DConfig) -> dict:
    log, m = run.log, run.metrics
    hold = log.t < cfg.hold
    Fz = log.wrench_true[hold, :, 2]
    share = float(np.mean(Fz[:, 1] / Fz.sum(axis=1)))
    view_p, view_r = _follower_view_error(run)
    return {
        "weld": name,
        "timeconst_s": weld.timeconst,
        "impedance": weld.impedance,
        "natural_frequency_rad_s": weld.natural_frequency(),
        "stiffness_N_per_m": weld.stiffness(0.5 * cfg.box_mass),
        "grasp_error_max_m": m["constraint_error_max"],
        "tracking_error_final_position_m": m["tracking_error_final_position"],
        "tracking_error_final_orientation_rad": m["tracking_error_final_orientation"],
        "estimation_error_final_position_m": m["estimation_error_final_position"],
        "estimation_error_final_orientation_rad": m["estimation_error_final_orientation"],
        "max_abs_xi": m["max_abs_xi"],
        "follower_view_error_max_position_m": view_p,
        "follower_view_error_max_orientation_rad": view_r,
        "follower_load_share": share,
        "follower_load_share_commanded": cfg.c_follower,
    }


@dataclass
class ComplianceStudy:
    """One exact run per weld of :data:`WELDS`."""

    config: Youbots3DConfig
    rows: list[dict]
    wall_time_s: float
    runs: dict = dataclasses.field(default_factory=dict)  # weld -> its run

    def summary_table(self) -> str:
        """The table of the study (Markdown)."""
        lines = [
            "| weld | stiffness [N/m] | grasp deflection max [m] | follower's view of the box,"
            " error max [m] / [rad] | tracking final [m] / [rad] | estimation final [m] / [rad]"
            " | follower load share |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in self.rows:
            lines.append(
                f"| {r['weld']} | {r['stiffness_N_per_m']:.3g} | {r['grasp_error_max_m']:.2g} |"
                f" {r['follower_view_error_max_position_m']:.2g} /"
                f" {r['follower_view_error_max_orientation_rad']:.2g} |"
                f" {r['tracking_error_final_position_m']:.2g} /"
                f" {r['tracking_error_final_orientation_rad']:.2g} |"
                f" {r['estimation_error_final_position_m']:.2g} /"
                f" {r['estimation_error_final_orientation_rad']:.2g} |"
                f" {r['follower_load_share']:.4f} |"
            )
        return "\n".join(lines)

    def write(self, out_dir: str | Path, record: int | None = None) -> list[Path]:
        """``compliance.json``, ``compliance.md`` and ``compliance.png`` into ``out_dir``; with
        ``record`` (every how many log rows) each weld's run as a recording."""
        from ..viz.figures import close_figure, compliance_figure

        out = Path(out_dir)
        summary = {
            "rows": self.rows,
            "config": dataclasses.asdict(self.config),
            "wall_time_s": self.wall_time_s,
        }
        written = [
            _io.write_json(out / "compliance.json", summary),
            _io.write_text(out / "compliance.md", self.summary_table() + "\n"),
        ]
        if record is not None:
            for (name, run), row in zip(self.runs.items(), self.rows):
                path = out / recording_name(name)
                written.append(record_run(path, run, row, self.config, record))
            written.append(write_foxglove_layout(out, next(iter(self.runs.values())).plant))
        fig = compliance_figure(self.rows)
        written.append(_io.write_figure(out / "compliance.png", fig))
        close_figure(fig)
        return written


def run_compliance_study(
    config: Youbots3DConfig | None = None, welds: dict | None = None, progress=None
) -> ComplianceStudy:
    """Run the exact two-youBot run on MuJoCo once per weld.

    Args:
        config: the settings (defaults when ``None``).
        welds: ``{label: GraspCompliance}``; default :data:`WELDS`.
        progress: optional ``progress(label, fraction)``.
    """
    cfg = config or Youbots3DConfig()
    start = time.perf_counter()
    rows, runs = [], {}
    for name, weld in (welds or WELDS).items():
        cb = None if progress is None else (lambda f, n=name: progress(n, f))
        runs[name] = run = run_one(cfg, "exact", cb, plant="mujoco", compliance=weld)
        rows.append(_row(name, weld, run, cfg))
    return ComplianceStudy(cfg, rows, time.perf_counter() - start, runs)
