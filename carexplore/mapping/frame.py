"""The grid frame: where a (ny, nx) cell array lies in the world, and world <-> cell conversion.

One home for the grid conventions that the planner, the routes, the frontier code and the world
share (the same as `mapping.grid.OccupancyGrid`): cell (iy, ix) covers
x in [x0 + ix*res, x0 + (ix+1)*res) and y likewise; its centre is at (ix + 0.5, iy + 0.5) cells;
the flat index is iy*nx + ix; a point maps to the cell that contains it (floor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class GridFrame:
    """origin_xy_m (x0, y0) [m] of cell (0, 0)'s lower-left corner, resolution_m [m], shape
    (ny, nx)."""

    origin_xy_m: tuple[float, float]
    resolution_m: float
    shape: tuple[int, int]

    def __post_init__(self) -> None:
        x0, y0 = (float(v) for v in self.origin_xy_m)
        if not (math.isfinite(x0) and math.isfinite(y0)):
            raise ValueError(f"origin_xy_m: expected finite (x0, y0) [m], got {self.origin_xy_m!r}")
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise ValueError(
                f"resolution_m: expected a positive cell size, got {self.resolution_m}"
            )
        ny, nx = (int(v) for v in self.shape)
        if ny < 1 or nx < 1:
            raise ValueError(f"shape: expected (ny, nx) >= 1, got {self.shape!r}")
        object.__setattr__(self, "origin_xy_m", (x0, y0))
        object.__setattr__(self, "resolution_m", float(self.resolution_m))
        object.__setattr__(self, "shape", (ny, nx))

    @staticmethod
    def of(mask: NDArray[Any], origin_xy_m: Any, resolution_m: float) -> GridFrame:
        """The frame of a (ny, nx) array at `origin_xy_m` with cells of `resolution_m`."""
        o = np.asarray(origin_xy_m, dtype=np.float64).reshape(-1)
        return GridFrame((float(o[0]), float(o[1])), float(resolution_m), np.shape(mask)[:2])

    @staticmethod
    def of_grid(grid: Any) -> GridFrame:
        """The frame of an `OccupancyGrid` (anything with origin_xy_m, resolution_m, shape)."""
        return GridFrame.of(np.empty(grid.shape, bool), grid.origin_xy_m, grid.resolution_m)

    @property
    def origin(self) -> NDArray[np.float64]:
        return np.asarray(self.origin_xy_m, dtype=np.float64)

    @property
    def size(self) -> int:
        return self.shape[0] * self.shape[1]

    def world_to_cell(self, x: Any, y: Any) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(iy, ix) int64 of the cells containing the points (x, y) [m]; points outside the grid
        give indices outside [0, ny) x [0, nx) (see `contains` / `clip`)."""
        res = self.resolution_m
        ix = np.floor((np.asarray(x, dtype=np.float64) - self.origin_xy_m[0]) / res)
        iy = np.floor((np.asarray(y, dtype=np.float64) - self.origin_xy_m[1]) / res)
        return iy.astype(np.int64), ix.astype(np.int64)

    def contains(self, iy: Any, ix: Any) -> NDArray[np.bool_]:
        iy, ix = np.asarray(iy), np.asarray(ix)
        return (iy >= 0) & (iy < self.shape[0]) & (ix >= 0) & (ix < self.shape[1])

    def clip(self, iy: Any, ix: Any) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Indices clamped into the grid (the nearest edge cell for points outside)."""
        ny, nx = self.shape
        return np.clip(iy, 0, ny - 1).astype(np.int64), np.clip(ix, 0, nx - 1).astype(np.int64)

    def flat_of_xy(self, x: Any, y: Any) -> NDArray[np.int64]:
        """Flat indices of the (clamped) cells containing (x, y)."""
        iy, ix = self.clip(*self.world_to_cell(x, y))
        return iy * self.shape[1] + ix

    def cell_to_world(self, iy: Any, ix: Any) -> NDArray[np.float64]:
        """(..., 2) [m] centres of cells (iy, ix)."""
        res = self.resolution_m
        x = self.origin_xy_m[0] + (np.asarray(ix, dtype=np.float64) + 0.5) * res
        y = self.origin_xy_m[1] + (np.asarray(iy, dtype=np.float64) + 0.5) * res
        return np.stack([x, y], axis=-1)

    def flat_to_world(self, flat: Any) -> NDArray[np.float64]:
        """(..., 2) [m] centres of the cells with these flat indices."""
        iy, ix = np.divmod(np.asarray(flat, dtype=np.int64), self.shape[1])
        return self.cell_to_world(iy, ix)

    def centers(self) -> NDArray[np.float64]:
        """(ny, nx, 2) [m] the centre of every cell."""
        ny, nx = self.shape
        iy, ix = np.mgrid[0:ny, 0:nx]
        return self.cell_to_world(iy, ix)

    def disk_mask(self, x: float, y: float, radius_m: float) -> NDArray[np.bool_]:
        """(ny, nx) bool: cells whose centre lies within `radius_m` of (x, y)."""
        c = self.centers()
        return np.hypot(c[..., 0] - x, c[..., 1] - y) <= radius_m
