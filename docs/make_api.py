"""Write docs/api.md from the docstrings of coopctrl's public names (``make docs``).

Every name in ``coopctrl.__all__`` and in the ``__all__`` of ``coopctrl.sim`` and of the modules
below gets its signature and the first paragraph of its docstring; a test checks the page is up to
date and that every public name has a docstring.
"""

from __future__ import annotations

import importlib
import inspect
import sys
from pathlib import Path

MODULES = (
    "coopctrl.robot",
    "coopctrl.robots",
    "coopctrl.control",
    "coopctrl.team",
    "coopctrl.controllers",
    "coopctrl.null_space",
    "coopctrl.estimation",
    "coopctrl.object",
    "coopctrl.grasp",
    "coopctrl.friction",
    "coopctrl.design",
    "coopctrl.sharing",
    "coopctrl.trajectory",
    "coopctrl.sensing",
    "coopctrl.safety",
    "coopctrl.sim.recording",
    "coopctrl.errors",
    "coopctrl.config",
    "coopctrl.sim.line",
    "coopctrl.sim.ideal",
    "coopctrl.sim.plant",
    "coopctrl.sim.engines",
    "coopctrl.sim.closed_chain",
    "coopctrl.sim.mujoco_plant",
    "coopctrl.sim.runner",
    "coopctrl.sim.metrics",
    "coopctrl.sim.modes",
    "coopctrl.sim.oracle",
    "coopctrl.scenarios.paper1d",
    "coopctrl.scenarios.youbots3d",
    "coopctrl.scenarios.teams",
    "coopctrl.scenarios.team_file",
    "coopctrl.scenarios.sweep",
    "coopctrl.scenarios.crosscheck",
    "coopctrl.scenarios.compliance",
    "coopctrl.scenarios.grasp_friction",
    "coopctrl.scenarios.processes",
)


def _first_paragraph(doc: str | None) -> str:
    if not doc:
        return ""
    text = inspect.cleandoc(doc)
    return text.split("\n\n", 1)[0].replace("\n", " ")


def _signature(obj) -> str:
    try:
        return str(inspect.signature(obj))
    except (TypeError, ValueError):
        return ""


def public_names():
    """``(module, name, object)`` for every public name of :data:`MODULES`."""
    for module_name in MODULES:
        module = importlib.import_module(module_name)
        for name in getattr(module, "__all__", ()):
            yield module_name, name, getattr(module, name)


def render() -> str:
    lines = [
        "# coopctrl API",
        "",
        "Generated from the docstrings by `docs/make_api.py`; equation numbers are the paper's.",
        "Everything listed in `coopctrl.__all__` is also importable from `coopctrl` itself.",
        "",
    ]
    current = None
    for module_name, name, obj in public_names():
        if module_name != current:
            current = module_name
            mod_doc = _first_paragraph(importlib.import_module(module_name).__doc__)
            lines += [f"## `{module_name}`", "", mod_doc, ""]
        if inspect.isclass(obj) or inspect.isfunction(obj):
            sig = _signature(obj)
            kind = "class" if inspect.isclass(obj) else "def"
            lines.append(f"- **`{kind} {name}{sig}`**: {_first_paragraph(obj.__doc__)}")
        else:
            lines.append(f"- **`{name}`** = `{obj!r}`"[:200])
    return "\n".join(lines).rstrip() + "\n"


def main() -> int:
    path = Path(__file__).resolve().parent / "api.md"
    path.write_text(render())
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
