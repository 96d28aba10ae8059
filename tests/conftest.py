"""Shared pytest settings (hypothesis profiles sized for CI on a 2-core machine) and fixtures."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "default",
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
settings.load_profile("default")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster(tmp_path):
    """A `dask scheduler` and a `dask worker` process on 127.0.0.1, ended after the test:
    ``.address``, ``.scheduler`` and ``.worker`` (the processes)."""
    bin_dir = Path(sys.executable).parent
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = open(tmp_path / "dask.log", "w")  # noqa: SIM115 - closed below
    scheduler = subprocess.Popen(
        [str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
         "--no-dashboard"],
        stdout=logs, stderr=subprocess.STDOUT,
    )  # fmt: skip
    worker = subprocess.Popen(
        [str(bin_dir / "dask"), "worker", address, "--nworkers", "1", "--nthreads", "1",
         "--no-dashboard", "--host", "127.0.0.1"],
        stdout=logs, stderr=subprocess.STDOUT,
    )  # fmt: skip
    try:
        deadline = time.time() + 60
        while time.time() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.2)
        yield types.SimpleNamespace(address=address, scheduler=scheduler, worker=worker)
    finally:
        for proc in (worker, scheduler):
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
        logs.close()


def screenshot(page: Path, out: Path, size: str = "900,600"):
    """Render a page in headless Chromium (Debian's, installed by .ci/run) and return the
    image (H, W, 3) in [0, 1]; skip the test where there is no Chromium.

    A page renders in about 1 s here, but Chromium has hung twice in CI runs (no screenshot in
    120 s, on both attempts of one test; the same test renders in 13 s alone). Each attempt runs
    the browser in its own process group with its output in a file (not a pipe its helper
    processes could hold open), and a hang kills the whole group, renderer and GPU helpers
    too, before the next attempt starts with a fresh profile. Three attempts; the failure
    quotes the browser's last lines."""
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("no chromium on this machine (.ci/run installs Debian's chromium)")
    log_tail = ""
    for timeout in (60, 90, 120):
        out.unlink(missing_ok=True)
        with tempfile.TemporaryDirectory() as profile, open(Path(profile) / "log", "w+") as log:
            proc = subprocess.Popen(
                [browser, "--headless", "--no-sandbox", "--disable-gpu",
                 "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-dev-shm-usage", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run",
                 f"--user-data-dir={profile}/user", f"--window-size={size}",
                 "--virtual-time-budget=6000", f"--screenshot={out}", page.as_uri()],
                stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                start_new_session=True,
            )  # fmt: skip
            try:
                code = proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                code = None
            finally:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)  # the helpers it left, if any
                proc.wait()
            log.seek(0)
            log_tail = "".join(log.readlines()[-5:])
        if code == 0 and out.exists() and out.stat().st_size > 0:
            break
    else:
        pytest.fail(f"headless Chromium gave no screenshot in 3 attempts; it said:\n{log_tail}")
    import matplotlib.image as mpimg

    return mpimg.imread(out)[..., :3]
