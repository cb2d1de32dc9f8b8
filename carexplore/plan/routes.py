"""Routes over the known-free grid: Dijkstra distances and shortest paths (§VI.B).

The ground robot of §VI.B ranks scanning locations by MI per metre of travel distance, where the
distance is a shortest path over the known-free cells that fit the robot; the car uses the same
routes to reach goals beyond its local RRT* tree (global reach). The graph is 8-connected over
*traversable* cells, edge weights in metres, and solved with scipy.sparse.csgraph.dijkstra.

Routes are geometric: they ignore the car's heading and turning radius. The car never drives a
route as such; it drives checked Reeds-Shepp edges of its tree toward lower route distance
(`explore.strategies`), so a route only ranks goals and points the way.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.ndimage as ndi
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from carexplore.config import RobotConfig
from carexplore.mapping.frame import GridFrame
from carexplore.plan.frontier import line_of_sight

_SQRT2 = math.sqrt(2.0)


def fit_radius_m(robot: RobotConfig, margin_m: float) -> float:
    """[m] the radius of the disk a route cell must clear: the ground robot's body, or the car's
    half-width (it passes a gap along its axis), inflated by `margin_m`."""
    if robot.kind == "ground":
        return robot.radius_m + margin_m
    return 0.5 * robot.width_m + margin_m


def body_center_offset_m(robot: RobotConfig) -> float:
    """[m] how far ahead of the pose's reference point (the car's rear axle) the body's centre
    lies; routes are over body centres. 0 for the ground robot."""
    if robot.kind == "ground":
        return 0.0
    return 0.5 * robot.length_m - robot.rear_overhang_m


def traversable_cells(
    free: NDArray[np.bool_], frame: GridFrame, radius_m: float
) -> NDArray[np.bool_]:
    """(ny, nx) bool: free cells whose centre clears every non-free cell centre by `radius_m`
    plus one cell diagonal (a body centre anywhere in the cell then clears every non-free
    cell's square; a cell the map calls free may still hold the tip of a wall that grazing
    beams saw past). Routes are over whole cells, so the slack is a whole cell's diagonal; the
    car planner's validity rule looks up sub-cells and needs half that. Outside the grid is
    blocked."""
    padded = np.pad(free, 1, constant_values=False)
    clearance = ndi.distance_transform_edt(padded)[1:-1, 1:-1] * frame.resolution_m
    return free & (clearance >= radius_m + _SQRT2 * frame.resolution_m)


def grid_graph(
    traversable: NDArray[np.bool_],
    resolution_m: float,
    costly: NDArray[np.bool_] | None = None,
    cost_factor: float = 1.0,
) -> csr_matrix:
    """8-connected graph over traversable cells (flat indices), edge weights in metres; a
    diagonal step needs both its side cells traversable (no corner cutting). A step into or out
    of a `costly` cell weighs `cost_factor` x its length (a place the car failed at: routes
    go round it where another way exists, through it where none does)."""
    ny, nx = traversable.shape
    idx = np.arange(ny * nx).reshape(ny, nx)
    rows, cols, w = [], [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        y0, y1 = max(0, -dy), ny - max(0, dy)
        x0, x1 = max(0, -dx), nx - max(0, dx)
        ok = traversable[y0:y1, x0:x1] & traversable[y0 + dy : y1 + dy, x0 + dx : x1 + dx]
        if dx and dy:
            ok &= traversable[y0 + dy : y1 + dy, x0:x1] & traversable[y0:y1, x0 + dx : x1 + dx]
        rows.append(idx[y0:y1, x0:x1][ok])
        cols.append(idx[y0 + dy : y1 + dy, x0 + dx : x1 + dx][ok])
        step = np.full(int(ok.sum()), resolution_m * math.hypot(dx, dy))
        if costly is not None:
            hit = (costly[y0:y1, x0:x1] | costly[y0 + dy : y1 + dy, x0 + dx : x1 + dx])[ok]
            step[hit] *= cost_factor
        w.append(step)
    r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    n = ny * nx
    return csr_matrix(
        (np.concatenate([ww, ww]), (np.concatenate([r, c]), np.concatenate([c, r]))), shape=(n, n)
    )


def open_distances(
    known_free: NDArray[np.bool_],
    unknown: NDArray[np.bool_],
    frame: GridFrame,
    radius_m: float,
    flat: NDArray[np.int64],
    unknown_cost: float,
) -> NDArray[np.float64]:
    """(n, n) [m] route distances between the cells `flat` (n,) where a disk of `radius_m`
    fits (`traversable_cells`); inf: not connected. With `unknown_cost` > 0 the `unknown`
    cells are passable too, a step into or out of one weighing `unknown_cost` x its length:
    the optimistic distance through space not yet seen, as frontier planners take it (a
    corridor's unseen stretch counts as open); 0: over `known_free` cells alone."""
    flat = np.asarray(flat, dtype=np.int64)
    if flat.size == 0:
        return np.empty((0, 0))
    through = unknown_cost > 0.0
    ok = traversable_cells(known_free | unknown if through else known_free, frame, radius_m)
    ok.ravel()[flat] = True  # a place stands where the robot may stand
    graph = grid_graph(ok, frame.resolution_m, unknown if through else None, unknown_cost)
    return dijkstra(graph, directed=False, indices=flat)[:, flat]


def route_chain(pred: NDArray[np.integer], source: int, flat: int) -> NDArray[np.int64]:
    """Flat indices of the shortest route from `source` to `flat` (source first), by following
    `pred`, the Dijkstra predecessors of a search from `source` (scipy's, -9999 where none)."""
    chain = [int(flat)]
    while chain[-1] != source and chain[-1] >= 0:
        chain.append(int(pred[chain[-1]]))
    if chain[-1] < 0:
        raise ValueError(f"cell {flat} is not reachable from cell {source}")
    return np.asarray(chain[::-1], dtype=np.int64)


class GridRoutes:
    """Dijkstra distances [m] and shortest paths from a start point over the traversable cells.

    free: (ny, nx) bool cells the planner may use; radius_m: `fit_radius_m`; start_xy: where the
    robot's body centre is. The robot stands on its start cell and on the cells its body covers,
    so those count as traversable (within `start_radius_m`) even where the map has narrowed.
    costly, cost_factor: cells whose steps weigh `cost_factor` x their length (`grid_graph`);
    distances are then route costs [m], not lengths."""

    def __init__(
        self,
        free: NDArray[np.bool_],
        frame: GridFrame,
        radius_m: float,
        start_xy: Any,
        *,
        start_radius_m: float = 0.0,
        costly: NDArray[np.bool_] | None = None,
        cost_factor: float = 1.0,
    ) -> None:
        self.frame = frame
        self.traversable = traversable_cells(free, frame, radius_m)
        x, y = float(start_xy[0]), float(start_xy[1])
        iy, ix = frame.clip(*frame.world_to_cell(x, y))
        self.traversable[iy, ix] = True
        if start_radius_m > 0:
            self.traversable |= free & frame.disk_mask(x, y, start_radius_m)
        self.start = int(iy * frame.shape[1] + ix)
        if costly is not None and (cost_factor == 1.0 or not costly.any()):
            costly = None
        self.graph = grid_graph(self.traversable, frame.resolution_m, costly, cost_factor)
        dist, pred = dijkstra(
            self.graph, directed=False, indices=self.start, return_predecessors=True
        )
        self.dist_m = dist.reshape(frame.shape)
        self.pred = pred
        self.reachable = np.isfinite(self.dist_m)
        self._from: tuple[int, NDArray[np.float64]] | None = None  # see distances_from

    def distances_from(self, flat: int) -> NDArray[np.float64]:
        """(ny, nx) [m] route distance of every cell to the cell `flat` (inf: not connected),
        read-only. The last one is kept: a replan asks for its goal's twice (the vertex toward
        it, then whether a turn to face it ends near it)."""
        if self._from is None or self._from[0] != int(flat):
            d = dijkstra(self.graph, directed=False, indices=int(flat)).reshape(self.frame.shape)
            d.setflags(write=False)
            self._from = (int(flat), d)
        return self._from[1]

    def cell_chain(self, flat: int) -> NDArray[np.int64]:
        """Flat indices of the shortest route from the start to `flat` (start first)."""
        return route_chain(self.pred, self.start, flat)

    def path_to(self, flat: int, *, shortcut: bool = False) -> NDArray[np.float64]:
        """(K,3) poses at the route cell centres, start to `flat`, yaw along the motion.

        shortcut: string-pull the 8-connected cell chain into straight legs over traversable
        cells (`shortcut_route`), resampled every cell: a robot that follows the staircase of
        45 deg steps slows down at every step for nothing."""
        xy = self.frame.flat_to_world(self.cell_chain(flat))
        if shortcut:
            xy = shortcut_route(xy, self.traversable, self.frame)
        d = np.diff(xy, axis=0, prepend=xy[:1])
        yaw = np.arctan2(d[:, 1], d[:, 0])
        if len(yaw) > 1:
            yaw[0] = yaw[1]
        return np.column_stack([xy, yaw])


def shortcut_route(
    xy: NDArray[np.float64], clear: NDArray[np.bool_], frame: GridFrame
) -> NDArray[np.float64]:
    """(M,2) the route `xy (K,2)` string-pulled: from each corner, the straight leg to the
    farthest route point in sight over `clear` cells (greedy line-of-sight shortcutting), then
    points every cell along the legs. Start and end are kept; every leg runs over `clear` cells
    (sampled every half cell), so a route over traversable cells stays on them."""
    xy = np.asarray(xy, dtype=np.float64)
    if len(xy) <= 2:
        return xy.copy()
    corners = [0]
    i = 0
    while i < len(xy) - 1:
        ahead = np.arange(i + 1, len(xy))
        seen = line_of_sight(clear, frame, xy[i], xy[ahead])
        seen[0] = True  # the next cell of an 8-connected route is always reachable
        i = int(ahead[np.flatnonzero(seen)[-1]])
        corners.append(i)
    legs = [xy[corners[0]][None, :]]
    for a, b in zip(corners[:-1], corners[1:], strict=True):
        n = max(1, int(math.ceil(math.hypot(*(xy[b] - xy[a])) / frame.resolution_m)))
        t = np.linspace(0.0, 1.0, n + 1)[1:, None]
        legs.append(xy[a] + t * (xy[b] - xy[a]))
    return np.concatenate(legs)
