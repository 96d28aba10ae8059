"""The scenarios: applications of the library that configure, build, run and report a study
(each is a ``coopctrl`` command and a function that writes its results to a folder).

* :mod:`~coopctrl.scenarios.paper1d`: the paper's 1-D comparison (Sec. V, Figs. 5-9);
* :mod:`~coopctrl.scenarios.youbots3d`: two youBots carry a box in 3-D (Fig. 10);
* :mod:`~coopctrl.scenarios.teams`: heterogeneous robots and teams of N;
* :mod:`~coopctrl.scenarios.sweep`: seeded Monte-Carlo sweeps on Dask;
* :mod:`~coopctrl.scenarios.crosscheck`: one scenario on both engines, side by side;
* :mod:`~coopctrl.scenarios.compliance`: MuJoCo's welds from soft to rigid;
* :mod:`~coopctrl.scenarios.grasp_friction`: grippers that hold by friction, and the internal
  force that keeps them from slipping;
* :mod:`~coopctrl.scenarios.design`: a team designed from a specification, with a certificate;
* :mod:`~coopctrl.scenarios.processes`: one process per robot over Zenoh.
"""

from __future__ import annotations

from .paper1d import Paper1DConfig, Paper1DRun, Paper1DStudy, run_paper_1d

__all__ = ["Paper1DConfig", "Paper1DRun", "Paper1DStudy", "run_paper_1d"]
