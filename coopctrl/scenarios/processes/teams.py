"""The teams that run as processes: the youbots-3d run and a team file's team, each as the
server builds its plant and a robot its controller (:func:`process_team`)."""

from __future__ import annotations

from ...errors import (
    ConfigurationError,
)


class _Youbots3DTeam:
    """The youbots-3d run ``exact`` as a process team: what the server and each robot's
    process build from a :class:`~coopctrl.scenarios.youbots3d.Youbots3DConfig`."""

    n_robots = 2

    def __init__(self, cfg) -> None:
        self.cfg = cfg
        self.dt, self.duration, self.log_every = cfg.dt, cfg.duration, cfg.log_every

    def setup(self):
        """The plant at the start and its wrist sensors."""
        from ..youbots3d import build

        setup = build(self.cfg, "exact")
        return setup.plant, setup.sensors

    def settings(self, index: int) -> dict:
        from ..youbots3d import controller_settings

        return controller_settings(self.cfg, index)

    def controller(self, index: int, delay: int):
        from ..youbots3d import build_controller

        return build_controller(self.cfg, "exact", index, delay=delay)

    def result(self, log, plant, sensing: dict, processes: dict, wall_time_s: float):
        """The study written as ``coopctrl youbots-3d`` writes one run."""
        from ..youbots3d import Youbots3DRun, Youbots3DStudy, _metrics, scenario_geometry

        trajectory = scenario_geometry(self.cfg)[3]  # the leader's path, as build() makes it
        run = Youbots3DRun("exact", log, plant, trajectory, {})
        run.metrics = _metrics(self.cfg, run, "sampled")
        run.metrics["sensing"].update(sensing)
        run.metrics["processes"] = processes
        return Youbots3DStudy(self.cfg, {"exact": run}, wall_time_s)


class _FileTeam:
    """A team file's team as a process team (:class:`~coopctrl.scenarios.team_file.TeamFile`;
    a follower's process reads the follower's file, its offline constants only)."""

    log_every = 1

    def __init__(self, team_file) -> None:
        if team_file.run["sensing"] != "sampled":
            raise ConfigurationError(
                f"{team_file.path.name}: run.sensing: a process team's readings are sampled"
                f" ('ideal' solves the loop in one process), got {team_file.run['sensing']!r}"
            )
        self.team_file = team_file
        self.n_robots = len(team_file.robots)
        self.dt, self.duration = team_file.run["dt"], team_file.run["duration"]

    def setup(self):
        plant, _, _ = self.team_file.setup()
        return plant, None

    def settings(self, index: int) -> dict:
        return self.team_file.settings(index)

    def controller(self, index: int, delay: int):
        believed, team, _ = self.team_file.offline_constants()
        return self.team_file.controller(index, believed[index], team, delay)

    def result(self, log, plant, sensing: dict, processes: dict, wall_time_s: float):
        """The run written as ``coopctrl simulate --team`` writes it."""
        from ..team_file import team_run

        run = team_run(self.team_file, plant, log, self.duration, wall_time_s)
        run.metrics["sensing"] = sensing
        run.metrics["processes"] = processes
        return run


def process_team(cfg):
    """The process team of the youbots-3d settings, or of a team file: what the server and each
    robot's process build from it.

    Raises:
        ConfigurationError: a team file that cannot run as processes (instantaneous sensing).
    """
    from ..team_file import TeamFile

    return _FileTeam(cfg) if isinstance(cfg, TeamFile) else _Youbots3DTeam(cfg)
