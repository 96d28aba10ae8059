"""Beyond the paper: grippers that hold by friction. The two youBots carry the box along the
youbots-3d path on MuJoCo with frictional grasps (:class:`~coopctrl.sim.mujoco_plant.MujocoPlant`
``grasp="contact"``) over a grid of friction coefficients ``mu`` and three internal-force
setpoints, beside the rigid weld for reference.

Two kinds of hand (:class:`~coopctrl.friction.FrictionPads`): ``"gripper"`` (the default, the
youBot's two-finger gripper: a pad on each face of a tab, the fingers closed on it) and
``"pads"`` (one pad per hand pressed on by the arms). The setpoints (Remark 1's ``F_hat``, and
a gripper's closing force, offline constants every robot is handed):

- ``none``: no internal force, the paper's setting: a gripper's fingers touch the tab and no
  more; a pad has nothing pressing it on.
- ``rule of thumb``: twice what each hand's share of the weight needs by friction, ``2 c_i m g
  / mu`` of pressing force: shared by a gripper's two fingers (``c_i m g / mu`` each), or the
  arms' squeeze along the line between the grasps. One would pick it by hand; it ignores the
  moment each hand's share carries about its grasp.
- ``friction QP``: :func:`~coopctrl.friction.friction_setpoint` along the leader's path, with
  a margin, the followers' disagreement bound (:func:`~coopctrl.friction.disagreement_bound`
  at the estimator's ``rho_inf``) and the arms' effort limits along it; with grippers it also
  gives the fingers' force (at most :data:`STRONGEST_GRIP`).

The controllers and the runner are the rigid-grasp ones, unchanged: the followers still learn
nothing online but from their own sensors.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _io
from ..design import path_joint_efforts
from ..errors import ConfigurationError, FrictionConeError, SimulationDivergedError
from ..friction import FrictionPads, disagreement_bound, friction_setpoint
from ._report import record_run, recording_name, write_foxglove_layout
from .youbots3d import Youbots3DConfig, build, run_one, scenario_geometry

__all__ = [
    "HANDS",
    "MU_GRID",
    "STRONGEST_GRIP",
    "SETPOINTS",
    "STUDY_DEFAULTS",
    "GraspFrictionStudy",
    "design_friction_setpoint",
    "run_grasp_friction",
]

#: The friction coefficients of the study.
MU_GRID = (0.1, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0)
#: The internal-force setpoints of the study (module docstring).
SETPOINTS = ("none", "rule of thumb", "friction QP")
#: The kinds of hand of the study (module docstring).
HANDS = ("gripper", "pads")
#: The most a gripper's finger may press in the friction QP [N] (a bound of the study's, not a
#: datasheet's).
STRONGEST_GRIP = 10.0
#: The study's own defaults of youbots-3d keys: a 0.15 kg box. The default 0.8 kg box cannot
#: be held by friction at all: its still hold alone takes 0.74 of joint 4's effort limit, and
#: every newton of squeeze adds about 0.09 of it.
STUDY_DEFAULTS = {"box_mass": 0.15}
#: The rule of thumb's safety factor on the friction a hand's weight share needs.
RULE_OF_THUMB_SAFETY = 2.0
#: The margin of the friction QP: its cones are this much narrower (in mu and pad size).
MARGIN = 0.2
#: The control and simulation periods [s] the study's claims were measured at (MuJoCo's contact
#: settings are fixed: :mod:`coopctrl.sim.mujoco_plant`); at 0.5 ms the simple pads dropped the
#: box (not explained), so other steps are refused.
VALIDATED_DT = (1e-3, 2e-3)
#: The friction QP keeps each predicted effort times ``1 + EFFORT_ALLOWANCE`` within its limit
#: (what the prediction omits: the controllers' feedback and posture torques), as ``coopctrl
#: design`` does.
EFFORT_ALLOWANCE = 0.1


def _shares(cfg: Youbots3DConfig) -> list[float]:
    return [cfg.c_leader, cfg.c_follower]


def design_friction_setpoint(cfg: Youbots3DConfig, pads: FrictionPads, margin: float = MARGIN):
    """The friction QP's setpoint for the youbots-3d scenario ``cfg``: along the leader's path,
    with the followers' disagreement at ``rho_inf`` and the arms' efforts along the path
    (:func:`~coopctrl.design.path_joint_efforts`, every 0.1 s) times ``1 +``
    :data:`EFFORT_ALLOWANCE` within their limits.

    Raises:
        FrictionConeError: no setpoint (naming the hands and the cone they would need).
    """
    box, grasps, _, trajectory = scenario_geometry(cfg)
    K = [cfg.K_position] * 3 + [cfg.K_orientation] * 3
    rho = [cfg.rho_inf_position] * 3 + [cfg.rho_inf_orientation] * 3
    spread = disagreement_bound(box, grasps, _shares(cfg), K, rho)
    plant = build(cfg, "exact").plant  # the team at the start, placed by its grasp IK
    times = np.arange(0.0, trajectory.end_time + 0.05, 0.1)
    q_start = plant.robot_configurations()
    along = path_joint_efforts(plant.robots, box, grasps, q_start, trajectory, _shares(cfg), times)
    scale = 1.0 / (1.0 + EFFORT_ALLOWANCE)
    efforts = [[dataclasses.replace(e, limit=scale * e.limit) for e in mine] for mine in along]
    return friction_setpoint(box, grasps, trajectory, _shares(cfg), pads, margin=margin,
                             spread=spread, efforts=efforts)  # fmt: skip


def _rule_of_thumb(cfg: Youbots3DConfig, mu: float) -> float:
    """``2 max_i c_i m g / mu`` [N]: the pressing force of a hand."""
    return RULE_OF_THUMB_SAFETY * max(_shares(cfg)) * cfg.box_mass * 9.81 / mu


class _SlipWatch:
    """The runner's observer: the largest slip of any hand so far (position [m], angle [rad])."""

    def __init__(self) -> None:
        self.position = 0.0
        self.angle = 0.0

    def __call__(self, plant, t, q) -> None:
        slips = plant.slips()
        self.position = max(self.position, float(slips[:, 0].max()))
        self.angle = max(self.angle, float(slips[:, 1].max()))


def _run(cfg: Youbots3DConfig, progress, **plant_options) -> tuple[dict, object]:
    """One exact run on MuJoCo and its row; a run whose grasps broke is a row that says when
    (and no run)."""
    watch = _SlipWatch()
    row = {"held": True, "broke_at_s": None}
    try:
        run = run_one(cfg, "exact", progress, plant="mujoco", observer=watch, **plant_options)
    except SimulationDivergedError as exc:  # the grasps broke: the box slid out or fell
        row.update(held=False, broke_at_s=_time_of(str(exc)), failure=str(exc))
        run = None
    row.update(slip_max_m=watch.position, slip_angle_max_rad=watch.angle)
    if run is None:
        row.update({key: None for key in _RUN_METRICS})
        return row, None
    for name, errors in (("tracking", run.tracking_errors()),
                         ("estimation", run.estimation_errors())):  # fmt: skip
        row[f"{name}_error_max_position_m"] = float(np.linalg.norm(errors[:, :3], axis=1).max())
        row[f"{name}_error_max_orientation_rad"] = float(
            np.linalg.norm(errors[:, 3:], axis=1).max()
        )
    row.update(
        peak_effort_ratio=float(run.plant.peak_effort_ratio),
        saturated_steps=int(run.plant.saturated),
    )
    return row, run


#: What a run that ended reports beyond its slip (``None`` for a run that did not end).
_RUN_METRICS = (
    "tracking_error_max_position_m", "tracking_error_max_orientation_rad",
    "estimation_error_max_position_m", "estimation_error_max_orientation_rad",
    "peak_effort_ratio", "saturated_steps",
)  # fmt: skip


def _time_of(message: str) -> float | None:
    """The ``t = ... s`` of the runner's failure message."""
    try:
        return float(message.split("t = ")[1].split(" s")[0])
    except (IndexError, ValueError):
        return None


@dataclass
class GraspFrictionStudy:
    """The runs of :func:`run_grasp_friction`: one row per ``mu`` and setpoint, and the weld."""

    config: Youbots3DConfig
    mu_grid: list[float]
    half_size: float
    margin: float
    rows: list[dict]
    weld: dict
    wall_time_s: float
    hands: str = "gripper"
    #: the runs that ended (``"mu <mu>, <setpoint>"``, ``"weld"``) -> their run
    runs: dict = dataclasses.field(default_factory=dict)

    def metrics(self) -> dict:
        """What ``metrics.json`` holds."""
        return {
            "runs": self.rows,
            "weld": self.weld,
            "hands": self.hands,
            "mu_grid": self.mu_grid,
            "pad_half_size_m": self.half_size,
            "margin": self.margin,
            "config": dataclasses.asdict(self.config),
            "wall_time_s": self.wall_time_s,
        }

    def summary_table(self) -> str:
        """The study's table (Markdown): per run, the pressing force (a gripper's fingers',
        or the arms' squeeze), the slip, whether the box was carried, and the errors and
        effort where it was."""

        def num(x, fmt):
            return "-" if x is None else format(x, fmt)

        gripper = self.hands == "gripper"
        lines = [
            f"| mu | setpoint | {'grip' if gripper else 'squeeze'} [N] | slip max [mm] / [mrad]"
            " | held | tracking max [mm] | estimation max [mm] | peak effort |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in [*self.rows, self.weld]:
            if r["held"]:
                held = "yes"
            elif r.get("refused"):
                held = "refused"
            else:
                held = f"no (broke at {num(r['broke_at_s'], '.2f')} s)"
            slip = "-" if r.get("refused") else (
                f"{1e3 * r['slip_max_m']:.3g} / {1e3 * r['slip_angle_max_rad']:.3g}")  # fmt: skip
            track = r["tracking_error_max_position_m"]
            est = r["estimation_error_max_position_m"]
            force = r["grip_N"] if gripper and r["mu"] is not None else r["squeeze_N"]
            lines.append(
                f"| {num(r['mu'], '.2f')} | {r['setpoint']} | {num(force, '.2f')} |"
                f" {slip} | {held} | {num(track and 1e3 * track, '.3g')} |"
                f" {num(est and 1e3 * est, '.3g')} | {num(r['peak_effort_ratio'], '.2f')} |"
            )
        return "\n".join(lines)

    def write(self, out_dir: str | Path, record: int | None = None) -> list[Path]:
        """``metrics.json``, ``grasp_friction.md`` and ``grasp_friction.png`` into ``out_dir``;
        with ``record`` (every how many log rows) each run that ended as a recording (a run
        whose grasps broke has none)."""
        from ..viz.figures import close_figure, grasp_friction_figure

        out = Path(out_dir)
        written = [
            _io.write_json(out / "metrics.json", self.metrics()),
            _io.write_text(out / "grasp_friction.md", self.summary_table() + "\n"),
        ]
        if record is not None and self.runs:
            for label, run in self.runs.items():
                path = out / recording_name(label)
                written.append(record_run(path, run, run.metrics, self.config, record))
            written.append(write_foxglove_layout(out, next(iter(self.runs.values())).plant))
        fig = grasp_friction_figure(self.rows, self.weld, self.config.box_mass, self.hands)
        written.append(_io.write_figure(out / "grasp_friction.png", fig))
        close_figure(fig)
        return written


def run_grasp_friction(
    config: Youbots3DConfig | None = None,
    mu_grid=MU_GRID,
    half_size: float = 0.02,
    margin: float = MARGIN,
    progress=None,
    hands: str = "gripper",
) -> GraspFrictionStudy:
    """Run the study: per ``mu`` of ``mu_grid`` and setpoint of :data:`SETPOINTS` one exact run
    on MuJoCo's contact plant, then the weld with no internal force.

    Args:
        config: the youbots-3d settings (default: :data:`STUDY_DEFAULTS`); its ``squeeze`` and
            ``internal_wrench`` are the study's to set.
        mu_grid: the friction coefficients (each > 0).
        half_size: the pads' half width [m].
        margin: the friction QP's margin.
        progress: optional ``progress(label, fraction)``.
        hands: ``"gripper"`` or ``"pads"`` (:data:`HANDS`, module docstring).

    Raises:
        ConfigurationError: an empty grid or a bad value.
    """
    cfg = config or Youbots3DConfig(**STUDY_DEFAULTS)
    if cfg.squeeze or cfg.internal_wrench:
        raise ConfigurationError(
            "squeeze, internal_wrench: the study sets the internal-force setpoint itself"
        )
    if hands not in HANDS:
        raise ConfigurationError(f"hands: one of {', '.join(HANDS)}, got {hands!r}")
    grid = [float(mu) for mu in mu_grid]
    if not grid or any(not mu > 0 for mu in grid):
        raise ConfigurationError(f"mu_grid: friction coefficients > 0, got {list(mu_grid)!r}")
    lo, hi = VALIDATED_DT
    if not lo <= cfg.dt <= hi:
        raise ConfigurationError(
            f"dt: the friction study is validated at steps of {1e3 * lo:g} to {1e3 * hi:g} ms,"
            f" got {1e3 * cfg.dt:g} ms (at 0.5 ms the simple pads dropped the box)"
        )
    gripper = hands == "gripper"
    start = time.perf_counter()
    rows, runs = [], {}
    for mu in grid:
        pads = FrictionPads(mu=mu, half_size=half_size, grip=STRONGEST_GRIP if gripper else None)
        for setpoint in SETPOINTS:
            label = f"mu {mu:g}, {setpoint}"
            cb = None if progress is None else (lambda f, n=label: progress(n, f))
            row = {"mu": mu, "setpoint": setpoint, "refused": None, "grip_N": None}
            run_cfg, squeeze, grip = cfg, 0.0, 0.0
            if setpoint == "rule of thumb" and gripper:
                grip = 0.5 * _rule_of_thumb(cfg, mu)  # each finger's
            elif setpoint == "rule of thumb":
                squeeze = _rule_of_thumb(cfg, mu)
                run_cfg = dataclasses.replace(cfg, squeeze=squeeze)
            elif setpoint == "friction QP":
                try:
                    sp = design_friction_setpoint(cfg, pads, margin)
                except FrictionConeError as exc:
                    rows.append({**row, **_refused(str(exc))})
                    continue
                squeeze, grip = float(sp.squeeze.max()), sp.grip
                run_cfg = dataclasses.replace(cfg, internal_wrench=tuple(sp.internal_wrench))
            row["squeeze_N"] = squeeze
            run_pads = pads
            if gripper:
                row["grip_N"] = grip
                run_pads = dataclasses.replace(pads, grip=grip)
            try:
                measured, runs[label] = _run(run_cfg, cb, grasp="contact", pads=run_pads)
                row.update(measured)
            except ConfigurationError as exc:  # a start the arms cannot hold (effort limits)
                row.update(_refused(str(exc)))
            rows.append(row)
    cb = None if progress is None else (lambda f: progress("weld", f))
    measured, runs["weld"] = _run(cfg, cb)
    weld = {"mu": None, "setpoint": "weld (rigid)", "squeeze_N": 0.0, "grip_N": None,
            "refused": None, **measured}  # fmt: skip
    runs = {label: run for label, run in runs.items() if run is not None}
    return GraspFrictionStudy(cfg, grid, half_size, margin, rows, weld,
                              time.perf_counter() - start, hands, runs)  # fmt: skip


def _refused(reason: str) -> dict:
    """A row with no run: the setpoint does not exist or the arms cannot hold the start."""
    empty = dict.fromkeys(("squeeze_N", "broke_at_s", "slip_max_m", "slip_angle_max_rad"))
    return {**empty, **dict.fromkeys(_RUN_METRICS), "refused": reason, "held": False}
