"""One set of compiler options for every compiled loop, and the management of numba's disk
cache, an explicit call (``prepare_cache``): importing this package changes no file.

``error_model="numpy"`` drops the zero-division checks Python semantics would add to each
division. No fast-math: a run's result must be a function of its inputs alone. Numba
compiles a callee on its own and again inside each loop that calls it, and which copy a run
executes depends on whether its process compiled the loop or loaded it from the cache, and
on what it loaded before. With reassociation or contraction into fused multiply-adds
allowed, the optimiser rounds each copy its own way, so the same run gave other bits in
another process, and an adaptive integrator (scipy's DOP853 at a loose tolerance) turned
them into other steps, another CPU time and another error. Evaluated in IEEE order as
written, every copy computes the same bits.

Numba's cache checks only the source file of the function it loads, not the files of the
compiled functions it calls (a step in one module calls the tip balance of another). So the
cache is keyed on all of this package's sources at once: ``prepare_cache`` drops the
package's cached machine code, in whichever folder numba keeps it, when any of them
changed since it was written. Every solver
runs it when it is made (``Solver.__new__``), before any of its compiled code can load;
code that calls a compiled function without a solver (a test) runs it first itself.
"""

from __future__ import annotations

import functools
import hashlib
import os
import sys
from pathlib import Path
from typing import Any


@functools.cache
def prepare_cache() -> None:
    """Drop this package's cached machine code if any of its sources changed since it was
    cached (once per process; a forked worker inherits the parent's check). Where no cache
    is written (``cache_usable``), one warning instead."""
    if not JIT["cache"]:
        sys.stderr.write("qrbench: warning: no writable numba cache beside the sources or in "
                         "the user's cache folder; compiled code is not cached (each process "
                         "compiles it anew)\n")
        return
    here = Path(__file__).parent
    sources = sorted(here.rglob("*.py"))
    digest = hashlib.sha256()
    for source in sources:
        digest.update(source.relative_to(here).as_posix().encode())
        digest.update(source.read_bytes())
    # each folder numba caches in gets its own stamp: with NUMBA_CACHE_DIR set, or no
    # writable folder beside the sources, the cache is elsewhere and would go stale unseen
    for cache in sorted({folder for folder in map(_cache_folder, sources) if folder}):
        stamp = cache / "numba-sources.sha256"
        try:
            if stamp.read_text() == digest.hexdigest():
                continue
        except OSError:
            pass
        try:
            for stale in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
                stale.unlink(missing_ok=True)
            stamp.write_text(digest.hexdigest())
        except OSError:
            pass  # numba then cannot write there either, and compiles in memory


def _cache_folder(source: Path) -> Path | None:
    """The folder numba files the compiled functions of ``source`` in: its first cache
    locator that applies (NUMBA_CACHE_DIR, ``__pycache__`` beside the source, the user's
    cache folder) and can be written (the locator makes the folder), or None."""
    from numba.core.caching import FunctionCache  # the cache of every njit(cache=True)

    locators: list[Any] = FunctionCache._impl_class._locator_classes
    for locator in locators:
        found = locator.from_function(_cache_folder, str(source))
        if found is not None:
            return Path(found.get_cache_path())
    return None


def _writable(folder: Path) -> bool:
    """Can files be made in ``folder`` (or, where it does not exist, in its parent)?"""
    while not folder.exists():
        folder = folder.parent
    return os.access(folder, os.W_OK | os.X_OK)


def cache_usable() -> bool:
    """Numba caches beside the sources, else under NUMBA_CACHE_DIR or the user's cache
    folder; where none of them is writable (a read-only install, no home) it raises where
    a cached function is defined. Then nothing is cached (a read, no file made)."""
    import numba

    here = Path(__file__).parent / "__pycache__"
    chosen = getattr(numba.config, "CACHE_DIR", "")  # NUMBA_CACHE_DIR
    user = Path(chosen) if chosen else (
        Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "numba")
    return _writable(here) or _writable(user)


JIT: dict[str, Any] = {
    "cache": cache_usable(),  # decided before any compiled function is defined
    "nogil": True,  # a run can go on in a worker thread while the main one handles Ctrl-C
    "error_model": "numpy",
    "fastmath": False,  # see the module's docstring
}
