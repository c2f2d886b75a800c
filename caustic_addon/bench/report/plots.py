"""Plot style shared by the report's figures: matplotlib (headless) and the methods' colours."""

from __future__ import annotations

from .config import MNEE, OURS, PHOTON, PHOTON_S, PT

COLORS = {OURS: "tab:red", PHOTON: "tab:blue", PHOTON_S: "tab:cyan", MNEE: "tab:green", PT: "tab:olive"}


def _color(fam):
    if fam.startswith(OURS):
        return {"numpy": "tab:red", "moderngl": "tab:purple", "blender": "tab:pink"}.get(
            fam[len(OURS) + 2 : -1], "tab:red"
        )
    return COLORS.get(fam, "k")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
