"""`pkmlab identify dynamics`'s figures: the measured torques against the identified model's, and the
residuals, one panel per joint (the filtered, decimated data equation; for a redundant robot the
torques projected on the range of J_m, the part that moves the plate)."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from .style import _save


def torque_figure(t, y, y_hat, path: Path, title: str, residual: bool = False) -> Path:
    """t (M,) [s]; y, y_hat (M, n) [N m] measured and predicted; ``residual``: draw y - y_hat instead."""
    t, y, y_hat = np.asarray(t), np.asarray(y), np.asarray(y_hat)
    n = y.shape[1]
    fig, axs = plt.subplots(n, 1, figsize=(7.5, 1.5 + 1.3 * n), sharex=True, squeeze=False)
    for j, ax in enumerate(axs[:, 0]):
        if residual:
            r = y[:, j] - y_hat[:, j]
            ax.plot(t, r, ".", ms=1.5, color="tab:red")
            ax.set_title(f"joint {j + 1}: RMS {np.sqrt(np.mean(r * r)):.3g} N.m", fontsize=8, loc="left")
        else:
            ax.plot(t, y[:, j], ".", ms=1.5, color="0.35", label="measured (filtered)")
            ax.plot(t, y_hat[:, j], ".", ms=1.0, color="tab:blue", label="identified model")
        ax.set_ylabel(f"tau {j + 1} [N.m]")
    axs[-1, 0].set_xlabel("t [s]")
    if not residual:
        axs[0, 0].legend(loc="upper right", fontsize=7, markerscale=5)
    fig.suptitle(title, fontsize=9)
    return _save(fig, path)


__all__ = ["torque_figure"]
