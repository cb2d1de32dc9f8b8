"""Path scoring over a planning tree with the beam-independence rule of Charrow et al.

The MI of a path is not the sum of its beams' MI: two beams from nearby poses that see the same
cells are not independent measurements. Following Charrow et al. [14] ("Information-theoretic
mapping using Cauchy-Schwarz quadratic mutual information", ICRA 2015), as the paper does in §VI.C,
a path's MI is the sum of the MI of its beams that count, where:

- A beam's hit probability at its j-th cell is P(e_j) = p_j * prod_{i<j} (1 - p_i) (the probability
  that the beam ends there, Eq. 3's e_j); a cell met several times by one beam (constant-step
  sampling) takes the sum over its occurrences.
- Along the path every cell keeps the hit probability already accounted for, the sum of the P(e_j)
  of the counted beams before it (0 at the root).
- A beam that shares a cell where both its own hit probability and the accounted one exceed the
  threshold (0.1 in the paper) adds nothing. Otherwise it counts: its MI is added to the path's and
  its hit probabilities are added to the accounted ones.
- Order: along the path, the scored poses (samples) in arc-length order, starting with the root
  pose (vertex 0's own samples); within a pose, beams a = 0..A-1.

The same rule serves every MI method (the MI values come in precomputed, `beam_mi`).

Paths in a tree share prefixes, so `score_tree` walks the tree depth first (iteratively, in numba):
entering a vertex it scores the samples on its incoming edge on top of the parent's bookkeeping,
path_mi[v] = path_mi[parent] + the counted MI on v's edge; leaving it, it undoes the changes from a
stack of (cell, old value) pairs, restoring the accounted values exactly. The cost grows with the
number of samples in the tree, not with the total length of all root-to-vertex paths. Since a
sample belongs to exactly one edge, it has one path prefix and `counted` is well defined.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from numpy.typing import NDArray

from carexplore import mi
from carexplore.mapping import raycast
from carexplore.mapping.raycast import BeamBatch
from carexplore.methods import mi_params

SAMPLINGS = ("grid", "uniform")  # Amanatides–Woo cells / constant steps of one cell width


@dataclass(frozen=True)
class PathScore:
    """MI of every root-to-vertex path of a tree for one method (what `explore.score_tree`,
    `pathscore.score_paths` and `score_tree_staged` return).

    Two timings, each named for what it measures: `seconds` is the whole pipeline (traversal of
    every beam, independence walk, MI of the counted beams); `mi_seconds` is the MI stage alone,
    over the `mi_beams` beams whose MI was evaluated (all of them in the staged form; the
    counted ones in the fused form, `pathscore.score_paths`)."""

    method: str
    path_mi: NDArray[np.float64]  # (V,) [nats] MI of the root-to-vertex path, independence applied
    counted: NDArray[np.bool_]  # (S*A,) beam a of sample s (row s*A + a) counts on its path
    locations: int  # scored sensor locations S (tree samples)
    beams: int  # beams traversed S*A
    seconds: float  # [s] wall time: validation, traversal, MI, independence
    mi_seconds: float = 0.0  # [s] wall time of the MI stage alone
    mi_beams: int = 0  # beams whose MI was evaluated (the counted ones, or all in the staged form)


@dataclass(frozen=True)
class StagedScore:
    """`score_tree_staged`'s result: the score, every beam's MI and each stage's wall time."""

    score: PathScore
    beam_mi: NDArray[np.float64]  # (S*A,) [nats] MI of every beam
    stage_seconds: dict[str, float] = field(default_factory=dict)  # traverse / mi / walk [s]


def default_sampling(method: str) -> str:
    """How the app cuts `method`'s beams into cells: constant steps for uniform-fsmi (Theorem 4
    assumes equal cells), Amanatides–Woo grid cells for the rest."""
    return "uniform" if method == "uniform-fsmi" else "grid"


def score_tree_staged(
    tree,
    prob: NDArray[np.float64],
    origin_xy_m,
    resolution_m: float,
    scenario,
    method: str,
    *,
    sampling: str | None = None,
) -> StagedScore:
    """The staged reference of path scoring (§VI.C), the plain pipeline over padded (B, N)
    arrays: `location_batch` -> `raycast.traverse` (or `traverse_uniform` for sampling
    "uniform", steps of resolution_m) -> `mi.evaluate` of every beam -> `score_tree`.

    The one reference that tests, benchmarks and `explore.score_tree_staged` use for the fused
    `pathscore.score_paths`; arguments as there. Each stage is timed."""
    if sampling is None:
        sampling = default_sampling(method)
    if sampling not in SAMPLINGS:
        raise ValueError(f"sampling: must be one of {', '.join(SAMPLINGS)}; got {sampling!r}")
    c, s = scenario.mi, scenario.sensor
    t0 = time.perf_counter()
    x, y, ang = location_batch(
        tree.samples, (s.mount_x_m, s.mount_y_m, s.mount_yaw_rad), s.fov_rad, c.beams_per_location
    )
    tol = c.stop_tolerance
    if sampling == "uniform":
        batch = raycast.traverse_uniform(
            prob, origin_xy_m, resolution_m, x, y, ang, s.range_m, resolution_m, stop_tolerance=tol
        )
    else:
        batch = raycast.traverse(
            prob, origin_xy_m, resolution_m, x, y, ang, s.range_m, stop_tolerance=tol
        )
    t1 = time.perf_counter()
    beam_mi = mi.evaluate(method, batch.p, batch.edges, batch.n, **mi_params(scenario, method))
    t2 = time.perf_counter()
    path_mi, counted = score_tree(
        tree, batch, beam_mi, c.beams_per_location, c.independence_threshold, np.size(prob)
    )
    t3 = time.perf_counter()
    score = PathScore(method, path_mi, counted, len(tree.samples), len(x), t3 - t0, t2 - t1, len(x))
    return StagedScore(score, beam_mi, {"traverse": t1 - t0, "mi": t2 - t1, "walk": t3 - t2})


@njit(cache=True)
def _score_edge(
    v,
    vertex_samples_start,
    vertex_samples_count,
    p,
    n,
    cells,
    beam_mi,
    a_count,
    threshold,
    accounted,
    own,
    hit,
    stack_cell,
    stack_old,
    top,
    counted,
):
    """Score the samples of vertex v's incoming edge against `accounted`, in order.

    Counted beams add their hit probabilities to `accounted`, pushing (cell, old value) onto the
    stack first. Returns (MI added on this edge, new stack top)."""
    gain = 0.0
    start = vertex_samples_start[v]
    for s in range(start, start + vertex_samples_count[v]):
        for a in range(a_count):
            r = s * a_count + a
            nr = n[r]
            passes = 1.0
            for j in range(nr):
                hit[j] = p[r, j] * passes
                passes *= 1.0 - p[r, j]
                own[cells[r, j]] += hit[j]
            shared = False
            for j in range(nr):
                c = cells[r, j]
                if own[c] > threshold and accounted[c] > threshold:
                    shared = True
                    break
            for j in range(nr):
                own[cells[r, j]] = 0.0
            if shared:
                continue
            counted[r] = True
            gain += beam_mi[r]
            for j in range(nr):
                c = cells[r, j]
                stack_cell[top] = c
                stack_old[top] = accounted[c]
                top += 1
                accounted[c] += hit[j]
    return gain, top


@njit(cache=True)
def _score_tree_kernel(
    child_start,
    child_index,
    vertex_samples_start,
    vertex_samples_count,
    p,
    n,
    cells,
    beam_mi,
    a_count,
    threshold,
    n_cells,
    stack_size,
    path_mi,
    counted,
):
    """Iterative depth-first walk from vertex 0 filling path_mi and counted; returns the number of
    vertices reached."""
    n_vertices = child_start.shape[0] - 1
    accounted = np.zeros(n_cells, dtype=np.float64)
    own = np.zeros(n_cells, dtype=np.float64)
    hit = np.empty(max(p.shape[1], 1), dtype=np.float64)
    stack_cell = np.empty(stack_size, dtype=np.int64)
    stack_old = np.empty(stack_size, dtype=np.float64)
    # DFS frames: vertex, next child slot, stack top on entry (what to undo to on the way back).
    frame_vertex = np.empty(n_vertices, dtype=np.int64)
    frame_child = np.empty(n_vertices, dtype=np.int64)
    frame_top = np.empty(n_vertices, dtype=np.int64)
    gain, top = _score_edge(
        0,
        vertex_samples_start,
        vertex_samples_count,
        p,
        n,
        cells,
        beam_mi,
        a_count,
        threshold,
        accounted,
        own,
        hit,
        stack_cell,
        stack_old,
        0,
        counted,
    )
    path_mi[0] = gain
    depth = 0
    frame_vertex[0] = 0
    frame_child[0] = child_start[0]
    frame_top[0] = 0
    reached = 1
    while depth >= 0:
        v = frame_vertex[depth]
        slot = frame_child[depth]
        if slot < child_start[v + 1]:
            frame_child[depth] = slot + 1
            u = child_index[slot]
            entry_top = top
            gain, top = _score_edge(
                u,
                vertex_samples_start,
                vertex_samples_count,
                p,
                n,
                cells,
                beam_mi,
                a_count,
                threshold,
                accounted,
                own,
                hit,
                stack_cell,
                stack_old,
                top,
                counted,
            )
            path_mi[u] = path_mi[v] + gain
            reached += 1
            depth += 1
            frame_vertex[depth] = u
            frame_child[depth] = child_start[u]
            frame_top[depth] = entry_top
        else:
            # Leaving v: undo its edge's additions, newest first, to the exact old values.
            stop = frame_top[depth]
            while top > stop:
                top -= 1
                accounted[stack_cell[top]] = stack_old[top]
            depth -= 1
    return reached


def score_tree(
    tree,
    batch: BeamBatch,
    beam_mi,
    beams_per_location: int,
    threshold: float,
    n_cells: int | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Path MI of every tree vertex under the beam-independence rule (module docstring).

    tree: any object with the `carexplore.plan.tree.Tree` attributes parent (V,), samples (S, 3),
    vertex_samples_start (V,), vertex_samples_count (V,), child_start (V+1,), child_index (V-1,);
    vertex 0 is the root. batch: the S*A beams, row s*A + a = beam a of sample s; beam_mi (S*A,)
    their MI [nats]; threshold: the shared-cell hit-probability threshold (0.1 in the paper).
    n_cells: the grid's cell count ny*nx (default: the largest cell index + 1).
    Returns (path_mi (V,) [nats] the MI of the path root -> v, counted (S*A,) bool).
    """
    a_count = int(beams_per_location)
    if a_count < 1:
        raise ValueError(f"beams_per_location: must be >= 1, got {beams_per_location}")
    threshold = float(threshold)
    if not (threshold >= 0.0 and math.isfinite(threshold)):
        raise ValueError(f"threshold: must be a finite hit probability >= 0, got {threshold}")
    child_start, child_index, start, count, n_samples = check_tree(tree)
    n_vertices = child_start.shape[0] - 1
    n_rows = n_samples * a_count
    mi = np.ascontiguousarray(beam_mi, dtype=np.float64).reshape(-1)
    if batch.n.shape != (n_rows,) or mi.shape != (n_rows,):
        raise ValueError(
            f"batch / beam_mi: need S*A = {n_samples}*{a_count} = {n_rows} rows, got "
            f"{batch.n.shape[0]} / {mi.shape[0]}"
        )
    p = np.ascontiguousarray(batch.p, dtype=np.float64)
    cells = np.ascontiguousarray(batch.cells, dtype=np.int64)
    n = np.ascontiguousarray(batch.n, dtype=np.int64)
    largest = int(cells.max()) if cells.size else -1
    size = largest + 1 if n_cells is None else int(n_cells)
    if size <= largest:
        raise ValueError(f"n_cells: {n_cells} is too small for cell index {largest}")
    path_mi = np.zeros(n_vertices, dtype=np.float64)
    counted = np.zeros(n_rows, dtype=np.bool_)
    # Enough for every beam of every sample to count on one path; np.empty leaves unused pages
    # unallocated, so the bound costs nothing.
    stack_size = max(int(n.sum()), 1)
    reached = _score_tree_kernel(
        child_start,
        child_index,
        start,
        count,
        p,
        n,
        cells,
        mi,
        a_count,
        threshold,
        max(size, 1),
        stack_size,
        path_mi,
        counted,
    )
    if reached != n_vertices:
        raise ValueError(
            f"tree: only {reached} of {n_vertices} vertices are reachable from the root through "
            "child_start / child_index"
        )
    return path_mi, counted


def check_tree(
    tree,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], int]:
    """Validate the `carexplore.plan.tree.Tree` attributes the walk reads (`score_tree`'s tree).

    Returns (child_start (V+1,), child_index (V-1,), vertex_samples_start (V,),
    vertex_samples_count (V,), S) as contiguous int64 arrays and the sample count; raises
    ValueError naming the attribute that is inconsistent. The arrays are read-only views
    (`read_only`), whatever the tree's own flags, so the kernels see one type signature.
    """
    parent = np.asarray(tree.parent, dtype=np.int64)
    n_vertices = parent.shape[0]
    n_samples = int(np.asarray(tree.samples).shape[0])
    start = np.ascontiguousarray(tree.vertex_samples_start, dtype=np.int64)
    count = np.ascontiguousarray(tree.vertex_samples_count, dtype=np.int64)
    child_start = np.ascontiguousarray(tree.child_start, dtype=np.int64)
    child_index = np.ascontiguousarray(tree.child_index, dtype=np.int64)
    if n_vertices < 1 or parent[0] != -1:
        raise ValueError("tree: vertex 0 must be the root (parent[0] == -1)")
    if start.shape != (n_vertices,) or count.shape != (n_vertices,):
        raise ValueError(
            f"tree.vertex_samples_start / _count: expected ({n_vertices},), got "
            f"{start.shape} / {count.shape}"
        )
    if (count < 0).any() or (start < 0).any() or (start + count > n_samples).any():
        raise ValueError(
            f"tree.vertex_samples_start / _count: sample ranges outside 0..{n_samples}"
        )
    if (
        child_start.shape != (n_vertices + 1,)
        or child_start[0] != 0
        or child_start[-1] != child_index.shape[0]
        or (np.diff(child_start) < 0).any()
    ):
        raise ValueError("tree.child_start / child_index: not a CSR of the vertices' children")
    owners = np.repeat(np.arange(n_vertices), np.diff(child_start))
    if not (
        np.array_equal(np.sort(child_index), np.arange(1, n_vertices))
        and np.array_equal(parent[child_index], owners)
    ):
        raise ValueError(
            "tree.child_index: must list every vertex 1..V-1 once, under its parent's slot"
        )
    return (
        read_only(child_start),
        read_only(child_index),
        read_only(start),
        read_only(count),
        n_samples,
    )


def read_only(a: np.ndarray) -> np.ndarray:
    """A read-only view of `a` (no copy).

    numba compiles one specialisation per array flag set, and the planner's trees hold read-only
    arrays while a tree built in code (the loop's warm-up) holds writable ones: a writable
    argument where the cache holds the read-only signature is a fresh JIT compilation in the
    middle of a timed call. Passing every tree array read-only keeps to one signature."""
    v = a.view()
    v.flags.writeable = False
    return v


def sensor_poses(
    samples,
    mount_xy_yaw,
    fov_rad: float,
    beams_per_location: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Sensor pose at every scored robot pose and the beams' directions relative to it.

    The parts of `location_batch` before they are repeated per beam: returns x_m (S,), y_m (S,),
    yaw_rad (S,) of the sensor and rel_rad (A,), so that beam a of sample s starts at
    (x_m[s], y_m[s]) along yaw_rad[s] + rel_rad[a] (exactly `location_batch`'s numbers).
    """
    poses = np.asarray(samples, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"samples: expected (S, 3) poses x, y, yaw, got shape {poses.shape}")
    mx, my, myaw = (float(v) for v in mount_xy_yaw)
    a_count = int(beams_per_location)
    if a_count < 1:
        raise ValueError(f"beams_per_location: must be >= 1, got {beams_per_location}")
    fov = float(fov_rad)
    if not (0.0 < fov <= 2.0 * math.pi + 1e-9):
        raise ValueError(f"fov_rad: must be in (0, 2 pi], got {fov_rad}")
    rel = raycast.beam_angles(fov, a_count)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    xs = poses[:, 0] + c * mx - s * my
    ys = poses[:, 1] + s * mx + c * my
    yaw = poses[:, 2] + myaw
    return xs, ys, yaw, rel


def location_batch(
    samples,
    mount_xy_yaw,
    fov_rad: float,
    beams_per_location: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Beam origins and directions for `raycast.traverse` at every scored robot pose.

    samples (S, 3) robot poses x [m], y [m], yaw [rad]; mount_xy_yaw = (x [m] forward, y [m] left,
    yaw [rad]) of the sensor in the robot frame (sensor pose = robot pose o mount); A =
    beams_per_location beams over fov_rad [rad] at `raycast.beam_angles`. Returns x_m, y_m,
    angle_rad, each (S*A,), row s*A + a = beam a of sample s.
    """
    xs, ys, yaw, rel = sensor_poses(samples, mount_xy_yaw, fov_rad, beams_per_location)
    a_count = rel.shape[0]
    angles = (yaw[:, None] + rel[None, :]).reshape(-1)
    return np.repeat(xs, a_count), np.repeat(ys, a_count), angles
