"""Exploration trees as plain arrays: what the planner grows and the scorers walk (no OMPL here).

`Tree` is the RRT* tree of `plan.rrt.Planner.grow`; `StarTree` puts candidate locations as
children of the robot in the same layout, for the scorers that rank single scan locations
(the ground robot of §VI.B, global goals).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Tree:
    """An exploration tree; vertices in breadth-first order from the root (parent[v] < v).

    poses (V,3) vertex poses, vertex 0 = root = the robot; parent (V,) int64, -1 for the root;
    cost_m (V,) Reeds-Shepp path length from the root along the tree [m]; samples (S,3) poses every
    `spacing_m` of arc length from the root (sample 0 is the root pose); sample_vertex (S,) int64
    the vertex whose incoming edge holds each sample; vertex_samples_start/count (V,) int64 the
    contiguous, arc-length-ordered samples of each vertex's incoming edge; children as CSR:
    child_index[child_start[v]:child_start[v+1]] are the children of v; cusps (V,) int64 the gear
    changes on the path root -> v, where edges meet included (None: not known, counted as 0).
    """

    poses: NDArray[np.float64]
    parent: NDArray[np.int64]
    cost_m: NDArray[np.float64]
    samples: NDArray[np.float64]
    sample_vertex: NDArray[np.int64]
    vertex_samples_start: NDArray[np.int64]
    vertex_samples_count: NDArray[np.int64]
    child_start: NDArray[np.int64]
    child_index: NDArray[np.int64]
    cusps: NDArray[np.int64] | None = None


def travel_cost_m(tree: Tree, cusp_cost_m: float) -> NDArray[np.float64]:
    """(V,) [m] each vertex's path length plus `cusp_cost_m` per gear change on its way: the
    time to drive there, in metres at cruise speed, when a stop costs `cusp_cost_m`."""
    if tree.cusps is None or cusp_cost_m == 0.0:
        return np.asarray(tree.cost_m, dtype=np.float64)
    return tree.cost_m + cusp_cost_m * tree.cusps


def cusp_cost_m(max_speed_mps: float, max_reverse_mps: float, max_accel_mps2: float) -> float:
    """[m] what a gear change costs a car that brakes and accelerates at `max_accel_mps2`,
    as distance at cruise speed: stopping from v takes v/a instead of the v/(2a) that its
    braking distance v^2/(2a) takes at v, so each of the stop and the restart loses v/(2a).
    1 m for the car's 1 m/s and 1 m/s^2. That is a real car's loss: the simulated one brakes
    at a (`sim.vehicle.PathFollower`) but restarts at once (`sim.world.World.step` takes the
    speed it is given), so in simulation a cusp loses about half of it."""
    return max_speed_mps * (max_speed_mps + max_reverse_mps) / (2.0 * max_accel_mps2)


@dataclass(frozen=True)
class StarTree:
    """Candidate locations as children of the robot, one sample each, in the `planner.Tree`
    layout that `scoring.score_tree` walks; the root carries no sample, so each candidate's
    path MI is the MI of a scan at that candidate alone."""

    poses: np.ndarray
    parent: np.ndarray
    cost_m: np.ndarray
    samples: np.ndarray
    sample_vertex: np.ndarray
    vertex_samples_start: np.ndarray
    vertex_samples_count: np.ndarray
    child_start: np.ndarray
    child_index: np.ndarray

    @staticmethod
    def build(root: np.ndarray, candidates: np.ndarray, dist_m: np.ndarray) -> StarTree:
        c = len(candidates)
        poses = np.vstack([root[None, :], candidates])
        return StarTree(
            poses=poses,
            parent=np.concatenate([[-1], np.zeros(c, np.int64)]).astype(np.int64),
            cost_m=np.concatenate([[0.0], dist_m]),
            samples=candidates.copy(),
            sample_vertex=np.arange(1, c + 1, dtype=np.int64),
            vertex_samples_start=np.concatenate([[0], np.arange(c)]).astype(np.int64),
            vertex_samples_count=np.concatenate([[0], np.ones(c)]).astype(np.int64),
            child_start=np.array([0] + [c] * (c + 1), dtype=np.int64),
            child_index=np.arange(1, c + 1, dtype=np.int64),
        )


def children_csr(parent: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """child_index[child_start[v]:child_start[v+1]] = children of v, increasing."""
    n = len(parent)
    kids = np.flatnonzero(parent >= 0).astype(np.int64)
    order = np.argsort(parent[kids], kind="stable")
    child_index = kids[order]
    counts = np.bincount(parent[kids], minlength=n) if len(kids) else np.zeros(n, np.int64)
    child_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return child_start, child_index


def bfs_renumber(
    raw: NDArray[np.float64], kids: list[list[int]], start: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertex poses (n,3) and parents of a tree given as children lists, renumbered
    breadth-first from its one root (children in list order); the root must be at `start`."""
    n = len(raw)
    par = np.full(n, -1, dtype=np.int64)
    for i, k in enumerate(kids):
        for j in k:
            if par[j] != -1:
                raise RuntimeError(f"RRT* tree: vertex {j} has two parents")
            par[j] = i
    roots = np.flatnonzero(par == -1)
    if len(roots) != 1 or not np.allclose(raw[roots[0]], start, atol=1e-9):
        raise RuntimeError(f"RRT* tree: expected one root at the start pose, got {len(roots)}")
    order: list[int] = []
    queue = deque([int(roots[0])])
    while queue:
        u = queue.popleft()
        order.append(u)
        queue.extend(kids[u])
    if len(order) != n:
        raise RuntimeError("RRT* tree: not every vertex is reachable from the root")
    new = np.empty(n, dtype=np.int64)
    new[np.asarray(order)] = np.arange(n)
    poses = raw[order]
    parent = np.where(par[order] >= 0, new[np.maximum(par[order], 0)], -1).astype(np.int64)
    poses[0] = start  # bit-exact root
    return poses, parent


def path_rates(
    tree: Tree, path_mi: NDArray[np.float64], min_path_m: float
) -> NDArray[np.float64]:
    """(V,) §VI.C's rate of each vertex: its path MI per metre of tree path, -inf for paths
    shorter than `min_path_m` (the root's included)."""
    return np.where(
        tree.cost_m >= min_path_m, path_mi / np.maximum(tree.cost_m, 1e-9), -np.inf
    )


def arc_length_m(poses: NDArray[np.float64]) -> NDArray[np.float64]:
    """(K,) [m] the polyline arc length of a dense path (K, 3) at each of its poses, from 0."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))])


def path_samples(poses: NDArray[np.float64], spacing_m: float) -> NDArray[np.float64]:
    """(k, 3) the poses of a dense path (K, 3) (`Planner.path_to`'s, at most a few cm apart)
    every `spacing_m` of its polyline arc length, the root excluded: at each mark the first
    pose at or past it (the sensor locations of §VI.C along a path that is not a tree's)."""
    s = arc_length_m(poses)
    marks = np.arange(spacing_m, s[-1] + 1e-9, spacing_m)
    return poses[np.minimum(np.searchsorted(s, marks - 1e-9), len(poses) - 1)]


def fan_tree(
    root: NDArray[np.float64],
    samples: list[NDArray[np.float64]],
    ends: NDArray[np.float64],
    lengths_m: NDArray[np.float64],
    *,
    root_scan: bool = True,
) -> Tree:
    """Paths from one root as a tree the scorer walks: the root, carrying its own pose as its
    sample (as an RRT* tree's root does), and one leaf per path at `ends[i]`, its incoming edge
    holding `samples[i]` (k_i, 3) in order, its cost `lengths_m[i]`. Each leaf's path MI is then
    the MI of a scan at the root and at every sample, the independence rule across them all.
    Without `root_scan` the root carries no sample (as a `StarTree`'s): the MI of the samples
    alone."""
    n = len(samples)
    first = [root[None, :]] if root_scan else []
    counts = np.array([int(root_scan)] + [len(x) for x in samples], dtype=np.int64)
    return Tree(
        poses=np.vstack([root[None, :], np.asarray(ends, dtype=np.float64).reshape(n, 3)]),
        parent=np.concatenate([[-1], np.zeros(n, np.int64)]).astype(np.int64),
        cost_m=np.concatenate([[0.0], np.asarray(lengths_m, dtype=np.float64)]),
        samples=np.concatenate([*first, *samples]) if n or root_scan else np.empty((0, 3)),
        sample_vertex=np.repeat(np.arange(n + 1, dtype=np.int64), counts),
        vertex_samples_start=np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64),
        vertex_samples_count=counts,
        child_start=np.array([0] + [n] * (n + 1), dtype=np.int64),
        child_index=np.arange(1, n + 1, dtype=np.int64),
    )
