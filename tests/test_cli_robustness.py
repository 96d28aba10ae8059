"""The command line as an adversary uses it: nothing lost, nothing left running, no broken run
reported as a success, and bad input refused before anything runs."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _procs import child_processes, still_running

from coopctrl import _io
from coopctrl.cli import main

COOPCTRL = [str(Path(sys.executable).parent / "coopctrl")]  # the console script


def _run(args, **kw):
    return subprocess.run(COOPCTRL + args, capture_output=True, text=True, timeout=600, **kw)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["youbots-3d", "--duration", "1e12"], "max_steps = 2000000; set max_steps"),
        (["paper-1d", "--config", "{dt50}"], "dt: 50 s is too long"),
        (["paper-1d", "--config", "{K}"], "too long for K"),
        (["youbots-3d", "--config", "{far}"], "needs 1.35 m/s of the bases"),
        (["heterogeneous", "--config", "{het}"], "dt: must be in (0, 0.02]"),
        (["paper-1d", "--config", "{binary}"], "is not UTF-8 text"),
        (["paper-1d", "--config", "{utf16}"], "is not UTF-8 text"),
    ],
)
def test_absurd_or_broken_requests_are_refused_before_running(tmp_path, args, match):
    files = {
        "dt50": "dt = 50.0\nduration = 100.0\n",
        "K": "K = 1e300\n",
        "far": "travel_x = 10.0\n",
        "het": "dt = 2.0\nduration = 1.0\n",
    }
    for name, text in files.items():
        (tmp_path / f"{name}.toml").write_text(text)
    (tmp_path / "binary.toml").write_bytes(bytes(range(256)))
    (tmp_path / "utf16.toml").write_text("duration = 1.0\n", encoding="utf-16")
    args = [a.format(**{n: tmp_path / f"{n}.toml" for n in [*files, "binary", "utf16"]})
            for a in args]  # fmt: skip
    out = tmp_path / "out"
    proc = _run([*args, "--out", str(out)])
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0], lines
    assert not out.exists()


@pytest.mark.parametrize(
    "kind", ["file", "under-file", "empty", "unwritable", "long-name", "long-parent"]
)
def test_bad_output_folders_are_refused_before_running(tmp_path, kind):
    """Issue 36: a 240-byte name passed this check and failed after the run ("File name too
    long", exit 1, nothing written): its staging folder beside it is 26 bytes longer."""
    (tmp_path / "a_file").write_text("x")
    out = {
        "file": str(tmp_path / "a_file"),
        "under-file": str(tmp_path / "a_file" / "sub"),
        "empty": "",
        "unwritable": "/proc/coopctrl-test/out",  # not even root writes there
        "long-name": str(tmp_path / ("a" * 240)),
        "long-parent": str(tmp_path / ("b" * 300) / "out"),
    }[kind]
    start = time.perf_counter()
    proc = _run(["youbots-3d", "--out", out, "--quiet"])
    assert proc.returncode == 2 and "--out" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert time.perf_counter() - start < 30  # refused at once, not after a run


def test_a_run_whose_metrics_are_not_finite_fails_and_writes_nothing(tmp_path, capsys):
    from coopctrl import SimulationDivergedError

    with pytest.raises(SimulationDivergedError, match=r"runs\.exact\.max_abs_xi = nan"):
        _io.check_finite({"runs": {"exact": {"max_abs_xi": float("nan")}}})
    _io.check_finite({"a": [1.0, None, {"b": 2}]})
    with pytest.raises(ValueError):
        _io.write_json(tmp_path / "m.json", {"x": float("inf")})  # never a NaN literal
    assert not (tmp_path / "m.json").exists()


def test_a_write_that_fails_half_way_keeps_the_previous_set(tmp_path, monkeypatch):
    out = tmp_path / "res"
    assert main(["paper-1d", "--out", str(out), "--quiet", "--config", str(_short(tmp_path))]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    calls = {"n": 0}
    original = _io.write_figure

    def failing(path, fig, dpi=130):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError(28, "No space left on device")
        return original(path, fig, dpi)

    monkeypatch.setattr(_io, "write_figure", failing)
    assert main(["paper-1d", "--out", str(out), "--quiet", "--config", str(_short(tmp_path))]) == 1
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".res.")] == []


def test_what_a_killed_writer_left_is_removed_by_the_next(tmp_path):
    """A SIGKILL during a write leaves a hidden staging folder or temporary file; the next
    write of the same result set removes those of dead processes, and leaves a live
    writer's."""
    dead = 2**22 + 12345  # above the default pid_max: no such process
    while True:
        try:
            os.kill(dead, 0)
        except ProcessLookupError:
            break
        dead += 1
    live = os.getppid()
    for name in (f".res.staging-{dead}-ab", f".res.staging-{live}-cd", f".res.old-{dead}-ef"):
        (tmp_path / name).mkdir()
    (tmp_path / "res").mkdir()
    for name in (f".m.json.tmp-{dead}-x", f".m.json.tmp-{live}-y"):
        (tmp_path / name).write_text("torn")
    _io.write_result_set(tmp_path / "res", lambda folder: (folder / "a").write_text("1"))
    _io.write_json(tmp_path / "m.json", {"a": 1})
    left = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("."))
    assert left == sorted([f".m.json.tmp-{live}-y", f".res.staging-{live}-cd"])
    assert (tmp_path / "res" / "a").read_text() == "1"


def _short(tmp_path: Path) -> Path:
    path = tmp_path / "short.toml"
    path.write_text("duration = 1.0\n")
    return path


def _paper_1d_with_workers(tmp_path: Path, output):
    """A paper-1d command of minutes of work per run, once its worker processes are up."""
    config = tmp_path / "long.toml"
    config.write_text("duration = 900.0\n")
    proc = subprocess.Popen(
        [*COOPCTRL, "paper-1d", "--out", str(tmp_path / "out"), "--config", str(config)],
        stdout=output, stderr=output, text=True,
    )  # fmt: skip
    deadline = time.time() + 60
    workers: dict[int, str] = {}
    while time.time() < deadline and len(workers) < 2:
        workers = child_processes(proc.pid, descendants=True)
        time.sleep(0.2)
    assert len(workers) >= 2, "paper-1d started no worker processes"
    time.sleep(1.0)
    return proc, workers


def test_sigterm_ends_every_worker_the_command_started(tmp_path):
    """paper-1d on its worker processes, terminated: exit 143, one line, no process left."""
    proc, workers = _paper_1d_with_workers(tmp_path, subprocess.PIPE)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "coopctrl paper-1d: terminated"
    time.sleep(0.5)
    assert not still_running(workers), "workers outlived the command"
    assert not (tmp_path / "out").exists()


def test_sigkill_of_the_command_ends_its_workers_too(tmp_path):
    """SIGKILL cannot be caught: the workers ask Linux to end them with their parent."""
    proc, workers = _paper_1d_with_workers(tmp_path, subprocess.DEVNULL)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.time() + 30
    while time.time() < deadline and still_running(workers):
        time.sleep(0.2)
    assert not still_running(workers), "workers outlived a killed command"


# -- sweeps -------------------------------------------------------------------------------------
SWEEP = ["sweep", "paper-1d", "--deviation", "0.05", "--duration", "2.0", "--workers", "1",
         "--quiet"]  # fmt: skip


def test_a_sweep_into_another_commands_results_is_refused(tmp_path):
    """Issue 36: a sweep into paper-1d's results folder added its files to them (exit 0)."""
    out = tmp_path / "p1"
    assert _run(["paper-1d", "--out", str(out), "--quiet"]).returncode == 0
    before = sorted(p.name for p in out.iterdir())
    proc = _run([*SWEEP, "--runs", "2", "--out", str(out)])
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "holds files that are not a sweep's (explicit-deviated.csv" in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == before


def test_two_sweeps_into_one_folder_lose_nothing(tmp_path):
    """The second sweep is refused while the first writes; the first's summary counts what its
    CSV holds."""
    out = tmp_path / "sw"
    first = subprocess.Popen(
        [*COOPCTRL, *SWEEP, "--runs", "8", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.time() + 60
    while time.time() < deadline and not (out / ".sweep.lock").exists():
        time.sleep(0.1)
    second = _run([*SWEEP, "--runs", "6", "--out", str(out)])
    assert second.returncode == 2 and "being written by another sweep (pid" in second.stderr
    _, err = first.communicate(timeout=600)
    assert first.returncode == 0, err
    summary = json.loads((out / "summary.json").read_text())
    rows = (out / "sweep.csv").read_text().strip().splitlines()[1:]
    assert summary["runs"] == len(rows) == 8
    assert not (out / ".sweep.lock").exists()


def test_resume_refuses_other_parameters_and_retries_failed_rows(tmp_path):
    out = tmp_path / "sw"
    assert _run([*SWEEP, "--runs", "2", "--out", str(out)]).returncode == 0
    other = _run([*SWEEP[:3], "0.1", *SWEEP[4:], "--runs", "2", "--out", str(out)])
    assert other.returncode == 2 and "deviation 0.05 (now 0.1)" in other.stderr
    # a failed row (as a crashed worker leaves it) is retried on resume, not counted as done
    csv_path = out / "sweep.csv"
    lines = csv_path.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[2].split(",")
    cells[header.index("ok")], cells[header.index("error")] = "False", "RuntimeError: boom"
    csv_path.write_text("\n".join([lines[0], lines[1], ",".join(cells)]) + "\n")
    again = _run([*SWEEP, "--runs", "2", "--out", str(out)])
    assert again.returncode == 0, again.stderr
    assert "boom" not in csv_path.read_text()
    assert json.loads((out / "summary.json").read_text())["failed"] == 0


def test_a_sweep_with_failed_rows_exits_1_and_a_rerun_retries_them(tmp_path, monkeypatch, capsys):
    """Runs that fail (here every one, in this process's own threads-only cluster) are rows
    with their error; the command exits 1 saying so, and a rerun retries exactly those."""
    from distributed import LocalCluster

    from coopctrl.scenarios import sweep

    healthy = sweep._paper_1d_run

    def broken(seed, deviation, duration, plant):
        raise RuntimeError(f"seed {seed} broke")

    monkeypatch.setattr(sweep, "_paper_1d_run", broken)
    out = tmp_path / "sw"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:  # fmt: skip
        args = ["sweep", "paper-1d", "--runs", "2", "--deviation", "0.05", "--duration", "1.0",
                "--scheduler", cluster.scheduler_address, "--out", str(out), "--quiet"]  # fmt: skip
        assert main(args) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "2 of 2 runs failed" in err[0] and "broke" in err[0]
        monkeypatch.setattr(sweep, "_paper_1d_run", healthy)
        assert main(args) == 0
    assert json.loads((out / "summary.json").read_text())["failed"] == 0


def test_a_bad_scheduler_is_refused_before_anything_is_written(tmp_path, capsys):
    """A malformed address is bad input (exit 2), an address where nothing listens a failure
    (exit 1) found before the folder is made: the corrected command runs into the same one."""
    out = tmp_path / "sw"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nothing listens there
    for address, code in (("not-an-address", 2), ("tcp://127.0.0.1:99999", 2),
                          (f"tcp://127.0.0.1:{port}", 1)):  # fmt: skip
        args = ["sweep", "paper-1d", "--runs", "1", "--deviation", "0.05", "--scheduler",
                address, "--out", str(out)]  # fmt: skip
        assert main(args) == code
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "scheduler" in err[0].lower(), err
        assert not out.exists()


def test_warnings_are_one_line_and_a_long_dt_is_exit_2_everywhere(tmp_path, capsys):
    """A warning is one ``coopctrl CMD: warning: ...`` line (no file:line, no source line);
    a period longer than a plant step may be is bad input in every 3-D command."""
    config = tmp_path / "c.toml"
    config.write_text("filter_margin = 0.05\nduration = 0.3\n")  # a filter far inside its window
    main(["youbots-3d", "--config", str(config), "--out", str(tmp_path / "w"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    warned = [line for line in err if ": warning: " in line]
    assert warned and all(line.startswith("coopctrl youbots-3d: ") for line in err), err
    assert "alpha =" in warned[0] and "UserWarning" not in warned[0] and ".py" not in warned[0]
    config.write_text("dt = 0.05\n")
    for command in (["youbots-3d"], ["heterogeneous"], ["team", "--robots", "3"]):
        assert main([*command, "--config", str(config), "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "dt: must be in (0, 0.02]" in err[0], err
    spec = tmp_path / "spec.toml"
    spec.write_text('scenario = "youbots-3d"\ndt = 0.05\ntracking_tolerance = 0.01\n'
                    "convergence_time = 3.0\n")  # fmt: skip
    assert main(["design", "--spec", str(spec), "--out", str(tmp_path / "d")]) == 2
    assert "dt: must be in (0, 0.02]" in capsys.readouterr().err


def test_a_lost_scheduler_is_one_line_exit_1_rows_kept(tmp_path, dask_cluster):
    """A real loopback scheduler and worker; the scheduler is killed mid-sweep."""
    out = tmp_path / "sw"
    proc = subprocess.Popen(
        [*COOPCTRL, "sweep", "paper-1d", "--deviation", "0.05", "--duration", "5.0",
         "--runs", "40", "--scheduler", dask_cluster.address, "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    csv_path = out / "sweep.csv"
    deadline = time.time() + 120
    while time.time() < deadline:
        if csv_path.exists() and len(csv_path.read_text().strip().splitlines()) >= 3:
            break
        time.sleep(0.2)
    dask_cluster.scheduler.kill()
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "lost the Dask scheduler" in lines[0], lines
    assert dask_cluster.address in lines[0]
    assert len(csv_path.read_text().strip().splitlines()) >= 3  # the rows done are kept


@pytest.mark.parametrize("command", ["paper-1d", "youbots-3d", "heterogeneous", "team"])
def test_help_lists_the_defaults_the_command_runs_with(command, capsys):
    import dataclasses

    from coopctrl.config import load_config
    from coopctrl.scenarios.paper1d import Paper1DConfig
    from coopctrl.scenarios.teams import HETEROGENEOUS_DEFAULTS, TeamConfig
    from coopctrl.scenarios.youbots3d import Youbots3DConfig

    cls, defaults = {
        "paper-1d": (Paper1DConfig, None),
        "youbots-3d": (Youbots3DConfig, None),
        "heterogeneous": (TeamConfig, HETEROGENEOUS_DEFAULTS),
        "team": (TeamConfig, None),
    }[command]
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = capsys.readouterr().out
    used = load_config(cls, defaults=defaults)
    for f in dataclasses.fields(cls):
        line = next(x for x in text.splitlines() if x.split()[:1] == [f.name])
        assert line.split()[1] == repr(getattr(used, f.name)), (f.name, line)


@pytest.mark.parametrize("plant", ["pinocchio", "mujoco"])
def test_a_start_no_robot_can_hold_is_bad_input_on_both_engines(tmp_path, capsys, plant):
    """Issue 23: a 5 m box (its start hold needs several times the youBots' efforts) ran to a
    sensor fault on one engine and to exit 0 on the other; both now refuse it before running,
    naming the joint."""
    if plant == "mujoco":
        pytest.importorskip("mujoco")
    config = tmp_path / "c.toml"
    config.write_text("box_x = 5.0\n")
    out = tmp_path / "out"
    args = ["youbots-3d", "--config", str(config), "--out", str(out), "--plant", plant]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "x the effort limit of robot 0's joint leader/arm_joint" in err[0]
    assert not out.exists()


def test_without_a_compiler_the_installation_says_what_to_install(tmp_path):
    """``make`` builds the C++ core: on a machine without a C++ compiler it stops before
    creating anything, exit status non-zero, with one line of its own naming what to install
    (make adds its own "Error 2" line)."""
    import shutil

    root = Path(__file__).resolve().parent.parent
    for name in ("Makefile", "pyproject.toml", "CMakeLists.txt"):
        shutil.copy(root / name, tmp_path / name)
    shutil.copytree(root / "cpp", tmp_path / "cpp")
    make = shutil.which("make")
    assert make is not None
    empty = tmp_path / "no-tools"
    empty.mkdir()
    proc = subprocess.run([make, "-s", "-C", str(tmp_path), ".venv/.installed"],
                          capture_output=True, text=True, timeout=60,
                          env={"PATH": str(empty)})  # fmt: skip
    assert proc.returncode != 0
    ours = [line for line in proc.stderr.splitlines() if not line.startswith("make")]
    assert ours == [
        "coopctrl builds a C++17 core: install a C++ compiler (Debian: apt-get install g++)"
    ], proc.stderr
    assert not (tmp_path / ".venv").exists()


def test_a_private_folder_closes_only_its_own_descriptors(tmp_path):
    """``_io.private_folder`` closed its pipe's read end twice: a file opened inside the block
    (which takes the freed descriptor number) was closed under its owner when the block ended."""
    from coopctrl._io import private_folder

    with private_folder("coopctrl-test-") as folder:
        assert folder.is_dir()
        handle = open(tmp_path / "inside.txt", "w")  # noqa: SIM115 - kept open past the block
    try:
        handle.write("still open")
        handle.flush()
    finally:
        handle.close()
    assert (tmp_path / "inside.txt").read_text() == "still open"
    assert not folder.exists()
