"""Studies built on the solvers and the harness: parameter sweeps on Dask (``sweep``), Floquet
stability charts (``floquet``) and the check of every run's error estimate (``estimates``)."""
