"""Progress of long jobs (a run's steps, a bench's tasks, a sweep's points): a tqdm bar with
rate and ETA on a terminal; when stderr is a log, plain lines: one at the first update
(with nothing done yet it says so: a solver that reports no steps still shows it is under
way) and one as soon as anything is done, then at most every ``every`` seconds, and at the
end."""

from __future__ import annotations

import sys
import time

from qrbench.solvers.terminal import printable


class Progress:
    def __init__(self, total: int, what: str, unit: str = "run", every: float = 30.0,
                 stream=None, started: float | None = None):  # fmt: skip
        """``started``: the job's start (time.monotonic()), when it began before its
        progress is shown; rate and time to go count from there."""
        self.stream = stream or sys.stderr
        self.total, self.what, self.unit, self.every = total, what, unit, every
        now = time.monotonic()
        self.done, self.t0 = 0, now if started is None else started
        self.last: float | None = None
        self.shown = 0  # how many were done at the last line
        self.bar = None
        self.what = printable(what)
        if self.stream.isatty():
            from tqdm import tqdm

            # the bar's own control sequences go to the terminal as meant, past an escaping
            # stream (``terminal.Printable``); the text in it was escaped here
            self.bar = tqdm(total=total, desc=self.what, unit=unit, leave=True,
                            file=getattr(self.stream, "raw", self.stream),
                            dynamic_ncols=True)  # fmt: skip

    def restart(self) -> None:
        """Count rate and time to go from now: the counted work starts only now (a bench's
        tasks, after the references it made first: counted from the bench's start, its
        first line overstated the time to go many times over)."""
        self.t0 = time.monotonic()
        if self.bar is not None:
            self.bar.reset(total=self.total)

    def update(self, label: str = "", done: int | None = None) -> None:
        """One more finished (or ``done`` in all); ``label`` says which."""
        step = 1 if done is None else done - self.done
        self.done += step
        if self.bar is not None:
            if label:
                self.bar.set_postfix_str(printable(label)[:50], refresh=False)
            self.bar.update(step)
            return
        now = time.monotonic()
        due = (self.last is None or now - self.last >= self.every or self.done == self.total
               or (self.done and not self.shown))  # the first done after a line of none
        if due:
            self.last, self.shown = now, self.done
            elapsed = now - self.t0
            # with nothing done yet (a solver that reports no steps) there is no rate
            eta = (f"about {elapsed / self.done * (self.total - self.done):.0f} s to go"
                   if self.done else "none done yet")  # fmt: skip
            last = f"; last {printable(label)}" if label else ""
            self.stream.write(f"{self.what}: {self.done}/{self.total} {self.unit}s, "
                              f"{elapsed:.0f} s, {eta}{last}\n")
            self.stream.flush()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
