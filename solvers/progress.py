"""Progress of long jobs (a run's steps, a bench's tasks, a sweep's points): a tqdm bar with
rate and ETA on a terminal; when stderr is a log, plain lines: one as soon as anything is
done (so a log shows the job under way), then at most every ``every`` seconds, and at the
end."""

from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, total: int, what: str, unit: str = "run", every: float = 30.0,
                 stream=None, started: float | None = None):  # fmt: skip
        """``started``: the job's start (time.monotonic()), when it began before its
        progress is shown; rate and time to go count from there."""
        self.stream = stream or sys.stderr
        self.total, self.what, self.unit, self.every = total, what, unit, every
        now = time.monotonic()
        self.done, self.t0, self.last = 0, now if started is None else started, None
        self.bar = None
        if self.stream.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=what, unit=unit, file=self.stream, leave=True,
                            dynamic_ncols=True)  # fmt: skip

    def update(self, label: str = "", done: int | None = None) -> None:
        """One more finished (or ``done`` in all); ``label`` says which."""
        step = 1 if done is None else done - self.done
        self.done += step
        if self.bar is not None:
            if label:
                self.bar.set_postfix_str(label[:50], refresh=False)
            self.bar.update(step)
            return
        now = time.monotonic()
        due = self.last is None or now - self.last >= self.every or self.done == self.total
        if self.done > 0 and due:
            self.last = now
            elapsed = now - self.t0
            eta = elapsed / self.done * (self.total - self.done)
            last = f"; last {label}" if label else ""
            self.stream.write(f"{self.what}: {self.done}/{self.total} {self.unit}s, "
                              f"{elapsed:.0f} s, about {eta:.0f} s to go{last}\n")
            self.stream.flush()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
