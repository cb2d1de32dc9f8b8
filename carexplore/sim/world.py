"""The simulated world: the scenario's walls as static pymunk segments, the robot as a kinematic
pymunk body moved by the bicycle model (car) or the unicycle (ground robot).

A kinematic body passes through static shapes, so contact is found with `Space.shape_query` on
the robot's shape at the candidate pose: a step that would touch a wall is refused (the robot
stops where it was) and counted as one collision per contact episode.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
from numba import njit
from numpy.typing import NDArray
from scipy import ndimage

from carexplore.config import Pose2, RobotConfig, Scenario
from carexplore.mapping.frame import GridFrame
from carexplore.sim.vehicle import bicycle_step, unicycle_step, wrap_angle

WALL_CATEGORY = 0b01  # pymunk ShapeFilter category bits
ROBOT_CATEGORY = 0b10
WALL_FILTER = pymunk.ShapeFilter(categories=WALL_CATEGORY, mask=pymunk.ShapeFilter.ALL_MASKS())
# What the lidar sees: walls, never the robot's own body.
SENSOR_FILTER = pymunk.ShapeFilter(mask=WALL_CATEGORY)
_ROBOT_FILTER = pymunk.ShapeFilter(categories=ROBOT_CATEGORY, mask=WALL_CATEGORY)


def grid_shape(bounds_m: tuple[float, float, float, float], resolution_m: float) -> tuple[int, int]:
    """(ny, nx) of a grid over bounds, the same rule as `carexplore.grid.OccupancyGrid`."""
    xmin, ymin, xmax, ymax = bounds_m
    nx = int(math.ceil((xmax - xmin) / resolution_m - 1e-9))
    ny = int(math.ceil((ymax - ymin) / resolution_m - 1e-9))
    return ny, nx


def car_outline(robot: RobotConfig) -> NDArray[np.float64]:
    """(4, 2) body-frame corners [m] of the car's box: x from -rear_overhang to
    length - rear_overhang (rear-axle origin), y within +-width / 2; counter-clockwise."""
    xr, xf, hw = -robot.rear_overhang_m, robot.length_m - robot.rear_overhang_m, robot.width_m / 2
    return np.array([[xr, -hw], [xf, -hw], [xf, hw], [xr, hw]])


def polylines_to_segments(polylines) -> NDArray[np.float64]:
    """(S, 2, 2) segments of a sequence of (k, 2) polylines."""
    segs = [np.stack([p[:-1], p[1:]], axis=1) for p in polylines if len(p) >= 2]
    if not segs:
        return np.zeros((0, 2, 2))
    return np.ascontiguousarray(np.concatenate(segs), dtype=np.float64)


@njit(cache=True)
def _segment_hits_box(ax, ay, bx, by, xmin, ymin, xmax, ymax):
    """Whether segment a-b meets the closed box (Liang-Barsky clipping of t in [0, 1])."""
    t0, t1 = 0.0, 1.0
    dx, dy = bx - ax, by - ay
    for k in range(4):
        if k == 0:
            p, q = -dx, ax - xmin
        elif k == 1:
            p, q = dx, xmax - ax
        elif k == 2:
            p, q = -dy, ay - ymin
        else:
            p, q = dy, ymax - ay
        if p == 0.0:
            if q < 0.0:
                return False
        else:
            t = q / p
            if p < 0.0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
            if t0 > t1:
                return False
    return True


@njit(cache=True)
def _rasterize_kernel(segs, x0, y0, res, out):
    """Mark in out (ny, nx) every cell whose closed square (grown by 1e-9 res, so that a wall
    lying on a cell boundary blocks both sides) meets a segment of segs (S, 2, 2)."""
    ny, nx = out.shape
    eps = 1e-9 * res
    for s in range(segs.shape[0]):
        ax, ay, bx, by = segs[s, 0, 0], segs[s, 0, 1], segs[s, 1, 0], segs[s, 1, 1]
        ix0 = max(int(math.floor((min(ax, bx) - x0) / res)) - 1, 0)
        ix1 = min(int(math.floor((max(ax, bx) - x0) / res)) + 1, nx - 1)
        iy0 = max(int(math.floor((min(ay, by) - y0) / res)) - 1, 0)
        iy1 = min(int(math.floor((max(ay, by) - y0) / res)) + 1, ny - 1)
        for iy in range(iy0, iy1 + 1):
            for ix in range(ix0, ix1 + 1):
                if out[iy, ix]:
                    continue
                cx0 = x0 + ix * res - eps
                cy0 = y0 + iy * res - eps
                if _segment_hits_box(ax, ay, bx, by, cx0, cy0, cx0 + res + 2 * eps,
                                     cy0 + res + 2 * eps):
                    out[iy, ix] = True


def rasterize_segments(segments: NDArray[np.float64], bounds_m: tuple[float, float, float, float],
                       resolution_m: float) -> NDArray[np.bool_]:
    """(ny, nx) bool: the grid cells (grid conventions of INTERFACES.md) that a segment meets."""
    if resolution_m <= 0:
        raise ValueError(f"resolution_m: must be > 0, got {resolution_m}")
    segs = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 2, 2)
    out = np.zeros(grid_shape(bounds_m, resolution_m), dtype=np.bool_)
    _rasterize_kernel(segs, float(bounds_m[0]), float(bounds_m[1]), float(resolution_m), out)
    return out


def _points_in_polygon(xy: NDArray[np.float64], poly: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Even-odd rule: which of the points (P, 2) lie inside the closed polyline (k, 2)."""
    a, b = poly[:-1], poly[1:]
    x, y = xy[:, :1], xy[:, 1:]
    crosses = (a[:, 1] > y) != (b[:, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return (np.count_nonzero(crosses & (x < x_at), axis=1) % 2) == 1


class World:
    """The scenario's ground truth: walls in a pymunk Space, the robot body, its pose.

    `step` moves the robot; `collides` tests a pose; `truth_free_mask` is the free space reachable
    from the start, the reference for the explored fraction.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.robot: RobotConfig = scenario.robot
        self._segments = polylines_to_segments(scenario.walls)
        self._solids = [np.asarray(scenario.walls[i], dtype=np.float64) for i in scenario.solids]
        self.space = pymunk.Space()
        for a, b in self._segments:
            seg = pymunk.Segment(self.space.static_body, tuple(a), tuple(b), 0.0)
            seg.filter = WALL_FILTER
            self.space.add(seg)
        self.body, self.shape = self._robot_shape()
        self.space.add(self.body, self.shape)
        # A second copy of the body, outside the space, tests candidate poses (`collides`).
        self._probe_body, self._probe = self._robot_shape()
        self.collisions = 0  # contact episodes so far
        self._in_contact = False
        self._pose = np.array(scenario.start_pose, dtype=np.float64)
        self._place(self.body, self._pose)
        self.space.reindex_shapes_for_body(self.body)
        self._truth_cache: dict[tuple, NDArray[np.bool_]] = {}
        r = self.robot
        # [m] the largest move checked at once: well under the body's smallest size, so no step
        # can jump across a zero-thickness wall.
        self._max_substep_m = 0.25 * (min(r.length_m, r.width_m) if r.kind == "car" else r.radius_m)

    def _robot_shape(self) -> tuple[pymunk.Body, pymunk.Shape]:
        body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        if self.robot.kind == "car":
            shape: pymunk.Shape = pymunk.Poly(body, [tuple(v) for v in car_outline(self.robot)])
        else:
            shape = pymunk.Circle(body, self.robot.radius_m)
        shape.filter = _ROBOT_FILTER
        return body, shape

    @staticmethod
    def _place(body: pymunk.Body, pose: Pose2) -> None:
        body.position = (float(pose[0]), float(pose[1]))
        body.angle = float(pose[2])

    @property
    def pose(self) -> Pose2:
        """(3,) x [m], y [m], yaw [rad] (a copy): rear-axle centre (car) or body centre (ground)."""
        return self._pose.copy()

    def set_pose(self, pose: Pose2) -> None:
        """Put the robot at pose (no collision check; see `collides`)."""
        p = np.asarray(pose, dtype=np.float64).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"pose: expected 3 finite values (x, y, yaw), got {pose!r}")
        self._pose = np.array([p[0], p[1], wrap_angle(p[2])])
        self._place(self.body, self._pose)
        self.space.reindex_shapes_for_body(self.body)
        self._in_contact = False

    def _body_points(self, pose: Pose2) -> NDArray[np.float64]:
        """World coordinates of the body's outline corners and centre (car) or centre (ground)."""
        if self.robot.kind == "car":
            local = car_outline(self.robot)
            local = np.vstack([local, local.mean(axis=0)])
        else:
            local = np.zeros((1, 2))
        c, s = math.cos(pose[2]), math.sin(pose[2])
        return local @ np.array([[c, s], [-s, c]]) + np.asarray(pose[:2], dtype=np.float64)

    def collides(self, pose: Pose2) -> bool:
        """Whether the robot's body at pose touches a wall, lies inside a solid obstacle (box,
        polygon), or leaves the world's bounds."""
        p = np.asarray(pose, dtype=np.float64)
        pts = self._body_points(p)
        xmin, ymin, xmax, ymax = self.scenario.bounds_m
        pad = self.robot.radius_m if self.robot.kind != "car" else 0.0
        if (pts[:, 0].min() - pad < xmin or pts[:, 0].max() + pad > xmax
                or pts[:, 1].min() - pad < ymin or pts[:, 1].max() + pad > ymax):
            return True
        self._place(self._probe_body, p)
        if self.space.shape_query(self._probe):
            return True
        centre = pts[-1:]
        return any(bool(_points_in_polygon(centre, poly)[0]) for poly in self._solids)

    def step(self, steer_rad: float, speed_mps: float, dt_s: float) -> bool:
        """Advance dt [s] at constant controls: (steer [rad], speed [m/s]) through the bicycle
        model for the car, (yaw rate [rad/s], speed [m/s]) through the unicycle for the ground
        robot; controls beyond the robot's limits are saturated. The motion is checked in
        sub-steps; at the first one that would touch a wall the robot stays at the last free
        sub-step (the ground robot still turns in place, which a disk can always do) and, if it
        was not already in contact, `collisions` increments. Returns True when the whole step
        was carried out and the robot moved."""
        r = self.robot
        speed = min(max(float(speed_mps), -r.max_reverse_mps), r.max_speed_mps)
        if dt_s < 0 or not math.isfinite(dt_s):
            raise ValueError(f"dt_s: must be a finite value >= 0, got {dt_s}")
        if r.kind == "car":
            steer = min(max(float(steer_rad), -r.max_steer_rad), r.max_steer_rad)
            turn = 0.0
        else:
            steer = 0.0
            turn = min(max(float(steer_rad), -r.max_yaw_rate_radps), r.max_yaw_rate_radps)
        travel = abs(speed) * dt_s
        if travel == 0.0 and turn == 0.0:
            return False
        n = max(1, math.ceil(travel / self._max_substep_m),
                math.ceil(abs(turn) * dt_s / math.radians(5.0)))
        h = dt_s / n
        pose = self._pose
        for k in range(n):
            if r.kind == "car":
                new = bicycle_step(pose, steer, speed, r.wheelbase_m, h)
            else:
                new = unicycle_step(pose, turn, speed, h)
            if self.collides(new):
                if not self._in_contact:
                    self.collisions += 1
                self._in_contact = True
                if r.kind != "car":
                    pose = np.array([pose[0], pose[1], wrap_angle(pose[2] + turn * h * (n - k))])
                self._commit(pose)
                return False
            pose = new
        self._in_contact = False
        self._commit(pose)
        return True

    def _commit(self, pose: Pose2) -> None:
        self._pose = np.asarray(pose, dtype=np.float64).copy()
        self._place(self.body, self._pose)
        self.space.reindex_shapes_for_body(self.body)

    def sensor_pose(self) -> Pose2:
        """(3,) the lidar's pose in the world: the robot pose composed with the sensor mount."""
        s = self.scenario.sensor
        x, y, th = self._pose
        c, si = math.cos(th), math.sin(th)
        return np.array([x + c * s.mount_x_m - si * s.mount_y_m,
                         y + si * s.mount_x_m + c * s.mount_y_m,
                         wrap_angle(th + s.mount_yaw_rad)])

    def wall_segments(self) -> NDArray[np.float64]:
        """(S, 2, 2) every wall as segments [m] (a copy)."""
        return self._segments.copy()

    def truth_free_mask(self, bounds: tuple[float, float, float, float],
                        resolution: float) -> NDArray[np.bool_]:
        """(ny, nx) bool: the cells free of walls that are 4-connected to the start's cell.

        The wall segments are rasterised (every cell whose closed square meets a wall is
        blocked), then `scipy.ndimage.label` finds the component holding the start. A closed
        wall thus always separates the two sides (no leak between 4-neighbours), and cells
        inside obstacles or outside the room are not counted. The ground truth of the explored
        fraction (`OccupancyGrid.known_fraction`); same shape rule as the occupancy grid.
        """
        key = (tuple(float(v) for v in bounds), float(resolution))
        if key not in self._truth_cache:
            blocked = rasterize_segments(self._segments, key[0], key[1])
            labels, _ = ndimage.label(~blocked)
            x, y = self.scenario.start_pose[:2]
            frame = GridFrame.of(blocked, key[0][:2], key[1])
            iy, ix = (int(v) for v in frame.world_to_cell(x, y))
            if not frame.contains(iy, ix):
                raise ValueError(f"bounds: {list(key[0])} do not contain the start ({x:g}, {y:g})")
            if blocked[iy, ix]:  # a wall crosses the start's cell (a coarse grid): nearest free
                _, (iys, ixs) = ndimage.distance_transform_edt(blocked, return_indices=True)
                iy, ix = int(iys[iy, ix]), int(ixs[iy, ix])
            self._truth_cache[key] = labels == labels[iy, ix]
        return self._truth_cache[key].copy()
