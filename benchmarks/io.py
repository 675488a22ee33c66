"""Atomic output: write a temporary file beside the target, then rename it into place, so an
interrupted job never leaves a half-written file under the requested name.

A symbolic link is followed (its target is replaced, the link stays); a target that exists
but is not a regular file (a device such as /dev/stdout, a pipe) is written in place; a
read-only file is refused. The result gets the permissions the umask gives a new file, and
errors name the requested path, never the temporary one."""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path


class DamagedFile(ValueError):
    """A results, history or study file that cannot be read whole; one line naming it."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def is_special(path: Path) -> bool:
    """An existing target that is not a regular file or a folder: a device, a pipe."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode))


def check_writable(path: str | Path) -> Path:
    """The path a write to ``path`` will replace (links followed); refuses, as an OSError
    naming ``path``, a folder, a read-only file (no write permission bits, whoever runs)
    or a target in a folder that cannot take new files, before any work is done."""
    path = Path(path)
    if is_special(path):
        return path
    real = Path(os.path.realpath(path))
    if real.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder", str(path))
    if real.exists() and (not os.access(real, os.W_OK) or not real.stat().st_mode & 0o222):
        raise PermissionError(errno.EACCES, "the file is read-only", str(path))
    parent = real.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise PermissionError(errno.EACCES, f"cannot create files in {parent}", str(path))
    return real


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary path in the target's folder, then rename."""
    path = Path(path)
    real = check_writable(path)
    if is_special(path):  # a device or a pipe: nothing to replace, written in place
        try:
            write(path)
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        return path
    try:
        real.parent.mkdir(parents=True, exist_ok=True)
        # the temporary keeps the suffix, for writers that choose the format by it (GIF, PNG)
        fd, tmp = tempfile.mkstemp(prefix=f".{real.name}.", suffix=f".tmp{real.suffix}",
                                   dir=real.parent)  # fmt: skip
        os.close(fd)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 would survive the rename
        os.replace(tmp, real)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_table(path: str | Path, columns) -> Path:
    """A table (a DataFrame, or a dict of columns in order) as CSV or Parquet, by the
    file's suffix (.csv or .parquet)."""
    import pandas as pd  # imported here: the CLI starts faster

    frame = columns if isinstance(columns, pd.DataFrame) else pd.DataFrame(columns)
    if Path(path).suffix == ".parquet":
        return atomic_write(path, lambda tmp: frame.to_parquet(tmp, index=False))
    return atomic_write(path, lambda tmp: frame.to_csv(tmp, index=False, float_format="%.10g"))
