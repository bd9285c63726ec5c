"""From identified base parameters back to a robot: its standard parameters and its [robot] table.

The data determine the base parameters beta_b = beta[independent] + K beta[dependent] only
(``base.BaseParameters``). A robot needs every standard parameter, so the dependent ones (those a
base parameter regroups: the arm inertia I_arm of R4's "I_act + I_arm", the forearm mass of the lumped
model) keep the nominal robot's values, and each independent one takes what is left:

    beta[independent] = beta_b - K beta_nom[dependent]

(an exact solution of the base equation: the identified robot's dynamics are the identified ones).
Then the robot's parameter fields (``robot_params``):

* Delta family: ``plate_mass`` = M_p - the nominal ``plate_extra_mass`` (M_p is every mass moving
  with the plate: plate, extra hardware, payload; the payload is identified with the plate and its
  field set to 0); ``actuator_inertia`` = I_act, ``arm_inertia`` = I_arm, ``arm_mass`` = mr_a /
  (c_a L) (c_a kept nominal: only the product c_a M_arm L is seen), ``forearm_mass`` = M_f;
* PAR2: ``plate_mass`` = M_p, ``drive_inertia``, ``arm_inertia``, ``arm_mass``, ``rod_mass``;
* both: the robots' models have one viscous and one Coulomb friction for every motor: the mean of
  the per-motor estimates (each in the notes);
* a standard value below 0 (a poorly excited parameter under noise, or a model error: the rigid model
  on an elastic robot) keeps the nominal value, and the note says so: the parameters must be physical
  (``--method bounded`` keeps the base parameters >= 0 in the first place).

The geometry, g, v_s and the joint limits are the nominal robot's (identification assumes them).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .base import BaseParameters
from .regressor import IdentificationError, _is_delta, standard_parameters

DELTA_FIELDS = {"M_p": "plate_mass", "I_act": "actuator_inertia", "mr_a": "arm_mass", "M_f": "forearm_mass",
                "I_arm": "arm_inertia"}
PAR2_FIELDS = {"M_p": "plate_mass", "I_drv": "drive_inertia", "mr_a": "arm_mass", "M_f": "rod_mass",
               "I_a": "arm_inertia"}


def standard_of_base(robot, bp: BaseParameters, beta_b) -> tuple[np.ndarray, list[str]]:
    """(beta (p,), the names of the standard parameters kept nominal): the standard vector of the
    nominal ``robot`` whose base parameters are ``beta_b`` (module docstring)."""
    beta_nom = standard_parameters(robot)[0]
    beta = beta_nom.copy()
    beta[bp.independent] = np.asarray(beta_b, dtype=float) - bp.K @ beta_nom[bp.dependent]
    return beta, [bp.standard_names[j] for j in bp.dependent]


def params_of_standard(robot, values: dict, keep_extra: bool = True):
    """``robot``'s parameters with the standard parameters ``values`` (name -> value; the per-motor
    frictions averaged, module docstring); ``keep_extra``: the Delta plate's nominal extra mass is kept
    (the plate takes the rest of M_p) rather than set to 0 (the plate takes all of it)."""
    pr = robot.params
    fv = float(np.mean([v for k, v in values.items() if k.startswith("f_v")]))
    fc = float(np.mean([v for k, v in values.items() if k.startswith("f_c")]))
    ca = pr.arm_com_ratio if pr.arm_com_ratio > 0 else 0.5
    common = dict(arm_com_ratio=ca, arm_mass=values["mr_a"] / (ca * pr.arm_length), viscous_friction=fv,
                  dry_friction=fc, payload_mass=0.0)
    if _is_delta(robot):
        extra = pr.plate_extra_mass if keep_extra and values["M_p"] >= pr.plate_extra_mass else 0.0
        return pr.replace(plate_mass=values["M_p"] - extra, plate_extra_mass=extra, actuator_inertia=values["I_act"],
                          arm_inertia=values["I_arm"], forearm_mass=values["M_f"], **common)
    return pr.replace(plate_mass=values["M_p"], drive_inertia=values["I_drv"], arm_inertia=values["I_a"],
                      rod_mass=values["M_f"], **common)


def robot_params(robot, bp: BaseParameters, beta_b) -> tuple[object, dict[str, str]]:
    """(the identified robot's parameters, a note per parameter field: how it was set)."""
    beta, nominal = standard_of_base(robot, bp, beta_b)
    names = bp.standard_names
    fields = DELTA_FIELDS if _is_delta(robot) else PAR2_FIELDS
    raw = dict(zip(names, (float(v) for v in beta)))
    nominal_values = dict(zip(names, standard_parameters(robot)[0]))
    values = {nm: v if v >= 0 else float(nominal_values[nm]) for nm, v in raw.items()}
    clipped = {nm: v for nm, v in raw.items() if v < 0}
    extra = {"arm_mass": " / (c_a L), arm_com_ratio nominal"}
    if _is_delta(robot):
        extra["plate_mass"] = ", minus the nominal plate_extra_mass; the payload with the plate"
    notes: dict[str, str] = {}
    for nm in names:
        f = _field(nm, fields)
        if f in notes:
            continue
        if nm.startswith(("f_v", "f_c")):
            per = [k for k in names if k[:3] == nm[:3]]
            notes[f] = "identified: the mean of the motors' " + ", ".join(f"{values[k]:.4g}" for k in per)
            neg = [k for k in per if k in clipped]
            if neg:
                notes[f] += (f" ({', '.join(f'{k} = {clipped[k]:.3g}' for k in neg)} < 0: the nominal value taken; "
                             "poorly excited or a model error)")
        elif nm in clipped:
            notes[f] = (f"nominal: {nm} came out {clipped[nm]:.4g} < 0 (poorly excited, or a model error): the "
                        "nominal value kept")
        elif nm in nominal:
            notes[f] = f"nominal: {nm} is not identifiable on its own (regrouped into another base parameter)"
        else:
            notes[f] = f"identified ({nm})" + extra.get(f, "")
    return params_of_standard(robot, values), notes


def _field(name: str, fields: dict) -> str:
    if name.startswith("f_v"):
        return "viscous_friction"
    if name.startswith("f_c"):
        return "dry_friction"
    return fields[name]


def check_physical(est, source: str, k: float = 3.0) -> None:
    """Refuse an estimate whose plate mass or joint inertia (the first two base parameters: M_p or M_p +
    ..., I_act + ...) is negative beyond ``k`` sigma: the data were explained by a robot that cannot exist
    (another geometry that still closes, or another robot's log). Noise alone gives a negative value
    within a few sigma only (a poorly excited one: the bounded estimator is for that)."""
    for j in range(min(2, len(est.beta))):
        if est.beta[j] < -k * est.sigma[j]:
            raise IdentificationError(f"{source}: the identified {est.names[j]} is {est.beta[j]:.4g}, a negative mass "
                                      f"or inertia ({abs(est.beta[j]) / est.sigma[j]:.0f} sigma below 0): the robot's "
                                      "geometry does not match the log (or the log is another robot's)")


def robot_table(robot, params, name: str) -> dict:
    """A [robot] table (``family``, ``name``, every field in ``params``) as a scenario or robot file takes it."""
    out = {}
    for f in dataclasses.fields(params):
        v = getattr(params, f.name)
        if v is None:
            continue
        out[f.name] = [float(x) if isinstance(x, float) else x for x in v] if isinstance(v, tuple) else v
    return {"family": "delta" if _is_delta(robot) else "five_bar", "name": name, "params": out}


__all__ = ["standard_of_base", "params_of_standard", "robot_params", "check_physical", "robot_table"]
