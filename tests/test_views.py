"""What a user sees: every robot of every scenario's animation is on the page (its scene tree
holds each link; a headless Chromium draws each robot's colour), the camera frames the team."""

from __future__ import annotations

import base64
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import screenshot

from coopctrl.cli import main
from coopctrl.viz.meshcat_view import PALETTE


def _commands(page: Path) -> list[dict]:
    """The meshcat commands a standalone page replays (msgpack, base64 in the page)."""
    import umsgpack  # meshcat's own dependency

    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([^"]+)"\)', page.read_text())
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def _near(img: np.ndarray, rgb, tol: float = 0.2) -> int:
    """Pixels within ``tol`` of the colour's hue direction (shading scales the colour)."""
    rgb = np.asarray(rgb[:3])
    norm = np.linalg.norm(img, axis=2, keepdims=True) + 1e-9
    cos = (img / norm) @ (rgb / np.linalg.norm(rgb))
    return int(np.count_nonzero((cos > 1.0 - 0.01 * tol) & (norm[..., 0] > 0.3)))


@pytest.mark.parametrize(
    ("command", "prefixes"),
    [
        (["heterogeneous"], ["r0_panda/", "r1_youbot/"]),
        (["team", "--robots", "3"], ["r0_panda/", "r1_ur5/", "r2_kinova/"]),
    ],
)
def test_every_robot_of_a_team_is_drawn(tmp_path, command, prefixes):
    out = tmp_path / "run"
    assert main([*command, "--out", str(out), "--duration", "0.3", "--quiet"]) == 0
    page = out / "animation.html"
    assert page.stat().st_size < 20e6
    objects = [c["path"] for c in _commands(page) if c.get("type") == "set_object"]
    from coopctrl.robots import load_robot

    for prefix in prefixes:
        robot = load_robot(prefix.split("_", 1)[1].rstrip("/"), prefix)
        drawn = [p for p in objects if f"/{prefix}" in p]
        # every link of the robot's model is in the scene (arm meshes or capsules, the base)
        assert len(drawn) == robot.visual_model.ngeoms >= 5, (prefix, len(drawn))
    # the screenshot catches the looping animation at a frame of its own choosing, and some
    # frames hide most of a robot (102-850 pixels of the UR5 in 5 of 9 shots of one page on
    # this machine, 5000-26000 in the others): each robot must show in one of three shots
    shown = np.zeros(len(prefixes), dtype=int)
    for shot in range(3):
        img = screenshot(page, tmp_path / f"shot{shot}.png")
        shown = np.maximum(shown, [_near(img, PALETTE[i]) for i in range(len(prefixes))])
        if np.all(shown > 300):
            break
    for i in range(len(prefixes)):
        assert shown[i] > 300, f"robot {i} ({prefixes[i]}) is not on the screen"


def test_the_camera_frames_the_team_and_follows_the_box(tmp_path):
    """The camera looks at the box and moves with it, from far enough to hold every robot."""
    out = tmp_path / "y"
    assert main(["youbots-3d", "--out", str(out), "--duration", "10.0", "--quiet"]) == 0
    commands = _commands(out / "animation.html")
    camera = "/Cameras/default/rotated/<object>"
    position = next(
        c["value"] for c in commands
        if c.get("type") == "set_property" and c["path"].endswith(camera)
    )  # fmt: skip
    assert np.linalg.norm(position) > 1.0  # both youBots (1.2 m apart) in view
    animation = next(c for c in commands if c.get("type") == "set_animation")
    tracks = [clip for clip in animation["animations"] if clip["path"] == "/meshcat"]
    assert tracks, "the view does not follow the box"
    img = screenshot(out / "animation.html", tmp_path / "shot.png")
    orange = (img[..., 0] > 0.8) & (img[..., 1] > 0.4) & (img[..., 1] < 0.7) & (img[..., 2] < 0.3)
    rows, cols = np.nonzero(orange)
    assert rows.size > 50
    # the robots are inside the picture, not cropped at its edges
    assert rows.min() > 5 and rows.max() < img.shape[0] - 5
    assert cols.min() > 5 and cols.max() < img.shape[1] - 5
    # they stand on a floor: below them the picture is the floor's grey, not the sky's blue
    # (meshcat's own grid showed only far behind them); the default grid is hidden
    h, w = img.shape[:2]
    below = img[int(0.85 * h) :, w // 4 : 3 * w // 4, :3]
    grey = (np.abs(below[..., 0] - below[..., 2]) < 0.08) & (below[..., 0] > 0.35)
    assert grey.mean() > 0.95, grey.mean()
    assert any(c.get("type") == "set_object" and c["path"] == "/meshcat/ground" for c in commands)
    assert any(
        c.get("type") == "set_property"
        and c["path"] == "/Grid"
        and c.get("property") == "visible"
        and c["value"] is False
        for c in commands
    )
