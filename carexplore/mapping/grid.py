"""The occupancy-grid map: Bayesian log-odds updates from lidar scans (Eq. 1), entropy, frontiers.

Each cell i holds the log-odds l_i = log(o_i / (1 - o_i)) of its occupancy probability o_i, starting
at 0 (o_i = 1/2, no prior, §II-A). The Bayesian filter of Eq. (1) multiplies the odds ratio r_i by
the inverse sensor model's odds for every measurement, i.e. adds log(delta) to l_i:

- cells a beam passes before its hit cell: log(delta_emp)   (delta_emp < 1, "empty")
- the hit cell (the cell containing the hit point):  log(delta_occ)   (delta_occ > 1, "occupied")
- cells past the hit: untouched;  a max-range return (no hit) adds log(delta_emp) to every cell out
  to the range.

Then l_i is clamped to [logodds_min, logodds_max] so that a cell can still change its mind.

Design choice, per beam: every beam of a scan is its own measurement z^j (Eq. 1 applied to each
z_t^j in turn, beams in scan order, clamping after each), so a cell crossed by k beams of one scan
gets k updates; a beam updates each cell it crosses once (the traversal visits a cell once). This is
the standard inverse-sensor-model filter and matches the MI model, which scores beams one at a time.
The beam's cells come from the same Amanatides–Woo traversal that scores beams
(`raycast._dda`); the hit cell is the last cell of the traversal to the hit distance,
i.e. the cell containing the hit point (on a cell boundary: the cell on the sensor's side).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from numpy.typing import NDArray

from carexplore.mapping.raycast import _dda, max_cells

if TYPE_CHECKING:
    from carexplore.config import MapConfig

_LN2 = math.log(2.0)


def check_mask_args(
    mask: object, origin_xy_m: object, resolution_m: object, name: str, source: str
) -> tuple[NDArray[np.bool_], NDArray[np.float64], float]:
    """Validate a (ny, nx) bool grid mask with its origin and cell size (the grid conventions);
    `name` is the argument's name and `source` the grid method that makes it, for the message."""
    m = np.asarray(mask)
    if m.ndim != 2 or m.dtype != np.bool_ or min(m.shape) < 1:
        raise ValueError(
            f"{name}: expected a (ny, nx) bool array, got {m.dtype} {m.shape}; pass {source}"
        )
    origin = np.asarray(origin_xy_m, dtype=np.float64).reshape(-1)
    if origin.shape != (2,) or not np.all(np.isfinite(origin)):
        raise ValueError(f"origin_xy_m: expected finite (x0, y0) [m], got {origin_xy_m!r}")
    res = float(resolution_m)  # type: ignore[arg-type]
    if not (math.isfinite(res) and res > 0.0):
        raise ValueError(f"resolution_m: expected a positive cell size [m], got {resolution_m!r}")
    return m, origin, res


@njit(cache=True)
def _update_scan_kernel(
    logodds,
    x0,
    y0,
    res,
    xs,
    ys,
    angles,
    ranges,
    is_max,
    range_m,
    l_emp,
    l_occ,
    l_min,
    l_max,
    cells,
    edges,
):
    """Add the Eq. (1) log-odds increments of every beam, in order, clamping after each.

    cells / edges are scratch buffers for one beam's traversal (see `_dda`)."""
    ny, nx = logodds.shape
    flat = logodds.ravel()
    for b in range(xs.shape[0]):
        hit = not is_max[b]
        length = ranges[b] if hit else range_m
        n = _dda(
            ny, nx, x0, y0, res, xs[b], ys[b], angles[b], length, None, 0.0, cells, edges, None
        )
        # A hit inside the grid occupies the traversal's last cell; a beam cut by the grid edge
        # (edges[n] < length) ended before its hit cell, so all its cells are empty.
        occupied_last = hit and n > 0 and edges[n] >= length
        n_empty = n - 1 if occupied_last else n
        for k in range(n_empty):
            c = cells[k]
            flat[c] = max(flat[c] + l_emp, l_min)
        if occupied_last:
            c = cells[n - 1]
            flat[c] = min(flat[c] + l_occ, l_max)


@njit(cache=True)
def _entropy_kernel(logodds):
    """Sum over cells of the binary entropy [nats] of o = 1 / (1 + exp(-l)).

    With u = exp(-|l|): H = log(1 + u) + |l| u / (1 + u), stable for any l (symmetric in l)."""
    total = 0.0
    for v in logodds.ravel():
        if v == 0.0:
            total += _LN2
        else:
            a = abs(v)
            u = math.exp(-a)
            total += math.log1p(u) + a * u / (1.0 + u)
    return total


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


class OccupancyGrid:
    """A log-odds occupancy grid over bounds_m = (xmin, ymin, xmax, ymax) [m].

    Shape (ny, nx) = (ceil((ymax - ymin) / res), ceil((xmax - xmin) / res)); cell (iy, ix) covers
    x in [xmin + ix*res, xmin + (ix+1)*res), y likewise; flat index iy*nx + ix (INTERFACES.md).
    """

    def __init__(self, bounds_m, map_cfg: MapConfig) -> None:
        xmin, ymin, xmax, ymax = (float(v) for v in bounds_m)
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(f"bounds_m: need xmin < xmax and ymin < ymax, got {tuple(bounds_m)}")
        # MapConfig checks its own ranges (resolution > 0, delta_occ > 1 > delta_emp > 0, ...).
        res = float(map_cfg.resolution_m)
        # The small slack keeps e.g. 4.0 / 0.05 = 80.00000000000001 at 80 cells.
        nx = int(math.ceil((xmax - xmin) / res - 1e-9))
        ny = int(math.ceil((ymax - ymin) / res - 1e-9))
        self.bounds_m = (xmin, ymin, xmax, ymax)
        self.map_cfg = map_cfg
        self.resolution_m = res
        self.origin_xy_m = np.array([xmin, ymin], dtype=np.float64)
        self.shape = (ny, nx)
        self.logodds = np.zeros((ny, nx), dtype=np.float64)

    @property
    def size(self) -> int:
        """Number of cells ny * nx (flat indices run over 0..size-1)."""
        return self.shape[0] * self.shape[1]

    def update_scan(self, x_m, y_m, angles_rad, ranges_m, is_max, range_m: float) -> None:
        """Fold one scan into the map (Eq. 1, per beam; see the module docstring).

        x_m, y_m [m]: the sensor position (scalars, or (B,) per beam); angles_rad (B,) [rad]
        world-frame beam directions; ranges_m (B,) [m] measured ranges (ignored where is_max);
        is_max (B,) bool: max-range return (no hit: the whole beam out to range_m is empty).
        A beam whose sensor lies outside the grid changes nothing; a beam leaving the grid stops
        at its edge.
        """
        angles = np.ascontiguousarray(angles_rad, dtype=np.float64).reshape(-1)
        b = angles.shape[0]
        ranges = np.ascontiguousarray(ranges_m, dtype=np.float64).reshape(-1)
        is_max_arr = np.ascontiguousarray(is_max, dtype=np.bool_).reshape(-1)
        try:
            xs = np.ascontiguousarray(np.broadcast_to(np.asarray(x_m, dtype=np.float64), (b,)))
            ys = np.ascontiguousarray(np.broadcast_to(np.asarray(y_m, dtype=np.float64), (b,)))
        except ValueError:
            raise ValueError(
                f"x_m, y_m: need a scalar or one value per beam ({b}), got shapes "
                f"{np.shape(x_m)}, {np.shape(y_m)}"
            ) from None
        if ranges.shape != (b,) or is_max_arr.shape != (b,):
            raise ValueError(
                f"ranges_m, is_max: need one value per beam ({b}), got shapes "
                f"{np.shape(ranges_m)}, {np.shape(is_max)}"
            )
        range_m = float(range_m)
        if not (range_m > 0.0 and math.isfinite(range_m)):
            raise ValueError(f"range_m: must be a positive finite sensor range, got {range_m}")
        if not (np.isfinite(xs).all() and np.isfinite(ys).all() and np.isfinite(angles).all()):
            raise ValueError("x_m, y_m, angles_rad: the scan's poses must be finite")
        hits = ranges[~is_max_arr]
        if not (np.isfinite(hits).all() and (hits >= 0.0).all()):
            raise ValueError("ranges_m: hit ranges must be finite and >= 0")
        n_max = max_cells(max(range_m, float(hits.max()) if hits.size else 0.0), self.resolution_m)
        cells = np.empty(n_max, dtype=np.int64)
        edges = np.empty(n_max + 1, dtype=np.float64)
        cfg = self.map_cfg
        _update_scan_kernel(
            self.logodds,
            float(self.origin_xy_m[0]),
            float(self.origin_xy_m[1]),
            self.resolution_m,
            xs,
            ys,
            angles,
            ranges,
            is_max_arr,
            range_m,
            math.log(cfg.delta_emp),
            math.log(cfg.delta_occ),
            float(cfg.logodds_min),
            float(cfg.logodds_max),
            cells,
            edges,
        )

    def probabilities(self) -> NDArray[np.float64]:
        """(ny, nx) occupancy probabilities o = 1 / (1 + exp(-l))."""
        return 1.0 / (1.0 + np.exp(-self.logodds))

    def entropy(self) -> float:
        """The map's entropy [nats]: the sum of the cells' binary entropies (an unknown cell,
        o = 1/2, has ln 2; by cell independence, §II-A, this is the joint entropy)."""
        return float(_entropy_kernel(self.logodds))

    def free_mask(self) -> NDArray[np.bool_]:
        """(ny, nx) cells known free: o < map.p_free."""
        return self.logodds < _logit(self.map_cfg.p_free)

    def occupied_mask(self) -> NDArray[np.bool_]:
        """(ny, nx) cells known occupied: o > map.p_occupied."""
        return self.logodds > _logit(self.map_cfg.p_occupied)

    def unknown_mask(self) -> NDArray[np.bool_]:
        """(ny, nx) cells neither known free nor known occupied."""
        return ~(self.free_mask() | self.occupied_mask())

    def known_fraction(self, truth_free: NDArray[np.bool_]) -> float:
        """Fraction of the truly free cells (truth_free (ny, nx) bool) that the map knows free."""
        truth = np.asarray(truth_free, dtype=bool)
        if truth.shape != self.shape:
            raise ValueError(
                f"truth_free: expected the grid's shape {self.shape}, got {truth.shape}"
            )
        total = int(truth.sum())
        if total == 0:
            raise ValueError("truth_free: no cell is free, so the known fraction is undefined")
        return int((self.free_mask() & truth).sum()) / total

    def frontier_mask(self, ignore: NDArray[np.bool_] | None = None) -> NDArray[np.bool_]:
        """(ny, nx) frontier cells: known free with at least one never-observed 4-neighbour
        (log-odds exactly 0; cells outside the grid are not unknown).

        Never observed, not merely uncertain: with range noise the cells along a wall get both hits
        and misses and can hover between p_free and p_occupied for ever, which would make every
        wall a frontier that no visit resolves (the nearest-frontier robot then circles them).
        ignore: (ny, nx) bool, never-observed cells not to count as unknown (given up on)."""
        free = self.free_mask()
        unknown = self.logodds == 0.0
        if ignore is not None:
            unknown &= ~ignore
        near_unknown = np.zeros_like(free)
        near_unknown[1:, :] |= unknown[:-1, :]
        near_unknown[:-1, :] |= unknown[1:, :]
        near_unknown[:, 1:] |= unknown[:, :-1]
        near_unknown[:, :-1] |= unknown[:, 1:]
        return free & near_unknown

    def world_to_cell(self, x, y):
        """(iy, ix) int64 indices of the cells containing the points (x, y) [m] (scalars or
        arrays); points outside the grid give indices outside [0, ny) x [0, nx)."""
        ix = np.floor((np.asarray(x, dtype=np.float64) - self.origin_xy_m[0]) / self.resolution_m)
        iy = np.floor((np.asarray(y, dtype=np.float64) - self.origin_xy_m[1]) / self.resolution_m)
        return iy.astype(np.int64), ix.astype(np.int64)

    def in_grid(self, iy, ix) -> NDArray[np.bool_]:
        """Whether the cell indices (iy, ix) lie inside the grid."""
        iy = np.asarray(iy)
        ix = np.asarray(ix)
        return (iy >= 0) & (iy < self.shape[0]) & (ix >= 0) & (ix < self.shape[1])

    def cell_centers(self) -> NDArray[np.float64]:
        """(ny, nx, 2) [m] centre of every cell: [..., 0] = x, [..., 1] = y."""
        ny, nx = self.shape
        res = self.resolution_m
        xs = self.origin_xy_m[0] + (np.arange(nx) + 0.5) * res
        ys = self.origin_xy_m[1] + (np.arange(ny) + 0.5) * res
        out = np.empty((ny, nx, 2), dtype=np.float64)
        out[..., 0] = xs[None, :]
        out[..., 1] = ys[:, None]
        return out
