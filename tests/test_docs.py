"""The API page is generated from the docstrings and stays true; every public name has one."""

from __future__ import annotations

import inspect
import sys
from pathlib import Path

import coopctrl

DOCS = Path(__file__).resolve().parent.parent / "docs"
sys.path.insert(0, str(DOCS))
from make_api import public_names, render  # noqa: E402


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
