"""Plain-text summary tables of scenario metrics, and a run's recording (private)."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path


def metrics_table(metrics_by_run: dict[str, dict], cols, name_width: int) -> str:
    """A fixed-width table: one row per run, ``cols`` = ``(key, title, format)`` triples."""
    head = f"{'run':<{name_width}}" + " ".join(
        f"{title:>{len(fmt.format(0))}}" for _, title, fmt in cols
    )
    rows = [head]
    for name, metrics in metrics_by_run.items():
        rows.append(
            f"{name:<{name_width}}" + " ".join(_cell(metrics[k], fmt) for k, _, fmt in cols)
        )
    return "\n".join(rows)


def _cell(value, fmt: str) -> str:
    """``value`` formatted, or ``-`` right-aligned for a quantity the run does not have."""
    return f"{'-':>{len(fmt.format(0))}}" if value is None else fmt.format(value)


def recording_name(label: str) -> str:
    """A recording's file name from a run's label (``"tc 2 ms (most rigid)"`` ->
    ``"tc-2-ms-most-rigid.mcap"``)."""
    return "-".join(re.findall(r"[A-Za-z0-9.]+", label)).lower() + ".mcap"


def record_run(path: Path, run, metrics: dict, config, every: int) -> Path:
    """Write ``run`` (its ``log``, ``plant``, ``trajectory``, ``leader``) as a recording
    (:func:`~coopctrl.sim.recording.write_recording`) with its metrics and settings attached
    (``config.json``; a team file's as ``team.toml``)."""
    from ..sim.recording import write_recording

    attachments = {"metrics.json": json.dumps(metrics, indent=2).encode()}
    if hasattr(config, "toml"):
        attachments["team.toml"] = config.toml().encode()
    elif dataclasses.is_dataclass(config):
        attachments["config.json"] = json.dumps(dataclasses.asdict(config), indent=2).encode()
    plant = run.plant
    return write_recording(path, run.log, plant.robots, plant.grasps, trajectory=run.trajectory,
                           leader=getattr(run, "leader", 0), attachments=attachments,
                           every=every)  # fmt: skip


def write_foxglove_layout(folder: Path, plant, leader: int = 0) -> Path:
    """``foxglove_layout.json`` for the recordings of ``plant``'s robots in ``folder``."""
    from .. import _io
    from ..sim.recording import foxglove_layout

    return _io.write_json(folder / "foxglove_layout.json", foxglove_layout(plant.robots, leader))
