"""Measures of tip histories that every method and report shares."""

from __future__ import annotations

import numpy as np


def spectrum(t: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Single-sided amplitude spectrum of v on the uniform samples t: (f [Hz], amplitude
    [unit of v]); a pure sine of amplitude A on a bin shows as A."""
    t = np.asarray(t, float)
    v = np.asarray(v, float)
    if t.size < 2:
        raise ValueError("spectrum: need at least two samples")
    dt = np.diff(t)
    if dt.size > 1 and not np.isclose(dt[-1], dt[0], rtol=1e-9, atol=0.0):
        t, v, dt = t[:-1], v[:-1], dt[:-1]  # a shorter last interval (the run's end) is left out
    if not np.allclose(dt, dt[0], rtol=1e-9, atol=0.0):
        raise ValueError("spectrum: samples must be uniform in time")
    amp = np.abs(np.fft.rfft(v)) * 2.0 / v.size
    amp[0] /= 2.0
    if v.size % 2 == 0:
        amp[-1] /= 2.0
    return np.fft.rfftfreq(v.size, dt[0]), amp


def relative_errors(
    t: np.ndarray, v: np.ndarray, t_ref: np.ndarray, v_ref: np.ndarray
) -> tuple[float, float]:
    """(max, RMS) of v - v_ref over the samples t, each divided by max |v_ref|.

    The reference is interpolated onto t with a cubic spline (its samples need not match);
    samples of t outside the reference's time span are ignored."""
    from scipy.interpolate import CubicSpline  # imported here: the CLI starts faster

    t, v = np.asarray(t, float), np.asarray(v, float)
    t_ref, v_ref = np.asarray(t_ref, float), np.asarray(v_ref, float)
    inside = (t >= t_ref[0]) & (t <= t_ref[-1])
    if not inside.any():
        raise ValueError("relative_errors: no common time span")
    on_t = CubicSpline(t_ref, v_ref)(t[inside])
    diff = v[inside] - on_t
    scale = np.max(np.abs(v_ref))
    return float(np.max(np.abs(diff)) / scale), float(np.sqrt(np.mean(diff**2)) / scale)
