"""The processes a command started, read from ``/proc`` (tests only; Linux).

``ps`` is not used: it cuts a command line at ``$COLUMNS`` when that is set, as a CI runner may.
"""

from __future__ import annotations

from pathlib import Path


def _table() -> dict[int, tuple[int, str, str]]:
    """``pid -> (parent pid, state, command line)`` of every live process."""
    table = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:  # it ended while we looked
            continue
        state, ppid = stat.rsplit(")", 1)[1].split()[:2]
        command = cmdline.replace(b"\0", b" ").decode("utf8", "replace")
        table[int(entry.name)] = (int(ppid), state, command)
    return table


def child_processes(pid: int, descendants: bool = False) -> dict[int, str]:
    """The live (not zombie) children of ``pid``, or all its descendants: ``pid -> command``."""
    table = _table()
    found, frontier = {}, {pid}
    while frontier:
        frontier = {p for p, (parent, state, _) in table.items()
                    if parent in frontier and state != "Z" and p not in found}  # fmt: skip
        found.update({p: table[p][2] for p in frontier})
        if not descendants:
            break
    return found


def still_running(known: dict[int, str]) -> list[str]:
    """Those of ``known`` (recorded while their parent ran) still alive. Once the parent has
    ended its orphans are re-parented, so they are looked up by pid and command line."""
    table = _table()
    return [cmd for pid, cmd in known.items()
            if pid in table and table[pid][2] == cmd and table[pid][1] != "Z"]  # fmt: skip
