"""Number formatting for the report's tables."""

from __future__ import annotations

import numpy as np


def _pct(x):
    return "–" if x is None or not np.isfinite(x) else f"{100 * x:.2f}%"


def _sec(x):
    if x is None or not np.isfinite(x):
        return "–"
    return f"{x * 1e3:.0f} ms" if x < 1 else f"{x:.2f} s"
