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
    group: str = ""  # scenarios of one group run in one process, in order (r4-30g reuses r4-20g-payload)
    weight: float = 1.0  # rough relative run time, to share the groups among processes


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
                 "HGO vs backward difference over 2^10-2^20 counts/rev", _par2_20g, 2 + 2 * 7, weight=2.5),
        Scenario("r4-20g-payload", "r4", "Table IV, Figs 12-14",
                 "R4, 3D pick-and-place at 20 G with a 200 g payload: dual-space adaptive vs feedforward "
                 "with K_ffc tuned by a sweep", _r4_20g_payload, 24, "r4-pick-and-place", 4.0),
        Scenario("r4-30g", "r4", "Table V, Figs 15-17",
                 "R4, 30 G without payload: adaptive vs the feedforward not retuned and retuned "
                 "(runs r4-20g-payload first for the not-retuned K_ffc)", _r4_30g, 24 + 25, "r4-pick-and-place", 4.0),
        Scenario("r4-100g", "r4", "Figs 18-19",
                 "R4, dual-space feedforward on the vertical oscillation up to 100 G over 20 s", _r4_100g, 1, weight=3.0),
        Scenario("delta-adept", "delta", "beyond the paper",
                 "Delta robot, 25/305/25 mm Adept cycle at 10 G: dual-space feedforward, adaptive, joint PD",
                 _delta_adept, 3, weight=1.5),
    ]
}


def get(name: str) -> Scenario:
    from ..errors import ConfigError

    try:
        return SCENARIOS[name]
    except KeyError:
        raise ConfigError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)} (see `pkmlab list`)") from None


def plan_groups(names: list[str], workers: int) -> list[list[str]]:
    """Share the scenarios among ``workers`` processes: each group stays whole and in order, groups go
    to the least loaded process by weight; within a process the scenarios keep their listed order."""
    groups: dict[str, list[str]] = {}
    for n in names:
        groups.setdefault(get(n).group or n, []).append(n)
    bins: list[list[str]] = [[] for _ in range(max(1, workers))]
    load = [0.0] * len(bins)
    for g in sorted(groups.values(), key=lambda g: -sum(get(n).weight for n in g)):
        i = load.index(min(load))
        bins[i] += g
        load[i] += sum(get(n).weight for n in g)
    order = {n: i for i, n in enumerate(names)}
    return [sorted(b, key=order.get) for b in bins if b]


def run_group(names: list[str], root, combined: bool, overrides: dict, queue) -> list[dict]:
    """Run ``names`` in order (in a worker process), writing each into root/<name> (combined) or root;
    each closed-loop run start is reported as (name, label) on ``queue``."""
    import time
    from pathlib import Path

    results = []
    for name in names:
        sc = get(name)
        target = Path(root) / name if combined else Path(root)
        target.mkdir(exist_ok=True)
        t0 = time.perf_counter()
        res = sc.run(target, lambda label, name=name: queue.put((name, label)), **overrides)
        res["name"] = name
        res["seconds"] = time.perf_counter() - t0
        queue.put((name, None))  # done
        results.append(res)
    return results
