"""How a run is timed: the protocol (``protocol``: process CPU time, repeats, per-run limit,
budgets, the noise factor between two timings) and the machine's calibration loop
(``calibration``) that a row's time is read against."""
