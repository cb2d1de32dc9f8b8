"""Nearest-frontier exploration, the baseline of §VI.B (as in Charrow et al. [14]).

Frontier cells are known-free cells with an unknown 4-neighbour (`OccupancyGrid.frontier_mask`),
or for the car the unknown cells beside them (`Explorer.frontier_targets`). They are clustered by
8-connectivity, through `links` cells and across gaps of up to `bridge_cells` cells
(`frontier_labels`), and clusters smaller than a minimum size are dropped (single cells flicker
with sensor noise). The robot drives to the nearest cluster by *path length*: of the planner's
tree vertices from which some cluster would be in view (a cluster cell within `reach_m`, and
inside the sensor's field of view when one is given), the one with the smallest tree cost is
chosen, so the same planner and path follower drive to it.

Pure functions on arrays; the grid class is not needed (pass the mask, origin and resolution).
`frontier_labels` is the one clustering: `frontier_clusters`, `clustered_frontier` (the ground
robot and the global goals of `explore.strategies`) and `choose_frontier_vertex` all use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage as ndi
from scipy.spatial import cKDTree

from carexplore.mapping.frame import GridFrame
from carexplore.mapping.grid import check_mask_args
from carexplore.plan.tree import Tree

_EIGHT = np.ones((3, 3), dtype=bool)  # 8-connectivity structure for ndimage.label


class FrontierCluster(NamedTuple):
    """One cluster of frontier cells: centroid [m] (2,), size in cells, cell centres [m] (n,2)."""

    centroid_xy: NDArray[np.float64]
    n_cells: int
    cell_xy: NDArray[np.float64]


@dataclass(frozen=True)
class FrontierChoice:
    """What `choose_frontier_vertex` picked: the cluster index into `clusters` (-1: none in view
    from any vertex), the chosen vertex's tree cost [m] (inf if none) and every cluster."""

    cluster: int
    cost_m: float
    clusters: list[FrontierCluster]


def _check_mask(
    frontier_mask: object,
    origin_xy_m: object,
    resolution_m: object,
) -> tuple[NDArray[np.bool_], NDArray[np.float64], float]:
    return check_mask_args(
        frontier_mask, origin_xy_m, resolution_m, "frontier_mask", "grid.frontier_mask()"
    )


def frontier_labels(
    frontier_mask: NDArray[np.bool_],
    min_cluster_cells: int,
    bridge_cells: int = 0,
    links: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.int32], NDArray[np.int64]]:
    """The frontier clustering: scipy.ndimage.label of the frontier cells by 8-connectivity,
    where a chain of `links` cells ((ny, nx) bool; not frontier cells themselves) and a gap of
    up to `bridge_cells` cells between two frontier cells (along a row, a column or a
    diagonal) still join them.
    Returns (labels (ny, nx), 0 = not frontier, k = cluster k; keep (n+1,) bool, which labels
    have at least `min_cluster_cells` frontier cells (keep[0] is False)).

    Why: the car's frontier cells are the never-observed side of the frontier
    (`Explorer.frontier_targets`), and along the edge of a scan single cells that one beam
    grazed (observed, leaning free, not yet known free) break that line into pieces of 1-4
    cells, each under the robot-sized minimum (the unseen 30 m ring, frontier, seed 0, 83 s: a
    1.3 m frontier of 45 cells in 17 pieces, none counted, so the car drove 38 m back to an
    older one). `links` = those grazed cells (`Explorer.frontier_links`) joins exactly such
    pieces. `bridge_cells` joins any pieces that close, a wall between them or not: each cell
    is dilated by bridge_cells // 2 before labelling, which joins cells up to
    2 (bridge_cells // 2) + 1 apart (Chebyshev: an odd gap is bridged as the even one below
    it). The labels and sizes are of the frontier cells alone."""
    if not (isinstance(min_cluster_cells, int | np.integer) and min_cluster_cells >= 1):
        raise ValueError(f"min_cluster_cells: expected an integer >= 1, got {min_cluster_cells!r}")
    if not (isinstance(bridge_cells, int | np.integer) and bridge_cells >= 0):
        raise ValueError(f"bridge_cells: expected an integer >= 0, got {bridge_cells!r}")
    mask = np.asarray(frontier_mask, dtype=bool)
    grown = mask
    if links is not None:
        links = np.asarray(links, dtype=bool)
        if links.shape != mask.shape:
            raise ValueError(f"links: expected shape {mask.shape}, got {links.shape}")
        grown = mask | links
    if bridge_cells >= 2:
        grown = ndi.binary_dilation(grown, structure=_EIGHT, iterations=int(bridge_cells) // 2)
    labels, n = ndi.label(grown, structure=_EIGHT)
    labels[~mask] = 0
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    keep = sizes >= min_cluster_cells
    keep[0] = False
    return labels, keep


def clustered_frontier(
    frontier_mask: NDArray[np.bool_],
    min_cluster_cells: int,
    bridge_cells: int = 0,
    links: NDArray[np.bool_] | None = None,
) -> NDArray[np.bool_]:
    """(ny, nx) bool: the frontier cells that belong to a cluster of >= `min_cluster_cells`
    (`frontier_labels`)."""
    labels, keep = frontier_labels(
        np.asarray(frontier_mask, dtype=bool), min_cluster_cells, bridge_cells, links
    )
    return keep[labels]


def frontier_clusters(
    frontier_mask: NDArray[np.bool_],
    origin_xy_m: NDArray[np.float64],
    resolution_m: float,
    min_cluster_cells: int = 1,
    bridge_cells: int = 0,
    links: NDArray[np.bool_] | None = None,
) -> list[FrontierCluster]:
    """Clusters of frontier cells (`frontier_labels`) with at least `min_cluster_cells` cells,
    in scipy.ndimage.label order (row-major by each cluster's first cell)."""
    mask, origin, res = _check_mask(frontier_mask, origin_xy_m, resolution_m)
    labels, keep = frontier_labels(mask, min_cluster_cells, bridge_cells, links)
    n = len(keep) - 1
    if n == 0:
        return []
    frame = GridFrame.of(mask, origin, res)
    iy, ix = np.nonzero(labels)
    lab = labels[iy, ix] - 1
    order = np.argsort(lab, kind="stable")
    counts = np.bincount(lab, minlength=n)
    bounds = np.concatenate([[0], np.cumsum(counts)])
    xy = frame.cell_to_world(iy, ix)[order]
    out = []
    for k in range(n):
        if not keep[k + 1]:
            continue
        cells = xy[bounds[k] : bounds[k + 1]]
        out.append(FrontierCluster(cells.mean(axis=0), int(counts[k]), cells))
    return out


def in_view(
    sensor_xy: NDArray[np.float64],
    heading_rad: float,
    cells_xy: NDArray[np.float64],
    reach_m: float,
    fov_rad: float | None,
) -> NDArray[np.bool_]:
    """(n,) bool: which cells lie within `reach_m` of the sensor and, if `fov_rad` is given,
    within +-fov/2 of its heading (the rule of `choose_frontier_vertex`)."""
    d = np.asarray(cells_xy, dtype=np.float64) - np.asarray(sensor_xy, dtype=np.float64)
    ok = np.hypot(d[:, 0], d[:, 1]) <= reach_m
    if fov_rad is not None:
        ok &= _in_field(d, heading_rad, fov_rad)
    return ok


def _in_field(d: NDArray[np.float64], heading_rad: float, fov_rad: float) -> NDArray[np.bool_]:
    """(n,) bool: which offsets `d` (n, 2) from the sensor lie within +-fov/2 of its heading."""
    bearing = np.arctan2(d[:, 1], d[:, 0]) - heading_rad
    bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
    return np.abs(bearing) <= 0.5 * fov_rad


def line_of_sight(
    clear: NDArray[np.bool_],
    frame: GridFrame,
    from_xy: NDArray[np.float64],
    to_xy: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """(n,) bool: whether each segment from_xy[i] -> to_xy[i] runs over `clear` cells from its
    start to within one cell of its end (samples every half cell; the end cell itself is not
    tested). A cell behind an occupied or unknown one is not in sight."""
    a = np.asarray(from_xy, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(to_xy, dtype=np.float64).reshape(-1, 2)
    out = np.ones(len(b), dtype=bool)
    if len(b) == 0:
        return out
    a = np.broadcast_to(a, b.shape)
    d = b - a
    dist = np.hypot(d[:, 0], d[:, 1])
    res = frame.resolution_m
    n = max(2, int(math.ceil(float(dist.max()) / (0.5 * res))) + 1)
    stop = np.clip(1.0 - res / np.maximum(dist, 1e-12), 0.0, 1.0)[:, None]
    t = np.linspace(0.0, 1.0, n)[None, :] * stop
    iy, ix = frame.world_to_cell(a[:, :1] + d[:, :1] * t, a[:, 1:] + d[:, 1:] * t)
    inside = frame.contains(iy, ix)
    iy, ix = frame.clip(iy, ix)
    return np.all(inside & clear[iy, ix], axis=1)


def choose_frontier_vertex(
    tree: Tree,
    frontier_mask: NDArray[np.bool_],
    origin_xy_m: NDArray[np.float64],
    resolution_m: float,
    *,
    reach_m: float,
    min_cluster_cells: int,
    bridge_cells: int = 0,
    links: NDArray[np.bool_] | None = None,
    fov_rad: float | None = None,
    sensor_offset_m: float = 0.0,
    min_cost_m: float = 0.0,
    preferred_cost_m: float = 0.0,
    sight_mask: NDArray[np.bool_] | None = None,
    cost_m: NDArray[np.float64] | None = None,
) -> tuple[int, FrontierChoice]:
    """The tree vertex with the smallest cost (`cost_m` (V,) [m], by default the tree's path
    length from the root; ties: lowest index) from which a frontier cluster would be in view,
    and what it sees; (-1, ...) if none.

    In view: some cell of a cluster lies within `reach_m` of the sensor, at `sensor_offset_m`
    ahead of the vertex pose along its heading, and, if `fov_rad` is given, within +-fov/2 of
    the heading. The root (the robot itself) and vertices cheaper than `min_cost_m` are not
    candidates: the robot is to go somewhere. Vertices at least `preferred_cost_m` along come
    first (cheapest first), the cheaper ones only when none of those sees a frontier. The
    chosen cluster is the nearest one in view.
    With `sight_mask` ((ny, nx) bool, e.g. the known-free cells), a cell is in view only with
    a `line_of_sight` over it: a frontier behind a wall (range noise can free cells past a
    wall's face) is not seen.
    """
    if not (math.isfinite(reach_m) and reach_m > 0):
        raise ValueError(f"reach_m: expected a positive distance [m], got {reach_m!r}")
    if fov_rad is not None and not (0 < fov_rad <= 2 * math.pi):
        raise ValueError(f"fov_rad: expected 0 < fov <= 2 pi [rad], got {fov_rad!r}")
    clusters = frontier_clusters(
        frontier_mask, origin_xy_m, resolution_m, min_cluster_cells, bridge_cells, links
    )
    none = (-1, FrontierChoice(-1, math.inf, clusters))
    poses = np.asarray(tree.poses, dtype=np.float64)
    cost = np.asarray(tree.cost_m if cost_m is None else cost_m, dtype=np.float64)
    if cost.shape != (len(poses),):
        raise ValueError(f"cost_m: expected one cost per vertex ({len(poses)}), got {cost.shape}")
    if not clusters or len(poses) < 2:
        return none
    cells = np.concatenate([c.cell_xy for c in clusters])
    owner = np.repeat(np.arange(len(clusters)), [c.n_cells for c in clusters])
    kd = cKDTree(cells)
    sensor = poses[:, :2] + sensor_offset_m * np.column_stack(
        [np.cos(poses[:, 2]), np.sin(poses[:, 2])]
    )
    candidates = np.flatnonzero((np.arange(len(poses)) > 0) & (cost >= min_cost_m))
    # cheapest first, those at least preferred_cost_m along before the others
    order = np.lexsort((cost[candidates], cost[candidates] < preferred_cost_m))
    candidates = candidates[order]
    frame = None if sight_mask is None else GridFrame.of(sight_mask, origin_xy_m, resolution_m)
    for v in candidates:
        near = kd.query_ball_point(sensor[v], reach_m)
        if not near:
            continue
        near = np.asarray(near)
        d = cells[near] - sensor[v]
        if fov_rad is not None:
            keep = _in_field(d, poses[v, 2], fov_rad)
            near, d = near[keep], d[keep]
            if len(near) == 0:
                continue
        if sight_mask is not None:
            seen = line_of_sight(sight_mask, frame, sensor[v][None, :], cells[near])
            near, d = near[seen], d[seen]
            if len(near) == 0:
                continue
        k = int(owner[near[np.argmin(np.hypot(d[:, 0], d[:, 1]))]])
        return int(v), FrontierChoice(k, float(cost[v]), clusters)
    return none
