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


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in [
        Scenario("par2-20g", "par2", "Table III, Figs 8-10",
                 "PAR2, 2D pick-and-place at 20 G, 3 cycles: PD vs Dual Mode adaptive + high-gain observer; "
                 "HGO vs backward difference over 2^10-2^20 counts/rev", _par2_20g, 2 + 2 * 7),
    ]
}


def get(name: str) -> Scenario:
    from ..errors import ConfigError

    try:
        return SCENARIOS[name]
    except KeyError:
        raise ConfigError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)} (see `pkmlab list`)") from None
