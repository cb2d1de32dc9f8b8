"""The planar ground robot of §VI.B (Zhang et al., ICRA 2019): scan-location selection by MI.

A disk robot with a 360° lidar. At each decision it computes, by Dijkstra over the known-free grid
(cells whose clearance fits the robot: scipy's csgraph), the travel distance to every reachable
candidate scanning location on a lattice; scores each candidate with the MI of a full scan there
(beam independence among the scan's beams as in Charrow et al.); and travels to the candidate with
the highest MI per metre. The `frontier` method drives to the nearest frontier cluster by the same
Dijkstra distance instead. The run ends when the map's entropy falls below the scenario's
threshold (or at the time budget, or when nothing informative is reachable).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.ndimage as ndi
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from carexplore.explore.loop import _MIN_INFO_PER_M, Explorer, score_tree
from carexplore.plan.pathscore import PathScore
from carexplore.plan.tree import StarTree

# Candidate scanning locations: one every this many metres of the grid (both axes).
_CANDIDATE_SPACING_M = 0.5


def _grid_graph(traversable: np.ndarray, resolution_m: float) -> csr_matrix:
    """8-connected graph over traversable cells, edge weights in metres."""
    ny, nx = traversable.shape
    idx = np.arange(ny * nx).reshape(ny, nx)
    rows, cols, w = [], [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        y0, y1 = max(0, -dy), ny - max(0, dy)
        x0, x1 = max(0, -dx), nx - max(0, dx)
        a = traversable[y0:y1, x0:x1]
        b = traversable[y0 + dy : y1 + dy, x0 + dx : x1 + dx]
        ia = idx[y0:y1, x0:x1]
        ib = idx[y0 + dy : y1 + dy, x0 + dx : x1 + dx]
        ok = a & b
        step = resolution_m * math.hypot(dx, dy)
        rows.append(ia[ok])
        cols.append(ib[ok])
        w.append(np.full(int(ok.sum()), step))
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    ww = np.concatenate(w)
    n = ny * nx
    return csr_matrix(
        (np.concatenate([ww, ww]), (np.concatenate([r, c]), np.concatenate([c, r]))), shape=(n, n)
    )


class GridRoutes:
    """Dijkstra distances and shortest paths from the robot over the known-free grid."""

    def __init__(
        self,
        free: np.ndarray,
        origin_xy_m: Any,
        resolution_m: float,
        radius_m: float,
        start_xy: np.ndarray,
    ) -> None:
        self.origin = np.asarray(origin_xy_m, dtype=float)
        self.res = resolution_m
        clearance = ndi.distance_transform_edt(free) * resolution_m
        # A cell is traversable when the robot's disk centred on it clears every non-free cell
        # centre by a cell diagonal more than its radius (as the car planner does): a cell the map
        # calls free may still hold the tip of a wall that grazing beams saw past.
        self.traversable = free & (clearance >= radius_m + math.sqrt(2.0) * resolution_m)
        ny, nx = free.shape
        iy = int(np.clip((start_xy[1] - self.origin[1]) // resolution_m, 0, ny - 1))
        ix = int(np.clip((start_xy[0] - self.origin[0]) // resolution_m, 0, nx - 1))
        # The robot may stand on a cell the map has since narrowed; start from it regardless.
        self.traversable[iy, ix] = True
        self.start = iy * nx + ix
        graph = _grid_graph(self.traversable, resolution_m)
        dist, pred = dijkstra(graph, directed=False, indices=self.start, return_predecessors=True)
        self.dist_m = dist.reshape(ny, nx)
        self.pred = pred
        self.shape = (ny, nx)

    def cell_xy(self, flat: np.ndarray) -> np.ndarray:
        ny, nx = self.shape
        iy, ix = np.divmod(np.asarray(flat), nx)
        return np.stack(
            [self.origin[0] + (ix + 0.5) * self.res, self.origin[1] + (iy + 0.5) * self.res], -1
        )

    def path_to(self, flat: int) -> np.ndarray:
        """(K,3) poses from the robot's cell to `flat`, yaw along the motion."""
        chain = [flat]
        while chain[-1] != self.start and chain[-1] >= 0:
            chain.append(int(self.pred[chain[-1]]))
        chain.reverse()
        xy = self.cell_xy(np.array(chain))
        d = np.diff(xy, axis=0, prepend=xy[:1])
        yaw = np.arctan2(d[:, 1], d[:, 0])
        if len(yaw) > 1:
            yaw[0] = yaw[1]
        return np.column_stack([xy, yaw])


class GroundExplorer(Explorer):
    """§VI.B: travel to the scanning location with the most MI per metre of Dijkstra distance."""

    def _make_planner(self) -> Any:
        return None

    def _routes(self) -> GridRoutes:
        g = self.grid
        return GridRoutes(
            g.free_mask(),
            g.origin_xy_m,
            g.resolution_m,
            self.scenario.robot.radius_m + self.scenario.planner.margin_m,
            self.world.pose[:2],
        )

    def _candidates(self, routes: GridRoutes) -> np.ndarray:
        step = max(1, round(_CANDIDATE_SPACING_M / routes.res))
        reach = np.isfinite(routes.dist_m) & routes.traversable
        lattice = np.zeros_like(reach)
        lattice[step // 2 :: step, step // 2 :: step] = True
        flat = np.flatnonzero(reach & lattice & (routes.dist_m >= self.scenario.planner.min_path_m))
        return flat

    def _plan(self) -> bool:
        self.replans += 1
        routes = self._routes()
        if self.method == "frontier":
            target = self._nearest_frontier(routes)
        else:
            target = self._best_location(routes)
        if target < 0:
            self._path = None
            return False
        poses = routes.path_to(target)
        self.follower.set_path(poses, np.ones(len(poses), dtype=np.int8))
        self._path = poses
        self.sink.log_path(self.t_s, poses)
        return True

    def _score_candidates(self, routes: GridRoutes, flat: np.ndarray, method: str) -> PathScore:
        xy = routes.cell_xy(flat)
        cand = np.column_stack([xy, np.zeros(len(flat))])
        tree = StarTree.build(self.world.pose.copy(), cand, routes.dist_m.ravel()[flat])
        return score_tree(tree, self.grid, self.scenario, method)  # type: ignore[arg-type]

    def _best_location(self, routes: GridRoutes) -> int:
        flat = self._candidates(routes)
        if flat.size == 0:
            return -1
        for m in self.time_methods:
            self._record_timing(self._score_candidates(routes, flat, m))
        score = self._score_candidates(routes, flat, self.method)
        self._record_timing(score)
        gain = score.path_mi[1:]
        dist = routes.dist_m.ravel()[flat]
        rate = gain / np.maximum(dist, 1e-9)
        self.sink.log_scores(self.t_s, routes.cell_xy(flat), rate)
        best = int(np.argmax(rate))
        if not rate[best] > _MIN_INFO_PER_M:
            return -1
        return int(flat[best])

    def _nearest_frontier(self, routes: GridRoutes) -> int:
        """Nearest frontier cluster by Dijkstra distance (§VI.B's baseline, as in Charrow et al.):
        the closest traversable cell, at least `min_path_m` away, from which a cluster of at least
        three frontier cells lies within `frontier_reach_m` (well inside the lidar's range)."""
        frontier = self.frontier_mask()
        labels, k = ndi.label(frontier, structure=np.ones((3, 3), bool))
        if k == 0:
            return -1
        sizes = np.bincount(labels.ravel())
        big = np.isin(labels, np.flatnonzero(sizes >= 3)[1:] if sizes.size > 1 else [])
        reach = np.isfinite(routes.dist_m) & routes.traversable
        # Cells within the reach of a frontier cell: one Euclidean distance transform.
        near = ndi.distance_transform_edt(~big) * routes.res <= self.frontier_reach_m
        ok = near & reach & (routes.dist_m >= self.scenario.planner.min_path_m)
        dist = np.where(ok, routes.dist_m, np.inf)
        flat = int(np.argmin(dist))
        return flat if np.isfinite(dist.ravel()[flat]) else -1

    def _path_still_valid(self) -> bool:
        if self._path is None:
            return False
        g = self.grid
        iy, ix = g.world_to_cell(self._path[:, 0], self._path[:, 1])
        return bool(np.all(g.free_mask()[iy, ix]))
