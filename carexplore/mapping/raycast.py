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
(Theorem 4) assumes. The same kernel `_dda` drives the occupancy update in `mapping.grid`.

Conventions: the grid is (ny, nx), cell (iy, ix) covers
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
def _dda(ny, nx, x0, y0, res, x, y, angle, length, prob_flat, stop_tolerance, cells, edges, p):
    """Amanatides–Woo traversal of one beam; writes cells[0:n], edges[0:n+1], p[0:n], returns n.

    The beam starts at (x, y) [m], points along `angle` [rad] and is `length` [m] long; it stops
    early where it leaves the (ny, nx) grid with lower-left corner (x0, y0) and cell size res [m],
    or after the first cell where prod(1 - p_i) < stop_tolerance. p comes from prob_flat (the grid's
    occupancy probabilities, flat); prob_flat = p = None skips p and the stop test (pure geometry;
    numba prunes the branch at compile time).
    The buffers hold at most `cap` cells; n <= ceil(sqrt(2) * length / res) + 2 (a beam crosses
    at most |dx|/res + |dy|/res + 2 cells), and a beam reaching the cap is cut there.

    Each boundary distance is computed directly from the cell index (not accumulated), so edges
    are exact to round-off. A boundary within `_SLIVER_FRACTION * res` of the end counts as the
    end: the last cell is the one the beam is in when it arrives there (the sensor's side).
    """
    edges[0] = 0.0
    ix = int(math.floor((x - x0) / res))
    iy = int(math.floor((y - y0) / res))
    cap = min(cells.shape[0], edges.shape[0] - 1)
    if ix < 0 or ix >= nx or iy < 0 or iy >= ny or cap == 0:
        return 0
    dx = math.cos(angle)
    dy = math.sin(angle)
    eps = _SLIVER_FRACTION * res
    step_x = 1 if dx > 0.0 else -1
    step_y = 1 if dy > 0.0 else -1
    inv_dx = 1.0 / dx if dx != 0.0 else math.inf
    inv_dy = 1.0 / dy if dy != 0.0 else math.inf
    n = 0
    t_in = 0.0
    passes = 1.0
    while True:
        # Distance to the next x and y boundaries of the current cell (+inf along an axis).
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
            c = iy * nx + ix
            cells[n] = c
            edges[n + 1] = length
            if prob_flat is not None:
                p[n] = prob_flat[c]
            return n + 1
        if t_out - t_in > eps:  # else a sliver: skip the cell
            c = iy * nx + ix
            cells[n] = c
            edges[n + 1] = t_out
            n += 1
            t_in = t_out
            if prob_flat is not None:
                p[n - 1] = prob_flat[c]
                passes *= 1.0 - prob_flat[c]
                if passes < stop_tolerance:
                    return n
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
def dda_beam(
    ny, nx, x0, y0, res, x, y, angle, length, prob_flat, stop_tolerance, cells, edges, p,
    mark=None, threshold=0.0,
):  # fmt: skip
    """`_dda` with fewer operations per cell, bit-identical results (tests/test_raycast.py checks).

    With `mark` (a flat per-cell array, the path scorer's accounted hit probabilities) the beam
    also stops at the first cell c whose hit probability p_c prod_{i<c} (1 - p_i) exceeds
    `threshold` where mark[c] > threshold too, and returns -n (n cells written, c the last):
    the beam-independence rule's shared cell (`plan.scoring`), found while traversing. The hit
    probability is the walk's float expression, so the test is the walk's bit for bit. Rays along
    an axis (left to `_dda`) never stop this way.

    Same arguments, same outputs, same float operations on every value it returns; ~1.4x faster
    on lab beams (benchmarked in carexplore.bench.location). What it leaves out is provably dead:
    - Only the axis that stepped gets its next boundary recomputed (the other one's is unchanged).
    - With d = fl(t_x - t_y): _dda steps x iff d <= eps and y iff -d <= eps (t_out = min of the two;
      fl(a - b) = -fl(b - a)), one subtraction for both tests.
    - The sliver test runs on the first cell only: after a cell is kept, the next boundary is either
      the axis that did not step, whose distance fl(t - t_out) > eps was just tested, or a fresh
      one a whole cell away. So only a sensor on a boundary (the first cell) makes a sliver.
    A ray along an axis (cos or sin exactly 0) is left to `_dda`.
    """
    edges[0] = 0.0
    ix = int(math.floor((x - x0) / res))
    iy = int(math.floor((y - y0) / res))
    cap = min(cells.shape[0], edges.shape[0] - 1)
    if ix < 0 or ix >= nx or iy < 0 or iy >= ny or cap == 0:
        return 0
    dx = math.cos(angle)
    dy = math.sin(angle)
    if dx == 0.0 or dy == 0.0:
        return _dda(
            ny, nx, x0, y0, res, x, y, angle, length, prob_flat, stop_tolerance, cells, edges, p
        )
    eps = _SLIVER_FRACTION * res
    step_x = 1 if dx > 0.0 else -1
    step_y = 1 if dy > 0.0 else -1
    off_x = 1 if dx > 0.0 else 0  # the cell's far boundary is x0 + (ix + off_x) * res
    off_y = 1 if dy > 0.0 else 0
    inv_dx = 1.0 / dx
    inv_dy = 1.0 / dy
    lend = length - eps
    tx = (x0 + (ix + off_x) * res - x) * inv_dx
    ty = (y0 + (iy + off_y) * res - y) * inv_dy
    t_out = min(tx, ty)
    if not (t_out > eps) and t_out < lend:  # the first cell is a sliver: skip it as _dda does
        if tx - t_out <= eps:
            ix += step_x
            if ix < 0 or ix >= nx:
                return 0
            tx = (x0 + (ix + off_x) * res - x) * inv_dx
        if ty - t_out <= eps:
            iy += step_y
            if iy < 0 or iy >= ny:
                return 0
            ty = (y0 + (iy + off_y) * res - y) * inv_dy
    c = iy * nx + ix
    c_step_y = step_y * nx
    n = 0
    passes = 1.0
    while True:
        d = tx - ty
        t_out = tx if d < 0.0 else ty
        if t_out >= lend:
            cells[n] = c
            edges[n + 1] = length
            if prob_flat is not None:
                p[n] = prob_flat[c]
                if mark is not None:
                    if prob_flat[c] * passes > threshold and mark[c] > threshold:
                        return -(n + 1)
            return n + 1
        cells[n] = c
        edges[n + 1] = t_out
        n += 1
        if prob_flat is not None:
            pc = prob_flat[c]
            p[n - 1] = pc
            if mark is not None:
                if pc * passes > threshold and mark[c] > threshold:
                    return -n
            passes *= 1.0 - pc
            if passes < stop_tolerance:
                return n
        if n == cap:
            return n
        if d <= eps:
            ix += step_x
            c += step_x
            if ix < 0 or ix >= nx:
                return n
            tx = (x0 + (ix + off_x) * res - x) * inv_dx
        if d >= -eps:
            iy += step_y
            c += c_step_y
            if iy < 0 or iy >= ny:
                return n
            ty = (y0 + (iy + off_y) * res - y) * inv_dy


@njit(cache=True)
def sample_beam(
    ny, nx, x0, y0, res, x, y, angle, n_steps, step_m, prob_flat, stop_tolerance, cells, edges, p,
    own=None, mark=None, threshold=0.0, floor=-1.0,
):  # fmt: skip
    """Constant-step sampling of one beam: cell k covers [k*step, (k+1)*step) and takes the grid
    cell containing its midpoint; ends after n_steps cells, before the first midpoint outside the
    grid, or after the first cell where prod(1 - p_i) < stop_tolerance. Returns n.

    With `own` and `mark` (flat per-cell arrays: the path scorer's scratch and accounted hit
    probabilities) the hit probability p_k prod_{i<k} (1 - p_i) of each cell with p > `floor`
    is added to own[c] (a grid cell met twice sums both), and the beam stops at the first cell
    where own[c] and mark[c] both exceed `threshold`, returning -n: the independence rule's
    shared cell, found while sampling (own only grows, so the first time it passes is as good as
    the end; `floor` is a p below which own cannot pass). The caller zeroes own again at the
    cells[0:n] with p > floor."""
    edges[0] = 0.0
    dx = math.cos(angle)
    dy = math.sin(angle)
    passes = 1.0
    for k in range(min(n_steps, cells.shape[0])):
        t_mid = (k + 0.5) * step_m
        ix = int(math.floor((x + t_mid * dx - x0) / res))
        iy = int(math.floor((y + t_mid * dy - y0) / res))
        if ix < 0 or ix >= nx or iy < 0 or iy >= ny:
            return k
        c = iy * nx + ix
        cells[k] = c
        p[k] = prob_flat[c]
        edges[k + 1] = (k + 1) * step_m
        if own is not None and mark is not None and prob_flat[c] > floor:
            own[c] += prob_flat[c] * passes
            if own[c] > threshold and mark[c] > threshold:
                return -(k + 1)
        passes *= 1.0 - prob_flat[c]
        if passes < stop_tolerance:
            return k + 1
    return min(n_steps, cells.shape[0])


@njit(cache=True)
def _pad_row(nb, p, edges, cells):
    """Padding of one row past its n: p = 0, cells = -1, edges repeat l_{n+1}."""
    last = edges[nb]
    for k in range(nb, p.shape[0]):
        p[k] = 0.0
        cells[k] = -1
        edges[k + 1] = last


# The two batch kernels differ only in the per-beam function; one kernel choosing at run time was
# measurably slower (~15%), so each has its own loop. With count_only, only n is wanted: p, edges
# and cells are one scratch row that every beam reuses (the first pass that sizes the outputs).


@njit(cache=True)
def _dda_kernel(count_only, prob, x0, y0, res, xs, ys, angles, range_m, tol, p, edges, n, cells):
    """`_dda` of beam b into row b of the outputs, padded."""
    ny, nx = prob.shape
    flat = prob.ravel()
    for b in range(xs.shape[0]):
        r = 0 if count_only else b
        nb = _dda(
            ny,
            nx,
            x0,
            y0,
            res,
            xs[b],
            ys[b],
            angles[b],
            range_m,
            flat,
            tol,
            cells[r],
            edges[r],
            p[r],
        )
        n[b] = nb
        if not count_only:
            _pad_row(nb, p[b], edges[b], cells[b])


@njit(cache=True)
def _uniform_kernel(
    count_only, prob, x0, y0, res, xs, ys, angles, range_m, step_m, tol, p, edges, n, cells
):
    """`sample_beam` of beam b into row b of the outputs, padded."""
    ny, nx = prob.shape
    flat = prob.ravel()
    n_steps = int(math.floor(range_m / step_m + 1e-9))
    for b in range(xs.shape[0]):
        r = 0 if count_only else b
        nb = sample_beam(
            ny,
            nx,
            x0,
            y0,
            res,
            xs[b],
            ys[b],
            angles[b],
            n_steps,
            step_m,
            flat,
            tol,
            cells[r],
            edges[r],
            p[r],
        )
        n[b] = nb
        if not count_only:
            _pad_row(nb, p[b], edges[b], cells[b])


def beam_angles(fov_rad: float, n_beams: int) -> NDArray[np.float64]:
    """(n_beams,) beam directions [rad] relative to the sensor's heading, centred on 0: the one
    beam-angle rule of the lidar (`sim.lidar`) and of the scored beams (`plan.scoring`).

    A field of view under 2 pi spans [-fov/2, fov/2] with both ends included (as a Hokuyo's first
    and last step); a full circle spaces the beams 2 pi / n apart from -pi, without repeating
    the end point. A single beam looks straight ahead (0), whatever the field of view: centred on
    the heading, not at -pi behind it."""
    n = int(n_beams)
    if n < 1:
        raise ValueError(f"n_beams: must be >= 1, got {n_beams}")
    fov = float(fov_rad)
    if n == 1:
        return np.zeros(1)
    if fov >= 2.0 * math.pi - 1e-9:
        return -math.pi + 2.0 * math.pi * np.arange(n) / n
    return np.linspace(-0.5 * fov, 0.5 * fov, n)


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


def _run(kernel, args, n_beams, stop_tolerance, n_max):
    """Allocate and fill a BeamBatch with `kernel(count_only, *args, p, edges, n, cells)`.

    Without stop_tolerance the width is the bound n_max; with it, a first pass counts each beam's
    cells so that the width is the longest beam's (beams that stop early then cost no padding; a
    second traversal is cheaper than writing everything and copying a trimmed part)."""
    n = np.empty(n_beams, dtype=np.int64)
    width = n_max
    if stop_tolerance > 0.0 and n_beams > 0:
        p, edges, cells = _allocate(1, n_max)
        kernel(True, *args, p, edges, n, cells)
        width = max(int(n.max()), 1)
    p, edges, cells = _allocate(n_beams, width)
    kernel(False, *args, p, edges, n, cells)
    return BeamBatch(p=p, edges=edges, n=n, cells=cells)


def _allocate(n_beams, width):
    return (
        np.empty((n_beams, width), dtype=np.float64),
        np.empty((n_beams, width + 1), dtype=np.float64),
        np.empty((n_beams, width), dtype=np.int64),
    )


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
    Returns a BeamBatch of width N = max_cells(range_m, resolution_m), or with stop_tolerance > 0
    the longest beam's n.
    """
    prob, x0, y0, res, xs, ys, angles = _check_inputs(
        prob, origin_xy_m, resolution_m, x_m, y_m, angle_rad, range_m, stop_tolerance
    )
    n_max = max_cells(float(range_m), res)
    tol = float(stop_tolerance)
    args = (prob, x0, y0, res, xs, ys, angles, float(range_m), tol)
    return _run(_dda_kernel, args, xs.shape[0], tol, n_max)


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
    tol = float(stop_tolerance)
    args = (prob, x0, y0, res, xs, ys, angles, float(range_m), step, tol)
    return _run(_uniform_kernel, args, xs.shape[0], tol, n_max)
