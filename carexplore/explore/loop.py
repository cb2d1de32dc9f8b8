"""The exploration loop (§VI.C of Zhang et al., ICRA 2019): sense, map, plan, score, follow.

The car scans with its lidar, folds each scan into the occupancy grid (Eq. 1), and asks its
strategy (`explore.strategies`) for a path: for MI methods an RRT* tree of Reeds-Shepp paths on
the known-free map whose root-to-vertex paths are scored with mutual information sampled every
0.2 m over 50 beams (beam independence as in Charrow et al.), or a distant goal reached along
the tree when that carries more MI per metre; the `frontier` method drives to the nearest
frontier instead (§VI.B). The car follows the path and replans at its end, or earlier when the
growing map makes the path ahead invalid. With `planner.plan_ahead` (opt-in) the plan for a
path's end is made from its end pose once the car starts braking for it, so that a next path
in the same gear follows without a stop (`Explorer._plan_ahead`). The ground robot of §VI.B
plans on grid routes.

For the planner only, the cells the car's own body has covered count as known free (it stood
there), so it can back out along its trajectory; the map and `explored_fraction` count only
what the lidar saw. A contact with a wall, or no motion for `planner.stuck_s` seconds, triggers
a recovery: the car retraces its trajectory in the opposite gear (`recoveries` counts them).
A car farther than `planner.max_path_error_m` from the path it follows stops and replans
(`path_aborts`). One farther than `planner.margin_m` (outside the checked sweep) whose bare
body fails the validity rule's test on the map's known obstacles backs out as from a contact
(counted in both).

A run ends at the time budget, when the map's entropy falls below `stop_entropy_fraction` x its
initial value, or as "explored" when no reachable frontier remains (`stop_reason` says which).
Algorithms return data: the caller passes a `Recorder`-like sink and log files; this module
imports neither rerun nor OMPL (it reaches OMPL only through `plan.rrt.Planner`).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from carexplore.config import Scenario
from carexplore.errors import UserError
from carexplore.explore.coverage import coverage_metrics
from carexplore.explore.strategies import (
    Decision,
    Strategy,
    make_strategy,
)
from carexplore.mapping.frame import GridFrame
from carexplore.mapping.grid import OccupancyGrid
from carexplore.methods import validate_methods
from carexplore.plan import pathscore, scoring
from carexplore.plan.footprint import footprint, stamp_footprint
from carexplore.plan.frontier import line_of_sight
from carexplore.plan.pathscore import PathScore
from carexplore.plan.rrt import Planner
from carexplore.plan.tree import StarTree, Tree, path_rates
from carexplore.sim.lidar import Lidar
from carexplore.sim.vehicle import make_follower
from carexplore.sim.world import World

# [m/s] speed of a blind straight back-off (a contact or a stuck start with no trajectory yet)
_BACKOFF_SPEED_MPS = 0.3
# [m] how far a blind back-off reverses (the lidar does not see behind the car: keep it short)
_BACKOFF_M = 0.3
# [rad] the headings a recovery's look-around turn tries, relative to the car's, in order: the
# lidar's blind sector faces the car's back
_LOOK_TURNS_RAD = (math.pi, 0.75 * math.pi, -0.75 * math.pi, 0.5 * math.pi, -0.5 * math.pi)
# look-arounds allowed in one place (within `planner.stuck_radius_m` of where the first began): in
# a 1.2 m dead end few turns fit, and the first may leave part of the way out in the blind
# sector; a cap, not once, and still no livelock
_LOOKS_PER_PLACE = 3
# [m] a car that drove less than this since the last recovery began did not move: that recovery
# was blocked at its first step
_STILL_M = 0.01
# [s] simulated time between two map logs to the sink
_MAP_LOG_PERIOD_S = 1.0
# Replans in a row that must find no reachable frontier before the run stops as "explored"
# (the map still changes a little between scans with range noise).
_EXPLORED_CONFIRMATIONS = 3
# [m] the driven trajectory is kept this far back (retrace recoveries use its end)
_HISTORY_M = 5.0
# [m per rad] a heading difference's weight, against distance, in finding where along a cut-short
# retrace the car stands (a trajectory may pass one place twice, in other headings)
_RETRACE_YAW_M = 0.25
# [m], [rad] a car this near its trajectory's last pose retraces it from where it stands
_TRAIL_M = 0.05
_TRAIL_RAD = math.radians(10.0)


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
    if not np.any(tree.cost_m >= min_path_m):
        return -1, 0.0
    rate = path_rates(tree, path_mi, min_path_m)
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
        self.frame = GridFrame.of_grid(self.grid)
        self.strategy: Strategy = make_strategy(scenario.robot.kind, method)
        self.planner = Planner(scenario) if self.strategy.uses_tree else None
        robot = scenario.robot
        self.footprint = footprint(robot, scenario.planner.margin_m)
        self.follower = make_follower(robot)
        self.rng = np.random.default_rng(seed)

        self.t_s = 0.0
        self.wall_s = 0.0
        self.path_length_m = 0.0
        # [m] of path_length_m driven in reverse, where the lidar (forward, `sensor.fov_deg`)
        # faces the way the car came, and the gear changes between moving steps (a stop each)
        self.reverse_m = 0.0
        self.gear_changes = 0
        self._gear = 0  # the gear of the last step that moved: +1, -1, 0 before any
        self.replans = 0
        self.empty_replans = 0
        self.recoveries = 0
        self.path_aborts = 0  # paths left: beyond max_path_error_m, or the margin rule (_off_path)
        self.turns = 0  # multi-point turns taken (`explore.strategies.turn_toward`)
        self.planner_time_caps = 0
        self.trees = 0  # RRT* growths, and their vertices, iterations and wall time [s]
        self.tree_vertices = 0
        self.tree_iterations = 0
        self.tree_growth_s = 0.0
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
        self.bad_goal = np.zeros(self.grid.shape, dtype=bool)  # cells no longer goal candidates
        # cells that routes weigh by planner.trap_cost (strategies `GlobalReach._mark_trap`)
        self.route_trap = np.zeros(self.grid.shape, dtype=bool)
        self._swept = np.zeros(self.grid.shape, dtype=bool)  # where the body has been
        self._stamp_swept(self.world.pose)
        self._blocked = False
        self._recovering = False  # the path being followed is a recovery manoeuvre
        self._plan_from: np.ndarray | None = None  # the pose a plan ahead starts from
        self._ahead_done = False  # the path's end has been planned ahead of
        self._pending: Decision | None = None  # a plan ahead that waits for the path's end
        self._joint: tuple[np.ndarray, int] | None = None  # (old end pose, gear) of an extension
        self._blind = False  # ... and a blind one (no trajectory to retrace): slow
        self._escaping = False  # ... and a checked way out (`Planner.escape`): driven history
        self.escapes = 0  # recoveries that drove `Planner.escape`'s curve instead of waiting
        self._escape_at_m = -math.inf  # [m] path_length_m when the last escape began
        self.look_arounds = 0  # checked turns to face unreached targets (`_look_around`)
        self._look_xy: np.ndarray | None = None  # [m] where this place's first look-around began
        self._looks_here = 0  # look-arounds begun within stuck_radius_m of _look_xy
        self._boxed = False  # the last tree was the root alone: no edge left the car
        self._explored_count = 0
        self._history: deque[tuple[np.ndarray, int, float]] = deque()  # (pose, gear, step m)
        self._history_m = 0.0
        self._anchor_xy = self.world.pose[:2].copy()
        self._anchor_t = 0.0
        # the last recovery: the distance driven when it began and the history steps its
        # retrace took; the time a wedged car waits until
        self._rec_at_m = -math.inf
        self._rec_popped: list[tuple[np.ndarray, int, float]] = []
        self._wait_until_s = -math.inf
        self.last_decision: Decision | None = None
        # cells ever known free, and (t [s], their count) per scan over the last stall_s: first
        # sightings only. Counted with known-occupied cells, the cafe's complete map gained
        # 0.12 m^2 per 10 s (median): range noise marks cells behind the walls, one by one.
        self._ever_known = np.zeros(self.grid.shape, dtype=bool)
        self._known_log: deque[tuple[float, int]] = deque()
        self._t_log: list[float] = []
        self._d_log: list[float] = []
        self._f_log: list[float] = []

    def start(self) -> None:
        """The first scan and the static logs; `step` calls it if the caller did not."""
        if self._started:
            return
        self._started = True
        self._warm_up()
        self.sink.log_walls(self.world.wall_segments())
        # Row 0 of trajectory.csv is the state before the first scan: its entropy is the
        # summary's entropy_initial (the next row, also at t = 0, follows the first scan).
        self._log_state(force_map=True)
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
        self._ever_known |= self.grid.free_mask()
        self._known_log.append((self.t_s, int(np.count_nonzero(self._ever_known))))
        window = self.scenario.planner.stall_s
        while len(self._known_log) > 1 and self._known_log[1][0] <= self.t_s - window:
            self._known_log.popleft()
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
            self._next_map_log_s = self.t_s + _MAP_LOG_PERIOD_S
        self._t_log.append(round(self.t_s, 6))  # as trajectory.csv writes it
        self._d_log.append(self.path_length_m)
        self._f_log.append(self.explored)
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

    # What strategies use (explore.strategies): the planner's map, scoring, tree growth.
    def planner_free(self) -> np.ndarray:
        """(ny, nx) bool cells the planner may use: known free, plus the cells the robot's body
        has covered that the map does not know as occupied (it stood there)."""
        g = self.grid
        return g.free_mask() | (self._swept & ~g.occupied_mask())

    def frontier_mask(self) -> np.ndarray:
        """The grid's frontier cells, ignoring unknown cells given up on (`_give_up_seen`)."""
        return self.grid.frontier_mask(ignore=self._given_up)

    def frontier_targets(self) -> np.ndarray:
        """(ny, nx) bool: the other side of the frontier, never-observed cells 4-adjacent to a
        known-free cell, less those given up. What the car goes to look at: a target in sight
        (`plan.frontier.line_of_sight` over `planner_free`, up to the cell before it) is exactly
        what `_give_up_seen` gives up when it stays unknown, so the two rules cannot disagree."""
        g = self.grid
        free = g.free_mask()
        near_free = np.zeros_like(free)
        near_free[1:, :] |= free[:-1, :]
        near_free[:-1, :] |= free[1:, :]
        near_free[:, 1:] |= free[:, :-1]
        near_free[:, :-1] |= free[:, 1:]
        return (g.logodds == 0.0) & ~self._given_up & near_free

    def frontier_links(self) -> np.ndarray | None:
        """(ny, nx) bool cells that join frontier targets into one cluster
        (`plan.frontier.frontier_labels`), or None with `planner.frontier_link_grazed` off:
        cells a beam grazed, observed and leaning free (log-odds below 0) but not yet known
        free. Along a scan's edge they sit between the known-free cells and the never-observed
        ones and break the targets' line into pieces; a wall's cells mostly lean occupied."""
        if not self.scenario.planner.frontier_link_grazed:
            return None
        g = self.grid
        return (g.logodds < 0.0) & ~g.free_mask()

    def map_stalled(self) -> bool:
        """Whether less than `planner.stall_m2` of cells were known free for the first time over
        the last `planner.stall_s` (the map's own count, not the truth); never before the run
        is that old, never with stall_s = 0."""
        p = self.scenario.planner
        if p.stall_s <= 0.0 or not self._known_log:
            return False
        t0, n0 = self._known_log[0]
        if t0 > self.t_s - p.stall_s + 1e-9:
            return False
        n1 = self._known_log[-1][1]
        return (n1 - n0) * self.grid.resolution_m**2 < p.stall_m2

    def plan_pose(self) -> np.ndarray:
        """(3,) the pose a plan starts from: the robot's, or during a plan ahead
        (`_plan_ahead`) the end of the path it is about to finish."""
        return self.world.pose if self._plan_from is None else self._plan_from

    def grow_tree(self, attractors: np.ndarray | None = None) -> Tree:
        """An RRT* tree from `plan_pose` on `planner_free` (seeded from the run's rng), drawing
        `planner.attractor_bias` of its samples about `attractors` ((A,3) poses, or None; the
        strategies pass `explore.strategies.attractor_poses`)."""
        assert self.planner is not None
        g = self.grid
        tree = self.planner.grow(
            self.planner_free(),
            g.origin_xy_m,
            g.resolution_m,
            self.plan_pose(),
            seed=int(self.rng.integers(2**31 - 1)),
            spacing_m=self.scenario.mi.pose_spacing_m,
            occupied_mask=g.occupied_mask(),
            attractors=attractors,
        )
        stats = self.planner.last_stats
        if stats is not None:
            self.trees += 1
            self.tree_vertices += stats.vertices
            self.tree_iterations += stats.iterations
            self.tree_growth_s += stats.solve_s + stats.extract_s
            self.planner_time_caps += int(stats.hit_time_cap)
        self.sink.log_tree(self.t_s, tree_strips(tree))
        self._boxed = len(tree.poses) <= 1
        return tree

    def tree_path(self, tree: Tree, v: int) -> tuple[np.ndarray, np.ndarray]:
        """(poses, gears) to drive to vertex `v` of `tree` (grown this replan, on the map as
        it stands): the tree path shortened by rope shortcutting (`Planner.shortcut_path`)."""
        assert self.planner is not None
        g = self.grid
        return self.planner.shortcut_path(
            tree, v, self.planner_free(), g.origin_xy_m, g.resolution_m,
            occupied_mask=g.occupied_mask(),
        )

    def score(self, tree: Tree | StarTree) -> np.ndarray:
        """(V,) path MI of every vertex of `tree` with the run's method (timed and logged)."""
        score = score_tree(tree, self.grid, self.scenario, self.method)  # type: ignore[arg-type]
        self._record_timing(score)
        return score.path_mi

    def time_methods_on(self, tree: Tree | StarTree) -> None:
        """Score `tree` with every `time_methods` entry, for side-by-side timings only."""
        for m in self.time_methods:
            self._record_timing(score_tree(tree, self.grid, self.scenario, m))  # type: ignore

    def choose_vertex(self, tree: Tree, path_mi: np.ndarray) -> tuple[int, float]:
        """`choose_vertex` with the scenario's minimum path length; logs every vertex's rate."""
        self.time_methods_on(tree)
        rates = path_mi / np.maximum(tree.cost_m, 1e-9)
        self.sink.log_scores(self.t_s, tree.poses[:, :2], rates)
        return choose_vertex(tree, path_mi, self.scenario.planner.min_path_m)

    # -- planning -------------------------------------------------------------------------
    def _plan(self) -> Decision:
        """Ask the strategy for a path and hand it to the follower."""
        self.replans += 1
        d = self.strategy.plan(self)
        self.last_decision = d
        if d.poses is None:
            self._path = None
            return d
        self._set_path(d.poses, d.gears, recovering=False, precise=d.kind == "turn")
        self._count(d)
        return d

    def _count(self, d: Decision) -> None:
        """Count a decision the car goes on to follow."""
        if d.kind == "turn":
            self.turns += 1

    def _set_path(
        self,
        poses: np.ndarray,
        gears: Any,
        *,
        recovering: bool,
        blind: bool = False,
        escaping: bool = False,
        precise: bool = False,
    ) -> None:
        """Hand the follower a path. `precise`: a multi-point turn, whose full-lock legs each
        run to the validity rule's edge: each cusp is reached within `robot.cusp_tolerance_m`
        (a leg begun 5 cm early left the car 0.1-0.6 m off its turn after a dozen legs, in a
        1.2 m corridor of the unseen grid, and each such turn ended in a recovery)."""
        if not recovering:
            self._settle_retrace()
        tol = self._cusp_tolerance(precise)
        self.follower.set_path(poses, gears, cusp_tolerance_m=tol)
        self._path = poses
        self._recovering = recovering
        self._blind = blind
        self._escaping = escaping
        self._ahead_done = False
        self._pending = None
        self._joint = None
        self.sink.log_path(self.t_s, poses)

    def _cusp_tolerance(self, precise: bool) -> float | None:
        """[m] the cusp tolerance the follower keeps on a path: a multi-point turn's
        (`precise`) `robot.cusp_tolerance_m` (see `_set_path`), else None (the goal
        tolerance), whether the path is set or appended (`_plan_ahead`)."""
        return self.scenario.robot.cusp_tolerance_m if precise else None

    # -- planning ahead -------------------------------------------------------------------
    def _should_plan_ahead(self) -> bool:
        """On a checked path's last segment, where the follower starts braking for its end."""
        if (
            not self.scenario.planner.plan_ahead
            or not self.strategy.uses_tree
            or self._path is None
            or self._recovering
            or self._ahead_done
            or self._joint is not None  # the joint's own give-up comes first (`_step`)
            or not self.follower.on_last_segment
        ):
            return False
        return self.follower.remaining_m <= self.follower.brake_distance_m()

    def _plan_ahead(self) -> None:
        """Plan the next path from the end of this one while the car still drives toward it:
        the same decision as at the end (the same root pose), on a map a braking distance
        older. A path that starts in the gear the car is in continues this one without a stop
        (`PathFollower.extend`). One in the other gear gains nothing (the car stops at the end
        for the cusp either way), so it is dropped and the end is planned again there, on the
        map the last braking distance of scans has grown. A decision without a
        path, or an "explored" one, waits for the end, where the loop takes it as it would
        have planned it there. Before this, the car braked to a stop at every path's end (at
        max_accel_mps2 = 1 m/s^2, 0.5 s lost to each)."""
        self._ahead_done = True
        self._give_up_seen()
        self._plan_from = self.follower.end_pose
        try:
            self.replans += 1
            d = self.strategy.plan(self)
        finally:
            self._plan_from = None
        self.last_decision = d
        if d.poses is None or d.explored:
            self._pending = d
            return
        if not self.follower.continues(d.poses, d.gears):
            return  # planned again at the end
        self._joint = (self.follower.end_pose, self.follower.gear)
        tol = self._cusp_tolerance(d.kind == "turn")
        self.follower.extend(d.poses, d.gears, cusp_tolerance_m=tol)
        self._count(d)
        # What is left to drive, not what was driven: chained extensions made the path checked
        # at every scan hundreds of metres long (corridor: 4x the wall time).
        self._path = self.follower.remaining_poses()
        self._ahead_done = False  # the next end can be planned ahead of too
        self._explored_count = 0
        self.empty_replans = 0
        self.sink.log_path(self.t_s, self._path)

    def _at_joint(self) -> bool:
        """Whether the car has reached the end of the path it extended (within the goal
        tolerance, or beyond it in the direction of motion)."""
        if self._joint is None:
            return False
        end, gear = self._joint
        d = self.world.pose[:2] - end[:2]
        ahead = gear * (d[0] * math.cos(end[2]) + d[1] * math.sin(end[2]))
        return math.hypot(*d) < self.scenario.robot.goal_tolerance_m or ahead >= 0.0

    def _take_pending(self, d: Decision) -> Decision:
        """At the path's end: the decision planned ahead of it, as `_plan` would return it
        (planned afresh if the map has since made its path invalid)."""
        if d.poses is not None and not self.strategy.path_still_valid(self, d.poses):
            return self._plan()
        if d.poses is None:
            self._path = None
        else:
            self._set_path(d.poses, d.gears, recovering=False, precise=d.kind == "turn")
            self._count(d)
        return d

    def _give_up_seen(self) -> None:
        """At a path's end: never-observed cells next to known-free ones that the lidar faces
        within `frontier_reach_m` with a clear line of sight are ones it cannot see from
        anywhere near (the inside of an obstacle whose outline the grid renders with gaps); the
        frontier rule would choose them again for ever, so they stop counting as unknown."""
        iy, ix = self._targets_faced(self.world.sensor_pose())
        self._given_up[iy, ix] = True

    def _targets_faced(self, sensor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(iy, ix) of the frontier targets a lidar at `sensor` (x, y, yaw) faces within
        `frontier_reach_m` with a clear line of sight over known-free or driven cells."""
        sc = self.scenario
        iy, ix = np.nonzero(self.frontier_targets())
        if iy.size == 0:
            return iy, ix
        xy = self.frame.cell_to_world(iy, ix)
        d = xy - sensor[:2]
        dist = np.hypot(d[:, 0], d[:, 1])
        ok = dist <= sc.planner.frontier_reach_m
        if sc.sensor.fov_rad < 2 * math.pi:
            bearing = np.angle(np.exp(1j * (np.arctan2(d[:, 1], d[:, 0]) - sensor[2])))
            ok &= np.abs(bearing) <= 0.5 * sc.sensor.fov_rad
        iy, ix = iy[ok], ix[ok]
        if iy.size == 0:
            return iy, ix
        # A clear line of sight over known-free (or driven) cells: the lidar could see them.
        clear = line_of_sight(self.planner_free(), self.frame, sensor[None, :2], xy[ok])
        return iy[clear], ix[clear]

    def _stamp_swept(self, pose: np.ndarray) -> None:
        extra = self.planner.sweep_allowance_m if self.planner is not None else 0.0
        stamp_footprint(self._swept, self.frame, pose, self.footprint, extra)

    def _path_still_valid(self) -> bool:
        if self._path is None or self._recovering:
            return self._path is not None
        return self.strategy.path_still_valid(self, self._path)

    # -- recovery -------------------------------------------------------------------------
    def _recover(self, *, stuck: bool = False) -> None:
        """Retrace the driven trajectory in the opposite gear for up to `planner.retrace_m`
        (every pose of it was collision-free); with no trajectory yet, back off blindly and
        slowly for `_BACKOFF_M`. Counted in `recoveries`.

        The steps of the last retrace the car did not drive go back to the history first
        (`_settle_retrace`). A recovery that did not move the car at all (the next one finds it
        where this one began: its first step was blocked) gets them all back, and the car,
        wedged, waits `planner.stuck_s` and plans again from where it is, rather than backing
        into a wall at every control step. So does a car more than `_TRAIL_M` or `_TRAIL_RAD`
        off its trajectory's last pose. Either, where the planner's rule rejects its pose (no
        tree would leave it, however long it waited), drives out by `Planner.escape` instead
        (`_escape`). Slow blind creeps in the other gear and at either lock
        were tried: with the map's bare-body test they rarely passed, without it
        they touched walls the lidar had not seen (12 contacts in that run instead of 1)."""
        self.recoveries += 1
        self.strategy.recovered(self)
        self._anchor_xy = self.world.pose[:2].copy()
        self._anchor_t = self.t_s
        pose = self.world.pose
        still = self.path_length_m - self._rec_at_m < _STILL_M
        self._rec_at_m = self.path_length_m
        self._settle_retrace()
        # Stuck (no contact) where no tree edge leaves the car: what boxes it in is unseen
        # space behind it, which a retrace of a few centimetres does not show. A car started in
        # a room's corner facing the wall (an unseen office floor, frontier, a tight random
        # start) retraced and waited ten times in 32 s, 11% known at 40 s.
        if stuck and self._boxed and self._look_around():
            return
        # Wedged (a car across a 1.2 m corridor of an unseen office grid, its nose at one wall:
        # a blind back-off into the other wall at every control step, 1815 recoveries in 180 s),
        # or off the trajectory after a retrace it did not track (a retrace from there begins
        # with a kink the follower takes at full lock: the shipped corridor, frontier, 0.15 m
        # and 17 deg off, a corner 1.4 cm from a wall swung into it): wait, then plan again.
        if still or (self._history and self._off_trail(self._history[-1][0])):
            if self._escape():
                return
            self._path = None
            self._wait_until_s = self.t_s + self.scenario.planner.stuck_s
            return
        # history[k] = (pose after step k, gear of step k, its length): backing from pose k to
        # pose k-1 reverses step k.
        poses, gears, run = [pose], [], 0.0
        hist = list(self._history)
        for k in range(len(hist) - 1, 0, -1):
            if run >= self.scenario.planner.retrace_m:
                break
            gears.append(-hist[k][1])
            poses.append(hist[k - 1][0])
            run += hist[k][2]
        if run >= 0.1:
            gears.append(gears[-1])
            # The retraced steps leave the history (and the manoeuvre adds none), so a second
            # recovery backs further along the original trajectory instead of undoing this one.
            for _ in range(len(poses) - 1):
                e = self._history.pop()
                self._history_m -= e[2]
                self._rec_popped.append(e)
            self._set_path(np.asarray(poses), np.asarray(gears, dtype=np.int8), recovering=True)
            return
        # No trajectory to retrace (an escape restarted it, and retraces used it up): a checked
        # escape first. The blind back-off is not checked against the map (the 1.2 m grid,
        # approx-fsmi, seed 2: into a known wall at 113.0 s).
        if self._escape() or self._look_around():
            return
        back = np.array([pose[0], pose[1], pose[2]])
        n = max(2, int(_BACKOFF_M / 0.05) + 1)
        s = np.linspace(0.0, -_BACKOFF_M, n)
        line = np.column_stack(
            [back[0] + s * math.cos(back[2]), back[1] + s * math.sin(back[2]), np.full(n, back[2])]
        )
        self._set_path(line, -np.ones(n, dtype=np.int8), recovering=True, blind=True)

    def _escape(self) -> bool:
        """Where the planner's rule rejects the pose the car stands at (a known obstacle within
        `planner.margin_m`: every tree is the root alone), drive `Planner.escape`'s checked curve
        to the nearest pose it accepts, instead of waiting. Its steps join the history: they are
        driven, collision-free trajectory as any path's are. False where the rule accepts the
        pose (a plan can leave it), where no curve is found, or where the last escape has not
        moved the car (blocked at its first step, it would be tried again at every control
        step; the car waits instead)."""
        if self.planner is None or self.path_length_m - self._escape_at_m < _STILL_M:
            return False
        g = self.grid
        free = self.planner_free()
        pose = self.world.pose.copy()
        if self.planner.poses_valid(pose[None, :], free, g.origin_xy_m, g.resolution_m)[0]:
            return False
        way = self.planner.escape(
            free, g.origin_xy_m, g.resolution_m, pose, occupied_mask=g.occupied_mask()
        )
        if way is None:
            return False
        self.escapes += 1
        self._escape_at_m = self.path_length_m
        if self._history and self._off_trail(self._history[-1][0]):
            # The escape's steps start a trajectory of their own: a later retrace through them
            # would jump from their first pose to where the old one ended (the 1.2 m grid,
            # frontier, seed 1: 9 cm, then a forward step that geometry says runs backward,
            # into a wall at 58.2 s).
            self._history.clear()
            self._history_m = 0.0
        self._set_path(way[0], way[1], recovering=True, escaping=True)
        return True

    def _look_around(self) -> bool:
        """Where a recovery has no trajectory to retrace and no escape, where the stuck rule
        fires and the last tree was the root alone (`_recover`), or where a run would stop as
        "explored" (`_step`), a checked multi-point turn (`Planner.turn`, every pose passing the
        planner's validity rule) to the heading of `_LOOK_TURNS_RAD` whose lidar would face the
        most frontier targets (`_targets_faced`: within `frontier_reach_m`, in sight; the first
        on ties): it then sees what lay behind the car, instead of a blind back-off into it, and
        the targets it faced at the turn's end are given up there as at any path's end
        (`_give_up_seen`), so turns for the same targets do not repeat. Its steps join the
        history, as an escape's do. At most `_LOOKS_PER_PLACE` in one place (within
        `planner.stuck_radius_m` of where its first began): a car still boxed in there backs off
        blindly or stops, as before. False where none is tried, none fits, or none would face a
        target.

        Once per place was too few: at the same dead end's end facing its end wall (frontier,
        seed 1), the one turn of five that fitted ended at 28 deg, with the way out's near half
        still in the blind sector; no route left the start, and the run stopped as "explored"
        at 25% known, though a second turn from there (to 154 deg) faced 9 targets.

        A car started diagonally at a 1.2 m dead end's end, 0.3 m from its corner (an unseen
        grid, frontier, a random start): the way out lay in the lidar's blind sector, so no
        route or tree left the start; the second blind back-off touched the unseen wall behind
        it, and the car stood wedged for the rest of its 40 s (2% known)."""
        p = self.scenario.planner
        pose = self.world.pose.copy()
        if self.planner is None:
            return False
        here = (
            self._look_xy is not None
            and math.hypot(*(pose[:2] - self._look_xy)) <= p.stuck_radius_m
        )
        if here and self._looks_here >= _LOOKS_PER_PLACE:
            return False
        g = self.grid
        s = self.scenario.sensor
        mount = (s.mount_x_m, s.mount_y_m, s.mount_yaw_rad)
        free, occupied = self.planner_free(), g.occupied_mask()
        way, best = None, 0
        for rel in _LOOK_TURNS_RAD:
            turn = self.planner.turn(
                free, g.origin_xy_m, g.resolution_m, pose, float(pose[2]) + rel,
                occupied_mask=occupied,
            )
            if turn is None:
                continue
            xs, ys, yaw, _ = scoring.sensor_poses(turn[0][-1:], mount, s.fov_rad, 1)
            seen = self._targets_faced(np.array([xs[0], ys[0], yaw[0]]))[0].size
            if seen > best:
                way, best = turn, seen
        if way is None:
            return False
        self.look_arounds += 1
        if not here:
            self._look_xy, self._looks_here = pose[:2].copy(), 0
        self._looks_here += 1
        if self._history and self._off_trail(self._history[-1][0]):
            self._history.clear()  # as for an escape: its steps start a trajectory of their own
            self._history_m = 0.0
        self._set_path(way[0], way[1], recovering=True, escaping=True, precise=True)
        return True

    def _settle_retrace(self) -> None:
        """Give the history back the steps of the last retrace that the car did not drive, so
        that it ends where the car is. A retrace takes its steps out when it begins; one cut
        short (a contact, an abort, a replan) left the car partway along them, and the next
        retrace began with an unchecked jump from the car to where those steps ended (a
        1.2 m corridor grid: 1.75 m across a wall's corner, a contact). The car is taken to be
        at the retraced pose nearest to it (a retrace is one `planner.retrace_m` long)."""
        popped, self._rec_popped = self._rec_popped, []
        if not popped:
            return
        # popped[i] is the step that ended at the retrace's pose i; the retrace's last pose is
        # where the history now ends.
        ends = [e[0] for e in popped] + ([self._history[-1][0]] if self._history else [])
        gaps = [self._gap_to(p) for p in ends]
        j = int(np.argmin([d + _RETRACE_YAW_M * dyaw for d, dyaw in gaps]))
        for e in reversed(popped[j:]):
            self._history.append(e)
            self._history_m += e[2]

    def _gap_to(self, p: np.ndarray) -> tuple[float, float]:
        """([m], [rad] >= 0) from the car's pose to pose `p`: distance, heading difference."""
        x, y, th = (float(v) for v in self.world.pose)
        return math.hypot(p[0] - x, p[1] - y), abs(math.remainder(p[2] - th, math.tau))

    def _off_trail(self, p: np.ndarray) -> bool:
        """Whether the car stands farther than `_TRAIL_M` or `_TRAIL_RAD` from pose `p`."""
        d, dyaw = self._gap_to(p)
        return d > _TRAIL_M or dyaw > _TRAIL_RAD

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
        if self.t_s < self._wait_until_s:  # wedged (`_recover`)
            self._advance_time(sc.robot.control_dt_s, 0.0, 0.0)
            return
        if self._path is None or self.follower.done:
            # A plan ahead of the path's end holds only while the path was driven to its end.
            pending = self._pending if self._path is not None else None
            self._pending = None
            if self._path is not None:
                self._give_up_seen()
            d = self._plan() if pending is None else self._take_pending(pending)
            self._explored_count = self._explored_count + 1 if d.explored else 0
            # A car that has driven less than one retrace is not done: boxed in at its start
            # (0.3 m from a desk, its back unseen) it found no route out and stopped at 0.2 s
            # with 35% known. Its empty replans run into the stuck rule's back-offs instead.
            moved = self.path_length_m >= sc.planner.retrace_m
            if self._explored_count >= _EXPLORED_CONFIRMATIONS and moved:
                # Unless a turn would face frontier targets: a car boxed in by what it has not
                # seen (its back at a dead end) has no route to any frontier, but the targets
                # it cannot reach may border unknown space behind it, not walls.
                if self._look_around():
                    self._explored_count = 0
                    return
                self._stop("explored")
                return
            if d.poses is None:
                self.empty_replans += 1
                # Wait one scan period: the map may still change (noise), a new tree find more.
                self._advance_time(1.0 / sc.sensor.rate_hz, 0.0, 0.0)
                self._check_stuck()
                return
            self.empty_replans = 0
        steer, speed = self.follower.control(self.world.pose)
        if self._blind:
            speed = max(min(speed, _BACKOFF_SPEED_MPS), -_BACKOFF_SPEED_MPS)
        hits = self.world.collisions
        self._advance_time(sc.robot.control_dt_s, steer, speed)
        if self.world.collisions > hits or (speed != 0.0 and self._blocked):
            self._recover()  # a contact: back out the way the car came
        elif self._path is not None and not self._blind and self._off_path():
            self.path_aborts += 1
            if self._recovering or self.follower.path_error_m > sc.planner.max_path_error_m:
                # Off the checked path, or off the trajectory a recovery retraces: replan from
                # where the car is. A retrace that drifted 0.3 m hit a wall on an unseen map.
                self._path = None
            else:
                # About to touch a wall: back out as from a contact. Replanning there found no
                # path in the three traced cases (the car stood 3 s until the stuck rule backed
                # it out).
                self._recover()
        else:
            if self._at_joint():
                # Where a stopped car looked before it planned again: the frontier targets it
                # faces there are given up as at any path's end (a small room's corner specks
                # were never given up while the car drove on through its path ends).
                self._joint = None
                self._give_up_seen()
            if self._should_plan_ahead():
                self._plan_ahead()

    def _off_path(self) -> bool:
        """Beyond `planner.max_path_error_m` from the path followed, or beyond `margin_m` (the
        checked sweep) with the bare body by a known obstacle."""
        err, p = self.follower.path_error_m, self.scenario.planner
        return err > p.max_path_error_m or (err > p.margin_m and self._near_known_obstacle())

    def _near_known_obstacle(self) -> bool:
        """Whether the car's bare body may touch an obstacle the map knows (`Planner.body_clear`
        fails). Asked only once the car is farther than `planner.margin_m` from its checked
        path, where that check no longer covers it. The inflated body would be stricter, but
        it fails in every 0.7 m door at 0.05 m off the path, and the aborts there cost more
        than the contacts they prevent (an unseen office floor: 88.8 -> 67.5%)."""
        if self.planner is None:
            return False
        g = self.grid
        return not self.planner.body_clear(
            self.world.pose[None, :], g.occupied_mask(), g.origin_xy_m, g.resolution_m
        )

    def _check_stuck(self) -> None:
        """No motion beyond `stuck_radius_m` for `stuck_s`: a recovery, not a silent livelock."""
        p = self.scenario.planner
        if self.t_s - self._anchor_t >= p.stuck_s:
            self._recover(stuck=True)

    def _advance_time(self, dt_s: float, steer: float, speed: float) -> None:
        before = self.world.pose.copy()
        self._blocked = False
        if speed != 0.0:
            self._blocked = not self.world.step(steer, speed, dt_s)
        after = self.world.pose
        step = math.hypot(after[0] - before[0], after[1] - before[1])
        self.path_length_m += step
        gear = 1 if speed > 0 else -1
        if step > 0.0:
            self._stamp_swept(after)
            if gear < 0:
                self.reverse_m += step
            if self._gear and gear != self._gear:
                self.gear_changes += 1
            self._gear = gear
        if step > 0.0 and (self._escaping or not self._recovering):
            self._history.append((after.copy(), gear, step))
            self._history_m += step
            while self._history and self._history_m - self._history[0][2] > _HISTORY_M:
                self._history_m -= self._history.popleft()[2]
        p = self.scenario.planner
        if math.hypot(*(after[:2] - self._anchor_xy)) > p.stuck_radius_m:
            self._anchor_xy = after[:2].copy()
            self._anchor_t = self.t_s + dt_s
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
            "reverse_m": self.reverse_m,
            "gear_changes": self.gear_changes,
            "collisions": self.world.collisions,
            "replans": self.replans,
            "entropy_initial": self.entropy_initial,
            "entropy_final": self.entropy,
            "explored_fraction": self.explored,
            # [m^2] what explored_fraction is a fraction of (and what the area budget is from)
            "reachable_free_m2": round(
                float(self.truth_free.sum()) * self.scenario.map.resolution_m**2, 4),
            **coverage_metrics(self._t_log, self._d_log, self._f_log),
            "recoveries": self.recoveries,
            "escapes": self.escapes,
            "look_arounds": self.look_arounds,
            "path_aborts": self.path_aborts,
            "turns": self.turns,
            "planner_time_caps": self.planner_time_caps,
            "shortcut_caps": 0 if self.planner is None else self.planner.rope_caps,
            "trees": self.trees,
            "tree_vertices_mean": self.tree_vertices / self.trees if self.trees else None,
            "tree_iterations_mean": self.tree_iterations / self.trees if self.trees else None,
            "tree_growth_s": round(self.tree_growth_s, 3),
            "mi_us_per_location": per_loc,
            "mi_us_per_beam": per_beam,
            "mi_only_us_per_beam": self.mi_only_means(),
            "final_pose": [float(v) for v in self.world.pose],
        }
