"""Monte-Carlo sweeps on Dask: a real scheduler and worker, resume, failures kept in rows."""

from __future__ import annotations

import csv
import json

import pytest

from coopctrl import ConfigurationError
from coopctrl.cli import main
from coopctrl.scenarios.sweep import columns, read_rows, run_sweep, sweep_run


def test_sweep_on_a_real_dask_scheduler_and_worker(tmp_path, dask_cluster):
    out = tmp_path / "sweep"
    summary = run_sweep("paper-1d", 4, 0.05, out, scheduler=dask_cluster.address, duration=4.0)
    assert summary["runs"] == 4 and summary["failed"] == 0 and summary["bounds_held"] == 4
    rows = read_rows(out / "sweep.csv")
    assert sorted(int(r["seed"]) for r in rows) == [0, 1, 2, 3]
    assert list(rows[0]) == list(columns("paper-1d"))
    for r in rows:
        for key in ("dev_m_leader", "dev_force_scale_follower"):
            assert abs(float(r[key])) <= 0.05
    assert (out / "histogram.png").stat().st_size > 1000
    assert json.loads((out / "summary.json").read_text())["runs"] == 4


def test_resume_after_an_interrupted_sweep(tmp_path):
    out = tmp_path / "sweep"
    out.mkdir()
    # an interrupted sweep: its manifest, two finished rows, then a torn last line and a stale
    # temp file
    manifest = {"scenario": "paper-1d", "deviation": 0.05, "plant": "pinocchio", "duration": 2.0}
    (out / "manifest.json").write_text(json.dumps(manifest))
    header = columns("paper-1d")
    with open(out / "sweep.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=header)
        writer.writeheader()
        for seed in (0, 2):
            writer.writerow(sweep_run("paper-1d", seed, 0.05, duration=2.0))
        handle.write("3,0.01,0.0")
    (out / ".sweep.csv.tmp-999999999-abc").write_text("garbage")  # of a killed sweep
    before = {int(r["seed"]): r for r in read_rows(out / "sweep.csv")}
    assert set(before) == {0, 2}
    summary = run_sweep("paper-1d", 4, 0.05, out, duration=2.0, workers=1)
    rows = {int(r["seed"]): r for r in read_rows(out / "sweep.csv")}
    assert set(rows) == {0, 1, 2, 3} and summary["runs"] == 4
    assert rows[0] == before[0] and rows[2] == before[2]  # done seeds were skipped, not redone
    assert not (out / ".sweep.csv.tmp-999999999-abc").exists()  # removed by the next write
    again = run_sweep("paper-1d", 4, 0.05, out, duration=2.0)  # nothing left: no cluster
    assert again["runs"] == 4


def test_a_failing_run_is_recorded_not_raised():
    row = sweep_run("paper-1d", 0, 0.05, duration=-1.0)
    assert row["ok"] is False and "duration" in row["error"]
    assert set(row) == set(columns("paper-1d"))


def test_youbots_3d_sweep_run_row():
    row = sweep_run("youbots-3d", 3, 0.05, duration=1.0)
    assert row["error"] == "" and row["ok"] is True
    assert abs(row["dev_force_scale_leader"]) <= 0.05


def test_bad_sweep_input(tmp_path):
    with pytest.raises(ConfigurationError, match="scenario"):
        run_sweep("nope", 2, 0.05, tmp_path)
    with pytest.raises(ConfigurationError, match="runs"):
        run_sweep("paper-1d", 0, 0.05, tmp_path)
    with pytest.raises(ConfigurationError, match="deviation"):
        run_sweep("paper-1d", 2, 1.5, tmp_path)
    assert main(["sweep", "paper-1d", "--runs", "2", "--deviation", "-1", "--out",
                 str(tmp_path / "x"), "--quiet"]) == 2  # fmt: skip
