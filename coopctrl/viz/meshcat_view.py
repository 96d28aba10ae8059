"""Meshcat views of a closed-chain run: a standalone HTML animation, or a live replay.

``meshcat.Visualizer()`` starts a local server (127.0.0.1) in a subprocess; it works offline and
is stopped when the view is closed. :func:`write_animation_html` records the motion as a meshcat
animation and writes the page meshcat returns (three.js inlined), which opens offline.
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from .. import _io

__all__ = ["write_animation_html", "replay_live"]


def _viewer(model: pin.Model, visual_model: pin.GeometryModel):
    import contextlib
    import io

    import meshcat
    from pinocchio.visualize import MeshcatVisualizer

    with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL
        vis = meshcat.Visualizer()
    viz = MeshcatVisualizer(model, visual_model, visual_model)
    viz.initViewer(viewer=vis, open=False, loadModel=False)
    viz.loadViewerModel(rootNodeName="coopctrl")
    vis["/Grid"].set_property("visible", True)
    return vis, viz


def _frames(t: np.ndarray, fps: float) -> np.ndarray:
    """Sample indices of ``t`` at ``fps`` frames per second."""
    times = np.arange(t[0], t[-1] + 1e-9, 1.0 / fps)
    return np.minimum(np.searchsorted(t, times), t.size - 1)


def write_animation_html(
    path: str | Path,
    model: pin.Model,
    visual_model: pin.GeometryModel,
    t: np.ndarray,
    q: np.ndarray,
    fps: float = 25.0,
) -> Path:
    """Write a standalone meshcat page animating the configurations ``q`` (K, nq) at times
    ``t`` (K,), sampled at ``fps``.

    Returns:
        The path written (atomically).
    """
    from meshcat.animation import Animation

    vis, viz = _viewer(model, visual_model)
    try:
        anim = Animation(default_framerate=fps)
        live = viz.viewer
        for frame_index, k in enumerate(_frames(t, fps)):
            with anim.at_frame(vis, frame_index) as frame:
                viz.viewer = frame  # pinocchio's visualizer writes transforms to its viewer
                viz.display(q[k])
        viz.viewer = live
        vis.set_animation(anim, play=True, repetitions=1)
        html = vis.static_html()
    finally:
        vis.window.server_proc.terminate()
    return _io.write_text(Path(path), html)


def replay_live(
    model: pin.Model,
    visual_model: pin.GeometryModel,
    t: np.ndarray,
    q: np.ndarray,
    fps: float = 25.0,
    speed: float = 1.0,
) -> None:
    """Replay the motion in the meshcat browser viewer (prints its URL), in real time."""
    vis, viz = _viewer(model, visual_model)
    print(f"meshcat viewer: {vis.url()}")
    with contextlib.suppress(EOFError):
        input("open the URL, then press Enter to play ")
    try:
        for k in _frames(t, fps):
            viz.display(q[k])
            time.sleep(1.0 / (fps * speed))
    finally:
        vis.window.server_proc.terminate()
