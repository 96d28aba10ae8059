"""The ``coopctrl`` command line.

Exit status: 0 on success, 2 on bad input found before anything runs (one line on stderr, no
traceback), 1 on a failure of a run (one line; set ``COOPCTRL_DEBUG=1`` for the traceback),
130 on Ctrl-C, 143 on SIGTERM (every worker process the command started is ended first).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import re
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

from . import __version__
from .errors import (
    ClusterError,
    ConfigurationError,
    CoopCtrlError,
    SensorFaultError,
    SimulationDivergedError,
    _without_source_locations,
)

__all__ = ["main", "console"]


#: The epilog's head of a command whose settings are a flat TOML file.
_CONFIG_KEYS = "Config keys (flat TOML, all optional; default, meaning):\n"


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


class _PercentBar:
    """A tqdm bar on stderr (terminal only, not with --quiet), in percent, fed the fraction in
    [0, 1] done of each named part (a run, say)."""

    def __init__(self, parts: int, desc: str, quiet: bool) -> None:
        self._bar = None
        self._done: dict[str, int] = {}
        if not quiet and sys.stderr.isatty():
            from tqdm import tqdm

            self._bar = tqdm(total=100 * parts, desc=desc, unit="%", leave=False, file=sys.stderr)

    def __call__(self, fraction: float, part: str = "") -> None:
        if self._bar is not None:
            step = int(fraction * 100) - self._done.get(part, 0)
            self._done[part] = self._done.get(part, 0) + step
            if part:
                self._bar.set_postfix_str(part)
            self._bar.update(step)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


class _RunFailedError(Exception):
    """A failure during a run (exit 1), as opposed to bad input found before it (exit 2)."""


class _TerminatedError(BaseException):
    """SIGTERM arrived: unwind (ending every worker started) and exit 143."""


def _on_sigterm(signum, frame):
    raise _TerminatedError


@contextlib.contextmanager
def _running(bar=None):
    """The run phase of a command: its input was valid, so a coopctrl error raised from here on
    (a controller refusing a state, an estimator at its limits, a divergence) is a failure of
    the run, exit 1; only a configuration found impossible while building (an unreachable
    grasp, an unstable estimator gain) stays bad input, exit 2."""
    try:
        yield
    except (SimulationDivergedError, SensorFaultError, ClusterError, ConfigurationError):
        raise  # a failure, or a configuration found wrong while building: exit 1 or 2
    except CoopCtrlError as exc:
        raise _RunFailedError(f"{type(exc).__name__}: {exc}") from exc
    finally:
        if bar is not None:
            bar.close()


def _write(out, metrics, write) -> None:
    """Check the results are finite (a run that diverged writes nothing and exits 1), then
    write the whole set at once (staged, then renamed: a failure keeps the previous set)."""
    from ._io import check_finite, write_result_set

    check_finite(metrics)
    write_result_set(out, write)


def _say(args, text: str) -> None:
    if not args.quiet:
        print(text)


def _cmd_paper_1d(args) -> int:
    from .config import load_config
    from .scenarios.paper1d import ESTIMATORS, MODELS, Paper1DConfig, run_paper_1d

    cfg = load_config(Paper1DConfig, args.config)  # validated before anything is written
    bar = _PercentBar(len(ESTIMATORS) * len(MODELS), "paper-1d", args.quiet)
    with _running(bar):
        study = run_paper_1d(cfg, progress=lambda name: bar(1.0, name))
    _write(args.out, study.metrics(), lambda out: study.write(out, record=_recording(args)))
    _say(args, study.summary_table())
    _say(args, f"six runs in {study.wall_time_s:.2f} s wall time; results in {args.out}")
    return 0


def _paper_1d_parser(sub) -> None:
    """The ``paper-1d`` command's parser: its options and help."""
    from .config import describe_config
    from .scenarios.paper1d import Paper1DConfig

    p = sub.add_parser(
        "paper-1d",
        help="the paper's 1-D comparison: proposed vs baseline vs explicit, exact vs deviated",
        description="Run the six runs of the paper's 1-D study (Sec. V) and write "
        "<estimator>-<model>.csv, metrics.json and fig6-fig9 PNGs into --out.",
        epilog=_CONFIG_KEYS + describe_config(Paper1DConfig),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, type=str, help="output folder (created if absent)")
    p.add_argument("--config", type=Path, default=None, help="flat TOML file of settings")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    _add_record_options(p)
    p.set_defaults(func=_cmd_paper_1d)


def _cmd_youbots_3d(args) -> int:
    from .config import load_config
    from .scenarios.youbots3d import RUNS, Youbots3DConfig, run_youbots_3d

    overrides = {} if args.duration is None else {"duration": args.duration}
    cfg = load_config(Youbots3DConfig, args.config, **overrides)
    view = None
    if args.viz:  # stream the runs as they are computed, then replay the exact run
        from .viz.meshcat_view import LiveView

        view = LiveView(on_start=lambda url: print(f"meshcat viewer (live): {url}", flush=True))
    bar = _PercentBar(len(RUNS), "youbots-3d", args.quiet)
    try:
        with _running(bar):
            study = run_youbots_3d(
                cfg,
                progress=lambda name, fraction: bar(fraction, name),
                plant=args.plant,
                observer=view,
            )
        record = _recording(args)
        _write(args.out, study.metrics(),
               lambda out: study.write(out, animation=not args.viz, record=record))  # fmt: skip
        _say(args, study.summary_table())
        _say(args, f"{len(study.runs)} runs in {study.wall_time_s:.1f} s; results in {args.out}")
        if view is not None:
            run = study.runs["exact"]
            print(f"{view.frames} frames drawn live at {view.url}")
            with contextlib.suppress(EOFError):
                input("press Enter to replay the exact run ")
            view.replay(run.log.t, run.log.q)
    finally:
        if view is not None:
            view.close()
    return 0


def _youbots_3d_parser(sub) -> None:
    """The ``youbots-3d`` command's parser: its options and help."""
    from .config import describe_config
    from .scenarios.youbots3d import Youbots3DConfig

    p = sub.add_parser(
        "youbots-3d",
        help="two youBots carry a box along a 3-D trajectory (Pinocchio or MuJoCo plant)",
        description="Run the two-youBot scenario (exact, deviated and ideal-sensing runs) and "
        "write metrics.json, figures and animation.html (a standalone meshcat page) into --out.",
        epilog=_CONFIG_KEYS + describe_config(Youbots3DConfig),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_run_options(p, duration_default=20.0)
    p.add_argument(
        "--viz",
        action="store_true",
        help="draw the runs live in the meshcat viewer (its URL is printed at the first frame)"
        " as they are computed, then replay the exact run, instead of writing animation.html",
    )
    p.set_defaults(func=_cmd_youbots_3d)


def _run_team_command(args, run_fn, label: str, defaults=None) -> int:
    from .config import load_config
    from .scenarios.teams import TeamConfig

    overrides = {} if args.duration is None else {"duration": args.duration}
    cfg = load_config(TeamConfig, args.config, defaults=defaults, **overrides)
    bar = _PercentBar(1, label, args.quiet)
    with _running(bar):
        run = run_fn(cfg, bar, args.plant)
    _write(args.out, run.metrics, lambda out: run.write(out, record=_recording(args)))
    _say(args, run.summary_table())
    _say(args, f"results in {args.out}")
    return 0


def _cmd_heterogeneous(args) -> int:
    from .scenarios.teams import HETEROGENEOUS_DEFAULTS, run_heterogeneous

    return _run_team_command(
        args,
        lambda cfg, bar, plant: run_heterogeneous(cfg, bar, plant),
        "heterogeneous",
        HETEROGENEOUS_DEFAULTS,
    )


def _heterogeneous_parser(sub) -> None:
    """The ``heterogeneous`` command's parser: its options and help."""
    from .config import describe_config
    from .scenarios.teams import HETEROGENEOUS_DEFAULTS, TeamConfig

    p = sub.add_parser(
        "heterogeneous",
        help="a panda on a base and a youBot share a box by their payloads (c_l != c_f)",
        description="A panda (leader) and a youBot (follower) carry a box; the load shares follow "
        "their payloads. Writes metrics.json, load_sharing.png, errors.png, animation.html.",
        epilog=_CONFIG_KEYS + describe_config(TeamConfig, HETEROGENEOUS_DEFAULTS),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_run_options(p, duration_default=12.0)
    p.set_defaults(func=_cmd_heterogeneous)


def _cmd_team(args) -> int:
    from .scenarios.teams import run_team

    return _run_team_command(
        args, lambda cfg, bar, plant: run_team(args.robots, cfg, bar, plant), "team"
    )


def _team_parser(sub) -> None:
    """The ``team`` command's parser: its options and help."""
    from .config import describe_config
    from .scenarios.teams import TeamConfig

    p = sub.add_parser(
        "team",
        help="N = 2..6 mixed arms on bases around a box: one leader, N - 1 followers",
        description="N robots (panda, ur5, kinova in turn) carry a box; beyond the paper, which "
        "proves N = 2 only. Writes metrics.json, figures and animation.html.",
        epilog=_CONFIG_KEYS + describe_config(TeamConfig),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--robots", type=int, required=True, help="team size N, 2 to 6")
    _add_run_options(p, duration_default=12.0)
    p.set_defaults(func=_cmd_team)


def _cmd_simulate(args) -> int:
    from .scenarios.team_file import read_team_file, run_team_file

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigurationError(f"--duration must be > 0, got {args.duration}")
    team_file = read_team_file(args.team)  # checked whole before anything runs
    bar = _PercentBar(1, "simulate", args.quiet)
    with _running(bar):
        run = run_team_file(team_file, args.plant, bar, args.duration)
    _write(args.out, run.metrics, lambda out: run.write(out, record=_recording(args)))
    _say(args, run.summary_table())
    _say(args, f"results in {args.out}")
    return 0


def _simulate_parser(sub) -> None:
    """The ``simulate`` command's parser: its options and help."""
    from .scenarios.team_file import describe_team_file

    p = sub.add_parser(
        "simulate",
        help="your own team from a team file: any URDF or example-robot-data arm, fixed or"
        " holonomic bases, your object, grasps and path",
        description="Read a team file (TOML: the robots, the object, the grasps, the leader's"
        " path, gains and estimator; checked whole first, a bad key is one line and exit 2),"
        " simulate the team and write metrics.json, load_sharing.png, errors.png and"
        " animation.html into --out. Examples: examples/two_arms_on_a_table.toml,"
        " examples/mixed_team.toml.",
        epilog="Team file keys (poses are { position = [x, y, z] m, rpy = [roll, pitch, yaw]"
        " rad }):\n" + describe_team_file(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--team", required=True, type=Path, help="the team file (TOML)")
    _add_plant_option(p)
    p.add_argument("--out", required=True, type=str, help="output folder (created if absent)")
    p.add_argument("--duration", type=float, default=None,
                   help="simulated seconds (default the file's run.duration)")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    _add_record_options(p)
    p.set_defaults(func=_cmd_simulate)


def _cmd_sweep(args) -> int:
    from .scenarios.sweep import check_sweep, run_sweep

    check_sweep(args.scenario, args.runs, args.deviation, args.duration, args.workers, args.plant,
                args.scheduler, args.team_file)  # fmt: skip
    with _running():
        summary = run_sweep(
            args.scenario,
            args.runs,
            args.deviation,
            args.out,
            scheduler=args.scheduler,
            duration=args.duration,
            workers=args.workers,
            progress=not args.quiet and sys.stderr.isatty(),
            plant=args.plant,
            team_file=args.team_file,
        )
    _say(
        args,
        f"{summary['scenario']}: {summary['runs']} runs, bounds held in {summary['bounds_held']},"
        f" failed {summary['failed']}; max |e/rho| over the runs "
        f"{(summary['max_abs_xi'] or {}).get('max', float('nan')):.3f}; results in {args.out}",
    )
    if summary["failed"]:
        first = summary["errors"][0] if summary["errors"] else "see sweep.csv"
        print(
            f"coopctrl sweep: failed: {summary['failed']} of {summary['runs']} runs failed"
            f" ({first}); rerun to retry them",
            file=sys.stderr,
        )
        return 1
    return 0


def _sweep_parser(sub) -> None:
    """The ``sweep`` command's parser: its options and help."""
    from .scenarios.sweep import SCENARIOS as SWEEP_SCENARIOS

    p = sub.add_parser(
        "sweep",
        help="Monte-Carlo sweep of seeded runs with random deviations, on Dask",
        description="Run N seeded runs of a scenario, each with random relative deviations up "
        "to D of every parameter the controllers believe and of the sensor scales, on Dask (an "
        "in-process LocalCluster, or the cluster at --scheduler). Writes sweep.csv (one row per "
        "run), summary.json and histogram.png; rerunning into the same --out skips done seeds. "
        "team-file (with --team-file FILE) sweeps a team file's team: its plant's link masses "
        "and inertias, its object's, and each robot's sensor scale.",
    )
    p.add_argument("scenario", choices=SWEEP_SCENARIOS, help="the scenario to sweep")
    p.add_argument("--team-file", type=Path, default=None,
                   help="the team-file scenario's file (coopctrl simulate --help)")  # fmt: skip
    p.add_argument("--runs", type=int, required=True, help="number of seeded runs")
    p.add_argument("--deviation", type=float, required=True,
                   help="largest relative deviation D, e.g. 0.05")  # fmt: skip
    p.add_argument(
        "--scheduler",
        default=None,
        help="address of a Dask scheduler (tcp://host:port); default in-process",
    )
    p.add_argument("--workers", type=int, default=2, help="LocalCluster workers (default 2)")
    _add_plant_option(p)
    p.add_argument("--duration", type=float, default=None,
                   help="simulated seconds per run (default: the scenario's)")  # fmt: skip
    p.add_argument("--out", required=True, type=str, help="output folder")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=_cmd_sweep)


def _cmd_crosscheck(args) -> int:
    from .config import load_config
    from .scenarios.crosscheck import run_crosscheck
    from .scenarios.youbots3d import Youbots3DConfig
    from .sim.mujoco_plant import import_mujoco

    import_mujoco()  # one line naming the extra, before anything runs
    if args.team_file is not None:
        from .scenarios.team_file import read_team_file

        if args.config is not None:
            raise ConfigurationError("--config: a team file's team takes its settings from it")
        if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
            raise ConfigurationError(f"--duration must be > 0, got {args.duration}")
        cfg = read_team_file(args.team_file)  # checked whole before anything runs
        if args.duration is not None:
            cfg = cfg.replaced(run={"duration": args.duration})
        runs = ("exact",)
    else:
        overrides = {} if args.duration is None else {"duration": args.duration}
        cfg = load_config(Youbots3DConfig, args.config, **overrides)
        runs = ("exact", "deviated")
    bar = _PercentBar(2 * len(runs), "crosscheck", args.quiet)
    with _running(bar):
        check = run_crosscheck(cfg, runs, progress=lambda name, fraction: bar(fraction, name))
    _write(args.out, check.rows(), lambda out: check.write(out, record=_recording(args)))
    _say(args, check.summary_table())
    _say(args, f"both engines in {check.wall_time_s:.1f} s; results in {args.out}")
    return 0


def _crosscheck_parser(sub) -> None:
    """The ``crosscheck`` command's parser: its options and help."""
    p = sub.add_parser(
        "crosscheck",
        help="the two-youBot scenario on both engines (Pinocchio, MuJoCo), side by side",
        description="Run the exact and deviated two-youBot runs on Pinocchio's closed chain and "
        "on MuJoCo (same controllers, seeds, sensors) and write crosscheck.json, crosscheck.md "
        "(the side-by-side table) and crosscheck.png (differences over time) into --out; with "
        "--team-file, that team's run instead (coopctrl simulate --help lists a team file's "
        "keys). Needs the mujoco extra. Config keys: those of youbots-3d.",
    )
    _add_run_options(p, duration_default=20.0, plant=False)
    p.add_argument("--team-file", type=Path, default=None,
                   help="a team file: its team on both engines instead of the youBots")  # fmt: skip
    p.set_defaults(func=_cmd_crosscheck)


def _cmd_compliance(args) -> int:
    from .config import load_config
    from .scenarios.youbots3d import Youbots3DConfig
    from .sim.mujoco_plant import import_mujoco

    import_mujoco()  # one line naming the extra, before anything runs
    from .scenarios.compliance import WELDS, run_compliance_study

    overrides = {} if args.duration is None else {"duration": args.duration}
    cfg = load_config(Youbots3DConfig, args.config, **overrides)
    bar = _PercentBar(len(WELDS), "compliance", args.quiet)
    with _running(bar):
        study = run_compliance_study(cfg, progress=lambda name, fraction: bar(fraction, name))
    _write(args.out, study.rows, lambda out: study.write(out, record=_recording(args)))
    _say(args, study.summary_table())
    _say(args, f"{len(study.rows)} welds in {study.wall_time_s:.1f} s; results in {args.out}")
    return 0


def _compliance_parser(sub) -> None:
    """The ``compliance`` command's parser: its options and help."""
    p = sub.add_parser(
        "compliance",
        help="the two-youBot scenario on MuJoCo, grasps from MuJoCo's default weld to its stiffest",
        description="Run the exact two-youBot run on MuJoCo once per weld (MuJoCo's default, then "
        "time constants 20, 10, 5 and 2 ms at the highest impedance) and write compliance.json, "
        "compliance.md and compliance.png into --out. Needs the mujoco extra. Config keys: those "
        "of youbots-3d.",
    )
    _add_run_options(p, duration_default=20.0, plant=False)
    p.set_defaults(func=_cmd_compliance)


def _cmd_grasp_friction(args) -> int:
    from .config import load_config
    from .scenarios.youbots3d import Youbots3DConfig
    from .sim.mujoco_plant import import_mujoco

    import_mujoco()  # one line naming the extra, before anything runs
    from .scenarios.grasp_friction import SETPOINTS, STUDY_DEFAULTS, run_grasp_friction

    overrides = {} if args.duration is None else {"duration": args.duration}
    cfg = load_config(Youbots3DConfig, args.config, defaults=STUDY_DEFAULTS, **overrides)
    from .friction import MIN_FRICTION

    if not args.mu or any(not (MIN_FRICTION <= mu < 10) for mu in args.mu):
        raise ConfigurationError(
            f"--mu: friction coefficients in [{MIN_FRICTION:g}, 10), got {args.mu}"
        )
    if not 0 <= args.margin < 1:
        raise ConfigurationError(f"--margin: in [0, 1), got {args.margin}")
    if not 0 < args.pad_half_size <= 0.1:
        raise ConfigurationError(f"--pad-half-size: in (0, 0.1] m, got {args.pad_half_size}")
    bar = _PercentBar(len(args.mu) * len(SETPOINTS) + 1, "grasp-friction", args.quiet)
    with _running(bar):
        study = run_grasp_friction(cfg, args.mu, args.pad_half_size, args.margin,
                                   progress=lambda name, fraction: bar(fraction, name),
                                   hands=args.hands)  # fmt: skip
    _write(args.out, study.metrics(), lambda out: study.write(out, record=_recording(args)))
    _say(args, study.summary_table())
    _say(args, f"{len(study.rows) + 1} runs in {study.wall_time_s:.1f} s; results in {args.out}")
    return 0


def _grasp_friction_parser(sub) -> None:
    """The ``grasp-friction`` command's parser: its options and help."""
    p = sub.add_parser(
        "grasp-friction",
        help="beyond the paper: the two youBots carry the box by friction, over mu and setpoints",
        description="Run the exact two-youBot run on MuJoCo with frictional grasps for each"
        " friction coefficient of --mu and three internal-force setpoints (none; a rule of"
        " thumb, 2 c m g / mu of pressing force; the friction QP's setpoint, which keeps each"
        " hand's wrench inside its pads' friction cones along the leader's path with --margin,"
        " the followers' disagreement at rho_inf and the arms' effort limits), then the rigid"
        " weld. --hands gripper (default): two-finger grippers, a pad on each face of a tab,"
        " the fingers closed with the setpoint's grip; --hands pads: one pad per hand pressed"
        " on by the arms' squeeze (pads of four contact points, elliptic cones). Write"
        " metrics.json (per run: mu, setpoint, grip_N, squeeze_N, slip_max_m, held, tracking"
        " and estimation errors, peak effort),"
        " grasp_friction.md and grasp_friction.png into --out. Needs the mujoco extra. Config"
        " keys: those of youbots-3d (box_mass defaults to 0.15 kg here; squeeze and"
        " internal_wrench are the study's).",
    )
    _add_run_options(p, duration_default=20.0, plant=False)
    p.add_argument("--mu", type=float, nargs="+", default=[0.1, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0],
                   help="friction coefficients (default 0.1 0.2 0.3 0.45 0.6 0.8 1.0)")  # fmt: skip
    p.add_argument("--margin", type=float, default=0.2,
                   help="the QP's margin: cones this much narrower (default 0.2)")  # fmt: skip
    p.add_argument("--pad-half-size", type=float, default=0.02,
                   help="the pads' half width [m] (default 0.02)")  # fmt: skip
    p.add_argument("--hands", choices=("gripper", "pads"), default="gripper",
                   help="two-finger grippers (default) or one pad per hand")  # fmt: skip
    p.set_defaults(func=_cmd_grasp_friction)


def _process_config(args):
    from .config import load_config
    from .scenarios.processes import MAX_DELAY, MAX_PORT, TEAM_NAME, robot_delay
    from .scenarios.youbots3d import Youbots3DConfig

    if not 1 <= args.delay <= MAX_DELAY:
        raise ConfigurationError(
            f"--delay: the readings' age in steps, 1 to {MAX_DELAY}, got {args.delay}"
        )
    if not 0 <= getattr(args, "jitter", 0) <= MAX_DELAY - args.delay:
        raise ConfigurationError(
            f"--jitter: extra steps of age, 0 to {MAX_DELAY} - --delay, got {args.jitter}"
        )
    if hasattr(args, "mode"):  # the server's: what its robots design for, checked as they do
        robot_delay(args.delay, args.jitter, args.mode)
    if args.port is not None and not 1 <= args.port <= MAX_PORT:
        raise ConfigurationError(f"--port: the server's port, 1 to {MAX_PORT}, got {args.port}")
    socket = getattr(args, "socket", None)
    if socket is not None and (args.port is not None or args.tls):
        raise ConfigurationError(
            "--socket: a Unix socket on this machine, not with --port or --tls"
        )
    if not re.fullmatch(TEAM_NAME, args.team):
        raise ConfigurationError(f"--team: letters, digits, '_' and '-' only, got {args.team!r}")
    timeout = getattr(args, "idle_timeout", 1.0)
    if not (math.isfinite(timeout) and 0 < timeout <= 3600):
        raise ConfigurationError(f"--idle-timeout: in (0, 3600] s, got {timeout!r}")
    team_file = args.team_file
    scenario = getattr(args, "scenario", "youbots-3d" if team_file is None else "team-file")
    if scenario != "team-file":
        if team_file is not None:
            raise ConfigurationError(f"--team-file: for the team-file scenario, not {scenario}")
        overrides = {} if args.duration is None else {"duration": args.duration}
        return load_config(Youbots3DConfig, args.config, **overrides)
    from .scenarios.team_file import read_team_file

    if team_file is None:
        raise ConfigurationError("--team-file: required by the team-file scenario")
    if args.config is not None:
        raise ConfigurationError("--config: a team file's team takes its settings from the file")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigurationError(f"--duration must be > 0, got {args.duration}")
    # a follower's process reads its offline constants only (a file without the path)
    read = read_team_file(team_file, follower=getattr(args, "index", 0) > 0)
    if args.duration is None:
        return read
    return dataclasses.replace(read, run={**read.run, "duration": args.duration})


#: The server's TCP port when none is given.
DEFAULT_PORT = 7447


def _team_endpoint(args, keys, host: str) -> str:
    """The server's endpoint: a Unix socket with ``--socket``; for ``host`` TCP on the loopback,
    TLS with ``--tls`` or off it (the keys must have certificates naming ``host``)."""
    from .scenarios.processes import endpoint, is_loopback, unix_endpoint

    if getattr(args, "socket", None) is not None:
        if not is_loopback(host):
            raise ConfigurationError("--socket: a Unix socket serves this machine only")
        return unix_endpoint(args.socket)
    tls = args.tls or not is_loopback(host)
    point = endpoint(host, args.port or DEFAULT_PORT, tls)
    if tls:
        keys.tls_files(keys.user(None))  # the keys have certificates
        if host not in keys.tls["hosts"]:
            raise ConfigurationError(
                f"--listen/--connect {host}: the team's server certificate names"
                f" {', '.join(keys.tls['hosts'])} only; make keys with coopctrl keys --host {host}"
            )
    return point


def _add_process_options(p, with_out: bool) -> None:
    """The options every command of a process team takes (and ``--out`` with ``with_out``)."""
    p.add_argument("--team", default="team0",
                   help="the team's name in the keys ([A-Za-z0-9_-]+)")  # fmt: skip
    p.add_argument("--port", type=int, default=None,
                   help="the server's TCP port (1 to 65535; the only port the team listens"
                   " on: the robots connect to it; default 7447, and for team-processes on"
                   " this machine without --tls no port: a Unix socket in its own 0700"
                   " folder)")  # fmt: skip
    p.add_argument("--socket", type=Path, default=None,
                   help="the server's Unix socket instead of a TCP port (one machine; only"
                   " users who can enter its folder can connect; team-processes' default"
                   " is one in its own 0700 folder)")  # fmt: skip
    p.add_argument("--tls", action="store_true",
                   help="mutual TLS with the team's certificates on the loopback too (off"
                   " the loopback it is always on)")  # fmt: skip
    p.add_argument("--delay", type=int, default=1,
                   help="the readings' age in steps (1 to 20, with --jitter)")  # fmt: skip
    p.add_argument("--duration", type=float, default=None, help="simulated seconds")
    p.add_argument("--config", type=Path, default=None,
                   help="youbots-3d: flat TOML file of settings")  # fmt: skip
    p.add_argument("--team-file", type=Path, default=None,
                   help="the team-file scenario's team file (coopctrl simulate --help"
                   " lists its keys); a follower's process gets it without [path]")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    if with_out:
        p.add_argument("--out", required=True, type=str, help="output folder")


def _cmd_serve_plant(args) -> int:
    from .scenarios.processes import TeamKeys, serve_plant
    from .scenarios.teams import TeamRun

    _die_with_parent()
    cfg = _process_config(args)
    keys = TeamKeys.read(args.keys, args.team)
    listen = _team_endpoint(args, keys, args.listen)
    with _running():
        study = serve_plant(cfg, args.team, listen, args.out, keys,
                            delay=args.delay, mode=args.mode, jitter=args.jitter,
                            slowdown=args.slowdown)  # fmt: skip
    if isinstance(study, TeamRun):  # a team file's: as simulate --team writes it
        metrics, wall = study.metrics, study.metrics["wall_time_s"]
    else:
        metrics, wall = study.metrics(), study.wall_time_s
    _write(args.out, metrics, lambda out: study.write(out, record=_recording(args)))
    _say(args, study.summary_table())
    _say(args, f"served team {args.team!r} in {wall:.1f} s; results in {args.out}")
    return 0


def _cmd_run_robot(args) -> int:
    _die_with_parent()
    from .config import read_config_file
    from .scenarios.processes import TeamKeys, run_robot
    from .scenarios.youbots3d import FOLLOWER_CONSTANTS

    if args.team_file is None and args.index not in (0, 1):
        raise ConfigurationError(
            f"--index: the youbots-3d team has robots 0 and 1, got {args.index}"
        )
    if args.index < 0:
        raise ConfigurationError(f"--index: 0 (the leader) or more, got {args.index}")
    if args.index > 0 and args.duration is not None:
        raise ConfigurationError(
            "--duration: a follower's process is built from its offline constants only"
        )
    if args.index > 0 and args.team_file is None:  # handed its offline constants, no path
        given = [] if args.config is None else sorted(read_config_file(args.config))
        extra = [key for key in given if key not in FOLLOWER_CONSTANTS]
        if extra:
            raise ConfigurationError(
                f"{extra[0]}: a follower's process is built from its offline constants only"
                f" ({', '.join(FOLLOWER_CONSTANTS)})"
            )
    cfg = _process_config(args)
    if args.team_file is not None and args.index >= len(cfg.robots):
        raise ConfigurationError(
            f"--index: the team file's robots are 0 to {len(cfg.robots) - 1}, got {args.index}"
        )
    keys = TeamKeys.read(args.keys, args.team)
    if keys.user(args.index) not in keys.passwords:
        raise ConfigurationError(
            f"--keys: these are {', '.join(keys.passwords)}'s keys, not robot{args.index}'s"
        )
    connect = _team_endpoint(args, keys, args.connect)
    with _running():
        steps = run_robot(cfg, args.team, args.index, connect, keys,
                          args.delay, args.idle_timeout)  # fmt: skip
    _say(args, f"robot {args.index}: {steps} steps answered")
    return 0


def _run_robot_parser(sub) -> None:
    """The ``run-robot`` command's parser: its options and help."""
    p = sub.add_parser(
        "run-robot",
        help="one robot's process: its controller, its own keys only",
        description="Build robot --index's controller from the offline constants of youbots-3d "
        "(or of --team-file's team) and serve it to the plant server at 127.0.0.1:--port until "
        "the server stops it.",
    )
    p.add_argument(
        "--index",
        type=int,
        required=True,
        help="the robot: 0 the leader, 1 (and on, in a team file) a follower",
    )
    p.add_argument("--idle-timeout", type=float, default=60.0,
                   help="seconds without a sample from the server before giving up")  # fmt: skip
    _add_process_options(p, with_out=False)
    p.add_argument(
        "--connect",
        default="127.0.0.1",
        help="the server's address (default 127.0.0.1; any other over mutual TLS)",
    )
    p.add_argument("--keys", type=Path, required=True,
                   help="the team's keys (a folder from coopctrl keys)")  # fmt: skip
    p.set_defaults(func=_cmd_run_robot)


def _cmd_keys(args) -> int:
    from .scenarios.processes import MAX_ROBOTS, TEAM_NAME, TeamKeys

    if not re.fullmatch(TEAM_NAME, args.team):
        raise ConfigurationError(f"--team: letters, digits, '_' and '-' only, got {args.team!r}")
    if args.out.exists() and any(args.out.iterdir()):
        raise ConfigurationError(f"--out: {args.out} exists and is not empty")
    if not 2 <= args.robots <= MAX_ROBOTS:
        raise ConfigurationError(f"--robots: 2 to {MAX_ROBOTS}, got {args.robots}")
    try:
        keys = TeamKeys.generate(args.team, args.robots, tls_hosts=args.host)
    except ConfigurationError as exc:
        raise ConfigurationError(f"--host: {exc}") from None
    keys.write_per_process(args.out)
    _say(args, f"keys of team {args.team!r} in {args.out}: server/ for the plant server (the"
               f" whole team's; its certificate names {', '.join(keys.tls['hosts'])}), robot<i>/"
               " for robot i's process only (--keys)")  # fmt: skip
    return 0


def _keys_parser(sub) -> None:
    """The ``keys`` command's parser: its options and help."""
    p = sub.add_parser(
        "keys",
        help="make a process team's credentials",
        description="Write fresh credentials for a team of processes into --out (mode 0700):"
        " a Zenoh user and password for the plant server and for each robot process, the"
        " team's random Zenoh id prefix (keys.json; the server's Zenoh dictionary.txt), and TLS"
        " certificates signed by an authority of the team's own whose key is then dropped"
        " (ca.pem; server.pem naming the --host addresses; robot<i>.pem, client authentication"
        " only; each with its -key.pem), every file mode 0600, one folder per process: server/"
        " (the whole team's, what the plant server checks everyone with) and robot<i>/ (robot"
        " i's password, certificate and key only). Give each process its own folder (--keys;"
        " team-processes takes --out itself); a peer without them cannot connect. team-processes"
        " makes fresh keys for each run unless given some.",
    )
    p.add_argument("--team", default="team0", help="the team's name ([A-Za-z0-9_-]+)")
    p.add_argument("--robots", type=int, default=2,
                   help="how many robot processes (default 2; a team file's robots)")  # fmt: skip
    p.add_argument("--host", nargs="+", default=["localhost", "127.0.0.1"],
                   help="the names or addresses the server listens on, for its certificate"
                   " (default localhost 127.0.0.1)")  # fmt: skip
    p.add_argument("--out", required=True, type=Path, help="the keys' folder (created)")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=_cmd_keys)


def _cmd_team_processes(args) -> int:
    """The server and one process per robot; every process it starts ends with it."""
    import subprocess

    from . import _io
    from .scenarios.processes import TeamKeys
    from .scenarios.processes.transport import _zenoh

    _zenoh()  # one line naming the extra, before anything starts
    checked = _process_config(args)  # bad input: before anything starts
    from .scenarios.processes import (
        LOOPBACK_HOSTS,
        check_slowdown,
        endpoint,
        is_loopback,
        robot_delay,
    )

    check_slowdown(args.slowdown, args.mode)

    tls = args.tls or not is_loopback(args.listen)
    endpoint(args.listen, args.port or DEFAULT_PORT, tls)  # a malformed host: now
    # on this machine without a port asked for: a Unix socket in the team's own 0700 folder
    # (nobody else can connect, hold connections or squat it); else TCP (TLS off the loopback)
    unix = args.socket is not None or (args.port is None and not tls)
    common = ["--team", args.team] + (["--tls"] if tls else [])
    # real time applies the latest torque, a step or two late: the robots design for it
    designed = robot_delay(args.delay, args.jitter, args.mode)
    from .config import config_toml, load_config, tables_toml
    from .scenarios.youbots3d import Youbots3DConfig, check_gain, follower_constants

    duration = [] if args.duration is None else ["--duration", str(args.duration)]
    if args.scenario == "team-file":
        from .scenarios.processes import process_team

        team_file = checked
        process_team(team_file)  # a team that can run as processes: before anything starts
        n_robots = len(team_file.robots)
        server_settings = ["--team-file", str(args.team_file), *duration]
        leader = ["--team-file", str(args.team_file)]  # the controller does not need the duration
        follower_text = tables_toml(team_file.constants_values(1))
        follower_option = "--team-file"
    else:
        cfg = load_config(Youbots3DConfig, args.config)
        check_gain(cfg, designed)  # exit 2, not a dead robot
        n_robots = 2
        server_settings = leader = duration + (
            [] if args.config is None else ["--config", str(args.config)]
        )
        follower_text = config_toml(follower_constants(cfg))
        follower_option = "--config"
    me = [sys.executable, "-m", "coopctrl.cli"]
    procs = []
    # 0700, this user's only; removed even when this process is killed (kill -9)
    with _io.private_folder("coopctrl-team-") as private:
        try:
            # the team's credentials: given (the whole team's, or one folder per process), or
            # fresh for this run (nobody else has them); each process is handed its own
            if args.keys is None:
                hosts = [*LOOPBACK_HOSTS, args.listen] if tls else None
                fresh = TeamKeys.generate(args.team, n_robots, tls_hosts=hosts)
                root = fresh.write_per_process(private / "keys")
            else:
                root = args.keys
            split = (Path(root) / "server" / "keys.json").exists()
            users = ("server", *(TeamKeys.user(i) for i in range(n_robots)))
            folders = [Path(root) / u if split else Path(root) for u in users]
            keys = TeamKeys.read(folders[0], args.team)
            if len(keys.passwords) - 1 < n_robots:
                raise ConfigurationError(
                    f"--keys: they are for {len(keys.passwords) - 1} robots, the team has"
                    f" {n_robots}: make them with coopctrl keys --robots {n_robots}"
                )
            for i, folder in enumerate(folders[1:]):  # bad keys: before anything starts
                member = TeamKeys.read(folder, args.team)
                if keys.user(i) not in member.passwords:
                    raise ConfigurationError(
                        f"--keys: {folder} holds {', '.join(member.passwords)}'s keys, not"
                        f" {keys.user(i)}'s"
                    )
            _team_endpoint(args, keys, args.listen)  # certificates naming the host, with TLS
            where = args.socket or private / "server.sock"
            common += (["--socket", str(where)] if unix
                       else ["--port", str(args.port or DEFAULT_PORT)])  # fmt: skip
            # a follower's process is handed its offline constants only, not the leader's path
            follower = private / "follower.toml"
            _io.write_text(follower, follower_text)
            env = {**os.environ, _PARENT_ENV: str(os.getpid())}  # they end with this process
            every = _recording(args)
            record = [] if every is None else ["--record", "--record-every", str(every)]
            server = subprocess.Popen([*me, "serve-plant", args.scenario, "--out", str(args.out),
                                       "--quiet", "--mode", args.mode, "--delay", str(args.delay),
                                       "--jitter", str(args.jitter), "--listen", args.listen,
                                       "--slowdown", str(args.slowdown), *record,
                                       "--keys", str(folders[0]), *common, *server_settings],
                                      stderr=subprocess.PIPE, text=True, env=env)  # fmt: skip
            procs.append(server)
            # each robot's lines kept aside: the one that tells what happened is printed
            said = [private / f"robot{i}.stderr" for i in range(n_robots)]
            robots = [leader] + [[follower_option, str(follower)]] * (n_robots - 1)
            for i, settings in enumerate(robots):
                argv = [*me, "run-robot", "--index", str(i), "--quiet", "--delay", str(designed),
                        "--connect", args.listen, "--keys", str(folders[1 + i])]  # fmt: skip
                with open(said[i], "w") as err:
                    procs.append(subprocess.Popen([*argv, *common, *settings], env=env,
                                                  stderr=err))  # fmt: skip
            code = _wait_for_server(server, procs[1:], said)
            if code != 0:
                return code  # the server (or a robot) said why, in one line
            for robot in procs[1:]:
                try:
                    robot.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    robot.terminate()
            for i, robot in enumerate(procs[1:]):  # their warnings, or why one failed
                sys.stderr.write(said[i].read_text())
                if robot.returncode not in (0, None):
                    return 1
            _say(args, f"team {args.team!r} ran as {len(procs)} processes; results in {args.out}")
            return 0
        finally:
            for proc in procs:
                if proc.poll() is None:
                    proc.terminate()
            for proc in procs:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=10)
                if proc.poll() is None:
                    proc.kill()


def _processes_parser(sub) -> None:
    """The ``serve-plant`` and ``team-processes`` commands' parsers (the same options)."""
    from .scenarios.processes import PROCESS_SCENARIOS

    for name, func, what in (
        ("serve-plant", _cmd_serve_plant, "the plant server of a team of robot processes"),
        ("team-processes", _cmd_team_processes,
         "the plant server and one process per robot over Zenoh, in lockstep or real time"),
    ):  # fmt: skip
        p = sub.add_parser(
            name,
            help=what,
            description=f"{what.capitalize()}: every robot's controller in its own process, "
            "talking only to its own robot's keys (coopctrl/<team>/robot/<i>/state and "
            "/torque) over Eclipse Zenoh on 127.0.0.1; the results as youbots-3d writes them "
            "(one run), or for team-file (--team-file FILE, any number of robots) as "
            "coopctrl simulate --team writes them. Needs the processes extra.",
        )
        p.add_argument("scenario", choices=PROCESS_SCENARIOS, help="the scenario")
        p.add_argument("--mode", choices=("lockstep", "real-time"), default="lockstep",
                       help="lockstep (deterministic) or real-time (1 kHz wall clock)")  # fmt: skip
        p.add_argument("--slowdown", type=float, default=1.0,
                       help="real time only: a step every SLOWDOWN ms of wall time (1 to 100;"
                       " default 1, the 1 kHz clock), for a machine whose round trips do not"
                       " fit in a millisecond (the brake and the watchdog count simulated"
                       " time)")  # fmt: skip
        p.add_argument("--jitter", type=int, default=0,
                       help="each reading up to this many steps older (random)")  # fmt: skip
        _add_process_options(p, with_out=True)
        _add_record_options(p)
        p.add_argument("--listen", default="127.0.0.1",
                       help="the server's address (default 127.0.0.1; any other is served"
                       " over mutual TLS only, and the keys' server certificate must name"
                       " it)")  # fmt: skip
        keys_help = "the team's keys (a folder from coopctrl keys)"
        if name == "serve-plant":
            p.add_argument("--keys", type=Path, required=True, help=keys_help)
        else:
            p.add_argument("--keys", type=Path, default=None,
                           help=keys_help + "; default fresh keys for this run")  # fmt: skip
        p.set_defaults(func=func)


#: How long the server may take to report a robot process killed by a signal, which said
#: nothing itself (its step timeout is 5 s; a robot's loss stops it within milliseconds).
_SERVER_GRACE_S = 10.0
#: ... and one that ended with an error it stated (refused keys, a refused setting): the
#: robot's line is the story, the server is stopped.
_SAID_GRACE_S = 1.0


def _wait_for_server(server, robots, said) -> int:
    """The team's exit status, one line on stderr when it failed: the server's own line when
    it failed first; when a robot process ended with an error first, its own line (``said``:
    each robot's stderr file) and the server stopped after :data:`_SAID_GRACE_S`, or after
    :data:`_SERVER_GRACE_S` for a robot killed by a signal (the server names it)."""
    dead_since = None
    while server.poll() is None:
        failed = [i for i, r in enumerate(robots) if r.poll() not in (None, 0)]
        if failed and dead_since is None:
            dead_since = time.monotonic()
        if failed:
            i = failed[0]
            code = robots[i].returncode
            grace = _SAID_GRACE_S if code > 0 else _SERVER_GRACE_S
            if time.monotonic() - dead_since > grace:
                server.terminate()
                server.communicate(timeout=30)  # its "terminated" line is not the story
                line = said[i].read_text().strip().splitlines()[-1:] if code > 0 else []
                print(line[0] if line else f"coopctrl team-processes: failed: robot {i}'s"
                      f" process ended with exit status {code} and the server did not stop;"
                      " stopped it", file=sys.stderr)  # fmt: skip
                return code if code > 0 else 1
        time.sleep(0.05)
    err = server.communicate()[1]
    sys.stderr.write(err)  # the server's own line, when it failed
    if server.returncode < 0:  # killed by a signal: it wrote nothing, say it here
        name = signal.Signals(-server.returncode).name
        print(f"coopctrl team-processes: failed: the plant server was killed by {name}",
              file=sys.stderr)  # fmt: skip
        return 1
    if server.returncode == 143 and not err.strip():  # SIGTERM: a child leaves it to us to say
        print("coopctrl team-processes: failed: the plant server was terminated (SIGTERM)",
              file=sys.stderr)  # fmt: skip
        return 1
    return server.returncode


#: Set by team-processes in its children's environment: its pid. A child ends with it.
_PARENT_ENV = "COOPCTRL_TEAM_PARENT"


def _die_with_parent() -> None:
    """In a process team-processes started: end when it ends, however it ends (a parent-death
    SIGKILL, Linux: nothing more is computed or written, and no Zenoh thread can hold the
    process at exit), and at once if it is already gone."""
    parent = os.environ.get(_PARENT_ENV)
    if not parent:
        return
    # a Ctrl-C reaches the whole process group: the parent alone answers it (one line) and
    # ends its children (SIGTERM, quietly)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
    if os.getppid() != int(parent):  # it died before the signal was armed
        raise _TerminatedError()


def _cmd_demo(args) -> int:
    out = Path(args.out)
    start = time.perf_counter()
    record = {"record": not args.no_record, "record_every": 1}  # the 3-D logs: 100 Hz
    args_1d = argparse.Namespace(out=out / "paper-1d", config=None, quiet=args.quiet,
                                 record=record["record"], record_every=10)  # fmt: skip
    engine = {"plant": "pinocchio", **record}
    _say(args, "== paper-1d: the paper's 1-D comparison (Sec. V, Figs. 5-9)")
    _cmd_paper_1d(args_1d)
    _say(args, "== youbots-3d: two youBots carry a box in 3-D (Fig. 10)")
    args_3d = argparse.Namespace(
        out=out / "youbots-3d", config=None, duration=None, viz=False, quiet=args.quiet, **engine
    )
    _cmd_youbots_3d(args_3d)
    _say(args, "== heterogeneous: a panda and a youBot share a box by their payloads")
    args_het = argparse.Namespace(
        out=out / "heterogeneous", config=None, duration=None, quiet=args.quiet, **engine
    )
    _cmd_heterogeneous(args_het)
    _say(args, "== team: three mixed arms carry a box (beyond the paper)")
    args_team = argparse.Namespace(
        out=out / "team-3", config=None, duration=None, quiet=args.quiet, robots=3, **engine
    )
    _cmd_team(args_team)
    _say(args, f"demo done in {time.perf_counter() - start:.1f} s; open {out}/")
    return 0


def _demo_parser(sub) -> None:
    """The ``demo`` command's parser: its options and help."""
    p = sub.add_parser(
        "demo",
        help="run the default demo (every scenario with its defaults) into --out",
        description="Run every scenario with its default settings, each into a subfolder; the"
        " runs recorded as MCAP files too (<run>.mcap, see --record of youbots-3d).",
    )
    p.add_argument(
        "--out",
        type=str,
        default="results/demo",
        help="output folder (default: results/demo)",
    )
    p.add_argument("--no-record", action="store_true",
                   help="write no recordings (by default each run is also <run>.mcap:"
                   " coopctrl youbots-3d --help, --record)")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=_cmd_demo)


def _add_plant_option(p: argparse.ArgumentParser) -> None:
    from .sim.engines import ENGINES

    p.add_argument(
        "--plant",
        choices=ENGINES,
        default="pinocchio",
        help="the simulator: Pinocchio's closed chain (default) or MuJoCo (needs the mujoco"
        " extra: pip install 'coopctrl[mujoco]')",
    )


def _add_run_options(p: argparse.ArgumentParser, duration_default: float, plant=True) -> None:
    if plant:
        _add_plant_option(p)
    p.add_argument("--out", required=True, type=str, help="output folder (created if absent)")
    p.add_argument("--duration", type=float, default=None,
                   help=f"simulated seconds (default {duration_default:g})")  # fmt: skip
    p.add_argument("--config", type=Path, default=None, help="flat TOML file of settings")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    _add_record_options(p)


def _add_record_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--record", action="store_true",
                   help="also write each run as a recording, <run>.mcap in --out: ROS 2"
                   " messages (joint states, wrenches, poses, TF, coopctrl's controller and"
                   " object states) that Foxglove, PlotJuggler, rerun and ros2 bag open;"
                   " coopctrl.load_run reads it back. At the log's rate (log_every)")  # fmt: skip
    p.add_argument("--record-every", type=int, default=1,
                   help="with --record: keep every this many log rows (default 1)")  # fmt: skip


def _recording(args) -> int | None:
    """``--record``'s decimation, or ``None`` without it."""
    return args.record_every if getattr(args, "record", False) else None


def _cmd_design(args) -> int:
    from .scenarios.design import read_spec, run_design

    keys, cfg = read_spec(args.spec)  # validated before anything is written
    if args.workers < 1:
        raise ConfigurationError(f"--workers must be >= 1, got {args.workers}")
    study = run_design(keys, cfg)
    if args.verify:
        from .sim.mujoco_plant import import_mujoco

        import_mujoco()  # both plants: one line naming the extra
        bar = _PercentBar(2, "design --verify", args.quiet)
        with _running(bar):
            study.verify(progress=lambda engine, fraction: bar(fraction, engine))
        if study.is_robust():
            study.verify_monte_carlo(args.scheduler, args.workers, progress=not args.quiet)
    _write(args.out, study.design.certificate, study.write)
    _say(args, study.summary())
    failures = study.failures()
    if failures:
        raise _RunFailedError(f"measured above the certificate: {'; '.join(failures)}")
    _say(args, f"certificate, {study.settings_file} and figure in {args.out}")
    return 0


def _design_parser(sub) -> None:
    """The ``design`` command's parser: its options and help."""
    from .config import describe_config
    from .scenarios.design import DesignKeys

    p = sub.add_parser(
        "design",
        help="design a team from a specification: gains, estimator, squeeze, with a certificate",
        description="Design the team of a scenario (youbots-3d, heterogeneous, team, or "
        "team-file: your own team, from the team file the team_file key names) for a "
        "specification (a flat TOML file) and write certificate.json (gains, estimator, the "
        "sampled loop's edge and margin and its lag along the path, the bounds of Theorem 2 "
        "and its corollaries, the predicted peak effort, what is not certified), config.toml "
        "(the scenario's settings with the designed estimator, for the scenario's --config; "
        "its first lines say the command; for team-file, team.toml: the team file with the "
        "designed [estimator], for coopctrl simulate --team) and certificate.png into --out. "
        "--verify runs the designed team on both plants, the path then a still hold of at "
        "least verify_hold seconds, and writes verify.json, measured beside predicted (exit 1 "
        "if a measured value exceeds its prediction, or the hold's slowest mode grows or "
        "decays slower than certified); with model_error, payload_error or delay_max it also "
        "runs the scenario approach's Monte-Carlo over that set on Dask (N >= "
        "ln(1/beta)/ln(1/(1 - eps)) runs for risk eps and confidence 1 - beta: 135 for 0.05 "
        "and 0.999) and writes monte_carlo.json (exit 1 on any violation). A spec that cannot "
        "be met is refused naming the best achievable value (exit 2).",
        epilog="Design keys (required: scenario, dt, tracking_tolerance, convergence_time; "
        "default, meaning):\n" + describe_config(DesignKeys) + "\n\nEvery other key is a "
        "setting of the scenario (coopctrl youbots-3d --help, coopctrl team --help) except the "
        "estimator's (k, rho0*, rho_inf_*, s), which the design chooses.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--spec", required=True, type=Path, help="the specification (flat TOML)")
    p.add_argument("--out", required=True, type=str, help="output folder (created if absent)")
    p.add_argument("--verify", action="store_true", help="run the design on both plants")
    p.add_argument("--scheduler", default=None,
                   help="--verify's Monte-Carlo: a Dask scheduler (tcp://host:port); default"
                   " in-process")  # fmt: skip
    p.add_argument("--workers", type=int, default=2,
                   help="--verify's Monte-Carlo: LocalCluster workers (default 2)")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=_cmd_design)


#: Each command's parser, in the order ``--help`` lists them (each declared beside its command).
_PARSERS = (
    _paper_1d_parser,
    _youbots_3d_parser,
    _heterogeneous_parser,
    _team_parser,
    _simulate_parser,
    _sweep_parser,
    _crosscheck_parser,
    _compliance_parser,
    _grasp_friction_parser,
    _design_parser,
    _processes_parser,
    _run_robot_parser,
    _keys_parser,
    _demo_parser,
)


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="coopctrl",
        description="Decentralized cooperative manipulation with implicit communication "
        "(Tsiamis et al., IROS 2015): simulations, figures and metrics.",
    )
    parser.add_argument("--version", action="version", version=f"coopctrl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for add in _PARSERS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``coopctrl`` console script; returns the exit status."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if in_main_thread else None
    shown = warnings.showwarning

    def one_line(message, category, filename, lineno, file=None, line=None) -> None:
        text = " ".join(str(message).split())  # no file:line, no source line, one line
        print(f"coopctrl {args.command}: warning: {text}", file=sys.stderr)

    warnings.showwarning = one_line
    try:
        if getattr(args, "out", None) is not None:
            from ._io import check_output_folder

            args.out = check_output_folder(args.out)  # before anything runs
        if getattr(args, "record_every", 1) < 1:
            raise ConfigurationError(
                f"--record-every: keep every N log rows, N >= 1, got {args.record_every}"
            )
        return args.func(args)
    except (SimulationDivergedError, SensorFaultError, ClusterError, _RunFailedError) as exc:
        print(f"coopctrl {args.command}: failed: {exc}", file=sys.stderr)
        return 1
    except CoopCtrlError as exc:
        print(f"coopctrl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"coopctrl {args.command}: interrupted", file=sys.stderr)
        return 130
    except _TerminatedError:
        if not os.environ.get(_PARENT_ENV):  # team-processes speaks for the processes it ends
            print(f"coopctrl {args.command}: terminated", file=sys.stderr)
        return 143
    except Exception as exc:  # a failure, not bad input
        if os.environ.get("COOPCTRL_DEBUG"):
            raise
        text = _without_source_locations(exc)
        print(f"coopctrl {args.command}: failed: {type(exc).__name__}: {text}", file=sys.stderr)
        return 1
    finally:
        warnings.showwarning = shown
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)


def console(argv: list[str] | None = None) -> int:
    """The ``coopctrl`` console script: :func:`main`, and a Ctrl-C that comes once it has
    returned (while the interpreter exits: Dask's and Zenoh's threads end) ends the process
    with 130 at once, as one during the run does (Python's own exit for it is death by
    SIGINT, status -2 to the shell's parent)."""
    try:
        code = main(argv)
    except KeyboardInterrupt:  # in main's own unwinding, after its handlers
        code = 130
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _interrupted_at_exit)
    return code


def _interrupted_at_exit(signum, frame) -> None:
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(130)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(console())
