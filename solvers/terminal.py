"""Text on its way to a terminal: a control character that came in with an input (a case
name, a file name, a plug-in's message) is shown as an escape, never obeyed, so no input
moves the cursor, clears or recolours a line, hides text or reorders it (``printable``);
``Printable`` is a stream that writes everything that way."""

from __future__ import annotations

import re

# C0 and C1 controls and DEL, and the bidirectional overrides and isolates, which reorder
# the text around them as a terminal shows it
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u061c\u200e\u200f\u202a-\u202e\u2066-\u2069]")


def printable(text: str, keep: str = "") -> str:
    """``text`` with each control character except those in ``keep`` (e.g. "\\n\\t") written
    as its Python escape (``\\x1b``, ``\\n``, ``\\u202e``)."""

    def escape(m: re.Match) -> str:
        c = m.group(0)
        return c if c in keep else repr(c)[1:-1] if ord(c) < 0x100 else f"\\u{ord(c):04x}"

    return _CONTROL.sub(escape, text)


class Printable:
    """A text stream that writes through ``raw`` with every control character but newline
    and tab escaped (``printable``); anything else (``isatty``, ``fileno``, ``buffer``) is
    the raw stream's. ``raw`` itself stays reachable for a writer whose own control
    sequences are meant (a progress bar's)."""

    def __init__(self, raw):
        self.raw = raw

    def write(self, text: str) -> int:
        self.raw.write(printable(text, keep="\n\t"))
        return len(text)

    def writelines(self, lines) -> None:
        for line in lines:
            self.write(line)

    def __getattr__(self, name):  # flush, isatty, fileno, encoding, buffer: the raw stream's
        return getattr(self.raw, name)
