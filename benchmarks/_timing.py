"""Timing helpers shared by the benchmark scripts: per-call statistics after warm-up."""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable
from importlib import metadata
from pathlib import Path

import numpy as np


def time_calls(fn: Callable[[], object], n: int = 5000, warmup: int = 500) -> dict[str, float]:
    """Median, p95, p99 and max of ``n`` calls of ``fn`` after ``warmup`` calls, in microseconds."""
    for _ in range(warmup):
        fn()
    samples = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        start = clock()
        fn()
        samples[i] = clock() - start
    return _stats(samples / 1e3)


def time_interleaved(
    fns: dict[str, Callable[[], object]], n: int = 5000, rounds: int = 10, warmup: int = 500
) -> dict[str, dict[str, float]]:
    """:func:`time_calls` statistics for several callables timed in alternating rounds of
    ``n / rounds`` calls, so that a slow drift of the machine (clock frequency, other load)
    falls on all of them alike and their ratios stay meaningful."""
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    per_round = max(1, n // rounds)
    samples = {name: np.empty(per_round * rounds) for name in fns}
    clock = time.perf_counter_ns
    for r in range(rounds):
        for name, fn in fns.items():
            out = samples[name]
            for i in range(r * per_round, (r + 1) * per_round):
                start = clock()
                fn()
                out[i] = clock() - start
    return {name: _stats(x / 1e3) for name, x in samples.items()}


def _stats(samples_us: np.ndarray) -> dict[str, float]:
    return {
        "median": float(np.median(samples_us)),
        "p95": float(np.percentile(samples_us, 95)),
        "p99": float(np.percentile(samples_us, 99)),
        "max": float(samples_us.max()),
        "n": int(samples_us.size),
    }


def machine() -> dict[str, object]:
    """CPU and package versions, recorded with every benchmark."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = {}
    for pkg in ("coopctrl", "pin", "numpy", "proxsuite"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    versions["python"] = platform.python_version()
    return {"cpu": cpu, "cores": os.cpu_count(), "versions": versions}


def write_json(path: str | os.PathLike, obj: dict) -> None:
    """Write ``obj`` as JSON, atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2) + "\n")
    tmp.replace(path)
