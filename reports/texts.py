"""The report's prose: each section's introduction, as HTML."""

from qrbench.harness.matrix import LOAD_SAMPLES

FINDINGS = ("<p>Per case and target error: the cheapest run any method's search found, its "
            "calibrated CPU time and error, and how sure it is (the case's reference error: "
            "errors below it are not told apart); then, from the time-to-accuracy table "
            "below, how many times dearer the others are.</p>")
WORK_PRECISION = (
    "<p>Dots: the search's points; crosses: the paper's settings; lines: each solver's Pareto "
    "front. Hover a point for its run. Maximum error of v(L, t) over 5 revolutions against "
    "the reference, relative to max |v_ref|, against the solve's CPU time (minimum of "
    "repeats). Errors below the floor (a multiple of the reference's estimated error) are "
    "drawn at the floor.</p>")
SEARCH = (
    "<p>The search (<code>benchmarks/harness/search.py</code>): for each case, solver and target, "
    "every grid of the solver's ladder (<code>qrbench.solvers.hints.search_grids</code>) in turn, "
    "steps dt = sample_dt / d for whole d about 2<sup>1/6</sup> apart, from the largest the "
    "scheme admits, halved until the target is met, then bisected; a grid is left when the step "
    "stops mattering. A run is not made when one already made meets the target on a grid no finer "
    "with no more steps, when two coarser grids failed with the same error at its step or a "
    "larger one (that error is the step's), or when the solver's cost model predicts it to cost "
    "more than the <em>budget per run</em> (Cost scaling, below). None of these depends on a "
    "measured time, so two benches of the same code make the same runs; times decide which of "
    "them is cheapest. The second table says how many runs each search evaluated, over "
    "which grids and steps, and how the found run's calibrated time spread. <em>robust</em>: "
    "a smaller step on the same grid also meets the target (no: the point sits in a valley "
    "where spatial and temporal errors cancel, a real result for this case but "
    "not one to extrapolate). Costs are calibrated CPU seconds: each run's time over a "
    "calibration loop timed beside it, times 1 ms, so rows from a slower machine or a slower "
    "moment weigh alike; <em>ties the fastest</em>: within x1.5 of the cheapest, the most two "
    "benches of the same code differ by.</p>")
PAPER_CPU = (
    "<p>Section 5.1 reports 41 s, 406 s and 569 s for these S0 runs; ours are the solve's CPU "
    "time on this machine, and the last rows compare at equal measured error.</p>")
CRANK_SPEED = (
    "<p>Spectral radius of the one-period map of the Galerkin equations (above 1: parametric "
    "resonance) and the amplitude of the periodic forced response found by shooting, against "
    "the crank speed.</p>")
ESTIMATES = (
    "<p>Each run of the study (<code>matrix.toml</code> [estimates]: the cases, including case "
    "files with other speeds, a damped longer crank, a loaded slider and a crank near the first "
    "resonance, and each method's settings) with its a-posteriori estimate "
    "(<code>qrbench run --estimate-error</code>: Richardson on dt and on the grid) against its "
    "error relative to the reference. Judged: runs with a true error from 1e-5 to 1e-2 that "
    "the reference resolves; crosses on the bottom edge are runs the estimate calls "
    "unreliable.</p>")
COST_MODEL = (
    "<p>The search's cost model (<code>Hints.step_cost</code>): a step's nominal CPU time, "
    "an overhead plus a cost per unknown, declared per solver and compared here with this "
    "folder's runs (their calibrated cost per step over the model's, and the two numbers "
    "fitted to them). It predicts the budget per run without timing anything, so the runs "
    "a search leaves out are the same on every machine; where it is off, the budget is "
    "off by as much.</p>")
OVER_COMMITS = (
    "<p>Each solver's representative run in every bench recorded in "
    "<code>history.parquet</code> (<code>qrbench compare OLD NEW</code> lists every run).</p>")
QUANTITIES = (
    "<p>The quantities a designer sizes a part by differ in how fast each method converges to "
    "them: a bending moment or a shear force from second or third differences, from cubic "
    "elements or from a handful of modes converges at other rates than the deflection. Every "
    "row of the bench carries, beside the tip's error, the errors of the joint moment M_J and "
    "of the joint force R_J: the largest difference from the reference's at "
    f"{LOAD_SAMPLES + 1} sample times over the run, relative to the reference's largest "
    "magnitude (docs/MODEL.md, section 10). "
    "The first table names the cheapest method per case, target and quantity. The searches "
    "find the cheapest run for the tip; the cheapest run for another quantity is taken from the "
    "runs those searches evaluated, so each claim for the moment or the force is over that "
    "space. A method that reports no loads (fdm-fixed) is named as such. Below, per quantity, "
    "the time-to-accuracy table and each case's work-precision points.</p>")
