"""Shared fixtures: the built-in cases, and a solver plugin registered from outside the
package through a throwaway distribution on sys.path (the test double of the interface)."""

from __future__ import annotations

import importlib
import shutil
import signal
import sys
import textwrap
from contextlib import contextmanager
from pathlib import Path

import pytest

from qrbench.cases import load_case

ROOT = Path(__file__).resolve().parent.parent


def package_copy(dest: Path) -> Path:
    """qrbench as installed (benchmarks/ with solvers/ and reports/ inside), copied to
    ``dest/qrbench`` for a test to edit; ``dest``, to put on PYTHONPATH."""
    skip = shutil.ignore_patterns("__pycache__", "suites", "out", "figures")
    shutil.copytree(ROOT / "benchmarks", dest / "qrbench", ignore=skip)
    shutil.copytree(ROOT / "solvers", dest / "qrbench" / "solvers", ignore=skip)
    shutil.copytree(ROOT / "reports", dest / "qrbench" / "reports", ignore=skip)
    return dest


def pytest_sessionstart(session):
    # tests call compiled functions without making a solver: numba's cache made current
    # first, as a solver does (``jit.prepare_cache``)
    from qrbench.solvers.jit import prepare_cache

    prepare_cache()


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def loopback_cluster(tmp_path, workers: int = 1, env=lambda i: {}):
    """A ``dask scheduler`` and ``workers`` single-threaded ``dask worker`` processes on
    loopback (worker i named w<i>, with ``env(i)`` added to its environment), each
    started once the one before says it is up, however long that takes; yields the
    address and the workers' processes, and stops them all on leaving."""
    import os
    import re
    import subprocess
    import time
    from pathlib import Path

    bin_dir = Path(sys.executable).parent
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    log = tmp_path / f"scheduler-{port}.log"
    with open(log, "w") as sink:
        # every port on loopback, the HTTP servers' too (docs/harness/timing.md)
        procs = [subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1",
                                   "--port", str(port), "--dashboard-address", "127.0.0.1:0"],
                                  start_new_session=True, stdout=subprocess.DEVNULL,
                                  stderr=sink)]  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while not re.search(rf"Scheduler at:\s+{re.escape(address)}\b", log.read_text()):
            assert procs[0].poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.05)
        started = [subprocess.Popen(
            [str(bin_dir / "dask"), "worker", address, "--nthreads", "1", "--no-nanny",
             "--dashboard-address", "127.0.0.1:0", "--host", "127.0.0.1", "--name", f"w{i}"],
            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            env={**os.environ, **env(i)}) for i in range(workers)]  # fmt: skip
        procs += started
        if workers:
            from distributed import Client

            with Client(address, timeout="30s") as client:
                client.wait_for_workers(workers, timeout=120)
        yield address, started
    finally:
        for p in procs[::-1]:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
                p.wait(timeout=30)


def seeded(out, source):
    """A new bench folder ``out`` holding ``source``'s cached references (keyed by what
    determines them, so they are reused, not trusted blindly): benches of one test that
    need the same case compute its reference once. Returns ``out``."""
    import shutil

    shutil.copytree(source / "cache", out / "cache")
    return out


def as_at_a_terminal() -> None:
    """``preexec_fn`` of a child that is to get Ctrl-C: SIGINT back to its default, so its
    Python installs the KeyboardInterrupt handler even where the tests themselves run with
    SIGINT ignored (a background job of a non-interactive shell, ``cmd &``, inherits that,
    and every Ctrl-C test then saw its child run on to the end)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture(scope="session")
def S0():
    return load_case("S0")


@pytest.fixture(scope="session")
def S1():
    return load_case("S1")


@pytest.fixture(scope="session")
def L0():
    return load_case("L0")


PLUGIN = '''
"""A solver outside the repository: the quasi-static response, registered by entry point."""
import math
import numpy as np
from qrbench import Hints, Raw, Solver, Verdict
from qrbench.solvers.kinematics import kinematics
from qrbench.solvers.overhang import quasi_static

GAIN = 1.0  # a constant the tests edit, as a developer edits a solver


class QuasiStatic(Solver):
    name = "quasi-static"
    grid_fields = ("points",)
    grid_help = "'points' (any positive integer; unused)"
    min_grid = (1,)
    plan_bound = 3
    options = {"scale": 1.0}
    hints = Hints(search_options={})

    def stability(self, mech, grid, dt):
        return Verdict(stable=True, criteria={}, dt_max=math.inf)

    def integrate(self, mech, grid, dt, n_steps, sample_steps, snap_steps, v_bound):
        kin = kinematics(mech, sample_steps * dt)
        tip = GAIN * self.opts["scale"] * np.array(
            [quasi_static(mech, x1, a, np.array([mech.L]))[0]
             for x1, a in zip(kin.x1, kin.phi_tt)])
        return Raw(tip, n_steps, x_snap=np.zeros((0, 1)), v_snap=np.zeros((0, 1)))
'''


def install_plugin(tmp_path, monkeypatch, dist: str, module: str, source: str,
                   entries: str, last: bool = False) -> None:
    """Puts ``module`` (``source``) and a distribution ``dist`` registering ``entries``
    (lines ``name = module:Class``) on sys.path, for this test only: first, or ``last``
    (found after every installed distribution)."""
    (tmp_path / f"{module}.py").write_text(textwrap.dedent(source))
    info = tmp_path / f"{dist.replace('-', '_')}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[qrbench.solvers]\n{entries}\n")
    if last:
        monkeypatch.setattr(sys, "path", [*sys.path, str(tmp_path)])
    else:
        monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))  # for qrbench run as a subprocess
    importlib.invalidate_caches()
    monkeypatch.delitem(sys.modules, module, raising=False)  # entry points are re-read anyway


@pytest.fixture
def plugin_solver(tmp_path, monkeypatch):
    """Installs the 'quasi-static' solver as a separate distribution, for this test only."""
    install_plugin(tmp_path, monkeypatch, "qr-plugin", "qr_plugin", PLUGIN,
                   "quasi-static = qr_plugin:QuasiStatic")
    yield "quasi-static"
    sys.modules.pop("qr_plugin", None)
