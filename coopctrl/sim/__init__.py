"""Plants and scenarios: the 1-D line of Fig. 5 and the paper's 1-D study."""

from __future__ import annotations

from .line import LineController, LineFollower, LineLeader, LinePlant, LineResult
from .paper1d import Paper1DConfig, Paper1DRun, Paper1DStudy, run_paper_1d

__all__ = [
    "LineController",
    "LineLeader",
    "LineFollower",
    "LinePlant",
    "LineResult",
    "Paper1DConfig",
    "Paper1DRun",
    "Paper1DStudy",
    "run_paper_1d",
]
