"""Checks of a change: two benches compared run by run, statuses and timings (``compare``,
``qrbench compare``), the timing gate of this tree against its base commit on this machine
(``gate``, with ``gate_worker`` timing each side; ``make bench-check``) and the measured
claims about this machine's timing (``claims``, ``make timing-check``)."""
