"""Fused path scoring: beam traversal, MI and the Charrow et al. independence walk in one kernel.

`explore.score_tree`'s pipeline, done in stages (§VI.C: every tree sample every 0.2 m, 50 beams
over the field of view), makes three passes over ~80k beams per replan: `raycast.traverse` fills
(B, N) arrays, `mi.evaluate` reads them, `scoring.score_tree` walks the tree over them. The arrays
are fresh ~50 MB allocations every call (page faults), and MI is evaluated for every beam although
only the beams that the independence rule counts ever reach a path's score.

`score_paths` gives the same `path_mi` (bit for bit on the lab maps measured; at worst round-off,
~1e-15 relative) in one depth-first walk of the tree, the walk of `carexplore.scoring` in the same
order with the same bookkeeping: entering a vertex, each beam of each sample on its incoming edge
is traversed into a small local buffer, its hit probabilities P(e_j) are tested against the cells
already accounted for on the path, and only if it counts is its MI evaluated, right away, on the
buffer. Exactness rests on three facts:

- A beam that does not count adds nothing to any path, so its MI is never needed (on the lab map
  mid-exploration ~60% of the beams do not count).
- The shared-cell test `own[c] > threshold and accounted[c] > threshold` can only pass where the
  beam's own hit probability exceeds the threshold, and own[c] <= 1 - (1 - p_c)^k for a cell met
  k times by one beam (k = 1 for Amanatides–Woo; constant-step sampling at step h meets a cell at
  most floor(sqrt(2) res / h) + 1 times). So `accounted` is only ever read at cells with p_c above
  `_candidate_cutoff` (walls and unknown space: ~11% of a lab beam's cells); the walk adds to and
  undoes only those, in the reference's order, so every value it compares is the reference's.
- The traversal is `raycast.dda_beam` (bit-identical to `raycast._dda`, tests/test_raycast.py) or
  `raycast.sample_beam`, and the MI is `mi`'s own per-beam kernels chosen as `mi`'s batch
  kernels choose them, on the same numbers.

Scratch arrays live in a `Workspace` reused across calls, so a call allocates only a few small
arrays. `_bench_location` measures all of it (python -m carexplore.bench location).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from carexplore import mi
from carexplore.mapping import raycast
from carexplore.mapping.raycast import dda_beam, sample_beam
from carexplore.methods import mi_params
from carexplore.mi.beam import (
    GAUSS_TABLE,
    METHOD_CODES,
    PHI_TABLE,
    beam_mi,
    beam_scratch,
    kernel_args,
)
from carexplore.plan import scoring

SAMPLINGS = ("grid", "uniform")  # Amanatides–Woo cells / constant steps of one cell width

# What the kernel does (benchmarks time the stages by difference; the app uses _FULL).
_TRAVERSE = 0  # traversal and hit probabilities only
_WALK = 1  # + the independence walk, no MI
_FULL = 2  # + MI of the counted beams: the real thing
_ALL_MI = 3  # + MI of every beam, counted or not (what the staged pipeline computes)

_STACK_MIN = 1 << 16  # undo-stack entries to start with; doubled whenever a call needs more


@dataclass(frozen=True)
class PathScore:
    """MI of every root-to-vertex path of a tree for one method (what `explore.score_tree` and
    `explore.score_tree_staged` return)."""

    method: str
    path_mi: NDArray[np.float64]  # (V,) [nats] MI of the root-to-vertex path, independence applied
    counted: NDArray[np.bool_]  # (S*A,) beam a of sample s (row s*A + a) counts on its path
    locations: int  # scored sensor locations S (tree samples)
    beams: int  # beams traversed S*A (MI was evaluated for the counted ones)
    seconds: float  # [s] wall time: validation, traversal, MI, independence


class Workspace:
    """Scratch arrays that `score_paths` reuses across calls, grown to the largest call so far.

    Reusing them is what keeps a replan free of page faults. Not thread-safe: one per thread."""

    def __init__(self) -> None:
        # All zero between calls: the kernel undoes every change it makes to them.
        self.accounted = np.zeros(0)
        self.own = np.zeros(0)
        self.stack_cell = np.empty(0, dtype=np.int64)
        self.stack_old = np.empty(0)

    def ensure(self, n_cells: int, stack_size: int) -> None:
        if self.accounted.shape[0] < n_cells:
            self.accounted = np.zeros(n_cells)
            self.own = np.zeros(n_cells)
        if self.stack_cell.shape[0] < stack_size:
            self.stack_cell = np.empty(stack_size, dtype=np.int64)
            self.stack_old = np.empty(stack_size)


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
def _score_paths_kernel(
    mode, code, uniform, prob, x0, y0, res, sx, sy, syaw, rel, range_m, step_m, stop_tolerance,
    cap, cutoff, threshold, child_start, child_index, vertex_samples_start, vertex_samples_count,
    sigma, delta, hh, dz, delta_occ, delta_emp, phitab, ftab, gtab,
    accounted, own, stack_cell, stack_old, path_mi, counted,
):  # fmt: skip
    """Depth-first walk of `scoring._score_tree_kernel` that traces each beam when the edge
    holding its sample is entered (module docstring). Fills path_mi (V,) and counted (S*A,).

    Sample s has the sensor pose (sx[s], sy[s], syaw[s]); its beam a points along syaw[s] + rel[a]
    (`scoring.location_batch`'s angles, the same float operation). `accounted` and `own` (ny*nx)
    must be all zero and are all zero again on return. Returns the number of vertices reached,
    or -1 if the undo stack is too small (nothing usable is left in the outputs then; `own` and
    `accounted` are zero again).
    """
    ny, nx = prob.shape
    flat = prob.ravel()
    a_count = rel.shape[0]
    n_steps = int(math.floor(range_m / step_m + 1e-9)) if uniform else 0
    cells = np.empty(cap, dtype=np.int64)
    edges = np.empty(cap + 1)
    p = np.empty(cap)
    cand_cell = np.empty(cap + 1, dtype=np.int64)
    cand_hit = np.empty(cap + 1)
    w = beam_scratch(cap, delta, hh)  # mi's per-beam work arrays, for beams of up to cap cells
    stack_size = stack_cell.shape[0]

    n_vertices = child_start.shape[0] - 1
    # DFS frames: vertex, next child slot, undo-stack top on entry (what leaving it restores)
    frame_vertex = np.empty(n_vertices, dtype=np.int64)
    frame_child = np.empty(n_vertices, dtype=np.int64)
    frame_top = np.empty(n_vertices, dtype=np.int64)
    top = 0
    depth = 0
    reached = 0
    u = 0
    parent_mi = 0.0
    entry_top = 0
    overflow = False
    while True:
        # -- enter u: score the samples of its incoming edge on top of the path's bookkeeping --
        gain = 0.0
        start = vertex_samples_start[u]
        for smp in range(start, start + vertex_samples_count[u]):
            for a in range(a_count):
                ang = syaw[smp] + rel[a]
                if uniform:
                    nr = sample_beam(
                        ny, nx, x0, y0, res, sx[smp], sy[smp], ang, n_steps, step_m, flat,
                        stop_tolerance, cells, edges, p,
                    )  # fmt: skip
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
                    gain += passes + nc  # keeps the work from being optimised away
                    continue
                for i in range(nc):
                    own[cand_cell[i]] += cand_hit[i]
                shared = False
                for i in range(nc):
                    c = cand_cell[i]
                    if own[c] > threshold and accounted[c] > threshold:
                        shared = True
                        break
                for i in range(nc):
                    own[cand_cell[i]] = 0.0
                bm = 0.0
                if mode == _ALL_MI or (mode == _FULL and not shared):
                    bm = beam_mi(
                        code, p, edges, nr, sigma, delta, hh, dz, delta_occ, delta_emp,
                        phitab, ftab, gtab, w,
                    )  # fmt: skip
                if shared:
                    continue
                if top + nc > stack_size:
                    overflow = True
                    break
                counted[smp * a_count + a] = True
                gain += bm
                for i in range(nc):
                    c = cand_cell[i]
                    stack_cell[top] = c
                    stack_old[top] = accounted[c]
                    top += 1
                    accounted[c] += cand_hit[i]
            if overflow:
                break
        path_mi[u] = parent_mi + gain
        reached += 1
        frame_vertex[depth] = u
        frame_child[depth] = child_start[u]
        frame_top[depth] = entry_top
        if overflow:  # unwind everything so that accounted is zero again
            while top > 0:
                top -= 1
                accounted[stack_cell[top]] = stack_old[top]
            return -1
        # -- next: the next unvisited child of the deepest unfinished vertex; leaving a vertex
        # undoes its edge's additions, newest first, back to the exact old values --
        while depth >= 0:
            v = frame_vertex[depth]
            slot = frame_child[depth]
            if slot < child_start[v + 1]:
                frame_child[depth] = slot + 1
                u = child_index[slot]
                parent_mi = path_mi[v]
                entry_top = top
                depth += 1
                break
            stop = frame_top[depth]
            while top > stop:
                top -= 1
                accounted[stack_cell[top]] = stack_old[top]
            depth -= 1
        if depth < 0:
            return reached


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
    """MI of every root-to-vertex path of `tree` with `method` (§VI.C), as `explore.score_tree`
    computes it (traversal, `mi.evaluate`, `scoring.score_tree`), in one fused pass.

    tree: a `carexplore.plan.tree.Tree` (or anything with its attributes); prob (ny, nx) the
    occupancy probabilities; origin_xy_m = (x0, y0) [m] the grid's lower-left corner,
    resolution_m [m] its cell size; scenario: its sensor, map and mi sections give the beams, the
    MI parameters, the independence threshold and the stop tolerance; method: one of `mi.METHODS`.
    sampling: how beams are cut into cells, "grid" (Amanatides–Woo, `raycast.traverse`) or
    "uniform" (constant steps of resolution_m, `raycast.traverse_uniform`); None = as
    `explore.score_tree` does it: "uniform" for uniform-fsmi, "grid" for the rest.
    workspace: scratch arrays to reuse (default: one module-level workspace; not thread-safe).
    Timed end to end (`seconds`), validation included.
    """
    t0 = time.perf_counter()
    if method not in METHOD_CODES:
        raise ValueError(f"method: must be one of {', '.join(mi.METHODS)}; got {method!r}")
    if sampling is None:
        sampling = "uniform" if method == "uniform-fsmi" else "grid"
    if sampling not in SAMPLINGS:
        raise ValueError(f"sampling: must be one of {', '.join(SAMPLINGS)}; got {sampling!r}")
    c, sen = scenario.mi, scenario.sensor
    prob = np.ascontiguousarray(prob, dtype=np.float64)
    if prob.ndim != 2 or prob.size == 0:
        raise ValueError(f"prob: expected a non-empty (ny, nx) array, got shape {prob.shape}")
    if not (prob.min() >= 0.0 and prob.max() <= 1.0):
        raise ValueError("prob: occupancy probabilities must lie in [0, 1] (and not be NaN)")
    x0, y0 = (float(v) for v in np.asarray(origin_xy_m, dtype=np.float64).reshape(2))
    res = float(resolution_m)
    if not (res > 0.0 and math.isfinite(res)):
        raise ValueError(f"resolution_m: must be a positive finite cell size, got {resolution_m}")
    child_start, child_index, vs_start, vs_count, n_samples = scoring.check_tree(tree)
    sx, sy, syaw, rel = scoring.sensor_poses(
        tree.samples,
        (sen.mount_x_m, sen.mount_y_m, sen.mount_yaw_rad),
        sen.fov_rad,
        c.beams_per_location,
    )
    if not (np.isfinite(sx).all() and np.isfinite(sy).all() and np.isfinite(syaw).all()):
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
    if uniform:  # traverse_uniform(..., step_m=resolution_m) as explore.score_tree calls it
        step = res
        if step > range_m:
            raise ValueError(f"resolution_m: must not exceed the sensor range {range_m} m")
        cap = max(int(math.floor(range_m / step + 1e-9)), 1)
        repeats = int(math.floor(math.sqrt(2.0) * res / step)) + 1
    else:
        step = 1.0
        cap = raycast.max_cells(range_m, res)
        repeats = 1
    cutoff = _candidate_cutoff(threshold, repeats)
    q = mi.resolve_params(method, mi_params(scenario, method))
    code, sigma, delta, hh, dz, d_occ, d_emp, ftab = kernel_args(method, q)

    ws = _DEFAULT_WORKSPACE if workspace is None else workspace
    n_vertices = child_start.shape[0] - 1
    n_rows = n_samples * rel.shape[0]
    stack_size = max(ws.stack_cell.shape[0], _STACK_MIN)
    while True:
        ws.ensure(prob.size, stack_size)
        path_mi = np.zeros(n_vertices)
        counted = np.zeros(n_rows, dtype=np.bool_)
        reached = _score_paths_kernel(
            _mode, code, uniform, prob, x0, y0, res, sx, sy, syaw, rel, range_m, step,
            tol, cap, cutoff, threshold, child_start, child_index, vs_start, vs_count,
            sigma, delta, hh, dz, d_occ, d_emp, PHI_TABLE, ftab, GAUSS_TABLE,
            ws.accounted, ws.own, ws.stack_cell, ws.stack_old, path_mi, counted,
        )  # fmt: skip
        if reached >= 0:
            break
        stack_size = 2 * ws.stack_cell.shape[0]
    if reached != n_vertices:
        raise ValueError(
            f"tree: only {reached} of {n_vertices} vertices are reachable from the root through "
            "child_start / child_index"
        )
    return PathScore(method, path_mi, counted, n_samples, n_rows, time.perf_counter() - t0)


