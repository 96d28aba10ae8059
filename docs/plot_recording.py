"""Draw a coopctrl recording as a viewer's panels, read by rosbags alone (not coopctrl).

    .venv/bin/python docs/plot_recording.py RECORDING.mcap OUT.png

The panels are those of the Foxglove layout ``--record`` writes beside its recordings: the scene
seen from above (``/tf``: the object and the bases), the leader's tracking error, every
follower's ``e/rho`` within its funnel ``|e/rho| < 1``, the true grasp forces and the effort
ratios. Every number comes from the file through rosbags' reader and CDR deserializer, so the
figure is also a check that a standard reader sees what coopctrl recorded.
"""

from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore


def read(path: Path) -> dict[str, list]:
    """Every message of the recording, by topic: (time [s], message)."""
    out = defaultdict(list)
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, stamp, raw in reader.messages():
            out[conn.topic].append((stamp * 1e-9, reader.deserialize(raw, conn.msgtype)))
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    source, target = Path(argv[0]), Path(argv[1])
    topics = read(source)
    grasps = topics["/tf_static"][0][1].transforms  # object -> <ns>/grasp, in the team's order
    robots = [tf.child_frame_id.rsplit("/", 1)[0] for tf in grasps]
    leader = next(ns for ns in robots if np.isnan(topics[f"/{ns}/controller_state"][0][1].xi).all())
    followers = [ns for ns in robots if ns != leader]

    fig = plt.figure(figsize=(12, 6.6), layout="constrained")
    grid = fig.add_gridspec(3, 3)
    ax = fig.add_subplot(grid[:, 0])
    frames = defaultdict(list)
    for _, msg in topics["/tf"]:
        for tf in msg.transforms:
            frames[tf.child_frame_id].append(
                (tf.transform.translation.x, tf.transform.translation.y)
            )
    for name, points in frames.items():
        xy = np.array(points)
        ax.plot(xy[:, 0], xy[:, 1], label=name)
        ax.plot(*xy[-1], "o", color=ax.lines[-1].get_color())
    ax.set(title="/tf from above: world -> frames", xlabel="x [m]", ylabel="y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)

    def series(topic, value):
        rows = topics[topic]
        return np.array([t for t, _ in rows]), np.array([value(m) for _, m in rows])

    ax = fig.add_subplot(grid[0, 1])
    t, e = series(f"/{leader}/controller_state", lambda m: m.pose_error[:3])
    for k, axis in enumerate("xyz"):
        ax.plot(t, e[:, k] * 1e3, label=axis)
    ax.set(title=f"tracking error x_o (-) x_dl ({leader})", xlabel="t [s]", ylabel="[mm]")
    ax.legend(fontsize=8)

    ax = fig.add_subplot(grid[0, 2])
    for ns in followers:
        t, xi = series(f"/{ns}/controller_state", lambda m: m.xi)
        for k, axis in enumerate(("x", "y", "z", "roll", "pitch", "yaw")):
            ax.plot(t, xi[:, k], lw=1, label=f"{ns} {axis}")
    ax.axhspan(-1, 1, color="0.92", zorder=0, label="|e/rho| < 1")
    ax.set(title="e/rho of the followers", xlabel="t [s]", ylim=(-1.1, 1.1))
    ax.legend(fontsize=6, ncol=2)

    ax = fig.add_subplot(grid[1, 1:])
    for ns in robots:
        t, f = series(f"/{ns}/wrench/true", lambda m: m.wrench.force.z)
        line = ax.plot(t, f, label=f"{ns} true")[0]
        t, f = series(f"/{ns}/wrench/measured", lambda m: m.wrench.force.z)
        ax.plot(t, f, ":", color=line.get_color(), label=f"{ns} measured")
    ax.set(title="vertical grasp force", xlabel="t [s]", ylabel="[N]")
    ax.legend(fontsize=8, ncol=2)

    ax = fig.add_subplot(grid[2, 1:])
    for ns in robots:
        t, r = series(f"/{ns}/controller_state", lambda m: m.effort_ratio)
        ax.plot(t, r, label=ns)
    ax.set(title="effort ratio max |tau_j| / limit_j", xlabel="t [s]", ylim=(0, None))
    ax.legend(fontsize=8)
    fig.suptitle(f"{source.name}, read by rosbags ({sum(map(len, topics.values()))} messages)")
    fig.savefig(target, dpi=110)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
