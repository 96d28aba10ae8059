"""The runnable examples are tests too (as Pinocchio registers its examples): they never rot."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).resolve().parent.parent / "examples").glob("*.py"))


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs(path):
    proc = subprocess.run(
        [sys.executable, str(path)], capture_output=True, text=True, timeout=600, check=False
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip(), "an example says what it did"


def test_readme_api_example_runs():
    """The README's dozen-line example builds a team whose controllers step."""
    import numpy as np

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    code = readme.split("## A team in a dozen lines", 1)[1].split("```python\n", 1)[1]
    code = code.split("```", 1)[0]
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    for ctrl in (namespace["leader"], namespace["follower"]):
        q, v = ctrl.robot.q_home.copy(), np.zeros(ctrl.robot.nv)
        tau = ctrl.step(0.0, q, v, np.array([0.0, 0.0, -3.9, 0.0, 0.0, 0.0]))
        assert tau.shape == (ctrl.robot.nv,) and np.all(np.isfinite(tau))


def test_readme_simulate_it_runs():
    """The README's "Simulate it" block, after the dozen lines: a 10 s run within its bounds."""
    import numpy as np

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    first = readme.split("## A team in a dozen lines", 1)[1].split("```python\n", 1)[1]
    second = readme.split("### Simulate it", 1)[1].split("```python\n", 1)[1]
    namespace: dict = {}
    for block in (first, second):
        exec(compile(block.split("```", 1)[0], "README.md", "exec"), namespace)
    log = namespace["log"]
    assert np.nanmax(np.abs(log.xi)) < 1.0 and np.nanmax(log.constraint_error) < 1e-4


def test_readme_recording_block_runs(tmp_path, monkeypatch):
    """The recordings page's block, after the README's dozen lines and "Simulate it": a run
    recorded, read back to the bit, and a loop of one's own recorded."""
    import numpy as np

    root = Path(__file__).resolve().parent.parent
    readme = (root / "README.md").read_text()
    blocks = [
        readme.split("## A team in a dozen lines", 1)[1],
        readme.split("### Simulate it", 1)[1],
        (root / "docs" / "recordings.md").read_text(),
    ]
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for block in blocks:
        code = block.split("```python\n", 1)[1].split("```", 1)[0]
        exec(compile(code, "README.md", "exec"), namespace)
    assert np.array_equal(namespace["run"].log.q, namespace["log"].q)
    assert namespace["rec"].log.t.size == 1000 and (tmp_path / "loop.mcap").is_file()


def test_readme_own_robots_block_runs():
    """The "Your own robots" page's block: two fixed xArm 7 holding the box at rest."""
    page = (Path(__file__).resolve().parent.parent / "docs" / "own-robots.md").read_text()
    code = page.split("```python\n", 1)[1].split("```", 1)[0]
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    plant = namespace["plant"]
    assert plant.grasp_error() < 1e-9
    assert not any(r.has_planar_base for r in plant.robots)
    plant.check_hold_efforts()


def test_every_python_block_of_the_readme_and_the_site_is_run_above():
    """The README's and the hand-written pages' ``python`` blocks are the four the tests above
    run (the generated pages repeat the README, the examples and the notebooks, run
    themselves)."""
    root = Path(__file__).resolve().parent.parent
    generated = {"index.md", "examples.md", "api.md"}
    counts = {}
    for path in [root / "README.md", *sorted((root / "docs").glob("*.md"))]:
        if path.name in generated:
            continue
        n = path.read_text().count("```python")
        if n:
            counts[path.name] = n
    assert counts == {"README.md": 2, "own-robots.md": 1, "recordings.md": 1}
