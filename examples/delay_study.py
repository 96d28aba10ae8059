"""Readings 1 to 5 ms old: the two youBots with each controller's filter designed for its delay.

Each controller is told the age of its wrist reading (``delay``, in samples) and designs its
low-pass for the force loop read that late (``coopctrl.sensing.stable_filter_bound``); the
runner feeds it readings that old. The slower filter lags the impedance loop and lowers the
edge of the estimator gain (the follower's sampled loop, ``FollowerController.sampled_loop``:
k = 3.64, 1.45, 0.70, 0.43, 0.32 for 1-5 ms, the static load included); the default k = 2 is
refused from 2 ms on, so each run uses k = min(2, 0.85 of its edge). The runs that still fail
stop with their reason.
Writes ``results/delay_study.png`` (``docs/figures/`` has a copy); run by the tests.
"""

import dataclasses
import re
import sys
import warnings
from pathlib import Path

import numpy as np

from coopctrl import CoopCtrlError
from coopctrl.scenarios.youbots3d import Youbots3DConfig, build, follower_sampled_loop
from coopctrl.sim import DivergenceLimits, run_closed_chain
from coopctrl.sim.metrics import estimation_errors

base = Youbots3DConfig()
logs = {}
for delay in range(1, 6):
    edge = follower_sampled_loop(base, delay).gain_edge(np.ones(6))
    cfg = dataclasses.replace(base, k=min(base.k, 0.85 * edge))
    setup = build(cfg, "exact", delay=delay)
    loose = DivergenceLimits(grasp_error=0.05, pose_error=1.0)  # let it show what happens
    with warnings.catch_warnings():  # the late runs meet the estimator's barrier: expected
        warnings.simplefilter("ignore", UserWarning)
        try:
            log = run_closed_chain(setup.plant, setup.controllers, cfg.duration, setup.sensors,
                                   delays=[delay, delay], record_every=cfg.log_every,
                                   limits=loose)  # fmt: skip
            ended = None
        except CoopCtrlError as exc:  # the study reports where a delay fails, with its log
            log, ended = getattr(exc, "partial_log", None), str(exc)
    alpha = setup.controllers[0].wrench_filter.alpha
    logs[delay] = (log, ended, alpha, cfg.k, setup.trajectory)
    head = f"{delay} ms: alpha {alpha:.4f}, k {cfg.k:.3g} (edge {edge:.3g})"
    if ended is None:
        track = np.linalg.norm(log.errors[:, 0, :3], axis=1)
        tail = track[3 * track.size // 4 :].max()
        print(f"{head}, tracking error final {tail * 1e3:.2f} mm")
    else:
        print(f"{head}, {ended}")

assert logs[1][1] is None and logs[2][1] is None  # 1 and 2 ms run through

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), constrained_layout=True)
fig.suptitle("Two youBots, readings d ms old, filters designed for d")
for delay, (log, ended, alpha, k, trajectory) in logs.items():
    stopped = re.search(r"t = ([0-9.]+) s", ended or "")
    label = f"d = {delay} ms (a = {alpha:.3f}, k = {k:.2f})" + (
        f", diverged: stopped at {float(stopped.group(1)):.1f} s" if stopped else ""
    )
    if log is None:
        axes[0].plot([], [], label=label)
        continue
    axes[0].semilogy(log.t, np.linalg.norm(log.errors[:, 0, :3], axis=1) + 1e-9, label=label)
    estimation = estimation_errors(log, trajectory, 1)[:, :3]  # x_dl - x_df
    axes[1].semilogy(log.t, np.linalg.norm(estimation, axis=1) + 1e-9, label=label)
axes[0].set(xlabel="t [s]", ylabel="||p_o - p_dl|| [m]", title="tracking error (leader)")
axes[1].set(xlabel="t [s]", ylabel="||p_dl - p_df|| [m]", title="estimation error (follower)")
for ax in axes:
    ax.grid(True, which="both", alpha=0.3)
axes[0].legend(fontsize=8)
out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("results/delay_study.png")
out.parent.mkdir(parents=True, exist_ok=True)
fig.savefig(out, dpi=110)
print(f"figure: {out}")
