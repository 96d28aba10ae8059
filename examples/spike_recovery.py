"""One 1e6 N sample from the follower's wrist sensor, with and without the controller's checks.

With its default :class:`~coopctrl.SafetyLimits`, the follower finds the sample implausible (no
joint of a youBot could balance it), holds its last good reading for that step and counts it:
the box does not notice. With the checks switched off (``spike_factor``, ``wrench_bound`` and
``jump_factor`` huge) the sample goes through the wrench filter into the force loop and the
grasps break.
Writes ``results/spike_recovery.png`` (``docs/figures/`` has a copy); run by the tests.
"""

import sys
import warnings
from pathlib import Path

import numpy as np

from coopctrl import SafetyLimits
from coopctrl.scenarios.youbots3d import Youbots3DConfig, build
from coopctrl.sim import WristSensor, run_closed_chain
from coopctrl.sim.runner import DivergenceLimits


class SpikeOnce(WristSensor):
    """An exact sensor that reads ``spike`` once, at its read number ``at``."""

    def __init__(self, spike, at):
        super().__init__()
        self.spike, self.at, self.count = spike, at, 0

    def read(self, wrench):
        self.count += 1
        return self.spike if self.count == self.at else super().read(wrench)


cfg = Youbots3DConfig(duration=3.0, hold=0.5, segment=2.5, travel_x=0.5, travel_y=0.1)
spike = np.array([0.0, 0.0, 1e6, 0.0, 0.0, 0.0])  # N, at t = 1.5 s, in motion
logs = {}
for label, safety in [
    ("checked (default)", None),
    ("unchecked", SafetyLimits(spike_factor=1e12, wrench_bound=1e12, jump_factor=1e12)),
]:
    setup = build(cfg, "exact", safety)
    sensors = [WristSensor(), SpikeOnce(spike, 1501)]
    loose = DivergenceLimits(grasp_error=10.0, pose_error=10.0)  # let it show what happens
    with warnings.catch_warnings():  # the unchecked follower meets its barrier: expected
        warnings.simplefilter("ignore", UserWarning)
        logs[label] = run_closed_chain(
            setup.plant, setup.controllers, cfg.duration, sensors, limits=loose
        )
    follower = setup.controllers[1]
    grasp = np.nanmax(logs[label].constraint_error)
    print(f"{label}: spikes counted {follower.faults.spikes}, largest grasp error {grasp:.2e} m")

checked = logs["checked (default)"]
assert np.nanmax(checked.constraint_error) < 1e-3  # the goal the issue set: below 1 mm
assert np.nanmax(logs["unchecked"].constraint_error) > 1e-2

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
for label, log in logs.items():
    track = np.linalg.norm(log.errors[:, 0, :3], axis=1)
    axes[0].semilogy(log.t, np.maximum(log.constraint_error, 1e-9), label=label)
    axes[1].semilogy(log.t, np.maximum(track, 1e-9), label=label)
for ax, title in zip(axes, ["grasp error [m]", "tracking error |p_o - p_dl| [m]"]):
    ax.axvline(1.5, color="0.6", ls=":", label="1e6 N sample")
    ax.set(xlabel="t [s]", title=title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("results/spike_recovery.png")
out.parent.mkdir(parents=True, exist_ok=True)
fig.savefig(out, dpi=110)
print(f"figure: {out}")
