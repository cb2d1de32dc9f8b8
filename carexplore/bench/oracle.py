"""`python -m carexplore.bench oracle`: how far a robot that knew the map would drive to see it.

An exploration run does not know the map; this benchmark does, and estimates the drive an
oracle needs to see `--cover` (default 95%, issue 11's bar) of a world's reachable free area:

1. the ground truth: the free cells 4-connected to the start (`World.truth_free_mask`, the
   explored fraction's reference), and the routes over the cells the body fits
   (`plan.routes.GridRoutes`, the grid Dijkstra the explorers use, from the start's body centre;
   the clearance from walls the oracle knows, not the slack a lidar map needs);
2. candidate viewpoints on a `--spacing` lattice of the reachable route cells; from each, the
   cells a full-turn lidar of the scenario's range sees (a ray every `_RAY_STEP_RAD` through the
   truth, `mapping.raycast.traverse`, ending at the first cell that is not reachable free);
3. a greedy set cover (the start's own view counted as seen, then the viewpoint that adds the
   most unseen cells, until the fraction is reached);
4. an open tour from the start through the chosen viewpoints over route distances (nearest
   neighbour, then 2-opt), with what the lidar sees on the way (a view every `--spacing` along
   each route) counted; viewpoints that the rest and the legs make redundant are dropped, the
   largest saving first (`prune_tour`);
5. view by view along the tour, the distance at which 90% and 95% are first seen (a run's d90
   and d95).

The estimate is optimistic where a run is not (a full turn where the car's lidar sees 230°, a
cell counted as seen by one ray, no turning radius, no braking, no reversing out of a dead end)
and pessimistic where the cover and tour heuristics are not optimal; it is neither bound. What
it gives is the scale: a run's d95 over the oracle's says how much of its driving is the price
of not knowing the map, and a world whose oracle tour fills most of the drive its budget allows
leaves an explorer that must discover the map little slack.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from carexplore.bench.common import fail, fmt_cell, world_list, write_csv, wrote_line
from carexplore.config import Scenario
from carexplore.errors import UserError
from carexplore.mapping import raycast
from carexplore.mapping.frame import GridFrame
from carexplore.plan.routes import GridRoutes, body_center_offset_m, fit_radius_m, route_chain
from carexplore.plan.tree import arc_length_m
from carexplore.sim import scenario as scenario_mod
from carexplore.sim.scenario import load_scenario
from carexplore.sim.world import World

_SQRT2 = math.sqrt(2.0)
_RAY_STEP_RAD = math.radians(0.5)  # 0.026 m between rays at 3 m: under a 0.05 m cell
# beam cells ray-cast per batch: three (B, N) buffers of 8-byte values, ~50 MB
_BATCH_CELLS = 2_000_000

COLUMNS = (
    "world",
    "reachable_m2",
    "budget_s",
    "cover",
    "viewpoints",
    "covered",
    "tour_m",
    "d90_m",
    "d95_m",
    "tour_s_at_max_speed",
    "max_speed_mps",
)


@dataclass(frozen=True)
class OracleTour:
    """The oracle's drive on one world (see the module docstring)."""

    viewpoints_xy: NDArray[np.float64]  # (K, 2) [m] in tour order (body centres)
    legs_m: NDArray[np.float64]  # (K,) [m] route distance of each leg, start -> 1st -> ...
    # (M,) [m] distances along the tour of the views on the way (every spacing along each leg,
    # then the viewpoint), and the fraction of the reachable free cells seen by then (the
    # start's view included)
    along_m: NDArray[np.float64]
    covered_along: NDArray[np.float64]
    reachable_cells: int  # the ground truth's reachable free cells
    start_covered: float  # the fraction the start's own view sees

    @property
    def tour_m(self) -> float:
        return float(self.legs_m.sum())

    @property
    def covered(self) -> float:
        """The fraction the whole tour sees."""
        return float(self.covered_along[-1]) if len(self.covered_along) else self.start_covered

    def distance_to(self, fraction: float) -> float | None:
        """[m] the tour's distance at the view where `fraction` is first seen (0 when the start's
        view holds it), None if never: a run's d90/d95, for the oracle."""
        if self.start_covered >= fraction:
            return 0.0
        hit = np.flatnonzero(self.covered_along >= fraction - 1e-12)
        return float(self.along_m[hit[0]]) if hit.size else None


def visible_cells(
    seeable: NDArray[np.bool_],
    frame: GridFrame,
    xy: NDArray[np.float64],
    range_m: float,
) -> list[NDArray[np.int64]]:
    """For each point `xy (K, 2)`, the flat indices of the `seeable` cells that a full-turn lidar
    of `range_m` there sees: rays every `_RAY_STEP_RAD` that end at range, at the grid's edge or
    after the first cell that is not `seeable` (a wall, or the unreachable side of it)."""
    prob = np.where(seeable, 0.0, 1.0)
    angles = np.arange(0.0, 2.0 * math.pi, _RAY_STEP_RAD)
    flat_seeable = seeable.ravel()
    out: list[NDArray[np.int64]] = []
    chunk = max(1, _BATCH_CELLS // (len(angles) * raycast.max_cells(range_m, frame.resolution_m)))
    for lo in range(0, len(xy), chunk):
        pts = xy[lo : lo + chunk]
        xs = np.repeat(pts[:, 0], len(angles))
        ys = np.repeat(pts[:, 1], len(angles))
        th = np.tile(angles, len(pts))
        beams = raycast.traverse(prob, frame.origin, frame.resolution_m, xs, ys, th, range_m,
                                 stop_tolerance=0.5)
        cells = beams.cells.reshape(len(pts), -1)
        for row in cells:
            c = np.unique(row[row >= 0])
            out.append(c[flat_seeable[c]])
    return out


def greedy_cover(
    sets: list[NDArray[np.int64]],
    n_cells: int,
    target: int,
    seen: NDArray[np.int64] | None = None,
) -> tuple[list[int], int]:
    """Indices of `sets` chosen greedily (most new cells first; the lowest index on ties) until
    `target` of the `n_cells` cells are covered, counting the cells `seen` already, or nothing
    new can be: (chosen, covered)."""
    unseen = np.ones(n_cells, np.float64)
    if seen is not None:
        unseen[seen] = 0.0
    covered = int(n_cells - unseen.sum())
    if not sets:
        return [], covered
    rows = np.repeat(np.arange(len(sets)), [len(s) for s in sets])
    a = csr_matrix(
        (np.ones(len(rows), np.float64), (rows, np.concatenate(sets))), shape=(len(sets), n_cells)
    )
    chosen: list[int] = []
    while covered < target:
        gain = a @ unseen
        best = int(np.argmax(gain))
        if gain[best] <= 0:
            break
        chosen.append(best)
        unseen[sets[best]] = 0.0
        covered = int(n_cells - unseen.sum())
    return chosen, covered


def open_tour(d: NDArray[np.float64]) -> list[int]:
    """An open tour over the (n, n) symmetric distances `d` from node 0 (fixed) through every
    other node, ending anywhere: nearest neighbour, then 2-opt until no reversal shortens it.

    Hand-written: networkx's TSP approximations solve closed cycles, and an open path from a
    fixed start becomes one only with a dummy node that breaks the triangle inequality
    Christofides needs; the open 2-opt is a few lines here, deterministic, and instant for the
    tens of viewpoints a world needs."""
    n = len(d)
    order = [0]
    left = set(range(1, n))
    while left:
        last = order[-1]
        nxt = min(left, key=lambda j: (d[last, j], j))
        order.append(nxt)
        left.remove(nxt)
    improved = True
    while improved:
        improved = False
        for i in range(1, n - 1):
            for j in range(i + 1, n):
                a, b = order[i - 1], order[i]
                c = order[j]
                e = order[j + 1] if j + 1 < n else None
                before = d[a, b] + (d[c, e] if e is not None else 0.0)
                after = d[a, c] + (d[b, e] if e is not None else 0.0)
                if after < before - 1e-9:
                    order[i : j + 1] = order[i : j + 1][::-1]
                    improved = True
    return order


def oracle_tour(scenario: Scenario, *, spacing_m: float = 0.5, cover: float = 0.95) -> OracleTour:
    """The oracle's viewpoints and tour on `scenario` (module docstring, steps 1-5)."""
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise ValueError(f"spacing_m: expected a positive spacing [m], got {spacing_m!r}")
    if not (0.0 < cover <= 1.0):
        raise ValueError(f"cover: expected a fraction in (0, 1], got {cover!r}")
    res = scenario.map.resolution_m
    truth = World(scenario).truth_free_mask(scenario.bounds_m, res)
    frame = GridFrame.of(truth, scenario.bounds_m[:2], res)
    robot = scenario.robot
    x, y, yaw = (float(v) for v in scenario.start_pose)
    off = body_center_offset_m(robot)
    centre = np.array([x + off * math.cos(yaw), y + off * math.sin(yaw)])
    # The truth blocks every cell a wall's segment touches, one cell past a wall along pixel
    # edges (every ROS map's), and `traversable_cells` asks a cell-centre clearance of the
    # radius plus a cell's diagonal (the slack a lidar map's cells need). Both are the explorers'
    # rules for a map they do not know; the oracle knows the walls, so its body centre needs only
    # the radius from them. Under the explorers' rule on the truth, synthetic18's 1 m doors
    # (0.1 m cells) were closed to the ground robot, and 37% of that world was out of the
    # oracle's sight; a door into floor16_specks' corner room, 11%.
    radius = max(0.0, fit_radius_m(robot, scenario.planner.margin_m) - (_SQRT2 + 0.5) * res)
    routes = GridRoutes(truth, frame, radius, centre, start_radius_m=fit_radius_m(robot, 0.0))
    step = max(1, round(spacing_m / res))
    lattice = np.zeros_like(truth)
    lattice[step // 2 :: step, step // 2 :: step] = True
    cand = np.flatnonzero(routes.reachable & routes.traversable & lattice)
    xy = frame.flat_to_world(cand)
    sets = visible_cells(truth, frame, xy, scenario.sensor.range_m)
    (at_start,) = visible_cells(truth, frame, centre[None, :], scenario.sensor.range_m)
    n_cells = int(truth.sum())
    # Counted against the free cells only: the flat indices are of the whole grid.
    target = math.ceil(cover * n_cells - 1e-9)
    chosen, _ = greedy_cover(sets, truth.size, target, at_start)
    nodes = np.array([routes.start, *cand[chosen]], dtype=np.int64)
    dist, pred = dijkstra(routes.graph, directed=False, indices=nodes, return_predecessors=True)
    dist = dist[:, nodes]
    views = [at_start, *(sets[c] for c in chosen)]
    @functools.cache  # each leg is ray-cast once: by prune_tour, then along the final tour
    def leg(a: int, b: int) -> tuple[list[NDArray[np.int64]], NDArray[np.float64]]:
        """What a drive from node a to b sees on the way (a view every `spacing_m` between
        them) and the distances of those views from a."""
        way, way_m = _route_samples(pred[a], int(nodes[a]), int(nodes[b]), frame, spacing_m)
        cells = visible_cells(truth, frame, frame.flat_to_world(way[1:-1]),
                              scenario.sensor.range_m)
        return cells, way_m[1:-1]

    @functools.cache  # prune_tour asks for each leg's cells at every pass and trial
    def on_way(a: int, b: int) -> NDArray[np.int64]:
        cells = leg(a, b)[0]
        return np.unique(np.concatenate(cells)) if cells else np.empty(0, np.int64)

    order = prune_tour(dist, open_tour(dist), views, truth.size, target, on_way)
    legs = np.array([dist[a, b] for a, b in zip(order[:-1], order[1:], strict=True)])
    seen = np.zeros(truth.size, dtype=bool)
    seen[at_start] = True
    along_m, along = [], []
    done_m = 0.0
    for a, b, leg_m in zip(order[:-1], order[1:], legs, strict=True):
        way_views, way_m = leg(a, b)
        for cells, at in (*zip(way_views, way_m, strict=True), (views[b], leg_m)):
            seen[cells] = True
            along_m.append(done_m + at)
            along.append(seen.sum() / n_cells)
        done_m += leg_m
    return OracleTour(
        viewpoints_xy=frame.flat_to_world(nodes[order[1:]]),
        legs_m=legs,
        along_m=np.asarray(along_m, dtype=np.float64),
        covered_along=np.asarray(along, dtype=np.float64),
        reachable_cells=n_cells,
        start_covered=len(at_start) / n_cells,
    )


def _route_samples(
    pred_row: NDArray[np.int32], a: int, b: int, frame: GridFrame, spacing_m: float
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """The flat cells every `spacing_m` of route length along the shortest route a -> b (from
    `pred_row`, a's Dijkstra predecessors), a and b included, and their distances [m] from a."""
    cells = route_chain(pred_row, a, b)
    s = arc_length_m(frame.flat_to_world(cells))
    marks = np.arange(spacing_m, s[-1] - 0.5 * spacing_m, spacing_m)
    pick = np.unique(np.concatenate([[0], np.searchsorted(s, marks), [len(s) - 1]]))
    return cells[pick], s[pick]


def prune_tour(
    d: NDArray[np.float64],
    order: list[int],
    views: list[NDArray[np.int64]],
    n_cells: int,
    target: int,
    on_way: Callable[[int, int], NDArray[np.int64]] | None = None,
) -> list[int]:
    """`order` (an open tour from node 0 over the distances `d`) less the viewpoints the rest make
    redundant: while some viewpoint can go with the tour still seeing `target` of the `n_cells`
    cells (node 0 and `views[0]` always kept; `on_way(a, b)`: what a drive from node a to b sees
    on the way, counted too), drop the one whose removal shortens the tour most, and 2-opt what
    is left. The greedy cover picks for cells, not distance, and not for what the legs see."""
    way = on_way if on_way is not None else (lambda a, b: np.empty(0, np.int64))

    def seen_counts(order: list[int]) -> NDArray[np.int64]:
        counts = np.zeros(n_cells, np.int64)
        for k in order:
            counts[views[k]] += 1
        for a, b in zip(order[:-1], order[1:], strict=True):
            counts[way(a, b)] += 1
        return counts

    order = list(order)
    while len(order) > 1:
        counts = seen_counts(order)
        best, best_saving = -1, -math.inf
        for i in range(1, len(order)):
            k = order[i]
            prev, nxt = order[i - 1], (order[i + 1] if i + 1 < len(order) else None)
            saving = d[prev, k] + (d[k, nxt] - d[prev, nxt] if nxt is not None else 0.0)
            if saving <= best_saving:
                continue
            trial = counts.copy()
            trial[views[k]] -= 1
            trial[way(prev, k)] -= 1
            if nxt is not None:
                trial[way(k, nxt)] -= 1
                trial[way(prev, nxt)] += 1
            if int((trial > 0).sum()) >= target:
                best, best_saving = i, saving
        if best < 0:
            break
        order.pop(best)
        keep = np.asarray(order)
        shorter = [int(keep[j]) for j in open_tour(d[np.ix_(keep, keep)])]
        # the 2-opt's new legs see other cells on the way: kept only if they still see enough
        if int((seen_counts(shorter) > 0).sum()) >= target:
            order = shorter
    return order


def _rounded(v: float | None) -> float | None:
    return None if v is None else round(v, 2)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--worlds", default="all",
        help="comma list: names in worlds/, paths to a TOML or map.yaml, or folders of them "
        "(default: all)",
    )
    parser.add_argument("--cover", type=float, default=0.95,
                        help="fraction of the reachable free area to see (default 0.95)")
    parser.add_argument("--spacing", type=float, default=0.5,
                        help="viewpoint lattice spacing [m] (default 0.5)")
    parser.add_argument("--out", default="bench_out", help="output folder (default bench_out/)")


def run(args: argparse.Namespace) -> int:
    worlds = world_list("bench oracle", args.worlds)
    if not (0.0 < args.cover <= 1.0):
        fail("bench oracle", f"--cover must be a fraction in (0, 1], got {args.cover}")
    if not (math.isfinite(args.spacing) and args.spacing > 0):
        fail("bench oracle", f"--spacing must be a positive length [m], got {args.spacing}")
    try:
        loaded = {w: load_scenario(w) for w in worlds}
    except UserError as e:
        fail("bench oracle", str(e))
    clash = scenario_mod.name_clash(worlds, loaded)
    if clash is not None:  # rows are keyed by the scenario's name, as in `bench worlds`
        fail("bench oracle", f"--worlds: {', '.join(clash[1])} are all named {clash[0]!r}; "
             "list each world once")
    scenarios = [loaded[w] for w in worlds]
    rows: list[dict[str, Any]] = []
    print(
        "| world | reachable m² | budget s | viewpoints | covered | tour m | d90 m | d95 m | "
        "tour s at top speed |\n|---|---|---|---|---|---|---|---|---|",
        flush=True,
    )
    for sc in scenarios:
        t = oracle_tour(sc, spacing_m=args.spacing, cover=args.cover)
        area = t.reachable_cells * sc.map.resolution_m**2
        row = {
            "world": sc.name,
            "reachable_m2": round(area, 2),
            "budget_s": round(scenario_mod.area_budget_s(sc), 1),
            "cover": args.cover,
            "viewpoints": len(t.legs_m),
            "covered": round(t.covered, 4),
            "tour_m": round(t.tour_m, 2),
            "d90_m": _rounded(t.distance_to(0.90)),
            "d95_m": _rounded(t.distance_to(0.95)),
            "tour_s_at_max_speed": round(t.tour_m / sc.robot.max_speed_mps, 1),
            "max_speed_mps": sc.robot.max_speed_mps,
        }
        rows.append(row)
        print(
            f"| {row['world']} | {area:.1f} | {row['budget_s']:.0f} | {row['viewpoints']} | "
            f"{100 * t.covered:.1f}% | {t.tour_m:.1f} | {fmt_cell(row['d90_m'])} | "
            f"{fmt_cell(row['d95_m'])} | {row['tour_s_at_max_speed']:.0f} |",
            flush=True,
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    write_csv(out / "oracle.csv", rows, written)
    (out / "oracle.json").write_text(json.dumps(rows, indent=2) + "\n")
    written.append(out / "oracle.json")
    print(wrote_line(written))
    return 0
