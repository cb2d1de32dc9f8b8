"""Tree-growth cost of `plan.rrt.Planner` in an open map: `python -m carexplore.plan.growbench`.

Prints vertices, iterations, validity calls and their cost per node limit (nothing asserted;
timings are only comparable side by side on one machine).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from carexplore.config import PlannerConfig, Scenario
from carexplore.plan.rrt import Planner, _make_checker, _ok_grids, _set


def main() -> None:
    """`python -m carexplore.plan.growbench`: growth time, validity calls and their cost in an open,
    known 8 m x 8 m map at 0.05 m cells (a table; nothing asserted)."""
    free = np.ones((160, 160), dtype=bool)
    origin = np.zeros(2)
    start = np.array([4.0, 4.0, 0.0])
    print("node_limit  vertices  iterations  validity_calls  solve_s  extract_s  us/call(cb)")
    for limit in (100, 300, 1000):
        sc = Scenario(
            "bench",
            Path("."),
            (0.0, 0.0, 8.0, 8.0),
            (),
            (4.0, 4.0, 0.0),
            planner=PlannerConfig(node_limit=limit, max_time_s=60.0),
        )
        planner = Planner(sc)
        rows = []
        for seed in range(3):
            planner.grow(free, origin, 0.05, start, seed=seed)
            rows.append(planner.last_stats)
        # the callback alone, on a stand-in state (OMPL's call overhead is not included)
        g = _ok_grids(free, origin, 0.05, planner.footprint, (planner.sweep_allowance_m,))[0]
        check = _make_checker(g, planner.footprint, [0])
        state = planner._curves.out
        _set(state, start)
        n = 100_000
        t = time.perf_counter()
        for _ in range(n):
            check(state)
        per_call_us = 1e6 * (time.perf_counter() - t) / n
        for s in rows:
            assert s is not None
            print(
                f"{limit:10d}  {s.vertices:8d}  {s.iterations:10d}  {s.validity_calls:14d}  "
                f"{s.solve_s:7.3f}  {s.extract_s:9.3f}  {per_call_us:11.2f}"
            )


if __name__ == "__main__":
    main()
