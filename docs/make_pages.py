"""Generate the documentation site's pages made from other files of the repository.

    .venv/bin/python docs/make_pages.py

* ``docs/index.md``: the README, its links made relative to ``docs/``;
* ``docs/examples.md``: every script of ``examples/``, its docstring then its source;
* ``docs/notebooks/<name>.md``: every notebook of ``notebooks/``, its markdown and its code
  cells in order (the test suite executes the notebooks themselves).

``make docs`` runs it before building the site; a test checks that the committed pages are what
it writes.
"""

from __future__ import annotations

import ast
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"


def index_page() -> str:
    """The README as the site's home page."""
    text = (ROOT / "README.md").read_text()
    return text.replace("](docs/", "](")


def examples_page() -> str:
    """Every example script: its docstring, then its code."""
    out = [
        "# Examples",
        "",
        "The scripts of `examples/`, each run by the test suite (as Pinocchio registers its",
        "examples). Run one with `.venv/bin/python examples/<name>.py`.",
        "",
    ]
    for path in sorted((ROOT / "examples").glob("*.py")):
        source = path.read_text()
        doc = ast.get_docstring(ast.parse(source)) or ""
        out += [f"## `{path.name}`", "", doc.strip(), "", "```python", source.rstrip(), "```", ""]
    teams = sorted((ROOT / "examples").glob("*.toml"))
    out += [
        "## Team files",
        "",
        "Read by `coopctrl simulate --team FILE` ([your own robots](own-robots.md)).",
        "",
    ]
    for path in teams:
        out += [f"### `{path.name}`", "", "```toml", path.read_text().rstrip(), "```", ""]
    return "\n".join(out)


def notebook_page(path: Path) -> str:
    """A notebook's cells as markdown: its text, its code in blocks."""
    cells = json.loads(path.read_text())["cells"]
    out = [f"*`notebooks/{path.name}`, as its cells read (the test suite executes it; "
           "`make notebooks` opens it in JupyterLab).*", ""]  # fmt: skip
    for cell in cells:
        text = "".join(cell["source"]).rstrip()
        if not text:
            continue
        if cell["cell_type"] == "markdown":
            out += [text, ""]
        elif cell["cell_type"] == "code":
            out += ["```python", text, "```", ""]
    return "\n".join(out)


def pages() -> dict[Path, str]:
    """Every generated page: path -> text."""
    out = {DOCS / "index.md": index_page(), DOCS / "examples.md": examples_page()}
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        out[DOCS / "notebooks" / f"{path.stem}.md"] = notebook_page(path)
    return out


def main() -> int:
    for path, text in pages().items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        print(f"wrote {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
