"""Monte-Carlo robustness sweeps on Dask: many seeded runs with random parameter deviations.

Each run ``seed`` draws, with ``numpy.random.default_rng(seed)``, a relative deviation uniform in
``[-D, D]`` of every parameter the controllers believe and of every sensor scale, runs the
scenario with the proposed estimator, and reports one row. The ``team-file`` scenario sweeps a
team file's team (:mod:`~coopctrl.scenarios.team_file`): every link's mass and inertia of its
plant, its object's, and each robot's wrist sensor scale. A run that fails records its error in
its row; the sweep goes on. Rows are appended to ``DIR/sweep.csv``, rewritten atomically after
every finished run, so an interrupted sweep loses nothing and a rerun into the same folder skips
the seeds already done.

The runs go to Dask: an in-process ``distributed.LocalCluster`` by default, or an existing cluster
(``dask scheduler`` + ``dask worker`` processes, the workers with coopctrl installed) at a
scheduler address, with no change to the code.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import re
import socket
import time
import traceback
from pathlib import Path

import numpy as np

from .. import _io
from ..errors import ConfigurationError

__all__ = ["SCENARIOS", "MIN_DURATION", "columns", "sweep_run", "check_sweep", "run_sweep",
           "read_rows"]  # fmt: skip

SCENARIOS = ("paper-1d", "youbots-3d", "team-file")

_DEVIATIONS = {
    "paper-1d": (
        "dev_m_leader",
        "dev_m_follower",
        "dev_m_object_leader",
        "dev_m_object_follower",
        "dev_force_scale_leader",
        "dev_force_scale_follower",
    ),
    "youbots-3d": ("dev_plant_inertia_max", "dev_force_scale_leader", "dev_force_scale_follower"),
}
_RESULTS = (
    "max_abs_xi",
    "estimation_error_final",
    "tracking_error_final",
    "peak_force_leader",
    "peak_force_follower",
    "ok",
    "error",
)


def columns(scenario: str, names: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The CSV columns of a sweep of ``scenario`` (of ``team-file``: its robots' ``names``,
    a sensor scale and a peak force each)."""
    if scenario != "team-file":
        return ("seed", *_DEVIATIONS[scenario], *_RESULTS)
    return ("seed", "dev_plant_inertia_max", *(f"dev_force_scale_{n}" for n in names),
            *_RESULTS[:3], *(f"peak_force_{n}" for n in names), "ok", "error")  # fmt: skip


def _results(row: dict) -> list[str]:
    """A row's result columns (not its seed, deviations, ok or error)."""
    return [k for k in row if k not in ("seed", "ok", "error") and not k.startswith("dev_")]


def _paper_1d_run(seed: int, deviation: float, duration: float | None, plant: str) -> dict:
    from ..control import ImpedanceLaw
    from ..estimation import ExponentialPerformance, PrescribedPerformanceEstimator
    from ..sim.line import LineFollower, LineLeader, LinePlant
    from ..trajectory import Sinusoid
    from .paper1d import Paper1DConfig

    cfg = Paper1DConfig() if duration is None else Paper1DConfig(duration=duration)
    rng = np.random.default_rng(seed)
    d = dict(zip(_DEVIATIONS["paper-1d"], rng.uniform(-deviation, deviation, 6)))
    traj = Sinusoid(cfg.offset, cfg.amplitude, cfg.omega)
    perf = ExponentialPerformance(cfg.rho0, cfg.rho_inf, cfg.s)
    c_l, c_f = cfg.c_leader, cfg.c_follower
    leader = LineLeader(
        ImpedanceLaw(cfg.D, cfg.K, c_l),
        cfg.m_leader * (1 + d["dev_m_leader"]),
        cfg.m_object * (1 + d["dev_m_object_leader"]),
        traj,
    )
    follower = LineFollower(
        ImpedanceLaw(cfg.D, cfg.K, c_f),
        cfg.m_follower * (1 + d["dev_m_follower"]),
        cfg.m_object * (1 + d["dev_m_object_follower"]),
        PrescribedPerformanceEstimator(perf, cfg.k, c=c_f),
    )
    plant = LinePlant(
        cfg.m_object,
        [cfg.m_leader, cfg.m_follower],
        force_scales=[1 + d["dev_force_scale_leader"], 1 + d["dev_force_scale_follower"]],
    )
    r = plant.simulate([leader, follower], cfg.duration, cfg.dt, traj.evaluate(0.0)[0])
    w_f = (1 + c_f) / 3
    e = (r.x_o - r.x_ref[:, 1]) / (1 - w_f)
    tail = slice(3 * r.t.size // 4, None)
    return {
        **d,
        "max_abs_xi": float(np.max(np.abs(e) / perf.value(r.t))),
        "estimation_error_final": float(np.max(np.abs(r.x_ref[tail, 0] - r.x_ref[tail, 1]))),
        "tracking_error_final": float(np.max(np.abs(r.x_o[tail] - r.x_ref[tail, 0]))),
        "peak_force_leader": float(np.max(np.abs(r.F[:, 0]))),
        "peak_force_follower": float(np.max(np.abs(r.F[:, 1]))),
    }


def _youbots_3d_run(seed: int, deviation: float, duration: float | None, plant: str) -> dict:
    from ..sim.closed_chain import WristSensor
    from ..sim.runner import run_closed_chain
    from .youbots3d import Youbots3DConfig, Youbots3DRun, _metrics, build

    cfg = Youbots3DConfig(seed=seed, deviation=deviation, duration=duration or 20.0)
    rng = np.random.default_rng(10_000 + seed)
    scales = 1 + rng.uniform(-deviation, deviation, 2)
    setup = build(cfg, "deviated", plant=plant)
    noise = (cfg.force_noise,) * 3 + (cfg.torque_noise,) * 3
    sensors = [WristSensor(scale=scales[i], noise_std=noise, seed=seed + 1 + i) for i in range(2)]
    log = run_closed_chain(setup.plant, setup.controllers, cfg.duration, sensors)
    run = Youbots3DRun("deviated", log, setup.plant, setup.trajectory, {})
    m = _metrics(cfg, run, "sampled")
    return {
        "dev_plant_inertia_max": deviation,
        "dev_force_scale_leader": float(scales[0] - 1),
        "dev_force_scale_follower": float(scales[1] - 1),
        "max_abs_xi": m["max_abs_xi"],
        "estimation_error_final": m["estimation_error_final_position"],
        "tracking_error_final": m["tracking_error_final_position"],
        "peak_force_leader": m["peak_wrench_leader"],
        "peak_force_follower": m["peak_wrench_follower"],
    }


def _team_file_run(seed: int, deviation: float, duration: float | None, plant: str,
                   team_file) -> dict:  # fmt: skip
    from ..sim.closed_chain import WristSensor
    from ..sim.metrics import run_metrics
    from ..sim.runner import run_closed_chain

    names = [r.name for r in team_file.robots]
    rng = np.random.default_rng(seed)
    scales = 1 + rng.uniform(-deviation, deviation, len(names))
    sim, believed, team = team_file.setup(plant, model_error=deviation, rng=rng)
    controllers = team_file.controllers(believed, team)
    sensors = [WristSensor(scale=scales[i], seed=seed + 1 + i) for i in range(len(names))]
    seconds = team_file.run["duration"] if duration is None else duration
    log = run_closed_chain(sim, controllers, seconds, sensors)
    m = run_metrics(log, team_file.trajectory, 0)
    return {
        "dev_plant_inertia_max": deviation,
        **{f"dev_force_scale_{n}": float(x - 1) for n, x in zip(names, scales)},
        "max_abs_xi": m["max_abs_xi"],
        "estimation_error_final": m["estimation_error_final_position"],
        "tracking_error_final": m["tracking_error_final_position"],
        **{f"peak_force_{n}": p for n, p in zip(names, m["peak_wrench"])},
    }


def sweep_run(
    scenario: str,
    seed: int,
    deviation: float,
    duration: float | None = None,
    plant: str = "pinocchio",
    team_file: str | None = None,
) -> dict:
    """One run of a sweep: a row of :func:`columns`. Never raises: a failure is in the row.

    Args:
        scenario: one of :data:`SCENARIOS`.
        seed: the run's seed (deviations drawn from it).
        deviation: largest relative deviation ``D``.
        duration: simulated time [s]; default the scenario's.
        plant: the engine of a 3-D scenario (:data:`~coopctrl.sim.engines.ENGINES`).
        team_file: the ``team-file`` scenario's file (read here: a worker reads its own).
    """
    row = {"seed": int(seed)}
    try:
        if scenario == "team-file":
            from .team_file import read_team_file

            read = read_team_file(team_file)
            row = dict.fromkeys(columns(scenario, tuple(r.name for r in read.robots)), "")
            row["seed"] = int(seed)
            out = _team_file_run(int(seed), float(deviation), duration, plant, read)
        else:
            row = dict.fromkeys(columns(scenario), "")
            row["seed"] = int(seed)
            out = (_paper_1d_run if scenario == "paper-1d" else _youbots_3d_run)(
                int(seed), float(deviation), duration, plant
            )
        row.update(out)
        finite = all(math.isfinite(float(out[k])) for k in _results(out))
        row["ok"] = bool(finite and out["max_abs_xi"] < 1.0)
        row["error"] = "" if finite else "non-finite result"
    except Exception as exc:  # a failed run is recorded, not raised
        row["ok"] = False
        row["error"] = f"{type(exc).__name__}: {exc}".replace("\n", " ")[:500]
        row["traceback"] = traceback.format_exc(limit=3)
    row.pop("traceback", None)
    return row


def read_rows(path: Path) -> list[dict]:
    """The rows of an existing ``sweep.csv`` (an unreadable last line is dropped)."""
    if not path.exists():
        return []
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    return [
        r for r in rows if r.get("seed", "").strip().isdigit() and r.get("ok") in ("True", "False")
    ]


def _write_csv(path: Path, columns, rows) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(columns), extrasaction="ignore")
    writer.writeheader()
    for row in sorted(rows, key=lambda r: int(r["seed"])):
        writer.writerow(row)
    _io.write_text(path, buffer.getvalue())


def _summary(scenario, rows, deviation, wall) -> dict:
    ok = [r for r in rows if str(r["ok"]) == "True"]
    failed = [r for r in rows if str(r["error"])]

    def stats(key):
        vals = np.array([float(r[key]) for r in rows if str(r["error"]) == ""], dtype=float)
        if vals.size == 0:
            return None
        return {
            "min": float(vals.min()),
            "median": float(np.median(vals)),
            "p95": float(np.percentile(vals, 95)),
            "max": float(vals.max()),
        }

    return {
        "scenario": scenario,
        "deviation": deviation,
        "runs": len(rows),
        "bounds_held": len(ok),
        "failed": len(failed),
        "errors": sorted({str(r["error"]) for r in failed})[:10],
        "max_abs_xi": stats("max_abs_xi"),
        "estimation_error_final": stats("estimation_error_final"),
        "tracking_error_final": stats("tracking_error_final"),
        "wall_time_s": wall,
    }


def _histogram(path: Path, scenario, rows, deviation) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    good = [r for r in rows if str(r["error"]) == ""]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), constrained_layout=True)
    fig.suptitle(f"{scenario}: {len(rows)} runs, deviations up to {100 * deviation:g} %")
    for ax, key, unit in zip(
        axes,
        ("max_abs_xi", "estimation_error_final", "tracking_error_final"),
        ("", " [m]", " [m]"),
    ):
        vals = np.array([float(r[key]) for r in good])
        if vals.size:  # the axis spans the data (a far-off bound would squash the bars)
            lo, hi = float(vals.min()), float(vals.max())
            pad = 0.05 * (hi - lo) if hi > lo else 0.05 * max(abs(hi), 1e-12)
            ax.hist(vals, bins=20, range=(lo - pad, hi + pad), color="tab:blue", alpha=0.8)
            ax.set_xlim(lo - pad, hi + pad)
        ax.set_xlabel(key + unit)
        ax.set_ylabel("runs")
        ax.grid(alpha=0.3)
        # few, short tick labels: tight spreads of small numbers overlapped at full precision
        ax.locator_params(axis="x", nbins=4)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 3), useOffset=True)
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))  # runs are counted
    xi = [float(r["max_abs_xi"]) for r in good]
    if xi and max(xi) >= 0.5:
        axes[0].axvline(1.0, color="k", ls="--", lw=1.0, label="bound |e/rho| = 1")
    elif xi:
        axes[0].plot([], [], " ", label=f"all below the bound |e/rho| = 1 (max {max(xi):.3g})")
    if xi:
        axes[0].legend(fontsize=8, loc="best")
    _io.write_figure(path, fig)
    plt.close(fig)


#: The smallest simulated time a run of a sweep may ask for [s]: each scenario's metrics need
#: rows over a quarter of the run, at its log rate.
MIN_DURATION = {"paper-1d": 0.1, "youbots-3d": 0.1, "team-file": 0.1}

_MANIFEST = "manifest.json"
_LOCK = ".sweep.lock"
#: What a sweep's folder holds (its lock while a sweep writes it).
_SWEEP_FILES = (_MANIFEST, "sweep.csv", "summary.json", "histogram.png", _LOCK)


def _is_sweeps(name: str) -> bool:
    """Whether a file of that name is a sweep's own (or a killed writer's temporary one)."""
    return name in _SWEEP_FILES or name.startswith(tuple(f".{f}.tmp-" for f in _SWEEP_FILES))


def check_sweep(
    scenario, runs, deviation, duration=None, workers=2, plant="pinocchio", scheduler=None,
    team_file=None,
):  # fmt: skip
    """Validate a sweep's arguments (the checks :func:`run_sweep` makes first).

    Returns:
        The ``team-file`` scenario's :class:`~coopctrl.scenarios.team_file.TeamFile`, read
        and checked whole; else ``None``.

    Raises:
        ConfigurationError: naming the argument and what is allowed.
    """
    from ..sim.engines import ENGINES

    if scenario not in SCENARIOS:
        raise ConfigurationError(
            f"scenario must be one of {', '.join(SCENARIOS)}, got {scenario!r}"
        )
    if (scenario == "team-file") != (team_file is not None):
        raise ConfigurationError(
            "team_file: the team-file scenario's file, required there and for no other"
            f" scenario ({scenario})"
        )
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ConfigurationError(f"runs must be an integer >= 1, got {runs!r}")
    if not (isinstance(deviation, (int, float)) and 0.0 <= deviation < 1.0):
        raise ConfigurationError(f"deviation must be in [0, 1), got {deviation!r}")
    if duration is not None and not (
        isinstance(duration, (int, float)) and math.isfinite(duration)
        and duration >= MIN_DURATION[scenario]
    ):  # fmt: skip
        raise ConfigurationError(
            f"duration must be at least {MIN_DURATION[scenario]:g} s for {scenario}, got"
            f" {duration!r}"
        )
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigurationError(f"workers must be an integer >= 1, got {workers!r}")
    if plant not in ENGINES:
        raise ConfigurationError(f"plant must be one of {', '.join(ENGINES)}, got {plant!r}")
    if scenario == "paper-1d" and plant != "pinocchio":
        raise ConfigurationError("plant: paper-1d runs on its own 1-D plant; --plant is for 3-D")
    if plant == "mujoco":
        from ..sim.mujoco_plant import import_mujoco

        import_mujoco()  # a missing extra is one line now, not a failed row per seed
    if scheduler is not None:
        _scheduler_endpoint(scheduler)
    if team_file is None:
        return None
    from .team_file import read_team_file

    read = read_team_file(team_file)
    if read.run["sensing"] != "sampled":
        raise ConfigurationError(
            f"{read.path.name}: run.sensing: a sweep's sensor scales are read by sampled"
            f" sensing ('sampled'), got {read.run['sensing']!r}"
        )
    return read


def _scheduler_endpoint(scheduler) -> tuple[str, int] | None:
    """``(host, port)`` of a Dask scheduler address ``tcp://host:port`` or ``tls://host:port``;
    ``None`` for an ``inproc://`` one (a scheduler in this process).

    Raises:
        ConfigurationError: any other form, or a port outside 1..65535.
    """
    if re.fullmatch(r"inproc://\S+", str(scheduler)):
        return None
    match = re.fullmatch(r"(?:tcp|tls)://([A-Za-z0-9.\-]+|\[[0-9A-Fa-f:]+\]):(\d{1,5})",
                         str(scheduler))  # fmt: skip
    if match is None or not 1 <= int(match.group(2)) <= 65535:
        raise ConfigurationError(
            f"scheduler: an address tcp://HOST:PORT or tls://HOST:PORT (port 1 to 65535), got"
            f" {scheduler!r}"
        )
    return match.group(1).strip("[]"), int(match.group(2))


def _reach_scheduler(scheduler: str) -> None:
    """Open and close a TCP connection to the scheduler, before anything is written.

    Raises:
        ClusterError: nothing answers there within 5 s.
    """
    from ..errors import ClusterError

    endpoint = _scheduler_endpoint(scheduler)
    if endpoint is None:
        return
    host, port = endpoint
    try:
        socket.create_connection((host, port), timeout=5.0).close()
    except OSError as exc:
        raise ClusterError(
            f"cannot reach the Dask scheduler {scheduler}: {exc.strerror or exc}; nothing was"
            " written"
        ) from None


@contextlib.contextmanager
def _folder_lock(out: Path):
    """One writer per sweep folder: a lock file holding the owner's pid. A lock whose owner is
    gone (a killed sweep) is taken over."""
    out.mkdir(parents=True, exist_ok=True)
    lock = out / _LOCK
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                owner = int(lock.read_text().strip() or 0)
            except (OSError, ValueError):
                owner = 0
            if owner and _alive(owner):
                raise ConfigurationError(
                    f"--out: {out} is being written by another sweep (pid {owner}); wait for it"
                    " or use another folder"
                ) from None
            lock.unlink(missing_ok=True)  # stale: its sweep was killed
            continue
        with os.fdopen(fd, "w") as handle:
            handle.write(f"{os.getpid()}\n")
        break
    try:
        yield
    finally:
        lock.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _check_manifest(out: Path, manifest: dict) -> None:
    """Refuse to resume a sweep whose parameters differ (naming them); else record them."""
    path = out / _MANIFEST
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            old = None
        if not isinstance(old, dict):
            raise ConfigurationError(f"--out: {path} is unreadable; use another folder")
        differ = sorted(k for k in manifest if old.get(k) != manifest[k])
        if differ:
            what = ", ".join(f"{k} {old.get(k)!r} (now {manifest[k]!r})" for k in differ)
            raise ConfigurationError(
                f"--out: {out} holds a sweep with other parameters: {what}; use another folder"
            )
    elif (out / "sweep.csv").exists():
        raise ConfigurationError(
            f"--out: {out} holds a sweep.csv without its {_MANIFEST}; use another folder"
        )
    else:
        others = sorted(p.name for p in out.iterdir() if not _is_sweeps(p.name))
        if others:  # another command's results: a sweep would mix its files into them
            listed = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
            raise ConfigurationError(
                f"--out: {out} holds files that are not a sweep's ({listed}); a sweep writes and"
                " resumes in a folder of its own: use another one"
            )
        _io.write_json(path, manifest)


def run_sweep(
    scenario: str,
    runs: int,
    deviation: float,
    out_dir: str | Path,
    scheduler: str | None = None,
    duration: float | None = None,
    workers: int = 2,
    progress: bool = False,
    plant: str = "pinocchio",
    team_file: str | Path | None = None,
) -> dict:
    """Run (or resume) a sweep into ``out_dir`` and return its summary.

    The folder holds ``manifest.json`` (the sweep's parameters: a rerun with other ones is
    refused), ``sweep.csv`` (one row per seed, rewritten atomically after every run),
    ``summary.json`` and ``histogram.png``; one sweep writes to it at a time (a lock file with
    its pid). Resuming skips the seeds done and retries the seeds whose row failed. The summary
    counts the rows of the CSV as written.

    Args:
        scenario: one of :data:`SCENARIOS`.
        runs: number of seeds, ``0 .. runs - 1``.
        deviation: largest relative deviation ``D`` in [0, 1).
        out_dir: the sweep's folder.
        scheduler: address of an existing Dask scheduler (``tcp://host:port``); default an
            in-process ``LocalCluster`` of ``workers`` processes.
        duration: simulated time of each run [s]; default the scenario's.
        workers: LocalCluster workers, >= 1.
        progress: show a progress bar.
        plant: the engine of a 3-D scenario (:data:`~coopctrl.sim.engines.ENGINES`).
        team_file: the ``team-file`` scenario's file (its SHA-256 in the manifest: a rerun
            with the file changed is refused).

    Raises:
        ConfigurationError: bad arguments, a folder another sweep writes or that holds another
            sweep. ClusterError: the Dask scheduler was lost (the rows done are kept).
    """
    read = check_sweep(scenario, runs, deviation, duration, workers, plant, scheduler, team_file)
    if scheduler is not None:
        _reach_scheduler(scheduler)
    out = Path(out_dir)
    csv_path = out / "sweep.csv"
    header = columns(scenario, () if read is None else tuple(r.name for r in read.robots))
    manifest = {"scenario": scenario, "deviation": float(deviation), "plant": plant,
                "duration": None if duration is None else float(duration)}  # fmt: skip
    if read is not None:
        import hashlib

        team_file = str(read.path.resolve())
        manifest["team_file"] = team_file
        manifest["team_file_sha256"] = hashlib.sha256(read.path.read_bytes()).hexdigest()
    with _folder_lock(out):
        _check_manifest(out, manifest)
        rows = read_rows(csv_path)
        if rows and set(rows[0]) != set(header):
            raise ConfigurationError(
                f"{csv_path} holds another scenario's sweep; use another --out"
            )
        rows = [r for r in rows if not str(r.get("error", ""))]  # failed seeds are retried
        done = {int(r["seed"]) for r in rows}
        todo = [seed for seed in range(int(runs)) if seed not in done]
        start = time.perf_counter()
        if todo:
            _run_on_dask(scenario, todo, deviation, duration, plant, scheduler, workers, progress,
                         rows, csv_path, header, team_file)  # fmt: skip
        elif not csv_path.exists():
            _write_csv(csv_path, header, rows)
        written = [r for r in read_rows(csv_path) if int(r["seed"]) < runs]  # what the CSV holds
        summary = _summary(scenario, written, deviation, time.perf_counter() - start)
        _io.write_json(out / "summary.json", summary)
        _histogram(out / "histogram.png", scenario, written, deviation)
    return summary


def _run_on_dask(scenario, todo, deviation, duration, plant, scheduler, workers, progress, rows,
                 csv_path, header, team_file=None) -> None:  # fmt: skip
    """Run the seeds ``todo`` on Dask, appending each row and rewriting the CSV as it comes."""

    def keep(row: dict) -> None:
        rows.append(row)
        _write_csv(csv_path, header, rows)

    n = len(todo)
    dask_map(sweep_run, [[scenario] * n, todo, [deviation] * n, [duration] * n, [plant] * n,
                         [team_file] * n],
             scheduler, workers, keep, f"sweep {scenario}" if progress else None,
             lambda done: f"they are kept in {csv_path}, rerun to resume")  # fmt: skip


def dask_map(function, arguments, scheduler=None, workers: int = 2, on_result=None,
             progress: str | None = None, kept=None) -> None:  # fmt: skip
    """Map ``function`` over the argument lists ``arguments`` on Dask (as ``client.map``),
    calling ``on_result(result)`` for each result as it comes (in completion order).

    Args:
        function: a picklable function that never raises (its failures are in its result).
        arguments: one list per positional argument, of equal lengths.
        scheduler: ``tcp://HOST:PORT`` of a running cluster, or ``None`` for an in-process
            ``LocalCluster`` of ``workers`` processes (one thread each).
        progress: a tqdm bar's label, or ``None`` for none.
        kept: ``kept(done)`` says what is kept of the results so far, for the error of a lost
            cluster.

    Raises:
        ClusterError: the scheduler cannot be reached or is lost (one line).
    """
    import logging

    from distributed import Client, LocalCluster, as_completed

    from ..errors import ClusterError

    # a lost scheduler is the one line raised below, not 37 lines of Dask's logs
    quiet = [logging.getLogger(name) for name in list(logging.root.manager.loggerDict)
             if name.startswith("distributed")] + [logging.getLogger("distributed")]  # fmt: skip
    levels = [logger.level for logger in quiet]
    for logger in quiet:
        logger.setLevel(logging.CRITICAL + 1)
    cluster = client = bar = None
    done = 0
    try:
        try:
            if scheduler is None:
                cluster = LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=True,
                    dashboard_address=None,
                    silence_logs=logging.CRITICAL,  # the workers' own loggers, shutdown included
                )  # fmt: skip
                client = Client(cluster)
            else:
                client = Client(scheduler, timeout="20s")
        except OSError as exc:
            raise ClusterError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(arguments[0]), desc=progress, unit="run")
        futures = client.map(function, *arguments, pure=False)
        try:
            for future in as_completed(futures):
                result = future.result()
                done += 1
                if on_result is not None:
                    on_result(result)
                if bar is not None:
                    bar.update(1)
        except Exception as exc:  # the function never raises: this is the cluster failing
            where = scheduler or "the local cluster"
            what = "" if kept is None else f"; {kept(done)}"
            raise ClusterError(
                f"lost the Dask scheduler {where} ({type(exc).__name__}) after {done} rows{what}"
            ) from None
    finally:
        if bar is not None:
            bar.close()
        for closing in (client, cluster):
            if closing is not None:
                with contextlib.suppress(Exception):
                    closing.close()
        for logger, level in zip(quiet, levels):
            logger.setLevel(level)
