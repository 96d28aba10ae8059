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

__all__ = ["PALETTE", "color_robots", "write_animation_html", "replay_live", "LiveView"]

#: Colours (RGBA) that tell the robots of a team apart in a view, robot i in ``PALETTE[i]``.
PALETTE = (
    (0.90, 0.30, 0.20, 1.0),  # red
    (0.20, 0.70, 0.30, 1.0),  # green
    (0.85, 0.25, 0.80, 1.0),  # magenta
    (0.95, 0.80, 0.10, 1.0),  # yellow
    (0.15, 0.75, 0.85, 1.0),  # cyan
    (0.55, 0.35, 0.85, 1.0),  # violet
)


def color_robots(visual_model: pin.GeometryModel, prefixes, colors=PALETTE):
    """A copy of ``visual_model`` with every object of robot i (its name starts with
    ``prefixes[i]``) drawn in ``colors[i]``."""
    out = pin.GeometryModel(visual_model)
    for obj in out.geometryObjects:
        for prefix, color in zip(prefixes, colors):
            if obj.name.startswith(prefix):
                obj.meshColor = np.array(color)
                obj.overrideMaterial = True
    return out


def _camera(model: pin.Model, visual_model: pin.GeometryModel, q: np.ndarray) -> float:
    """The radius [m] around the object that holds every drawn part at the start and the end."""
    data, gdata = model.createData(), visual_model.createData()
    radius = 0.5
    for row in (q[0], q[-1]):
        pin.forwardKinematics(model, data, row)
        pin.updateGeometryPlacements(model, data, visual_model, gdata)
        points = np.array([g.translation for g in gdata.oMg]) - row[-7:-4]
        radius = max(radius, float(np.max(np.linalg.norm(points, axis=1))))
    return radius


def _frame_camera(vis, radius: float) -> None:
    """A view from above the team, (0.9, -1.3, 1.7) radii off the target, high enough that no
    robot's base in the foreground hides the others (meshcat's camera frame is y-up)."""
    vis["/Cameras/default/rotated/<object>"].set_property(
        "position", [0.9 * radius, 1.7 * radius, 1.3 * radius]
    )


#: The half-width [m] of the floor drawn under the team.
GROUND_HALF_WIDTH = 8.0


def _ground(vis) -> None:
    """A floor at z = 0 under the robots, part of the scene so that it moves with it
    (:func:`_target`); meshcat's own grid is hidden (it showed only far behind the robots,
    which seemed to float)."""
    import meshcat.geometry as g

    w = GROUND_HALF_WIDTH
    vis["/meshcat/ground"].set_object(g.Box([2 * w, 2 * w, 0.002]),
                                      g.MeshLambertMaterial(color=0xffffff))  # fmt: skip
    vis["/meshcat/ground"].set_transform(
        np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -0.0015], [0, 0, 0, 1.0]])
    )
    vis["/Grid"].set_property("visible", False)


def _target(vis, q_row: np.ndarray) -> None:
    """Keep the object (the last seven entries of a scene configuration) in the middle of the
    view. meshcat's orbit camera always looks at the world origin, so the scene and its grid are
    shifted under it instead: a camera that follows the object."""
    T = np.eye(4)
    T[:2, 3] = -q_row[-7:-5]
    vis["/meshcat"].set_transform(T)


def _viewer(model: pin.Model, visual_model: pin.GeometryModel):
    import contextlib
    import io

    import meshcat
    from pinocchio.visualize import MeshcatVisualizer

    with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL
        vis = meshcat.Visualizer()
    viz = MeshcatVisualizer(model, pin.GeometryModel(), visual_model)  # no collision copy
    viz.initViewer(viewer=vis, open=False, loadModel=False)
    viz.loadViewerModel(rootNodeName="coopctrl")
    _ground(vis)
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
    """Write a standalone meshcat page animating the configurations ``q`` (K, nq) of a scene
    (:func:`~coopctrl.sim.plant.scene_model`: the object last) at times ``t`` (K,), sampled at
    ``fps``; the camera frames the team and follows the object.

    Returns:
        The path written (atomically).
    """
    from meshcat.animation import Animation

    vis, viz = _viewer(model, visual_model)
    try:
        _frame_camera(vis, _camera(model, visual_model, q))
        _target(vis, q[0])
        anim = Animation(default_framerate=fps)
        live = viz.viewer
        for frame_index, k in enumerate(_frames(t, fps)):
            with anim.at_frame(vis, frame_index) as frame:
                viz.viewer = frame  # pinocchio's visualizer writes transforms to its viewer
                viz.display(q[k])
                _target(frame, q[k])  # the view follows the object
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


class LiveView:
    """A meshcat viewer that a run draws into while it is computed (``coopctrl youbots-3d
    --viz``), at most ``fps`` frames per second of *wall* time so that drawing costs the loop a
    bounded fraction: a frame of the two youBots costs about 15-25 ms, so at the default 10
    frames per second the exact 10 s run took 1.61 s instead of 1.22 s (measured; the viewer's
    start included).

    Use it as a run's observer, ``observer(plant, t, q_row)``; :meth:`replay` plays a log
    afterwards; :meth:`close` stops the viewer's server. ``on_start(url)`` is called when the
    viewer starts (at the first frame).
    """

    def __init__(self, fps: float = 10.0, on_start=None) -> None:
        self.fps = float(fps)
        self._on_start = on_start  # called with the URL when the viewer starts
        self.frames = 0
        self._vis = self._viz = self._scene = None
        self._last = -np.inf

    @property
    def url(self) -> str | None:
        """The viewer's address (once it has started)."""
        return None if self._vis is None else self._vis.url()

    def start(self, plant) -> str:
        """Start the viewer on ``plant``'s scene (a new scene is loaded in place); its URL."""
        model, visual_model = plant.scene()
        if self._vis is None:
            self._vis, self._viz = _viewer(model, visual_model)
            self._scene = (model, visual_model)
            if self._on_start is not None:
                self._on_start(self._vis.url())
        elif self._scene[0] is not model:
            from pinocchio.visualize import MeshcatVisualizer

            self._viz = MeshcatVisualizer(model, pin.GeometryModel(), visual_model)
            self._viz.initViewer(viewer=self._vis, open=False, loadModel=False)
            self._viz.loadViewerModel(rootNodeName="coopctrl")
            self._scene = (model, visual_model)
        return self._vis.url()

    def __call__(self, plant, t: float, q_row: np.ndarray) -> None:
        """Draw the scene at ``q_row`` unless the last frame was less than ``1/fps`` ago."""
        now = time.perf_counter()
        if self._vis is None or self._scene[0] is not plant.scene()[0]:
            self.start(plant)
            _frame_camera(self._vis, _camera(*self._scene, q_row[None, :]))
        elif now - self._last < 1.0 / self.fps:
            return
        self._viz.display(q_row)
        _target(self._vis, q_row)
        self._last = now
        self.frames += 1

    def replay(self, t: np.ndarray, q: np.ndarray, speed: float = 1.0) -> None:
        """Play a log (times ``t``, scene configurations ``q``) in real time."""
        for k in _frames(t, self.fps):
            self._viz.display(q[k])
            _target(self._vis, q[k])
            time.sleep(1.0 / (self.fps * speed))

    def close(self) -> None:
        """Stop the viewer's server."""
        if self._vis is not None:
            self._vis.window.server_proc.terminate()
            self._vis = None
