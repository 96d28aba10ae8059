"""The package's layering: plants and viewers never reach into the applications built on them."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "coopctrl"


def _imports(path: Path) -> set[str]:
    """Every module a file imports (relative imports resolved against coopctrl)."""
    tree = ast.parse(path.read_text())
    here = path.relative_to(PACKAGE.parent).with_suffix("").parts
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(here[: len(here) - node.level])
                out.add(".".join(base + ([node.module] if node.module else [])))
            else:
                out.add(node.module or "")
    return out


@pytest.mark.parametrize("layer", ["sim", "viz"])
def test_plants_and_viewers_import_no_scenario(layer):
    for path in (PACKAGE / layer).glob("*.py"):
        bad = {m for m in _imports(path) if m.startswith("coopctrl.scenarios")}
        assert not bad, f"{path.name} imports {bad}"


def test_the_library_core_imports_no_simulator():
    """The core (controllers, models, estimation...) imports no plant and no scenario; the
    package's face (``__init__``) re-exports the recordings' API from ``coopctrl.sim`` only."""
    facade = ("cli.py", "__main__.py", "__init__.py")
    core = [p for p in PACKAGE.glob("*.py") if p.name not in facade]
    for path in core:
        bad = {m for m in _imports(path) if m.startswith(("coopctrl.sim", "coopctrl.scenarios"))}
        assert not bad, f"{path.name} imports {bad}"
    top = {m for m in _imports(PACKAGE / "__init__.py") if m.startswith("coopctrl.")}
    assert {m for m in top if m.startswith(("coopctrl.sim", "coopctrl.scenarios"))} == {
        "coopctrl.sim.recording"
    }


def test_the_plant_protocol_knows_no_engine_and_an_engine_only_the_protocol():
    """``sim/plant.py`` imports neither engine; each engine imports the protocol, not the other
    one; only ``sim/engines.py`` names both (``make_plant``)."""
    engines = {"coopctrl.sim.closed_chain", "coopctrl.sim.mujoco_plant"}
    assert not _imports(PACKAGE / "sim" / "plant.py") & engines
    for name, other in (("closed_chain", "mujoco_plant"), ("mujoco_plant", "closed_chain")):
        imported = _imports(PACKAGE / "sim" / f"{name}.py")
        assert "coopctrl.sim.plant" in imported and f"coopctrl.sim.{other}" not in imported
    assert engines <= _imports(PACKAGE / "sim" / "engines.py")
