"""The engines a plant runs on, by name: the one place that knows both (:func:`make_plant`); the
plant protocol (:mod:`coopctrl.sim.plant`) knows neither, and each engine only the protocol."""

from __future__ import annotations

from ..errors import ConfigurationError
from ..object import RigidObject

__all__ = ["ENGINES", "make_plant"]

#: The engines a scenario can run on (``--plant``).
ENGINES = ("pinocchio", "mujoco")


def make_plant(engine: str, robots, object: RigidObject, grasps, dt: float = 1e-3, **options):
    """A plant of the named engine (:data:`ENGINES`) for these robots, object and grasps.

    Args:
        engine: ``"pinocchio"`` (:class:`~coopctrl.sim.closed_chain.ClosedChainPlant`) or
            ``"mujoco"`` (:class:`~coopctrl.sim.mujoco_plant.MujocoPlant`).
        options: the engine's own options (``baumgarte``; ``compliance``), checked by it.

    Raises:
        ConfigurationError: an unknown engine (naming the allowed ones), or mujoco missing.
    """
    if engine == "pinocchio":
        from .closed_chain import ClosedChainPlant

        return ClosedChainPlant(robots, object, grasps, dt=dt, **options)
    if engine == "mujoco":
        from .mujoco_plant import MujocoPlant

        return MujocoPlant(robots, object, grasps, dt=dt, **options)
    raise ConfigurationError(f"plant must be one of {', '.join(ENGINES)}, got {engine!r}")
