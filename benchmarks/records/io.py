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


# qrbench's mark near the start of every file it writes other than a table (Markdown and
# HTML as a comment, PNG as its Software text chunk, GIF as its comment), so that an output
# replaces only a file qrbench wrote (``written_by_qrbench``)
MARK = "written by qrbench"
MARKDOWN_MARK = f"<!-- {MARK} -->"
IMAGE_METADATA = {"Software": MARK}
HEAD_BYTES = 64 * 1024  # where the mark is looked for


def table_columns(path: Path) -> list[str] | None:
    """The header of a CSV or Parquet table (by suffix), or None when it is neither."""
    try:
        if path.suffix == ".parquet":
            import pyarrow.parquet as pq

            return list(pq.read_schema(path).names)
        import csv

        with open(path, newline="", encoding="utf-8") as f:
            return next(csv.reader([f.readline()]), None)
    except Exception:  # noqa: BLE001 - whatever a foreign file holds, it is no table of ours
        return None


def written_by_qrbench(path: Path, columns: tuple[str, ...] | None = None) -> bool:
    """Whether the existing regular file ``path`` may be replaced by an output: it is empty
    (nothing to lose), or, for a table output (``columns``), a table with exactly that
    header, or, for any other output, a file carrying qrbench's ``MARK`` near its start."""
    if path.stat().st_size == 0:
        return True
    if columns is not None:
        return table_columns(path) == list(columns)
    with open(path, "rb") as f:
        return MARK.encode() in f.read(HEAD_BYTES)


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


def check_replaceable(path: str | Path, columns: tuple[str, ...] | None = None) -> None:
    """Refuse, as a FileExistsError naming ``path``, to replace an existing regular file
    that qrbench did not write (``written_by_qrbench``): a user's own file of that name is
    never clobbered."""
    real = Path(os.path.realpath(path))
    if real.is_file() and not is_special(real) and not written_by_qrbench(real, columns):
        what = (f"not a table with the columns {', '.join(columns)}" if columns is not None
                else f"no {MARK!r} mark")  # fmt: skip
        raise FileExistsError(errno.EEXIST, f"exists and was not written by qrbench ({what}); "
                              "give another path, or move it aside", str(path))  # fmt: skip


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> Path:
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
