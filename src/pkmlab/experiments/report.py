"""report.md: the paper's figures beside ours."""

from __future__ import annotations

import math


def _rng(v) -> str:
    return f"[{v[0]:+.2f}, {v[1]:+.2f}]"


def par2_section(metrics: dict, paper: dict, info: dict, study: list[dict], gains: list, figs: dict, prefix: str = "") -> str:
    pd, dm = metrics["pd"], metrics["dual_mode"]
    ppd, pdm = paper["pd"], paper["dual_mode"]
    L = []
    L.append("## par2-20g: PAR2, 2D pick-and-place at 20 G (Table III, Figs 8-10)\n")
    L.append(
        f"Reference: {info['duration_s']:.2f} s, stroke {info['stroke_m'] * 1000:.0f} mm, lift {info['lift_m'] * 1000:.0f} mm, "
        f"peak acceleration on the control samples {info['peak_acceleration_g_on_samples']:.2f} G, joints swing "
        f"{info['joint_swing_deg'][0]:.1f}-{info['joint_swing_deg'][1]:.1f} deg (paper: about 20-60 deg).\n"
    )
    L.append("| Performance | PD (paper) | PD (pkmlab) | Dual Mode (paper) | Dual Mode (pkmlab) |")
    L.append("|---|---|---|---|---|")
    L.append(f"| Error peaks [deg] | {_rng(ppd['error_peaks_deg'])} | {_rng(pd['error_peaks_deg'])} | {_rng(pdm['error_peaks_deg'])} | {_rng(dm['error_peaks_deg'])} |")
    L.append(f"| Stop-point errors [deg] | {_rng(ppd['stop_point_errors_deg'])} | {_rng(pd['stop_point_errors_deg'])} | {_rng(pdm['stop_point_errors_deg'])} | {_rng(dm['stop_point_errors_deg'])} |")
    L.append(f"| RMSE [deg] | - | {pd['rmse_deg']:.3f} | - | {dm['rmse_deg']:.3f} |")
    L.append(f"| Torque peak [N.m] (limit {paper['torque_limit_nm']}) | ~200-400 (Fig. 10) | {pd['torque_peak_nm']:.0f} | ~200-400 | {dm['torque_peak_nm']:.0f} |")
    L.append(f"| Saturated | no | {'yes' if pd['saturated'] else 'no'} | no | {'yes' if dm['saturated'] else 'no'} |")
    L.append(f"| Achieved peak plate acceleration [G] | 20 | {pd['peak_acceleration_g']:.2f} | 20 | {dm['peak_acceleration_g']:.2f} |")
    L.append(f"| RMS velocity error of the HGO [rad/s] | - | {pd['velocity_rms_error_rad_s']:.3f} | - | {dm['velocity_rms_error_rad_s']:.3f} |")
    rpd = ppd["stop_point_errors_deg"][1] - ppd["stop_point_errors_deg"][0]
    rdm = pdm["stop_point_errors_deg"][1] - pdm["stop_point_errors_deg"][0]
    opd = pd["stop_point_errors_deg"][1] - pd["stop_point_errors_deg"][0]
    odm = dm["stop_point_errors_deg"][1] - dm["stop_point_errors_deg"][0]
    L.append("")
    L.append(
        f"Stop-point error range, Dual Mode / PD: paper {rdm / rpd:.2f}, pkmlab {odm / opd:.2f}. "
        f"Peak error magnitude, Dual Mode / PD: paper {max(map(abs, pdm['error_peaks_deg'])) / max(map(abs, ppd['error_peaks_deg'])):.2f}, "
        f"pkmlab {max(map(abs, dm['error_peaks_deg'])) / max(map(abs, pd['error_peaks_deg'])):.2f}.\n"
    )
    L.append(f"![Fig. 8: tracking]({prefix}{figs['tracking']})\n")
    L.append(f"![Fig. 9: errors]({prefix}{figs['errors']})\n")
    L.append(f"![Fig. 10: torques]({prefix}{figs['torques']})\n")
    L.append(f"![Dual Mode adaptive parameters]({prefix}{figs['adaptation']})\n")
    L.append("### Gains: the paper's Table II beside ours\n")
    L.append("The paper's gains come without units; ours are SI and tuned for the pkmlab PAR2 model "
             "(PD and the Dual Mode's K s share one linear feedback: w = 100 rad/s, zeta = 1 on the "
             "controllers' nominal inertia 0.25 kg m^2).\n")
    L.append("| Parameter | Paper (Table II) | pkmlab |")
    L.append("|---|---|---|")
    for row in gains:
        L.append(f"| {row[0]} | {row[1]} | {row[2]} |")
    L.append("")
    L.append("### Velocity estimation: high-gain observer vs backward difference\n")
    L.append("The Dual Mode controller on the same 20 G run with each estimator, across encoder resolutions "
             "(RMS velocity error against the plant's true velocity). Not tuned per resolution.\n")
    L.append("| counts/rev | HGO vel. RMS [rad/s] | BD vel. RMS [rad/s] | DM RMSE, HGO [deg] | DM RMSE, BD [deg] | DM stop errors, HGO | DM stop errors, BD | better velocity | better tracking |")
    L.append("|---|---|---|---|---|---|---|---|---|")
    cprs = sorted({r["counts_per_rev"] for r in study})
    for c in cprs:
        h = next(r for r in study if r["counts_per_rev"] == c and r["estimator"] == "hgo")
        b = next(r for r in study if r["counts_per_rev"] == c and r["estimator"] == "backward_difference")
        bv = "HGO" if h["velocity_rms_error"] < b["velocity_rms_error"] else "BD"
        bt = "HGO" if h["dual_mode_rmse_deg"] < b["dual_mode_rmse_deg"] else "BD"
        L.append(f"| 2^{int(round(math.log2(c)))} | {h['velocity_rms_error']:.3f} | {b['velocity_rms_error']:.3f} | "
                 f"{h['dual_mode_rmse_deg']:.3f} | {b['dual_mode_rmse_deg']:.3f} | {_rng(h['dual_mode_stop_point_errors_deg'])} | "
                 f"{_rng(b['dual_mode_stop_point_errors_deg'])} | {bv} | {bt} |")
    L.append("")
    L.append(f"![velocity estimates]({prefix}{figs['velocity']})\n")
    L.append(f"![estimators vs encoder resolution]({prefix}{figs['estimators']})\n")
    return "\n".join(L)


HEADER = """# pkmlab: reproduction of Chemori, Sartori Natal, Pierrot (2013)

Simulated robots, not the real prototypes: the paper gives no geometry and no PAR2 dynamic
parameters, so pkmlab's are chosen (see the README, "What is modelled and what was chosen").
The comparison that should carry over is qualitative: which controller wins, and by how much
relative to the other; absolute figures depend on the chosen robot.
"""
