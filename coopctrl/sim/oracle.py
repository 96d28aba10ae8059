"""The design's oracle: the team's loop as the code runs it, identified at a still hold.

:func:`closed_chain_modes` runs the Pinocchio closed chain with a designed team's controllers
(the wrist readings ``delay`` samples old, the designed filters and estimators, both
controllers' compiled steps) at a still hold, excites it and fits the modes of the object's
motion (:mod:`coopctrl.sim.modes`). :func:`closed_chain_oracle` is the form
:func:`~coopctrl.design.design_team` takes (``oracle=``), which compares the slowest with the
linearised loop's (:class:`~coopctrl.loop.SampledLoop`) and refuses the design when they
disagree. It identifies the closed-loop step's modes from its free response, not by finite
differences of the step (tried: perturbations off the grasp constraints meet the stiff
Baumgarte correction and the sensor checks, docs/design.md).
"""

from __future__ import annotations

import copy

import numpy as np
import pinocchio as pin

from ..design import Design, DesignSpec, HoldPoint, designed_controllers
from ..loop import Mode
from ..trajectory import MinimumJerkSE3
from .closed_chain import ClosedChainPlant
from .modes import dominant_modes, fit_modes, object_motion
from .runner import run_closed_chain

__all__ = ["ORACLE_DURATION", "closed_chain_modes", "closed_chain_oracle"]

#: The closed chain's still hold [s].
ORACLE_DURATION = 25.0


def closed_chain_modes(robots, team, q, pose: pin.SE3, design: Design, spec: DesignSpec,
                       delay: int, alphas=None,
                       duration: float = ORACLE_DURATION) -> list[Mode]:  # fmt: skip
    """The modes of the designed team's closed loop at a still hold at ``pose``, the largest
    first (:func:`~coopctrl.sim.modes.fit_modes` of the object's motion).

    The followers start at ``rho = 1.1 rho_inf`` (the loop is linearised at ``rho_inf``), the
    leader's reference makes a small excursion (``0.3 rho_inf`` on every axis, world axes, in
    0.5 s) and holds; the motion from a second after it is fitted.

    Args:
        robots: the models (copied for the plant, the exact model, and for each controller).
        team: the offline constants.
        q: each robot's configuration at the hold (its grasp at ``pose``).
        pose: the object's pose at the hold.
        design: the designed estimator. spec: its specification (period, filter margin, the
            controllers' delay).
        delay: the readings' age in samples.
        alphas: each robot's wrench filter (N,), as designed at the start; default each
            designs its own at its first step, at this hold.
        duration: the simulated hold [s].
    """
    n = len(robots)
    plant = ClosedChainPlant([copy.deepcopy(r) for r in robots], team.object, team.grasps,
                             dt=spec.dt)  # fmt: skip
    plant.initial_state(pose, q, team.c, team.internal_wrench_object_frame().reshape(n, 6))
    rho_inf = np.broadcast_to(np.asarray(design.rho_inf, dtype=float), (6,))
    step = 0.3 * rho_inf * np.array([1.0, -1.0, 1.0, 1.0, -1.0, 1.0])
    excursion = pin.SE3(pin.exp3(step[3:]), step[:3]) * pose
    path = MinimumJerkSE3([pose, excursion, pose], [0.25, 0.25], start_time=0.1)
    believed = [copy.deepcopy(r) for r in robots]
    controllers = designed_controllers(believed, team, path, design, spec, alphas, 1.1 * rho_inf)
    log = run_closed_chain(plant, controllers, duration, delays=[delay] * n,
                           record_every=max(1, round(0.005 / spec.dt)))  # fmt: skip
    t, y = object_motion(log, path.end_time + 1.0)
    return fit_modes(t, y)


def closed_chain_oracle(robots, team, hold: HoldPoint, design: Design,
                        spec: DesignSpec) -> list[Mode]:  # fmt: skip
    """:func:`~coopctrl.design.design_team`'s ``oracle``: the dominant modes of the closed chain
    at ``hold`` (:func:`closed_chain_modes`, :func:`~coopctrl.sim.modes.dominant_modes`),
    slowest first."""
    modes = closed_chain_modes(robots, team, hold.q, hold.pose, design, spec, hold.delay,
                               hold.alphas)  # fmt: skip
    return dominant_modes(modes)
