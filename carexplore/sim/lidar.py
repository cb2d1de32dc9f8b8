"""The simulated planar lidar: a Hokuyo UST-10LX limited as in §VI.C (230 deg, 3 m, 920 beams) on
the car, or the 360 deg / 5 m / 180-beam lidar of §VI.B on the ground robot.

Ranges are exact ray-segment intersections against the world's true wall segments. pymunk's
`Space.segment_query_first` is the reference (`pymunk_ranges`), but its Python loop over 920 beams
costs 2.6-5.7 ms a scan (lab, warehouse, corridor, office). The numba kernel `_cast_kernel` does
the same ray-segment intersections for all beams in 0.023 ms on the lab (~150x faster; the whole
`Lidar.scan` with angles and end points is ~0.06 ms), measured on the shared 2-core dev machine;
`tests/test_lidar.py` checks that both agree to 1e-6 m on random scans. The robot's own body is
not a wall, so it never blocks its lidar (the pymunk reference filters it out).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk
from numba import njit
from numpy.typing import NDArray

from carexplore.config import Pose2, SensorConfig
from carexplore.mapping import raycast


@dataclass(frozen=True)
class Scan:
    """One lidar scan in the world frame."""

    origin: Pose2  # (3,) the sensor's pose x [m], y [m], yaw [rad]
    angles_rad: NDArray[np.float64]  # (B,) [rad] world-frame beam directions, in [-pi, pi)
    ranges_m: NDArray[np.float64]  # (B,) [m] measured ranges; range_m for max-range returns
    is_max: NDArray[np.bool_]  # (B,) True where the beam hit nothing within range_m
    points_xy: NDArray[np.float64]  # (B, 2) [m] beam end points (hits, or the range's end)


def beam_angles(sensor_cfg: SensorConfig) -> NDArray[np.float64]:
    """(n_beams,) beam directions [rad] in the sensor frame: `raycast.beam_angles` of the
    sensor's field of view (the rule the scored beams follow too)."""
    return raycast.beam_angles(sensor_cfg.fov_rad, sensor_cfg.n_beams)


@njit(cache=True)
def _cast_kernel(ox, oy, angles, range_m, segs, near, out):
    """Ranges of rays from (ox, oy) along `angles` (B,) to the nearest segment of segs (S, 2, 2).

    out (B,) gets the smallest t >= 0 with o + t d on a segment, or range_m when none is nearer.
    Segments farther than range_m from the origin are dropped first (near (S,) is scratch)."""
    m = 0
    for s in range(segs.shape[0]):
        ax, ay = segs[s, 0, 0] - ox, segs[s, 0, 1] - oy
        ex, ey = segs[s, 1, 0] - segs[s, 0, 0], segs[s, 1, 1] - segs[s, 0, 1]
        ee = ex * ex + ey * ey
        t = 0.0 if ee == 0.0 else min(max(-(ax * ex + ay * ey) / ee, 0.0), 1.0)
        px, py = ax + t * ex, ay + t * ey
        if px * px + py * py <= range_m * range_m:
            near[m] = s
            m += 1
    for b in range(angles.shape[0]):
        dx, dy = math.cos(angles[b]), math.sin(angles[b])
        best = range_m
        for j in range(m):
            s = near[j]
            wx, wy = segs[s, 0, 0] - ox, segs[s, 0, 1] - oy
            ex, ey = segs[s, 1, 0] - segs[s, 0, 0], segs[s, 1, 1] - segs[s, 0, 1]
            denom = dx * ey - dy * ex  # cross(d, e); 0: parallel, the neighbours' ends hit first
            if denom == 0.0:
                continue
            t = (wx * ey - wy * ex) / denom  # o + t d = a + u e
            u = (wx * dy - wy * dx) / denom
            if 0.0 <= t < best and 0.0 <= u <= 1.0:
                best = t
        out[b] = best


def cast_rays(origin_xy_m: NDArray[np.float64], angles_rad: NDArray[np.float64], range_m: float,
              segments: NDArray[np.float64]) -> NDArray[np.float64]:
    """(B,) [m] range of each ray to the nearest of segments (S, 2, 2), capped at range_m."""
    if not range_m > 0:
        raise ValueError(f"range_m: must be > 0, got {range_m}")
    segs = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 2, 2)
    angles = np.ascontiguousarray(angles_rad, dtype=np.float64).reshape(-1)
    out = np.empty(angles.shape[0])
    near = np.empty(segs.shape[0], dtype=np.int64)
    _cast_kernel(float(origin_xy_m[0]), float(origin_xy_m[1]), angles, float(range_m), segs,
                 near, out)
    return out


def pymunk_ranges(space: pymunk.Space, origin_xy_m: NDArray[np.float64],
                  angles_rad: NDArray[np.float64], range_m: float,
                  shape_filter: pymunk.ShapeFilter) -> NDArray[np.float64]:
    """The reference: (B,) [m] ranges by `segment_query_first` per beam (a Python loop)."""
    ox, oy = float(origin_xy_m[0]), float(origin_xy_m[1])
    out = np.empty(len(angles_rad))
    for b, a in enumerate(angles_rad):
        end = (ox + range_m * math.cos(a), oy + range_m * math.sin(a))
        info = space.segment_query_first((ox, oy), end, 0.0, shape_filter)
        out[b] = range_m if info is None else info.alpha * range_m
    return out


class Lidar:
    """A planar lidar with optional Gaussian range noise (numpy Generator seeded by `seed`)."""

    def __init__(self, sensor_cfg: SensorConfig, seed: int | None = None) -> None:
        self.cfg = sensor_cfg
        self.angles_rel_rad = beam_angles(sensor_cfg)  # (n_beams,) [rad] in the sensor frame
        self.rng = np.random.default_rng(seed)

    def scan(self, world) -> Scan:
        """A scan from `world.sensor_pose()` against `world.wall_segments()`.

        Max-range returns have is_max True and range = range_m. With noise_std_m > 0 each hit's
        range gets N(0, noise_std_m^2) noise, clipped to [0, range_m]."""
        origin = world.sensor_pose()
        angles = (origin[2] + self.angles_rel_rad + math.pi) % (2 * math.pi) - math.pi
        r = self.cfg.range_m
        ranges = cast_rays(origin[:2], angles, r, world.wall_segments())
        is_max = ranges >= r
        ranges[is_max] = r
        if self.cfg.noise_std_m > 0:
            noise = self.rng.normal(0.0, self.cfg.noise_std_m, ranges.shape[0])
            ranges = np.where(is_max, r, np.clip(ranges + noise, 0.0, r))
        points = origin[:2] + ranges[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        return Scan(origin=origin, angles_rad=angles, ranges_m=ranges, is_max=is_max,
                    points_xy=points)
