"""The exploration loop (§VI.C of Zhang et al., ICRA 2019): sense, map, plan, score, follow.

The car scans with its lidar, folds each scan into the occupancy grid (Eq. 1), grows an RRT* tree
of Reeds-Shepp paths on the known-free map, scores every root-to-vertex path with mutual
information sampled every 0.2 m over 50 beams (beam independence as in Charrow et al.), follows the
path with the most MI per metre and replans at its end, or earlier when the growing map makes the
path ahead invalid. The `frontier` method drives to the nearest frontier cluster instead (§VI.B).

A run ends at the scenario's time budget, when the map's entropy falls below
`stop_entropy_fraction` x its initial value, or when no reachable path carries information
(`stop_reason` says which). Algorithms return data: the caller passes a `Recorder`-like sink and
log files, and this module never imports rerun or OMPL.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from carexplore.config import Scenario
from carexplore.errors import UserError
from carexplore.mapping.grid import OccupancyGrid
from carexplore.methods import validate_methods
from carexplore.plan import pathscore, scoring
from carexplore.plan.frontier import choose_frontier_vertex
from carexplore.plan.pathscore import PathScore
from carexplore.plan.rrt import Planner
from carexplore.plan.tree import StarTree, Tree
from carexplore.sim.lidar import Lidar
from carexplore.sim.vehicle import make_follower
from carexplore.sim.world import World

# A path whose MI per metre is below this [nats/m] carries nothing worth driving for.
_MIN_INFO_PER_M = 1e-3
# [s] how long the car backs away from a wall it touched before replanning
_BACKOFF_S = 1.0
# [m] a frontier goal is a place from which a frontier cluster is at most this far (and at most
# half the lidar's range)
_FRONTIER_REACH_M = 1.5
# Replans in a row that find nothing informative before the run gives up.
_MAX_EMPTY_REPLANS = 5


class Sink(Protocol):
    """What the loop logs to: `carexplore.recording.Recorder` or a test double."""

    def log_walls(self, segments: np.ndarray) -> None: ...
    def log_map(
        self, t_s: float, prob: np.ndarray, origin_xy_m: Any, resolution_m: float
    ) -> None: ...
    def log_car(self, t_s: float, pose: np.ndarray, robot: Any) -> None: ...
    def log_lidar(self, t_s: float, points_xy: np.ndarray) -> None: ...
    def log_tree(self, t_s: float, strips: Any) -> None: ...
    def log_path(self, t_s: float, poses: np.ndarray) -> None: ...
    def log_scores(self, t_s: float, xy: np.ndarray, score: np.ndarray) -> None: ...
    def log_metrics(self, t_s: float, *, entropy: float, explored: float) -> None: ...
    def log_timing(self, t_s: float, method: str, us_per_location: float) -> None: ...


class NullSink:
    """A sink that drops everything (benchmarks, tests)."""

    def __getattr__(self, name: str) -> Callable[..., None]:
        return lambda *a, **k: None


def score_tree(tree: Tree, grid: OccupancyGrid, scenario: Scenario, method: str) -> PathScore:
    """Score every path of `tree` with `method` (§VI.C): 50 beams at every sample, MI per beam,
    the Charrow et al. independence walk. Timed end to end, traversal included.

    One fused pass (`pathscore.score_paths`); `score_tree_staged` is the same computation in
    separate stages (traverse, `mi.evaluate`, `scoring.score_tree`), kept as its reference.
    A slow method (julian) warns with a cost estimate measured on the first tree it scores."""
    prob = grid.probabilities()
    pathscore.warn_slow(grid, tree, prob, grid.origin_xy_m, grid.resolution_m, scenario, method)
    return pathscore.score_paths(
        tree, prob, grid.origin_xy_m, grid.resolution_m, scenario, method
    )


def score_tree_staged(
    tree: Tree, grid: OccupancyGrid, scenario: Scenario, method: str
) -> PathScore:
    """`score_tree` in separate stages over padded (B, N) arrays: `scoring.score_tree_staged`
    (`raycast.traverse` or `traverse_uniform`, `mi.evaluate`, `scoring.score_tree`)."""
    return scoring.score_tree_staged(
        tree, grid.probabilities(), grid.origin_xy_m, grid.resolution_m, scenario, method
    ).score


def choose_vertex(tree: Tree, path_mi: np.ndarray, min_path_m: float) -> tuple[int, float]:
    """The vertex whose root path has the most MI per metre (§VI.C); (-1, 0) if none qualifies."""
    ok = tree.cost_m >= min_path_m
    if not np.any(ok):
        return -1, 0.0
    rate = np.where(ok, path_mi / np.maximum(tree.cost_m, 1e-9), -np.inf)
    v = int(np.argmax(rate))
    return v, float(rate[v])


def tree_strips(tree: Tree) -> list[np.ndarray]:
    """Each edge as a polyline parent -> its samples -> child, for drawing."""
    strips = []
    for v in range(1, len(tree.poses)):
        a = tree.vertex_samples_start[v]
        k = tree.vertex_samples_count[v]
        pts = [tree.poses[tree.parent[v], :2], *tree.samples[a : a + k, :2], tree.poses[v, :2]]
        strips.append(np.asarray(pts))
    return strips


class Explorer:
    """One exploration run: `step()` until `done`; `summary()` at any time."""

    def __init__(
        self,
        scenario: Scenario,
        method: str,
        seed: int,
        *,
        duration_s: float | None = None,
        time_methods: tuple[str, ...] = (),
        sink: Sink | None = None,
        timing_log: Any = None,
        trajectory_log: Any = None,
    ) -> None:
        validate_methods([method])
        validate_methods(list(time_methods), allow_frontier=False)
        self.scenario = scenario
        self.method = method
        self.seed = seed
        self.duration_s = scenario.duration_s if duration_s is None else duration_s
        if self.duration_s <= 0:
            raise UserError(f"duration must be positive, got {self.duration_s} s")
        self.time_methods = tuple(m for m in time_methods if m != method)
        self.sink: Sink = sink if sink is not None else NullSink()
        self.timing_log = timing_log
        self.trajectory_log = trajectory_log

        self.world = World(scenario)
        self.lidar = Lidar(scenario.sensor, seed)
        self.grid = OccupancyGrid(scenario.bounds_m, scenario.map)
        self.truth_free = self.world.truth_free_mask(scenario.bounds_m, scenario.map.resolution_m)
        self.planner = self._make_planner()
        robot = scenario.robot
        self.follower = make_follower(robot)
        self.rng = np.random.default_rng(seed)

        self.t_s = 0.0
        self.wall_s = 0.0
        self.path_length_m = 0.0
        self.replans = 0
        self.empty_replans = 0
        self.done = False
        self.stop_reason = ""
        self.entropy_initial = self.grid.entropy()
        self.entropy = self.entropy_initial
        self.explored = 0.0
        self._path: np.ndarray | None = None
        self._next_scan_s = 0.0
        self._next_map_log_s = 0.0
        self._mi_seconds: dict[str, float] = {}
        self._mi_locations: dict[str, int] = {}
        self._mi_beams: dict[str, int] = {}
        self._mi_only_seconds: dict[str, float] = {}  # [s] the MI stage alone
        self._mi_evaluated: dict[str, int] = {}  # beams whose MI was evaluated
        self._started = False
        self._given_up = np.zeros(self.grid.shape, dtype=bool)  # unknown cells given up on
        self._blocked = False
        self._backoff_s = 0.0  # [s] left of a back-off manoeuvre after a contact
        self._backoff_speed = 0.0  # [m/s]

    def start(self) -> None:
        """The first scan and the static logs; `step` calls it if the caller did not."""
        if self._started:
            return
        self._started = True
        self._warm_up()
        self.sink.log_walls(self.world.wall_segments())
        self._scan()
        self._log_state(force_map=True)

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) every kernel the timed methods use, so that the
        per-method timings measure evaluation, not JIT compilation. A one-vertex tree has the
        real trees' type signatures (the scorer passes every tree array read-only); it goes
        straight to the scorer, so that the slow-method warning waits for the first real tree."""
        pose = self.world.pose.copy()
        tree = StarTree.build(pose, pose[None, :], np.ones(1))
        g = self.grid
        for m in {self.method, *self.time_methods} - {"frontier"}:
            pathscore.score_paths(
                tree, g.probabilities(), g.origin_xy_m, g.resolution_m, self.scenario, m
            )

    def _make_planner(self) -> Any:
        return Planner(self.scenario)

    # -- sensing --------------------------------------------------------------------------
    def _scan(self) -> None:
        scan = self.lidar.scan(self.world)
        self.grid.update_scan(
            scan.origin[0],
            scan.origin[1],
            scan.angles_rad,
            scan.ranges_m,
            scan.is_max,
            self.scenario.sensor.range_m,
        )
        self.entropy = self.grid.entropy()
        self.explored = self.grid.known_fraction(self.truth_free)
        self.sink.log_lidar(self.t_s, scan.points_xy[~scan.is_max])
        self._next_scan_s = self.t_s + 1.0 / self.scenario.sensor.rate_hz

    def _log_state(self, *, force_map: bool = False) -> None:
        pose = self.world.pose
        self.sink.log_car(self.t_s, pose, self.scenario.robot)
        self.sink.log_metrics(self.t_s, entropy=self.entropy, explored=self.explored)
        if force_map or self.t_s >= self._next_map_log_s:
            self.sink.log_map(
                self.t_s, self.grid.probabilities(), self.grid.origin_xy_m, self.grid.resolution_m
            )
            self._next_map_log_s = self.t_s + 1.0
        if self.trajectory_log is not None:
            self.trajectory_log.write(
                self.t_s,
                pose[0],
                pose[1],
                pose[2],
                self.path_length_m,
                self.entropy,
                self.explored,
                self.world.collisions,
            )

    # -- planning -------------------------------------------------------------------------
    def _record_timing(self, score: PathScore) -> None:
        m = score.method
        self._mi_seconds[m] = self._mi_seconds.get(m, 0.0) + score.seconds
        self._mi_locations[m] = self._mi_locations.get(m, 0) + score.locations
        self._mi_beams[m] = self._mi_beams.get(m, 0) + score.beams
        self._mi_only_seconds[m] = self._mi_only_seconds.get(m, 0.0) + score.mi_seconds
        self._mi_evaluated[m] = self._mi_evaluated.get(m, 0) + score.mi_beams
        if self.timing_log is not None:
            self.timing_log.write(
                self.t_s, m, score.locations, score.beams, score.seconds,
                score.mi_seconds, score.mi_beams,
            )  # fmt: skip
        if score.locations:
            self.sink.log_timing(self.t_s, m, 1e6 * score.seconds / score.locations)

    def _plan(self) -> bool:
        """Grow a tree, pick a path, hand it to the follower. False when nothing is worth it."""
        self.replans += 1
        grid = self.grid
        tree = self.planner.grow(
            grid.free_mask(),
            grid.origin_xy_m,
            grid.resolution_m,
            self.world.pose,
            seed=int(self.rng.integers(2**31 - 1)),
            spacing_m=self.scenario.mi.pose_spacing_m,
        )
        self.sink.log_tree(self.t_s, tree_strips(tree))
        for m in self.time_methods:
            self._record_timing(score_tree(tree, grid, self.scenario, m))
        if self.method == "frontier":
            v, _ = choose_frontier_vertex(
                tree,
                self.frontier_mask(),
                grid.origin_xy_m,
                grid.resolution_m,
                reach_m=self.frontier_reach_m,
                min_cluster_cells=3,
            )
            informative = v > 0
        else:
            score = score_tree(tree, grid, self.scenario, self.method)
            self._record_timing(score)
            v, rate = choose_vertex(tree, score.path_mi, self.scenario.planner.min_path_m)
            informative = v > 0 and rate > _MIN_INFO_PER_M
            rates = score.path_mi / np.maximum(tree.cost_m, 1e-9)
            self.sink.log_scores(self.t_s, tree.poses[:, :2], rates)
        if not informative:
            self._path = None
            return False
        poses, gears = self.planner.path_to(tree, v)
        self.follower.set_path(poses, gears)
        self._path = poses
        self.sink.log_path(self.t_s, poses)
        return True

    @property
    def frontier_reach_m(self) -> float:
        return min(_FRONTIER_REACH_M, 0.5 * self.scenario.sensor.range_m)

    def frontier_mask(self) -> np.ndarray:
        """The grid's frontier cells, ignoring unknown cells given up on (see below)."""
        return self.grid.frontier_mask(ignore=self._given_up)

    def _give_up_frontiers_here(self) -> None:
        """The robot reached a frontier goal: the never-observed cells that still border free
        space within reach are ones the lidar cannot see from here (the inside of an obstacle
        whose outline the grid renders with gaps, corners behind obstacles); the nearest-frontier
        rule would choose them again for ever, so they stop counting as unknown."""
        g = self.grid
        xy = g.cell_centers()
        pose = self.world.pose
        near = np.hypot(xy[..., 0] - pose[0], xy[..., 1] - pose[1]) <= self.frontier_reach_m
        self._given_up |= near & (g.logodds == 0.0)

    def _path_still_valid(self) -> bool:
        if self._path is None:
            return False
        g = self.grid
        return self.planner.is_valid_path(self._path, g.free_mask(), g.origin_xy_m, g.resolution_m)

    # -- the loop -------------------------------------------------------------------------
    def _stop(self, reason: str) -> None:
        self.done = True
        self.stop_reason = reason

    def step(self) -> None:
        """Advance one control step (plans first when the car has no path)."""
        if self.done:
            return
        t0 = time.perf_counter()
        try:
            self.start()
            self._step()
        finally:
            self.wall_s += time.perf_counter() - t0

    def _step(self) -> None:
        sc = self.scenario
        if self.t_s >= self.duration_s:
            self._stop("time budget reached")
            return
        if (
            sc.stop_entropy_fraction > 0
            and self.entropy < sc.stop_entropy_fraction * self.entropy_initial
        ):
            self._stop("entropy below threshold")
            return
        if self._path is None or self.follower.done:
            if self.method == "frontier" and self._path is not None:
                self._give_up_frontiers_here()
            if not self._plan():
                self.empty_replans += 1
                if self.empty_replans >= _MAX_EMPTY_REPLANS:
                    self._stop("nothing informative reachable")
                    return
                # Wait one scan period: the map may still change (noise), a new tree find more.
                self._advance_time(1.0 / sc.sensor.rate_hz, 0.0, 0.0)
                return
            self.empty_replans = 0
        if self._backoff_s > 0.0:
            # After a contact: back away along the opposite gear, then replan from free space.
            self._backoff_s -= sc.robot.control_dt_s
            self._advance_time(sc.robot.control_dt_s, 0.0, self._backoff_speed)
            if self._backoff_s <= 0.0:
                self._path = None
            return
        steer, speed = self.follower.control(self.world.pose)
        hits = self.world.collisions
        self._advance_time(sc.robot.control_dt_s, steer, speed)
        if self.world.collisions > hits or (speed != 0.0 and self._blocked):
            self._path = None
            self._backoff_s = _BACKOFF_S
            self._backoff_speed = -math.copysign(0.3, speed) if speed != 0.0 else -0.3

    def _advance_time(self, dt_s: float, steer: float, speed: float) -> None:
        before = self.world.pose.copy()
        self._blocked = False
        if speed != 0.0:
            self._blocked = not self.world.step(steer, speed, dt_s)
        after = self.world.pose
        self.path_length_m += math.hypot(after[0] - before[0], after[1] - before[1])
        self.t_s += dt_s
        if self.t_s + 1e-9 >= self._next_scan_s:
            self._scan()
            if self._path is not None and not self.follower.done and not self._path_still_valid():
                self._path = None  # the map grew a wall across the path: replan now
            self._log_state()

    def mi_means(self) -> tuple[dict[str, float], dict[str, float]]:
        """Mean µs per sensor location and per beam of every timed method so far: the whole
        scoring pipeline (traversal of all beams, independence walk, MI of the counted beams)
        over all locations / all beams. `mi_only_means` has the MI stage alone."""
        per_loc = {
            m: 1e6 * s / self._mi_locations[m]
            for m, s in self._mi_seconds.items()
            if self._mi_locations[m]
        }
        per_beam = {
            m: 1e6 * s / self._mi_beams[m] for m, s in self._mi_seconds.items() if self._mi_beams[m]
        }
        return per_loc, per_beam

    def mi_only_means(self) -> dict[str, float]:
        """Mean µs of the MI stage alone per beam whose MI was evaluated, per timed method."""
        return {
            m: 1e6 * s / self._mi_evaluated[m]
            for m, s in self._mi_only_seconds.items()
            if self._mi_evaluated.get(m) and math.isfinite(s)  # NaN: no cycle counter
        }

    def summary(self, status: str = "completed", reason: str | None = None) -> dict[str, Any]:
        per_loc, per_beam = self.mi_means()
        return {
            "scenario": self.scenario.name,
            "method": self.method,
            "seed": self.seed,
            "status": status,
            "stop_reason": reason if reason is not None else self.stop_reason,
            "sim_time_s": round(self.t_s, 6),
            "duration_s": self.duration_s,
            "wall_time_s": round(self.wall_s, 3),
            "path_length_m": self.path_length_m,
            "collisions": self.world.collisions,
            "replans": self.replans,
            "entropy_initial": self.entropy_initial,
            "entropy_final": self.entropy,
            "explored_fraction": self.explored,
            "mi_us_per_location": per_loc,
            "mi_us_per_beam": per_beam,
            "mi_only_us_per_beam": self.mi_only_means(),
            "final_pose": [float(v) for v in self.world.pose],
        }
