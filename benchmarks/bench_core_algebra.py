"""The core's own small algebra against Eigen's and Pinocchio's, per call, on this machine.

The control core (``cpp/kernels.hpp``) computes the task-space terms (8) with its own Cholesky
loops and the SO(3) maps with its own closed forms, though it links Eigen and Pinocchio. This
benchmark is why: it builds ``core_algebra.cpp`` (the core's header, Eigen's LLT and products at
their fastest variant, ``pinocchio::log3``/``exp3``, Eigen's ``AngleAxis``) and times each per
call, with the largest relative difference of their results beside the times.

    .venv/bin/python benchmarks/bench_core_algebra.py [--quick] [--json PATH]

Needs a C++17 compiler and the headers of the ``pin`` and ``cmeel-eigen`` wheels (the dev
extra installs both).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import machine, write_json

HERE = Path(__file__).resolve().parent


def _includes() -> list[str]:
    """The include folders of the environment's cmeel prefix (Pinocchio, boost, Eigen)."""
    prefix = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "include"
    eigen = prefix / "eigen3"
    if not (prefix / "pinocchio").is_dir() or not (eigen / "Eigen" / "Core").is_file():
        sys.exit(f"bench_core_algebra: Pinocchio's and Eigen's headers not found in {prefix}"
                 " (install the dev extra: pip install -e '.[dev]')")  # fmt: skip
    return [f"-I{prefix}", f"-I{eigen}"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="few calls (a smoke run)")
    parser.add_argument("--json", type=Path, help="write the results here")
    args = parser.parse_args(argv)
    compiler = shutil.which("c++") or shutil.which("g++")
    if compiler is None:
        sys.exit("bench_core_algebra: no C++ compiler (Debian: apt-get install g++)")
    with tempfile.TemporaryDirectory() as tmp:
        binary = Path(tmp) / "core_algebra"
        subprocess.run(
            [compiler, "-std=c++17", "-O3", "-DNDEBUG", *_includes(),
             "-DBOOST_MPL_LIMIT_LIST_SIZE=30", "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
             "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", str(HERE / "core_algebra.cpp"), "-o",
             str(binary)],
            check=True,
        )  # fmt: skip
        batches, calls = (5, 200) if args.quick else (41, 20000)
        out = subprocess.run([str(binary), str(batches), str(calls)], check=True,
                             capture_output=True, text=True)  # fmt: skip
    result = {**machine(), "quick": args.quick, **json.loads(out.stdout)}
    for name, row in result.items():
        if isinstance(row, dict) and "core_ns" in row:
            others = ", ".join(
                f"{k[:-3]} {v:7.1f} ns ({v / row['core_ns']:.2f} x)"
                for k, v in row.items()
                if k.endswith("_ns") and k != "core_ns"
            )
            print(f"{name:22s} core {row['core_ns']:7.1f} ns; {others}; results within"
                  f" {row['difference']:.1e}")  # fmt: skip
    if args.json:
        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
