"""Progress of long jobs: a bar with rate and ETA on a terminal, plain lines in a log."""

from __future__ import annotations

import io

from qrbench.solvers.progress import Progress


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_a_log_gets_a_first_line_then_periodic_lines_and_a_last_one():
    log = io.StringIO()
    p = Progress(50, "bench out", unit="task", every=3600.0, stream=log)
    p.update(done=0)  # nothing done yet: a line saying so, and no rate to divide by
    assert log.getvalue().startswith("bench out: 0/50 tasks, 0 s, none done yet")
    for i in range(50):
        p.update(f"run {i}")
    p.close()
    lines = log.getvalue().splitlines()
    # the first, the first done and the last within the hour
    assert "\r" not in log.getvalue() and len(lines) == 3
    assert lines[1].startswith("bench out: 1/50 tasks") and "run 0" in lines[1]
    assert lines[2].startswith("bench out: 50/50 tasks") and "run 49" in lines[2]


def test_time_counts_from_the_start_of_the_job():
    """A run shows its progress 2 s after it started: the first line's elapsed time and time
    to go count from the start (they read "0 s, about 0 s to go")."""
    import time

    log = io.StringIO()
    p = Progress(100, "run", unit="step", stream=log, started=time.monotonic() - 10.0)
    p.update(done=25)
    assert log.getvalue().startswith("run: 25/100 steps, 10 s, about 30 s to go")


def test_a_terminal_gets_a_bar_with_rate_and_eta():
    term = Terminal()
    p = Progress(4, "sweep s.parquet", unit="point", stream=term)
    for i in range(4):
        p.update(f"point {i}")
    p.close()
    text = term.getvalue()
    assert "\r" in text and "4/4" in text and "point/s" in text and "<" in text


def test_a_restart_counts_from_when_the_counted_work_began():
    """A bench makes its references before its tasks: counted from the bench's start, the
    first task's line said "about 10079 s to go" for a bench that took 753 s."""
    import time

    log = io.StringIO()
    p = Progress(10, "bench out", unit="task", stream=log, started=time.monotonic() - 1000.0)
    p.restart()
    p.update("a task")
    assert log.getvalue().startswith("bench out: 1/10 tasks, 0 s, about 0 s to go")
