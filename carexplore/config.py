"""Scenario configuration: frozen dataclasses loaded from the TOML files in `worlds/`.

SI units everywhere inside (metres, seconds, radians); angles are degrees only in the files
(keys ending in `_deg`), converted at load time. The defaults are the paper's values
(§VI.A-C of Zhang et al., ICRA 2019): sigma = 0.05 m, delta_occ = 1/delta_emp = 1.5,
0.05 m cells for the car, a 230 deg / 3 m / 920-beam lidar.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

# (3,) x [m], y [m], yaw [rad]
Pose2 = NDArray[np.float64]


@dataclass(frozen=True)
class SensorConfig:
    """A planar lidar. Defaults: Hokuyo UST-10LX limited as in §VI.C."""

    fov_rad: float = math.radians(230.0)  # [rad] total field of view, centred on the mount yaw
    range_m: float = 3.0  # [m] maximum range; returns at range_m are max-range returns
    n_beams: int = 920
    mount_x_m: float = 0.15  # [m] sensor position in the robot frame (forward)
    mount_y_m: float = 0.0  # [m] sensor position in the robot frame (left)
    mount_yaw_rad: float = 0.0  # [rad] sensor heading in the robot frame
    noise_std_m: float = 0.0  # [m] Gaussian range noise of the simulated scans (0: none)
    rate_hz: float = 10.0  # [1/s] scans per simulated second


@dataclass(frozen=True)
class MapConfig:
    """The occupancy grid and its inverse sensor model (Eq. 1)."""

    resolution_m: float = 0.05  # [m] cell size
    delta_occ: float = 1.5  # odds-ratio inverse sensor model of a hit cell (> 1)
    delta_emp: float = 1.0 / 1.5  # odds-ratio inverse sensor model of a passed cell (< 1)
    logodds_min: float = -6.0  # clamp of the log-odds
    logodds_max: float = 6.0
    p_free: float = 0.25  # a cell is known free below this occupancy probability
    p_occupied: float = 0.75  # a cell is known occupied above this occupancy probability


@dataclass(frozen=True)
class RobotConfig:
    """The robot body. `kind = "car"`: a 1/10-scale car (MIT RACECAR-like) driven by a kinematic
    bicycle model, forward and reverse. `kind = "ground"`: the disk robot of §VI.B."""

    kind: str = "car"  # "car" | "ground"
    length_m: float = 0.55  # [m] body length (car)
    width_m: float = 0.30  # [m] body width (car)
    wheelbase_m: float = 0.325  # [m] rear axle to front axle (car)
    rear_overhang_m: float = 0.11  # [m] rear axle to the back of the body (car)
    max_steer_rad: float = 0.34  # [rad] maximum steering angle (car)
    max_speed_mps: float = 1.0  # [m/s] maximum forward speed
    max_reverse_mps: float = 1.0  # [m/s] maximum reverse speed (car)
    radius_m: float = 0.2  # [m] body radius (ground robot)
    lookahead_m: float = 0.4  # [m] follower length scale: the disk's look-ahead; the car's gains
    control_dt_s: float = 0.05  # [s] simulation and control step
    max_yaw_rate_radps: float = 1.5  # [rad/s] maximum turn rate (ground robot)
    max_accel_mps2: float = 1.0  # [m/s^2] braking the follower plans with (cusps, path end)
    goal_tolerance_m: float = 0.05  # [m] the follower is done within this of the final pose

    @property
    def turning_radius_m(self) -> float:
        """[m] minimum turning radius of the rear axle: wheelbase / tan(max steer)."""
        return self.wheelbase_m / math.tan(self.max_steer_rad)


@dataclass(frozen=True)
class PlannerConfig:
    """RRT* in a Reeds-Shepp state space (§VI.C)."""

    # Tree vertices grown before scoring. Measured in lab (180 s, seeds 0 and 9, min_path 1 m):
    # 100 -> 95-96% explored, 12 s wall; 150 / 200 -> 99.2-99.4%, 18-21 s / 25-26 s; 300 -> 97%,
    # 43 s (python -m carexplore.bench replan --quality prints the sweep).
    node_limit: int = 200
    range_m: float = 1.5  # [m] RRT* maximum edge length ("range")
    margin_m: float = 0.05  # [m] footprint inflation for validity checks
    check_resolution_m: float = 0.05  # [m] motion validity-check step
    # [s] wall-clock safety net on one tree growth, > 0. Decisions never depend on it: growth
    # ends on node_limit, max_iterations or the stall rule; a growth that hits this instead is
    # counted in the summary's `planner_time_caps` (the run is then not reproducible).
    max_time_s: float = 30.0
    # RRT* iterations (samples drawn) per tree growth, >= 1: the deterministic cap. A 200-vertex
    # tree in lab takes 300-3000 iterations; a boxed-in start ends on the stall rule sooner.
    max_iterations: int = 20000
    # [m] shortest path worth following: MI per metre favours short paths; at 0.4 m the car
    # replanned every ~1.8 s (104 replans in 180 s), at 1.0 m about every 3 s, exploring as well.
    min_path_m: float = 1.0
    # --- global reach, the frontier rule, recovery (explore.strategies, explore.loop) ---
    # [m] > 0: a pose "sees" a frontier cell within this distance of its lidar and inside its
    # field of view (the frontier baseline's goal rule; frontier cells still unknown after the
    # car stood there are given up). Measured with frontier, seed 0, area budget, driving to
    # 95% known: lab 1.0 / 1.5 / 2.0 m -> 23.6 / 11.9 / 19.3 m; warehouse -> 39.6 / 48.2 / 57.6 m
    # (every run 100% explored). 1.5 m: best in the paper's room, mid-range in the warehouse.
    frontier_reach_m: float = 1.5
    frontier_min_cluster_cells: int = 3  # >= 1; smaller clusters flicker with range noise
    goal_spacing_m: float = 0.25  # [m] > 0, lattice of the global goal candidates
    # [s] > 0: a car that has not moved `stuck_radius_m` for this long while it has no path
    # (or is pressed against a wall) recovers by retracing its own trajectory
    stuck_s: float = 3.0
    stuck_radius_m: float = 0.25  # [m] > 0
    retrace_m: float = 1.0  # [m] > 0, how far a recovery backs along the driven trajectory
    # [s] > 0: a global goal whose route distance has not shrunk by 0.2 m for this long is
    # marked unreachable for the car (its frontier no longer counts as reachable)
    goal_patience_s: float = 20.0


@dataclass(frozen=True)
class MIConfig:
    """Mutual-information scoring of candidate paths (§VI.C)."""

    method: str = "approx-fsmi"
    sigma_m: float = 0.05  # [m] Gaussian range noise of the MI sensor model
    delta: int = 3  # Gaussian truncation width in cells (Approx-FSMI / Approx-CSQMI, Eq. 6)
    H: int = 1  # half-width of the uniform noise in cells (Uniform-FSMI, Theorem 4)
    beams_per_location: int = 50  # beams over the field of view at each scored pose
    pose_spacing_m: float = 0.2  # [m] scored poses along each path
    independence_threshold: float = 0.1  # Charrow et al. shared-cell hit-probability threshold
    # A beam may stop once P(it passes every cell so far) < this (0: off). Off by default: at 1e-4
    # it cost approx-fsmi up to ~6% of a path's MI (Eq. 6's window needs cells past the wall) and
    # saved only 5-10% of the time (python -m carexplore.bench location prints both).
    stop_tolerance: float = 0.0


@dataclass(frozen=True)
class Scenario:
    """One world: its walls, the robot, the sensor and every algorithm parameter."""

    name: str
    source: Path  # the file it was loaded from
    bounds_m: tuple[float, float, float, float]  # [m] xmin, ymin, xmax, ymax of the map
    walls: tuple[NDArray[np.float64], ...]  # polylines, each (k, 2) [m]; closed ones repeat p0
    start_pose: tuple[float, float, float]  # x [m], y [m], yaw [rad]
    robot: RobotConfig = field(default_factory=RobotConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    map: MapConfig = field(default_factory=MapConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    mi: MIConfig = field(default_factory=MIConfig)
    duration_s: float = 180.0  # [s] simulated time budget of one run
    stop_entropy_fraction: float = 0.0  # stop once entropy < this x initial entropy (0: off)
    seed: int = 0  # default seed of a run (the command line overrides it)
    description: str = ""
    # Indices into `walls` of the closed polylines whose inside is solid (boxes, polygons): a
    # robot inside one collides even without touching its outline. Room outlines are not solid.
    solids: tuple[int, ...] = ()
