"""Plants, sensors and the runner: the 1-D line of Fig. 5, an ideal 6-D plant, the plant protocol
and its engines (Pinocchio's closed chain, MuJoCo), wrist sensors, and the run loop. The
scenarios built on them are in :mod:`coopctrl.scenarios`."""

from __future__ import annotations

from .closed_chain import ClosedChainPlant, WristSensor, perturbed, perturbed_object
from .ideal import IdealPlant, IdealResult
from .line import LineController, LineFollower, LineLeader, LinePlant, LineResult
from .metrics import run_metrics
from .mujoco_plant import GraspCompliance, MujocoPlant  # mujoco itself is imported on use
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
    "MujocoPlant",
    "GraspCompliance",
    "WristSensor",
    "perturbed",
    "perturbed_object",
    "solve_grasp_ik",
    "ClosedChainLog",
    "run_closed_chain",
    "DivergenceLimits",
    "run_metrics",
]
