"""Where benchmark results live in an output folder, and who may write them.

* ``rows/<key>.json``: one measured run, named by its identity digest (``identity.run_key``);
  ``histories/<key>.npz`` its tip history. A run whose file exists is not measured again; a
  damaged file is a cache miss.
* ``manifest.json``: which stored rows make up the folder's results (the latest bench per
  (case, solver), every row checked against the current code and case values) and the
  searches' outcomes. Readers rebuild the tables from it and ``rows/``: the stored rows are
  the truth.
* ``results.csv`` / ``results.parquet`` and ``search.csv``: the tables exported from them
  at each bench, for people and other tools; an edit to them changes no later result.
* ``history.parquet``: every bench's rows, labelled by the commit they were reported at;
  rows of earlier commits stay (``qrbench compare`` reads them).
* ``.lock``: held (``flock``) by the one bench writing the folder. The kernel releases it
  when the holder exits however it exits, so a killed bench never leaves it stuck.
"""

from __future__ import annotations

import fcntl
import json
import os
import sys
import time
import zipfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd

from qrbench.records.io import DamagedFile, atomic_write

TEXT_COLUMNS = ("key", "run", "case", "case_digest", "case_source", "solver", "code_digest",
                "grid", "options", "tags", "units", "length_unit", "status", "reason",
                "history", "commit", "machine", "version", "bench_label",
                "error_key", "worker", "cpu_samples", "cal_samples", "loads")  # fmt: skip


def _damaged(path: Path, why: str) -> DamagedFile:
    return DamagedFile(f"{path}: damaged ({why}); move it aside and rerun the command "
                       "that makes it")  # fmt: skip


def check_csv(path: Path) -> None:
    """A CSV is read only whole: it ends with a newline and every row has the header's
    number of fields (a row cut short would otherwise be read with blanks)."""
    import csv

    data = path.read_bytes()
    if not data.strip():
        raise _damaged(path, "empty")
    if not data.endswith(b"\n"):
        raise _damaged(path, "its last line is cut short")
    try:
        rows = list(csv.reader(data.decode().splitlines()))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise _damaged(path, f"not CSV: {exc}") from None
    width = len(rows[0])
    short = next((i + 1 for i, r in enumerate(rows) if len(r) != width), None)
    if short is not None:
        raise _damaged(path, f"line {short} has {len(rows[short - 1])} fields, not {width}")


def read_table(path: Path, **csv_options) -> pd.DataFrame:
    """A CSV or Parquet table read whole, or ``DamagedFile`` naming it."""
    if path.suffix == ".csv":
        check_csv(path)
        try:
            return pd.read_csv(path, **csv_options)
        except (ValueError, pd.errors.ParserError) as exc:
            raise _damaged(path, f"{type(exc).__name__}: {exc}") from None
    try:
        return pd.read_parquet(path)
    except Exception as exc:  # noqa: BLE001 - pyarrow's errors name no file
        raise _damaged(path, f"{type(exc).__name__}: {str(exc)[:80]}") from None


def read_json(path: Path) -> dict:
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise _damaged(path, f"{type(exc).__name__}: {exc}") from None
    if not isinstance(value, dict):
        raise _damaged(path, "not a JSON object")
    return value


def read_references(out: Path) -> dict:
    """A bench folder's ``references.json``: per case label, its reference's estimated
    error, sample interval, settings and file ({} in a new folder)."""
    path = out / "references.json"
    return read_json(path) if path.exists() else {}


class BusyError(RuntimeError):
    """Another bench holds the folder and the caller asked not to wait."""


# what every results table has; a file without them is no results table
RESULT_COLUMNS = ("run", "case", "solver", "grid", "dt", "status", "cpu_s_min", "err_max_rel")


def require_columns(frame: pd.DataFrame, what: str, columns=RESULT_COLUMNS) -> pd.DataFrame:
    """``frame``, or a ``DamagedFile`` naming ``what`` and the first column it lacks."""
    missing = [c for c in columns if c not in frame]
    if missing and not frame.empty:
        raise DamagedFile(f"{what}: not a results table (no column {missing[0]!r}); give a "
                          "results file or folder of qrbench bench")  # fmt: skip
    return frame


MANIFEST = "manifest.json"
# the tables a bench writes into its folder; no other writer may take these names there
BENCH_TABLES = ("results.csv", "results.parquet", "search.csv", "search.parquet",
                "history.parquet", MANIFEST, "references.json")


@contextmanager
def exclusive(out: Path, wait: bool = True, lock: Path | None = None, what: str = "bench",
              shared: bool = False):  # fmt: skip
    """Hold ``out/.lock`` (or ``lock``) for the duration; wait for (or refuse, with
    ``wait=False``) another holder, saying so in one line. Yields the lock's file
    descriptor. ``what`` names the kind of writer in the messages. ``shared``: held beside
    other shared holders, excluding an exclusive one (the sweeps writing files in a folder
    beside each other, and a bench of that folder)."""
    if lock is None:
        out.mkdir(parents=True, exist_ok=True)
        lock = out / ".lock"
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    mode = fcntl.LOCK_SH if shared else fcntl.LOCK_EX
    try:
        try:
            fcntl.flock(fd, mode | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = lock.read_text().strip() or "another process"
            if not wait:
                raise BusyError(f"{out}: another qrbench {what} is writing it ({holder})") from None
            print(f"qrbench: {out}: waiting for another qrbench {what} ({holder})",
                  file=sys.stderr, flush=True)  # fmt: skip
            fcntl.flock(fd, mode)
        if not shared:  # a shared holder leaves the name of the last exclusive one
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"pid {os.getpid()} since {time.strftime('%H:%M:%S')}\n".encode(), 0)
        yield fd
    finally:
        os.close(fd)


def inside(out: Path, name: str) -> Path | None:
    """``out / name`` for a file name stored in the folder (a row's history, a study's
    table), or None, said on stderr, when the name leads outside the folder: nothing
    outside ``out`` is opened because a stored file names it."""
    root = out.resolve()
    path = (root / str(name)).resolve()
    if not path.is_relative_to(root) or path == root:
        sys.stderr.write(f"qrbench: {out}: a stored file name leads outside the folder "
                         f"({str(name)[:80]!r}); not opened\n")  # fmt: skip
        return None
    return path


def row_path(out: Path, key: str, folder: str = "rows") -> Path:
    """Where a row is stored: the bench's under ``rows/``, the estimate study's under
    ``estimates/``."""
    return out / folder / f"{key}.json"


def history_path(out: Path, key: str) -> Path:
    return out / "histories" / f"{key}.npz"


def _plain(value):
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


# the fields a stored row of each kind must hold for its readers (a value may be null, NaN),
# and those a completed bench row must hold as numbers
ROW_FIELDS = {"rows": ("key", "run", "case", "case_source", "solver", "grid", "dt", "options",
                       "status", "reason", "err_max_rel", "err_claim", "cpu_s_min", "history"),
              "estimates": ("key", "case", "solver", "grid", "dt", "options", "status")}
COMPLETED_NUMBERS = ("err_max_rel", "err_claim", "cpu_s_min", "cost_s", "cpu_ratio")


def _checksum(row: dict) -> str:
    """The digest of a stored row's fields (all but its checksum), as written."""
    import hashlib

    body = {k: v for k, v in row.items() if k != "checksum"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def save_row(out: Path, row: dict, folder: str = "rows") -> None:
    """Store ``row`` under its key, with the checksum of its fields (``load_row``)."""
    plain = {k: _plain(v) for k, v in row.items() if k != "checksum"}
    plain["checksum"] = _checksum(plain)
    text = json.dumps(plain, indent=0, sort_keys=True)
    atomic_write(row_path(out, row["key"], folder), lambda tmp: tmp.write_text(text))


def cache_miss(path: Path, why: str = "damaged cache entry") -> None:
    """Say that a cache entry is being made again, and why."""
    sys.stderr.write(f"qrbench: {path}: {why}, computing it again\n")


def _unfit(row, key: str, folder: str) -> str | None:
    """Why a stored row may not be used (None: it may)."""
    if not isinstance(row, dict) or row.get("key") != key:
        return "damaged cache entry"
    if row.get("checksum") != _checksum(row):
        return "its fields do not match its checksum (edited after it was measured)"
    missing = [f for f in ROW_FIELDS.get(folder, ()) if f not in row]
    if folder == "rows" and row.get("status") == "completed":
        missing += [f for f in COMPLETED_NUMBERS if not isinstance(row.get(f), int | float)]
    if missing:
        return f"the stored row lacks {', '.join(missing)}"
    return None


def load_row(out: Path, key: str, folder: str = "rows") -> dict | None:
    """The stored row, or None when absent, damaged, not matching its checksum or lacking a
    field its readers need (then it is measured again, said on stderr)."""
    path = row_path(out, key, folder)
    if not path.exists():
        return None
    try:
        row = json.loads(path.read_text())
    except (OSError, ValueError):
        row = None
    why = _unfit(row, key, folder)
    if why is not None:
        cache_miss(path, why)
        return None
    return {k: (np.nan if v is None else v) for k, v in row.items() if k != "checksum"}


def save_npz(path: Path, **arrays) -> None:
    def write(tmp: Path) -> None:
        with tmp.open("wb") as fh:
            np.savez(fh, **arrays)

    atomic_write(path, write)


def load_npz(path: Path) -> dict | None:
    """The arrays of an npz file, or None when absent or damaged (said on stderr)."""
    if not path.exists():
        return None
    try:
        with np.load(path) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):
        cache_miss(path)
        return None


def write_table(frame: pd.DataFrame, out: Path, stem: str) -> None:
    """``stem.csv`` and ``stem.parquet``, each written atomically."""
    atomic_write(out / f"{stem}.csv", lambda tmp: frame.to_csv(tmp, index=False))
    atomic_write(out / f"{stem}.parquet", lambda tmp: frame.to_parquet(tmp, index=False))


def _typed(frame: pd.DataFrame) -> pd.DataFrame:
    for c in TEXT_COLUMNS:
        if c in frame:
            frame[c] = frame[c].astype("string").fillna("").astype(object)
    return frame


def read_results(path: Path) -> pd.DataFrame:
    """A results table (CSV or Parquet) with its text columns as text ('36' stays '36')."""
    if not path.exists():
        return pd.DataFrame()
    return _typed(read_table(path, dtype={c: str for c in TEXT_COLUMNS}))




def write_manifest(out: Path, frame: pd.DataFrame, searched: pd.DataFrame) -> None:
    """Record which stored rows are the folder's results (by key, with the tags of the
    benches that used them, in table order) and the search outcomes."""
    search = [{k: _plain(v) for k, v in r.items()} for r in searched.to_dict("records")]
    text = json.dumps({"rows": dict(zip(frame["key"], frame["tags"], strict=True)),
                       "search": search}, indent=0)  # fmt: skip
    atomic_write(out / MANIFEST, lambda tmp: tmp.write_text(text))


def _manifest(out: Path) -> dict | None:
    path = out / MANIFEST
    if not path.exists():
        return None
    data = read_json(path)
    if not (isinstance(data.get("rows"), dict) and isinstance(data.get("search"), list)):
        raise _damaged(path, "no rows and search entries")
    return data


def load_results(out: Path) -> pd.DataFrame:
    """The folder's results, rebuilt from its stored rows as ``manifest.json`` lists them
    (a folder from before the manifest: ``results.csv``); empty when it has none. A listed
    row whose file is gone is left out, said on stderr."""
    manifest = _manifest(out)
    if manifest is None:
        return read_results(out / "results.csv")
    rows = []
    for key, tags in manifest["rows"].items():
        row = load_row(out, key)
        if row is None:
            if not row_path(out, key).exists():
                sys.stderr.write(f"qrbench: {row_path(out, key)}: missing; its row is left "
                                 "out\n")  # fmt: skip
            continue
        rows.append({**row, "tags": tags})
    return _typed(pd.DataFrame(rows))


def load_search(out: Path) -> pd.DataFrame:
    """The folder's search outcomes (``manifest.json``; before it: ``search.csv``)."""
    manifest = _manifest(out)
    if manifest is None:
        return read_results(out / "search.csv")
    frame = pd.DataFrame(manifest["search"])
    return _typed(frame) if not frame.empty else frame


def append_history(out: Path, frame: pd.DataFrame, label: str) -> pd.DataFrame:
    """Add this bench's rows to ``out/history.parquet`` under the commit label ``label``;
    rows of the same label and key are replaced, every other row is kept (a run measured
    anew under the same label, e.g. after a plug-in changed, is a second row of that run;
    readers take the latest)."""
    path = out / "history.parquet"
    old = read_results(path)
    new = frame.copy()
    new["bench_label"] = label
    new["bench_time"] = time.strftime("%Y-%m-%dT%H:%M:%S")
    if not old.empty:
        same = (old["bench_label"] == label) & old["key"].isin(set(new["key"]))
        new = pd.concat([old[~same], new], ignore_index=True)
    atomic_write(path, lambda tmp: new.to_parquet(tmp, index=False))
    return new
