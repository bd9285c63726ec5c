"""The sentences of report.md that explain a table or a run: the section headings and the robot's
title (``heading``, ``_title``, ``_not_the_papers``) with the controllers' labels (``NAMES``), which
error is which (``JOINT_ERRORS_NOTE``, ``ERRORS_NOTE``), why absolute errors are not the paper's
(``NOT_COMPARABLE``, ``NOT_COMPARABLE_ELASTIC``), the reference (``_reference_line``), where the
gains come from (``feedback_note``, ``auto_note``, ``_delta_note``), what a ratio and the adaptive
estimates say (``_beats``, ``_unmeasured``, ``_bound_note``, ``_estimate_sentences``), and the 100 G
run's verdict (``verdict_100g``).
"""

from __future__ import annotations

import math

from ..analysis.comparison import finite, is_papers_robot
from .tables import _measured, _peak, _pct, _theta_stats


# -- headings, titles and the controllers' labels --------------------------------------------------


FF, FF_RT, AD, AD_PG, PD = (
    "dual_space_ff", "dual_space_ff_retuned", "dual_space_adaptive", "dual_space_adaptive_paper_gains", "pd",
)
NAMES = {FF: "FF", FF_RT: "FF retuned", AD: "Adaptive", AD_PG: "Adaptive, paper gains", PD: "Joint PD"}


def heading(name: str, title: str, acc: float, payload_kg: float | None, table: str | None, figs) -> str:
    """'## name: title at 25 G with a 300 g payload (Table IV, Figs 12-14)', from the values run."""
    pay = "" if payload_kg is None else (f" with a {payload_kg * 1000:.0f} g payload" if payload_kg > 0 else " without payload")
    refs = ([f"Table {table}"] if table else []) + ([f"Figs {figs[0]}-{figs[-1]}"] if figs else [])
    at = "" if title.rstrip().endswith(f"at {acc:g} G") else f" at {acc:g} G"  # a title that says it already
    return f"## {name}: {title}{at}{pay}" + (f" ({', '.join(refs)})" if refs else "") + "\n"


def _not_the_papers(result) -> bool:
    """The scenario names a paper entry but runs another robot (a user's copy of a built-in scenario):
    its heading is the robot's own, without the paper's title, table and figures."""
    key = result.scenario.comparison.paper
    return bool(key) and not is_papers_robot(result, key)


def _title(result, default: str) -> str:
    if _not_the_papers(result):
        return f"robot {result.resolved.robot_name} (not the paper's robot: no paper values)"
    return result.scenario.comparison.title or default


# -- which error is which, and what compares with the paper ----------------------------------------


JOINT_ERRORS_NOTE = (
    "Errors twice: from the encoders, q_d - q_meas (the rows without \"true\": what the robot reports, and most "
    "likely what the paper's Table III shows; the paper's columns and the ratios compare with these), and true, "
    "q_d - q_true (the arm angles). On a rigid robot the two agree to an encoder count; on an elastic one the "
    "encoders read the motors, and the two differ by the transmissions' twist."
)
"""The line over a joint-space (PAR2) metrics table: which error is which (``metrics`` module docstring)."""


NOT_COMPARABLE = (
    "Absolute errors are not comparable with the paper's: pkmlab's R4 is a rigid simulated robot "
    "(no structural modes, no joint play, an exact model structure, a stiffer feedback), so its "
    "errors come out much smaller than those measured on the real prototype{ratios}. The comparison "
    "that should carry over is the relative one: which controller wins, and by what ratio."
)
NOT_COMPARABLE_ELASTIC = (
    "Absolute errors: pkmlab's R4 here has elastic transmissions, friction and cogging at its motors and a "
    "PID bandwidth fitted jointly on the training half of the paper's evidence: Table IV and the two best "
    "K_ffc (`pkmlab calibrate r4`, docs/prediction.md §8){ratios}. Table V and the 100 G run are "
    "predictions. The fitted robot's errors are X-Y-heavy where the paper's Table IV is Z-heavy, a "
    "mechanism it lacks: see the prediction table for how far each row lands. The relative comparison, "
    "which controller wins and by what ratio, is the one the paper makes."
)
ERRORS_NOTE = (
    "Errors twice: from the encoders, x_d - FK(encoder angles) (the rows without \"true plate\": what the "
    "robot reports, and most likely what the paper's tables show; the paper's columns and every ratio "
    "compare with these), and true, x_d - x_true (the simulated plate itself). On a rigid robot the two "
    "agree to an encoder count through the FK; on an elastic one the encoders read the motors, and the two "
    "differ by the transmissions' twist."
)
"""The line over every Delta-family metrics table: which error is which (``metrics`` module docstring)."""


def _reference_line(info: dict, n_cycles: int | None = None, extra: str = "") -> str:
    xr, yr, zr = (info[f"{a}_range_m"] for a in "xyz")
    cyc = f"{n_cycles} cycle{'s' if n_cycles != 1 else ''}, " if n_cycles else ""
    ct = f"cycle time {info['cycle_time_s']:.3f} s, " if "cycle_time_s" in info else ""
    return (
        f"Reference: {cyc}{ct}{info['duration_s']:.3f} s of trajectory after a {info['settle_time_s']:.1f} s hold "
        f"at the start point; peak acceleration on the control samples {info['peak_acceleration_g_on_samples']:.2f} G; "
        f"X {xr[0] * 1000:+.0f} to {xr[1] * 1000:+.0f} mm, Y {yr[0] * 1000:+.0f} to {yr[1] * 1000:+.0f} mm, "
        f"Z {zr[0] * 1000:.0f} to {zr[1] * 1000:.0f} mm; joints swing {info['joint_swing_deg'][0]:.1f} to "
        f"{info['joint_swing_deg'][1]:.1f} deg.{extra}\n"
    )


# -- where the gains come from ---------------------------------------------------------------------


def feedback_note(result, rl: dict) -> str:
    """The linear feedback of PAR2's PD and Dual Mode as bandwidths on the Dual Mode model's nominal
    inertia I (PD: w = sqrt(k_p / I), zeta = k_d / (2 sqrt(k_p I)); Dual Mode: w = sqrt(K lambda / I),
    as in ``control.gain_placement.gains_at_bandwidth``)."""
    g, p = result.runs[rl["dual_mode"]].gains, result.runs[rl["pd"]].gains
    rc = next(c for c in result.resolved.controllers if c.name == rl["dual_mode"])
    rcs = [next(c for c in result.resolved.controllers if c.name == rl[k]) for k in ("pd", "dual_mode")]
    name = result.resolved.robot_name
    if any(c.auto.get("w_rad_s") for c in rcs):  # "auto": placed by the margins design on this robot
        rest = "" if all(c.auto.get("w_rad_s") for c in rcs) else "; the other: the scenario's"
        return auto_note(result, name) + rest
    inertia = rc.model.motor_inertia + rc.model.arm_inertia
    w_pd, w_dm = math.sqrt(p.kp / inertia), math.sqrt(g.K * g.lam / inertia)
    bands = (f"on the nominal inertia {inertia:g} kg m^2: PD w = {w_pd:.1f} rad/s, zeta = "
             f"{p.kd / (2.0 * math.sqrt(p.kp * inertia)):.2f}; Dual Mode w = {w_dm:.1f} rad/s")
    if _builtin_gains(result.scenario):
        return (bands + "; the built-in scenario places each at the largest bandwidth meeting 6 dB / 30 deg on its "
                "elastic robot, docs/prediction.md")
    return f"placed by the scenario for the robot {name} ({bands}; not placed by pkmlab: `gains = \"auto\"` would)"


def _builtin_gains(sc) -> bool:
    """Whether ``sc`` runs a built-in scenario's robot and controllers as that scenario has them (any
    trajectory, plant or protocol change aside, e.g. its rigid twin or ``--set trajectory.cycles=1``)."""
    from ..scenarios import Scenario, builtin_names
    from ..studies.pipeline import RIGID_SUFFIX

    name = sc.name[:-len(RIGID_SUFFIX)] if sc.name.endswith(RIGID_SUFFIX) else sc.name
    if name not in builtin_names():
        return False
    b = Scenario.builtin(name)
    return sc.robot == b.robot and sc.controllers == b.controllers


def auto_note(result, robot: str = "") -> str:
    """Where the "auto" gains of a run come from, with the margins they were placed at: "placed by the
    margins design on this robot[, ``robot``] (elastic plant; >= 6 dB / 30 deg): pd w = .. rad/s, GM x dB /
    PM y deg at the nominal pose, .. at the worst; ..." ('' if none is "auto")."""
    parts = []
    for rc in result.resolved.controllers:
        a = rc.auto
        if not a.get("w_rad_s"):
            continue
        n, wst = a["nominal"], a["worst"]
        parts.append(f"{rc.name} w = {a['w_rad_s']:.1f} rad/s, GM {n['gm_db']:.1f} dB / PM {n['pm_deg']:.1f} deg at "
                     f"the nominal pose, {wst['gm_db']:.1f} dB / {wst['pm_deg']:.1f} deg at the worst")
    if not parts:
        return ""
    plant = next(rc.auto["plant_model"] for rc in result.resolved.controllers if rc.auto.get("w_rad_s"))
    return (f"placed by the margins design on this robot{', ' + robot if robot else ''} ({plant} plant; >= 6 dB / "
            "30 deg): " + "; ".join(parts))


def _delta_note(result, exp) -> str | None:
    """The line under the reference of a Delta-family section without paper values: None (the nominal
    Delta's text) for the built-in Delta run with its model's M_tot as K_ffc, else what the scenario gives."""
    sc, params = result.scenario, result.resolved.robot_params
    k_ffc = exp.ff.k_ffc if exp.ff is not None else None
    if sc.robot.preset == "delta" and not sc.robot.params and k_ffc is not None \
            and math.isclose(k_ffc, params.moving_mass, rel_tol=1e-9):
        return None
    if not sc.robot.preset:
        what = "given in the scenario"
    elif sc.robot.params:  # a preset with parameters of the scenario's: not the built-in robot
        what = f"the {sc.robot.preset} preset with {', '.join(sorted(sc.robot.params))} changed"
    else:
        what = "the built-in " + sc.robot.preset
    ff = "" if k_ffc is None else f"; the feedforward's K_ffc = {k_ffc:.3f} kg (the model's M_tot = {params.moving_mass:.3f} kg)"
    note = auto_note(result)
    rest = "" if all(rc.auto.get("w_rad_s") for rc in result.resolved.controllers) else " (the others: the scenario's)"
    return (f"Robot {result.resolved.robot_name} ({what}, {params.n_legs} legs), controllers with "
            + (f"gains {note}{rest}" if note else "the scenario's gains")
            + f"{ff}. No paper values to compare with.")


# -- what the ratios and the estimates say ---------------------------------------------------------


def _bound_note(v: float, bounds) -> str:
    a, b = bounds
    tol = 0.01 * (b - a)
    if v <= a + tol:
        return f" (at the lower bound {a:.4g})"
    if v >= b - tol:
        return f" (at the upper bound {b:.4g})"
    return ""


def _beats(r: float) -> str:
    """What a ratio (this RMSE / the other's) says, in words."""
    if abs(r - 1.0) < 0.005:
        return f"matches it (ratio {r:.3f}, within 0.5 %)"
    if r < 1.0:
        return f"beats it by {100.0 * (1.0 - r):.0f} %"
    return f"does not beat it: {100.0 * (r - 1.0):.0f} % worse"


def _unmeasured(label: str, met: dict, keys, names: dict | None = None) -> str:
    """The sentence for a ratio that cannot be taken: which runs did not finish."""
    names = {**NAMES, **(names or {})}
    stopped = [names.get(k, k) for k in keys if not _measured(met.get(k))]
    return f"- {label}: not compared ({', '.join(stopped)} did not finish)."


def _estimate_sentences(result: dict, labels, bounds, names: dict | None = None) -> list[str]:
    names = {**NAMES, **(names or {})}
    tr = result["truth"]
    m_eff, i_eff = tr["m_tot_effective_kg"], tr["i_tot_effective_kgm2"]
    out = []
    for label in labels:
        th = _theta_stats(result, label)
        if th is None:
            continue
        m_end, m_mean, i_end = float(th["end"][0]), float(th["mean"][0]), float(th["end"][1])
        out.append(
            f"{names[label]}: M_hat ends at {m_end:.3f} kg{_bound_note(m_end, bounds[0])}, {_pct(m_end, m_eff)} from the "
            f"plant's effective {m_eff:.3f} kg (mean over the trajectory {m_mean:.3f} kg, {_pct(m_mean, m_eff)}); "
            f"I_hat ends at {i_end:.5f} kg m^2{_bound_note(i_end, bounds[1])}, {_pct(i_end, i_eff)} from the effective "
            f"{i_eff:.5f} kg m^2."
        )
    return out


# -- the 100 G run's verdict -----------------------------------------------------------------------


TRACKING_TOLERANCE = 0.10
"""A vertical oscillation is tracked when the plate's peak acceleration is within this fraction of the
one asked and its Z error peaks (encoders and true plate) within this fraction of the amplitude."""


ENCODER_G_BAND = (0.95, 1.10)
"""The 100 G claim as the encoders see it (Fig. 19: "the Cartesian acceleration" reaching 100 G, most
likely FK of the encoders differentiated, paper-notes section 2): the encoder-side peak within
-5 % / +10 % of the G asked."""
TRUE_G_MAX = 1.15
"""... and the true plate, which no figure of the paper shows, at most 15 % above it."""


def verdict_100g(m: dict, g: float, lim: float, amplitude_m: float, g_paper: float, same_case: bool) -> str:
    """Whether the run does what the paper's 100 G claim says (127 N.m motors drive the plate at 100 G),
    judged on what the paper's figures show and on the plate itself:

    - acceleration: the encoder-side peak (``peak_acceleration_encoder_g``, Fig. 19's) within
      ``ENCODER_G_BAND`` of ``g``, and the true plate's peak at most ``TRUE_G_MAX`` x ``g``;
    - tracking: the Z error from the encoders (Fig. 18's, on its 10 cm scale) within
      ``TRACKING_TOLERANCE`` of the amplitude [m] (5 mm of 50); the true plate's error is given
      beside it, not judged (no figure shows it);
    - torque: no saturation.

    Not the torque alone: a plate that overshoots to 146 G with a 30 mm error on a 50 mm sine has not
    tracked 100 G."""
    if not m.get("finished", True) or not finite(m.get("peak_acceleration_g")):
        return (f"the run did not finish ({m.get('result', 'stopped')}): nothing to conclude on the {g:g} G "
                "trajectory.")
    got = m["peak_acceleration_g"]
    enc = m.get("peak_acceleration_encoder_g")
    enc_known = finite(enc)
    enc_g = enc if enc_known else got
    z_enc = _peak(m["error_peaks_z_mm"]) * 1e-3
    z_true = _peak(m["error_peaks_z_true_mm"]) * 1e-3 if m.get("error_peaks_z_true_mm") else z_enc
    lo, hi = ENCODER_G_BAND
    acc_ok = lo <= enc_g / g <= hi and got <= TRUE_G_MAX * g
    track_ok = z_enc <= TRACKING_TOLERANCE * amplitude_m
    torque_ok = not m["saturated"]
    amp = amplitude_m * 1e3
    seen = (f"as the encoders see it {enc_g:.1f} G ({_pct(enc_g, g)}; {'within' if lo <= enc_g / g <= hi else 'outside'} "
            f"{100 * (lo - 1):+.0f} / {100 * (hi - 1):+.0f} %)" if enc_known else
            "as the encoders see it: not measured (the true plate's peak stands in)")
    parts = [
        f"acceleration: {seen}, the true plate {got:.1f} G ({'at most' if got <= TRUE_G_MAX * g else 'above'} "
        f"{TRUE_G_MAX * g:g} G), for the {g:g} G asked",
        f"tracking: the Z error peaks at {1e3 * z_enc:.1f} mm from the encoders ({100 * z_enc / amplitude_m:.0f} % of "
        f"the +-{amp:.1f} mm oscillation; {'within' if track_ok else 'above'} {100 * TRACKING_TOLERANCE:.0f} %) and at "
        f"{1e3 * z_true:.1f} mm at the true plate",
        f"torque: peak {m['torque_peak_nm']:.1f} N.m against {lim:g} N.m, {'no saturation' if torque_ok else 'saturated'}",
    ]
    held = acc_ok and track_ok and torque_ok
    failed = [w for w, ok in (("acceleration", acc_ok), ("tracking", track_ok), ("torque", torque_ok)) if not ok]
    if same_case:
        concl = ("the paper's claim that 127 N.m motors drive the plate at 100 G holds for pkmlab's R4 model" if held
                 else f"the paper's claim that 127 N.m motors drive the plate at 100 G does not hold for pkmlab's R4 "
                      f"model: {' and '.join(failed)} fail{'s' if len(failed) == 1 else ''}")
    else:
        concl = (f"this run is not the paper's case of {g_paper:g} G with 127 N.m motors: no conclusion on the "
                 f"paper's claim; the {g:g} G trajectory is {'tracked' if held else 'not tracked'}")
    return "on three counts: " + "; ".join(parts) + f". So {concl} (the paper gives no error figure for this run)."
