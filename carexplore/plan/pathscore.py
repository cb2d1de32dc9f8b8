"""Fused path scoring: beam traversal, the Charrow et al. independence walk and the MI of exactly
the beams that count, in one depth-first pass over the tree.

`scoring.score_tree_staged`, the reference (§VI.C: every tree sample every 0.2 m, 50 beams over
the field of view), makes three passes over ~55k beams per replan: `raycast.traverse` fills
(B, N) arrays, `mi.evaluate` reads them all, `scoring.score_tree` walks the tree over them. The
arrays are fresh ~50 MB allocations every call (page faults), and MI is evaluated for every beam
although only the beams that the independence rule counts ever reach a path's score.

`score_paths` gives the same `path_mi` (bit for bit: the same numbers summed in the same order)
in one depth-first walk of the tree, the walk of `carexplore.plan.scoring` in the same order with
the same bookkeeping: entering a vertex, each beam of each sample on its incoming edge is
traversed into a small local buffer, its hit probabilities P(e_j) are tested against the cells
already accounted for on the path, and if it counts, its MI is evaluated right away on the
buffer (still in L1) by `mi.beam.beam_mi`, the per-beam dispatch `mi.evaluate` uses; then
path_mi[v] = path_mi[parent] + the MI of v's counted beams, summed in walk order.

Timing the MI stage alone (`PathScore.mi_seconds`) without slowing the walk: the kernel reads the
CPU's cycle counter around each MI call (`mi.beam.cycle_counter`, two reads per counted beam,
~0.5 µs per location); the MI stage's seconds are its share of the walk's ticks times the walk's
wall time. A slow method (julian) takes the cached form instead: the walk appends the counted
beams' cells to a cache and their MI is a separate pass, timed by the wall clock, in chunks that
return to Python every ~0.2 s (`mi.beam.run_chunked`) so that signal handlers run.

Exactness rests on three facts:

- A beam that does not count adds nothing to any path, so its MI is never needed (on the lab map
  mid-exploration ~60% of the beams do not count).
- The shared-cell test `own[c] > threshold and accounted[c] > threshold` can only pass where the
  beam's own hit probability exceeds the threshold, and own[c] <= 1 - (1 - p_c)^k for a cell met
  k times by one beam (k = 1 for Amanatides–Woo; constant-step sampling at step h meets a cell at
  most floor(sqrt(2) res / h) + 1 times). So `accounted` is only ever read at cells with p_c above
  `_candidate_cutoff` (walls and unknown space: ~11% of a lab beam's cells); the walk adds to and
  undoes only those, in the reference's order, so every value it compares is the reference's.
- The traversal is `raycast.dda_beam` (bit-identical to `raycast._dda`, tests/test_raycast.py) or
  `raycast.sample_beam`, and the MI is `mi`'s own per-beam kernels on the same numbers.

Scratch arrays live in a `Workspace` reused across calls, so a call allocates only a few small
arrays. `python -m carexplore.bench location` measures all of it.
"""

from __future__ import annotations

import math
import time
import warnings
import weakref
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from carexplore import mi
from carexplore.mapping import raycast
from carexplore.mapping.raycast import dda_beam, sample_beam
from carexplore.methods import SLOW_METHODS, mi_params
from carexplore.mi.beam import (
    GAUSS_TABLE,
    METHOD_CODES,
    PHI_TABLE,
    beam_mi,
    beam_scratch,
    cycle_counter,
    kernel_args,
    run_chunked,
)
from carexplore.plan import scoring
from carexplore.plan.scoring import SAMPLINGS, PathScore, default_sampling

__all__ = [
    "SAMPLINGS",
    "Estimate",
    "PathScore",
    "Workspace",
    "estimate",
    "score_paths",
    "warn_slow",
]

# What the walk does (benchmarks time the stages by difference; the app uses _FULL, or _CACHED
# for a slow method).
_TRAVERSE = 0  # traversal and hit probabilities only
_WALK = 1  # + the independence walk, no MI
_FULL = 2  # + MI of each counted beam right away, on the traversal buffer (still in L1)
_ALL_MI = 3  # + MI of every beam, counted or not (what the staged pipeline computes)
_CACHED = 4  # the walk caches the counted beams; their MI is a separate, chunked pass

class Workspace:
    """Scratch arrays that `score_paths` reuses across calls, grown to the largest call so far.

    Reusing them is what keeps a replan free of page faults. The beam cache (the cached form
    only) and the undo stack are sized for the worst case (every beam counts, on one path):
    np.empty leaves the pages that are never written unallocated, so the bound costs address
    space, not memory, and no call ever runs twice. Not thread-safe: one per thread."""

    def __init__(self) -> None:
        # All zero between calls: the kernel undoes every change it makes to them.
        self.accounted = np.zeros(0)
        self.own = np.zeros(0)
        self.stack_cell = np.empty(0, dtype=np.int64)
        self.stack_old = np.empty(0)
        self.cache_p = np.empty(0)  # counted beams' p, back to back
        self.cache_e = np.empty(0)  # their edges (n + 1 each)
        self.cache_start = np.empty(0, dtype=np.int64)  # beam b's p at cache_start[b]
        self.cache_vertex = np.empty(0, dtype=np.int64)  # the vertex whose edge holds beam b
        self.cache_counted = np.empty(0, dtype=np.bool_)  # beam b counts (all, but in _ALL_MI)
        self.visit = np.empty(0, dtype=np.int64)  # vertices in walk order

    def ensure(self, n_cells: int, n_rows: int, cap: int, n_vertices: int) -> None:
        """Room for a grid of n_cells, n_rows beams of up to cap cells, n_vertices vertices."""
        if self.accounted.shape[0] < n_cells:
            self.accounted = np.zeros(n_cells)
            self.own = np.zeros(n_cells)
        cells = max(n_rows * cap, 1)
        if self.stack_cell.shape[0] < cells:
            self.stack_cell = np.empty(cells, dtype=np.int64)
            self.stack_old = np.empty(cells)
            self.cache_p = np.empty(cells)
        if self.cache_e.shape[0] < cells + n_rows + 1:
            self.cache_e = np.empty(cells + n_rows + 1)
        if self.cache_start.shape[0] < n_rows + 1:
            self.cache_start = np.empty(n_rows + 1, dtype=np.int64)
            self.cache_vertex = np.empty(n_rows, dtype=np.int64)
            self.cache_counted = np.empty(n_rows, dtype=np.bool_)
        if self.visit.shape[0] < n_vertices:
            self.visit = np.empty(n_vertices, dtype=np.int64)


_DEFAULT_WORKSPACE = Workspace()  # for callers that do not bring one (single-threaded app)


def _candidate_cutoff(threshold: float, repeats: int) -> float:
    """The largest p_c at which a beam meeting a cell `repeats` times cannot give it an own hit
    probability above `threshold`: own <= 1 - (1 - p_c)^repeats. Cells at or below it never pass
    the shared-cell test, so their accounted values are never read. Lowered by 1e-9 relative so
    that round-off can only add candidates (always exact)."""
    if threshold <= 0.0:
        return -1.0  # every cell is a candidate (p >= 0 > -1)
    if threshold >= 1.0:
        return 1.0  # own <= 1 never exceeds it: no candidate
    return (1.0 - (1.0 - threshold) ** (1.0 / repeats)) * (1.0 - 1e-9)


@njit(cache=True)
def _walk_kernel(
    mode, code, uniform, prob, x0, y0, res, sx, sy, syaw, rel, range_m, step_m, stop_tolerance,
    cap, cutoff, threshold, child_start, child_index, vertex_samples_start, vertex_samples_count,
    sigma, delta, hh, dz, delta_occ, delta_emp, phitab, ftab, gtab,
    accounted, own, stack_cell, stack_old, counted, gain,
    cache_p, cache_e, cache_start, cache_vertex, cache_counted, visit,
):  # fmt: skip
    """Depth-first walk of `scoring._score_tree_kernel` that traces each beam when the edge
    holding its sample is entered (module docstring). Fills counted (S*A,), visit (the vertices
    in walk order) and gain (V,): the MI of each vertex's counted beams, summed in walk order
    (_FULL, _ALL_MI; zero otherwise). _CACHED fills the beam cache instead of gain.

    Sample s has the sensor pose (sx[s], sy[s], syaw[s]); its beam a points along syaw[s] + rel[a]
    (`scoring.location_batch`'s angles, the same float operation). `accounted` and `own` (ny*nx)
    must be all zero and are all zero again on return; the stack and cache hold the worst case
    (`Workspace`). Returns (vertices reached, beams cached, cycle-counter ticks in the MI kernel,
    ticks of the whole call, a checksum of _TRAVERSE's work).
    """
    t_start = cycle_counter()
    ny, nx = prob.shape
    flat = prob.ravel()
    a_count = rel.shape[0]
    n_steps = int(math.floor(range_m / step_m + 1e-9)) if uniform else 0
    cells = np.empty(cap, dtype=np.int64)  # the length of cells caps every traversal
    buf_e = np.empty(cap + 1)
    buf_p = np.empty(cap)
    cand_cell = np.empty(cap + 1, dtype=np.int64)
    cand_hit = np.empty(cap + 1)
    w = beam_scratch(cap, delta, hh)  # mi's per-beam work arrays, for beams of up to cap cells
    caching = mode == _CACHED
    inline = mode == _FULL or mode == _ALL_MI
    # The shared-cell test runs during the traversal, which then stops at the first shared
    # cell: the rest of a beam that does not count is never traversed (`dda_beam`'s and
    # `sample_beam`'s mark). Not in _ALL_MI, which wants every beam whole.
    early = mode == _WALK or mode == _FULL or mode == _CACHED

    n_vertices = child_start.shape[0] - 1
    # DFS frames: vertex, next child slot, undo-stack top on entry (what leaving it restores)
    frame_vertex = np.empty(n_vertices, dtype=np.int64)
    frame_child = np.empty(n_vertices, dtype=np.int64)
    frame_top = np.empty(n_vertices, dtype=np.int64)
    top = 0
    depth = 0
    reached = 0
    u = 0
    entry_top = 0
    nb = 0  # beams cached
    used = 0  # cache cells used
    cache_start[0] = 0
    mi_ticks = 0
    work = 0.0
    p = buf_p
    edges = buf_e
    while True:
        # -- enter u: test the beams of its incoming edge on top of the path's bookkeeping --
        g = 0.0
        start = vertex_samples_start[u]
        for smp in range(start, start + vertex_samples_count[u]):
            for a in range(a_count):
                ang = syaw[smp] + rel[a]
                if caching:  # traverse straight into the cache; kept there only if it counts
                    p = cache_p[used:]
                    edges = cache_e[used + nb :]
                tested = False  # the traversal ran the shared-cell test and found none
                if uniform and early:
                    nr = sample_beam(
                        ny, nx, x0, y0, res, sx[smp], sy[smp], ang, n_steps, step_m, flat,
                        stop_tolerance, cells, edges, p, own, accounted, threshold, cutoff,
                    )  # fmt: skip
                    stopped = nr < 0
                    nr = -nr if stopped else nr
                    for j in range(nr):
                        if p[j] > cutoff:
                            own[cells[j]] = 0.0
                    if stopped:  # a shared cell: the beam does not count
                        continue
                    tested = True
                elif uniform:
                    nr = sample_beam(
                        ny, nx, x0, y0, res, sx[smp], sy[smp], ang, n_steps, step_m, flat,
                        stop_tolerance, cells, edges, p,
                    )  # fmt: skip
                elif early:
                    nr = dda_beam(
                        ny, nx, x0, y0, res, sx[smp], sy[smp], ang, range_m, flat,
                        stop_tolerance, cells, edges, p, accounted, threshold,
                    )  # fmt: skip
                    if nr < 0:  # it met a shared cell: the beam does not count (below)
                        continue
                else:
                    nr = dda_beam(
                        ny, nx, x0, y0, res, sx[smp], sy[smp], ang, range_m, flat,
                        stop_tolerance, cells, edges, p,
                    )  # fmt: skip
                # P(e_j) as scoring computes it, kept at the candidate cells only (appended
                # branch-free: the slot is written always and kept when p_j > cutoff)
                passes = 1.0
                nc = 0
                for j in range(nr):
                    pj = p[j]
                    cand_cell[nc] = cells[j]
                    cand_hit[nc] = pj * passes
                    passes *= 1.0 - pj
                    nc += pj > cutoff
                if mode == _TRAVERSE:
                    work += passes + nc  # keeps the work from being optimised away
                    continue
                shared = False
                if not tested:
                    for i in range(nc):
                        own[cand_cell[i]] += cand_hit[i]
                    for i in range(nc):
                        c = cand_cell[i]
                        if own[c] > threshold and accounted[c] > threshold:
                            shared = True
                            break
                    for i in range(nc):
                        own[cand_cell[i]] = 0.0
                if inline and (mode == _ALL_MI or not shared):
                    t0 = cycle_counter()
                    bm = beam_mi(
                        code, p, edges, nr, sigma, delta, hh, dz, delta_occ, delta_emp,
                        phitab, ftab, gtab, w,
                    )  # fmt: skip
                    mi_ticks += cycle_counter() - t0
                    if not shared:
                        g += bm
                if shared:
                    continue
                if caching:
                    used += nr
                    cache_vertex[nb] = u
                    cache_counted[nb] = True
                    nb += 1
                    cache_start[nb] = used
                counted[smp * a_count + a] = True
                for i in range(nc):
                    c = cand_cell[i]
                    stack_cell[top] = c
                    stack_old[top] = accounted[c]
                    top += 1
                    accounted[c] += cand_hit[i]
        gain[u] = g
        visit[reached] = u
        reached += 1
        frame_vertex[depth] = u
        frame_child[depth] = child_start[u]
        frame_top[depth] = entry_top
        # -- next: the next unvisited child of the deepest unfinished vertex; leaving a vertex
        # undoes its edge's additions, newest first, back to the exact old values --
        while depth >= 0:
            v = frame_vertex[depth]
            slot = frame_child[depth]
            if slot < child_start[v + 1]:
                frame_child[depth] = slot + 1
                u = child_index[slot]
                entry_top = top
                depth += 1
                break
            stop = frame_top[depth]
            while top > stop:
                top -= 1
                accounted[stack_cell[top]] = stack_old[top]
            depth -= 1
        if depth < 0:
            return reached, nb, mi_ticks, cycle_counter() - t_start, work


@njit(cache=True)
def _mi_kernel(
    b0, b1, width, code, cache_p, cache_e, cache_start,
    sigma, delta, hh, dz, delta_occ, delta_emp, phitab, ftab, gtab, out,
):  # fmt: skip
    """`beam_mi` of cached beams b0..b1-1 into out[b0:b1] (module docstring, step 2); width >= the
    longest beam's cells."""
    w = beam_scratch(width, delta, hh)
    for b in range(b0, b1):
        o = cache_start[b]
        nr = cache_start[b + 1] - o
        out[b] = beam_mi(
            code, cache_p[o : o + nr], cache_e[o + b : o + b + nr + 1], nr, sigma, delta, hh, dz,
            delta_occ, delta_emp, phitab, ftab, gtab, w,
        )  # fmt: skip


@njit(cache=True)
def _cached_gains(cache_vertex, cache_counted, n_cached, beam_mi, gain):
    """gain[v] += the MI of v's cached counted beams, in walk order (_CACHED)."""
    for b in range(n_cached):
        if cache_counted[b]:
            gain[cache_vertex[b]] += beam_mi[b]


@njit(cache=True)
def _sum_paths(visit, n_visit, parent, gain, path_mi):
    """path_mi[v] = path_mi[parent] + gain[v] in walk order (parents first)."""
    for k in range(n_visit):
        u = visit[k]
        path_mi[u] = (0.0 if k == 0 else path_mi[parent[u]]) + gain[u]


@dataclass(frozen=True)
class _Inputs:
    """`score_paths`' arguments, checked and converted for the kernels."""

    prob: NDArray[np.float64]
    x0: float
    y0: float
    res: float
    tree: tuple  # scoring.check_tree's (child_start, child_index, start, count, S)
    parent: NDArray[np.int64]
    poses: tuple  # scoring.sensor_poses' (x, y, yaw, rel)
    range_m: float
    step_m: float
    cap: int  # most cells of one beam
    tol: float
    threshold: float
    cutoff: float
    uniform: bool


def _check_inputs(tree, prob, origin_xy_m, resolution_m, scenario, method, sampling) -> _Inputs:
    """Validate `score_paths`' arguments; ValueError names the bad one."""
    if method not in METHOD_CODES:
        raise ValueError(f"method: must be one of {', '.join(mi.METHODS)}; got {method!r}")
    if sampling is None:
        sampling = default_sampling(method)
    if sampling not in SAMPLINGS:
        raise ValueError(f"sampling: must be one of {', '.join(SAMPLINGS)}; got {sampling!r}")
    c, sen = scenario.mi, scenario.sensor
    prob = scoring.read_only(np.ascontiguousarray(prob, dtype=np.float64))  # one signature
    if prob.ndim != 2 or prob.size == 0:
        raise ValueError(f"prob: expected a non-empty (ny, nx) array, got shape {prob.shape}")
    if not (prob.min() >= 0.0 and prob.max() <= 1.0):
        raise ValueError("prob: occupancy probabilities must lie in [0, 1] (and not be NaN)")
    x0, y0 = (float(v) for v in np.asarray(origin_xy_m, dtype=np.float64).reshape(2))
    res = float(resolution_m)
    if not (res > 0.0 and math.isfinite(res)):
        raise ValueError(f"resolution_m: must be a positive finite cell size, got {resolution_m}")
    checked = scoring.check_tree(tree)
    poses = scoring.sensor_poses(
        tree.samples,
        (sen.mount_x_m, sen.mount_y_m, sen.mount_yaw_rad),
        sen.fov_rad,
        c.beams_per_location,
    )
    if not all(np.isfinite(a).all() for a in poses[:3]):
        raise ValueError("tree.samples: sample poses must be finite")
    range_m = float(sen.range_m)
    if not (range_m > 0.0 and math.isfinite(range_m)):
        raise ValueError(f"scenario.sensor.range_m: must be positive and finite, got {range_m}")
    tol = float(c.stop_tolerance)
    if not (tol >= 0.0):
        raise ValueError(f"scenario.mi.stop_tolerance: must be >= 0 (0 disables it), got {tol}")
    threshold = float(c.independence_threshold)
    if not (threshold >= 0.0 and math.isfinite(threshold)):
        raise ValueError(
            f"scenario.mi.independence_threshold: must be finite and >= 0, got {threshold}"
        )
    uniform = sampling == "uniform"
    if uniform:  # traverse_uniform(..., step_m=resolution_m) as the staged reference calls it
        step = res
        if step > range_m:
            raise ValueError(f"resolution_m: must not exceed the sensor range {range_m} m")
        cap = max(int(math.floor(range_m / step + 1e-9)), 1)
        repeats = int(math.floor(math.sqrt(2.0) * res / step)) + 1
    else:
        step = 1.0
        cap = raycast.max_cells(range_m, res)
        repeats = 1
    return _Inputs(
        prob, x0, y0, res, checked, scoring.read_only(np.ascontiguousarray(tree.parent, np.int64)),
        poses,
        range_m, step, cap, tol, threshold, _candidate_cutoff(threshold, repeats), uniform,
    )  # fmt: skip


def score_paths(
    tree,
    prob: NDArray[np.float64],
    origin_xy_m,
    resolution_m: float,
    scenario,
    method: str,
    *,
    sampling: str | None = None,
    workspace: Workspace | None = None,
    _mode: int = _FULL,
) -> PathScore:
    """MI of every root-to-vertex path of `tree` with `method` (§VI.C), as
    `scoring.score_tree_staged` computes it (traversal, `mi.evaluate`, `scoring.score_tree`),
    with one walk and the MI of the counted beams only.

    tree: a `carexplore.plan.tree.Tree` (or anything with its attributes); prob (ny, nx) the
    occupancy probabilities; origin_xy_m = (x0, y0) [m] the grid's lower-left corner,
    resolution_m [m] its cell size; scenario: its sensor, map and mi sections give the beams, the
    MI parameters, the independence threshold and the stop tolerance; method: one of `mi.METHODS`.
    sampling: how beams are cut into cells, "grid" (Amanatides–Woo, `raycast.traverse`) or
    "uniform" (constant steps of resolution_m, `raycast.traverse_uniform`); None =
    `scoring.default_sampling(method)`.
    workspace: scratch arrays to reuse (default: one module-level workspace; not thread-safe).
    Timed end to end (`seconds`, validation included) and the MI stage alone (`mi_seconds`,
    over `mi_beams` beams).
    """
    t0 = time.perf_counter()
    x = _check_inputs(tree, prob, origin_xy_m, resolution_m, scenario, method, sampling)
    child_start, child_index, vs_start, vs_count, n_samples = x.tree
    sx, sy, syaw, rel = x.poses
    q = mi.resolve_params(method, mi_params(scenario, method))
    code, sigma, delta, hh, dz, d_occ, d_emp, ftab = kernel_args(method, q)

    ws = _DEFAULT_WORKSPACE if workspace is None else workspace
    n_vertices = child_start.shape[0] - 1
    n_rows = n_samples * rel.shape[0]
    ws.ensure(x.prob.size, n_rows, x.cap, n_vertices)
    if _mode == _FULL and method in SLOW_METHODS:
        _mode = _CACHED  # a slow MI stage runs in chunks that let signal handlers run
    counted = np.zeros(n_rows, dtype=np.bool_)
    gain = np.zeros(n_vertices)
    t1 = time.perf_counter()
    reached, n_cached, mi_ticks, ticks, _ = _walk_kernel(
        _mode, code, x.uniform, x.prob, x.x0, x.y0, x.res, sx, sy, syaw, rel, x.range_m,
        x.step_m, x.tol, x.cap, x.cutoff, x.threshold, child_start, child_index, vs_start,
        vs_count, sigma, delta, hh, dz, d_occ, d_emp, PHI_TABLE, ftab, GAUSS_TABLE,
        ws.accounted, ws.own, ws.stack_cell, ws.stack_old, counted, gain,
        ws.cache_p, ws.cache_e, ws.cache_start, ws.cache_vertex, ws.cache_counted, ws.visit,
    )  # fmt: skip
    t2 = time.perf_counter()
    if reached != n_vertices:
        raise ValueError(
            f"tree: only {reached} of {n_vertices} vertices are reachable from the root through "
            "child_start / child_index"
        )
    if _mode == _CACHED:
        beam_values = np.empty(n_cached)
        run_chunked(
            _mi_kernel,
            n_cached,
            (
                x.cap, code, ws.cache_p, ws.cache_e, ws.cache_start, sigma, delta, hh, dz, d_occ,
                d_emp, PHI_TABLE, ftab, GAUSS_TABLE,
            ),
            beam_values,
        )  # fmt: skip
        mi_seconds = time.perf_counter() - t2
        _cached_gains(ws.cache_vertex, ws.cache_counted, n_cached, beam_values, gain)
        mi_beams = n_cached
    else:
        # MI inline: its share of the walk's cycle-counter ticks, times the walk's wall time
        mi_seconds = (t2 - t1) * mi_ticks / ticks if ticks > 0 else math.nan
        mi_beams = int(counted.sum()) if _mode == _FULL else n_rows if _mode == _ALL_MI else 0
    path_mi = np.zeros(n_vertices)
    _sum_paths(ws.visit, reached, x.parent, gain, path_mi)
    return PathScore(
        method, path_mi, counted, n_samples, n_rows, time.perf_counter() - t0, mi_seconds,
        mi_beams,
    )  # fmt: skip


@dataclass(frozen=True)
class Estimate:
    """What scoring one tree with a method will cost, from a quick measurement on that tree."""

    method: str
    locations: int  # sensor locations of the tree
    counted: int  # beams whose MI the fused scorer evaluates (the independence walk's count)
    sampled: int  # beams whose MI was timed
    seconds: float  # [s] estimated wall time of the MI stage of one replan

    def message(self) -> str:
        per_loc = self.seconds / max(self.locations, 1)
        return (
            f"{self.method}: about {_duration_text(self.seconds)} per replan "
            f"({self.locations:,} locations x {per_loc:.2g} s; MI timed on {self.sampled} of the "
            f"{self.counted:,} beams that count on this tree)"
        )


def _duration_text(seconds: float) -> str:
    if seconds >= 90.0:
        return f"{seconds / 60.0:.0f} min"
    return f"{seconds:.2g} s"


def estimate(
    tree, prob, origin_xy_m, resolution_m: float, scenario, method: str, *, sample_beams: int = 8
) -> Estimate:
    """Estimate the MI stage of `score_paths` on `tree`: the independence walk (no MI, fast)
    counts the beams whose MI will be evaluated; the MI of `sample_beams` of them, spread over
    the tree, is timed through `mi.evaluate` and scaled to all of them."""
    walk = score_paths(tree, prob, origin_xy_m, resolution_m, scenario, method, _mode=_WALK)
    rows = np.flatnonzero(walk.counted)
    if rows.size == 0:
        return Estimate(method, walk.locations, 0, 0, 0.0)
    pick = rows[np.linspace(0, rows.size - 1, min(sample_beams, rows.size)).astype(np.int64)]
    c, s = scenario.mi, scenario.sensor
    x, y, ang = scoring.location_batch(
        tree.samples, (s.mount_x_m, s.mount_y_m, s.mount_yaw_rad), s.fov_rad, c.beams_per_location
    )
    args = (prob, origin_xy_m, resolution_m, x[pick], y[pick], ang[pick], s.range_m)
    if default_sampling(method) == "uniform":
        batch = raycast.traverse_uniform(*args, resolution_m, stop_tolerance=c.stop_tolerance)
    else:
        batch = raycast.traverse(*args, stop_tolerance=c.stop_tolerance)
    params = mi_params(scenario, method)
    mi.evaluate(method, batch.p[:1], batch.edges[:1], batch.n[:1], **params)  # compile / load
    t0 = time.perf_counter()
    mi.evaluate(method, batch.p, batch.edges, batch.n, **params)
    per_beam = (time.perf_counter() - t0) / pick.size
    return Estimate(method, walk.locations, int(rows.size), int(pick.size), per_beam * rows.size)


_SLOW_WARNED: weakref.WeakSet = weakref.WeakSet()  # the owners already warned about


def warn_slow(owner, tree, prob, origin_xy_m, resolution_m: float, scenario, method: str) -> None:
    """For a slow method (`methods.SLOW_METHODS`: julian), the first time `owner` (e.g. the run's
    grid) scores a tree: a warning with the cost `estimate` measures on that tree, e.g.
    "julian: about 9 min per replan (1,100 locations x 0.54 s; ...)"."""
    if method not in SLOW_METHODS or owner in _SLOW_WARNED:
        return
    _SLOW_WARNED.add(owner)
    est = estimate(tree, prob, origin_xy_m, resolution_m, scenario, method)
    warnings.warn(est.message(), stacklevel=3)
