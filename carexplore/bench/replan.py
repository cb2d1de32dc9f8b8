"""``python -m carexplore.bench replan``: the cost of one replan against the RRT* node limit.

Grows trees at each node limit on a mid-exploration map (an approx-fsmi run for --sim-s
simulated seconds) and times the growth and the path scoring (fused `pathscore.score_paths`
and the staged reference `plan.scoring.score_tree_staged`); with --quality, runs whole
explorations per node limit and seed. Writes CSV and JSON under --out and never asserts a time.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from carexplore.app import outputs
from carexplore.bench.common import (
    add_map_arguments,
    cpu_name,
    fail,
    grow,
    mid_exploration,
    parse_list,
    write_csv,
    wrote_line,
)
from carexplore.config import Scenario
from carexplore.plan import pathscore, scoring
from carexplore.sim.scenario import load_scenario

PROG = "python -m carexplore.bench replan"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_map_arguments(parser)
    parser.add_argument("--repeats", type=int, default=5, help="trees per node limit (default 5)")
    parser.add_argument("--out", default="bench_out", help="output folder (default bench_out/)")
    parser.add_argument(
        "--node-limits",
        default="100,200,300,1000",
        help="comma list (default 100,200,300,1000; 200 is the default PlannerConfig.node_limit)",
    )
    parser.add_argument(
        "--quality",
        action="store_true",
        help="also run an approx-fsmi exploration per node limit and seed (slow)",
    )
    parser.add_argument(
        "--duration", type=float, default=180.0, help="simulated seconds per --quality run"
    )
    parser.add_argument(
        "--seeds", default="0", help="comma list of --quality run seeds (default 0)"
    )


def _with_node_limit(scenario: Scenario, n: int) -> Scenario:
    return dataclasses.replace(
        scenario, planner=dataclasses.replace(scenario.planner, node_limit=n)
    )


def run_replan(args: argparse.Namespace) -> int:
    from carexplore.explore.loop import Explorer
    from carexplore.plan.rrt import Planner

    limits = parse_list(PROG, args.node_limits, int, "--node-limits")
    seeds = parse_list(PROG, args.seeds, int, "--seeds")
    if args.repeats < 1 or min(limits) < 1 or args.duration <= 0:
        fail(PROG, "--repeats and --node-limits must be >= 1, --duration > 0")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenario = load_scenario(args.scenario)
    print(f"mapping: {args.scenario}, approx-fsmi, {args.sim_s:g} s simulated ...", flush=True)
    explorer = mid_exploration(scenario, args.seed, args.sim_s)
    g = explorer.grid
    prob, origin, res = g.probabilities(), g.origin_xy_m, g.resolution_m
    rows = []
    for n in limits:
        planner = Planner(_with_node_limit(scenario, n))
        grow_s, fused_s, staged_s, verts, samples = [], [], [], [], []
        for rep in range(args.repeats):
            t0 = time.perf_counter()
            tree = grow(explorer, planner, seed=1 + rep)
            grow_s.append(time.perf_counter() - t0)
            r = pathscore.score_paths(tree, prob, origin, res, scenario, "approx-fsmi")
            fused_s.append(r.seconds)
            st = scoring.score_tree_staged(tree, prob, origin, res, scenario, "approx-fsmi")
            staged_s.append(st.score.seconds)
            verts.append(len(tree.poses))
            samples.append(len(tree.samples))
        rows.append(
            {
                "node_limit": n,
                "vertices": float(np.mean(verts)),
                "samples": float(np.mean(samples)),
                "grow_s": float(np.median(grow_s)),
                "score_s_fused": float(np.median(fused_s)),
                "score_s_staged": float(np.median(staged_s)),
                "us_per_location_fused": 1e6 * float(np.median(fused_s)) / float(np.mean(samples)),
            }
        )
    lines = [
        f"Replan cost vs node limit: {args.scenario} map after {explorer.t_s:.0f} s, approx-fsmi, "
        f"median of {args.repeats} trees; {cpu_name()}",
        " node limit | vertices | samples | grow s | score s fused | score s staged | "
        "µs/location fused",
    ]
    for r in rows:
        lines.append(
            f" {r['node_limit']:>10} | {r['vertices']:8.0f} | {r['samples']:7.0f} | "
            f"{r['grow_s']:6.2f} | {r['score_s_fused']:13.3f} | {r['score_s_staged']:14.3f} | "
            f"{r['us_per_location_fused']:8.1f}"
        )
    quality = []
    if args.quality:
        for n in limits:
            for seed in seeds:
                print(
                    f"quality run: node limit {n}, seed {seed}, {args.duration:g} s ...", flush=True
                )
                ex = Explorer(_with_node_limit(scenario, n), "approx-fsmi", seed,
                              duration_s=args.duration)  # fmt: skip
                while not ex.done:
                    ex.step()
                s = ex.summary()
                quality.append(
                    {
                        "node_limit": n,
                        "seed": seed,
                        "explored_fraction": s["explored_fraction"],
                        "path_length_m": s["path_length_m"],
                        "wall_time_s": s["wall_time_s"],
                        "sim_time_s": s["sim_time_s"],
                        "replans": s["replans"],
                        "collisions": s["collisions"],
                        "stop_reason": s["stop_reason"],
                        "us_per_location": s["mi_us_per_location"].get("approx-fsmi", math.nan),
                    }
                )
        lines += [
            "",
            f"Exploration quality (approx-fsmi, {args.duration:g} s simulated):",
            " node limit | seed | explored | path m | wall s | replans | collisions | stop",
        ]
        for q in quality:
            lines.append(
                f" {q['node_limit']:>10} | {q['seed']:>4} | {q['explored_fraction']:8.1%} | "
                f"{q['path_length_m']:6.1f} | {q['wall_time_s']:6.0f} | {q['replans']:7d} | "
                f"{q['collisions']:10d} | {q['stop_reason']}"
            )
    text = "\n".join(lines)
    print(text)
    written: list[Path] = []
    write_csv(out / "replan.csv", rows, written)
    if args.quality:
        write_csv(out / "replan_quality.csv", quality, written)
    (out / "replan.txt").write_text(text + "\n")
    written.append(out / "replan.txt")
    payload = {"rows": rows, "quality": quality, "cpu": cpu_name()}
    outputs.write_json(out / "replan.json", payload)  # strict: NaN -> null
    written.append(out / "replan.json")
    print("\n" + wrote_line(written))
    return 0


def run(args: argparse.Namespace) -> int:
    import numba

    numba.set_num_threads(1)  # the kernels have no prange; this keeps it that way if one is added
    return run_replan(args)
