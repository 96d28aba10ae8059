"""What recording a run costs, per simulated millisecond, beside what simulating it costs.

One youbots-3d run (the exact one, both controllers at 1 kHz, the log at every step) is
simulated once; then :func:`coopctrl.write_recording` writes it again and again (after one
warm-up recording), at 1 kHz (every row) and decimated to 100 Hz, and :func:`coopctrl.load_run`
reads it back. Reported per simulated millisecond, in microseconds: the simulation (the run's
wall time over its duration), the recording's wall and CPU time (median, p95, p99, max over the
repetitions; the recording compresses its chunks on a second thread), their ratio, the file's
size; and the Pinocchio floor of one youBot's step (``computeAllTerms`` + ``Lambda``) timed in
the same process.

    .venv/bin/python benchmarks/bench_recording.py [--quick] [--json PATH]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import _stats, machine, time_calls, write_json
from bench_terms import pinocchio_floor

import coopctrl as cc
from coopctrl.scenarios.youbots3d import Youbots3DConfig, run_one


def _recording_rows(run, folder: Path, every: int, repeats: int) -> dict:
    """Wall and CPU time of ``repeats`` recordings [us per simulated ms], and the size."""
    ms = run.log.t[-1] * 1e3
    path = folder / f"every{every}.mcap"
    wall, cpu = np.empty(repeats), np.empty(repeats)
    for k in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        cc.write_recording(path, run.log, run.plant.robots, run.plant.grasps,
                           trajectory=run.trajectory, every=every)  # fmt: skip
        wall[k] = (time.perf_counter() - w0) / ms * 1e6
        cpu[k] = (time.process_time() - c0) / ms * 1e6
    start = time.perf_counter()
    back = cc.load_run(path)
    read = (time.perf_counter() - start) / ms * 1e6
    assert np.array_equal(back.log.q, run.log.q[::every])  # the recording is the log
    return {
        "every": every,
        "rate_hz": 1.0 / (every * run.plant.dt),
        "wall_us_per_ms": _stats(wall),
        "cpu_us_per_ms": _stats(cpu),
        "load_us_per_ms": read,
        "bytes_per_s": path.stat().st_size / (ms / 1e3),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 s run, 2 repetitions")
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    parser.add_argument("--repeats", type=int, default=7, help="recordings timed per rate")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args(argv)
    duration, repeats = (2.0, 2) if args.quick else (args.duration, args.repeats)

    run = run_one(Youbots3DConfig(duration=duration, log_every=1), "exact")
    sim_us_per_ms = run.log.wall_time_s / (duration * 1e3) * 1e6
    robot = run.plant.robots[0]
    q, v = run.plant.robot_state(0)
    floor = time_calls(pinocchio_floor(robot, q, v), 2000 if args.quick else 20000)
    result = {
        **machine(),
        "scenario": "youbots-3d exact, 1 kHz, log_every 1",
        "duration_s": duration,
        "simulation_us_per_ms": sim_us_per_ms,
        "floor_us": floor,
        "rows": [],
    }
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        warm = run_one(Youbots3DConfig(duration=0.2, log_every=1), "exact")
        cc.write_recording(folder / "warm.mcap", warm.log, warm.plant.robots,
                           warm.plant.grasps, trajectory=warm.trajectory)  # fmt: skip
        for every in (1, 10):
            row = _recording_rows(run, folder, every, repeats)
            row["wall_over_simulation"] = row["wall_us_per_ms"]["median"] / sim_us_per_ms
            row["cpu_over_simulation"] = row["cpu_us_per_ms"]["median"] / sim_us_per_ms
            result["rows"].append(row)
    print(f"{result['cpu']} ({result['cores']} cores); Pinocchio floor (youBot) median"
          f" {floor['median']:.2f} us; simulation {sim_us_per_ms:.1f} us per simulated"
          " ms")  # fmt: skip
    print(f"{'rate':>8} {'wall us/ms':>11} {'p99':>7} {'cpu us/ms':>10} {'wall/sim':>9}"
          f" {'cpu/sim':>8} {'load us/ms':>11} {'MB/s':>6}")  # fmt: skip
    for row in result["rows"]:
        w, c = row["wall_us_per_ms"], row["cpu_us_per_ms"]
        print(f"{row['rate_hz']:6.0f}Hz {w['median']:11.2f} {w['p99']:7.2f} {c['median']:10.2f}"
              f" {row['wall_over_simulation']:9.3f} {row['cpu_over_simulation']:8.3f}"
              f" {row['load_us_per_ms']:11.1f} {row['bytes_per_s'] / 1e6:6.2f}")  # fmt: skip
    if args.json:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
