"""Beam traversal of the occupancy grid: the cells a lidar beam crosses and their boundaries.

A beam from the sensor at (x, y) along the angle theta crosses cells 1..n; cell i is crossed between
the distances l_i and l_{i+1} from the sensor, with l_1 = 0 (the first cell is the one containing
the sensor) and l_{n+1} = the range, or where the beam leaves the grid. These are the o_i (here `p`)
and l_i (here `edges`) of the paper's beam model (§III, Fig. 1 of Zhang et al., ICRA 2019) and
exactly what `carexplore.mi.evaluate` takes.

`traverse` walks the grid with the Amanatides–Woo digital differential analyser ("A fast voxel
traversal algorithm for ray tracing", Eurographics 1987): it steps to whichever cell boundary, x or
y, the ray reaches first, so each crossed cell costs a comparison and a multiply. `traverse_uniform`
samples the beam at a constant step instead, giving the equal-width cells that Uniform-FSMI
(Theorem 4) assumes. The same kernel `_dda` drives the occupancy update in `carexplore.grid`.

Conventions (INTERFACES.md): the grid is (ny, nx), cell (iy, ix) covers
x in [x0 + ix*res, x0 + (ix+1)*res), y likewise; the flat index is iy*nx + ix.

Degenerate geometry: a ray through a cell corner (or starting on a cell boundary and heading away
from the cell that contains it) meets cells for a zero length. Such slivers, shorter than
`_SLIVER_FRACTION * res`, are skipped (at a corner the traversal steps diagonally), so edges are
strictly increasing. A beam whose sensor lies outside the grid has n = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

# Cells crossed for less than this fraction of a cell width are skipped (float round-off at corners
# and on boundaries; 1e-8 * 0.05 m = 0.5 nm, far below any length that matters).
_SLIVER_FRACTION = 1e-8


@dataclass(frozen=True)
class BeamBatch:
    """Padded beams, one per row (B beams, at most N cells each).

    p:     (B, N) float64  occupancy probability of each crossed cell, nearest first (0 in padding)
    edges: (B, N+1) float64 [m]  boundary distances l_1 = 0 < l_2 < ... < l_{n+1}; padding repeats
           l_{n+1}
    n:     (B,) int64  cells used in each row
    cells: (B, N) int64  flat cell index iy*nx + ix of each crossed cell (-1 in padding)
    """

    p: NDArray[np.float64]
    edges: NDArray[np.float64]
    n: NDArray[np.int64]
    cells: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.n.shape[0])


@njit(cache=True)
def _dda(ny, nx, x0, y0, res, x, y, angle, length, cells, edges):
    """Amanatides–Woo traversal of one beam; writes cells[0:n], edges[0:n+1] and returns n.

    The beam starts at (x, y) [m], points along `angle` [rad] and is `length` [m] long; it stops
    early where it leaves the (ny, nx) grid with lower-left corner (x0, y0) and cell size res [m].
    cells must hold at least n and edges n + 1 entries: n <= ceil(sqrt(2) * length / res) + 2
    (a beam crosses at most |dx|/res + |dy|/res + 2 cells); if they are shorter the beam is cut.

    Each boundary distance is computed directly from the cell index (not accumulated), so edges
    are exact to round-off. A boundary within `_SLIVER_FRACTION * res` of the end counts as the
    end: the last cell is the one the beam is in when it arrives there (the sensor's side).
    """
    ix = int(math.floor((x - x0) / res))
    iy = int(math.floor((y - y0) / res))
    if ix < 0 or ix >= nx or iy < 0 or iy >= ny or cells.shape[0] == 0:
        edges[0] = 0.0
        return 0
    dx = math.cos(angle)
    dy = math.sin(angle)
    eps = _SLIVER_FRACTION * res
    step_x = 1 if dx > 0.0 else -1
    step_y = 1 if dy > 0.0 else -1
    # 1/|d| is +inf along an axis; tmax_* stays +inf and that axis never steps.
    inv_dx = 1.0 / dx if dx != 0.0 else math.inf
    inv_dy = 1.0 / dy if dy != 0.0 else math.inf
    cap = min(cells.shape[0], edges.shape[0] - 1)
    n = 0
    t_in = 0.0
    edges[0] = 0.0
    while True:
        # Distance to the next x and y boundaries of the current cell.
        if dx != 0.0:
            bx = x0 + (ix + 1) * res if step_x > 0 else x0 + ix * res
            tmax_x = (bx - x) * inv_dx
        else:
            tmax_x = math.inf
        if dy != 0.0:
            by = y0 + (iy + 1) * res if step_y > 0 else y0 + iy * res
            tmax_y = (by - y) * inv_dy
        else:
            tmax_y = math.inf
        t_out = min(tmax_x, tmax_y)
        if t_out >= length - eps:
            cells[n] = iy * nx + ix
            edges[n + 1] = length
            return n + 1
        if t_out - t_in > eps:
            cells[n] = iy * nx + ix
            edges[n + 1] = t_out
            n += 1
            t_in = t_out
            if n == cap:
                return n
        # Step every axis whose boundary is (within eps) the nearest: diagonal through corners.
        if tmax_x - t_out <= eps:
            ix += step_x
        if tmax_y - t_out <= eps:
            iy += step_y
        if ix < 0 or ix >= nx or iy < 0 or iy >= ny:
            return n


@njit(cache=True)
def _fill_probabilities(prob_flat, stop_tolerance, n, p, cells, edges):
    """Look up p for cells[0:n]; cut the beam after the first cell where the probability that it
    passes every cell so far, prod(1 - p_i), drops below stop_tolerance. Returns the new n."""
    passes = 1.0
    for k in range(n):
        pk = prob_flat[cells[k]]
        p[k] = pk
        passes *= 1.0 - pk
        if passes < stop_tolerance:
            return k + 1
    return n


@njit(cache=True)
def _pad(n, p, cells, edges):
    """Padding of one row past n: p = 0, cells = -1, edges repeat l_{n+1}."""
    last = edges[n]
    for k in range(n, p.shape[0]):
        p[k] = 0.0
        cells[k] = -1
        edges[k + 1] = last


@njit(cache=True)
def _traverse_kernel(
    prob, x0, y0, res, xs, ys, angles, range_m, stop_tolerance, p, edges, n, cells
):
    """Amanatides–Woo traversal of every beam b into row b of the preallocated outputs."""
    ny, nx = prob.shape
    prob_flat = prob.ravel()
    for b in range(xs.shape[0]):
        nb = _dda(ny, nx, x0, y0, res, xs[b], ys[b], angles[b], range_m, cells[b], edges[b])
        nb = _fill_probabilities(prob_flat, stop_tolerance, nb, p[b], cells[b], edges[b])
        n[b] = nb
        _pad(nb, p[b], cells[b], edges[b])


@njit(cache=True)
def _traverse_uniform_kernel(
    prob, x0, y0, res, xs, ys, angles, range_m, step_m, stop_tolerance, p, edges, n, cells
):
    """Constant-step sampling: cell k covers [k*step, (k+1)*step) and takes the grid cell that
    contains its midpoint; the beam ends at the last full step within range_m, before the first
    midpoint outside the grid, or by stop_tolerance."""
    ny, nx = prob.shape
    prob_flat = prob.ravel()
    n_steps = min(p.shape[1], int(math.floor(range_m / step_m + 1e-9)))
    for b in range(xs.shape[0]):
        dx = math.cos(angles[b])
        dy = math.sin(angles[b])
        edges[b, 0] = 0.0
        passes = 1.0
        nb = 0
        for k in range(n_steps):
            t_mid = (k + 0.5) * step_m
            ix = int(math.floor((xs[b] + t_mid * dx - x0) / res))
            iy = int(math.floor((ys[b] + t_mid * dy - y0) / res))
            if ix < 0 or ix >= nx or iy < 0 or iy >= ny:
                break
            c = iy * nx + ix
            cells[b, k] = c
            p[b, k] = prob_flat[c]
            edges[b, k + 1] = (k + 1) * step_m
            nb = k + 1
            passes *= 1.0 - prob_flat[c]
            if passes < stop_tolerance:
                break
        n[b] = nb
        _pad(nb, p[b], cells[b], edges[b])


def max_cells(range_m: float, resolution_m: float) -> int:
    """Most cells a 2D DDA beam of range_m can cross on a grid of resolution_m."""
    return int(math.ceil(math.sqrt(2.0) * range_m / resolution_m)) + 2


def _check_inputs(prob, origin_xy_m, resolution_m, x_m, y_m, angle_rad, range_m, stop_tolerance):
    """Validate and convert the arguments common to both traversals."""
    prob = np.ascontiguousarray(prob, dtype=np.float64)
    if prob.ndim != 2 or prob.size == 0:
        raise ValueError(f"prob: expected a non-empty (ny, nx) array, got shape {prob.shape}")
    if not (prob.min() >= 0.0 and prob.max() <= 1.0):
        raise ValueError("prob: occupancy probabilities must lie in [0, 1] (and not be NaN)")
    x0, y0 = (float(v) for v in np.asarray(origin_xy_m, dtype=np.float64).reshape(2))
    res = float(resolution_m)
    if not (res > 0.0 and math.isfinite(res)):
        raise ValueError(f"resolution_m: must be a positive finite cell size, got {resolution_m}")
    if not (float(range_m) > 0.0 and math.isfinite(float(range_m))):
        raise ValueError(f"range_m: must be a positive finite beam length, got {range_m}")
    if not (float(stop_tolerance) >= 0.0):
        raise ValueError(f"stop_tolerance: must be >= 0 (0 disables it), got {stop_tolerance}")
    xs = np.ascontiguousarray(x_m, dtype=np.float64).reshape(-1)
    ys = np.ascontiguousarray(y_m, dtype=np.float64).reshape(-1)
    angles = np.ascontiguousarray(angle_rad, dtype=np.float64).reshape(-1)
    if not (xs.shape == ys.shape == angles.shape):
        raise ValueError(
            f"x_m, y_m, angle_rad: need one value per beam each, got shapes "
            f"{np.shape(x_m)}, {np.shape(y_m)}, {np.shape(angle_rad)}"
        )
    if not (np.isfinite(xs).all() and np.isfinite(ys).all() and np.isfinite(angles).all()):
        raise ValueError("x_m, y_m, angle_rad: beam poses must be finite")
    return prob, x0, y0, res, xs, ys, angles


def _allocate(n_beams: int, n_max: int):
    p = np.empty((n_beams, n_max), dtype=np.float64)
    edges = np.empty((n_beams, n_max + 1), dtype=np.float64)
    n = np.empty(n_beams, dtype=np.int64)
    cells = np.empty((n_beams, n_max), dtype=np.int64)
    return p, edges, n, cells


def _trimmed(p, edges, n, cells) -> BeamBatch:
    """Drop padding columns no row uses (worth a copy only when it saves a good part)."""
    used = int(n.max()) if n.size else 0
    width = max(used, 1)
    if width < 0.75 * p.shape[1]:
        p = np.ascontiguousarray(p[:, :width])
        edges = np.ascontiguousarray(edges[:, : width + 1])
        cells = np.ascontiguousarray(cells[:, :width])
    return BeamBatch(p=p, edges=edges, n=n, cells=cells)


def traverse(
    prob: NDArray[np.float64],
    origin_xy_m,
    resolution_m: float,
    x_m,
    y_m,
    angle_rad,
    range_m: float,
    *,
    stop_tolerance: float = 0.0,
) -> BeamBatch:
    """Cells crossed by each beam and their boundary distances (Amanatides–Woo), in one batch.

    prob (ny, nx) occupancy probabilities; origin_xy_m = (x0, y0) [m] the grid's lower-left corner;
    x_m, y_m [m], angle_rad [rad]: (B,) sensor position and world-frame direction of each beam.
    A beam ends at range_m [m] or where it leaves the grid; with stop_tolerance > 0 it ends after
    the first cell where P(beam passes every cell so far) = prod(1 - p_i) < stop_tolerance.
    Returns a BeamBatch whose width N is at most max_cells(range_m, resolution_m) (trimmed towards
    the longest beam when that saves a quarter or more).
    """
    prob, x0, y0, res, xs, ys, angles = _check_inputs(
        prob, origin_xy_m, resolution_m, x_m, y_m, angle_rad, range_m, stop_tolerance
    )
    p, edges, n, cells = _allocate(xs.shape[0], max_cells(float(range_m), res))
    _traverse_kernel(
        prob, x0, y0, res, xs, ys, angles, float(range_m), float(stop_tolerance), p, edges, n, cells
    )
    return _trimmed(p, edges, n, cells)


def traverse_uniform(
    prob: NDArray[np.float64],
    origin_xy_m,
    resolution_m: float,
    x_m,
    y_m,
    angle_rad,
    range_m: float,
    step_m: float,
    *,
    stop_tolerance: float = 0.0,
) -> BeamBatch:
    """Constant-step beam cells for Uniform-FSMI (Theorem 4: all cells of width step_m [m]).

    Cell k covers [k*step_m, (k+1)*step_m) along the beam and its p is that of the grid cell
    containing the midpoint (k + 1/2)*step_m; `cells` holds that grid cell (consecutive cells of a
    beam may share one grid cell when step_m < resolution_m). A beam has floor(range_m / step_m)
    cells, fewer if a midpoint leaves the grid or stop_tolerance cuts it (as in `traverse`).
    """
    prob, x0, y0, res, xs, ys, angles = _check_inputs(
        prob, origin_xy_m, resolution_m, x_m, y_m, angle_rad, range_m, stop_tolerance
    )
    step = float(step_m)
    if not (step > 0.0 and step <= float(range_m)):
        raise ValueError(f"step_m: must be in (0, range_m = {range_m}], got {step_m}")
    n_max = max(int(math.floor(float(range_m) / step + 1e-9)), 1)
    p, edges, n, cells = _allocate(xs.shape[0], n_max)
    _traverse_uniform_kernel(
        prob,
        x0,
        y0,
        res,
        xs,
        ys,
        angles,
        float(range_m),
        step,
        float(stop_tolerance),
        p,
        edges,
        n,
        cells,
    )
    return _trimmed(p, edges, n, cells)
