"""``coopctrl design``: a team designed from a TOML specification, its certificate, and the
designed team run on both plants beside what the certificate predicted.

A specification is a flat TOML file. Design keys (:class:`DesignKeys`): ``scenario``, ``dt``,
``tracking_tolerance`` and ``convergence_time`` are required; the others have defaults. Every
other key is a setting of the scenario (``youbots-3d``: its path, box, impedance gains, squeeze,
see ``coopctrl youbots-3d --help``; ``heterogeneous`` and ``team``: see their ``--help``) except
the estimator's, which the design chooses (:data:`DESIGNED_KEYS`). The ``team-file`` scenario
takes its team from the ``team_file`` key (a team file, relative to the specification: robots,
object, path, gains); the design chooses its ``[estimator]``'s ``k``, ``rho0``, ``rho_inf`` and
``s``, and writes the designed team file (``team.toml``, for ``coopctrl simulate --team``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _io
from ..config import config_toml, load_config, option, positive, read_config_file
from ..design import ORACLE_TOLERANCE, Design, DesignSpec, design_team
from ..errors import ConfigurationError
from ..robots import load_robot
from ..sim.engines import ENGINES
from ..sim.metrics import estimation_errors
from ..sim.modes import dominant_modes, fit_modes, object_motion, until_decayed
from ..sim.oracle import closed_chain_oracle, closed_chain_path_torques
from ..sim.plant import MAX_DT, solve_grasp_ik
from . import teams
from .team_file import TeamFile, read_team_file, run_team_file
from .youbots3d import Youbots3DConfig, run_one, scenario_geometry, team_constants

__all__ = ["SCENARIOS", "DESIGNED_KEYS", "DesignKeys", "DesignStudy", "read_spec", "run_design"]

#: The scenarios a specification can name.
SCENARIOS = ("youbots-3d", "heterogeneous", "team", "team-file")
_ESTIMATOR_KEYS = ("k", "rho0_position", "rho0_orientation", "rho_inf_position",
                   "rho_inf_orientation", "s")  # fmt: skip
#: Per scenario, the keys the design chooses (a specification may not set them).
DESIGNED_KEYS = {
    "youbots-3d": _ESTIMATOR_KEYS,
    "heterogeneous": _ESTIMATOR_KEYS,
    "team": _ESTIMATOR_KEYS,
    "team-file": (),  # its settings are in its team file, whose [estimator] the design sets
}  # fmt: skip
REQUIRED = ("scenario", "dt", "tracking_tolerance", "convergence_time")
#: The largest readings' age a youbots-3d design takes [samples] (the delay study's range).
MAX_DELAY = 5


@dataclass(frozen=True)
class DesignKeys:
    """The design keys of a specification (the rest are the scenario's settings)."""

    scenario: str = option("youbots-3d", "the scenario the design is for: " + ", ".join(SCENARIOS),
                           lambda x: x in SCENARIOS, " or ".join(SCENARIOS))  # fmt: skip
    dt: float = option(1e-3, "control period [s] (required)", lambda x: 0 < x <= MAX_DT,
                       f"in (0, {MAX_DT}]")  # fmt: skip
    tracking_tolerance: float = option(
        5e-3, "wanted ultimate bound of the box's position tracking error [m] (required)",
        positive, "> 0",
    )  # fmt: skip
    convergence_time: float = option(
        3.0, "rho(t) within 10 % of rho_inf by this time [s] (required)", positive, "> 0"
    )
    tracking_tolerance_orientation: float = option(
        0.0, "the same for the orientation [rad]; 0: twice tracking_tolerance",
        lambda x: x >= 0, ">= 0",
    )  # fmt: skip
    delay: int = option(1, f"the readings' age in samples (youbots-3d: 1 to {MAX_DELAY}; the"
                        " team scenarios read one sample late: 1)",
                        lambda x: 1 <= x <= MAX_DELAY, f"in [1, {MAX_DELAY}]")  # fmt: skip
    team_file: str = option("", "team-file: the team file, relative to the specification"
                            " (required there; the design sets its [estimator]'s k, rho0,"
                            " rho_inf and s)")  # fmt: skip
    robots: int = option(3, "team: the number of robots (2 to 6; run it with coopctrl team"
                         " --robots N)", lambda x: 2 <= x <= 6, "in [2, 6]")  # fmt: skip
    rho0: float = option(0.0, "rho(0) on every axis [m, rad] (above 1.1 rho_inf); 0: twice"
                         " the designed rho_inf of each axis group (the start has e(0) = 0)",
                         lambda x: 0 <= x <= 10, "in [0, 10]")  # fmt: skip
    effort_allowance: float = option(
        0.1, "predicted peak effort (the inverse dynamics along the path, the designed team's"
        " run along it) x (1 + this)",
        lambda x: 0 <= x < 10, "in [0, 10)",
    )  # fmt: skip
    effort_bound: bool = option(
        True, "refuse the design when the effort bound (the prediction plus the torque the"
        " stiffness asks at the errors Theorem 2 allows) exceeds a joint's limit; false: on the"
        " prediction alone",
    )  # fmt: skip
    verify_hold: float = option(
        60.0, "--verify: the still hold after the path [s]; longer when the slowest certified"
        " mode needs it to decay by e^-3", positive, "> 0",
    )  # fmt: skip
    delay_max: int = option(0, f"the readings' largest age in samples (delay to {MAX_DELAY});"
                            " certified for every age from delay to this one; 0: delay",
                            lambda x: 0 <= x <= MAX_DELAY, f"in [0, {MAX_DELAY}]")  # fmt: skip
    joint_margin: float = option(0.1, "refuse a path whose grasp IK comes closer than this to a"
                                 " joint's position limit [rad or m]", lambda x: x >= 0,
                                 ">= 0")  # fmt: skip
    model_error: float = option(0.0, "the plant's link masses, inertias and centres of mass each"
                                " within +- this fraction of the controllers' (robust design)",
                                lambda x: 0 <= x < 0.5, "in [0, 0.5)")  # fmt: skip
    payload_error: float = option(0.0, "the box's mass and inertia within +- this fraction",
                                  lambda x: 0 <= x < 0.5, "in [0, 0.5)")  # fmt: skip
    model_samples: int = option(8, "random plants of the model set beside its two vertices",
                                lambda x: 0 <= x <= 64, "in [0, 64]")  # fmt: skip
    risk: float = option(0.05, "--verify's Monte-Carlo over the model set and delays: the"
                         " violation probability eps it bounds", lambda x: 0 < x < 1,
                         "in (0, 1)")  # fmt: skip
    confidence: float = option(0.999, "--verify's Monte-Carlo: the confidence 1 - beta of that"
                               " bound (N >= ln(1/beta)/ln(1/(1 - eps)) runs)",
                               lambda x: 0 < x < 1, "in (0, 1)")  # fmt: skip


def read_spec(path) -> tuple[DesignKeys, object]:
    """Read and validate a specification file (module docstring): its design keys and the
    scenario's settings (a ``Youbots3DConfig`` or a ``TeamConfig``).

    Raises:
        ConfigurationError: a missing required key, a key the design chooses, or any key the
            design or the scenario refuses (naming it).
    """
    values = read_config_file(path)
    missing = [k for k in REQUIRED if k not in values]
    if missing:
        raise ConfigurationError(
            f"{missing[0]}: required in a specification ({', '.join(REQUIRED)})"
        )
    design_fields = {f.name for f in dataclasses.fields(DesignKeys)}
    keys = load_config(DesignKeys, {k: v for k, v in values.items() if k in design_fields})
    chosen = sorted(set(values) & set(DESIGNED_KEYS[keys.scenario]))
    if chosen:
        raise ConfigurationError(f"{chosen[0]}: chosen by the design, not a specification key")
    if keys.scenario != "team" and "robots" in values:
        raise ConfigurationError(f"robots: only the team scenario takes it ({keys.scenario})")
    if keys.delay_max and keys.delay_max < keys.delay:
        raise ConfigurationError(
            f"delay_max: must be 0 or >= delay ({keys.delay}), got {keys.delay_max}"
        )
    for name in ("delay", "delay_max"):
        if keys.scenario != "youbots-3d" and getattr(keys, name) > 1:
            raise ConfigurationError(
                f"{name}: the {keys.scenario} scenario reads one sample late (1), got"
                f" {getattr(keys, name)}"
            )
    scenario = {k: v for k, v in values.items() if k not in design_fields}
    if keys.scenario == "team-file":
        return keys, _spec_team_file(keys, scenario, Path(path))
    if keys.team_file:
        raise ConfigurationError(
            f"team_file: only the team-file scenario takes it ({keys.scenario})"
        )
    scenario["dt"] = keys.dt
    if keys.scenario == "youbots-3d":
        return keys, load_config(Youbots3DConfig, scenario)
    defaults = teams.HETEROGENEOUS_DEFAULTS if keys.scenario == "heterogeneous" else None
    return keys, load_config(teams.TeamConfig, scenario, defaults=defaults)


def _spec_team_file(keys: DesignKeys, others: dict, spec: Path) -> TeamFile:
    """The team file a team-file specification names, its ``run.dt`` the specification's."""
    if not keys.team_file:
        raise ConfigurationError(
            "team_file: required by the team-file scenario (a team file, relative to the"
            " specification)"
        )
    if others:
        raise ConfigurationError(
            f"{sorted(others)[0]}: a team-file design's settings are in its team file"
            f" ({keys.team_file}), not the specification"
        )
    team_file = read_team_file(spec.resolve().parent / keys.team_file)
    if team_file.run["sensing"] != "sampled":
        raise ConfigurationError(
            f"{team_file.path.name}: run.sensing: a design certifies the sampled loop"
            f" ('sampled'), got {team_file.run['sensing']!r}"
        )
    return team_file.replaced(run={"dt": keys.dt})


def _dt(cfg) -> float:
    """A scenario's control period [s] (a team file's ``run.dt``)."""
    return cfg.run["dt"] if isinstance(cfg, TeamFile) else cfg.dt


def _verified_delay(keys: DesignKeys) -> int:
    """The readings' age of the verifying runs: the largest certified."""
    return max(keys.delay, keys.delay_max)


def _kinds(keys: DesignKeys) -> tuple[str, ...]:
    if keys.scenario == "heterogeneous":
        return teams.HETEROGENEOUS_KINDS
    return teams.team_kinds(keys.robots)


def _measured(keys: DesignKeys, cfg, engine: str, progress) -> dict:
    """The designed team's run on ``engine``: the metrics the certificate predicts (for a
    team, the worst follower's), the largest errors from the convergence time on, and the
    slowest mode of the still hold after the path."""
    if keys.scenario == "youbots-3d":
        run = run_one(cfg, "exact", progress, plant=engine, delay=_verified_delay(keys))
        m = dict(run.metrics)
    else:
        if keys.scenario == "team-file":
            run = run_team_file(cfg, engine, progress)
        else:
            run = teams._run(_kinds(keys), cfg, 0, progress, engine)
        m = dict(run.metrics)
        m["max_abs_xi"] = max(f["max_abs_xi"] for f in m["followers"])
    m.update(_log_metrics(keys, run.log, run.trajectory))
    return m


def _log_metrics(keys: DesignKeys, log, trajectory) -> dict:
    """The largest errors from the convergence time on and the still hold's slowest mode,
    fitted from the path's end (the reference still from then on: the loop's free response).
    Two seconds later a fast loop (two fixed xArm 7 at 0.5 ms, -5.9/s) has decayed to 6e-10 m,
    where the engines' rounding (1e-13 m) kept the window open for 60 s and the fit made modes
    of it (-4.34/s and -4.66/s on the two plants, certified -5.92/s); from the path's end the
    fit sees 1e-4 m and gives -5.98/s on both."""
    m = {}
    t, motion = until_decayed(*object_motion(log, trajectory.end_time))
    modes = dominant_modes(fit_modes(t, motion), window=float(t[-1] - t[0]))
    m["decay_rate"] = modes[0].rate if modes else float("-inf")
    m["decay_frequency"] = modes[0].frequency if modes else 0.0
    after = log.t >= keys.convergence_time
    track = log.errors[after, 0]
    est = np.concatenate([estimation_errors(log, trajectory, i)[after]
                          for i in range(1, log.errors.shape[1])])  # fmt: skip
    for name, e in (("tracking", track), ("estimation", est)):
        m[f"{name}_error_after_convergence_position"] = float(
            np.linalg.norm(e[:, :3], axis=1).max())  # fmt: skip
        m[f"{name}_error_after_convergence_orientation"] = float(
            np.linalg.norm(e[:, 3:], axis=1).max())  # fmt: skip
    return m


def monte_carlo_runs(risk: float, confidence: float) -> int:
    """The scenario approach's number of runs: with ``N`` independent samples of the model set
    and no violation, the probability of a violation exceeds ``risk`` with confidence at least
    ``confidence`` when ``(1 - risk)^N <= 1 - confidence`` (Campi and Garatti):
    ``N = ceil(ln(1/beta)/ln(1/(1 - eps)))``, 135 for 0.05 and 0.999."""
    return math.ceil(math.log(1.0 / (1.0 - confidence)) / math.log(1.0 / (1.0 - risk)))


#: The first seed of the Monte-Carlo's plants (the design's model set uses its own).
MONTE_CARLO_SEED = 10_000


def monte_carlo_run(keys: DesignKeys, cfg, seed: int, duration: float) -> dict:
    """One run of the verification's Monte-Carlo: the designed team on a Pinocchio plant drawn
    from the specification's model set (every link's mass, rotational inertia and centre of
    mass within ``+-model_error``, the box's mass and inertia within ``+-payload_error``,
    uniform) with readings of an age drawn uniformly from ``delay`` to ``delay_max``. Never
    raises: a failure is in the row (``ok`` false, ``error``)."""
    from ..object import perturbed_object
    from ..robots import perturbed
    from ..sim.engines import make_plant
    from ..sim.metrics import run_metrics
    from ..sim.runner import run_closed_chain

    rng = np.random.default_rng(seed)
    delay = int(rng.integers(keys.delay, _verified_delay(keys) + 1))
    row = {"seed": int(seed), "delay": delay, "ok": False, "error": ""}
    try:
        if keys.scenario == "youbots-3d":
            from .youbots3d import build

            setup = build(cfg, "exact", delay=delay)
            nominal, controllers, trajectory = setup.plant, setup.controllers, setup.trajectory
            team = team_constants(cfg)
            sensors, shares = setup.sensors, team.c
            internal = team.internal_wrench_object_frame().reshape(nominal.n_robots, 6)
        elif keys.scenario == "team-file":  # held with its shares and no squeeze
            nominal, believed, team = cfg.setup("pinocchio")
            controllers, trajectory = cfg.controllers(believed, team), cfg.trajectory
            shares, sensors, internal = cfg.c, None, None
        else:  # a ring team holds with its shares and no squeeze (teams.team_setup)
            nominal, controllers, trajectory, shares = teams.build_team(_kinds(keys), cfg)
            sensors = internal = None
        n = nominal.n_robots
        robots = [perturbed(r, keys.model_error, rng, com=True) for r in nominal.robots]
        box = perturbed_object(nominal.object, keys.payload_error, rng)
        plant = make_plant("pinocchio", robots, box, nominal.grasps, _dt(cfg))
        plant.initial_state(trajectory.pose(0.0), [nominal.robot_state(i)[0] for i in range(n)],
                            shares, internal)  # fmt: skip
        log = run_closed_chain(plant, controllers, duration, sensors, delays=[delay] * n,
                               record_every=max(1, round(0.01 / _dt(cfg))))  # fmt: skip
        metrics = run_metrics(log, trajectory)
        row.update(_log_metrics(keys, log, trajectory))
        row["max_abs_xi"] = metrics["max_abs_xi"]
        row["peak_effort_ratio"] = metrics["peak_effort_ratio"]
        row["saturated_samples"] = metrics["saturated_samples"]
        row["ok"] = True
    except Exception as exc:  # a failed run is a row: a broken grasp is a violation
        row["error"] = f"{type(exc).__name__}: {exc}".replace("\n", " ")[:300]
    return row


#: The Monte-Carlo's measured values and the predictions they must stay under.
def _slowest_certified(certificate: dict) -> dict:
    """The slowest mode a certificate covers: its nominal loop's, or on a model set the set's
    when that is slower."""
    modes = certificate["modes"]
    on_set = modes.get("slowest_over_model_set")
    nominal = modes["slowest"]
    return nominal if on_set is None or on_set["rate"] < nominal["rate"] else on_set


_MONTE_CARLO_PAIRS = {
    "tracking_error_after_convergence_position": "tracking_error_after_convergence_m",
    "tracking_error_after_convergence_orientation": "tracking_error_after_convergence_rad",
    "estimation_error_after_convergence_position": "estimation_error_after_convergence_m",
    "estimation_error_after_convergence_orientation": "estimation_error_after_convergence_rad",
    "max_abs_xi": "max_abs_xi",
    "peak_effort_ratio": "peak_effort_ratio",
}


def _compared(m: dict, predicted: dict, pairs: dict) -> dict:
    rows = {key: {"predicted": predicted[p], "measured": m[key],
                  "within": bool(m[key] <= predicted[p])}
            for key, p in pairs.items()}  # fmt: skip
    rows["saturated_samples"] = {"predicted": 0, "measured": m["saturated_samples"],
                                 "within": m["saturated_samples"] == 0}  # fmt: skip
    return rows


@dataclass
class DesignStudy:
    """A design, the scenario settings it gives, and (after :meth:`verify`) measured runs."""

    keys: DesignKeys
    config: object
    design: Design
    verified: dict
    monte_carlo: dict | None = None

    def verify_duration(self) -> float:
        """The simulated time of each verifying run [s]: the path, then a still hold of
        ``verify_hold`` and at least long enough for the slowest certified mode (on a model
        set, the set's) to decay by ``e^-3`` (``3/|rate|``), and ``verify_hold`` past the
        convergence time."""
        rate = _slowest_certified(self.design.certificate)["rate"]
        end = self.design.certificate["spec"]["path_end"]
        hold = end + max(self.keys.verify_hold, 3.0 / abs(rate)) + 2.0
        return max(hold, self.keys.convergence_time + self.keys.verify_hold)

    def verify(self, progress=None) -> dict:
        """Run the designed team (exact model) on every engine for :meth:`verify_duration`:
        the measured errors from the convergence time on, ``|e/rho|``, the peak effort and the
        still hold's slowest mode beside their predictions."""
        duration = self.verify_duration()
        if isinstance(self.config, TeamFile):
            cfg = self.config.replaced(run={"duration": duration})
        else:
            cfg = dataclasses.replace(self.config, duration=duration)
        predicted = dict(self.design.certificate["predicted"])
        slowest = self.design.certificate["modes"]["slowest"]["rate"]
        predicted["decay_rate"] = min(slowest + ORACLE_TOLERANCE, 0.0)
        pairs = {
            "tracking_error_after_convergence_position": "tracking_error_after_convergence_m",
            "tracking_error_after_convergence_orientation": "tracking_error_after_convergence_rad",
            "estimation_error_after_convergence_position": "estimation_error_after_convergence_m",
            "estimation_error_after_convergence_orientation": (
                "estimation_error_after_convergence_rad"
            ),
            "max_abs_xi": "max_abs_xi",
            "peak_effort_ratio": "peak_effort_ratio",
            "decay_rate": "decay_rate",
        }
        for engine in ENGINES:
            cb = None if progress is None else (lambda f, e=engine: progress(e, f))
            m = _measured(self.keys, cfg, engine, cb)
            self.verified[engine] = _compared(m, predicted, pairs)
        return self.verified

    def is_robust(self) -> bool:
        """Whether the specification has a model set or a range of readings' ages."""
        k = self.keys
        return k.model_error > 0 or k.payload_error > 0 or _verified_delay(k) > k.delay

    def verify_monte_carlo(self, scheduler=None, workers: int = 2, progress: bool = False):
        """The scenario approach over the specification's model set and delays (docs: the
        design certificate): :func:`monte_carlo_runs` runs of :func:`monte_carlo_run` on Dask,
        each on a plant and a readings' age drawn from the set (seeds from
        :data:`MONTE_CARLO_SEED`, none of them the design's), for :meth:`verify_duration`.
        A run violates the certificate if it fails, clips a joint, grows in the hold, or
        measures above the predicted tracking or estimation error after convergence,
        ``|e/rho|`` or peak effort (the largest over the set's plants). Sets and returns
        :attr:`monte_carlo`."""
        from .sweep import dask_map

        keys, duration = self.keys, self.verify_duration()
        n = monte_carlo_runs(keys.risk, keys.confidence)
        seeds = [MONTE_CARLO_SEED + j for j in range(n)]
        rows: list[dict] = []
        dask_map(monte_carlo_run, [[keys] * n, [self.config] * n, seeds, [duration] * n],
                 scheduler, workers, rows.append,
                 "design --verify (Monte-Carlo)" if progress else None)  # fmt: skip
        rows.sort(key=lambda r: r["seed"])
        predicted = self.design.certificate["predicted"]
        limits = {key: predicted[p] for key, p in _MONTE_CARLO_PAIRS.items()}
        violations = []
        for row in rows:
            why = [row["error"]] if not row["ok"] else [
                f"{key} {row[key]:.3g} > {limit:.3g}" for key, limit in limits.items()
                if row[key] > limit
            ] + (["clipped joints"] if row["saturated_samples"] else []) + (
                [f"grows in the hold ({row['decay_rate']:+.3g}/s)"] if row["decay_rate"] >= 0
                else [])  # fmt: skip
            if why:
                violations.append(f"seed {row['seed']} (delay {row['delay']}): {'; '.join(why)}")
        self.monte_carlo = {
            "runs": n, "risk": keys.risk, "confidence": keys.confidence,
            "set": {"model_error": keys.model_error, "payload_error": keys.payload_error,
                    "delays": [keys.delay, _verified_delay(keys)], "distribution": "uniform",
                    "centres_of_mass": True, "first_seed": MONTE_CARLO_SEED},
            "limits": limits, "rows": rows, "violations": violations,
        }  # fmt: skip
        return self.monte_carlo

    def failures(self) -> list[str]:
        """``engine: metric`` of every measured value above its prediction, and every
        violation of the Monte-Carlo."""
        out = [f"{e}: {k} {r['measured']:.3g} > {r['predicted']:.3g}"
               for e, rows in self.verified.items() for k, r in rows.items()
               if not r["within"]]  # fmt: skip
        return out + [f"monte-carlo: {v}" for v in (self.monte_carlo or {}).get("violations", [])]

    @property
    def settings_file(self) -> str:
        """The designed settings' file name: ``team.toml`` (a team file), else ``config.toml``."""
        return "team.toml" if isinstance(self.config, TeamFile) else "config.toml"

    def config_toml(self) -> str:
        """The designed scenario settings as a flat TOML file ``--config`` accepts (a team
        file's: the team file with the designed ``[estimator]``)."""
        lines = ["# written by `coopctrl design`: the scenario's settings with the designed"
                 " estimator, for:", f"#   {self.command()}"]  # fmt: skip
        if isinstance(self.config, TeamFile):
            lines.append(self.config.toml().rstrip("\n"))
        else:
            values = {f.name: getattr(self.config, f.name) for f in dataclasses.fields(self.config)}
            lines.append(config_toml(values).rstrip("\n"))
        return "\n".join(lines) + "\n"

    def command(self) -> str:
        """The command that runs the designed team from :attr:`settings_file`."""
        k = self.keys
        if k.scenario == "team-file":
            return "coopctrl simulate --team team.toml --out DIR"
        if k.scenario == "team":
            return f"coopctrl team --robots {k.robots} --config config.toml --out DIR"
        if k.scenario == "youbots-3d" and _verified_delay(k) > 1:
            return (f"coopctrl team-processes youbots-3d --delay {_verified_delay(k)} --config"
                    " config.toml --out DIR")  # fmt: skip
        return f"coopctrl {k.scenario} --config config.toml --out DIR"

    def write(self, out_dir) -> list[Path]:
        """``certificate.json``, :attr:`settings_file`, ``certificate.png`` and, after
        :meth:`verify`, ``verify.json`` (and ``monte_carlo.json`` after
        :meth:`verify_monte_carlo`)."""
        from ..viz.figures import certificate_figure, close_figure

        out = Path(out_dir)
        written = [_io.write_json(out / "certificate.json", self.design.certificate),
                   _io.write_text(out / self.settings_file, self.config_toml())]  # fmt: skip
        fig = certificate_figure(self.design, self.config)
        written.append(_io.write_figure(out / "certificate.png", fig))
        close_figure(fig)
        if self.verified:
            written.append(_io.write_json(out / "verify.json", self.verified))
        if self.monte_carlo:
            written.append(_io.write_json(out / "monte_carlo.json", self.monte_carlo))
        return written

    def summary(self) -> str:
        c = self.design.certificate
        p = c["predicted"]
        lines = [
            f"k = {c['estimator']['k'][0]:.4g} (edge of the sampled loop {c['edge']['k'][0]:.4g},"
            f" instantaneous readings {c['edge']['k_instantaneous_readings'][0]:.4g}, margin"
            f" {c['margin']:g}); rho_inf = {c['estimator']['rho_inf'][0]:.4g} m /"
            f" {c['estimator']['rho_inf'][3]:.4g} rad; s = {c['estimator']['s']:.4g} /s",
            f"predicted: tracking <= {p['tracking_error_ultimate_m']:.3g} m /"
            f" {p['tracking_error_ultimate_rad']:.3g} rad, estimation <="
            f" {p['estimation_error_ultimate_m']:.3g} m, |e/rho| <= {p['max_abs_xi']:.3g},"
            f" peak effort {p['peak_effort_ratio']:.3g} of the limits",
            _bound_line(p),
        ]
        m = c["modes"]["slowest"]
        r = c["robust"]
        rates = [o["closed_loop_step"]["rate"] for o in c["modes"]["oracle"]]
        lines.append(
            f"slowest mode {m['rate']:+.3g}/s at {m['frequency']:.3g} Hz (the closed-loop"
            f" step's at {len(rates)} holds: {min(rates):+.3g} to {max(rates):+.3g}/s);"
            f" margins: model error +-{r['margin_model_error']:.3g}, readings"
            f" {r['margin_extra_delay_samples']} sample(s) older than delay_max"
        )
        on_set = c["modes"].get("slowest_over_model_set")
        if on_set is not None:
            lines.append(
                f"slowest mode over the model set {on_set['rate']:+.3g}/s at"
                f" {on_set['frequency']:.3g} Hz ({on_set['from']} on the plant {on_set['plant']},"
                f" t = {on_set['t']:.2f} s, readings {on_set['delay']} samples old)"
            )
        for engine, rows in self.verified.items():
            lines.append(f"{engine}: " + ", ".join(
                f"{k} {r['measured']:.3g}" + ("" if r["within"] else " (ABOVE)")
                for k, r in rows.items()))  # fmt: skip
        if self.monte_carlo:
            mc = self.monte_carlo
            lines.append(f"monte-carlo: {mc['runs']} runs (risk {mc['risk']:g}, confidence"
                         f" {mc['confidence']:g}), {len(mc['violations'])} violations")  # fmt: skip
        return "\n".join(lines)


def _bound_line(predicted: dict) -> str:
    at = predicted["peak_effort_bound_at"]
    after = predicted["peak_effort_bound_after_convergence"]
    return (
        f"effort bound at the errors Theorem 2 allows: {predicted['peak_effort_bound']:.3g} of"
        f" the limits (robot {at['robot']}'s {at['joint']} at t = {at['t']:.2f} s)"
        + ("" if after is None else f", {after:.3g} after the convergence time")
        + (
            "; above a limit, not enforced (effort_bound = false; a narrower rho0, tolerance or"
            " stiffness lowers it)"
            if predicted["peak_effort_bound"] > 1.0
            else ""
        )
    )


def _problem(keys: DesignKeys, cfg):
    """The scenario's team for the design: the believed robots, the offline constants, the
    start configurations and the leader's trajectory."""
    if keys.scenario == "team-file":
        robots, team, q_start = cfg.offline_constants()
        return robots, team, q_start, cfg.trajectory
    if keys.scenario == "youbots-3d":
        _box, grasps, guesses, trajectory = scenario_geometry(cfg)
        robots = [load_robot("youbot", "leader/"), load_robot("youbot", "follower/")]
        start = trajectory.pose(0.0)
        q_start = [solve_grasp_ik(r, start * g, q) for r, g, q in zip(robots, grasps, guesses)]
        return robots, team_constants(cfg), q_start, trajectory
    plant, robots, team, trajectory = teams.team_setup(_kinds(keys), cfg)
    return robots, team, [plant.robot_state(i)[0] for i in range(len(robots))], trajectory


def _designed_config(keys: DesignKeys, cfg, design: Design):
    k, rho0, rho_inf, s = design.k, design.rho0, design.rho_inf, design.s
    if keys.scenario == "team-file":
        rho_inf_file = (float(rho_inf[0]), float(rho_inf[3]))  # position [m], orientation [rad]
        rho0_file = (float(rho0[0]), float(rho0[3]))
        chosen = {"k": float(k[0]), "rho0": rho0_file, "rho_inf": rho_inf_file, "s": float(s)}
        return cfg.replaced(estimator=chosen)
    return dataclasses.replace(
        cfg, k=float(k[0]), rho0_position=float(rho0[0]), rho0_orientation=float(rho0[3]),
        rho_inf_position=float(rho_inf[0]), rho_inf_orientation=float(rho_inf[3]), s=float(s),
    )  # fmt: skip


def run_design(keys: DesignKeys, cfg) -> DesignStudy:
    """Design the scenario's team for the specification (:func:`~coopctrl.design.design_team`)
    and return it with the scenario settings it gives."""
    robots, team, q_start, trajectory = _problem(keys, cfg)
    spec = DesignSpec(
        dt=keys.dt,
        tracking_tolerance=keys.tracking_tolerance,
        convergence_time=keys.convergence_time,
        tracking_tolerance_orientation=keys.tracking_tolerance_orientation or None,
        delay=keys.delay,
        rho0=keys.rho0 or None,
        filter_margin=cfg.estimator["filter_margin"]
        if isinstance(cfg, TeamFile)
        else cfg.filter_margin,
        effort_allowance=keys.effort_allowance,
        effort_bound=keys.effort_bound,
        delay_max=keys.delay_max or None,
        joint_margin=keys.joint_margin,
        model_error=keys.model_error,
        payload_error=keys.payload_error,
        model_samples=keys.model_samples,
        # the youBots' scenario sets its posture gains; the others run the default
        posture_kp=getattr(cfg, "posture_kp", DesignSpec.posture_kp),
        posture_kd=getattr(cfg, "posture_kd", DesignSpec.posture_kd),
    )
    design = design_team(
        robots,
        team,
        q_start,
        trajectory,
        spec,
        oracle=closed_chain_oracle,
        path_run=closed_chain_path_torques,
    )
    return DesignStudy(keys, _designed_config(keys, cfg, design), design, {})
