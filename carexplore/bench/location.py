"""``python -m carexplore.bench location``: path scoring per sensor location.

§VI.C of Zhang et al. (ICRA 2019) times the MI computation per sensor location on the car's
Jetson TX2, independence checks included: Approx-CSQMI 422.7 µs, Approx-FSMI 148.7 µs,
Uniform-FSMI 111.4 µs. This builds a realistic mid-exploration map (an approx-fsmi lab run for
--sim-s simulated seconds), grows one RRT* tree at the scenario's node limit, and scores it with
every method on identical inputs, in one process, side by side, several repeats:

- staged: the reference `plan.scoring.score_tree_staged` (`location_batch`, `raycast.traverse` /
  `traverse_uniform`, `mi.evaluate` of every beam, `scoring.score_tree`), each stage timed;
- fused: `pathscore.score_paths`, its stages timed by difference (traversal with the
  independence walk, a beam stopping at its first shared cell; + the MI of the counted beams),
  the MI stage alone (timed inside the kernel by the cycle counter, per evaluated beam), the
  traversal of every beam to its end on its own, and the variant that evaluates MI for every
  beam as the staged pipeline does.

Two quantities, each named for what it measures: the per-location pipeline (50 beams, traversal
and independence included: the paper's §VI.C quantity) and the MI alone per evaluated beam.
It checks that both forms give the same path MI, prints the method ratios next to the paper's,
and the MI error that `mi.stop_tolerance` causes (scores with it vs without it on several trees).
CSV and JSON go under --out; nothing asserts a time: the machine may be shared, so compare
numbers side by side.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np

from carexplore import mi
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
from carexplore.mapping import raycast
from carexplore.plan import pathscore, scoring
from carexplore.sim.scenario import load_scenario

PROG = "python -m carexplore.bench location"
PAPER_TX2_US = {"approx-csqmi": 422.7, "approx-fsmi": 148.7, "uniform-fsmi": 111.4}
LOCATION_METHODS = ("approx-fsmi", "fsmi", "uniform-fsmi", "approx-csqmi", "csqmi")
ERROR_METHODS = ("approx-fsmi", "uniform-fsmi", "approx-csqmi")
STAGES = ("traverse", "mi", "walk")
UNIFORM_NOTE = (
    "uniform-fsmi samples its beams at a constant step of one cell width, so a grid cell can be "
    "counted twice on one beam (its row is not the same cells as the grid rows)"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_map_arguments(parser)
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats (default 5)")
    parser.add_argument("--out", default="bench_out", help="output folder (default bench_out/)")
    parser.add_argument(
        "--methods",
        default=",".join(LOCATION_METHODS),
        help=f"comma list (default {','.join(LOCATION_METHODS)}; julian: see --julian-locations)",
    )
    parser.add_argument(
        "--stop-tolerance",
        type=float,
        default=1e-4,
        help="the beam early-stop tolerance whose MI error is measured against 0 (default 1e-4; "
        "the app's default, mi.stop_tolerance, is 0)",
    )
    parser.add_argument(
        "--julian-locations",
        type=int,
        default=10,
        help="locations to time Julian et al. on, each its own path (default 10; 0 skips it)",
    )
    parser.add_argument(
        "--trees",
        type=int,
        default=3,
        help="trees (planner seeds) for the stop-tolerance error (default 3)",
    )


# ---------------------------------------------------------------------------------------------
# Inputs
# ---------------------------------------------------------------------------------------------


def fused_stages(tree, prob, origin, res, scenario, method, sampling=None):
    """`pathscore.score_paths` at each stage: seconds of traversal (+ hit probabilities),
    + walk, + MI of the counted beams (the real call), and with MI of every beam."""
    out = {}
    for name, mode in (
        ("traverse", pathscore._TRAVERSE),
        ("walk", pathscore._WALK),
        ("full", pathscore._FULL),
        ("all_mi", pathscore._ALL_MI),
    ):
        r = pathscore.score_paths(
            tree, prob, origin, res, scenario, method, sampling=sampling, _mode=mode
        )
        out[name] = r.seconds
        if mode == pathscore._FULL:
            result = r
            out["mi_only"] = r.mi_seconds
    return result, out


def _with_tolerance(scenario: Scenario, tol: float) -> Scenario:
    return dataclasses.replace(scenario, mi=dataclasses.replace(scenario.mi, stop_tolerance=tol))


# ---------------------------------------------------------------------------------------------
# location
# ---------------------------------------------------------------------------------------------


def _time_methods(tree, prob, origin, res, scenario, specs, repeats):
    """Interleaved repeats of every (label, method, sampling): per-stage seconds, min and median."""
    times: dict[str, dict[str, list[float]]] = {label: {} for label, _, _ in specs}
    check: dict[str, float] = {}
    for rep in range(repeats + 1):  # repeat 0 compiles / loads the caches and checks
        for label, method, sampling in specs:
            ref = scoring.score_tree_staged(
                tree, prob, origin, res, scenario, method, sampling=sampling
            )
            ref_mi, ref_counted, st = ref.score.path_mi, ref.score.counted, ref.stage_seconds
            got, fu = fused_stages(tree, prob, origin, res, scenario, method, sampling)
            if rep == 0:
                check[label + " mi_beams"] = got.mi_beams
                scale = max(float(np.abs(ref_mi).max()), 1e-300)
                check[label] = float(np.abs(got.path_mi - ref_mi).max()) / scale
                if not np.array_equal(got.counted, ref_counted):
                    check[label] = math.inf
                continue
            for k, v in st.items():
                times[label].setdefault("staged_" + k, []).append(v)
            for k, v in fu.items():
                times[label].setdefault("fused_" + k, []).append(v)
    return times, check


def _location_rows(times, check, specs, n_loc, n_beams):
    rows = []
    for label, method, sampling in specs:
        t = {k: (min(v), float(np.median(v))) for k, v in times[label].items()}
        staged_total = [sum(t["staged_" + s][i] for s in STAGES) for i in (0, 1)]
        tr, wk, fu, al = (t["fused_" + k] for k in ("traverse", "walk", "full", "all_mi"))
        mi_only = t["fused_mi_only"]
        mi_beams = check[label + " mi_beams"]
        us = 1e6 / n_loc
        rows.append(
            {
                "method": label,
                "sampling": sampling or ("uniform" if method == "uniform-fsmi" else "grid"),
                "locations": n_loc,
                "beams": n_beams,
                "staged_traverse_us": us * t["staged_traverse"][0],
                "staged_mi_us": us * t["staged_mi"][0],
                "staged_walk_us": us * t["staged_walk"][0],
                "staged_us": us * staged_total[0],
                "staged_us_median": us * staged_total[1],
                "fused_traverse_all_us": us * tr[0],  # every beam to its end: no early stop
                "fused_traverse_walk_us": us * wk[0],  # traversal stopping at shared cells + walk
                "fused_mi_us": us * max(fu[0] - wk[0], 0.0),
                "fused_mi_only_us": us * mi_only[0],
                "mi_beams": mi_beams,
                "mi_only_us_per_beam": 1e6 * mi_only[0] / max(mi_beams, 1),
                "staged_mi_us_per_beam": 1e6 * t["staged_mi"][0] / n_beams,
                "fused_us": us * fu[0],
                "fused_us_median": us * fu[1],
                "fused_all_mi_us": us * al[0],
                "fused_us_per_beam": 1e6 * fu[0] / n_beams,
                "speedup": staged_total[0] / fu[0],
                "max_rel_diff": check[label],
                "paper_tx2_us": PAPER_TX2_US.get(label, ""),
            }
        )
    return rows


def _julian_row(explorer, tree, prob, origin, res, scenario, k):
    """Julian et al. on k tree samples, each its own path (a star tree), staged and fused."""
    from carexplore.plan.tree import StarTree

    cand = tree.samples[1 : k + 1]
    star = StarTree.build(tree.samples[0], cand, np.ones(len(cand)))
    warm = StarTree.build(tree.samples[0], cand[:1], np.ones(1))
    scoring.score_tree_staged(warm, prob, origin, res, scenario, "julian")  # compile / load
    pathscore.score_paths(warm, prob, origin, res, scenario, "julian")
    ref = scoring.score_tree_staged(star, prob, origin, res, scenario, "julian")
    ref_mi, st = ref.score.path_mi, ref.stage_seconds
    got = pathscore.score_paths(star, prob, origin, res, scenario, "julian")
    diff = float(np.abs(got.path_mi - ref_mi).max()) / max(float(np.abs(ref_mi).max()), 1e-300)
    us = 1e6 / len(cand)
    return {
        "method": "julian",
        "locations": len(cand),
        "staged_us": us * sum(st.values()),
        "fused_us": us * got.seconds,
        "mi_beams": got.mi_beams,
        "mi_only_us_per_beam": 1e6 * got.mi_seconds / max(got.mi_beams, 1),
        "max_rel_diff": diff,
    }


def _tolerance_errors(explorer, planner, prob, origin, res, scenario, methods, n_trees):
    """path MI with scenario.mi.stop_tolerance vs with 0 on n_trees trees, fused (the staged
    per-beam MI too), plus the vertex choice."""
    from carexplore.explore.loop import choose_vertex

    tol = scenario.mi.stop_tolerance
    exact = _with_tolerance(scenario, 0.0)
    min_path = scenario.planner.min_path_m
    rows = []
    for t in range(n_trees):
        tree = grow(explorer, planner, seed=1000 + t)
        for method in methods:
            a = pathscore.score_paths(tree, prob, origin, res, scenario, method)
            b = pathscore.score_paths(tree, prob, origin, res, exact, method)
            beam_a = scoring.score_tree_staged(tree, prob, origin, res, scenario, method).beam_mi
            beam_b = scoring.score_tree_staged(tree, prob, origin, res, exact, method).beam_mi
            big = b.path_mi > 1e-9 * max(float(b.path_mi.max()), 1e-300)
            rel = np.abs(a.path_mi - b.path_mi)[big] / b.path_mi[big]
            beam_big = beam_b > 1e-12
            beam_rel = np.abs(beam_a - beam_b)[beam_big] / beam_b[beam_big]
            va, ra = choose_vertex(tree, a.path_mi, min_path)
            vb, rb = choose_vertex(tree, b.path_mi, min_path)
            rows.append(
                {
                    "tree": t,
                    "method": method,
                    "vertices": len(tree.poses),
                    "locations": a.locations,
                    "stop_tolerance": tol,
                    "path_mi_max_abs_err": float(np.abs(a.path_mi - b.path_mi).max()),
                    "path_mi_max_rel_err": float(rel.max()) if rel.size else 0.0,
                    "path_mi_mean_rel_err": float(rel.mean()) if rel.size else 0.0,
                    "beam_mi_max_abs_err": float(np.abs(beam_a - beam_b).max()),
                    "beam_mi_max_rel_err": float(beam_rel.max()) if beam_rel.size else 0.0,
                    "counted_differ": int(np.count_nonzero(a.counted != b.counted)),
                    "beams": a.beams,
                    "same_vertex": va == vb,
                    "rate_rel_err": abs(ra - rb) / rb if rb > 0 else 0.0,
                    "us_per_loc_tol": 1e6 * a.seconds / a.locations,
                    "us_per_loc_exact": 1e6 * b.seconds / b.locations,
                }
            )
    return rows


def _margin_errors(tree, prob, origin, res, scenario, methods, margins):
    """What a margin would buy: beams cut `margin` cells after the stop_tolerance cell (0 = the
    current cut), path and beam MI vs untruncated beams. Staged: full beams are traversed once
    and n is lowered (mi.evaluate and scoring.score_tree ignore cells past n)."""
    from carexplore.methods import mi_params

    c, s = scenario.mi, scenario.sensor
    x, y, ang = scoring.location_batch(
        tree.samples, (s.mount_x_m, s.mount_y_m, s.mount_yaw_rad), s.fov_rad, c.beams_per_location
    )
    rows = []
    for method in methods:
        if method == "uniform-fsmi":
            b = raycast.traverse_uniform(prob, origin, res, x, y, ang, s.range_m, res)
        else:
            b = raycast.traverse(prob, origin, res, x, y, ang, s.range_m)
        width = b.p.shape[1]
        used = np.arange(width)[None, :] < b.n[:, None]
        below = (np.cumprod(1.0 - b.p, axis=1) < c.stop_tolerance) & used
        cut = below.any(axis=1)
        first = np.argmax(below, axis=1)
        params = mi_params(scenario, method)
        full_mi = mi.evaluate(method, b.p, b.edges, b.n, **params)
        a_count, thr = c.beams_per_location, c.independence_threshold
        full_path, _ = scoring.score_tree(tree, b, full_mi, a_count, thr, prob.size)
        big = full_path > 1e-9 * max(float(full_path.max()), 1e-300)
        beam_big = full_mi > 1e-12
        for margin in margins:
            n = np.where(cut, np.minimum(b.n, first + 1 + margin), b.n)
            beam_mi = mi.evaluate(method, b.p, b.edges, n, **params)
            cut_batch = raycast.BeamBatch(p=b.p, edges=b.edges, n=n, cells=b.cells)
            path, _ = scoring.score_tree(tree, cut_batch, beam_mi, a_count, thr, prob.size)
            rel = np.abs(path - full_path)[big] / full_path[big]
            beam_rel = np.abs(beam_mi - full_mi)[beam_big] / full_mi[beam_big]
            rows.append(
                {
                    "method": method,
                    "margin_cells": margin,
                    "mean_cells": float(n.mean()),
                    "mean_cells_untruncated": float(b.n.mean()),
                    "path_mi_max_rel_err": float(rel.max()) if rel.size else 0.0,
                    "path_mi_mean_rel_err": float(rel.mean()) if rel.size else 0.0,
                    "beam_mi_max_rel_err": float(beam_rel.max()) if beam_rel.size else 0.0,
                }
            )
    return rows


def _print_location(rows, ratios, jrow, err_rows, info, margin_rows=()) -> str:
    lines = [
        f"Path scoring per sensor location: {info['scenario']} map after {info['sim_s']:.0f} s "
        f"of approx-fsmi exploration (seed {info['seed']}), explored {info['explored']:.0%}; "
        f"one tree of {info['vertices']} vertices, {info['locations']} locations, "
        f"{info['beams']} beams ({info['beams_per_location']} per location); "
        f"{info['cpu']}, single thread; best of {info['repeats']} interleaved repeats.",
        "",
        "Pipeline, µs per sensor location (50 beams, traversal and independence included: the "
        "§VI.C quantity):",
        "  staged: traverse + MI (all beams) + walk = total | fused: traverse and walk (a beam "
        "stops at its first shared cell) + MI (counted beams) = total (traversal of every beam "
        "to its end alone) | fused, MI of all beams | speed-up | paper TX2",
        "MI alone, µs per evaluated beam: fused (counted beams; MI stage timed directly) / "
        "staged (every beam)",
    ]
    fmt = (
        "{method:>29} {sampling:>7} | {staged_traverse_us:6.1f} {staged_mi_us:6.1f} "
        "{staged_walk_us:5.1f} = {staged_us:6.1f} | {fused_traverse_walk_us:5.1f} "
        "{fused_mi_us:6.1f} = {fused_us:6.1f} ({fused_traverse_all_us:5.1f}) | "
        "{fused_all_mi_us:6.1f} | {speedup:4.1f}x | "
        "{paper:>5} | MI alone {mi_only_us_per_beam:5.2f} / {staged_mi_us_per_beam:5.2f}"
    )
    for r in rows:
        paper = f"{r['paper_tx2_us']}" if r["paper_tx2_us"] != "" else "-"
        lines.append(fmt.format(**r, paper=paper))
    lines.append(
        "max |fused - staged| / max path MI: "
        + ", ".join(f"{r['method']} {r['max_rel_diff']:.1e}" for r in rows)
        + " (counted beams identical wherever finite)"
    )
    lines.append(f"note: {UNIFORM_NOTE}")
    if jrow:
        lines.append(
            f"julian on {jrow['locations']} locations (each its own path): staged "
            f"{jrow['staged_us']:.0f} µs/location, fused {jrow['fused_us']:.0f} µs/location, "
            f"MI alone {jrow['mi_only_us_per_beam']:.0f} µs per evaluated beam "
            f"({jrow['mi_beams']} beams), max rel diff {jrow['max_rel_diff']:.1e}"
        )
    lines += ["", "ratios of fused totals (staged in brackets) | paper"]
    for r in ratios:
        lines.append(f"  {r['ratio']:>44}: {r['fused']:5.2f} ({r['staged']:5.2f}) | {r['paper']}")
    if err_rows:
        lines += [
            "",
            f"stop_tolerance = {err_rows[0]['stop_tolerance']:g} vs 0 (fused; beam MI from the "
            "staged evaluate):",
            "  tree method        path MI: max abs   max rel  mean rel | beam MI: max abs  max rel"
            " | counted differ | same choice | µs/loc tol / 0",
        ]
        for e in err_rows:
            lines.append(
                f"  {e['tree']:>4} {e['method']:<13} {e['path_mi_max_abs_err']:10.2e} "
                f"{e['path_mi_max_rel_err']:9.2e} {e['path_mi_mean_rel_err']:9.2e} | "
                f"{e['beam_mi_max_abs_err']:10.2e} {e['beam_mi_max_rel_err']:8.2e} | "
                f"{e['counted_differ']:6d} / {e['beams']} | {str(e['same_vertex']):>11} | "
                f"{e['us_per_loc_tol']:6.1f} / {e['us_per_loc_exact']:6.1f}"
            )
    if margin_rows:
        lines += [
            "",
            "the same error if beams ran on `margin` cells past the stop-tolerance cell (staged, "
            "first tree):",
            "  method        margin | cells/beam (untruncated) | path MI max rel  mean rel | "
            "beam MI max rel",
        ]
        for m in margin_rows:
            lines.append(
                f"  {m['method']:<13} {m['margin_cells']:6d} | {m['mean_cells']:6.1f} "
                f"({m['mean_cells_untruncated']:5.1f}) | {m['path_mi_max_rel_err']:14.2e} "
                f"{m['path_mi_mean_rel_err']:9.2e} | {m['beam_mi_max_rel_err']:10.2e}"
            )
    return "\n".join(lines)


def _ratios(rows) -> list[dict]:
    by = {r["method"]: r for r in rows}
    pairs = [
        ("approx-csqmi", "approx-fsmi", "approx-csqmi / approx-fsmi", "2.84 (§VI.C), 1.7 (§VI.A)"),
        ("approx-csqmi", "uniform-fsmi", "approx-csqmi / uniform-fsmi", "3.79 (§VI.C), 3 (§VI.A)"),
        ("approx-fsmi", "uniform-fsmi", "approx-fsmi / uniform-fsmi", "1.33 (§VI.C)"),
        ("fsmi", "approx-fsmi", "fsmi / approx-fsmi", "7 (§VI.A)"),
        (
            "approx-csqmi (constant steps)",
            "approx-fsmi (constant steps)",
            "constant steps: approx-csqmi / approx-fsmi",
            "2.84 (§VI.C), 1.7 (§VI.A)",
        ),
    ]
    out = []
    for a, b, name, paper in pairs:
        if a in by and b in by:
            out.append(
                {
                    "ratio": name,
                    "fused": by[a]["fused_us"] / by[b]["fused_us"],
                    "staged": by[a]["staged_us"] / by[b]["staged_us"],
                    "paper": paper,
                }
            )
    return out


def run_location(args: argparse.Namespace) -> int:
    methods = parse_list(PROG, args.methods, str, "--methods")
    bad = [m for m in methods if m not in mi.METHODS]
    if bad:
        fail(PROG, f"--methods: unknown method {bad[0]!r}: choose from {', '.join(mi.METHODS)}")
    if args.repeats < 1 or args.trees < 0 or args.julian_locations < 0:
        fail(PROG, "--repeats must be >= 1, --trees and --julian-locations >= 0")
    methods = [m for m in methods if m != "julian"]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenario = load_scenario(args.scenario)
    print(f"mapping: {args.scenario}, approx-fsmi, {args.sim_s:g} s simulated ...", flush=True)
    explorer = mid_exploration(scenario, args.seed, args.sim_s)
    from carexplore.plan.rrt import Planner

    planner = Planner(scenario)
    tree = grow(explorer, planner, seed=1)
    g = explorer.grid
    prob, origin, res = g.probabilities(), g.origin_xy_m, g.resolution_m
    specs = [(m, m, None) for m in methods]
    for m in ("approx-fsmi", "approx-csqmi"):
        if m in methods:  # Theorem 3's setting: equal-width cells (Uniform-FSMI's traversal)
            specs.append((f"{m} (constant steps)", m, "uniform"))
    n_loc = len(tree.samples)
    n_beams = n_loc * scenario.mi.beams_per_location
    print(f"timing {len(specs)} variants x {args.repeats} repeats on {n_loc} locations ...")
    times, check = _time_methods(tree, prob, origin, res, scenario, specs, args.repeats)
    rows = _location_rows(times, check, specs, n_loc, n_beams)
    jrow = None
    if args.julian_locations > 0:
        k = min(args.julian_locations, n_loc - 1)
        jrow = _julian_row(explorer, tree, prob, origin, res, scenario, k)
    err_methods = [m for m in ERROR_METHODS if m in methods]
    tol_scenario = _with_tolerance(scenario, args.stop_tolerance)
    err_rows = _tolerance_errors(
        explorer, planner, prob, origin, res, tol_scenario, err_methods, args.trees
    )
    margin_rows = []
    if err_methods:
        delta = scenario.mi.delta
        margins = sorted({0, 1, delta, delta + 1})
        margin_rows = _margin_errors(tree, prob, origin, res, tol_scenario, err_methods, margins)
    ratios = _ratios(rows)
    info = {
        "scenario": args.scenario,
        "seed": args.seed,
        "sim_s": explorer.t_s,
        "explored": explorer.explored,
        "vertices": len(tree.poses),
        "locations": n_loc,
        "beams": n_beams,
        "beams_per_location": scenario.mi.beams_per_location,
        "repeats": args.repeats,
        "cpu": cpu_name(),
        "paper_tx2_us": PAPER_TX2_US,
    }
    text = _print_location(rows, ratios, jrow, err_rows, info, margin_rows)
    print(text)
    written: list[Path] = []
    write_csv(out / "location.csv", rows, written)
    write_csv(out / "location_stop_tolerance.csv", err_rows, written)
    write_csv(out / "location_stop_margin.csv", margin_rows, written)
    (out / "location.txt").write_text(text + "\n")
    written.append(out / "location.txt")
    payload = {
        "info": info,
        "rows": rows,
        "ratios": ratios,
        "julian": jrow,
        "stop_tolerance": err_rows,
        "stop_margin": margin_rows,
        "note": UNIFORM_NOTE,
    }
    outputs.write_json(out / "location.json", payload)  # strict: NaN -> null
    written.append(out / "location.json")
    print("\n" + wrote_line(written))
    return 0


def run(args: argparse.Namespace) -> int:
    import numba

    numba.set_num_threads(1)  # the kernels have no prange; this keeps it that way if one is added
    return run_location(args)
