"""Plain-text summary tables of scenario metrics (private)."""

from __future__ import annotations


def metrics_table(metrics_by_run: dict[str, dict], cols, name_width: int) -> str:
    """A fixed-width table: one row per run, ``cols`` = ``(key, title, format)`` triples."""
    head = f"{'run':<{name_width}}" + " ".join(
        f"{title:>{len(fmt.format(0))}}" for _, title, fmt in cols
    )
    rows = [head]
    for name, metrics in metrics_by_run.items():
        rows.append(
            f"{name:<{name_width}}" + " ".join(_cell(metrics[k], fmt) for k, _, fmt in cols)
        )
    return "\n".join(rows)


def _cell(value, fmt: str) -> str:
    """``value`` formatted, or ``-`` right-aligned for a quantity the run does not have."""
    return f"{'-':>{len(fmt.format(0))}}" if value is None else fmt.format(value)
