"""``coopctrl design``: a team designed from a TOML specification, its certificate, and the
designed team run on both plants beside what the certificate predicted.

A specification is a flat TOML file. Design keys (:class:`DesignKeys`): ``scenario``, ``dt``,
``tracking_tolerance`` and ``convergence_time`` are required; the others have defaults. Every
other key is a setting of the scenario (its path, box, impedance gains, squeeze; see
``coopctrl youbots-3d --help``) except the estimator's, which the design chooses.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from .. import _io
from ..config import load_config, option, positive, read_config_file
from ..design import Design, DesignSpec, design_team
from ..errors import ConfigurationError
from ..robots import load_robot
from ..sim.plant import ENGINES, solve_grasp_ik
from .youbots3d import Youbots3DConfig, run_one, scenario_geometry, team_constants

__all__ = ["SCENARIOS", "DESIGNED_KEYS", "DesignKeys", "DesignStudy", "run_design"]

#: The scenarios a specification can name.
SCENARIOS = ("youbots-3d",)
#: The scenario keys the design chooses (a specification may not set them).
DESIGNED_KEYS = (
    "k", "rho0_position", "rho0_orientation", "rho_inf_position", "rho_inf_orientation", "s",
)  # fmt: skip
REQUIRED = ("scenario", "dt", "tracking_tolerance", "convergence_time")


@dataclass(frozen=True)
class DesignKeys:
    """The design keys of a specification (the rest are the scenario's settings)."""

    scenario: str = option("youbots-3d", "the scenario the design is for (youbots-3d)",
                           lambda x: x in SCENARIOS, " or ".join(SCENARIOS))  # fmt: skip
    dt: float = option(1e-3, "control period [s] (required)", positive, "> 0")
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
    delay: int = option(1, "the readings' age in samples (youbots-3d reads one sample late;"
                        " design_team takes any)", lambda x: x == 1, "1")  # fmt: skip
    rho0: float = option(0.5, "rho(0) on every axis [m, rad]", positive, "> 0")
    effort_allowance: float = option(
        0.1, "predicted peak effort = inverse dynamics x (1 + this)",
        lambda x: 0 <= x < 10, "in [0, 10)",
    )  # fmt: skip
    verify_duration: float = option(20.0, "--verify: simulated time of each run [s]", positive,
                                    "> 0")  # fmt: skip


def read_spec(path) -> tuple[DesignKeys, Youbots3DConfig]:
    """Read and validate a specification file (module docstring).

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
    chosen = sorted(set(values) & set(DESIGNED_KEYS))
    if chosen:
        raise ConfigurationError(f"{chosen[0]}: chosen by the design, not a specification key")
    design_fields = {f.name for f in dataclasses.fields(DesignKeys)}
    keys = load_config(DesignKeys, {k: v for k, v in values.items() if k in design_fields})
    scenario = {k: v for k, v in values.items() if k not in design_fields}
    scenario["dt"] = keys.dt
    cfg = load_config(Youbots3DConfig, scenario)
    return keys, cfg


@dataclass
class DesignStudy:
    """A design, the scenario settings it gives, and (after :meth:`verify`) measured runs."""

    keys: DesignKeys
    config: Youbots3DConfig
    design: Design
    verified: dict

    def verify(self, progress=None) -> dict:
        """Run the designed team (exact model) on every engine; measured beside predicted."""
        cfg = dataclasses.replace(self.config, duration=self.keys.verify_duration)
        predicted = self.design.certificate["predicted"]
        pairs = {
            "tracking_error_final_position": "tracking_error_ultimate_m",
            "tracking_error_final_orientation": "tracking_error_ultimate_rad",
            "estimation_error_final_position": "estimation_error_ultimate_m",
            "estimation_error_final_orientation": "estimation_error_ultimate_rad",
            "max_abs_xi": "max_abs_xi",
            "peak_effort_ratio": "peak_effort_ratio",
        }
        for engine in ENGINES:
            cb = None if progress is None else (lambda f, e=engine: progress(e, f))
            m = run_one(cfg, "exact", cb, plant=engine).metrics
            rows = {
                key: {
                    "predicted": predicted[p],
                    "measured": m[key],
                    "within": bool(m[key] <= predicted[p]),
                }
                for key, p in pairs.items()
            }
            rows["saturated_samples"] = {"predicted": 0, "measured": m["saturated_samples"],
                                         "within": m["saturated_samples"] == 0}  # fmt: skip
            self.verified[engine] = rows
        return self.verified

    def failures(self) -> list[str]:
        """``engine: metric`` of every measured value above its prediction."""
        return [f"{e}: {k} {r['measured']:.3g} > {r['predicted']:.3g}"
                for e, rows in self.verified.items() for k, r in rows.items()
                if not r["within"]]  # fmt: skip

    def config_toml(self) -> str:
        """The designed scenario settings as a flat TOML file ``--config`` accepts."""
        lines = ["# written by `coopctrl design`: the scenario's settings with the designed"
                 " estimator"]  # fmt: skip
        for f in dataclasses.fields(self.config):
            value = getattr(self.config, f.name)
            lines.append(f"{f.name} = {value!r}" if isinstance(value, (int, float)) else
                         f'{f.name} = "{value}"')  # fmt: skip
        return "\n".join(lines) + "\n"

    def write(self, out_dir) -> list[Path]:
        """``certificate.json``, ``config.toml``, ``certificate.png`` and, after
        :meth:`verify`, ``verify.json``."""
        from ..viz.figures import certificate_figure, close_figure

        out = Path(out_dir)
        written = [_io.write_json(out / "certificate.json", self.design.certificate),
                   _io.write_text(out / "config.toml", self.config_toml())]  # fmt: skip
        fig = certificate_figure(self.design, self.config)
        written.append(_io.write_figure(out / "certificate.png", fig))
        close_figure(fig)
        if self.verified:
            written.append(_io.write_json(out / "verify.json", self.verified))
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
        ]
        for engine, rows in self.verified.items():
            lines.append(f"{engine}: " + ", ".join(
                f"{k} {r['measured']:.3g}" + ("" if r["within"] else " (ABOVE)")
                for k, r in rows.items()))  # fmt: skip
        return "\n".join(lines)


def run_design(keys: DesignKeys, cfg: Youbots3DConfig) -> DesignStudy:
    """Design the scenario's team for the specification (:func:`~coopctrl.design.design_team`)
    and return it with the scenario settings it gives."""
    box, grasps, guesses, trajectory = scenario_geometry(cfg)
    robots = [load_robot("youbot", "leader/"), load_robot("youbot", "follower/")]
    start = trajectory.pose(0.0)
    q_start = [solve_grasp_ik(r, start * g, q) for r, g, q in zip(robots, grasps, guesses)]
    team = team_constants(cfg)
    spec = DesignSpec(
        dt=keys.dt,
        tracking_tolerance=keys.tracking_tolerance,
        convergence_time=keys.convergence_time,
        tracking_tolerance_orientation=keys.tracking_tolerance_orientation or None,
        delay=keys.delay,
        D=tuple(team.D), K=tuple(team.K), c=tuple(team.c),
        rho0=keys.rho0,
        squeeze=team.internal_wrench if cfg.squeeze > 0 else None,
        filter_margin=cfg.filter_margin,
        effort_allowance=keys.effort_allowance,
    )  # fmt: skip
    design = design_team(robots, box, grasps, q_start, trajectory, spec)
    designed = dataclasses.replace(
        cfg,
        k=float(design.k[0]),
        rho0_position=float(design.rho0[0]), rho0_orientation=float(design.rho0[3]),
        rho_inf_position=float(design.rho_inf[0]), rho_inf_orientation=float(design.rho_inf[3]),
        s=float(design.s),
    )  # fmt: skip
    return DesignStudy(keys, designed, design, {})
