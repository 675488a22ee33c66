"""The docs' loopback Dask recipe, run as written (a scheduler and two workers, each with
its nanny): every port its processes listen on is bound to 127.0.0.1, none to every
interface (Dask's default for the HTTP servers, which serve the worker addresses), and a
bench runs on it."""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
from conftest import free_port

ROOT = Path(__file__).resolve().parent.parent


def recipe() -> list[list[str]]:
    """The recipe's dask command lines, from the docs' block after "On loopback:"."""
    text = (ROOT / "docs" / "harness" / "timing.md").read_text()
    block = text[text.index("On loopback:"):].split("\n\n")[1]
    lines = [line.strip().rstrip("&").strip() for line in block.splitlines()]
    return [shlex.split(line) for line in lines if line.startswith("dask ")]


def listening(procs) -> set[tuple[str, int]]:
    """The (address, port) pairs the processes and their children listen on (TCP)."""
    found = set()
    for p in procs:
        tree = [psutil.Process(p.pid)]
        tree += tree[0].children(recursive=True)
        for proc in tree:
            for c in proc.net_connections(kind="tcp"):
                if c.status == psutil.CONN_LISTEN:
                    found.add((c.laddr.ip, c.laddr.port))
    return found


def test_the_loopback_recipe_listens_on_loopback_only(tmp_path):
    lines = recipe()
    assert [line[1] for line in lines] == ["scheduler", "worker", "worker"], lines
    port = str(free_port())
    bin_dir = Path(sys.executable).parent
    procs = []
    try:
        for i, line in enumerate(lines):
            argv = [str(bin_dir / "dask"), *(a.replace("8786", port) for a in line[1:])]
            log = tmp_path / f"{i}.log"
            with open(log, "w") as sink:
                procs.append(subprocess.Popen(argv, start_new_session=True, stderr=sink,
                                              stdout=subprocess.DEVNULL))  # fmt: skip
            up = r"Scheduler at:" if i == 0 else r"Registered to:"
            deadline = time.monotonic() + 120
            while not re.search(up, log.read_text()):  # each process's own word that it is up
                assert procs[-1].poll() is None and time.monotonic() < deadline, log.read_text()
                time.sleep(0.05)
        ports = listening(procs)
        # the scheduler, its dashboard, and per worker its nanny, itself and its HTTP server
        assert len(ports) >= 2 + 3 * 2, ports
        assert {ip for ip, _ in ports} == {"127.0.0.1"}, ports
        done = subprocess.run([sys.executable, "-m", "qrbench.cli.main", "bench", "--quick",
                               "--case",
                               "S0", "--solver", "galerkin", "--scheduler",
                               f"tcp://127.0.0.1:{port}", "--out", str(tmp_path / "b"),
                               "--no-report"], capture_output=True, text=True,
                              timeout=600)  # fmt: skip
        assert done.returncode == 0, done.stderr
    finally:
        for p in procs[::-1]:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
                p.wait(timeout=30)
