"""One set of compiler options for every compiled loop, and a guard for numba's disk cache.

``error_model="numpy"`` drops the zero-division checks Python semantics would add to each
division; the fast-math subset allows fused multiply-adds and reassociation but keeps NaN
and infinity semantics, which the divergence test relies on.

Numba's cache checks only the source file of the function it loads, not the files of the
compiled functions it calls (a step in one module calls the tip balance of another). So the
cache is keyed on all of this package's sources at once: when any of them changes, the
package's cached machine code is dropped before anything is compiled.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path

JIT = {
    "cache": True,
    "nogil": True,  # a run can go on in a worker thread while the main one handles Ctrl-C
    "error_model": "numpy",
    "fastmath": {"nsz", "arcp", "contract", "reassoc"},
}


def _guard_cache() -> None:
    here = Path(__file__).parent
    sources = sorted(here.rglob("*.py"))
    digest = hashlib.sha256()
    for source in sources:
        digest.update(source.relative_to(here).as_posix().encode())
        digest.update(source.read_bytes())
    stamp = here / "__pycache__" / "numba-sources.sha256"
    try:
        if stamp.read_text() == digest.hexdigest():
            return
    except OSError:
        pass
    try:
        for cache in sorted({source.parent / "__pycache__" for source in sources}):
            cache.mkdir(exist_ok=True)
            for stale in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
                stale.unlink(missing_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:
        pass  # a read-only install: numba then falls back to compiling in memory


def _writable(folder: Path) -> bool:
    """Can files be made in ``folder`` (or, where it does not exist, in its parent)?"""
    while not folder.exists():
        folder = folder.parent
    return os.access(folder, os.W_OK | os.X_OK)


def cache_location() -> None:
    """Numba caches beside the sources, else under NUMBA_CACHE_DIR or the user's cache
    folder; where none of them is writable (a read-only install, no home) it raises at
    import. Then the cache goes to a temporary folder, with one warning."""
    import numba

    here = Path(__file__).parent / "__pycache__"
    user = Path(numba.config.CACHE_DIR) if numba.config.CACHE_DIR else (
        Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "numba")
    if _writable(here) or _writable(user):
        return
    numba.config.CACHE_DIR = tempfile.mkdtemp(prefix="qrbench-numba-")
    sys.stderr.write(f"qrbench: warning: no writable numba cache beside the sources or in "
                     f"{user}; compiled code is cached in {numba.config.CACHE_DIR} for this "
                     "process only\n")


_guard_cache()
cache_location()
