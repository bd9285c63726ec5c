"""A scenario checked against itself: its supervisor's limits and its faults against the run it describes.

``resolve`` (schema.py) checks each table on its own; what needs the built scenario is here, run by
``pipeline.run`` once the reference is sampled and before any closed loop (``check_run``):

- **faults within the run**: a fault whose ``start_s`` is after the last control period of the run
  (settle hold + trajectory) would never act: it is refused, naming ``plant.faults[i].start_s``, the
  run's end and how it is made up;
- **the supervisor's limits hold the reference**: every sample the plant is asked to follow (the
  settle hold at the start point included: it is the first ``settle_time_s`` of the reference) must
  be inside

  - ``supervisor.joint_limits`` (default: the robot's ``joint_limits``): the joint reference q_d, and
    on an elastic plant also the motors' start angles theta_0 = q_d(0) + G(q_d(0)) / k, where the
    plant starts them (holding gravity through the springs; ``ElasticPar2Plant.reset``);
  - ``supervisor.workspace_box``: the Cartesian reference x_d, axis by axis;
  - ``supervisor.workspace_radius``: the horizontal distance of x_d from the box's vertical axis,
    through the centre of its x range and the centre of its y range;

  with the supervisor's own definitions (``control/supervisor.py``, ``_checks``: a value *at* a
  bound is inside, the radius is about ((x_lo + x_hi) / 2, (y_lo + y_hi) / 2)). A reference outside
  them would have the supervisor stop the run where it leaves them (at t = 0 for a box that does not
  hold the start point), so the scenario is refused instead, naming the key, the time, the point,
  the bound, and the reference's extent (with a box that holds it).

  Only the reference is checked, not the tracking error the controllers will add to it: a limit the
  reference touches is accepted (as the supervisor accepts a value at its bound), and a margin for
  the tracking error is the scenario's choice.

The error is a ``ScenarioError`` in the scenario's file (``<file>: <key>: expected ..., found ...``):
the CLI prints it as one ``error:`` line and exits 2, nothing written.
"""

from __future__ import annotations

import math

import numpy as np

from ..validation import Found
from .tables import ScenarioError

BOX_MARGIN_M = 0.05
"""[m] the margin of the box a refusal suggests around the reference's extent (the plate's tracking
error at the built-in scenarios' accelerations stays below a few mm; 50 mm is generous)."""
_AXES = "xyz"


def check_run(b, ref=None) -> None:
    """Check the built scenario ``b`` (``pipeline.Built``) against its reference ``ref`` (default
    ``b.reference()``): faults within the run, the supervisor's limits around the reference (see the
    module's docstring). Raises ScenarioError located in the scenario's file."""
    where = b.scenario.where
    try:
        check_faults_in_run(b)
        check_limits(b, b.reference() if ref is None else ref)
    except ScenarioError as e:
        raise e.located(where) from None


# -- faults ---------------------------------------------------------------------------------------

def check_faults_in_run(b) -> None:
    """Each fault starts within the run: at or before the last control period t_{N-1} = (N - 1) Ts."""
    Ts = b.Ts
    last = (b.n_steps - 1) * Ts
    for i, f in enumerate(b.resolved.faults):
        if f.start_s > last + 1e-6 * Ts:
            raise ScenarioError(
                f"plant.faults[{i}].start_s",
                f"a start within the run, 0 .. {last:.6g} s (the last control period: protocol.settle_time_s "
                f"{b.settle:g} s + the trajectory's {b.held.duration - b.settle:.6g} s; a fault after it never acts)",
                f.start_s)


# -- the supervisor's limits ------------------------------------------------------------------------

def _when(ref, k: int, settle: float) -> str:
    t = float(ref.t[k])
    if k == 0:
        return "the start point, at t = 0 s" + (f" (held for protocol.settle_time_s = {settle:g} s)" if settle > 0 else "")
    if t < settle - 1e-12:
        return f"the start point, held at t = {t:.6g} s (protocol.settle_time_s = {settle:g} s)"
    return f"t = {t:.6g} s"


def _point(x) -> str:
    return "(" + ", ".join(f"{v:.4f}" for v in x) + ") m"


def _extent(x) -> str:
    lo, hi = x.min(axis=0), x.max(axis=0)
    return ", ".join(f"{a} in [{l:.4f}, {h:.4f}]" for a, l, h in zip(_AXES, lo, hi)) + " m"


def suggested_box(x, margin: float = BOX_MARGIN_M) -> list[list[float]]:
    """The reference's extent grown by ``margin`` [m] on each side, rounded outwards to the mm: a
    ``workspace_box`` that holds it."""
    lo, hi = x.min(axis=0) - margin, x.max(axis=0) + margin
    return [[math.floor(l * 1e3) / 1e3, math.ceil(h * 1e3) / 1e3] for l, h in zip(lo, hi)]


def _first(bad: np.ndarray) -> int | None:
    """The first row of a (N,) or (N, m) mask with a True, None if none."""
    rows = bad if bad.ndim == 1 else bad.any(axis=1)
    idx = np.flatnonzero(rows)
    return int(idx[0]) if idx.size else None


def radius_about_box_axis(x, box) -> np.ndarray:
    """[m] the horizontal distance of each row of x (N, 3) from the vertical axis through the centre of
    the box's x range and the centre of its y range: what the supervisor compares with
    ``workspace_radius`` (``control/supervisor.py``, ``_checks``)."""
    (xlo, xhi), (ylo, yhi), _ = box
    x = np.atleast_2d(np.asarray(x, dtype=float))
    return np.hypot(x[:, 0] - 0.5 * (xlo + xhi), x[:, 1] - 0.5 * (ylo + yhi))


def elastic_start_angles(b, q0, x0=None) -> np.ndarray | None:
    """[rad] the motors' angles an elastic plant starts at, holding the start point (joint angles q0 [rad],
    plate position x0 [m], by default FK(q0)) against gravity through its springs: theta_0 = q0 + tau_hold / k
    (None for a rigid plant)."""
    params = b.resolved.plant_params
    if params is None or not hasattr(params, "resolve") or getattr(params, "is_rigid", True):
        return None
    robot = b.true_robot
    k = params.resolve(robot).stiffness
    if not math.isfinite(k):
        return None
    if b.family == "five_bar":
        hold = robot.gravity_torque(q0)
    else:
        from ..plant.delta_plant import delta_hold_torque

        hold = np.empty(robot.n_joints)
        x0 = robot.forward_kinematics(q0) if x0 is None else x0
        delta_hold_torque(robot.p, np.ascontiguousarray(x0, dtype=float), hold)
    return np.asarray(q0, dtype=float) + hold / k


def check_limits(b, ref) -> None:
    """The reference inside the supervisor's joint limits, workspace box and radius (module docstring);
    the earliest sample outside any of them is the one named."""
    lim = b.resolved.supervisor
    if lim is None:
        return
    table = b.scenario.supervisor
    settle = b.settle
    q, x = np.asarray(ref.q), np.asarray(ref.x)
    lo, hi = lim.joint_limits
    found = []  # (sample, order, error)
    jkey = "supervisor.joint_limits" if "joint_limits" in table else "robot.params.joint_limits"
    own = "" if "joint_limits" in table else "; the supervisor takes the robot's joint_limits unless [supervisor] sets its own"
    jwhat = f"joint limits that hold the whole joint reference (the supervisor stops the run where a joint leaves them{own})"
    span = f"the joint reference spans [{q.min():.4f}, {q.max():.4f}] rad"
    theta0 = elastic_start_angles(b, q[0], x[0])
    if theta0 is not None:
        bad = (theta0 < lo) | (theta0 > hi)
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            found.append((0, 0, ScenarioError(jkey, jwhat, Found(
                f"motor {j} starting at theta_0 = {theta0[j]:.6g} rad ({math.degrees(theta0[j]):.4g} deg), the arm's "
                f"{q[0, j]:.6g} rad plus the elastic transmission's twist holding gravity, outside "
                f"({lo:.6g}, {hi:.6g}) rad"), hint=span)))
    k = _first((q < lo) | (q > hi))
    if k is not None:
        j = int(np.flatnonzero((q[k] < lo) | (q[k] > hi))[0])
        found.append((k, 1, ScenarioError(jkey, jwhat, Found(
            f"joint {j}'s reference q = {q[k, j]:.6g} rad ({math.degrees(q[k, j]):.4g} deg) at {_when(ref, k, settle)}, "
            f"point {_point(x[k])}, outside ({lo:.6g}, {hi:.6g}) rad"), hint=span)))
    box = lim.workspace_box
    if box is not None and x.shape[1] == 3:
        blo = np.array([p[0] for p in box])
        bhi = np.array([p[1] for p in box])
        k = _first((x < blo) | (x > bhi))
        fix = f"the reference spans {_extent(x)}: e.g. workspace_box = {suggested_box(x)} holds it with " \
              f"{BOX_MARGIN_M * 1e3:g} mm to spare; or leave workspace_box and workspace_radius out (no Cartesian check)"
        if k is not None:
            c = int(np.flatnonzero((x[k] < blo) | (x[k] > bhi))[0])
            side = f"below {_AXES[c]}_low = {blo[c]:.6g}" if x[k, c] < blo[c] else f"above {_AXES[c]}_high = {bhi[c]:.6g}"
            found.append((k, 2, ScenarioError("supervisor.workspace_box", "a box that holds the whole Cartesian "
                          "reference (the supervisor stops the run where the plate's estimate leaves it)", Found(
                              f"the reference at {_when(ref, k, settle)}, point {_point(x[k])}, outside it: "
                              f"{_AXES[c]} = {x[k, c]:.6g} m {side} m"), hint=fix)))
        r = lim.workspace_radius
        if r > 0:
            rho = radius_about_box_axis(x, box)
            k = _first(rho > r)
            if k is not None:
                (xlo, xhi), (ylo, yhi), _ = box
                cx, cy = 0.5 * (xlo + xhi), 0.5 * (ylo + yhi)
                found.append((k, 3, ScenarioError("supervisor.workspace_radius", "a radius that holds the whole "
                              "Cartesian reference (the supervisor stops the run where the plate's estimate is farther "
                              "from the box's vertical axis)", Found(
                                  f"the reference at {_when(ref, k, settle)}, point {_point(x[k])}, {rho[k]:.6g} m from "
                                  f"the axis through (x, y) = ({cx:.6g}, {cy:.6g}) m (the centre of the box's x and y "
                                  f"ranges), beyond workspace_radius = {r:.6g} m"),
                              hint=f"the reference reaches {rho.max():.4f} m from that axis; {fix}")))
    if found:
        raise min(found, key=lambda f: f[:2])[2]


def check_torque_limit(supervisor, actuator) -> None:
    """``supervisor.torque_limit`` not above the drives' ``plant.actuator.torque_limit`` [N.m]: the drives
    clip there, so a larger supervisor limit is one the supervisor never enforces."""
    if supervisor.torque_limit > actuator.torque_limit:
        raise ScenarioError("supervisor.torque_limit", f"a limit <= the drives' plant.actuator.torque_limit = "
                            f"{actuator.torque_limit:g} N.m (the drives clip there: a supervisor limit above it is never "
                            "enforced; leave it out to take the drives')", supervisor.torque_limit)
