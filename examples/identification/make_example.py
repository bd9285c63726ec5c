"""Write r4-log.csv: a small R4 log as a real robot's controller would record it (issue 19's example file).

r4-30g's pick-and-place (2 cycles, 1 s) under the dual-space adaptive controller on the rigid plant
(``pkmlab.studies.identification.rigid_scenario``), the encoders (2^20 counts/rev) in degrees, the drive
torques plus 0.3 N.m of white noise (seed 0) in N.m, one row every 0.5 ms (every 5th control period of the
10 kHz loop, to keep the file small). Deterministic: running it again writes the same bytes.

    python examples/identification/make_example.py
    pkmlab identify dynamics examples/identification/r4-log.csv --robot r4 \\
        --columns "time=time_s,q=enc*_deg,tau=torque*_Nm" --angle-unit deg --out runs/r4-identified
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pkmlab.studies import pipeline as P
from pkmlab.studies.identification import log_columns, rigid_scenario

EVERY = 5
"""Keep every 5th control period: a 2 kHz log."""


def main(path: Path = Path(__file__).with_name("r4-log.csv")) -> Path:
    b = P.build(rigid_scenario("r4-30g", "dual_space_adaptive"))
    cols = log_columns(P.closed_loop(b, b.resolved.controllers[0]), tau_noise=0.3, seed=0)
    n = (len(cols) - 1) // 2
    rows = [cols["t"][::EVERY]]
    rows += [np.degrees(cols[f"q_meas_{j}"][::EVERY]) for j in range(1, n + 1)]
    rows += [cols[f"tau_applied_{j}"][::EVERY] for j in range(1, n + 1)]
    joints = range(1, n + 1)
    header = ",".join(["time_s"] + [f"enc{j}_deg" for j in joints] + [f"torque{j}_Nm" for j in joints])
    # 1e-6 deg is below the encoders' count (360 / 2^20 = 3.4e-4 deg); 1e-4 N.m below the noise
    fmt = ["%.4f"] + ["%.6f"] * n + ["%.4f"] * n
    np.savetxt(path, np.column_stack(rows), fmt=fmt, delimiter=",", header=header, comments="")
    assert math.isclose(cols["t"][EVERY] - cols["t"][0], EVERY * b.Ts)
    return path


if __name__ == "__main__":
    print(f"wrote {main()}")
