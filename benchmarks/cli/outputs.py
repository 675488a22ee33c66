"""Where a command may write: each output path is checked before any work, writable,
distinct from the others and from the command's inputs, and never a file qrbench did not
write (``records.io.check_replaceable``)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from qrbench.cli.args import UsageError
from qrbench.records.io import check_replaceable, check_writable


@dataclass(frozen=True)
class Output:
    """An output of a command: its path (None: not asked for) and what a file qrbench wrote
    there looks like, which alone it may replace: a table with the header ``columns``, a
    study file that the study itself checks (``study``), or else a file carrying qrbench's
    mark (``io.MARK``: Markdown, HTML, PNG, GIF)."""

    path: str | None
    columns: tuple[str, ...] | None = None
    # the other headers a table of this output may have (``run --out`` with and without
    # ``--loads``, and with the stresses): a table qrbench wrote with any is replaced too
    alike: tuple[tuple[str, ...], ...] = ()
    study: bool = False


def check_outputs(*outputs: Output, inputs: tuple = ()) -> None:
    """Every output path writable and distinct, none resolving onto one of the command's
    ``inputs`` (a case file, say, through a link) and none an existing file qrbench did not
    write, before any work is done."""
    held = {os.path.realpath(p): str(p) for p in inputs if p is not None and Path(p).is_file()}
    seen: dict[str, str] = {}
    for out in outputs:
        if out.path is None:
            continue
        real = str(check_writable(out.path))
        if real in held:
            raise UsageError(f"{out.path}: is {held[real]}, an input of this command; give "
                             "another path")  # fmt: skip
        if real in seen:
            raise UsageError(f"{out.path}: named for two outputs (also as {seen[real]})")
        if not out.study:
            headers = (out.columns, *out.alike)
            for k, header in enumerate(headers):
                try:
                    check_replaceable(out.path, header)
                    break
                except FileExistsError:
                    if k == len(headers) - 1:
                        raise
        seen[real] = out.path
