"""Progress of long jobs: a bar with rate and ETA on a terminal, plain lines in a log."""

from __future__ import annotations

import io

from qrbench.core.progress import Progress


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_a_log_gets_plain_periodic_lines_and_a_last_one():
    log = io.StringIO()
    p = Progress(50, "bench out", unit="task", every=3600.0, stream=log)
    for i in range(50):
        p.update(f"run {i}")
    p.close()
    text = log.getvalue()
    assert "\r" not in text and text.count("\n") == 1  # only the closing line within the hour
    assert text.startswith("bench out: 50/50 tasks") and "run 49" in text


def test_a_terminal_gets_a_bar_with_rate_and_eta():
    term = Terminal()
    p = Progress(4, "sweep s.parquet", unit="point", stream=term)
    for i in range(4):
        p.update(f"point {i}")
    p.close()
    text = term.getvalue()
    assert "\r" in text and "4/4" in text and "point/s" in text and "<" in text
