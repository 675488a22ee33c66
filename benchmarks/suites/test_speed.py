"""Solve-time benchmarks (pytest-benchmark): the paper's CPU-time settings of section 5.1,
five revolutions of S0 after compilation; the implicit methods' cost per step over their
grids and the cheapest runs the frontier search found, each beside the yardstick
(``yardstick.c``, compiled and timed in the same run). Run with ``make bench``; not part
of ``make test``."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from qrbench import registry
from qrbench.cases import load_case
from qrbench.harness.matrix import options_from_text
from qrbench.registry import solver_for

YARDSTICK_STEPS = 62_832  # five revolutions of S0 at 5e-6 s

PAPER = [
    # solver, grid, dt [s], the paper's CPU time for the same run [s]
    ("fdm-fixed", "36", 5e-6, 41.0),
    ("fdm-variable", "14,14", 5e-6, 406.0),
    ("fem", "3,3", 5e-5, 569.0),
    # the fewest modes within 1 % of the converged response (0.85 %, tests/test_galerkin.py)
    ("galerkin", "2", 5e-5, None),
]


@pytest.mark.parametrize("solver, grid, dt, paper_s", PAPER, ids=[p[0] for p in PAPER])
def test_s0_five_revolutions(benchmark, solver, grid, dt, paper_s):
    mech = load_case("S0")
    s = registry.get(solver)()
    t_end = 5 * mech.period
    s.solve(mech, grid, dt, t_end)  # compile or load from cache outside the timing
    sol = benchmark.pedantic(s.solve, args=(mech, grid, dt, t_end), rounds=15, iterations=1,
                             warmup_rounds=2)  # fmt: skip
    assert sol.completed
    benchmark.extra_info.update({"case": "S0", "grid": grid, "dt": dt, "paper_s": paper_s,
                                 "solve_cpu_s": sol.cpu_s, "setup_s": sol.setup_s})  # fmt: skip
    fresh = registry.get(solver)().solve(mech, grid, dt, t_end)  # a new solver sets up anew
    print(f"\n{solver} {grid}: one-off setup {fresh.setup_s:.3f} s cpu (galerkin: its tables)")


def _yardstick_step_s(exe: Path, repeats: int) -> float:
    """Seconds per step of the compiled yardstick: minimum over ``repeats`` runs."""
    best = np.inf
    for _ in range(repeats):
        out = subprocess.run([str(exe), "36", str(YARDSTICK_STEPS), "5e-6"], capture_output=True,
                             text=True, check=True).stdout  # fmt: skip
        best = min(best, float(re.search(r"seconds=(\S+)", out).group(1)))
    return best / YARDSTICK_STEPS


@pytest.fixture(scope="module")
def yardstick(tmp_path_factory):
    """The bare C loop of the fixed grid's interior stencil (``yardstick.c``: N_f = 36,
    62 832 steps of 5e-6 s), compiled here and timed in this run; a callable that times it
    again, so each ratio is taken against a measurement beside it."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc is needed to compile the yardstick")
    exe = tmp_path_factory.mktemp("yardstick") / "stencil_loop"
    subprocess.run(["gcc", "-O3", "-march=native", "-o", str(exe),
                    str(Path(__file__).with_name("yardstick.c")), "-lm"], check=True)  # fmt: skip
    return lambda repeats=9: _yardstick_step_s(exe, repeats)


def _in_turn(solve, yardstick, repeats: int):
    """(the solve's smallest CPU seconds, the yardstick's smallest seconds per step), the
    two timed in turn ``repeats`` times, so that both see the same state of a shared
    machine; returns also the last solution."""
    mine = ys = np.inf
    for _ in range(repeats):
        ys = min(ys, yardstick(1))
        sol = solve()
        mine = min(mine, sol.cpu_s)
    return mine, ys, sol


def _per_step_s(solver, mech, grid, dt, yardstick, revolutions=1.0, repeats=31):
    """(solver's, yardstick's) seconds per step."""
    solver.solve(mech, grid, dt, 0.1 * mech.period)  # compile, tables, constants
    cpu, ys, sol = _in_turn(lambda: solver.solve(mech, grid, dt, revolutions * mech.period),
                            yardstick, repeats)  # fmt: skip
    return cpu / sol.steps, ys


# grids whose cost per step is printed, and the one held against the yardstick's target
COST_GRIDS = {"galerkin": (("2", "4", "6", "8", "12"), "4", 8.0),
              "fem": (("2,2", "3,3", "4,4", "8,8", "16,16", "32,32"), "3,3", 16.0)}


def against(ratio: float, target: float) -> str:
    """A measured ratio's verdict against its target, said in words: a benchmark reports,
    it does not fail, so a missed target must read as missed."""
    return f"target x{target:g}: {'met' if ratio <= target else 'MISSED'}"


@pytest.mark.parametrize("name", list(COST_GRIDS))
def test_cost_per_step_against_the_yardstick(benchmark, yardstick, name):
    """CPU seconds per step (minimum of 31 one-revolution runs of S0 at 2e-5 s) over the
    grids, at both time orders, as multiples of the yardstick's cost per step timed in turn
    with them; the fitted exponent in the unknowns goes to extra_info. The target for the
    marked grid at time_order 2 is printed beside it."""
    mech = load_case("S0")
    grids, marked, target = COST_GRIDS[name]
    table, ratios = {}, {}
    for order in (2, 4):
        s = registry.get(name)(time_order=order)
        pairs = [_per_step_s(s, mech, g, 2e-5, yardstick) for g in grids]
        table[order] = [m for m, _ in pairs]
        ratios[order] = [m / y for m, y in pairs]
    y = min(y for m, y in pairs)
    sizes = [registry.get(name)().size(registry.get(name).parse_grid(g)) for g in grids]
    exponent = float(np.polyfit(np.log(sizes), np.log(table[2]), 1)[0])
    benchmark.pedantic(registry.get(name)().solve, args=(mech, marked, 2e-5, mech.period), rounds=5,
                       warmup_rounds=1)  # fmt: skip
    benchmark.extra_info.update({"grids": list(grids), "yardstick_s_per_step": y,
                                 "s_per_step": {str(k): v for k, v in table.items()},
                                 "x_yardstick": {str(k): v for k, v in ratios.items()},
                                 "exponent": exponent})  # fmt: skip
    print(f"\n{name} cost per step, S0 at 2e-5 s (yardstick {y * 1e9:.1f} ns per step):")
    for order in (2, 4):
        cells = ", ".join(f"{g}: {t * 1e9:.0f} ns = x{r:.1f}"
                          for g, t, r in zip(grids, table[order], ratios[order], strict=True))
        print(f"  time_order {order}: {cells}")
    mine = ratios[2][grids.index(marked)]
    benchmark.extra_info["target_met"] = mine <= target
    print(f"  {name} {marked} at time_order 2: x{mine:.1f} the yardstick "
          f"({against(mine, target)}); exponent in the unknowns {exponent:.2f}")


# grids whose damped step is timed against their undamped one: the paper's and twice as fine
DAMPED_GRIDS = {"fdm-fixed": ("36", "72"), "fdm-variable": ("14,14", "28,28")}
DAMPED_TARGET = 1.5  # the most a damped step may cost, in undamped steps (issue 26)
DAMPED_STEPS = 200_000


@pytest.mark.parametrize("name", list(DAMPED_GRIDS))
def test_damped_step_against_the_undamped_one(benchmark, yardstick, name):
    """CPU seconds per step of a damped run (S0 with Kelvin-Voigt eta = 1e-5 s and external
    c = 60 kg/(m s), about 1 % of critical on the first two modes) and of the undamped run at
    the same grid and step (0.9 of the damped limit), minimum of 31 runs of 200 000 steps
    each, the three timed in turn with the yardstick; their ratio against the target."""
    plain = load_case("S0")
    damped = plain.with_(eta=1e-5, c=60.0)
    s = registry.get(name)()
    info = {}
    print(f"\n{name}: a damped step against an undamped one (S0, eta = 1e-5 s, c = 60)")
    for grid in DAMPED_GRIDS[name]:
        dt = 0.9 * s.stability(damped, s.parse_grid(grid), 1e-6).dt_max
        runs = [lambda mech=mech, grid=grid, dt=dt: s.solve(mech, grid, dt, DAMPED_STEPS * dt)
                for mech in (damped, plain)]  # fmt: skip
        for run in runs:
            run()  # compile, layouts
        d = u = y = np.inf
        for _ in range(31):  # the three in turn, so that each ratio sees one machine state
            y = min(y, yardstick(1))
            d = min(d, runs[0]().cpu_s / DAMPED_STEPS)
            u = min(u, runs[1]().cpu_s / DAMPED_STEPS)
        info[grid] = {"dt": dt, "damped_s_per_step": d, "undamped_s_per_step": u,
                      "yardstick_s_per_step": y, "ratio": d / u,
                      "target_met": d / u <= DAMPED_TARGET}  # fmt: skip
        print(f"  {grid} at {dt:.3g} s: damped {d * 1e9:.0f} ns, undamped {u * 1e9:.0f} ns: "
              f"x{d / u:.2f} ({against(d / u, DAMPED_TARGET)}); x{d / y:.1f} and x{u / y:.1f} "
              f"the yardstick's {y * 1e9:.1f} ns")  # fmt: skip
    grid = DAMPED_GRIDS[name][0]
    dt = info[grid]["dt"]
    benchmark.pedantic(s.solve, args=(damped, grid, dt, DAMPED_STEPS * dt), rounds=5,
                       warmup_rounds=1)  # fmt: skip
    benchmark.extra_info.update(info)


def _results_folder() -> Path:
    return Path(os.environ.get("QRBENCH_RESULTS", Path(__file__).parents[2] / "reports" / "out"))


# (case, target, the ratio to the yardstick's whole run the issue set)
CHEAPEST = (("S0", 1e-3, 1.5), ("S0", 1e-4, 4.0), ("L0", 1e-4, 4.0))


def test_cheapest_runs_against_the_yardstick(benchmark, yardstick):
    """The cheapest run the frontier search of ``qrbench bench`` found within each target
    (over every solver, grid, step and option it searched; ``search.csv`` of the results
    folder), timed again here in turn with the yardstick: 5 revolutions, minimum of 31
    solves, against the yardstick's whole run (62 832 steps)."""
    path = _results_folder() / "search.csv"
    if not path.exists():
        pytest.skip(f"{path} does not exist: run qrbench bench first")
    searched = pd.read_csv(path).fillna({"options": ""})
    found = searched[searched["found"].astype(str) == "True"]
    lines, info = [], {}
    for case, target, goal in CHEAPEST:
        rows = found[(found["case"] == case) & (found["target"] == target)]
        if rows.empty:
            lines.append(f"  {case} within {target:.2%}: no run found")
            continue
        best = rows.sort_values("cost_s").iloc[0]
        s = solver_for(best["solver"], options_from_text(best["options"]))
        mech = load_case(case)
        dt, sample_dt = float(best["dt"]), float(best["sample_dt"])

        def solve(s=s, mech=mech, grid=best["grid"], dt=dt, sample_dt=sample_dt):
            return s.solve(mech, grid, dt, 5 * mech.period, sample_dt=sample_dt)

        solve()  # compile, tables
        cpu, ys, _ = _in_turn(solve, yardstick, 31)
        whole = ys * YARDSTICK_STEPS
        info[f"{case} {target:g}"] = {"solver": best["solver"], "grid": best["grid"],
                                      "dt": best["dt"], "options": best["options"],
                                      "cpu_s": cpu, "yardstick_s": whole,
                                      "target_met": cpu / whole <= goal}  # fmt: skip
        lines.append(f"  {case} within {target:.2%}: {best['solver']} {best['grid']} "
                     f"{best['options'] or 'defaults'} at {best['dt']:.3g} s, {cpu * 1e3:.2f} ms "
                     f"= x{cpu / whole:.2f} the yardstick's {whole * 1e3:.2f} ms "
                     f"({against(cpu / whole, goal)}; error {best['err_claim']:.2g})")  # fmt: skip
    benchmark.pedantic(yardstick, args=(1,), rounds=5)
    benchmark.extra_info.update(info)
    print("\ncheapest runs found by the search, timed beside the yardstick:\n" + "\n".join(lines))


README_SWEEP = ["sweep", "--case", "S0", "--solver", "galerkin", "--grid", "4", "--dt", "2e-5",
                "--param", "theta_dot=20:400:2", "--revolutions", "5"]  # fmt: skip


def test_readme_sweep_wall_time(benchmark, tmp_path):
    """The README's sweep (191 crank speeds, galerkin 4 modes) as a user runs it: a fresh
    process, a LocalCluster of one worker per core, from start to exit. Wall time printed
    with the sum of the points' CPU, setup and compile seconds."""
    import sys
    import time

    def run():
        out = tmp_path / f"sweep_{time.monotonic_ns()}.parquet"
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "qrbench.cli.main", *README_SWEEP, "--out", str(out)],
                       check=True, capture_output=True)  # fmt: skip
        return time.perf_counter() - t0, pd.read_parquet(out)

    wall, frame = benchmark.pedantic(run, rounds=1, iterations=1)
    sums = {c: float(frame[c].sum()) for c in ("cpu_s", "setup_s", "compile_s")}
    benchmark.extra_info.update({"wall_s": wall, "points": len(frame), **sums})
    print(f"\nREADME sweep, {len(frame)} points: {wall:.1f} s of wall time (target 15 s); "
          f"points' CPU {sums['cpu_s']:.2f} s, setup {sums['setup_s']:.2f} s, compile "
          f"{sums['compile_s']:.2f} s")
