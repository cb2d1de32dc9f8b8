"""``python -m carexplore.bench worlds``: every shipped world, MI against nearest-frontier.

Each world in `worlds/` (or each of `--worlds`: names, or paths to a world TOML or a ROS
map.yaml, tabled under the scenario's name) runs with approx-fsmi and frontier (or `--methods`),
seed 0 (or `--seeds`), two runs at a time on a local process pool, for a budget fixed by area:
max(180 s, 0.7 s per m^2 of reachable free area) — free cells 4-connected to the start
(`World.truth_free_mask`), whatever a world's `duration_s` says. It prints and writes
(`--out`/worlds.md, worlds.csv, worlds.json) one row per world, method and seed: explored
fraction, t90/d90 and t95/d95 (simulated time [s] and path length [m] at which 90% / 95% of the
reachable free area was first known), collisions, recoveries, stop reason and wall time
(worlds.csv and worlds.json also: path aborts, escapes, the metres driven in reverse, the
gear changes and look-arounds). The explored-fraction and coverage columns are deterministic
for a seed; wall times are not (the machine may be shared).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

from carexplore.app.pool import run_local
from carexplore.app.runner import TrialSpec
from carexplore.bench.common import fail, fmt_cell, parse_list, world_list
from carexplore.errors import UserError
from carexplore.methods import validate_methods
from carexplore.sim import scenario as scenario_mod
from carexplore.sim.scenario import load_scenario, with_settings

COLUMNS = (
    "world",
    "method",
    "seed",
    "budget_s",
    "explored",
    "t90_s",
    "d90_m",
    "t95_s",
    "d95_m",
    "path_m",
    "collisions",
    "recoveries",
    "path_aborts",
    "stop_reason",
    "wall_s",
    "escapes",  # recoveries that drove `Planner.escape`'s curve (appended: scripts read by name)
    "reverse_m",  # [m] of path_m driven in reverse
    "gear_changes",
    "look_arounds",  # checked turns to face the frontier targets the car could not reach
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--worlds", default="all",
        help="comma list: names in worlds/, paths to a TOML or map.yaml, or folders of them "
        "(default: all)",
    )
    parser.add_argument(
        "--methods",
        default="approx-fsmi,frontier",
        help="comma list (default approx-fsmi,frontier)",
    )
    parser.add_argument("--seeds", default="0", help="comma list of seeds (default 0)")
    parser.add_argument("--workers", type=int, default=2, help="runs at a time (default 2)")
    parser.add_argument("--out", default="bench_out", help="output folder (default bench_out/)")
    parser.add_argument(
        "--set", action="append", default=[], metavar="SECTION.KEY=VALUE", dest="settings",
        help="a scenario key for every world, as in its file (TOML value, angles in degrees), "
        "e.g. planner.goal_route_scans=8; repeat for more",
    )


def reachable_area_m2(name: str) -> float:
    """[m^2] the free area 4-connected to the start (`sim.scenario.reachable_area_m2`)."""
    return scenario_mod.reachable_area_m2(load_scenario(name))


def budget_s(area_m2: float) -> float:
    """[s] max(180 s, 0.7 s per m^2): `sim.scenario.area_budget_s` for a given area."""
    return max(scenario_mod.MIN_BUDGET_S, scenario_mod.BUDGET_S_PER_M2 * area_m2)


def table(rows: list[dict[str, Any]]) -> str:
    """A markdown table of the rows (explored in %)."""
    head = (
        "| world | method | seed | budget s | explored | t90 s / d90 m | t95 s / d95 m | "
        "collisions | recoveries | path aborts | stop reason | wall s |"
    )
    out = [head, "|" + "---|" * 12]
    for r in rows:
        out.append(
            f"| {r['world']} | {r['method']} | {r['seed']} | {r['budget_s']:.0f} | "
            f"{100 * r['explored']:.1f}% | {fmt_cell(r['t90_s'])} / {fmt_cell(r['d90_m'])} | "
            f"{fmt_cell(r['t95_s'])} / {fmt_cell(r['d95_m'])} | {r['collisions']} | "
            f"{r['recoveries']} | {r['path_aborts']} | {r['stop_reason']} | {r['wall_s']:.0f} |"
        )
    return "\n".join(out)


def run(args: argparse.Namespace) -> int:
    worlds = world_list("bench worlds", args.worlds)
    methods = parse_list("bench worlds", args.methods, str, "--methods", unique=True)
    seeds = parse_list("bench worlds", args.seeds, int, "--seeds", unique=True)
    if args.workers < 1:
        fail("bench worlds", f"--workers must be >= 1, got {args.workers}")
    try:  # every world and method checked before the output folder exists
        validate_methods(methods)
        scenarios = {w: with_settings(load_scenario(w), args.settings) for w in worlds}
    except UserError as e:
        fail("bench worlds", str(e))
    # Rows, order and budgets go by the scenario's name (what the runs report): a world given
    # as a path (`/maps/hall.yaml`) is named by its file ("hall").
    clash = scenario_mod.name_clash(worlds, scenarios)
    if clash is not None:
        name, ws, same_file = clash
        if same_file:
            fail("bench worlds", f"--worlds names one world twice ({', '.join(ws)}); list it once")
        fail("bench worlds", f"--worlds: {', '.join(ws)} are all named {name!r}, so their "
             "rows would collide; rename the files, or give each a world TOML with its "
             "own `name`")
    budgets = {scenarios[w].name: scenario_mod.area_budget_s(scenarios[w]) for w in worlds}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    specs = [
        TrialSpec(
            w, m, s, str(out / "runs"), duration_s=budgets[scenarios[w].name], quiet=True,
            force=True, record=False, settings=tuple(args.settings),
        )
        for w in worlds
        for m in methods
        for s in seeds
    ]
    print(f"bench worlds: {len(specs)} runs, {args.workers} at a time", flush=True)

    def progress(s: dict[str, Any]) -> None:
        print(
            f"  {s['scenario']} {s['method']} seed {s['seed']}: "
            f"{100 * s['explored_fraction']:.1f}% ({s['stop_reason']})",
            flush=True,
        )

    res = run_local(specs, args.workers, progress)
    order = {
        (scenarios[w].name, m, s): i
        for i, (w, m, s) in enumerate((w, m, s) for w in worlds for m in methods for s in seeds)
    }
    rows = []
    for s in sorted(res.summaries, key=lambda s: order[(s["scenario"], s["method"], s["seed"])]):
        rows.append(
            {
                "world": s["scenario"],
                "method": s["method"],
                "seed": s["seed"],
                "budget_s": budgets[s["scenario"]],
                "explored": s["explored_fraction"],
                "t90_s": s["t90_s"],
                "d90_m": s["d90_m"],
                "t95_s": s["t95_s"],
                "d95_m": s["d95_m"],
                "path_m": s["path_length_m"],
                "collisions": s["collisions"],
                "recoveries": s["recoveries"],
                "path_aborts": s["path_aborts"],
                "stop_reason": s["stop_reason"],
                "wall_s": s["wall_time_s"],
                "escapes": s.get("escapes", 0),
                "reverse_m": s.get("reverse_m"),
                "gear_changes": s.get("gear_changes"),
                "look_arounds": s.get("look_arounds", 0),
            }
        )
    text = table(rows)
    print(text)
    (out / "worlds.md").write_text(text + "\n")
    with open(out / "worlds.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    (out / "worlds.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(f"wrote {out / 'worlds.md'}, worlds.csv, worlds.json")
    return 0
