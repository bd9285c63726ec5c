"""The predicted-vs-paper scatter of a calibration as inference (issue 17, item 6): every item compared
by ratio (the tables' rows, the comparisons, the best K_ffc), |predicted| against |paper| on log-log
axes with the x1.5 band, one marker per robot (rigid, the elastic robot before issue 17, the new
default), training items hollow and held-out ones filled."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .style import _save

ROBOT_STYLE = (("rigid", dict(marker="s", color="0.45")),
               ("today", dict(marker="^", color="tab:orange")),
               ("default", dict(marker="o", color="tab:blue")))
FACTOR = 1.5


def prediction_scatter(series: list[tuple[str, str, dict]], evidence, path: Path, title: str) -> Path:
    """``series``: (label, style key of ``ROBOT_STYLE``, record) per robot; ``evidence`` the robot's
    (``analysis.evidence.Evidence``), for each item's paper value and comparison. Writes ``path``."""
    import matplotlib.pyplot as plt

    ids = [it.id for it in evidence.items if it.compare in ("ratio_within", "same_side", "within_pct") and it.paper != 0]
    fig, ax = plt.subplots(figsize=(5.2, 4.6), constrained_layout=True)
    lo, hi = math.inf, 0.0
    styles = dict(ROBOT_STYLE)
    for label, key, rec in series:
        pred = {r["id"]: r["predicted"] for r in rec["items"]}
        for split, filled in (("train", False), ("heldout", True)):
            pts = [(abs(evidence[i].paper), abs(pred[i])) for i in ids
                   if evidence[i].split == split and pred.get(i) not in (None, 0.0)]
            if not pts:
                continue
            x, y = np.array(pts).T
            lo, hi = min(lo, x.min(), y.min()), max(hi, x.max(), y.max())
            st = styles[key]
            ax.scatter(x, y, s=26, marker=st["marker"], edgecolors=st["color"], linewidths=1.0,
                       facecolors=st["color"] if filled else "none",
                       label=f"{label}, {'held out' if filled else 'training'}", zorder=3)
    if hi == 0.0:
        lo, hi = 0.1, 10.0
    a, b = lo / 2.0, hi * 2.0
    t = np.array([a, b])
    ax.plot(t, t, color="k", lw=0.8)
    ax.fill_between(t, t / FACTOR, t * FACTOR, color="0.9", zorder=0, label=f"within x{FACTOR:g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(a, b)
    ax.set_ylim(a, b)
    ax.set_xlabel("|paper| (in the item's unit: mm, deg, kg, G or a ratio)")
    ax.set_ylabel("|pkmlab| (same unit)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=6.5, loc="upper left")
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    out = _save(fig, Path(path))
    plt.close(fig)
    return out


__all__ = ["ROBOT_STYLE", "FACTOR", "prediction_scatter"]
