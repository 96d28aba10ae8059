"""The benchmark scripts run and write the JSON the README table is made from (no timing is
asserted: the numbers go into the notes, not into tests)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def _run(script: str, *args: str) -> str:
    out = subprocess.run(
        [sys.executable, str(BENCH / script), *args], capture_output=True, text=True, check=True
    )
    return out.stdout


def _stats(d: dict) -> None:
    assert {"median", "p95", "p99", "max"} <= set(d)
    assert 0 < d["median"] <= d["p95"] <= d["p99"] <= d["max"]


@pytest.mark.slow
def test_bench_control_quick_writes_every_key_and_compares(tmp_path):
    path = tmp_path / "a.json"
    _run("bench_control.py", "--quick", "--json", str(path))
    r = json.loads(path.read_text())
    assert r["robot"] == "youbot" and r["cpu"] and r["versions"]["pin"]
    for key in ("floor_us", "terms_us", "estimator_us", "sim_step_us"):
        _stats(r[key])
    for key in ("closed_form", "qp_cold", "qp_warm"):
        _stats(r["internal_forces_us"][key])
    for role in ("leader", "follower"):
        _stats(r["controller_step_us"][role])
        assert r[f"{role}_over_floor"] > 0
    assert r["realtime_factor"] > 0 and r["paper_1d_s"] > 0
    assert r["sim_ms_us"] > 0 and r["sim_ms_over_floor"] == r["sim_ms_us"] / r["floor_us"]["median"]
    assert set(r["startup"]) == {"import_s", "import_numpy_pinocchio_s",
                                 "import_over_numpy_pinocchio", "first_steps_s"}  # fmt: skip
    for key, b in r["bars"].items():  # each target with its value, whatever this machine gives
        assert b["met"] == (b["value"] <= b["bar"]) and b["bar"] > 0, key
    compared = _run("bench_control.py", "--compare", str(path), str(path))
    assert "controller_step_us.leader.median" in compared and "1.00" in compared

    sys.path.insert(0, str(BENCH))
    try:
        import report
    finally:
        sys.path.remove(str(BENCH))
    table = report.table(r, None)
    assert "| leader step |" in table and "x real time" in table and "x the floor" in table
    assert "| leader step / floor | <= 1.2 |" in table


def test_bench_scaling_quick_rows(tmp_path):
    path = tmp_path / "s.json"
    _run("bench_scaling.py", "--quick", "--json", str(path))
    r = json.loads(path.read_text())
    assert {(row["arm"], row["robots"]) for row in r["rows"]} == {
        (arm, n) for arm in ("ur5", "panda", "youbot") for n in (2, 4, 8)
    }
    assert all(row["follower_step_us"] > 0 and row["plant_step_us"] > 0 for row in r["rows"])
    assert set(r["follower_growth_first_to_last"]) == {"ur5", "panda", "youbot"}


@pytest.mark.slow
def test_bench_processes_quick_writes_the_round_trips_side_by_side(tmp_path):
    pytest.importorskip("zenoh")
    path = tmp_path / "p.json"
    out = _run("bench_processes.py", "--quick", "--json", str(path))
    r = json.loads(path.read_text())
    for key in ("bare_us", "bare_low_latency_us", "secured_us", "secured_with_law_us"):
        for pace in ("back_to_back", "at_1khz"):
            _stats(r[key][pace])
    for pace in ("back_to_back", "at_1khz", "warm"):  # the robot's step, in the pong and alone
        _stats(r["law_us"][pace])
    assert r["law_us"]["at_1khz"]["n"] == r["secured_with_law_us"]["at_1khz"]["n"]
    assert r["payload_floats"] == {"state": 24, "torque": 28}  # the youBot's, protocol's tables
    for mode, pace in (("lockstep", "back_to_back"), ("real_time", "at_1khz")):
        if mode == "real_time" and "failed" in r["project_us"][mode]:
            # a machine that cannot answer within the millisecond: said, not hidden
            assert "coopctrl" in r["project_us"][mode]["failed"]
            assert r["project_over_bare"][mode] is None and "failed" in out
            continue
        ratio = r["project_us"][mode]["median"] / r["bare_us"][pace]["median"]
        assert ratio > 0 and r["project_over_bare"][mode] == pytest.approx(ratio)
    unix = r["project_us"]["lockstep_unix"]  # the one-machine default, over its Unix socket
    assert 0 < unix["median"] <= unix["p99"]
    assert r["project_unix_over_bare"]["lockstep"] == pytest.approx(
        r["project_us"]["lockstep_unix"]["median"] / r["bare_us"]["back_to_back"]["median"]
    )
    assert "project_over_bare" in out and "project lockstep Unix" in out and r["cpu"] and r["cores"]


@pytest.mark.slow
def test_bench_held_connections_quick_writes_a_row_per_count(tmp_path):
    pytest.importorskip("zenoh")
    path = tmp_path / "h.json"
    _run("bench_held_connections.py", "--quick", "--json", str(path))
    r = json.loads(path.read_text())
    assert [row["held"] for row in r["rows"]] == [0, 20]
    for row in r["rows"]:
        _stats(row["round_trip_us"])
        assert row["longest_stall_ms"] == pytest.approx(row["round_trip_us"]["max"] / 1e3)
        assert row["accept_timeout_ms"] == 1000 and row["stall_after_opening_s"] is not None
    assert r["cpu"] and r["cores"]


def test_bench_recording_quick_writes_both_rates_beside_the_simulation(tmp_path):
    path = tmp_path / "rec.json"
    out = _run("bench_recording.py", "--quick", "--json", str(path))
    result = json.loads(path.read_text())
    assert result["simulation_us_per_ms"] > 0
    _stats(result["floor_us"])
    assert [row["rate_hz"] for row in result["rows"]] == [1000.0, 100.0]
    for row in result["rows"]:
        _stats(row["wall_us_per_ms"])
        _stats(row["cpu_us_per_ms"])
        assert row["wall_over_simulation"] > 0 and row["bytes_per_s"] > 0
    assert "1000Hz" in out and "100Hz" in out


@pytest.mark.slow
def test_bench_core_algebra_quick_times_each_kernel_beside_the_libraries(tmp_path):
    """The core's own algebra against Eigen's and Pinocchio's: every kernel timed with each
    implementation, and their results the same to rounding (a comparison of like with like)."""
    path = tmp_path / "algebra.json"
    out = _run("bench_core_algebra.py", "--quick", "--json", str(path))
    r = json.loads(path.read_text())
    libraries = {
        "task_space_terms_nv8": {"eigen_ns"},
        "log3": {"pinocchio_ns", "eigen_angle_axis_ns"},
        "exp3": {"pinocchio_ns", "eigen_angle_axis_ns"},
    }
    for kernel, others in libraries.items():
        row = r[kernel]
        assert set(row) == {"core_ns", "difference", *others}, kernel
        assert all(row[k] > 0 for k in ("core_ns", *others)), kernel
        assert row["difference"] < 1e-12, kernel
        assert kernel in out
    assert r["cpu"] and r["cores"] and r["quick"]
