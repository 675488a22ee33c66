"""Atomic output: write a temporary file beside the target, then rename it into place, so an
interrupted job never leaves a half-written file under the requested name."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary path in the target's folder, then rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # the temporary keeps the suffix, for writers that choose the format by it (GIF, PNG)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{path.suffix}",
                               dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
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
