"""Fused path scoring: beam traversal, MI and the Charrow et al. independence walk in one kernel.

`explore.score_tree`'s pipeline, done the slow way, is four passes over ~80k beams per replan
(§VI.C: every tree sample every 0.2 m, 50 beams over the field of view): `raycast.traverse` fills
(B, N) arrays, `mi.evaluate` reads them, `scoring.score_tree` walks the tree over them. The arrays
are fresh ~50 MB allocations each call (page faults), and MI is evaluated for every beam although
only the beams the independence rule counts ever reach a path's score.

`score_paths` gives the same `path_mi` (to round-off, ~1e-15 relative) in one depth-first walk of
the tree (the walk of `carexplore.scoring`, same order, same bookkeeping): entering a vertex, each
beam of each sample on its incoming edge is traversed into a small local buffer, its hit
probabilities P(e_j) are tested against the cells already accounted for on the path, and only if
it counts is its MI evaluated, right away, on the buffer. Exactness rests on three facts:

- A beam that does not count adds nothing to any path, so its MI is never needed (on the lab map
  mid-exploration ~60% of beams do not count).
- The shared-cell test `own[c] > threshold and accounted[c] > threshold` can only pass where the
  beam's own hit probability exceeds the threshold, and own[c] <= 1 - (1 - p_c)^k for a cell met
  k times by the beam (k = 1 for Amanatides–Woo, <= 2 for constant-step sampling at the grid
  resolution). So `accounted` is only ever read at cells with p_c above `_candidate_cutoff` (walls
  and unknown space: ~11% of a beam's cells); the walk updates and undoes only those, in the same
  order as the reference, so the values it compares are bit-identical.
- The traversal is `raycast`'s own per-beam kernel and the MI is `mi`'s own per-beam kernels with
  `mi`'s dispatch, on the same numbers.

Reused workspaces (`Workspace`) keep the per-call allocations to a few small arrays.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from . import mi, raycast, scoring
from .mi import (
    _GAUSS_TAB,
    _GAUSS_Y,
    _PHI_TAB,
    _PHI_X,
    _approx_csqmi_uniform_beam,
    _approx_fsmi_diag_beam,
    _approx_fsmi_uniform_beam,
    _csqmi_window_beam,
    _f_table,
    _fsmi_exact_beam,
    _fsmi_window_beam,
    _julian_beam,
    _resolve,
    _uniform_fsmi_beam,
    _uniform_width,
)
from .raycast import _dda, _sample_uniform

# Method codes of the kernel (one compiled kernel serves all; the branch per beam is predictable).
_CODES = {
    "approx-fsmi": 0,
    "fsmi": 1,
    "uniform-fsmi": 2,
    "approx-csqmi": 3,
    "csqmi": 4,
    "julian": 5,
}
# What the kernel does past the traversal (for benchmarks' breakdowns; the app uses _FULL).
_TRAVERSE_ONLY = 0  # traversal and hit probabilities only
_WALK = 1  # + the independence walk, no MI
_FULL = 2  # + MI of the counted beams: the real thing
_ALL_MI = 3  # + MI of every beam (counted or not): what the unfused pipeline computes


@dataclass(frozen=True)
class PathScore:
    """MI of every root-to-vertex path of a tree, for one method (`explore.TreeScore`'s fields,
    plus `counted`)."""

    method: str
    path_mi: NDArray[np.float64]  # (V,) [nats] MI of the root-to-vertex path, independence applied
    counted: NDArray[np.bool_]  # (S*A,) beam s*A + a counted on its path (Charrow et al.)
    locations: int  # scored sensor locations (tree samples)
    beams: int  # beams traversed (S*A); MI was evaluated for the counted ones
    seconds: float  # wall time of traversal + MI + independence [s]


class Workspace:
    """Scratch arrays that `score_paths` reuses across calls (sized to the largest call so far).

    Not thread-safe: give each thread its own."""

    def __init__(self) -> None:
        self.accounted = np.zeros(0)
        self.own = np.zeros(0)
        self.stack_cell = np.empty(0, dtype=np.int64)
        self.stack_old = np.empty(0)

    def ensure(self, n_cells: int, stack_size: int) -> None:
        if self.accounted.shape[0] < n_cells:
            # zeros: the kernel leaves both all-zero on return (it undoes every change)
            self.accounted = np.zeros(n_cells)
            self.own = np.zeros(n_cells)
        if self.stack_cell.shape[0] < stack_size:
            self.stack_cell = np.empty(stack_size, dtype=np.int64)
            self.stack_old = np.empty(stack_size)


_DEFAULT_WORKSPACE = Workspace()


def _candidate_cutoff(threshold: float, repeats: int) -> float:
    """The largest p_c at which a beam meeting a cell `repeats` times cannot give it an own hit
    probability above `threshold`: own <= 1 - (1 - p)^repeats. Cells at or below it never pass the
    shared-cell test, so their accounted values are never read. Made a hair smaller (1e-9
    relative) so that round-off can only add cells, which is always exact."""
    if threshold <= 0.0:
        return -1.0  # every cell (p >= 0 > -1)
    if threshold >= 1.0:
        return 1.0  # own <= 1: no cell can pass (p <= 1)
    return (1.0 - (1.0 - threshold) ** (1.0 / repeats)) * (1.0 - 1e-9)


@njit(cache=True)
def _beam_mi(
    code, p, edges, nr, sigma, delta, hh, dz, delta_occ, delta_emp, phitab, ftab, gtab,
    P, C, s, m, cpad, spad, g, V, mu, ppad, vpad, e, eh, dpad,
):
    """MI of one traversed beam (p[:nr], edges[:nr+1]) with `mi`'s per-beam kernels, chosen as
    `mi._fsmi_batch` / `_csqmi_batch` / `_uniform_fsmi_batch` / `_julian_batch` choose them."""
    inv_sigma = 1.0 / sigma
    if code == 0:  # approx-fsmi
        phi_inv_h = phitab.shape[0] / (2.0 * _PHI_X)
        dr = min(delta, nr)
        w = _uniform_width(edges, nr)
        if w > 0.0:
            return _approx_fsmi_uniform_beam(
                p, nr, w * inv_sigma, dr, phitab, phi_inv_h, ftab, P, cpad, g
            )
        if 2 * dr + 2 <= nr:
            return _approx_fsmi_diag_beam(
                p, edges, nr, inv_sigma, dr, phitab, phi_inv_h, ftab, P, cpad, spad, m
            )
        return _fsmi_window_beam(p, edges, nr, inv_sigma, dr, phitab, phi_inv_h, ftab, P, C, s)
    if code == 1:  # fsmi
        phi_inv_h = phitab.shape[0] / (2.0 * _PHI_X)
        return _fsmi_exact_beam(p, edges, nr, inv_sigma, phitab, phi_inv_h, ftab, P, C, s, m)
    if code == 2:  # uniform-fsmi
        return _uniform_fsmi_beam(p, nr, hh, ftab, P, dpad)
    if code == 3 or code == 4:  # approx-csqmi, csqmi
        g_inv_h = gtab.shape[0] / _GAUSS_Y
        d = min(delta, nr + 1) if code == 3 else nr + 1
        w = _uniform_width(edges, nr) if code == 3 else -1.0
        if w > 0.0:
            return _approx_csqmi_uniform_beam(
                p, nr, w * inv_sigma, d, gtab, g_inv_h, P, V, ppad, vpad, e, eh
            )
        return _csqmi_window_beam(p, edges, nr, inv_sigma, d, gtab, g_inv_h, P, V, mu)
    return _julian_beam(p, edges, nr, sigma, dz, delta_occ, delta_emp, P)


@njit(cache=True)
def _score_paths_kernel(
    mode,
    code,
    uniform,
    prob,
    x0,
    y0,
    res,
    sx,
    sy,
    syaw,
    rel,
    range_m,
    step_m,
    stop_tolerance,
    cap,
    cutoff,
    threshold,
    child_start,
    child_index,
    vertex_samples_start,
    vertex_samples_count,
    sigma,
    delta,
    hh,
    dz,
    delta_occ,
    delta_emp,
    phitab,
    ftab,
    gtab,
    accounted,
    own,
    stack_cell,
    stack_old,
    path_mi,
    counted,
):
    """The depth-first walk of `scoring._score_tree_kernel`, tracing each beam when its sample's
    edge is entered. Fills path_mi (V,) and counted (S*A,); returns the vertices reached.

    Sample s has sensor pose (sx[s], sy[s], syaw[s]); its beam a points along syaw[s] + rel[a]
    (the angles of `scoring.location_batch`, same float operations). `accounted` and `own` (ny*nx)
    must be all zero; they are all zero again on return."""
    ny, nx = prob.shape
    flat = prob.ravel()
    a_count = rel.shape[0]
    n_steps = int(math.floor(range_m / step_m + 1e-9)) if uniform else 0
    cells = np.empty(cap, dtype=np.int64)
    edges = np.empty(cap + 1)
    p = np.empty(cap)
    hit = np.empty(cap)
    # mi's per-beam work arrays, sized as its batch kernels size them for width `cap`
    dmax = min(delta, cap + 1)
    P = np.empty(cap + 1)
    C = np.empty(cap + 2)
    s_buf = np.empty(cap + 1)
    m_buf = np.empty(cap + 1)
    cpad = np.empty(cap + 2 * dmax + 2)
    spad = np.empty(cap + 2 * dmax + 3)
    g = np.empty(dmax + 1)
    V = np.empty(cap + 1)
    mu = np.empty(cap + 1)
    ppad = np.empty(cap + 2 * dmax + 1)
    vpad = np.empty(cap + 2 * dmax + 1)
    e = np.empty(dmax + 1)
    eh = np.empty(dmax + 1)
    dpad = np.empty(cap + 2 * min(hh, cap) + 2)

    n_vertices = child_start.shape[0] - 1
    frame_vertex = np.empty(n_vertices, dtype=np.int64)
    frame_child = np.empty(n_vertices, dtype=np.int64)
    frame_top = np.empty(n_vertices, dtype=np.int64)
    top = 0
    depth = 0
    reached = 0
    u = 0
    parent_mi = 0.0
    entry_top = 0
    while True:
        # -- enter u: score the samples of its incoming edge on top of the path's bookkeeping --
        gain = 0.0
        start = vertex_samples_start[u]
        for smp in range(start, start + vertex_samples_count[u]):
            for a in range(a_count):
                r = smp * a_count + a
                ang = syaw[smp] + rel[a]
                if uniform:
                    nr = _sample_uniform(
                        ny, nx, x0, y0, res, sx[smp], sy[smp], ang, n_steps, step_m, flat,
                        stop_tolerance, cells, edges, p,
                    )
                else:
                    nr = _dda(
                        ny, nx, x0, y0, res, sx[smp], sy[smp], ang, range_m, flat,
                        stop_tolerance, cells, edges, p,
                    )
                # P(e_j), as scoring computes it; only candidate cells matter to the walk
                passes = 1.0
                for j in range(nr):
                    hit[j] = p[j] * passes
                    passes *= 1.0 - p[j]
                if mode == _TRAVERSE_ONLY:
                    gain += hit[0] if nr > 0 else 0.0  # keep the work observable
                    continue
                for j in range(nr):
                    if p[j] > cutoff:
                        own[cells[j]] += hit[j]
                shared = False
                for j in range(nr):
                    if p[j] > cutoff:
                        c = cells[j]
                        if own[c] > threshold and accounted[c] > threshold:
                            shared = True
                            break
                for j in range(nr):
                    own[cells[j]] = 0.0
                if mode == _ALL_MI or (mode == _FULL and not shared):
                    bm = _beam_mi(
                        code, p, edges, nr, sigma, delta, hh, dz, delta_occ, delta_emp,
                        phitab, ftab, gtab, P, C, s_buf, m_buf, cpad, spad, g, V, mu, ppad,
                        vpad, e, eh, dpad,
                    )
                else:
                    bm = 0.0
                if shared:
                    continue
                counted[r] = True
                gain += bm
                for j in range(nr):
                    if p[j] > cutoff:
                        c = cells[j]
                        stack_cell[top] = c
                        stack_old[top] = accounted[c]
                        top += 1
                        accounted[c] += hit[j]
        path_mi[u] = parent_mi + gain
        reached += 1
        frame_vertex[depth] = u
        frame_child[depth] = child_start[u]
        frame_top[depth] = entry_top
        # -- next vertex: the next unvisited child, leaving (and undoing) finished vertices --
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
    workspace: Workspace | None = None,
    _mode: int = _FULL,
) -> PathScore:
    """MI of every root-to-vertex path of `tree` with `method` (§VI.C), as `explore.score_tree`
    computes it (traversal, `mi.evaluate`, `scoring.score_tree`), in one fused pass.

    tree: a `carexplore.planner.Tree` (or anything with its attributes); prob (ny, nx) the
    occupancy probabilities; origin_xy_m, resolution_m [m] the grid's lower-left corner and cell
    size; scenario: its sensor, map and mi sections give the beams, the MI parameters, the
    independence threshold and the stop tolerance; method: one of `mi.METHODS`.
    Timed end to end (`seconds`), validation included.
    """
    t0 = time.perf_counter()
    if method not in _CODES:
        raise ValueError(f"method: must be one of {', '.join(mi.METHODS)}; got {method!r}")
    c, sen, mp = scenario.mi, scenario.sensor, scenario.map
    prob = np.ascontiguousarray(prob, dtype=np.float64)
    if prob.ndim != 2 or prob.size == 0:
        raise ValueError(f"prob: expected a non-empty (ny, nx) array, got shape {prob.shape}")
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
    range_m = float(sen.range_m)
    tol = float(c.stop_tolerance)
    threshold = float(c.independence_threshold)
    uniform = method == "uniform-fsmi"
    if uniform:
        step = res
        cap = max(int(math.floor(range_m / step + 1e-9)), 1)
        repeats = int(math.floor(math.sqrt(2.0) * res / step)) + 1
    else:
        step = 1.0
        cap = raycast.max_cells(range_m, res)
        repeats = 1
    cutoff = _candidate_cutoff(threshold, repeats)
    q = _resolve(method, mi_params(scenario, method))
    sigma = float(q.get("sigma", 1.0))
    delta = int(q.get("delta", 0))
    hh = int(q.get("H", 0))
    dz = float(q.get("dz", 1.0))
    d_occ = float(q.get("delta_occ", mp.delta_occ))
    d_emp = float(q.get("delta_emp", mp.delta_emp))
    ftab = _f_table(d_occ, d_emp)

    ws = _DEFAULT_WORKSPACE if workspace is None else workspace
    n_rows = n_samples * rel.shape[0]
    # undo stack: at most every candidate cell of every beam on one path
    ws.ensure(prob.size, max(n_rows * cap, 1))
    n_vertices = child_start.shape[0] - 1
    path_mi = np.zeros(n_vertices)
    counted = np.zeros(n_rows, dtype=np.bool_)
    reached = _score_paths_kernel(
        _mode, _CODES[method], uniform, prob, x0, y0, res, sx, sy, syaw, rel, range_m, step,
        tol, cap, cutoff, threshold, child_start, child_index, vs_start, vs_count,
        sigma, delta, hh, dz, d_occ, d_emp, _PHI_TAB, ftab, _GAUSS_TAB,
        ws.accounted, ws.own, ws.stack_cell, ws.stack_old, path_mi, counted,
    )
    if reached != n_vertices:
        raise ValueError(
            f"tree: only {reached} of {n_vertices} vertices are reachable from the root through "
            "child_start / child_index"
        )
    seconds = time.perf_counter() - t0
    return PathScore(method, path_mi, counted, n_samples, n_rows, seconds)


def mi_params(scenario, method: str) -> dict[str, float]:
    """`explore.mi_params` (kept here so that this module does not import the app loop)."""
    from .explore import mi_params as params

    return params(scenario, method)
