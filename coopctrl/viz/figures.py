"""Matplotlib figures of the scenarios (PNG-ready, with units and legends)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.figure import Figure

if TYPE_CHECKING:
    from ..sim.paper1d import Paper1DStudy

__all__ = ["paper_1d_figures", "close_figure"]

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


def _zoom_window(study: Paper1DStudy) -> tuple[float, float]:
    t_end = study.config.duration
    return 0.75 * t_end, t_end


def paper_1d_figures(study: Paper1DStudy) -> dict[str, Figure]:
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
                ax.plot(run.result.t, run.e, **_STYLE[est])
            ax.plot(ref.result.t, ref.rho, "k--", lw=1.0, label="+-rho(t)")
            ax.plot(ref.result.t, -ref.rho, "k--", lw=1.0)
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
                ax.plot(r.t, r.x_o - r.x_ref[:, 0], **_STYLE[est])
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
                    ax.plot(r.t, getattr(r, column)[:, col], **_STYLE[est])
                sub = "l" if who == "leader" else "f"
                ax.set_ylabel(f"{symbol}_{sub} [N]")
                ax.set_title(f"{who}, {_MODEL_TITLE[model]}")
                ax.grid(alpha=0.3)
        axes[0][0].legend(loc="upper right", fontsize=8)
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
        figs[filename] = fig
    return figs
