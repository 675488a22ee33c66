"""Where tasks run: the local pool of processes pinned to cores, a forked child for a
plug-in's run, Ctrl-C handling (``workers``), and a Dask cluster (``cluster`` for its client
and batches, ``bench_cluster`` for a bench's tasks on it)."""
