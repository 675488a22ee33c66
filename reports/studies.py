"""The Floquet studies' part of the report: which study file is current for each case
(``studies.json``), the designer studies of a case at several loss factors, and their
table of amplitudes, spectral radii and parametric-resonance zones."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from qrbench.records import store
from qrbench.studies.floquet import DESIGN


def latest_studies(out: Path) -> dict[str, Path]:
    path = out / "studies.json"
    try:
        names = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    paths = {case: store.inside(out, name) for case, name in names.items()}
    return {case: p for case, p in paths.items() if p is not None and p.exists()}


def loss_studies(out: Path) -> dict[str, dict[float, pd.DataFrame]]:
    """The current designer studies (``studies.floquet.DESIGN``) of each case run at more than one
    loss factor, by case and loss factor."""
    found: dict[str, dict[float, pd.DataFrame]] = {}
    for name, path in latest_studies(out).items():
        if name in DESIGN:
            case, *_, loss = DESIGN[name]
            found.setdefault(case, {})[loss] = store.read_table(path, dtype={"grid": str})
    return {case: by_loss for case, by_loss in found.items() if len(by_loss) > 1}


def zones(values: np.ndarray, held: np.ndarray) -> str:
    """The ranges of the sorted sampled ``values`` where ``held`` holds, as 'a-b' items
    ('none' where it never does)."""
    spans, start = [], None
    for x, bad in zip(values, held, strict=True):
        if bad and start is None:
            start = x
        if bad:
            end = x
        elif start is not None:
            spans.append((start, end))
            start = None
    if start is not None:
        spans.append((start, end))
    return ", ".join(f"{a:g}" if a == b else f"{a:g}-{b:g}" for a, b in spans) or "none"


def damped_frame(by_case: dict[str, dict[float, pd.DataFrame]]) -> pd.DataFrame:
    """Per case and loss factor: the largest periodic tip amplitude and where, the largest
    spectral radius and where, the parametric-resonance zones (radius > 1), and where the
    linear model's periodic amplitude passes the rod length (no small deflection)."""
    rows = []
    for case, by_loss in by_case.items():
        for loss, f in sorted(by_loss.items()):
            f = f[f["status"] == "completed"].sort_values("theta_dot")
            amp, rad, speed = f["periodic_max_abs_v_tip"], f["spectral_radius"], f["theta_dot"]
            unstable = (rad > 1.0 + 1e-6).to_numpy()
            rows.append({
                "case": case, "loss factor": f"{loss:.1%}",
                "eta [s]": f"{f['eta'].iloc[0]:.3g}" if "eta" in f else "0",
                "largest periodic max abs v_tip": f"{amp.max():.3g} {f['length_unit'].iloc[0]}",
                "amplitude peak at theta_dot [rad/s]": f"{speed[amp.idxmax()]:g}",
                "largest spectral radius": f"{rad.max():.4f}",
                "radius peak at theta_dot [rad/s]": f"{speed[rad.idxmax()]:g}",
                "crank speeds with radius > 1 [rad/s]": zones(speed.to_numpy(), unstable),
                "crank speeds with amplitude > L [rad/s]":
                    zones(speed.to_numpy(), f["periodic_beyond_bound"].astype(bool).to_numpy()),
            })  # fmt: skip
    return pd.DataFrame(rows)


def safe_zones(frame: pd.DataFrame, field: str, limit: float) -> str:
    """The sampled values of ``field`` (a Floquet study swept over it alone) where the
    response is safe: the point completed, no multiplier grows (spectral radius at most 1)
    and the periodic max |v_tip| is at most ``limit`` [the case's length unit]."""
    f = frame.sort_values(field)
    safe = ((f["status"] == "completed") & (f["spectral_radius"] <= 1.0 + 1e-6)
            & (f["periodic_max_abs_v_tip"] <= limit))  # fmt: skip
    return zones(f[field].to_numpy(), safe.to_numpy())


def sweep_safe_zones(frame: pd.DataFrame, field: str, limits: dict[str, float]) -> str:
    """The sampled values of ``field`` (a sweep over it alone) where the point completed
    and each quantity of ``limits`` (``sweep.LIMITED``: its last revolution's peak) is at
    most its limit; a point whose method reported no loads is safe by no load limit."""
    from qrbench.studies.sweep import LIMITED

    f = frame.sort_values(field)
    safe = f["status"] == "completed"
    for name, limit in limits.items():
        column = LIMITED[name]
        held = f[column] if column in f else pd.Series(np.nan, index=f.index)
        safe &= held.astype(float) <= limit
    return zones(f[field].to_numpy(), safe.to_numpy())
