"""Compile coopctrl's kernels once per machine, with progress, before the first real run.

The small dense algebra of a control step is compiled by numba (:mod:`coopctrl._kernels`) the
first time it is called on a machine, then loaded from numba's on-disk cache (about 0.3 s in a
new process). The first compile takes 10-35 s depending on the machine; :func:`compile_kernels`
does it up front, one short run of each kind of work, and says so. ``make`` runs it at
installation (``coopctrl warmup``); a 3-D command run on a terminal before it says, in one line,
that it compiles first.
"""

from __future__ import annotations

import sys
import time
import warnings
from collections.abc import Callable

__all__ = ["kernels_cached", "compile_kernels"]


def kernels_cached() -> bool:
    """Whether numba's cache holds compiled code for the current source of the kernels (the
    control step's law and terms; a new or edited ``_kernels.py`` has none)."""
    from .. import _kernels as kern

    try:
        for dispatcher in (kern.cooperative_wrench, kern.task_space_terms):
            if not dispatcher._cache._cache_file._load_index():  # empty when absent or stale
                return False
    except Exception:  # numba's cache internals moved: do not claim anything
        return True
    return True


#: a few tens of milliseconds of the two-youBot scenario: every kernel a 3-D step calls
_SHORT = {"hold": 0.02, "segment": 1.5, "travel_x": 0.3, "travel_y": 0.1}


def _controllers_and_plant() -> None:
    from .youbots3d import RUN_GRID, Youbots3DConfig, run_one

    for name in RUN_GRID:
        run_one(Youbots3DConfig(duration=0.06, **_SHORT), name)


def _paper_1d() -> None:
    from .paper1d import Paper1DConfig, run_paper_1d

    run_paper_1d(Paper1DConfig(duration=0.05), workers=1)


def _mujoco() -> None:
    from .youbots3d import Youbots3DConfig, run_one

    run_one(Youbots3DConfig(duration=0.03, **_SHORT), "exact", plant="mujoco")


def _stages() -> list[tuple[str, Callable[[], None]]]:
    stages = [
        ("6-D controllers, estimators and the closed-chain plant (two youBots)",
         _controllers_and_plant),
        ("the 1-D study's laws", _paper_1d),
    ]  # fmt: skip
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return stages
    return [*stages, ("the MuJoCo plant", _mujoco)]


def compile_kernels(progress: bool = True) -> float:
    """Run one short simulation of each kind (which compiles what it calls and caches it).

    Args:
        progress: print a line per stage on stderr.

    Returns:
        The wall time [s].
    """
    stages = _stages()
    start = time.perf_counter()
    if progress:
        print("coopctrl: compiling the control kernels (numba; once per machine, cached on"
              " disk)", file=sys.stderr)  # fmt: skip
    for k, (what, run) in enumerate(stages, 1):
        t0 = time.perf_counter()
        if progress:
            print(f"  [{k}/{len(stages)}] {what} ...", end="", file=sys.stderr, flush=True)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a 60 ms run is not a study
            run()
        if progress:
            print(f" {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return time.perf_counter() - start
