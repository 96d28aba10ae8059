"""Plants and scenarios: the 1-D line of Fig. 5, an ideal 6-D plant, the Pinocchio closed chain,
and the scenarios built on them."""

from __future__ import annotations

from .closed_chain import ClosedChainPlant, WristSensor, perturbed, perturbed_object
from .ideal import IdealPlant, IdealResult
from .line import LineController, LineFollower, LineLeader, LinePlant, LineResult
from .metrics import run_metrics
from .paper1d import Paper1DConfig, Paper1DRun, Paper1DStudy, run_paper_1d
from .plant import Plant, scene_configuration, scene_model, solve_grasp_ik
from .runner import ClosedChainLog, DivergenceLimits, run_closed_chain

__all__ = [
    "LineController",
    "LineLeader",
    "LineFollower",
    "LinePlant",
    "LineResult",
    "IdealPlant",
    "IdealResult",
    "Plant",
    "scene_model",
    "scene_configuration",
    "ClosedChainPlant",
    "WristSensor",
    "perturbed",
    "perturbed_object",
    "solve_grasp_ik",
    "ClosedChainLog",
    "run_closed_chain",
    "DivergenceLimits",
    "run_metrics",
    "Paper1DConfig",
    "Paper1DRun",
    "Paper1DStudy",
    "run_paper_1d",
]
