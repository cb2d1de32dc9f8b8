"""The robot's footprint for the planner's validity rule (§VI.C): covering disks of the inflated
body, the start-footprint exemption and the swept-trajectory stamp, and the array checks the
planner's public methods share. Pure functions on arrays (no OMPL: that is `plan.rrt`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from carexplore.config import RobotConfig
from carexplore.mapping.frame import GridFrame
from carexplore.mapping.grid import check_mask_args

_N_CIRCLES = 5  # disks covering the car's inflated box along its axis (5: radius 1.05 x half-width)
_SQRT2 = math.sqrt(2.0)


@dataclass(frozen=True)
class Footprint:
    """Disks covering the inflated body: centres at `offsets_m` along the body x axis from the
    pose's reference point (rear axle for the car, centre for the ground robot), each of radius
    `radius_m`. `box_m` = (x_min, x_max, half_width) of the inflated box in the body frame
    (None for the ground robot's disk)."""

    offsets_m: tuple[float, ...]
    radius_m: float
    box_m: tuple[float, float, float] | None


def footprint(robot: RobotConfig, margin_m: float) -> Footprint:
    """Covering disks of the car box (or the ground robot disk) inflated by `margin_m`."""
    if robot.kind == "ground":
        return Footprint((0.0,), robot.radius_m + margin_m, None)
    x_min = -robot.rear_overhang_m - margin_m
    x_max = robot.length_m - robot.rear_overhang_m + margin_m
    half_w = 0.5 * robot.width_m + margin_m
    piece = (x_max - x_min) / _N_CIRCLES
    offsets = tuple(x_min + (i + 0.5) * piece for i in range(_N_CIRCLES))
    radius = math.hypot(0.5 * piece, half_w)  # half-diagonal of each third: the thirds' union
    return Footprint(offsets, radius, (x_min, x_max, half_w))


def _disk_need_m(fp: Footprint, res: float, extra_m: float) -> float:
    """[m] clearance a disk's cell centre needs: radius + extra + one cell diagonal. For a disk
    centre p in cell q and a blocked cell c, the distance from p to c's square is
    >= |q-c| - |p-q| - res/sqrt2 >= EDT(q) - sqrt2*res, which must be >= radius (+ extra)."""
    return fp.radius_m + extra_m + _SQRT2 * res


def _assume_free_under(
    free: NDArray[np.bool_],
    origin: NDArray[np.float64],
    res: float,
    pose: NDArray[np.float64],
    fp: Footprint,
    extra_m: float = 0.0,
    blocked: NDArray[np.bool_] | None = None,
) -> NDArray[np.bool_]:
    """A copy of `free` with the cells around `pose`'s footprint disks set free, wide enough that
    the pose itself passes `_ok_grid`'s test: the robot stands there, so that space is free even
    if the lidar (230 deg, blind behind) has not seen it. Cells of `blocked` (the map's known
    obstacles) stay blocked: the freed disks reach ~0.2 m past the body, and a post seen there
    once became free for every path near the start (a contact on an unseen office map)."""
    out = free.copy()
    ny, nx = free.shape
    reach = _disk_need_m(fp, res, extra_m) + 1.5 * res  # [m] from the centre of the disk's cell
    r = int(math.ceil(reach / res))
    for off in fp.offsets_m:
        cx = pose[0] + off * math.cos(pose[2])
        cy = pose[1] + off * math.sin(pose[2])
        ix = int(math.floor((cx - origin[0]) / res))
        iy = int(math.floor((cy - origin[1]) / res))
        jy, jx = np.mgrid[iy - r : iy + r + 1, ix - r : ix + r + 1]
        near = (jy - iy) ** 2 + (jx - ix) ** 2 <= (reach / res) ** 2
        near &= (jy >= 0) & (jy < ny) & (jx >= 0) & (jx < nx)
        out[jy[near], jx[near]] = True
    if blocked is not None:
        out &= ~blocked
    return out


def stamp_footprint(
    mask: NDArray[np.bool_],
    frame: GridFrame,
    pose: NDArray[np.float64],
    fp: Footprint,
    extra_m: float = 0.0,
) -> None:
    """Set in `mask` (in place) the cells that `_assume_free_under` frees around `pose`: where
    the robot has stood, its footprint is free (the car's swept trajectory, for the planner)."""
    ny, nx = mask.shape
    res = frame.resolution_m
    reach = _disk_need_m(fp, res, extra_m) + 1.5 * res
    r = int(math.ceil(reach / res))
    for off in fp.offsets_m:
        cx = pose[0] + off * math.cos(pose[2])
        cy = pose[1] + off * math.sin(pose[2])
        iy_a, ix_a = frame.world_to_cell(cx, cy)
        iy, ix = int(iy_a), int(ix_a)
        y0, y1 = max(iy - r, 0), min(iy + r + 1, ny)
        x0, x1 = max(ix - r, 0), min(ix + r + 1, nx)
        if y0 >= y1 or x0 >= x1:
            continue
        jy, jx = np.mgrid[y0:y1, x0:x1]
        mask[y0:y1, x0:x1] |= (jy - iy) ** 2 + (jx - ix) ** 2 <= (reach / res) ** 2


def box_clearance(
    poses: NDArray[np.float64],
    box_m: tuple[float, float, float],
    cells_xy: NDArray[np.float64],
    half_cell_m: float,
) -> NDArray[np.float64]:
    """(K,) [m] a lower bound of the distance from the body box at each pose to the nearest of
    the axis-aligned cell squares centred at `cells_xy` (N, 2) with half side `half_cell_m`;
    <= 0 where one overlaps it (inf with no cells). `box_m` = (x_min, x_max, half_width) in the
    body frame, as `Footprint.box_m`. The validity rule's covering disks (`footprint` at margin
    0, `Planner.body_clear`) refuse a box nearer a straight wall of cells than 1.5-12 cm
    (median 3 cm over headings 0-90 deg); this test measures it."""
    if len(cells_xy) == 0:
        return np.full(len(poses), np.inf)
    return _box_gaps(poses, box_m, cells_xy, half_cell_m).min(axis=1)


def _box_gaps(
    poses: NDArray[np.float64],
    box_m: tuple[float, float, float],
    cells_xy: NDArray[np.float64],
    half_cell_m: float,
) -> NDArray[np.float64]:
    """(K, N) [m] per pose and cell, `box_clearance`'s bound: the largest gap along the four
    separating axes of the pair (the box's two, the grid's two). A gap along an axis is a
    distance, and two rectangles that overlap along all four of their axes intersect. Written
    out rather than asked of pymunk: its shape queries take one pose per call, and an escape
    checks thousands of poses against a few hundred cells."""
    x_min, x_max, hw = box_m
    hl = 0.5 * (x_max - x_min)
    mid = 0.5 * (x_min + x_max)
    c = np.cos(poses[:, 2])[:, None]
    s = np.sin(poses[:, 2])[:, None]
    dx = cells_xy[None, :, 0] - (poses[:, 0][:, None] + mid * c)  # from the box's centre
    dy = cells_xy[None, :, 1] - (poses[:, 1][:, None] + mid * s)
    ac, as_ = np.abs(c), np.abs(s)
    h = half_cell_m
    gap = np.abs(dx) - (ac * hl + as_ * hw) - h  # along the grid's x axis
    np.maximum(gap, np.abs(dy) - (as_ * hl + ac * hw) - h, out=gap)  # its y axis
    np.maximum(gap, np.abs(dx * c + dy * s) - hl - h * (ac + as_), out=gap)  # the box's long axis
    np.maximum(gap, np.abs(dy * c - dx * s) - hw - h * (ac + as_), out=gap)  # its short axis
    return gap


def _check_grid(
    free_mask: object,
    origin_xy_m: object,
    resolution_m: object,
) -> tuple[NDArray[np.bool_], NDArray[np.float64], float]:
    return check_mask_args(free_mask, origin_xy_m, resolution_m, "free_mask", "grid.free_mask()")


def _check_poses(poses: object, name: str) -> NDArray[np.float64]:
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
        raise ValueError(
            f"{name}: expected a finite (K, 3) array of x [m], y [m], yaw [rad], "
            f"got shape {p.shape}"
        )
    return p
