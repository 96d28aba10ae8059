"""The API page is generated from the docstrings and stays true; every public name has one."""

from __future__ import annotations

import inspect
import sys
from pathlib import Path

import coopctrl

DOCS = Path(__file__).resolve().parent.parent / "docs"
sys.path.insert(0, str(DOCS))
from make_api import public_names, render  # noqa: E402
from make_pages import pages  # noqa: E402


def test_every_public_name_has_a_docstring():
    missing = [
        f"{module}.{name}"
        for module, name, obj in public_names()
        if (inspect.isclass(obj) or inspect.isfunction(obj)) and not (obj.__doc__ or "").strip()
    ]
    assert not missing
    for name in coopctrl.__all__:
        assert hasattr(coopctrl, name), name


def test_api_page_is_up_to_date():
    assert (DOCS / "api.md").read_text() == render(), "run: .venv/bin/python docs/make_api.py"


def test_generated_pages_are_up_to_date():
    for path, text in pages().items():
        assert path.read_text() == text, f"run: .venv/bin/python docs/make_pages.py ({path.name})"


def test_the_site_builds_with_warnings_as_errors_and_every_link_resolves(tmp_path):
    """``mkdocs build --strict`` (what ``make docs`` runs): a broken link, a missing anchor, a
    page outside the navigation fail it; and the README stays short (the rest is the site's)."""
    import subprocess

    root = DOCS.parent
    mkdocs = Path(sys.executable).parent / "mkdocs"
    proc = subprocess.run([str(mkdocs), "build", "--strict", "--site-dir", str(tmp_path / "site")],
                          cwd=root, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "site" / "recordings" / "index.html").is_file()
    assert len((root / "README.md").read_text().splitlines()) <= 250


def test_no_citation_points_outside_the_repository_and_cited_sections_exist():
    """Docs, docstrings and tests cite docs/design.md (which ships with the repository) by
    sections that exist; nothing cites the design notes the project was built from."""
    import re
    import subprocess

    root = Path(__file__).resolve().parent.parent
    files = subprocess.run(
        ["git", "ls-files", "*.py", "*.md", "*.ipynb", "*.sh"], cwd=root, capture_output=True,
        text=True, check=True,
    ).stdout.split()  # fmt: skip
    design = (root / "docs" / "design.md").read_text()
    sections = set(re.findall(r"^#{2,3} (\d+(?:\.\d+)?)\.? ", design, flags=re.M))
    notes = ["../" + "shared", "DESIGN" + ".md", "PINOCCHIO" + "_NOTES", "MUJOCO" + "_NOTES"]
    outside = re.compile("|".join(r"(?<![/\w])" + re.escape(n) for n in notes))
    for name in files:
        text = (root / name).read_text(errors="replace")
        assert not outside.search(text), f"{name} cites a file users do not have"
        for sec in re.findall(r"docs/design\.md(?:,)? (?:Sec\. )?(\d+(?:\.\d+)?)", text):
            assert sec in sections, f"{name} cites docs/design.md section {sec}, not in it"


def test_every_name_the_readme_and_the_api_page_mention_is_importable_where_they_say():
    """The README's API table (each row: its modules, then the names they hold) and every
    heading of docs/api.md."""
    import importlib
    import re

    root = Path(__file__).resolve().parent.parent
    readme = (root / "README.md").read_text()
    table = readme.split("re-exported from `coopctrl`:\n", 1)[1].split("\n\n", 1)[0]
    checked = 0
    for row in table.strip().splitlines()[2:]:
        where, what = row.strip("|").split("|")[:2]
        names = [n for n in re.findall(r"`([^`]+)`", where) if re.fullmatch(r"[\w.]+", n)]
        modules = [importlib.import_module(n if n.startswith("coopctrl") else f"coopctrl.{n}")
                   for n in names]  # fmt: skip
        for token in re.findall(r"`([^`]+)`", what):
            name = token.split("(")[0].split(".")[0]
            if not re.fullmatch(r"[A-Za-z_]\w*", name) or "," in token:
                continue  # attribute lists, extras
            found = any(hasattr(m, name) for m in modules) or any(
                importlib.util.find_spec(f"{m.__name__}.{name}") for m in modules
                if hasattr(m, "__path__")
            )  # fmt: skip
            assert found, f"README: {name} is not in {[m.__name__ for m in modules]}"
            checked += 1
    assert checked > 30
    api = (root / "docs" / "api.md").read_text()
    module = None
    for line in api.splitlines():
        if line.startswith("## `"):
            module = importlib.import_module(line[4:].split("`")[0])
        elif line.startswith("- **`") and module is not None:
            name = re.match(r"- \*\*`(?:class |def )?(\w+)", line).group(1)
            assert hasattr(module, name), f"docs/api.md: {module.__name__}.{name}"
