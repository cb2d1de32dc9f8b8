"""How the robot chooses where to go: four strategies behind one small protocol.

| strategy       | robot  | local choice                              | beyond it (global reach)  |
|----------------|--------|-------------------------------------------|---------------------------|
| `TreeMI`       | car    | RRT* path, most MI per metre (§VI.C)      | most MI per route metre   |
| `TreeFrontier` | car    | cheapest RRT* vertex seeing a frontier    | nearest viewpoint (route) |
| `GridMI`       | ground | location, most MI per route metre (§VI.B) | nearest viewpoint (route) |
| `GridFrontier` | ground | nearest viewpoint by route (§VI.B)        | (the same)                |

Global reach (the car). When the local tree has nothing worth driving for — its best path has
less MI per metre than the best distant goal, or no vertex qualifies — the car picks a goal
beyond it: a *viewpoint*, a known-free cell that fits the car (`plan.routes`) from which a live
frontier target (a never-observed cell next to known-free space, `Explorer.frontier_targets`)
lies within `frontier_reach_m` in sight, faced by the lidar; with `viewpoint_fits` (opt-in), the
car's footprint in that pose must pass the planner's validity rule. MI methods rank viewpoints
by the MI of a scan there per metre of grid-Dijkstra route (§VI.B's rule; with `goal_headings`
above 1, opt-in, the scan at the best of that many lidar headings); the frontier baseline
takes the nearest. The car then drives the RRT* vertex that brings it closest to the goal along
the route (tree cost + route distance left): every driven edge is a checked Reeds-Shepp curve.
When no vertex makes progress (a doorway that the tree's uniform samples rarely land in), the
car drives a route hop instead: one Reeds-Shepp curve to a pose 0.6-3 m along the goal's route,
checked by the planner's validity rule (`route_hop`). When no hop is valid either, the goal is
within a hop's reach and the car faces away from the way to it, it turns round on the spot with
a multi-point turn of checked full-lock arcs (`turn_toward`, `plan.turn`).
Each replan scores the local tree again, so the car returns to local MI as soon as it is better.
The frontier baseline also heads for the nearest viewpoint while its cheapest seeing vertex is
farther by the goal hysteresis and at least `frontier_nearer_saving_m` (the tree spans the known
map and is sparse at its tips, so that vertex can lie rooms back; `frontier_nearer_viewpoint`).

"Explored": no viewpoint is reachable (every frontier cell is unreachable for the footprint, or
was given up after the lidar faced it from within reach with a clear line of sight, or its goal
was marked unreachable after `goal_patience_s` without progress).

A strategy sees the loop only through the `Explorer` it is handed (attributes documented in
`explore.loop.Explorer`); this module imports neither the loop nor OMPL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import scipy.ndimage as ndi
from numpy.typing import NDArray

from carexplore.plan.frontier import (
    choose_frontier_vertex,
    clustered_frontier,
    in_view,
    line_of_sight,
)
from carexplore.plan.routes import (
    GridRoutes,
    body_center_offset_m,
    fit_radius_m,
    open_distances,
)
from carexplore.plan.tour import exact_open_tour
from carexplore.plan.tree import (
    StarTree,
    Tree,
    arc_length_m,
    cusp_cost_m,
    fan_tree,
    path_rates,
    path_samples,
    travel_cost_m,
)

# [nats/m] a path or goal with less MI per metre than this carries nothing worth driving for
MIN_INFO_PER_M = 1e-3
# [m] a tree vertex must bring the car this much closer (route distance) to a global goal
_PROGRESS_M = 0.2
# [m] a global goal is reached when the body centre is within this route distance of it
_ARRIVE_M = 0.3
# A tree path to a global goal longer than this x the route progress it makes is not taken.
_TREE_DETOUR = 4.0
# [m] half the baseline over which `toward` measures the route's slope along a heading
_SLOPE_M = 0.2
# replans without a way toward a nearby global goal before it is given up
_MAX_WAITS = 5
# [m] a new goal within this of the last one continues its patience count
_SAME_GOAL_M = 0.5
# The current goal is kept unless another is better by this factor (no dithering between two).
_GOAL_HYSTERESIS = 1.25
# [m] a trap (`GlobalReach._mark_trap`): its centre this far along the goal's route, its radius
_TRAP_AHEAD_M = 0.8
_TRAP_RADIUS_M = 0.7
# The decision kinds that head for the global goal (`GlobalReach.recovered`); a wait is "global"
_GOAL_KINDS = ("global", "hop", "turn")
# (`planner.tour`) the most regions on a tour, the nearest by route (`plan.tour.MAX_NODES`)
_TOUR_NODES = 10
# [m] the current goal's region stays first while a tour that starts there is this little longer
_TOUR_SLACK_M = 1.0
# `planner.attractor_bias`: a bound on the poses handed to the planner (it draws one at random
# per goal sample); taken evenly over the route order, so near and far keep their proportions
_MAX_ATTRACTORS = 128


@dataclass(frozen=True)
class Decision:
    """What a strategy decided: a path (poses (K,3), gears (K,)) or none; `explored` when no
    reachable frontier remains; `kind` "local", "global" (a tree vertex toward a distant
    goal), "hop" (a Reeds-Shepp curve along its route, `route_hop`) or "turn" (a multi-point
    turn to face the way to it, `turn_toward`), for logs and tests."""

    poses: NDArray[np.float64] | None = None
    gears: NDArray[np.int8] | None = None
    explored: bool = False
    kind: str = "none"


class Strategy(Protocol):
    """Chooses paths for the `Explorer` `ex`."""

    uses_tree: bool  # True: the loop builds an RRT* `Planner` (`ex.planner`)

    def plan(self, ex: Any) -> Decision: ...

    def path_still_valid(self, ex: Any, poses: NDArray[np.float64]) -> bool: ...

    def recovered(self, ex: Any) -> None: ...


@dataclass(frozen=True)
class Goal:
    flat: int  # the viewpoint cell (body centre)
    pose: NDArray[np.float64]  # (3,) the robot pose there (rear axle for the car)
    dist_m: float  # route distance from the robot
    rate: float  # MI per metre (frontier: -dist)


def make_strategy(robot_kind: str, method: str) -> Strategy:
    frontier = method == "frontier"
    if robot_kind == "ground":
        return GridFrontier() if frontier else GridMI()
    return TreeFrontier() if frontier else TreeMI()


# -- shared pieces ------------------------------------------------------------------------------


def routes_for(ex: Any) -> GridRoutes:
    """Routes from the robot's body centre over the known-free cells.

    Not over `ex.planner_free()`: its swept stamps reach past the body (so that the poses the
    robot stood at stay valid for the tree planner), into cells the map does not know, which
    may hold a wall. Routes over them grazed walls: on synthetic18, seeds 1 and 9, four of
    forty runs touched one; over known-free cells none did."""
    sc = ex.scenario
    pose = ex.plan_pose()
    off = body_center_offset_m(sc.robot)
    centre = pose[:2] + off * np.array([math.cos(pose[2]), math.sin(pose[2])])
    return GridRoutes(
        ex.grid.free_mask(),
        ex.frame,
        fit_radius_m(sc.robot, sc.planner.margin_m),
        centre,
        start_radius_m=fit_radius_m(sc.robot, 0.0),
        costly=ex.route_trap,
        cost_factor=1.0 + sc.planner.trap_cost,
    )


def bridge_cells(sc: Any) -> int:
    """`planner.frontier_bridge_m` in the map's cells: the gap `plan.frontier.frontier_labels`
    bridges."""
    return int(math.floor(sc.planner.frontier_bridge_m / sc.map.resolution_m + 1e-9))


def viewpoints(ex: Any, routes: GridRoutes, spacing_m: float) -> tuple[NDArray, NDArray]:
    """Reachable viewpoint cells on a lattice of `spacing_m` (0: every cell) and the robot pose
    at each, heading its lidar at the nearest live frontier cell: (flat (C,), poses (C,3))."""
    targets = ex.frontier_targets()
    big = clustered_frontier(
        targets,
        ex.scenario.planner.frontier_min_cluster_cells,
        bridge_cells(ex.scenario),
        ex.frontier_links(),
    )
    flat, poses = _viewpoints_of(ex, routes, spacing_m, big)
    if flat.size == 0 and (targets & ~big).any():
        # Clusters smaller than the robot still count before a run may stop as "explored"
        # (every frontier cell looked at or out of reach): they come last, not never (without
        # this, office, frontier, seed 8 stopped as "explored" with 92.9% known).
        flat, poses = _viewpoints_of(ex, routes, spacing_m, targets)
    return flat, poses


# goal viewpoints with their route distances: (flat (C,), poses (C,3), dist_m (C,))
Views = tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]


def goal_viewpoints(ex: Any, routes: GridRoutes) -> Views:
    """`viewpoints` on the goal lattice (`planner.goal_spacing_m`) and their route distances."""
    flat, poses = viewpoints(ex, routes, ex.scenario.planner.goal_spacing_m)
    return flat, poses, routes.dist_m.ravel()[flat]


def attractor_poses(ex: Any, views: Views | None) -> NDArray[np.float64] | None:
    """(`planner.attractor_bias`) The goal viewpoints `views` within `attractor_route_m` of the
    car by route, nearest first, at most `_MAX_ATTRACTORS` spread evenly over that order, for
    `Explorer.grow_tree`; None when the key is off or no views are given."""
    cfg = ex.scenario.planner
    if cfg.attractor_bias <= 0.0 or views is None:
        return None
    _, poses, dist = views
    near = np.flatnonzero(dist <= cfg.attractor_route_m)
    near = near[np.argsort(dist[near], kind="stable")]
    if len(near) > _MAX_ATTRACTORS:
        near = near[np.linspace(0, len(near) - 1, _MAX_ATTRACTORS).round().astype(int)]
    out = poses[near]  # a copy (fancy indexing)
    out[:, 2] = np.remainder(out[:, 2] + math.pi, 2.0 * math.pi) - math.pi  # [-pi, pi)
    return out


def _attractor_views(ex: Any) -> tuple[GridRoutes | None, Views | None]:
    """This replan's routes and goal viewpoints where the tree's attractors
    (`planner.attractor_bias`) need them before it grows, else (None, None). Made once, they
    serve the growth and the goal choice after it: nothing between the two changes the map, the
    pose, the traps or the goals given up."""
    if ex.scenario.planner.attractor_bias <= 0.0:
        return None, None
    routes = routes_for(ex)
    return routes, goal_viewpoints(ex, routes)


def _viewpoints_of(
    ex: Any, routes: GridRoutes, spacing_m: float, live: NDArray[np.bool_]
) -> tuple[NDArray, NDArray]:
    sc = ex.scenario
    frame = ex.frame
    if not live.any():
        return np.empty(0, np.int64), np.empty((0, 3))
    dist, (ny_i, nx_i) = ndi.distance_transform_edt(~live, return_indices=True)
    ok = routes.reachable & routes.traversable & ~ex.bad_goal
    # The lidar sits (mount - body-centre offset) ahead of the viewpoint: keep the frontier
    # within reach of the lidar, not of the body centre.
    ahead = sc.sensor.mount_x_m - body_center_offset_m(sc.robot)
    ok &= dist * frame.resolution_m <= sc.planner.frontier_reach_m + min(ahead, 0.0)
    step = max(1, round(spacing_m / frame.resolution_m)) if spacing_m > 0 else 1
    if step > 1:
        lattice = np.zeros_like(ok)
        lattice[step // 2 :: step, step // 2 :: step] = True
        ok &= lattice
    flat = np.flatnonzero(ok)
    if flat.size == 0:
        return flat, np.empty((0, 3))
    centre = frame.flat_to_world(flat)
    iy, ix = np.divmod(flat, frame.shape[1])
    target = frame.cell_to_world(ny_i[iy, ix], nx_i[iy, ix])
    # The nearest frontier cell must be in sight (not behind a wall whose face noise freed).
    seen = line_of_sight(ex.planner_free(), frame, centre, target)
    flat, centre, target = flat[seen], centre[seen], target[seen]
    yaw = np.arctan2(target[:, 1] - centre[:, 1], target[:, 0] - centre[:, 0])
    if sc.robot.kind == "ground":
        yaw = np.zeros_like(yaw)
    elif sc.planner.viewpoint_turn_rad > 0:
        yaw = _toward_arrival(yaw, arrival_yaw(routes, flat), sc.planner.viewpoint_turn_rad)
    poses = _poses_at(centre, yaw, body_center_offset_m(sc.robot))
    if sc.robot.kind != "ground" and sc.planner.viewpoint_fits:
        # A disk that fits is not a car that fits facing the frontier: by a wall, the pose that
        # faces a frontier cell behind it puts the car's nose in the wall (the held-out office
        # floor at -5 deg, frontier, seed 1: 39 s at 67% known chasing two such poses).
        g = ex.grid
        fits = ex.planner.poses_valid(poses, ex.planner_free(), g.origin_xy_m, g.resolution_m)
        flat, poses = flat[fits], poses[fits]
    return flat, poses


# [cells] how far back along its route a viewpoint's arrival heading is taken (`arrival_yaw`):
# one 8-connected step is a 45 deg quantum; six (0.3 m at 5 cm) average the staircase out
_ARRIVAL_STEPS = 6


def arrival_yaw(routes: GridRoutes, flat: NDArray[np.int64]) -> NDArray[np.float64]:
    """(C,) [rad] the heading in which a route from the start arrives at each cell `flat`: along
    the chord from the cell `_ARRIVAL_STEPS` back on its shortest route (the Dijkstra
    predecessors) to it; 0 where the cell is the start."""
    back = np.asarray(flat, dtype=np.int64).copy()
    for _ in range(_ARRIVAL_STEPS):
        prev = routes.pred[back]
        back = np.where(prev >= 0, prev, back)
    a = routes.frame.flat_to_world(back)
    b = routes.frame.flat_to_world(np.asarray(flat, dtype=np.int64))
    d = b - a
    return np.where(np.any(d != 0, axis=1), np.arctan2(d[:, 1], d[:, 0]), 0.0)


def _toward_arrival(
    facing: NDArray[np.float64], arrival: NDArray[np.float64], max_off_rad: float
) -> NDArray[np.float64]:
    """(C,) [rad] the headings nearest `arrival` that keep the bearings `facing` within
    `max_off_rad` of them: `arrival` itself where the bearing lies within that of it already."""
    off = np.angle(np.exp(1j * (arrival - facing)))  # arrival - facing, wrapped to [-pi, pi]
    return np.angle(np.exp(1j * (facing + np.clip(off, -max_off_rad, max_off_rad))))


def _body_centres(poses: NDArray[np.float64], off_m: float) -> NDArray[np.float64]:
    """(..., 2) the body centre of each car pose (..., 3): `off_m` ahead of its rear axle."""
    yaw = poses[..., 2]
    return poses[..., :2] + off_m * np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)


def _poses_at(
    centre: NDArray[np.float64], yaw: NDArray[np.float64], off_m: float
) -> NDArray[np.float64]:
    """(..., 3) the car poses whose body centres are `centre` (..., 2) at headings `yaw` (...):
    the inverse of `_body_centres`."""
    xy = centre - off_m * np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    return np.concatenate([xy, yaw[..., None]], axis=-1)


def _scan_gains(
    ex: Any, poses: NDArray[np.float64], dist_m: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The MI of one scan at each viewpoint (§VI.B's gain), at the best of
    `planner.goal_headings` lidar headings: (poses (C, 3) at those headings, gains (C,)).

    The headings are spread evenly round the circle from the one facing the viewpoint's nearest
    frontier cell (the first, kept on ties); the body centre stays on the viewpoint cell. Opt-in
    (default 1, that heading alone): measured with 8, seed 0, approx-fsmi drove farther to 90%
    than frontier on warehouse and apt12 (docs/exploration-log.md, "After 155b051"), though a
    lidar narrower than a full turn sees what it faces (on ring30 at 13.8 s the viewpoint beside
    the start room's unseen pocket faced a fragment of the scan's edge)."""
    sc = ex.scenario
    k = sc.planner.goal_headings
    if sc.robot.kind == "ground" or sc.sensor.fov_rad >= 2 * math.pi:
        k = 1  # a full-turn lidar sees the same at every heading; ground poses keep yaw 0
    tree_poses = poses
    if k > 1:
        off = body_center_offset_m(sc.robot)
        turns = 2.0 * math.pi * np.arange(k)[:, None] / k
        yaw = np.angle(np.exp(1j * (poses[None, :, 2] + turns)))
        cand = _poses_at(_body_centres(poses, off)[None], yaw, off)
        cand[0] = poses  # bit for bit the frontier-facing pose
        tree_poses = cand.reshape(-1, 3)
    tree = StarTree.build(ex.plan_pose().copy(), tree_poses, np.tile(dist_m, k))
    ex.time_methods_on(tree)
    gain = ex.score(tree)[1:]
    if k == 1:
        return poses, gain
    gain = gain.reshape(k, -1)
    if sc.planner.viewpoint_fits:  # the first heading passed the rule in `_viewpoints_of`
        g = ex.grid
        fits = ex.planner.poses_valid(
            tree_poses[len(poses) :], ex.planner_free(), g.origin_xy_m, g.resolution_m
        ).reshape(k - 1, -1)
        gain[1:] = np.where(fits, gain[1:], -np.inf)
    best = np.argmax(gain, axis=0)  # the first maximum: the frontier-facing heading on ties
    col = np.arange(len(poses))
    return cand[best, col], gain[best, col]


def _route_gains(
    ex: Any,
    routes: GridRoutes,
    flat: NDArray[np.int64],
    poses: NDArray[np.float64],
    dist_m: NDArray[np.float64],
) -> NDArray[np.float64]:
    """(k,) §VI.C's path MI of the drive to each goal: a scan every `mi.pose_spacing_m` along
    its string-pulled route, the lidar heading along the route, then the goal's own scan
    (`poses`, facing its frontier) at the end, the independence rule across them all, as
    `TreeMI._as_driven` scores a local path (less the scan at the car). The car may not
    drive the route as such (a tree vertex toward it, a hop, a turn), but the scans along it
    are what a drive there sees."""
    sc = ex.scenario
    off = body_center_offset_m(sc.robot)
    spacing = sc.mi.pose_spacing_m
    samples = []
    for f, pose in zip(flat, poses, strict=True):
        route = routes.path_to(int(f), shortcut=True)  # body centres, yaw along the motion
        car = _poses_at(route[:, :2], route[:, 2], off)
        s = arc_length_m(car)
        along = path_samples(car, spacing)
        # the goal's scan replaces a route scan within half a spacing of the route's end
        marks = np.arange(spacing, s[-1] + 1e-9, spacing)
        along = along[marks < s[-1] - 0.5 * spacing]
        samples.append(np.vstack([along, pose[None, :]]))
    # No scan at the car: a goal's one-scan gain has none either, and a local path's
    # root scan (common to all of them) added to a goal a few cm away made it beat every local
    # path while the car stood by it (maze20, seed 0, at 10.7 s: 2 s of replans in place).
    fan = fan_tree(ex.plan_pose().copy(), samples, poses, dist_m, root_scan=False)
    ex.time_methods_on(fan)  # `--time-methods` times every method on the same scans
    return ex.score(fan)[1:]


class GlobalReach:
    """Chooses distant goals (viewpoints) and the tree vertex that heads for them."""

    def __init__(self) -> None:
        self.goal: Goal | None = None
        self._best_d = math.inf
        self._since_t = 0.0
        # replans with neither a vertex nor a hop since this goal was chosen (a drive toward it
        # in between does not reset the count; a new goal does), and when the first was [s]
        self._waits = 0
        self._first_wait_t = 0.0
        self._recoveries = 0  # recoveries begun while heading for this goal (`recovered`)
        self.unreachable = 0  # goals given up for lack of progress

    def choose(
        self,
        ex: Any,
        routes: GridRoutes,
        by_mi: bool,
        *,
        track: bool = True,
        views: Views | None = None,
    ) -> Goal | None:
        """The goal with the most MI per route metre (`by_mi`) or the nearest; None: none left.
        Without `track` it is only weighed (not made the goal, its patience not counted):
        `pursue` it to head for it. `views`: `goal_viewpoints` on `routes`, if already made."""
        sc = ex.scenario
        flat, poses, dist = self._viewpoints(ex, routes, views)
        if flat.size == 0:
            return None
        if by_mi:
            poses, gain = _scan_gains(ex, poses, dist)
            rate = gain / np.maximum(dist, sc.planner.min_path_m)
            if not np.max(rate) > MIN_INFO_PER_M:  # occluded frontiers: visit them to give up
                rate = -dist
            elif sc.planner.goal_route_scans > 0 and sc.robot.kind != "ground":
                rate = self._route_rates(ex, routes, flat, poses, dist, rate)
        else:
            rate = -dist
        return self._take(ex, flat, poses, dist, rate, track)

    def _take(
        self,
        ex: Any,
        flat: NDArray[np.int64],
        poses: NDArray[np.float64],
        dist: NDArray[np.float64],
        rate: NDArray[np.float64],
        track: bool = True,
    ) -> Goal | None:
        """The viewpoint of highest `rate` (the current goal where the best is not `_better`),
        pursued if `track` (`choose`)."""
        best = int(np.argmax(rate))
        if self.goal is not None:
            keep = np.flatnonzero(flat == self.goal.flat)
            if keep.size and _better(rate[best], rate[keep[0]]) is False:
                best = int(keep[0])
        goal = Goal(int(flat[best]), poses[best], float(dist[best]), float(rate[best]))
        if not track:
            return goal
        self.pursue(ex, goal)
        return self.goal  # None where its patience ran out just now

    def _viewpoints(self, ex: Any, routes: GridRoutes, views: Views | None = None) -> Views:
        """`goal_viewpoints` (`views` where given); where none is left, the current goal is
        dropped too."""
        flat, poses, dist = goal_viewpoints(ex, routes) if views is None else views
        if flat.size == 0:
            self.goal = None
        return flat, poses, dist

    def choose_tour(
        self, ex: Any, routes: GridRoutes, views: Views | None = None
    ) -> Goal | None:
        """(`planner.tour`) The goal first on the shortest open tour
        (`plan.tour.exact_open_tour`) over the regions that hold viewpoints worth a scan:
        squares of `planner.tour_bin_m` on the map's grid, each stood for by its viewpoint with
        the most MI in one scan (§VI.B's gain; the nearest on ties); those whose gain is at
        least `planner.tour_min_gain` of the best region's, the `_TOUR_NODES` nearest by route.
        The car's legs are by known route, the others by `plan.routes.open_distances` (through
        unseen cells at `planner.tour_unknown_cost`). The current goal's region stays first
        while a tour that starts there is no more than `_TOUR_SLACK_M` longer. Occluded
        frontiers only: the nearest viewpoint, as `choose` takes it. Pursued (`pursue`); None:
        no viewpoint left, or its patience ran out just now. `views` as for `choose`."""
        sc = ex.scenario
        flat, poses, dist = self._viewpoints(ex, routes, views)
        if flat.size == 0:
            return None
        at, gain = _scan_gains(ex, poses, dist)
        rate = gain / np.maximum(dist, sc.planner.min_path_m)
        cand = np.flatnonzero(rate > MIN_INFO_PER_M)
        if cand.size == 0:  # the nearest viewpoint, as `choose(ex, routes, False)` takes it
            return self._take(ex, flat, poses, dist, -dist)
        poses = at
        region = self._region_ids(ex, flat)
        # within each region, the most gain first, then the nearest; the first of each stands
        by = cand[np.lexsort((dist[cand], -gain[cand], region[cand]))]
        reps = by[np.r_[True, region[by][1:] != region[by][:-1]]]
        reps = reps[gain[reps] >= sc.planner.tour_min_gain * gain[reps].max()]
        reps = reps[np.argsort(dist[reps], kind="stable")[:_TOUR_NODES]]
        # Over known cells a corridor's frontier is one place, not the way on to what lies
        # beyond it (ring30, seed 0, at 76 s: the corridor on and then back to an unseen room's
        # door was the shorter tour, the ring's far side 34 m round the known half). Through
        # unseen cells (`tour_unknown_cost`) an unseen room looks like a passage instead:
        # measured worse at 1 and 2 (docs/exploration-log.md, "After cc331aa").
        g = ex.grid
        between = open_distances(
            g.free_mask(), g.unknown_mask(), ex.frame,
            fit_radius_m(sc.robot, sc.planner.margin_m), flat[reps],
            sc.planner.tour_unknown_cost,
        )
        order, by_first = exact_open_tour(dist[reps], between)
        k = int(order[0])
        if self.goal is not None:
            same = np.flatnonzero(region[reps] == self._region_ids(ex, np.array([self.goal.flat])))
            if same.size and by_first[same[0]] <= by_first[k] + _TOUR_SLACK_M:
                k = int(same[0])
        b = int(reps[k])
        self.pursue(ex, Goal(int(flat[b]), poses[b], float(dist[b]), float(rate[b])))
        return self.goal

    @staticmethod
    def _region_ids(ex: Any, flat: NDArray[np.int64]) -> NDArray[np.int64]:
        """(n,) the tour region of each cell `flat`: a square of `planner.tour_bin_m` on the
        map's grid, numbered row by row."""
        bin_m = ex.scenario.planner.tour_bin_m
        iy, ix = np.divmod(np.asarray(flat, dtype=np.int64), ex.frame.shape[1])
        per = max(1, int(round(bin_m / ex.frame.resolution_m)))
        cols = -(-ex.frame.shape[1] // per)
        return (iy // per) * cols + ix // per

    def _route_rates(
        self,
        ex: Any,
        routes: GridRoutes,
        flat: NDArray[np.int64],
        poses: NDArray[np.float64],
        dist_m: NDArray[np.float64],
        rate: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """(C,) the rates of the `planner.goal_route_scans` best goals by one scan (`rate`),
        and of the current goal, scored again along their routes (`_route_gains`) per route
        metre; -inf for the others, so that the goal is chosen among like-scored routes."""
        sc = ex.scenario
        top = np.argsort(-rate, kind="stable")[: sc.planner.goal_route_scans]
        if self.goal is not None:
            top = np.union1d(top, np.flatnonzero(flat == self.goal.flat))
        top = top[rate[top] > MIN_INFO_PER_M]
        out = np.full_like(rate, -np.inf)
        gains = _route_gains(ex, routes, flat[top], poses[top], dist_m[top])
        out[top] = gains / np.maximum(dist_m[top], sc.planner.min_path_m)
        return out

    def pursue(self, ex: Any, goal: Goal) -> None:
        """Patience: a goal whose route distance has not shrunk by `_PROGRESS_M` for
        `goal_patience_s` is marked unreachable (with its neighbourhood)."""
        prev = self.goal
        same = (
            prev is not None
            and float(
                np.hypot(*(ex.frame.flat_to_world(prev.flat) - ex.frame.flat_to_world(goal.flat)))
            )
            <= _SAME_GOAL_M
        )
        if not same:
            self._waits = 0
            self._recoveries = 0
        if not same or goal.dist_m < self._best_d - _PROGRESS_M:
            self._best_d = goal.dist_m
            self._since_t = ex.t_s
        self.goal = goal
        if ex.t_s - self._since_t > ex.scenario.planner.goal_patience_s:
            self._give_up(ex, goal)

    def waited(self, ex: Any, tree: Tree) -> None:
        """No tree vertex and no route hop led toward the goal this replan. After `_MAX_WAITS`
        such replans (each a fresh tree), spread over at least `stuck_s`, a goal within
        `_HOP_MAX_M` by route, where the hop tried the goal pose itself, is given up like one
        that made no progress (an unseen 28 m hall with 5 cm posts: the car waited up to 20 s
        at a time, facing away from a viewpoint 0.1-0.6 m off). A farther goal may just be
        beyond a small tree for a while.

        A tree of the root alone says nothing about the goal: the car is boxed in, which the
        stuck rule's recovery is for. Nor do five replans a tenth of a second apart (a replan
        that drives nothing is followed by another the next step): on an unseen apartment
        with 5 cm posts the car, boxed in by posts at a doorway, gave up all five viewpoints of
        the room behind it in 6 s, and a fifth of the map was never seen.

        With `planner.goal_reached_give_up` (the default), a goal within `_PROGRESS_M` of the car by
        route is given up at the first wait: the car stands on it (no vertex can come `_PROGRESS_M`
        nearer). Facing its heading within `_TURN_RAD`, what a scan from there sees, the car's scans
        see; facing further off, the turn to it just failed, and standing still does not make room
        (unseen grid, approx-fsmi, seed 0: 3 s at a time on goals 0.07-0.17 m off, facing 139-176
        deg away, in corridors too narrow to turn round)."""
        g = self.goal
        if ex.scenario.planner.goal_reached_give_up and g is not None and g.dist_m <= _PROGRESS_M:
            self._give_up(ex, g)
            return
        if len(tree.poses) <= 1:
            return
        if self._waits == 0:
            self._first_wait_t = ex.t_s
        self._waits += 1
        if (
            g is not None
            and g.dist_m <= _HOP_MAX_M
            and self._waits >= _MAX_WAITS
            and ex.t_s - self._first_wait_t >= ex.scenario.planner.stuck_s
        ):
            self._give_up(ex, g)

    def recovered(self, ex: Any) -> None:
        """The loop begins a recovery (a contact, the stuck rule, a near miss). One begun while
        the car heads for a goal within `_HOP_MAX_M` by route (the last decision a global
        drive, hop, turn or wait) counts toward it; at `planner.goal_recoveries` the goal is
        given up like one that made no progress. Where the car reaches a viewpoint only into a
        pose no tree leaves, the recovery backs it out and the next replan drives it back: a
        loop of recoveries the patience rule ends only after `goal_patience_s` (the unseen fan
        room, approx-fsmi, seed 0: four recoveries and 18 s standing 0.3 m from one goal).
        A farther goal's recovery is about the way there, not the goal."""
        limit = ex.scenario.planner.goal_recoveries
        d = ex.last_decision
        g = self.goal
        if limit == 0 or g is None or d is None or d.kind not in _GOAL_KINDS:
            return
        if g.dist_m > _HOP_MAX_M:
            return
        self._recoveries += 1
        if self._recoveries >= limit:
            self._mark_trap(ex, g)
            self._give_up(ex, g)

    def _mark_trap(self, ex: Any, goal: Goal) -> None:
        """Where the car failed at a goal by recoveries, the way there is a trap for routes
        (`planner.trap_cost`): a disk of `_TRAP_RADIUS_M` round the point `_TRAP_AHEAD_M`
        along the goal's route from the car. Routes are disk fits and ignore the turning
        radius: on the unseen grid a 0.6 m strip between a post and a corridor's wall fits the
        car's width but not a 90 deg turn; with the give-up rule
        alone the frontier baseline gave up one viewpoint beyond it after another, recovering
        there 18 times (84.6 -> 49.7%, seed 0; 68.7% with traps). Ahead of the car, not round
        it: a disk round the car would weigh the way back out as much as the way on. A route
        shorter than `_TRAP_AHEAD_M` puts the trap at the goal."""
        if ex.scenario.planner.trap_cost <= 0.0:
            return
        routes = routes_for(ex)
        # The goal was chosen at the last replan; the scans since may have cut it off (a wall
        # seen beside it), and then it has no route to put a trap on.
        if not routes.reachable.ravel()[goal.flat]:
            return
        xy, s = _route_arc(routes, goal)
        x, y = (float(np.interp(_TRAP_AHEAD_M, s, xy[:, k])) for k in (0, 1))
        ex.route_trap |= ex.frame.disk_mask(x, y, _TRAP_RADIUS_M)

    def _give_up(self, ex: Any, goal: Goal) -> None:
        c = ex.frame.flat_to_world(goal.flat)
        ex.bad_goal |= ex.frame.disk_mask(c[0], c[1], _SAME_GOAL_M)
        self.unreachable += 1
        self.goal = None
        self._best_d = math.inf
        self._waits = 0
        self._recoveries = 0

    def toward(self, ex: Any, tree: Tree, routes: GridRoutes, goal: Goal) -> int:
        """The vertex to drive for `goal`: among vertices whose body centre is at least
        `_PROGRESS_M` closer to it by route, the one with the least tree cost + route distance
        left; at the goal, prefer vertices that see its frontier. -1 if none makes progress."""
        sc = ex.scenario
        frame = ex.frame
        to_goal = routes.distances_from(goal.flat).ravel()
        p = tree.poses
        centre, d, d_root = _vertex_routes(ex, tree, routes, goal)
        ok = np.isfinite(d) & (d <= d_root - _PROGRESS_M)
        # A tree path much longer than the route progress it buys is a detour (hall28, seed 0:
        # a 33 m winding tree path toward a goal 3 m away by route took 38 s).
        gain = np.maximum(d_root - d, sc.planner.min_path_m)
        ok &= tree.cost_m <= _TREE_DETOUR * gain
        ok[0] = False
        if not ok.any():
            return -1
        # Facing away from the goal along its route costs a turn later, about pi r when facing
        # straight back: Reeds-Shepp curves reverse as cheaply as they go forward, and a car
        # that backed down a corridor arrived facing away from the frontier it came for (two
        # rooms test, hall28) and waited there. The slope of the route distance along the
        # heading, over +-_SLOPE_M, is about cos(heading - route direction).
        h = np.column_stack([np.cos(p[:, 2]), np.sin(p[:, 2])])
        ahead = centre + _SLOPE_M * h
        behind = centre - _SLOPE_M * h
        d_a = to_goal[frame.flat_of_xy(ahead[:, 0], ahead[:, 1])]
        d_b = to_goal[frame.flat_of_xy(behind[:, 0], behind[:, 1])]
        known = np.isfinite(d_a) & np.isfinite(d_b)
        rise = np.subtract(d_b, d_a, out=np.zeros_like(d_a), where=known)
        slope = np.clip(rise / (2 * _SLOPE_M), -1.0, 1.0)
        turn = 0.5 * (1.0 - slope) * math.pi * ex.planner.turning_radius_m
        total = np.where(ok, tree.cost_m + d + turn, np.inf)
        arrive = ok & (d <= _ARRIVE_M)
        if arrive.any():
            yaw_err = np.abs(np.angle(np.exp(1j * (p[:, 2] - goal.pose[2]))))
            total = np.where(arrive, tree.cost_m + yaw_err * 0.5, np.inf)
        return int(np.argmin(total))


def _vertex_routes(
    ex: Any, tree: Tree, routes: GridRoutes, goal: Goal
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """The tree's vertices' body centres (V, 2), their route distances [m] to `goal` (V,) and
    the root's (the goal's own distance where the root's cell has none)."""
    centre = _body_centres(tree.poses, body_center_offset_m(ex.scenario.robot))
    d = routes.distances_from(goal.flat).ravel()[ex.frame.flat_of_xy(centre[:, 0], centre[:, 1])]
    return centre, d, d[0] if math.isfinite(d[0]) else goal.dist_m


def _route_arc(routes: GridRoutes, goal: Goal) -> tuple[NDArray, NDArray]:
    """The goal's string-pulled route, (xy (K,2), arc length from its start s [m] (max(K,1),))."""
    xy = routes.path_to(goal.flat, shortcut=True)[:, :2]
    return xy, np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])


# [m] route hops: targets this far along the route (farthest first), every _HOP_STEP_M
_HOP_MIN_M = 0.6
_HOP_MAX_M = 3.0
_HOP_STEP_M = 0.3
# A hop whose Reeds-Shepp length exceeds this x its route distance is a detour: not taken.
_HOP_DETOUR = 2.5


def route_hop(ex: Any, routes: GridRoutes, goal: Goal) -> tuple[NDArray, NDArray] | None:
    """One checked Reeds-Shepp curve from the car to a pose on the route toward `goal` (the
    farthest of the route points `_HOP_MIN_M`.. `_HOP_MAX_M` ahead that a valid curve reaches,
    heading along the route; the goal pose itself when it is that close): (poses, gears) or
    None. For a doorway or a gap that RRT*'s 200 uniform samples rarely land in: the route runs
    through its middle, and a curve along it is checked like every tree edge (the validity rule
    every `check_resolution_m`)."""
    sc = ex.scenario
    g = ex.grid
    xy, s = _route_arc(routes, goal)
    if len(xy) < 2:
        return None
    off = body_center_offset_m(sc.robot)
    free = ex.planner_free()
    occupied = g.occupied_mask()
    pose = ex.plan_pose()
    marks = np.arange(_HOP_MAX_M, _HOP_MIN_M - 1e-9, -_HOP_STEP_M)
    if s[-1] <= _HOP_MAX_M:
        marks = np.concatenate([[s[-1]], marks[marks < s[-1] - 0.5 * _HOP_STEP_M]])
    for m in marks:
        if m == s[-1]:
            target = goal.pose
        else:
            # heading along the route: the chord over +-0.3 m around the point
            a, c, b = (
                np.array([np.interp(t, s, xy[:, 0]), np.interp(t, s, xy[:, 1])])
                for t in (max(m - 0.3, 0.0), m, min(m + 0.3, s[-1]))
            )
            yaw = math.atan2(b[1] - a[1], b[0] - a[0])
            target = np.array([c[0] - off * math.cos(yaw), c[1] - off * math.sin(yaw), yaw])
        if ex.planner.rs_distance(pose, target) > _HOP_DETOUR * max(m, _HOP_MIN_M):
            continue
        poses, gears = ex.planner.rs_path(pose, target, step_m=sc.planner.check_resolution_m)
        if ex.planner.is_valid_path(
            poses, free, g.origin_xy_m, g.resolution_m, occupied_mask=occupied
        ):
            return poses, gears
    return None


# [rad] a car heading further than this from the way to its goal turns round (`turn_toward`)
_TURN_RAD = math.radians(60.0)
# [m] within this route distance of its goal the car faces the goal's heading (the frontier)
_FACE_GOAL_M = 1.0
# [m] a turn to face the route may end at most this much farther from its goal by route
_TURN_DRIFT_M = 1.0


def turn_toward(ex: Any, routes: GridRoutes, goal: Goal) -> tuple[NDArray, NDArray] | None:
    """A multi-point turn (`Planner.turn`) where the car faces away from the way to `goal`:
    toward the goal's heading (its lidar facing the frontier) within `_FACE_GOAL_M` of it by
    route, else along the route `_HOP_MIN_M` ahead; (poses, gears) or None when the car faces
    that way within `_TURN_RAD` already, has no room to turn, or would end the turn farther
    from the goal by route than `_FACE_GOAL_M` (facing the goal's heading) or than
    `_TURN_DRIFT_M` beyond where it began (facing the route). For a car near its
    goal that no tree vertex and no route hop gets there from: a Reeds-Shepp curve to a
    reversed pose sweeps a circle of two turning radii, wider than a corridor (two-rooms test
    with planning ahead: the car backed down the corridor, stopped at the far doorway facing
    away and gave the room up)."""
    pose = ex.plan_pose()
    xy, s = _route_arc(routes, goal)
    if s[-1] <= _FACE_GOAL_M:
        target = float(goal.pose[2])
    else:
        m = _HOP_MIN_M
        ahead = np.array([np.interp(m, s, xy[:, 0]), np.interp(m, s, xy[:, 1])])
        target = math.atan2(ahead[1] - xy[0, 1], ahead[0] - xy[0, 0])
    if abs(math.remainder(target - float(pose[2]), 2.0 * math.pi)) <= _TURN_RAD:
        return None
    g = ex.grid
    turn = ex.planner.turn(
        ex.planner_free(), g.origin_xy_m, g.resolution_m, pose, target,
        occupied_mask=g.occupied_mask(),
    )
    if turn is None:
        return None
    # A turn to face the goal that ends farther from it than `_FACE_GOAL_M` leads nowhere: the
    # next replan hops back toward it, facing the route again, and turns again (the unseen 1.2 m
    # grid, frontier, seed 0: 38 s of turns and hops by a junction, the goal's patience reset
    # each time the goal moved by a cell). Nor does a turn to face the route that ends more
    # than `_TURN_DRIFT_M` farther from the goal than the car began: with room round it the
    # fewest-leg turn is a few long arcs (ring30, approx-fsmi, seed 0, 18.8 s: three legs,
    # 4.75 m, from 1.8 m to over 4 m from a goal by a table, 13 s for 0.7% of the map). Without
    # the turn the car waits, and the wait rule gives the goal up.
    end = _body_centres(turn[0][-1:], body_center_offset_m(ex.scenario.robot))[0]
    d_end = routes.distances_from(goal.flat).ravel()[ex.frame.flat_of_xy(end[0], end[1])]
    limit = _FACE_GOAL_M if s[-1] <= _FACE_GOAL_M else goal.dist_m + _TURN_DRIFT_M
    if not float(d_end) <= limit:
        return None
    return turn


def _nearer_wins(sc: Any, near_m: float, cost_m: float) -> bool:
    """Whether a viewpoint `near_m` away by route beats a tree vertex that costs `cost_m` for the
    frontier baseline (`planner.frontier_nearer_viewpoint`): nearer by the goal hysteresis (route
    distances run shorter than Reeds-Shepp paths), the viewpoint counted as at least
    `min_path_m` away, as the tree's vertices are, and by at least `frontier_nearer_saving_m`:
    without that floor the car chased viewpoints 0.1-1.6 m away (the far edges of corner scans)
    and the unseen office floor fell to 76.2%. Never true for a larger `near_m` where false for a
    smaller one."""
    near_m = max(near_m, sc.planner.min_path_m)
    return (
        _GOAL_HYSTERESIS * near_m < cost_m
        and cost_m - near_m >= sc.planner.frontier_nearer_saving_m
    )


def _better(a: float, b: float) -> bool:
    """Whether rate a beats rate b by the hysteresis factor (rates may be negative distances)."""
    if b >= 0:
        return a > _GOAL_HYSTERESIS * b
    return a > b / _GOAL_HYSTERESIS


# [rad] an end heading within this of one already tried adds nothing (`end_variants`)
_SAME_HEADING_RAD = math.radians(10.0)
# [m] a vertex this close to the car is not re-headed: the curve would be a turn on the spot
_MIN_CHORD_M = 0.2


def end_variants(ex: Any, ends: NDArray[np.float64]) -> list[tuple[NDArray, NDArray]]:
    """(`planner.end_headings`) Checked single Reeds-Shepp curves (poses, gears) from the car to
    each of `ends`' (n, 3) positions at other headings, in order: along the chord from the car
    (facing away from it when the end lies behind, as a reversing car does), the car's own
    heading, and the tangent of the circular arc through both (2 chord - heading). Headings
    within `_SAME_HEADING_RAD` of the end's own or of one already tried are skipped.

    Why: a tree vertex's heading is a random draw, and the path to it must end there. The MI
    rule favours short paths (a scan's new cells per metre fall off with length), so the car
    drove one 1-1.5 m path after another and each ended at a random heading: on the unseen
    ring hall, seed 0, the long corridor legs were 1.10-1.53 x their straight length (both
    methods), at 0.80-0.86 of the car's top speed. Measured neutral over 36 runs
    (docs/exploration-log.md, "After e4fe402"): the car still brakes at every path's end."""
    start = np.asarray(ex.plan_pose(), dtype=np.float64)
    g = ex.grid
    free = ex.planner_free()  # both masks once for every end: each is a pass over the grid
    occupied = g.occupied_mask()
    out = []
    for end in np.asarray(ends, dtype=np.float64).reshape(-1, 3):
        dx, dy = float(end[0] - start[0]), float(end[1] - start[1])
        if math.hypot(dx, dy) < _MIN_CHORD_M:
            continue
        chord = math.atan2(dy, dx)
        if math.cos(chord - float(start[2])) < 0.0:
            chord += math.pi
        tried = [float(end[2])]
        for h in (chord, float(start[2]), 2.0 * chord - float(start[2])):
            if min(abs(math.remainder(h - t, 2.0 * math.pi)) for t in tried) < _SAME_HEADING_RAD:
                continue
            tried.append(h)
            target = np.array([end[0], end[1], math.remainder(h, 2.0 * math.pi)])
            poses, gears = ex.planner.rs_path(start, target)
            if ex.planner.is_valid_path(
                poses, free, g.origin_xy_m, g.resolution_m, occupied_mask=occupied
            ):
                out.append((poses, gears))
    return out


def frontier_view_rad(sc: Any) -> float:
    """[rad] the field of view in which the frontier baseline's tree vertex sees a frontier
    cell: the lidar's, less `planner.frontier_view_margin_rad` on each side, but at least half
    of it (a narrow lidar keeps a field to look with); a full circle has no edge to keep off."""
    fov = sc.sensor.fov_rad
    if fov >= 2.0 * math.pi:
        return fov
    return max(fov - 2.0 * sc.planner.frontier_view_margin_rad, 0.5 * fov)


def _sees_cluster(ex: Any, pose: NDArray[np.float64], cells_xy: NDArray[np.float64]) -> bool:
    """Whether the lidar at `pose` has a cell of `cells_xy` in view, by `choose_frontier_vertex`'s
    rule (reach, `frontier_view_rad`, line of sight over the planner's free cells)."""
    sc = ex.scenario
    h = float(pose[2])
    sensor = pose[:2] + sc.sensor.mount_x_m * np.array([math.cos(h), math.sin(h)])
    reach = sc.planner.frontier_reach_m
    near = cells_xy[in_view(sensor, h, cells_xy, reach, frontier_view_rad(sc))]
    if len(near) == 0:
        return False
    return bool(line_of_sight(ex.planner_free(), ex.frame, sensor[None, :], near).any())


# -- the car: RRT* trees ------------------------------------------------------------------------


class _TreeBase:
    uses_tree = True
    by_mi = False

    def __init__(self) -> None:
        self.reach = GlobalReach()

    def path_still_valid(self, ex: Any, poses: NDArray[np.float64]) -> bool:
        g = ex.grid
        return ex.planner.is_valid_path(
            poses, ex.planner_free(), g.origin_xy_m, g.resolution_m,
            occupied_mask=g.occupied_mask(),
        )

    def recovered(self, ex: Any) -> None:
        self.reach.recovered(ex)

    def _global(
        self,
        ex: Any,
        tree: Tree,
        routes: GridRoutes | None = None,
        views: Views | None = None,
    ) -> Decision:
        """Toward the global goal (`GlobalReach.choose`); `routes`, `views` as the plan made
        them, or None to make them now."""
        if routes is None:
            routes, views = routes_for(ex), None
        goal = self.reach.choose(ex, routes, self.by_mi, views=views)
        if goal is None:
            return Decision(explored=True)
        return _head_for(ex, self.reach, routes, goal, tree)


def _head_for(ex: Any, reach: GlobalReach, routes: GridRoutes, goal: Goal, tree: Tree) -> Decision:
    """Toward `goal`: the tree vertex `GlobalReach.toward` picks, else a hop, a turn or a wait."""
    v = reach.toward(ex, tree, routes, goal)
    if v > 0:
        poses, gears = ex.tree_path(tree, v)
        return Decision(poses, gears, kind="global")
    return _hop_or_wait(ex, reach, routes, goal, tree)


def _hop_or_wait(
    ex: Any, reach: GlobalReach, routes: GridRoutes, goal: Goal, tree: Tree
) -> Decision:
    hop = route_hop(ex, routes, goal)
    if hop is not None:
        return Decision(hop[0], hop[1], kind="hop")
    # Only for a goal within a hop's reach (the one the wait rule would give up): toward a
    # farther one a tree vertex in reverse makes progress as well, and facing matters on arrival.
    turn = turn_toward(ex, routes, goal) if goal.dist_m <= _HOP_MAX_M else None
    if turn is not None:
        return Decision(turn[0], turn[1], kind="turn")
    reach.waited(ex, tree)
    return Decision(kind="global")


class TreeMI(_TreeBase):
    """§VI.C: the RRT* path with the most MI per metre, or a distant goal when that is better
    or when the map has stopped growing (`Explorer.map_stalled`)."""

    by_mi = True

    def plan(self, ex: Any) -> Decision:
        # Every branch below weighs a global goal: its routes and viewpoints are made once, before
        # the growth, and serve the tree's attractors too (the same state as after it).
        routes = routes_for(ex)
        views = goal_viewpoints(ex, routes)
        tree = ex.grow_tree(attractor_poses(ex, views))
        score = ex.score(tree)
        if ex.scenario.planner.tour:
            return self._plan_tour(ex, tree, score, routes, views)
        drive, rate = self._local(ex, tree, score)
        if drive is not None and rate > MIN_INFO_PER_M:
            goal = self.reach.choose(ex, routes, True, views=views)
            # A map that has stopped growing: what local MI remains is noise on known cells, and
            # the goals left are where the frontier still is (`planner.stall_s`).
            if goal is None or (rate >= goal.rate and not ex.map_stalled()):
                poses, gears = drive
                # No viewpoint left: what local MI remains is noise on known cells.
                return Decision(poses, gears, explored=goal is None, kind="local")
            # Where no vertex heads for the better goal: a hop along its route, or wait for a
            # new tree rather than drive the weaker local path (measured, hall seed 0: 88.1% vs
            # 80.3% at 279 s; the same elsewhere).
            return _head_for(ex, self.reach, routes, goal, tree)
        return self._global(ex, tree, routes, views)

    def _plan_tour(
        self,
        ex: Any,
        tree: Tree,
        score: NDArray[np.float64],
        routes: GridRoutes,
        views: Views | None,
    ) -> Decision:
        """(`planner.tour`) Local MI within the tour's first region: the goal is the tour's
        (`GlobalReach.choose_tour`), and a local path counts only if it ends (body centre)
        within `planner.tour_bin_m` of the goal by route, or nearer to it than the car is by
        `_PROGRESS_M`; among those §VI.C's rule chooses. Without one worth driving, the car
        heads for the goal as for any global goal (`GlobalReach.toward`, a hop, a turn)."""
        sc = ex.scenario
        goal = self.reach.choose_tour(ex, routes, views)
        if goal is not None:
            _, d, d_root = _vertex_routes(ex, tree, routes, goal)
            keep = np.isfinite(d) & (
                (d <= sc.planner.tour_bin_m) | (d <= d_root - _PROGRESS_M)
            )
            score = np.where(keep, score, 0.0)
        drive, rate = self._local(ex, tree, score)
        if drive is not None and rate > MIN_INFO_PER_M and (goal is None or not ex.map_stalled()):
            poses, gears = drive
            return Decision(poses, gears, explored=goal is None, kind="local")
        if goal is None:
            return Decision(explored=True)
        return _head_for(ex, self.reach, routes, goal, tree)

    def _local(
        self, ex: Any, tree: Tree, score: NDArray[np.float64]
    ) -> tuple[tuple[NDArray, NDArray] | None, float]:
        """§VI.C's local choice on the scored tree: the path to drive (None: no vertex with MI)
        and its MI per metre, kept as `local_rate`."""
        v, rate = ex.choose_vertex(tree, score)
        drive = None
        if v > 0 and rate > MIN_INFO_PER_M:
            drive, rate = self._as_driven(ex, tree, score, v, rate)
        self.local_rate = rate
        return drive, rate

    def _as_driven(
        self, ex: Any, tree: Tree, score: NDArray[np.float64], v: int, rate: float
    ) -> tuple[tuple[NDArray, NDArray], float]:
        """The local path to drive and its MI per metre. The `planner.rescore_paths` best
        vertices by §VI.C's rate (MI per metre of tree path) are scored again along the paths
        the car would drive to them (`Explorer.tree_path`: shortcut, so shorter, and sweeping
        other cells), a scan every `mi.pose_spacing_m` as on the tree, per metre of that path
        (at least `min_path_m`); the best of them is driven. With 0, vertex `v` at `rate`."""
        k = ex.scenario.planner.rescore_paths
        if k == 0:
            return ex.tree_path(tree, v), rate
        min_m = ex.scenario.planner.min_path_m
        rates = path_rates(tree, score, min_m)
        top = np.argsort(-rates, kind="stable")[:k]
        top = top[np.isfinite(rates[top])]
        paths = [ex.tree_path(tree, int(u)) for u in top]
        if ex.scenario.planner.end_headings:
            paths += end_variants(ex, tree.poses[top])
        spacing = ex.scenario.mi.pose_spacing_m
        samples = [path_samples(p, spacing) for p, _ in paths]
        lengths = np.array([arc_length_m(p)[-1] for p, _ in paths])
        fan = fan_tree(tree.poses[0], samples, np.array([p[-1] for p, _ in paths]), lengths)
        ex.time_methods_on(fan)  # `--time-methods` times every method on the same scans
        driven = ex.score(fan)[1:] / np.maximum(lengths, min_m)
        b = int(np.argmax(driven))
        return paths[b], float(driven[b])


class TreeFrontier(_TreeBase):
    """Nearest frontier for the car: the cheapest tree vertex whose lidar (offset and field of
    view) sees a frontier cluster within `frontier_reach_m`; beyond the tree, the nearest
    viewpoint by route."""

    def plan(self, ex: Any) -> Decision:
        # The routes only where the tree's attractors need them: most replans choose a vertex.
        routes, views = _attractor_views(ex)
        tree = ex.grow_tree(attractor_poses(ex, views))
        ex.time_methods_on(tree)
        sc = ex.scenario
        g = ex.grid
        # The shortest path worth following is the MI rule's too (`choose_vertex`); a frontier
        # seen only from closer is still driven to (as GridFrontier does). "Nearest" is by path
        # length, or with `planner.frontier_cusp_scale` > 0 by travel time: a Reeds-Shepp
        # length counts a cusp, where the car stops and starts again, as nothing.
        r = sc.robot
        cusp = sc.planner.frontier_cusp_scale * cusp_cost_m(
            r.max_speed_mps, r.max_reverse_mps, r.max_accel_mps2
        )
        v, choice = choose_frontier_vertex(
            tree,
            ex.frontier_targets(),
            g.origin_xy_m,
            g.resolution_m,
            reach_m=sc.planner.frontier_reach_m,
            min_cluster_cells=sc.planner.frontier_min_cluster_cells,
            bridge_cells=bridge_cells(sc),
            links=ex.frontier_links(),
            fov_rad=frontier_view_rad(sc),
            sensor_offset_m=sc.sensor.mount_x_m,
            preferred_cost_m=sc.planner.min_path_m,
            sight_mask=ex.planner_free(),
            cost_m=travel_cost_m(tree, cusp),
        )
        cost_m = float(choice.cost_m)
        # A vertex that even a viewpoint at `min_path_m` would not beat skips the route Dijkstra.
        if v > 0 and sc.planner.frontier_nearer_viewpoint and _nearer_wins(sc, 0.0, cost_m):
            # The tree spans the known map, so its cheapest vertex in view of a frontier may be
            # far back while a frontier lies just past the tree's sparse tip (the unseen office
            # floor, seed 0, 65 s: a 14.4 m tree path to the next room, the door of an unvisited
            # one 5 m away by route). Nearest is nearest: the route's viewpoint wins then.
            if routes is None:
                routes = routes_for(ex)
            goal = self.reach.choose(ex, routes, False, track=False, views=views)
            if goal is not None and _nearer_wins(sc, goal.dist_m, cost_m):
                self.reach.pursue(ex, goal)
                if self.reach.goal is not None:  # else given up just now: the vertex, then
                    u = self.reach.toward(ex, tree, routes, goal)
                    if u > 0:
                        poses, gears = ex.tree_path(tree, u)
                        return Decision(poses, gears, kind="global")
                    return _hop_or_wait(ex, self.reach, routes, goal, tree)
        if v > 0:
            poses, gears = ex.tree_path(tree, v)
            if sc.planner.end_headings:
                # the shortest way to where the vertex stands that still sees its frontier
                cells = choice.clusters[choice.cluster].cell_xy
                best = arc_length_m(poses)[-1]
                for p, gs in end_variants(ex, tree.poses[v]):
                    length = arc_length_m(p)[-1]
                    if length < best and _sees_cluster(ex, p[-1], cells):
                        poses, gears, best = p, gs, length
            return Decision(poses, gears, kind="local")
        return self._global(ex, tree, routes, views)


# -- the ground robot of §VI.B: grid routes -----------------------------------------------------

# [m] the §VI.B robot's candidate scanning locations: one every this many metres (both axes)
CANDIDATE_SPACING_M = 0.5


class _GridBase:
    uses_tree = False

    def recovered(self, ex: Any) -> None:
        """The ground robot's goals are routes on the grid: nothing to give up."""

    def path_still_valid(self, ex: Any, poses: NDArray[np.float64]) -> bool:
        iy, ix = ex.frame.clip(*ex.frame.world_to_cell(poses[:, 0], poses[:, 1]))
        return bool(np.all(ex.planner_free()[iy, ix]))

    def _drive(self, routes: GridRoutes, flat: int, kind: str) -> Decision:
        poses = routes.path_to(flat, shortcut=True)
        return Decision(poses, np.ones(len(poses), dtype=np.int8), kind=kind)

    def _nearest_frontier(self, ex: Any, routes: GridRoutes) -> Decision:
        """§VI.B's baseline: the closest viewpoint (any cell), at least `min_path_m` away when
        one is (the robot is to go somewhere)."""
        flat, _ = viewpoints(ex, routes, 0.0)
        if flat.size == 0:
            return Decision(explored=True)
        dist = routes.dist_m.ravel()[flat]
        far = dist >= ex.scenario.planner.min_path_m
        if far.any():
            flat, dist = flat[far], dist[far]
        return self._drive(routes, int(flat[int(np.argmin(dist))]), "global")


class GridMI(_GridBase):
    """§VI.B: travel to the scanning location with the most MI per metre of route."""

    def plan(self, ex: Any) -> Decision:
        routes = routes_for(ex)
        step = max(1, round(CANDIDATE_SPACING_M / ex.frame.resolution_m))
        lattice = np.zeros_like(routes.reachable)
        lattice[step // 2 :: step, step // 2 :: step] = True
        ok = routes.reachable & routes.traversable & lattice
        ok &= routes.dist_m >= ex.scenario.planner.min_path_m
        flat = np.flatnonzero(ok)
        if flat.size:
            xy = ex.frame.flat_to_world(flat)
            cand = np.column_stack([xy, np.zeros(len(flat))])
            dist = routes.dist_m.ravel()[flat]
            tree = StarTree.build(ex.plan_pose().copy(), cand, dist)
            ex.time_methods_on(tree)
            rate = ex.score(tree)[1:] / np.maximum(dist, 1e-9)
            ex.sink.log_scores(ex.t_s, xy, rate)
            best = int(np.argmax(rate))
            if rate[best] > MIN_INFO_PER_M:
                return self._drive(routes, int(flat[best]), "local")
        return self._nearest_frontier(ex, routes)


class GridFrontier(_GridBase):
    """§VI.B's nearest-frontier baseline over the same routes."""

    def plan(self, ex: Any) -> Decision:
        return self._nearest_frontier(ex, routes_for(ex))
