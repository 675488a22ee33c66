"""The report's analysis: functions from the results frame (and the search outcomes,
studies and references the bench stored) to frames and sentences, no drawing and no HTML,
so each can be tested on its own. Solvers appear in ``registry.ordered`` order."""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import numpy as np
import pandas as pd

from qrbench import registry
from qrbench.harness import matrix
from qrbench.harness.references import FLOOR
from qrbench.records import store
from qrbench.solvers.base import SolverError
from qrbench.solvers.hints import step_cost_model, step_cost_s
from qrbench.timing.protocol import NOISE, NOMINAL_CAL_S, tied


def solvers_in(frame: pd.DataFrame) -> list[str]:
    """The solvers present, in the registry's order (the paper's methods, the peers, then
    plug-ins)."""
    return registry.ordered(frame["solver"]) if not frame.empty else []


def tagged(frame: pd.DataFrame, tag: str) -> pd.Series:
    return frame["tags"].fillna("").str.split().apply(lambda t: tag in t)


def floor(frame: pd.DataFrame) -> pd.Series:
    """The smallest error a run may claim: a multiple of its case's reference error."""
    return FLOOR * frame["ref_err"]


def completed(frame: pd.DataFrame) -> pd.DataFrame:
    """Runs that reached the end, with ``err_claim`` the error they may claim."""
    return frame[frame["status"] == "completed"].copy()


def cost(frame: pd.DataFrame) -> pd.Series:
    """Each run's cost as the bench weighs it: the calibrated CPU time ``cost_s``
    (``timing.NOMINAL_CAL_S``; a row from before calibration: its raw minimum)."""
    return frame["cost_s"].fillna(frame["cpu_s_min"]) if "cost_s" in frame else \
        frame["cpu_s_min"]


def cost_quartiles(frame: pd.DataFrame) -> tuple[pd.Series, pd.Series]:
    """The quartiles of each run's calibrated samples, in ``cost_s``'s seconds (NaN for a
    row from before calibration)."""
    nan = pd.Series(np.nan, index=frame.index)
    return (frame.get("cpu_ratio_q1", nan) * NOMINAL_CAL_S,
            frame.get("cpu_ratio_q3", nan) * NOMINAL_CAL_S)


def pareto(s: pd.DataFrame) -> pd.DataFrame:
    """The runs no cheaper run beats in error, cheapest first."""
    s = s.assign(cost_s=cost(s)).sort_values("cost_s")
    return s[s["err_claim"] < s["err_claim"].cummin().shift(fill_value=np.inf)]


NOT_SEARCHED = "not searched"  # a search chain that could not search (its worker died, say)


def time_to_accuracy(frame: pd.DataFrame, searched: pd.DataFrame,
                     metric: str = "tip") -> pd.DataFrame:  # fmt: skip
    """Per case, target and solver: the run that target's own search found cheapest (over
    the solver's option combinations), its cost (``cost_s``, with the quartiles of its
    samples) and its ratio to the fastest solver, with what the search covered. ``tie``:
    within ``timing.NOISE`` of the fastest, a difference two benches of the same code can
    show. ``robust`` is False where a smaller step on the same grid misses the target: the
    point sits in a valley where spatial and temporal errors cancel. The searches are those
    for ``metric``'s error (``quantities.time_to_accuracy_of`` gives ``frame`` its claim)."""
    searched = searched[searched.get("metric", pd.Series("tip", searched.index)) == metric]
    ok_all = frame[tagged(frame, "search")].assign(
        err_claim=lambda f: f["err_claim"].where(f["status"] == "completed", np.inf),
        cost_s=cost(frame))
    found_cost = "cost_s" if "cost_s" in searched else "cpu_s_min"
    # the smallest error a run of each case may claim: a target below it is met by none
    floors = (floor(frame).groupby(frame["case"]).max().to_dict() if "ref_err" in frame
              else {})  # fmt: skip
    rows = []
    for (case, target), group in searched.groupby(["case", "target"], sort=True):
        for solver in solvers_in(group):
            spaces = group[group["solver"] == solver]  # one search per option combination
            space = spaces.iloc[0]
            row = {"case": case, "target": target, "solver": solver, "grid": "not reached",
                   "dt": np.nan, "options": "", "err_claim": np.nan, "cost_s": np.nan,
                   "cost_q1": np.nan, "cost_q3": np.nan, "cpu_s_min": np.nan,
                   "searched_runs": int(spaces["points"].fillna(0).sum()),
                   "grids": " / ".join(dict.fromkeys(spaces["grids_evaluated"].fillna(""))),
                   "dt_range": " / ".join(dict.fromkeys(spaces["dt_range"].fillna(""))),
                   "max_run_s": space.get("max_run_s", np.nan),
                   "robust": np.nan, "reason": "", "floor": floors.get(case, np.nan)}  # fmt: skip
            mine = ok_all[(ok_all["case"] == case) & (ok_all["solver"] == solver)]
            hits = spaces[spaces["found"].fillna(False).astype(bool)]
            if hits.empty and not mine.empty and (mine["status"] == "failed").all():
                row["grid"] = "cannot run this case"
            why = spaces["reason"].dropna() if "reason" in spaces else pd.Series([], dtype=str)
            why = why[why.astype(str).str.len() > 0]
            if hits.empty and not why.empty and (mine.empty or len(why) == len(spaces)):
                row.update(grid=NOT_SEARCHED, reason=str(why.iloc[0]))
            if not hits.empty:
                best = hits.sort_values(found_cost).iloc[0]
                run = mine[(mine["grid"] == best["grid"]) & (mine["options"] == best["options"])
                           & np.isclose(mine["dt"], best["dt"], rtol=1e-9, atol=0.0)]
                same = mine[(mine["grid"] == best["grid"]) & (mine["options"] == best["options"])
                            & (mine["dt"] < best["dt"])]  # fmt: skip
                row.update(grid=best["grid"], dt=best["dt"], options=best["options"],
                           err_claim=best["err_claim"], cost_s=best[found_cost],
                           robust=bool((same["err_claim"] <= target).all()))
                if not run.empty:
                    q1, q3 = cost_quartiles(run)
                    row.update(cpu_s_min=run["cpu_s_min"].iat[0], cost_q1=q1.iat[0],
                               cost_q3=q3.iat[0])
            rows.append(row)
    table = pd.DataFrame(rows)
    if not table.empty:
        fastest = table.groupby(["case", "target"])["cost_s"].transform("min")
        table.insert(8, "x_fastest", table["cost_s"] / fastest)
        table.insert(9, "tie", tied(table["cost_s"], fastest))
    return table


def paper_cpu(frame: pd.DataFrame) -> pd.DataFrame:
    ok = completed(frame)
    s0 = ok[(ok["case"] == "S0") & (ok["options"] == "")]
    rows = []
    for claim, paper_s in matrix.paper_cpu().items():
        r = s0[s0["run"] == claim.setting]
        if r.empty:
            continue
        r = r.iloc[0]
        rows.append({"solver": claim.solver, "setting": f"{claim.grid} @ {claim.dt:g} s",
                     "paper_cpu_s": paper_s, "our_cpu_s": r["cpu_s_min"],
                     "speedup": paper_s / r["cpu_s_min"],
                     "our_err_max_rel": r["err_claim"]})  # fmt: skip
    table = pd.DataFrame(rows)
    if not table.empty:
        # at equal error: the cheapest search point of each solver reaching the worst of them
        target = table["our_err_max_rel"].max()
        found = s0[tagged(s0, "search")]
        for solver in solvers_in(found):
            s = found[(found["solver"] == solver) & (found["err_claim"] <= target)]
            if not s.empty:
                best = s.sort_values("cpu_s_min").iloc[0]
                table.loc[len(table)] = {
                    "solver": solver, "setting": f"cheapest within {target:.2%}: "
                    f"{best['grid']} @ {best['dt']:.3g} s", "paper_cpu_s": np.nan,
                    "our_cpu_s": best["cpu_s_min"], "speedup": np.nan,
                    "our_err_max_rel": best["err_claim"]}  # fmt: skip
    return table


def stability(frame: pd.DataFrame) -> tuple[pd.DataFrame, pd.Series]:
    """Tables 1 and 2 with the paper's verdict, our prediction and what the run did."""
    paper = frame[(frame["case"] == "S0") & tagged(frame, "paper")
                  & frame["solver"].isin(["fdm-fixed", "fdm-variable"])].copy()  # fmt: skip
    if paper.empty:
        return pd.DataFrame(), pd.Series(dtype=bool)
    crit = [c for c in ("crit_mu_f", "check_geometry_ok", "crit_mu_v1", "crit_mu_v2")
            if c in paper]  # fmt: skip
    table = paper[["solver", "options", "grid", "dt", *crit, "predicted_stable",
                   "observed_stable", "status", "t_diverged", "err_max_rel"]].copy()  # fmt: skip
    table["paper_says_stable"] = table.apply(_paper_verdict, axis=1)
    table = table.sort_values(["solver", "options", "dt", "grid"],
                              ascending=[True, True, False, True])  # fmt: skip
    # the paper's verdict belongs to its own scheme: compare it with strict runs of the fixed
    # grid and with every run of the variable grid
    mine = table["predicted_stable"] != table["observed_stable"]
    theirs = (table["paper_says_stable"] != table["observed_stable"]) & (
        (table["solver"] == "fdm-variable") | (table["options"] != "")
    )
    return table, (mine | theirs).reset_index(drop=True)


def _paper_verdict(row) -> bool:
    """The paper's rule: (28) and (29) for the fixed grid, (33) and (34) for the variable."""
    if row["solver"] == "fdm-fixed":
        return bool(row["crit_mu_f"] < 0.5 and row["check_geometry_ok"])
    return bool(row["crit_mu_v1"] < 0.5 and row["crit_mu_v2"] < 0.5)


@cache
def unknowns(solver: str, grid: str) -> int:
    """The run's unknowns (``Solver.size``); the sum of the grid's integers for a solver
    no longer installed."""
    g = tuple(int(x) for x in str(grid).split(","))
    try:
        return registry.get(solver)().size(g)
    except SolverError:
        return sum(g)


def conclusions(table: pd.DataFrame, markdown: bool = True) -> str:
    """The findings, as sentences generated from the time-to-accuracy table: a Markdown
    list (the README, the report) or plain lines (the end of ``qrbench bench``)."""
    out = []
    for (case, target), g in table.groupby(["case", "target"], sort=True):
        ok = g.dropna(subset=["cost_s"]).sort_values("cost_s")
        left = [f"{what}: {', '.join(g[g['grid'] == flag]['solver'])}"
                for what, flag in (("not reached", "not reached"),
                                   ("cannot run the case", "cannot run this case"))
                if (g["grid"] == flag).any()]  # fmt: skip
        left += [f"not searched: {r.solver} ({r.reason})"
                 for r in g[g["grid"] == NOT_SEARCHED].itertuples()]  # fmt: skip
        if ok.empty:
            least = g["floor"].max() if "floor" in g else math.nan
            why = (f"below what the reference can judge (no error under {least:.2g} is "
                   "claimed)" if target < least else "no solver reached it within the budget")
            out.append(f"* {case}, {target:.2%}: {why}.")
            continue
        first = ok.iloc[0]
        tied = [r.solver for r in ok.iloc[1:].itertuples() if r.tie]
        rest = "; ".join(f"{r.solver} x{r.x_fastest:.1f}" for r in ok.iloc[1:].itertuples())
        valley = "" if first.robust else ", in a valley where spatial and temporal errors cancel"
        options = f", {first.options}" if first.options else ""
        verdict = (f"{' and '.join([first.solver, *tied])} tie (within the x{NOISE:g} two "
                   "benches of the same code differ by); " if tied else "")  # fmt: skip
        out.append(f"* {case}, {target:.2%}: {verdict}cheapest **{first.solver}** "
                   f"({first.grid}{options} at dt = {first['dt']:.3g} s, "
                   f"{first.cost_s * 1e3:.3g} ms{valley}); "
                   f"{rest or 'no other solver reached it'}"
                   + "".join(f"; {x}" for x in left) + ".")
    text = "\n".join(out) + "\n"
    return text if markdown else text.replace("**", "").replace("* ", "  ")


def higher_order_verdict(table: pd.DataFrame, solver: str = "fdm-variable-4",
                         rivals: tuple[str, ...] = ("fem", "galerkin"),
                         targets: tuple[float, ...] = (1e-3, 1e-4)) -> str:  # fmt: skip
    """Does ``solver`` (the fourth-order grid) beat each of ``rivals`` at ``targets`` on any
    case? One line per case and target from the time-to-accuracy table (each method's
    cheapest run found by its own search), and the answer: beaten means cheaper by more
    than ``timing.NOISE``; closer is a tie."""
    lines: list[str] = []
    beaten: dict[str, list[str]] = {r: [] for r in rivals}
    for (case, target), g in table.groupby(["case", "target"], sort=True):
        if not any(math.isclose(target, t) for t in targets):
            continue
        cpu = dict(zip(g["solver"], g["cost_s"], strict=True))
        mine = cpu.get(solver, math.nan)
        if not math.isfinite(mine):
            lines.append(f"* {case}, {target:.2%}: {solver} did not reach it.")
            continue
        row = g[g["solver"] == solver].iloc[0]
        parts = []
        for rival in rivals:
            theirs = cpu.get(rival, math.nan)
            if not math.isfinite(theirs):
                parts.append(f"{rival} did not reach it")
                beaten[rival].append(f"{case} {target:.2%}")
                continue
            close = tied(mine, theirs)
            parts.append(f"x{mine / theirs:.2f} {rival}'s {theirs * 1e3:.3g} ms"
                         + (" (a tie)" if close else ""))
            if mine < theirs and not close:  # beaten beyond what two benches differ by
                beaten[rival].append(f"{case} {target:.2%}")
        lines.append(f"* {case}, {target:.2%}: {solver} {row['grid']} at dt = {row['dt']:.3g} s, "
                     f"{mine * 1e3:.3g} ms: " + ", ".join(parts) + ".")
    answer = "; ".join(f"beats {rival} on {', '.join(where) if where else 'no case'}"
                       for rival, where in beaten.items())  # fmt: skip
    return "\n".join(lines) + f"\n\nAt {' and '.join(f'{t:.2%}' for t in targets)}, {solver} " \
        f"{answer}.\n"


def stored_history(out: Path, frame: pd.DataFrame, run: matrix.Run):
    """The stored tip history of ``run`` and its row, or (None, None) when the folder has
    none."""
    row = frame[frame["run"] == run.setting]
    if row.empty or not row.iloc[0]["history"]:
        return None, None
    path = store.inside(out, row.iloc[0]["history"])
    data = store.load_npz(path) if path is not None else None
    return (data, row.iloc[0]) if data is not None else (None, None)


def cost_model(frame: pd.DataFrame) -> pd.DataFrame:
    """The search's cost model (``Hints.step_cost``) against this folder's runs, per solver
    and options: the declared overhead [us] and cost per unknown [ns] of a step, the two
    fitted to the runs (least squares on the relative misfit), and the runs' measured over
    predicted cost (5 %, 50 % and 95 % quantiles): how far off the search's budget is."""
    out = []
    for (name, options), runs in completed(frame).groupby(["solver", "options"], sort=False):
        try:
            solver = registry.solver_for(name, matrix.options_from_text(options))
        except SolverError:  # no longer installed, or an option it no longer has
            continue
        model = step_cost_model(solver)
        if model is None:
            continue
        sizes = np.array([unknowns(name, g) for g in runs["grid"]], float)
        per_step = (cost(runs) / runs["steps"]).to_numpy()
        predicted = np.array([step_cost_s(solver, solver.parse_grid(str(g)))
                              for g in runs["grid"]])  # fmt: skip
        basis = np.c_[np.ones_like(sizes), sizes] / per_step[:, None]
        fitted = (np.linalg.lstsq(basis, np.ones_like(sizes), rcond=None)[0]
                  if np.unique(sizes).size > 1 else (math.nan, math.nan))  # one size: no fit
        q05, q50, q95 = np.quantile(per_step / predicted, [0.05, 0.5, 0.95])
        out.append({"solver": name, "options": options, "runs": len(runs),
                    "unknowns": f"{sizes.min():.0f}-{sizes.max():.0f}",
                    "overhead_us": model[0] * 1e6, "per_unknown_ns": model[1] * 1e9,
                    "fitted_overhead_us": fitted[0] * 1e6,
                    "fitted_per_unknown_ns": fitted[1] * 1e9,
                    "measured/model q05": q05, "median": q50, "q95": q95})  # fmt: skip
    return pd.DataFrame(out)


def scaling(frame: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """CPU time per step against the number of unknowns on S0's ladders: the cheapest point
    of each solver at each size, and per solver with two sizes or more the exponent of a
    power law fitted to them."""
    ok = completed(frame)
    ok = ok[(ok["case"] == "S0") & (ok["options"] == "")].copy()
    points, fits = [], []
    if ok.empty:
        return pd.DataFrame(), pd.DataFrame()
    ok["unknowns"] = [unknowns(s, g) for s, g in zip(ok["solver"], ok["grid"], strict=True)]
    ok["cpu_per_step_us"] = cost(ok) / ok["steps"] * 1e6
    for solver in solvers_in(ok):
        s = ok[ok["solver"] == solver].groupby("unknowns")["cpu_per_step_us"].min()
        if s.size < 2:
            continue
        p = np.polyfit(np.log(s.index.to_numpy(float)), np.log(s.to_numpy()), 1)[0]
        fits.append({"solver": solver, "unknowns": f"{s.index.min()}-{s.index.max()}",
                     "fitted_exponent": p})  # fmt: skip
        points.append(pd.DataFrame({"solver": solver, "unknowns": s.index,
                                    "cpu_per_step_us": s.to_numpy()}))  # fmt: skip
    return (pd.concat(points, ignore_index=True) if points else pd.DataFrame(),
            pd.DataFrame(fits))


def peer_summary(frame: pd.DataFrame, solver: str) -> pd.DataFrame:
    """A solver's rows in one line per case: how many runs and how many completed, the
    smallest error any reached and the cheapest completed run (each with its settings). The
    report shows this and leaves the rows themselves to its appendix."""
    lines = []
    for case, rows in frame[frame["solver"] == solver].groupby("case", sort=True):
        done = completed(rows).assign(cost_s=lambda f: cost(f))
        line = {"case": case, "runs": len(rows), "completed": len(done)}
        for what, pick in (("most accurate", done["err_claim"]), ("cheapest", done["cost_s"])):
            best = done.loc[pick.idxmin()] if not done.empty else None
            line[what] = ("" if best is None else
                          f"{best['grid']} @ {best['dt']:.3g} s {best['options']}".strip())
            line[f"{what}: error"] = np.nan if best is None else best["err_claim"]
            line[f"{what}: CPU [s]"] = np.nan if best is None else best["cost_s"]
        lines.append(line)
    return pd.DataFrame(lines)
