"""Matplotlib figures of the scenarios (PNG-ready, with units and legends)."""

from __future__ import annotations

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.figure import Figure

__all__ = [
    "paper_1d_figures",
    "youbots_3d_figures",
    "team_figures",
    "crosscheck_figure",
    "compliance_figure",
    "grasp_friction_figure",
    "certificate_figure",
    "close_figure",
]

_STYLE = {
    "proposed": {"color": "tab:blue", "lw": 1.6, "label": "proposed (22)-(23)"},
    "kosuge": {"color": "tab:orange", "lw": 1.4, "label": "baseline [14] (reconstruction)"},
    "explicit": {"color": "0.45", "lw": 1.0, "ls": "--", "label": "explicit communication"},
}
_MODEL_TITLE = {"exact": "exact model", "deviated": "5 % model and force deviations"}


def _new(rows: int, cols: int, title: str) -> tuple[Figure, object]:
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(5.2 * cols, 2.9 * rows),
        squeeze=False,
        sharex="col",
        constrained_layout=True,
    )
    fig.suptitle(title)
    return fig, axes


def close_figure(fig: Figure) -> None:
    """Release a figure made here (pyplot keeps figures alive until closed)."""
    plt.close(fig)


def _zoom_window(study) -> tuple[float, float]:
    t_end = study.config.duration
    return 0.75 * t_end, t_end


def paper_1d_figures(study) -> dict[str, Figure]:
    """Figs. 6-9 of the paper from a 1-D study: estimation error, tracking error, controls,
    interaction forces; proposed against the baseline, explicit communication for reference.

    Returns:
        ``{filename: figure}``.
    """
    cfg = study.config
    w_f = (1.0 + cfg.c_follower) / 3.0
    runs = study.runs
    t0, t1 = _zoom_window(study)
    figs: dict[str, Figure] = {}
    k = slice(None, None, max(1, round(0.005 / cfg.dt)))  # drawn at 200 Hz: the lines look alike

    # Fig. 6: e with the +-rho bounds; whole run and the last quarter.
    fig, axes = _new(
        2, 2, "Fig. 6: estimation error e = (x_o - x_df)/(1 - w_f) and bounds +-rho(t)"
    )
    for row, model in enumerate(("exact", "deviated")):
        for col in range(2):
            ax = axes[row][col]
            ref = runs[f"proposed-{model}"]
            for est in ("kosuge", "proposed"):
                run = runs[f"{est}-{model}"]
                ax.plot(run.result.t[k], run.e[k], **_STYLE[est])
            ax.plot(ref.result.t[k], ref.rho[k], "k--", lw=1.0, label="+-rho(t)")
            ax.plot(ref.result.t[k], -ref.rho[k], "k--", lw=1.0)
            ax.set_ylabel("e [m]")
            ax.grid(alpha=0.3)
            if col == 1:
                ax.set_xlim(t0, t1)
                ax.set_ylim(-3 * cfg.rho_inf, 3 * cfg.rho_inf)
                ax.set_title(f"{_MODEL_TITLE[model]}: last quarter (zoom)")
            else:
                ax.set_title(_MODEL_TITLE[model])
    axes[0][0].legend(loc="upper right", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    figs["fig6_estimation_error.png"] = fig

    # Fig. 7: tracking error x_o - x_dl, with Corollary 2's ultimate bound.
    bound = w_f * cfg.rho_inf
    fig, axes = _new(2, 2, "Fig. 7: tracking error x_o - x_dl")
    for row, model in enumerate(("exact", "deviated")):
        for col in range(2):
            ax = axes[row][col]
            for est in ("kosuge", "explicit", "proposed"):
                run = runs[f"{est}-{model}"]
                r = run.result
                ax.plot(r.t[k], (r.x_o - r.x_ref[:, 0])[k], **_STYLE[est])
            ax.axhline(bound, color="k", ls=":", lw=1.0, label="+-(c_f+1)/3 rho_inf (Cor. 2)")
            ax.axhline(-bound, color="k", ls=":", lw=1.0)
            ax.set_ylabel("x_o - x_dl [m]")
            ax.grid(alpha=0.3)
            if col == 1:
                ax.set_xlim(t0, t1)
                ax.set_ylim(-4 * bound, 4 * bound)
                ax.set_title(f"{_MODEL_TITLE[model]}: last quarter (zoom)")
            else:
                ax.set_title(_MODEL_TITLE[model])
    axes[0][0].legend(loc="upper right", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    figs["fig7_tracking_error.png"] = fig

    # Figs. 8 and 9: per robot, control inputs and interaction forces.
    for filename, title, column, symbol in (
        ("fig8_control_inputs.png", "Fig. 8: control inputs", "U", "U"),
        ("fig9_interaction_forces.png", "Fig. 9: interaction forces on the robots", "F", "F"),
    ):
        fig, axes = _new(2, 2, title)
        for row, model in enumerate(("exact", "deviated")):
            for col, who in enumerate(("leader", "follower")):
                ax = axes[row][col]
                for est in ("kosuge", "explicit", "proposed"):
                    r = runs[f"{est}-{model}"].result
                    ax.plot(r.t[k], getattr(r, column)[k, col], **_STYLE[est])
                sub = "l" if who == "leader" else "f"
                ax.set_ylabel(f"{symbol}_{sub} [N]")
                ax.set_title(f"{who}, {_MODEL_TITLE[model]}")
                ax.grid(alpha=0.3)
        axes[0][0].legend(loc="upper right", fontsize=8)
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
        figs[filename] = fig
    return figs


_AXIS_NAMES = ("x [m]", "y [m]", "z [m]", "rot x [rad]", "rot y [rad]", "rot z [rad]")
_RUN_STYLE = {
    "exact": {"color": "tab:blue", "lw": 1.4, "label": "exact model, sampled sensing"},
    "deviated": {"color": "tab:red", "lw": 1.2, "label": "5 % plant errors + F/T noise"},
    "ideal": {"color": "0.4", "lw": 1.0, "ls": "--", "label": "ideal (instantaneous) sensing"},
}


_ESTIMATOR_COLOR = {"proposed": "tab:blue", "baseline": "tab:orange", "explicit": "0.35"}


def _estimators_figure(runs, cfg) -> Figure:
    """The 3-D grid: each estimator's estimation and tracking errors, exact and deviated."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 6.5), sharex=True, constrained_layout=True)
    fig.suptitle("Two youBots: proposed estimator vs baseline [14] (reconstruction) vs explicit"
                 " communication")  # fmt: skip
    for name, run in runs.items():
        if name == "ideal":
            continue
        kind = name.split("-")[0] if "-" in name else "proposed"
        model = name.split("-")[-1]
        exact = model == "exact"
        style = {
            "color": _ESTIMATOR_COLOR[kind],
            "lw": 1.3 if exact else 1.0,
            "ls": "-" if exact else "--",
            "label": f"{kind}, {model} model",
        }
        est, track = run.estimation_errors(), run.tracking_errors()
        floor = 1e-9
        axes[0, 0].semilogy(run.log.t, np.linalg.norm(est[:, :3], axis=1) + floor, **style)
        axes[0, 1].semilogy(run.log.t, np.linalg.norm(est[:, 3:], axis=1) + floor, **style)
        axes[1, 0].semilogy(run.log.t, np.linalg.norm(track[:, :3], axis=1) + floor, **style)
        axes[1, 1].semilogy(run.log.t, np.linalg.norm(track[:, 3:], axis=1) + floor, **style)
    axes[0, 0].set_ylabel("estimation ||x_dl - x_df||, position [m]")
    axes[0, 1].set_ylabel("estimation, orientation [rad]")
    axes[1, 0].set_ylabel("tracking ||x_o - x_dl||, position [m]")
    axes[1, 1].set_ylabel("tracking, orientation [rad]")
    bound = (cfg.c_follower + 1) / 3 * cfg.rho_inf_position
    axes[1, 0].axhline(bound, color="k", ls=":", lw=1.0, label="(c_f+1)/3 rho_inf (Cor. 2)")
    for ax in axes.ravel():
        ax.grid(alpha=0.3, which="both")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[1, 0].legend(fontsize=7, ncol=2)
    return fig


def youbots_3d_figures(study) -> dict[str, Figure]:
    """Figures of the two-youBot scenario: estimation errors with bounds on all six axes,
    tracking errors, grasp wrenches and joint efforts.

    Returns:
        ``{filename: figure}``.
    """
    cfg = study.config
    runs = study.runs
    figs: dict[str, Figure] = {}
    w_f = (1.0 + cfg.c_follower) / 3.0

    fig, axes = plt.subplots(2, 3, figsize=(15, 6.5), sharex=True, constrained_layout=True)
    fig.suptitle("Follower's estimation error e = (x_o (-) x_df)/(1 - w_f) and bounds +-rho(t)")
    proposed = {n: r for n, r in runs.items() if n in _RUN_STYLE}
    for name, run in proposed.items():
        e = run.log.errors[:, 1] / (1.0 - w_f)
        for j, ax in enumerate(axes.ravel()):
            ax.plot(run.log.t, e[:, j], **_RUN_STYLE[name])
    some = next(iter(runs.values()))
    t = some.log.t
    rho_p = (cfg.rho0_position - cfg.rho_inf_position) * np.exp(-cfg.s * t) + cfg.rho_inf_position
    rho_r = (cfg.rho0_orientation - cfg.rho_inf_orientation) * np.exp(-cfg.s * t)
    rho_r = rho_r + cfg.rho_inf_orientation
    for j, ax in enumerate(axes.ravel()):
        rho = rho_p if j < 3 else rho_r
        ax.plot(t, rho, "k--", lw=0.9, label="+-rho(t)")
        ax.plot(t, -rho, "k--", lw=0.9)
        ax.set_ylim(-2.5 * rho[-1], 2.5 * rho[-1])
        ax.set_title(_AXIS_NAMES[j].split(" [")[0])
        ax.set_ylabel("e " + _AXIS_NAMES[j].split(" ", 1)[-1])
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0][0].legend(fontsize=8, loc="lower right")
    figs["estimation_errors.png"] = fig

    fig, axes = plt.subplots(1, 2, figsize=(12, 3.8), constrained_layout=True)
    fig.suptitle("Object tracking error ||x_o (-) x_dl||")
    for name, run in proposed.items():
        err = run.tracking_errors()
        axes[0].semilogy(run.log.t, np.linalg.norm(err[:, :3], axis=1) + 1e-12, **_RUN_STYLE[name])
        axes[1].semilogy(run.log.t, np.linalg.norm(err[:, 3:], axis=1) + 1e-12, **_RUN_STYLE[name])
    bound = (cfg.c_follower + 1) / 3 * cfg.rho_inf_position
    axes[0].axhline(bound, color="k", ls=":", lw=1.0, label="(c_f+1)/3 rho_inf (Cor. 2)")
    axes[0].set_ylabel("position [m]")
    axes[1].set_ylabel("orientation [rad]")
    for ax in axes:
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=8)
    figs["tracking_errors.png"] = fig

    compared = [n for n in runs if n.split("-")[0] in ("baseline", "explicit")]
    if compared:
        figs["estimators.png"] = _estimators_figure(runs, cfg)

    fig, axes = plt.subplots(2, 2, figsize=(12, 6), sharex=True, constrained_layout=True)
    fig.suptitle("Wrenches the box exerts on each hand (true), world axes")
    labels = ("x", "y", "z")
    for row, who in enumerate(("leader", "follower")):
        run = runs.get("exact") or some
        W = run.log.wrench_true[:, row]
        for j in range(3):
            axes[row][0].plot(run.log.t, W[:, j], lw=1.0, label=f"F_{labels[j]}")
            axes[row][1].plot(run.log.t, W[:, 3 + j], lw=1.0, label=f"tau_{labels[j]}")
        axes[row][0].set_ylabel(f"{who} force [N]")
        axes[row][1].set_ylabel(f"{who} torque [N m]")
        for ax in axes[row]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8, ncol=3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    figs["wrenches.png"] = fig

    fig, axes = plt.subplots(1, 2, figsize=(12, 3.8), sharey=True, constrained_layout=True)
    fig.suptitle("Joint efforts relative to the youBot's limits, |tau_j| / limit_j")
    run = runs.get("exact") or some
    for i, ax in enumerate(axes):
        robot = run.plant.robots[i]
        names = [robot.model.names[j].split("/")[-1] for j in range(1, robot.model.njoints)]
        ratio = np.abs(run.log.tau[i]) / robot.effort_limit
        for j in range(ratio.shape[1]):
            ax.plot(run.log.t, ratio[:, j], lw=1.0, label=names[j])
        ax.axhline(1.0, color="k", ls="--", lw=1.0)
        ax.set_title(("leader", "follower")[i])
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("|tau| / limit")
    axes[1].legend(fontsize=7, ncol=2)
    figs["joint_efforts.png"] = fig
    return figs


def team_figures(run) -> dict[str, Figure]:
    """Figures of a team run: the measured load split against ``c_i``, the followers'
    estimation errors with their bounds, the leader's tracking error.

    Returns:
        ``{filename: figure}``.
    """
    log, cfg = run.log, run.config
    figs: dict[str, Figure] = {}
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    labels = [
        f"{'leader' if i == run.leader else 'follower'} {i} ({kind})"
        for i, kind in enumerate(run.kinds)
    ]

    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    Fz = log.wrench_true[1:, :, 2]
    share = Fz / Fz.sum(axis=1, keepdims=True)
    for i in range(len(run.kinds)):
        color = colors[i % len(colors)]
        ax.plot(log.t[1:], share[:, i], color=color, lw=1.3, label=f"{labels[i]}: measured")
        ax.axhline(run.c[i], color=color, ls="--", lw=1.0, label=f"c_{i} = {run.c[i]:.3f}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("share of the vertical load F_iz / sum F_z")
    ax.set_title("Load sharing (16): each robot's share of the box's vertical load")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    figs["load_sharing.png"] = fig

    fig, axes = plt.subplots(1, 2, figsize=(12, 3.8), constrained_layout=True)
    rho = (cfg.rho0_position - cfg.rho_inf_position) * np.exp(-cfg.s * log.t) + cfg.rho_inf_position
    for i in range(len(run.kinds)):
        if i == run.leader:
            continue
        w = (1 + run.c[i]) / (len(run.kinds) + 1)
        e = np.abs(log.errors[:, i, :3] / (1 - w)).max(axis=1)
        axes[0].semilogy(log.t, e + 1e-12, color=colors[i % len(colors)], label=labels[i])
    axes[0].semilogy(log.t, rho, "k--", lw=1.0, label="rho(t) (position)")
    axes[0].set_title("followers: max_j |e_j| on position axes")
    axes[0].set_ylabel("[m]")
    axes[1].semilogy(log.t, np.linalg.norm(log.errors[:, run.leader, :3], axis=1) + 1e-12,
                     color="k", label="||p_o - p_dl||")  # fmt: skip
    axes[1].set_title("object tracking error (position)")
    axes[1].set_ylabel("[m]")
    for ax in axes:
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    figs["errors.png"] = fig
    return figs


def crosscheck_figure(differences: dict[str, dict[str, np.ndarray]]) -> Figure:
    """MuJoCo minus Pinocchio over time, one column per run: the box's position and rotation
    distances, and each robot's grasp-force distance.

    Args:
        differences: ``{run: {"t", "position", "rotation", "force" (K, N)}}`` (SI units).
    """
    fig, axes = _new(2, len(differences), "The same run on MuJoCo and on Pinocchio: |difference|")
    floor = 1e-12  # log axes: exact zeros drawn at the floor
    for col, (name, d) in enumerate(differences.items()):
        ax = axes[0, col]
        ax.semilogy(d["t"], np.maximum(d["position"], floor), label="box position [m]")
        ax.semilogy(d["t"], np.maximum(d["rotation"], floor), label="box rotation [rad]")
        ax.set_title(f"{name} run")
        ax.legend(fontsize=8)
        ax = axes[1, col]
        for i in range(d["force"].shape[1]):
            role = "leader" if i == 0 else f"follower {i}"
            ax.semilogy(
                d["t"], np.maximum(d["force"][:, i], floor), label=f"{role} grasp force [N]"
            )
        ax.set_xlabel("t [s]")
        ax.legend(fontsize=8)
        for ax in axes[:, col]:
            ax.grid(True, which="both", alpha=0.3)
    return fig


def compliance_figure(rows: list[dict]) -> Figure:
    """The compliance study: errors and the follower's load share against the weld stiffness.

    Args:
        rows: :attr:`~coopctrl.scenarios.compliance.ComplianceStudy.rows` (SI units).
    """
    k = np.array([r["stiffness_N_per_m"] for r in rows])
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8), constrained_layout=True)
    fig.suptitle("Two youBots on MuJoCo: what a compliant grasp costs (exact run)")
    series = [
        ("grasp_error_max_m", "grasp deflection max"),
        ("follower_view_error_max_position_m", "follower's view of the box, error max"),
        ("tracking_error_final_position_m", "tracking error final"),
        ("estimation_error_final_position_m", "estimation error final"),
    ]
    for key, label in series:
        axes[0].loglog(k, [r[key] for r in rows], "o-", label=label)
    axes[0].set(xlabel="weld stiffness for half the box [N/m]", ylabel="[m]", title="position")
    for key, label in [
        ("follower_view_error_max_orientation_rad", "follower's view of the box, error max"),
        ("tracking_error_final_orientation_rad", "tracking error final"),
        ("estimation_error_final_orientation_rad", "estimation error final"),
    ]:
        axes[1].loglog(k, [r[key] for r in rows], "o-", label=label)
    axes[1].set(xlabel="weld stiffness for half the box [N/m]", ylabel="[rad]",
                title="orientation")  # fmt: skip
    c_f = rows[0]["follower_load_share_commanded"]
    axes[2].semilogx(k, [r["follower_load_share"] for r in rows], "o-", label="measured")
    axes[2].axhline(c_f, color="k", ls="--", label="c_f")
    axes[2].set(
        xlabel="weld stiffness for half the box [N/m]",
        ylabel="share of the weight",
        title="follower's load share, still hold",
        ylim=(c_f - 0.05, c_f + 0.05),
    )
    axes[2].ticklabel_format(axis="y", useOffset=False)
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    return fig


def grasp_friction_figure(
    rows: list[dict], weld: dict, box_mass: float, hands: str = "gripper"
) -> Figure:
    """The frictional-grasp study: each setpoint's largest slip (along the contact plane and
    in rotation) and tracking error against ``mu``, the weld beside them.

    Args:
        rows: :attr:`~coopctrl.scenarios.grasp_friction.GraspFrictionStudy.rows` (SI units).
        weld: the weld's row. box_mass: [kg], for the title.
        hands: ``"gripper"`` or ``"pads"``, for the title.
    """
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), constrained_layout=True)
    how = "two-finger grippers" if hands == "gripper" else "pads pressed on by the arms"
    fig.suptitle(f"Two youBots carry a {box_mass:g} kg box by friction ({how}; MuJoCo, exact run)")
    setpoints = list(dict.fromkeys(r["setpoint"] for r in rows))
    keys = ("slip_max_m", "slip_angle_max_rad", "tracking_error_max_position_m")
    for n, setpoint in enumerate(setpoints):
        mine = [r for r in rows if r["setpoint"] == setpoint]
        color = f"C{n}"
        for ax, key in zip(axes, keys):
            held = [r for r in mine if r["held"] and r[key] is not None]
            dropped = [r for r in mine if not r["held"] and r[key] is not None]
            if held:
                ax.plot([r["mu"] for r in held], [1e3 * r[key] for r in held], "o-",
                        color=color, label=f"{setpoint}: carried")  # fmt: skip
            if dropped:
                ax.plot([r["mu"] for r in dropped], [1e3 * r[key] for r in dropped], "x",
                        color=color, ms=9, mew=2,
                        label=f"{setpoint}: dropped (its slip until then)")  # fmt: skip
            for r in mine:
                if r["refused"]:
                    ax.axvline(r["mu"], color=color, ls=":", lw=1)
    axes[0].axhline(1.0, color="k", ls="--", lw=0.8, label="1 mm")
    axes[0].set(xlabel="friction coefficient mu", ylabel="largest slide of a hand [mm]",
                yscale="log", ylim=(0.01, 100),
                title="slide on the box (dotted: no setpoint)")  # fmt: skip
    axes[1].set(xlabel="friction coefficient mu", ylabel="largest rotation of a hand [mrad]",
                yscale="log", ylim=(0.1, 1000), title="rotation on the box")  # fmt: skip
    if weld["tracking_error_max_position_m"] is not None:
        w = 1e3 * weld["tracking_error_max_position_m"]
        axes[2].axhline(w, color="k", lw=1, label="weld (rigid)")
        axes[2].axhline(2 * w, color="k", ls="--", lw=0.8, label="2 x weld")
    axes[2].set(xlabel="friction coefficient mu", ylabel="largest tracking error [mm]",
                title="tracking error of the runs that carried the box")  # fmt: skip
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="upper right", ncol=2)
    return fig


def certificate_figure(design, config) -> Figure:
    """A design's certificate: the sampled loop's largest eigenvalue modulus against ``k`` with
    the edge and the choice marked, and each robot's predicted effort along the path.

    Args:
        design: a :class:`~coopctrl.design.Design`; config: the scenario settings it gives.
    """
    cert = design.certificate
    k_axis, radius = design.radius_curve
    times, ratios = design.effort_path
    fig, axes = plt.subplots(1, 1 + len(ratios), figsize=(5.2 * (1 + len(ratios)), 3.8),
                             constrained_layout=True)  # fmt: skip
    fig.suptitle(f"Design certificate: dt = {cert['spec']['dt']:g} s, readings "
                 f"{cert['filter']['delay']} sample(s) old, filter alpha = "
                 f"{cert['filter']['alpha']:.3g}")  # fmt: skip
    ax = axes[0]
    ax.plot(k_axis, radius, "-", color="tab:blue", label="sampled loop (as run)")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.axvline(cert["edge"]["k"][0], color="tab:red", ls="--",
               label=f"edge k = {cert['edge']['k'][0]:.3g}")  # fmt: skip
    ax.axvline(
        cert["edge"]["k_instantaneous_readings"][0],
        color="0.5",
        ls=":",
        label=f"instantaneous readings: {cert['edge']['k_instantaneous_readings'][0]:.3g}",
    )
    ax.axvline(cert["margin"] * cert["edge"]["k"][0], color="tab:orange", ls="-.",
               label=f"largest accepted ({cert['margin']:g} of the edge)")  # fmt: skip
    ax.plot([cert["estimator"]["k"][0]], [cert["edge"]["radius_at_k"]], "o", color="tab:green",
            label=f"chosen k = {cert['estimator']['k'][0]:.3g}")  # fmt: skip
    ax.set(
        xlabel="estimator gain k (position axes) [m/s]",
        ylabel="largest |eigenvalue|",
        title="stability of the sampled loop",
        ylim=(min(0.99, radius.min()), 1.003),
    )
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    bounds = design.effort_bound_path[1] if design.effort_bound_path else [None] * len(ratios)
    for i, (ax, r, b) in enumerate(zip(axes[1:], ratios, bounds)):
        for j in range(r.shape[1]):
            ax.plot(times, r[:, j], lw=1.0, label=f"joint {j}")
        top = 1.1 * max(1.0, cert["predicted"]["peak_effort_ratio"])
        if b is not None:  # far above the prediction while rho(t) is wide: clipped to the axes
            ax.plot(
                times,
                b.max(axis=1),
                color="k",
                ls=":",
                lw=1.2,
                label=f"bound at the certified errors (largest joint; peak {b.max():.3g})",
            )
        ax.axhline(1.0, color="k", lw=0.8, label="limit")
        ax.axhline(cert["predicted"]["peak_effort_ratio"], color="tab:red", ls="--",
                   label="predicted peak (with allowance)")  # fmt: skip
        ax.set(
            xlabel="time [s]",
            ylabel="|tau| / effort limit",
            title=f"robot {i} ({'leader' if i == 0 else 'follower'}): effort along the path",
            ylim=(0.0, top),
        )
        ax.legend(fontsize=6, ncol=3, loc="lower right")
        ax.grid(True, alpha=0.3)
    return fig
