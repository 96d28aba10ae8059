"""Record the control core's signals (tests/test_recorded.py compares them with the file the
numba kernels recorded): ``python tests/data/record.py OUT.npz``."""

from __future__ import annotations

import sys

import numpy as np

from coopctrl.scenarios.paper1d import Paper1DConfig, run_paper_1d
from coopctrl.scenarios.teams import TeamConfig, run_heterogeneous, run_team
from coopctrl.scenarios.youbots3d import Youbots3DConfig, run_one


def main(path) -> None:
    """Run the recorded scenarios and write their signals into ``path``."""
    SHORT = {"duration": 2.0, "hold": 0.5, "segment": 1.5, "travel_x": 0.3, "travel_y": 0.1}
    out = {}

    def log_signals(prefix, log):
        out[prefix + "q"] = log.q
        out[prefix + "p_o"] = log.p_o
        out[prefix + "wrench_true"] = log.wrench_true
        out[prefix + "errors"] = log.errors
        out[prefix + "xi"] = log.xi
        for i, tau in enumerate(log.tau):
            out[prefix + f"tau{i}"] = tau

    for name in ("exact", "ideal", "deviated"):
        run = run_one(Youbots3DConfig(**SHORT), name)
        log_signals(f"youbots_{name}_", run.log)
    run = run_one(Youbots3DConfig(**{**SHORT, "duration": 0.5}), "exact", plant="mujoco")
    log_signals("youbots_mujoco_", run.log)
    team = run_heterogeneous(TeamConfig(duration=1.0, hold=0.3, segment=1.0))
    log_signals("heterogeneous_", team.log)
    team = run_team(3, TeamConfig(duration=0.5, hold=0.2, segment=1.0))
    log_signals("team3_", team.log)
    study = run_paper_1d(Paper1DConfig(duration=3.0), workers=1)
    for name, r in study.runs.items():
        out[f"paper1d_{name}_e"] = r.e
        out[f"paper1d_{name}_rho"] = r.rho
        for key in ("x_o", "x_ref", "U", "F"):
            out[f"paper1d_{name}_{key}"] = getattr(r.result, key)
    np.savez_compressed(path, **{k: v[::10] for k, v in out.items()})  # every 10th row


if __name__ == "__main__":
    main(sys.argv[1])
