"""Figures of the elastic robot's modes (plant/modes.py computes them; this draws them)."""

from __future__ import annotations

import numpy as np

from ...plant.elastic_params import Transmission
from ...plant.modes import DELTA_REGION, PAR2_REGION, R4_CYLINDER, first_mode_map, modes, reference_pose
from ...robots.par2 import Par2


def plot_first_mode_map(robot, transmission: Transmission, path, n: int = 41, title: str | None = None):
    """A two-panel figure of the first mode [Hz] over the workspace, motors locked (left: the default
    f_1 of ElasticParams) and free (right: the lowest mode that moves the plate; a redundant
    robot's internal motor mode, sqrt(k / J_m), pose-independent, is named in the title instead):
    Delta family at the height of the paper's trajectories (R4: z = -0.54 m) over the cylinder's
    disk; PAR2 over ``PAR2_REGION`` with its 20 G cycle's path. Saved to ``path`` (PNG/PDF by its
    suffix); returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = transmission
    path_xy = None
    if isinstance(robot, Par2):
        from ...trajectories.pick_and_place import par2_pick_and_place

        x0, x1, z0, z1 = PAR2_REGION
        a, b = np.meshgrid(np.linspace(x0, x1, n), np.linspace(z0, z1, n))
        pts = np.column_stack([a.ravel(), b.ravel()])
        inside = np.array([robot.workspace.contains(x) for x in pts])
        labels = ("x [mm]", "z [mm]")
        where = "plane xOz"
        figsize = (11.0, 3.6)
        cyc = par2_pick_and_place(20.0, 1).trajectory
        path_xy = cyc.sample(np.linspace(0.0, cyc.duration, 400))[0]
    else:
        r, _, _ = DELTA_REGION if robot.name == "delta" else R4_CYLINDER
        z = reference_pose(robot)[2]
        a, b = np.meshgrid(np.linspace(-r, r, n), np.linspace(-r, r, n))
        pts = np.column_stack([a.ravel(), b.ravel(), np.full(a.size, z)])
        inside = (np.hypot(a.ravel(), b.ravel()) <= r + 1e-12) & (
            robot.workspace.conditioning_map(pts) >= robot.workspace.min_conditioning)
        labels = ("x [mm]", "y [mm]")
        where = f"z = {z * 1000:.0f} mm"
        figsize = (10.0, 4.2)
    fig, axes = plt.subplots(1, 2, figsize=figsize, constrained_layout=True)
    for ax, motors in zip(axes, ("locked", "free")):
        f = np.full(pts.shape[0], np.nan)
        f[inside] = first_mode_map(robot, tr, pts[inside], motors, moving_plate=motors == "free")
        F = f.reshape(a.shape)
        im = ax.pcolormesh(a * 1000, b * 1000, F, shading="auto", cmap="viridis")
        if np.nanmax(F) - np.nanmin(F) > 0.5:
            cs = ax.contour(a * 1000, b * 1000, F, levels=8, colors="w", linewidths=0.6)
            ax.clabel(cs, fmt="%.0f", fontsize=7)
        if path_xy is not None:
            ax.plot(path_xy[:, 0] * 1000, path_xy[:, 1] * 1000, "r-", lw=1.2, label="20 G cycle")
            ax.legend(loc="lower right", fontsize=7)
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        ax.set_aspect("equal")
        head = ("motors locked (stiff position loop)" if motors == "locked"
                else "motors free, first mode moving the plate")
        text = f"{head}, {where}\n{np.nanmin(F):.0f}-{np.nanmax(F):.0f} Hz"
        if motors == "free":
            m = modes(robot, tr, reference_pose(robot), "free", "none")
            internal = m.frequencies_hz[m.mechanism_share < 0.01]
            if internal.size:
                text += f" (internal motor mode {internal[0]:.0f} Hz left out)"
        ax.set_title(text, fontsize=9)
        fig.colorbar(im, ax=ax, label="first mode [Hz]", shrink=0.7 if path_xy is not None else 0.9)
    fig.suptitle(title or f"{robot.name}: k = {tr.stiffness:.3g} N.m/rad, J_m = {tr.motor_inertia:.3g} kg m$^2$",
                 fontsize=11)
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------
# Modes the model leaves out: estimates from the chosen parts
# ---------------------------------------------------------------------------


def plot_drive_frf(blocks, fit, mech, path):
    """The drive FRFs of a modal identification (``identification.modal``): per excited drive, the
    magnitude [rad/(N m)] and phase [deg] of H1 (torque -> its own encoder, the others under the hold's
    feedback), the coherence, and the fitted model's prediction of the same ratio (its response to the
    measured torques of every drive, over the drive's own torque, averaged over the realizations),
    with the fitted locked modes marked. Saved to ``path``; returns it."""
    import matplotlib.pyplot as plt

    from ...identification.modal import model_frf
    from .style import _save

    fig, axs = plt.subplots(3, 1, figsize=(7.5, 7.0), sharex=True, gridspec_kw={"height_ratios": [2, 1, 1]})
    seen = {}
    for bl in blocks:
        seen.setdefault(bl.drive, []).append(bl)
    for e, bls in seen.items():
        f = bls[0].f
        pred = np.mean([np.einsum("lj,lj->l", model_frf(mech, f, fit.k, fit.c, fit.Jm, fit.b)[:, e, :], b.U) / b.U[:, e]
                        for b in bls], axis=0)
        line, = axs[0].loglog(f, np.abs(bls[0].h1), lw=1.0, label=f"drive {e + 1}: H1")
        axs[0].loglog(f, np.abs(pred), "--", color=line.get_color(), lw=0.9, label=f"drive {e + 1}: fitted model")
        axs[1].semilogx(f, np.degrees(np.angle(bls[0].h1)), lw=1.0, color=line.get_color())
        axs[1].semilogx(f, np.degrees(np.angle(pred)), "--", lw=0.9, color=line.get_color())
        axs[2].semilogx(f, bls[0].coherence, lw=1.0, color=line.get_color())
    for ax in axs:
        for j, fn in enumerate(np.unique(np.round(fit.locked_hz, 6))):
            ax.axvline(fn, color="0.5", lw=0.6, ls=":", label="locked modes (fit)" if ax is axs[0] and j == 0 else None)
    axs[0].set_ylabel("|H| [rad/(N m)]")
    axs[1].set_ylabel("phase [deg]")
    axs[2].set_ylabel("coherence")
    axs[2].set_ylim(0.0, 1.05)
    axs[2].set_xlabel("frequency [Hz]")
    axs[0].legend(fontsize=7, ncol=2)
    axs[0].set_title(f"drive torque -> encoder: f_1 = {fit.first_mode_hz:.2f} Hz, zeta_1 = {fit.damping_ratio:.4f} "
                     f"(locked, fitted)")
    return _save(fig, path)
