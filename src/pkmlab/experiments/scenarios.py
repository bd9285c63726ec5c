"""The scenarios `pkmlab run` knows, one entry each: what it reproduces and how to run it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class Scenario:
    name: str
    robot: str
    reproduces: str
    description: str
    run: Callable  # run(out_dir: Path, progress, **overrides) -> {"metrics", "section", "figures"}
    n_runs: int  # closed-loop runs it performs (for the progress bar)


def _par2_20g(out_dir, progress, **overrides):
    from .outputs import run_par2_20g

    return run_par2_20g(out_dir, progress, **overrides)


def _r4_20g_payload(out_dir, progress, **overrides):
    from .outputs import run_r4_20g_payload

    return run_r4_20g_payload(out_dir, progress, **overrides)


def _r4_30g(out_dir, progress, **overrides):
    from .outputs import run_r4_30g

    return run_r4_30g(out_dir, progress, **overrides)


def _r4_100g(out_dir, progress, **overrides):
    from .outputs import run_r4_100g

    return run_r4_100g(out_dir, progress, **overrides)


def _delta_adept(out_dir, progress, **overrides):
    from .outputs import run_delta_adept

    return run_delta_adept(out_dir, progress, **overrides)


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in [
        Scenario("par2-20g", "par2", "Table III, Figs 8-10",
                 "PAR2, 2D pick-and-place at 20 G, 3 cycles: PD vs Dual Mode adaptive + high-gain observer; "
                 "HGO vs backward difference over 2^10-2^20 counts/rev", _par2_20g, 2 + 2 * 7),
        Scenario("r4-20g-payload", "r4", "Table IV, Figs 12-14",
                 "R4, 3D pick-and-place at 20 G with a 200 g payload: dual-space adaptive vs feedforward "
                 "with K_ffc tuned by a sweep", _r4_20g_payload, 24),
        Scenario("r4-30g", "r4", "Table V, Figs 15-17",
                 "R4, 30 G without payload: adaptive vs the feedforward not retuned and retuned "
                 "(runs r4-20g-payload first for the not-retuned K_ffc)", _r4_30g, 24 + 25),
        Scenario("r4-100g", "r4", "Figs 18-19",
                 "R4, dual-space feedforward on the vertical oscillation up to 100 G over 20 s", _r4_100g, 1),
        Scenario("delta-adept", "delta", "beyond the paper",
                 "Delta robot, 25/305/25 mm Adept cycle at 10 G: dual-space feedforward, adaptive, joint PD",
                 _delta_adept, 3),
    ]
}


def get(name: str) -> Scenario:
    from ..errors import ConfigError

    try:
        return SCENARIOS[name]
    except KeyError:
        raise ConfigError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)} (see `pkmlab list`)") from None
