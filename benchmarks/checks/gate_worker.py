"""One side of the timing gate (``qrbench.checks.gate``): a process that times representative runs
of whichever qrbench comes first on its ``sys.path`` and answers one JSON line per request.

It is run by path with ``python -P`` (not ``-m``), under the head's or the base's install,
so it may import nothing of the project but the public API every version has:
``qrbench.load_case`` and the ``qrbench.solvers`` entry points.

Requests, one JSON object a line on standard input:
  ``{"prepare": [solver, case, grid, dt, periods]}``: build the solver, solve once (compile,
  tables); answers ``{"ok": solver}`` or ``{"error": "one line"}``.
  ``{"time": solver, "n": k}``: k solves, each timed alone; answers ``{"cpu_s": [...]}``
  (process CPU seconds, so time spent descheduled by a neighbour's load does not count).
The first line written is ``{"qrbench": path}``: the package file this side imports.
"""

import json
import sys
import time
from importlib.metadata import entry_points


def main() -> None:
    import qrbench

    print(json.dumps({"qrbench": qrbench.__file__}), flush=True)
    solvers = {ep.name: ep for ep in entry_points(group="qrbench.solvers")}
    runs = {}
    for line in sys.stdin:
        request = json.loads(line)
        if "prepare" in request:
            name, case, grid, dt, periods = request["prepare"]
            try:
                mech = qrbench.load_case(case)
                solver = solvers[name].load()()
                run = (mech, grid, dt, periods * mech.period)
                solver.solve(*run)
                runs[name] = (solver, run)
                answer = {"ok": name}
            except Exception as exc:  # a side without this solver, or one that fails on it
                answer = {"error": f"{type(exc).__name__}: {exc}".splitlines()[0]}
        else:
            solver, run = runs[request["time"]]
            cpu = []
            for _ in range(request["n"]):
                t0 = time.process_time()
                solver.solve(*run)
                cpu.append(time.process_time() - t0)
            answer = {"cpu_s": cpu}
        print(json.dumps(answer), flush=True)


if __name__ == "__main__":
    main()
