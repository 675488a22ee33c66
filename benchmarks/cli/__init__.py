"""The command line, ``qrbench``: the parser and its one-line errors (``args``), the check of
the paths a command writes (``outputs``), the commands on one case (``run``: solvers, cases,
plan, run) and the studies and benches (``studies``), dispatched by ``main``, which loads a
command's modules only when it runs."""
