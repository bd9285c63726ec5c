"""`pkmlab identify dynamics`'s figures: per joint, the measured torques against the identified model's
(left) and the residuals (right), on the filtered, decimated data equation (for a redundant robot the
torques projected on the range of J_m, the part that moves the plate)."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.layout_engine import PlaceHolderLayoutEngine

from .style import _save


def torque_figure(t, y, y_hat, path: Path, title: str) -> Path:
    """t (M,) [s]; y, y_hat (M, n) [N m] measured and predicted."""
    t, y, y_hat = np.asarray(t), np.asarray(y), np.asarray(y_hat)
    n = y.shape[1]
    fig, axs = plt.subplots(n, 2, figsize=(10.0, 1.4 + 1.3 * n), sharex=True, squeeze=False)
    # fixed margins (a placeholder engine, so that _save does not call tight_layout: it tripled the drawing time)
    fig.set_layout_engine(PlaceHolderLayoutEngine(adjust_compatible=True, colorbar_gridspec=True))
    fig.subplots_adjust(left=0.08, right=0.985, bottom=0.5 / (1.4 + 1.3 * n), top=1 - 0.55 / (1.4 + 1.3 * n),
                        hspace=0.35, wspace=0.22)
    for j in range(n):
        a, b = axs[j]
        a.plot(t, y[:, j], ".", ms=3.0, color="0.6", label="measured (filtered)")
        a.plot(t, y_hat[:, j], ".", ms=1.0, color="tab:blue", label="identified model")
        a.set_ylabel(f"tau {j + 1} [N.m]")
        r = y[:, j] - y_hat[:, j]
        b.plot(t, r, ".", ms=1.5, color="tab:red")
        b.set_ylabel(f"residual {j + 1} [N.m]")
        b.set_title(f"RMS {np.sqrt(np.mean(r * r)):.3g} N.m", fontsize=8, loc="right")
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    axs[0, 0].legend(loc="upper right", fontsize=7, markerscale=5)
    fig.suptitle(title, fontsize=9)
    return _save(fig, path)


__all__ = ["torque_figure"]
