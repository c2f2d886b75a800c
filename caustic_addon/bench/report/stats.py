"""Statistics of speed-against-error curves: interpolation, extrapolation, log-log slopes."""

from __future__ import annotations

import numpy as np


def _med(x):
    return float(np.median(x)) if len(x) else float("nan")


def _curve(points):
    """(median seconds, median error) per point, sorted by time, finite only."""
    c = [(p["t"], p["e"]) for p in points if np.isfinite(p["t"]) and np.isfinite(p["e"]) and p["e"] > 0]
    return sorted(c)


def _tail_slope(curve, k=3):
    """Slope of log error against log seconds over the ``k`` slowest points of ``curve``."""
    c = curve[-k:]
    if len(c) < 2:
        return float("nan")
    t = np.log([x[0] for x in c])
    e = np.log([x[1] for x in c])
    if np.ptp(t) <= 0:
        return float("nan")
    return float(np.polyfit(t, e, 1)[0])


#: a curve whose tail falls slower than this (log-log) has stalled: no extrapolation
MIN_SLOPE = -0.15


def error_at_time(curve, t):
    """Error of ``curve`` at ``t`` seconds: (value, kind), log-log interpolated ('=').

    Past its slowest point the tail's power law is extrapolated ('~') if it still falls (slope
    below ``MIN_SLOPE``); before its fastest point, or past a stalled tail: (None, '-').
    """
    if not curve or t < curve[0][0]:
        return None, "-"
    for (t0, e0), (t1, e1) in zip(curve, curve[1:], strict=False):
        if t0 <= t <= t1:
            if t1 == t0:
                return min(e0, e1), "="
            w = np.log(t / t0) / np.log(t1 / t0)
            return float(np.exp((1 - w) * np.log(e0) + w * np.log(e1))), "="
    if np.isclose(t, curve[-1][0]):
        return curve[-1][1], "="
    s = _tail_slope(curve)
    if np.isfinite(s) and s < MIN_SLOPE:
        return float(curve[-1][1] * (t / curve[-1][0]) ** s), "~"
    return None, "-"


def time_to_error(curve, e):
    """Seconds at which ``curve`` first reaches error ``e``: (seconds, kind).

    kind '=': log-log interpolated; '<=': already at the fastest point (seconds = its time, an
    upper bound); '~': extrapolated along the tail's power law (it still falls, slope below
    ``MIN_SLOPE``); '>': not reached and stalled (seconds = the slowest point measured, a lower
    bound).
    """
    if not curve:
        return None, ">"
    if curve[0][1] <= e:
        return curve[0][0], "<="
    for (t0, e0), (t1, e1) in zip(curve, curve[1:], strict=False):
        if e0 > e >= e1:
            w = np.log(e / e0) / np.log(e1 / e0)
            return float(np.exp((1 - w) * np.log(t0) + w * np.log(t1))), "="
    s = _tail_slope(curve)
    if np.isfinite(s) and s < MIN_SLOPE:
        return float(curve[-1][0] * (e / curve[-1][1]) ** (1.0 / s)), "~"
    return curve[-1][0], ">"


def loglog_slope(n, y, top=3):
    """Least-squares slope of log y against log n over the ``top`` largest n."""
    n = np.asarray(n, float)[-top:]
    y = np.asarray(y, float)[-top:]
    ok = (n > 0) & (y > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(n[ok]), np.log(y[ok]), 1)[0])
