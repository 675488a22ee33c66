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
    if not np.allclose(dt, dt[0], rtol=1e-9, atol=0.0):
        raise ValueError("spectrum: samples must be uniform in time")
    amp = np.abs(np.fft.rfft(v)) * 2.0 / v.size
    amp[0] /= 2.0
    if v.size % 2 == 0:
        amp[-1] /= 2.0
    return np.fft.rfftfreq(v.size, dt[0]), amp


def relative_errors(v: np.ndarray, v_ref: np.ndarray) -> tuple[float, float]:
    """(max, RMS) of v - v_ref, each divided by max |v_ref|, on common samples."""
    v = np.asarray(v, float)
    v_ref = np.asarray(v_ref, float)
    if v.shape != v_ref.shape:
        raise ValueError("relative_errors: histories must share their sample times")
    scale = np.max(np.abs(v_ref))
    diff = v - v_ref
    return float(np.max(np.abs(diff)) / scale), float(np.sqrt(np.mean(diff**2)) / scale)
