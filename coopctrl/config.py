"""Flat TOML configurations of the scenarios, validated against a dataclass.

A scenario's configuration is a frozen dataclass whose fields carry their documentation and a
check in ``metadata``; :func:`load_config` reads a flat TOML file (or a mapping) into it and
refuses, with a :class:`~coopctrl.errors.ConfigurationError` naming the key, any unknown key, a
value of the wrong type, NaN or inf, or a value outside the field's range.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from .errors import ConfigurationError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "option", "positive", "load_config", "read_config_file", "describe_config", "config_toml",
    "tables_toml", "check_run_size",
]  # fmt: skip

T = TypeVar("T")


def option(default: Any, doc: str, check: Callable[[Any], bool] | None = None, allowed: str = ""):
    """A configuration field with its default, its documentation and its range check.

    Args:
        default: default value; its type is the field's type (an int default accepts ints, a
            float default accepts ints and floats, a tuple default a list of numbers).
        doc: one line with the meaning and the unit.
        check: a predicate a valid value satisfies.
        allowed: the allowed range in words, for error messages (e.g. "> 0").
    """
    return dataclasses.field(
        default=default, metadata={"doc": doc, "check": check, "allowed": allowed}
    )


def positive(x) -> bool:
    """The check of an :func:`option` that must be ``> 0``."""
    return x > 0


def _coerce(cls_name: str, field: dataclasses.Field, value: Any) -> Any:
    default = field.default
    name = field.name
    allowed = field.metadata.get("allowed") or ""
    want = type(default).__name__
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if ok:
            value = float(value)
            if not math.isfinite(value):
                raise ConfigurationError(f"{name}: must be a finite number {allowed}".rstrip())
    elif isinstance(default, tuple):  # a list of numbers (a TOML array)
        ok = isinstance(value, (list, tuple)) and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in value
        )
        if ok:
            value = tuple(float(x) for x in value)
            if not all(math.isfinite(x) for x in value):
                raise ConfigurationError(f"{name}: must hold finite numbers {allowed}".rstrip())
        want = "list of numbers"
    else:
        ok = isinstance(value, type(default))
    if not ok:
        raise ConfigurationError(
            f"{name}: expected {want}{' ' + allowed if allowed else ''}, got {value!r}"
        )
    check = field.metadata.get("check")
    if check is not None and not check(value):
        raise ConfigurationError(f"{name}: must be {allowed}, got {value!r}")
    return value


def read_config_file(path: str | Path) -> dict[str, Any]:
    """The keys and values of a flat TOML file, unvalidated.

    Raises:
        ConfigurationError: the file cannot be read, is not UTF-8 or not TOML.
    """
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigurationError(f"config: cannot read {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigurationError(
            f"config: {path} is not UTF-8 text (a flat TOML file is expected)"
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigurationError(f"config: {path} is not valid TOML: {exc}") from None


def load_config(
    cls: type[T],
    source: Mapping[str, Any] | str | Path | None = None,
    defaults: Mapping[str, Any] | None = None,
    **overrides,
) -> T:
    """Build the configuration ``cls`` from a TOML file or a mapping, plus overrides.

    Args:
        cls: a dataclass whose fields were made with :func:`option`.
        source: a path to a flat TOML file, a mapping, or ``None`` for the defaults.
        defaults: values that replace the dataclass defaults, below the source's (a command's
            own defaults).
        **overrides: values that replace the source's (e.g. from the command line).

    Raises:
        ConfigurationError: the file cannot be read or parsed, a key is unknown, or a value has
            the wrong type or range. The message names the key.
    """
    if source is None:
        values: dict[str, Any] = {}
    elif isinstance(source, Mapping):
        values = dict(source)
    else:
        values = read_config_file(source)
    values = {**(defaults or {}), **values, **overrides}
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ConfigurationError(
            f"{unknown[0]}: unknown key; allowed keys: {', '.join(sorted(fields))}"
        )
    kwargs = {name: _coerce(cls.__name__, fields[name], v) for name, v in values.items()}
    return cls(**kwargs)


def check_run_size(duration: float, dt: float, max_steps: int) -> None:
    """Refuse a run of more than ``max_steps`` steps ``duration/dt`` (a bound on its time and
    memory, a configuration key a user raises on purpose) or shorter than one step.

    Raises:
        ConfigurationError: naming ``duration``/``dt``, the limit and how to raise it.
    """
    if dt > duration:
        raise ConfigurationError(f"dt: must be <= duration = {duration}, got {dt!r}")
    steps = duration / dt
    if steps > max_steps:
        raise ConfigurationError(
            f"duration: {duration:g} s at dt = {dt:g} s is {steps:.3g} steps, more than"
            f" max_steps = {max_steps}; set max_steps in the config file to run it"
        )


def config_toml(values: Mapping[str, Any]) -> str:
    """Flat TOML of ``values`` (numbers, booleans, strings, tuples of numbers), one key a line:
    what :func:`load_config` reads back to the same values."""
    import json

    def text(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, tuple):
            return "[" + ", ".join(repr(float(x)) for x in v) + "]"
        return json.dumps(str(v))  # a TOML basic string

    return "".join(f"{k} = {text(v)}\n" for k, v in values.items())


def tables_toml(values: Mapping[str, Any]) -> str:
    """TOML of ``values``, a mapping of tables (``[name]``) and arrays of tables (``[[name]]``,
    a list of mappings) holding numbers, booleans, strings, lists and inline tables: what
    :func:`read_config_file` reads back to the same values (a team file's)."""
    import json
    import re

    def key(k: str) -> str:  # bare where TOML allows it, else quoted
        return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)

    def text(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(text(x) for x in v) + "]"
        if isinstance(v, Mapping):
            return "{ " + ", ".join(f"{key(k)} = {text(x)}" for k, x in v.items()) + " }"
        return json.dumps(str(v))  # a TOML basic string

    def table(header: str, body: Mapping[str, Any]) -> str:
        return header + "\n" + "".join(f"{key(k)} = {text(x)}\n" for k, x in body.items())

    out = []
    for name, body in values.items():
        if isinstance(body, list):
            out += [table(f"[[{key(name)}]]", item) for item in body]
        else:
            out.append(table(f"[{key(name)}]", body))
    return "\n".join(out)


def describe_config(cls: type, defaults: Mapping[str, Any] | None = None) -> str:
    """A table of the keys of ``cls`` with the defaults a command uses (the dataclass's, or
    ``defaults`` where a command has its own) and their meanings, for ``--help``."""
    defaults = defaults or {}
    lines = []
    for f in dataclasses.fields(cls):
        value = defaults.get(f.name, f.default)
        lines.append(f"  {f.name:<20} {value!r:<10} {f.metadata.get('doc', '')}")
    return "\n".join(lines)
