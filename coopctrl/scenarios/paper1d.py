"""The paper's 1-D comparison (Sec. V, Figs. 5-9) as a function and its output files.

Six runs: the follower's estimator in {proposed, kosuge, explicit} times the controllers' model in
{exact, deviated}. ``proposed`` is the prescribed-performance estimator (21)-(23); ``kosuge`` the
*reconstruction* of the baseline [14] in :class:`~coopctrl.estimation.KosugeBaseline`;
``explicit`` the explicit-communication reference (the follower is told ``x_dl``).

Deviation pattern (``deviated`` runs), drawn once from ``seed`` and shared by the three
estimators: every mass a controller believes (each robot's own mass and each robot's object mass)
is the true one times ``1 + model_deviation * sigma``, and each robot's force reading is the true
force times ``1 + force_deviation * sigma``, each ``sigma`` an independent random sign (so every
believed quantity is off by exactly the stated fraction). The ``exact`` runs use true values.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import multiprocessing.connection
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _io
from ..config import check_run_size, option, positive
from ..control import ImpedanceLaw
from ..errors import ConfigurationError, CoopCtrlError
from ..estimation import (
    ExplicitReference,
    ExponentialPerformance,
    KosugeBaseline,
    PrescribedPerformanceEstimator,
)
from ..sim.line import LineFollower, LineLeader, LinePlant, LineResult
from ..trajectory import Sinusoid
from ._report import metrics_table

__all__ = ["Paper1DConfig", "Paper1DRun", "Paper1DStudy", "run_paper_1d", "ESTIMATORS", "MODELS"]

ESTIMATORS = ("proposed", "kosuge", "explicit")
MODELS = ("exact", "deviated")


#: The largest ``rate dt`` the study's RK4 integration accepts (its real-axis edge is 2.79).
RK4_RATE_LIMIT = 2.5


@dataclass(frozen=True)
class Paper1DConfig:
    """Settings of the 1-D study. Values marked (paper) are the paper's; the others it does not
    give, and were chosen here (see the README)."""

    duration: float = option(20.0, "simulated time of each run [s]", positive, "> 0")
    dt: float = option(1e-3, "sample period and RK4 step [s]", positive, "> 0")
    amplitude: float = option(
        0.5, "x_dl = offset + amplitude sin(omega t): amplitude [m]",
        lambda x: 0 <= x <= 100, "in [0, 100]",
    )  # fmt: skip
    omega: float = option(1.0, "angular frequency of x_dl [rad/s]", lambda x: 0 <= x <= 100,
                          "in [0, 100]")  # fmt: skip
    offset: float = option(0.0, "centre of x_dl [m]", lambda x: abs(x) <= 1e3, "in [-1e3, 1e3]")
    m_object: float = option(2.0, "true object mass [kg]", lambda x: 1e-3 <= x <= 1e4,
                             "in [1e-3, 1e4]")  # fmt: skip
    m_leader: float = option(10.0, "true leader mass [kg]", lambda x: 1e-3 <= x <= 1e4,
                             "in [1e-3, 1e4]")  # fmt: skip
    m_follower: float = option(10.0, "true follower mass [kg]", lambda x: 1e-3 <= x <= 1e4,
                               "in [1e-3, 1e4]")  # fmt: skip
    c_leader: float = option(
        0.5, "leader's load share c_l (paper); c_f = 1 - c_l", lambda x: 0 < x < 1, "in (0, 1)"
    )
    D: float = option(2.0, "damping gain D (paper) [1/s]", positive, "> 0")
    K: float = option(1.0, "stiffness gain K (paper) [1/s^2]", positive, "> 0")
    k: float = option(0.5, "estimator gain k of (22) (paper) [m/s]", positive, "> 0")
    rho0: float = option(0.5, "rho(0) = rho0 (paper: 0.49 + 0.01) [m]", positive, "> 0")
    rho_inf: float = option(0.01, "ultimate bound rho_inf (paper) [m]", positive, "> 0 and < rho0")
    s: float = option(1.0, "convergence rate s of rho(t) (paper) [1/s]", positive, "> 0")
    a: float = option(2.0, "baseline velocity gain a (paper) [1/s]", positive, "> 0")
    b: float = option(1.0, "baseline position gain b (paper) [1/s^2]", positive, "> 0")
    model_deviation: float = option(
        0.05, "relative error of believed masses (paper: 5 %)", lambda x: 0 <= x < 1, "in [0, 1)"
    )
    force_deviation: float = option(
        0.05, "relative error of force readings (paper: 5 %)", lambda x: 0 <= x < 1, "in [0, 1)"
    )
    force_dropout_rate: float = option(0.0, "fraction of samples whose force reading is lost "
                                       "(NaN; the last finite one is held)",
                                       lambda x: 0 <= x < 1, "in [0, 1)")  # fmt: skip
    seed: int = option(0, "seed of the deviation signs and dropouts", lambda x: x >= 0, ">= 0")
    max_steps: int = option(1_000_000, "largest duration/dt of a run (time and memory bound)",
                            lambda x: x >= 1, ">= 1")  # fmt: skip
    csv_every: int = option(10, "CSV rows every this many steps (10: 100 Hz at 1 ms)",
                            lambda x: x >= 1, ">= 1")  # fmt: skip

    def __post_init__(self) -> None:
        if self.rho_inf >= self.rho0:
            raise ConfigurationError(
                f"rho_inf: must be > 0 and < rho0 = {self.rho0}, got {self.rho_inf!r}"
            )
        check_run_size(self.duration, self.dt, self.max_steps)
        # RK4 is stable on the real axis up to rate dt = 2.79: the loop's fastest rates are the
        # estimator's 2k/((1 - w_f) rho_inf) (docs/design.md Sec. 4.2), D and sqrt(K)
        w_f = (1.0 + self.c_follower) / 3.0
        rates = {
            "k": 2.0 * self.k / ((1.0 - w_f) * self.rho_inf),
            "D": self.D,
            "K": math.sqrt(self.K),
            "a": self.a,
            "b": math.sqrt(self.b),
        }
        name, rate = max(rates.items(), key=lambda item: item[1])
        if rate * self.dt > RK4_RATE_LIMIT:
            raise ConfigurationError(
                f"dt: {self.dt:g} s is too long for {name} = {getattr(self, name):g} (a rate of"
                f" {rate:.3g}/s; RK4 needs rate dt <= {RK4_RATE_LIMIT}): use dt <="
                f" {RK4_RATE_LIMIT / rate:.3g} s"
            )

    @property
    def c_follower(self) -> float:
        """``c_f = 1 - c_l`` (16)."""
        return 1.0 - self.c_leader


@dataclass(frozen=True)
class Paper1DRun:
    """One run of the study: its signals and its metrics."""

    estimator: str
    model: str
    result: LineResult
    #: ``e = (x_o - x_df)/(1 - w_f)`` of the proposed estimator, on this run's estimate [m].
    e: np.ndarray
    #: ``rho(t)`` of the proposed estimator [m].
    rho: np.ndarray
    metrics: dict

    @property
    def name(self) -> str:
        """``<estimator>-<model>``."""
        return f"{self.estimator}-{self.model}"

    def log(self):
        """The run as a log of the 3-D runner (:class:`~coopctrl.sim.runner.ClosedChainLog`),
        everything along the world's x axis: what its recording holds (each robot one
        prismatic joint at the object, no orientation, no effort limits; ``e/rho`` and ``rho``
        of the proposed estimator on x, NaN elsewhere)."""
        from ..safety import Faults
        from ..sim.runner import ClosedChainLog

        r = self.result
        K, n = r.t.size, r.x_ref.shape[1]
        zeros = np.zeros(K)

        def on_x(values, rest=0.0):  # (K, n) along x -> (K, n, 6)
            out = np.full((K, n, 6), rest)
            out[:, :, 0] = values
            return out

        read = on_x(r.F_read)
        read[np.isnan(r.F_read)] = np.nan  # a lost reading: NaN, as the 3-D runner logs it
        bounded = self.estimator == "proposed"
        xi = np.full((K, n), np.nan)
        rho = np.full((K, n), np.nan)
        if bounded:
            xi[:, 1], rho[:, 1] = self.e / self.rho, self.rho
        lost = np.isnan(r.F_read)
        return ClosedChainLog(
            t=r.t,
            q=np.column_stack([*[r.x_o] * (n + 1), *[zeros] * 5, zeros + 1.0]),  # object last
            p_o=np.column_stack([r.x_o, zeros, zeros]),
            R_o=np.broadcast_to(np.eye(3), (K, 3, 3)).copy(),
            xd_o=np.column_stack([r.xd_o, *[zeros] * 5]),
            wrench_true=on_x(r.F),
            wrench_read=read,
            tau=[r.U[:, i : i + 1] for i in range(n)],
            errors=on_x(r.x_o[:, None] - r.x_ref),
            xi=on_x(xi, np.nan),
            constraint_error=zeros,
            v=np.column_stack([r.xd_o] * n),
            rho=on_x(rho, np.nan),
            safe_mode=np.zeros((K, n), bool),
            sensor_faults=np.cumsum(lost, axis=0),
            loop_gains=[None] * n,
            engine="line",
            nq_robots=[1] * n,
            joint_limits=(np.full(n, -np.inf), np.full(n, np.inf)),
            effort_limits=[np.full(1, np.inf) for _ in range(n)],
            faults=[dataclasses.asdict(Faults(dropouts=int(f))) for f in r.sensor_faults],
        )

    def csv_text(self, every: int = 1) -> str:
        """The run as CSV with columns ``t,x_o,x_dl,x_df,e,rho,U_l,U_f,F_l,F_f``, one row every
        ``every`` steps (the last step always)."""
        r = self.result
        table = np.column_stack(
            [r.t, r.x_o, r.x_ref[:, 0], r.x_ref[:, 1], self.e, self.rho, r.U, r.F]
        )
        rows = np.unique(np.r_[np.arange(0, len(table), every), len(table) - 1])
        table = table[rows]
        header = "t,x_o,x_dl,x_df,e,rho,U_l,U_f,F_l,F_f"
        lines = [header]
        lines += [",".join(f"{v:.9g}" for v in row) for row in table]
        return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Paper1DStudy:
    """All six runs, the configuration, and the deviations that were drawn."""

    config: Paper1DConfig
    runs: dict[str, Paper1DRun]
    deviations: dict
    wall_time_s: float

    def metrics(self) -> dict:
        """``{"runs": {name: metrics}}`` plus the deviations drawn and the wall time."""
        return {
            "runs": {name: run.metrics for name, run in self.runs.items()},
            "deviations": self.deviations,
            "wall_time_s": self.wall_time_s,
            "config": dataclasses.asdict(self.config),
        }

    def write(self, out_dir: str | Path, record: int | None = None) -> list[Path]:
        """Write the CSVs, ``metrics.json`` and Figs. 6-9 into ``out_dir`` (atomically); with
        ``record`` (every how many samples) each run as a recording ``<run>.mcap``
        (:meth:`Paper1DRun.log`, robots ``leader`` and ``follower`` on the x axis)."""
        from ..viz.figures import close_figure, paper_1d_figures  # matplotlib only here

        out = Path(out_dir)
        written = [
            _io.write_text(out / f"{name}.csv", run.csv_text(self.config.csv_every))
            for name, run in self.runs.items()
        ]
        if record is not None:
            import json

            import pinocchio as pin

            from ..sim.recording import RobotTopics, write_recording

            robots = [RobotTopics.on_a_line("leader"), RobotTopics.on_a_line("follower")]
            at_the_object = [pin.SE3.Identity()] * 2
            config = json.dumps(dataclasses.asdict(self.config), indent=2).encode()
            for name, run in self.runs.items():
                attachments = {"metrics.json": json.dumps(run.metrics, indent=2).encode(),
                               "config.json": config}  # fmt: skip
                written.append(write_recording(out / f"{name}.mcap", run.log(), robots,
                                               at_the_object, attachments=attachments,
                                               every=record))  # fmt: skip
        written.append(_io.write_json(out / "metrics.json", self.metrics()))
        for filename, fig in paper_1d_figures(self).items():
            written.append(_io.write_figure(out / filename, fig))
            close_figure(fig)
        return written

    def summary_table(self) -> str:
        """A fixed-width table of the metrics, one row per run."""
        cols = [
            ("max_abs_xi", "max|e/rho|", "{:10.3f}"),
            ("estimation_error_final", "est.err[m]", "{:10.2e}"),
            ("tracking_error_final", "track.err[m]", "{:12.2e}"),
            ("peak_control_leader", "max|U_l|[N]", "{:11.2f}"),
            ("peak_control_follower", "max|U_f|[N]", "{:11.2f}"),
            ("peak_force_leader", "max|F_l|[N]", "{:11.2f}"),
            ("peak_force_follower", "max|F_f|[N]", "{:11.2f}"),
        ]
        return metrics_table({n: r.metrics for n, r in self.runs.items()}, cols, 18)


def _deviations(cfg: Paper1DConfig) -> dict:
    """Believed-mass factors and force-sensor scales of the deviated runs, from ``seed``."""
    signs = np.random.default_rng(cfg.seed).choice([-1.0, 1.0], size=6)
    dm, df = cfg.model_deviation, cfg.force_deviation
    return {
        "m_leader_factor": 1.0 + dm * signs[0],
        "m_object_factor_leader": 1.0 + dm * signs[1],
        "m_follower_factor": 1.0 + dm * signs[2],
        "m_object_factor_follower": 1.0 + dm * signs[3],
        "force_scale_leader": 1.0 + df * signs[4],
        "force_scale_follower": 1.0 + df * signs[5],
    }


def _final(values: np.ndarray) -> float:
    """Largest absolute value over the last quarter of a run."""
    tail = values[3 * len(values) // 4 :]
    return float(np.max(np.abs(tail)))


def _run_one(cfg: Paper1DConfig, estimator: str, model: str, dev: dict) -> Paper1DRun:
    trajectory = Sinusoid(cfg.offset, cfg.amplitude, cfg.omega)
    performance = ExponentialPerformance(cfg.rho0, cfg.rho_inf, cfg.s)
    c_l, c_f = cfg.c_leader, cfg.c_follower
    if estimator == "proposed":
        est = PrescribedPerformanceEstimator(performance, cfg.k, c=c_f, n_robots=2)
    elif estimator == "kosuge":
        est = KosugeBaseline(cfg.a, cfg.b)
    else:
        est = ExplicitReference(trajectory)
    one = dict.fromkeys(dev, 1.0)
    f = dev if model == "deviated" else one
    leader = LineLeader(
        ImpedanceLaw(cfg.D, cfg.K, c_l),
        cfg.m_leader * f["m_leader_factor"],
        cfg.m_object * f["m_object_factor_leader"],
        trajectory,
    )
    follower = LineFollower(
        ImpedanceLaw(cfg.D, cfg.K, c_f),
        cfg.m_follower * f["m_follower_factor"],
        cfg.m_object * f["m_object_factor_follower"],
        est,
        allow_communication=estimator == "explicit",
    )
    plant = LinePlant(
        cfg.m_object,
        [cfg.m_leader, cfg.m_follower],
        force_scales=[f["force_scale_leader"], f["force_scale_follower"]],
        dropout_rate=cfg.force_dropout_rate,
        seed=cfg.seed,
    )
    x_o0 = float(trajectory.evaluate(0.0)[0])
    result = plant.simulate([leader, follower], cfg.duration, cfg.dt, x_o0)

    w_f = (1.0 + c_f) / 3.0
    x_dl, x_df = result.x_ref[:, 0], result.x_ref[:, 1]
    e = (result.x_o - x_df) / (1.0 - w_f)
    rho = performance.value(result.t)
    metrics = {
        "max_abs_xi": float(np.max(np.abs(e) / rho)),
        "estimation_error_final": _final(x_dl - x_df),
        "tracking_error_final": _final(result.x_o - x_dl),
        "peak_control_leader": float(np.max(np.abs(result.U[:, 0]))),
        "peak_control_follower": float(np.max(np.abs(result.U[:, 1]))),
        "peak_force_leader": float(np.max(np.abs(result.F[:, 0]))),
        "peak_force_follower": float(np.max(np.abs(result.F[:, 1]))),
        "sensor_faults": int(result.sensor_faults.sum()),
    }
    return Paper1DRun(estimator, model, result, e, rho, metrics)


def _end_with_parent() -> None:
    """In a worker: ask Linux to end it if its parent dies (even by SIGKILL, which the parent
    cannot catch); elsewhere nothing."""
    import ctypes
    import signal

    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the CLI's handler, inherited by fork


def _run_in_child(send, cfg: Paper1DConfig, estimator: str, model: str, dev: dict) -> None:
    """A worker process: one run, its result (or its error) sent back through ``send``."""
    _end_with_parent()
    try:
        send.send((True, _run_one(cfg, estimator, model, dev)))
    except BaseException as exc:  # any: the parent raises it
        send.send((False, exc))
    finally:
        send.close()


def _in_processes(cfg: Paper1DConfig, jobs, dev: dict, workers: int, progress) -> dict:
    """The runs of ``jobs`` in forked processes, at most ``workers`` at once, each answering
    through its own pipe: ``{job index: run}``. The first failure is raised; on any exit (a
    signal included) the processes still running are killed, so none outlives the study.
    (A ``multiprocessing.Pool`` was used before: its ``terminate()`` after a failed run hung
    for good in one CI run, waiting for a queue lock an idle worker held as it was killed.)"""
    context = multiprocessing.get_context("fork")  # the runs share nothing but cfg
    waiting, running, done = list(enumerate(jobs)), {}, {}
    try:
        while waiting or running:
            while waiting and len(running) < workers:
                index, (estimator, model) = waiting.pop(0)
                receive, send = context.Pipe(duplex=False)
                process = context.Process(target=_run_in_child, daemon=True,
                                          args=(send, cfg, estimator, model, dev))  # fmt: skip
                process.start()
                send.close()
                running[receive] = (index, process)
            for receive in multiprocessing.connection.wait(list(running)):
                index, process = running.pop(receive)
                try:
                    ok, result = receive.recv()
                except EOFError:
                    process.join()
                    raise CoopCtrlError(
                        f"the {' '.join(jobs[index])} run's process ended without a result"
                        f" (exit code {process.exitcode})"
                    ) from None
                finally:
                    receive.close()
                process.join()
                if not ok:
                    raise result
                done[index] = result
                if progress is not None:
                    progress(result.name)
    finally:
        for _, process in running.values():
            process.kill()
            process.join()
    return done


def run_paper_1d(
    config: Paper1DConfig | None = None, progress=None, workers: int | None = None
) -> Paper1DStudy:
    """Run the six runs of the 1-D study.

    The runs are independent; they are spread over ``workers`` processes (default: the CPU
    count, at most six; 1 runs them in this process).

    Args:
        config: the settings; the defaults reproduce the paper's values where it gives them.
        progress: optional callable ``progress(name)`` called after each run (for progress bars).
        workers: number of processes.

    Returns:
        The study, whose :meth:`Paper1DStudy.write` writes the files.
    """
    cfg = config or Paper1DConfig()
    dev = _deviations(cfg)
    jobs = [(estimator, model) for estimator in ESTIMATORS for model in MODELS]
    workers = min(len(jobs), os.cpu_count() or 1) if workers is None else int(workers)
    start = time.perf_counter()
    runs = {}
    if workers <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        for estimator, model in jobs:
            run = _run_one(cfg, estimator, model, dev)
            runs[run.name] = run
            if progress is not None:
                progress(run.name)
    else:
        done = _in_processes(cfg, jobs, dev, workers, progress)
        runs = {done[i].name: done[i] for i in range(len(jobs))}  # in the jobs' order
    wall = time.perf_counter() - start
    return Paper1DStudy(cfg, runs, dev, wall)
