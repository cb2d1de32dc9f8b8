"""Global reach, the "explored" stop, recovery and determinism of the exploration loop, on small
worlds written inside the tests (no timing is asserted)."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from carexplore.explore import strategies
from carexplore.explore.loop import Explorer
from carexplore.explore.strategies import GlobalReach, route_hop, routes_for, viewpoints
from carexplore.mapping.frame import GridFrame
from carexplore.plan.frontier import frontier_clusters, line_of_sight
from carexplore.plan.routes import (
    GridRoutes,
    body_center_offset_m,
    shortcut_route,
    traversable_cells,
)
from carexplore.sim.scenario import load_scenario

# Two 3.5 m rooms joined by a 6 m corridor 1.4 m wide: the far room lies well beyond the lidar
# (3 m) and the local RRT* tree (edges of 1.5 m), so only global reach gets the car there.
TWO_ROOMS = """
name = "two_rooms"
duration_s = 150.0
[world]
bounds_m = [-0.25, -0.25, 13.25, 3.75]
[[world.walls]]
polyline = [[0.0, 0.0], [3.5, 0.0], [3.5, 1.05], [9.5, 1.05], [9.5, 0.0], [13.0, 0.0],
            [13.0, 3.5], [9.5, 3.5], [9.5, 2.45], [3.5, 2.45], [3.5, 3.5], [0.0, 3.5], [0.0, 0.0]]
[start]
x = 1.0
y = 1.75
yaw_deg = 0.0
[robot]
kind = "car"
[sensor]
noise_std_m = 0.03
[map]
logodds_min = -12.0
[planner]
node_limit = 120
"""

# A 4 m x 3 m room with a dead-end pocket 0.9 m wide (too narrow to turn) and 1.3 m deep.
POCKET = """
name = "pocket"
duration_s = 60.0
[world]
bounds_m = [-0.25, -0.25, 5.6, 3.25]
wall_thickness_m = 0.1
[[world.walls]]
polyline = [[0.0, 0.0], [4.0, 0.0], [4.0, 1.0], [5.3, 1.0], [5.3, 2.0], [4.0, 2.0],
            [4.0, 3.0], [0.0, 3.0], [0.0, 0.0]]
[start]
x = 3.0
y = 1.5
yaw_deg = 0.0
[robot]
kind = "car"
[map]
logodds_min = -12.0
[planner]
node_limit = 120
"""

# A closed 3 m x 2.5 m room: small enough to be explored in well under a minute.
SMALL_ROOM = """
name = "small_room"
duration_s = 90.0
[world]
bounds_m = [-0.25, -0.25, 3.25, 2.75]
[[world.walls]]
polyline = [[0.0, 0.0], [3.0, 0.0], [3.0, 2.5], [0.0, 2.5], [0.0, 0.0]]
[start]
x = 0.8
y = 1.25
yaw_deg = 0.0
[robot]
kind = "car"
[map]
logodds_min = -12.0
[planner]
node_limit = 100
"""


def _scenario(tmp_path: Path, text: str, name: str):
    p = tmp_path / f"{name}.toml"
    p.write_text(textwrap.dedent(text))
    return load_scenario(p)


def _run(ex: Explorer) -> Explorer:
    while not ex.done:
        ex.step()
    return ex


class _Rows:
    """A trajectory log that keeps its rows."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def write(self, *row) -> None:
        self.rows.append(tuple(float(v) for v in row))


def _drive_into_pocket(ex: Explorer) -> None:
    """Scan for a second (the pocket becomes known free), then drive 1.4 m straight into it."""
    for _ in range(10):
        ex._advance_time(0.1, 0.0, 0.0)
    start = ex.world.pose.copy()
    line = np.column_stack([start[0] + np.linspace(0, 1.4, 29), np.full(29, 1.5), np.zeros(29)])
    ex._set_path(line, np.ones(29, dtype=np.int8), recovering=False)
    from carexplore.explore.strategies import Decision

    # Nothing to plan ahead of the line's end (`Explorer._plan_ahead`): the car stops there.
    ex.strategy.plan = lambda _ex: Decision(kind="global")  # type: ignore[method-assign]
    try:
        while not ex.follower.done:
            ex.step()
            assert ex._path is not None, "the path into the pocket became invalid"
    finally:
        del ex.strategy.plan


def _mark_known(ex: Explorer, region: np.ndarray) -> None:
    """Make the grid know `region`'s truly free cells as free and its wall cells as occupied."""
    g = ex.grid
    g.logodds[region & ex.truth_free] = g.map_cfg.logodds_min
    walls = region & ~ex.truth_free
    g.logodds[walls] = g.map_cfg.logodds_max


def _corridor_known(tmp_path: Path, method: str):
    """TWO_ROOMS with the left room and the corridor up to x = 8 m known; beyond is unknown.
    Returns (scenario, explorer, its routes)."""
    sc = _scenario(tmp_path, TWO_ROOMS, "two_rooms")
    ex = Explorer(sc, method, 0, duration_s=1.0)
    ex.start()
    _mark_known(ex, ex.frame.centers()[..., 0] < 8.0)
    return sc, ex, routes_for(ex)


def _route_to(ex: Explorer, routes: GridRoutes, goal_flat: int):
    """d(pose): the route distance [m] from the body centre of a car pose to the goal cell."""
    to_goal = routes.distances_from(goal_flat).ravel()
    r = ex.scenario.robot
    off = 0.5 * r.length_m - r.rear_overhang_m

    def d_at(p):
        x = p[0] + off * math.cos(p[2])
        y = p[1] + off * math.sin(p[2])
        return to_goal[ex.frame.flat_of_xy(x, y)]

    return d_at


# -- routes and the grid frame -------------------------------------------------------------------


def test_grid_frame_round_trip_and_floor_rule():
    f = GridFrame((-1.0, 2.0), 0.1, (30, 40))
    iy, ix = f.world_to_cell([-1.0, -0.95, 2.999], [2.0, 2.05, 4.99])
    assert ix.tolist() == [0, 0, 39] and iy.tolist() == [0, 0, 29]
    c = f.cell_to_world(iy, ix)
    assert np.allclose(c[0], [-0.95, 2.05])
    flat = f.flat_of_xy(c[:, 0], c[:, 1])
    assert np.allclose(f.flat_to_world(flat), c)
    assert not f.contains(*f.world_to_cell(-1.01, 2.0))


def test_routes_on_an_open_grid_are_octile_distances_and_connected():
    free = np.ones((40, 50), dtype=bool)
    f = GridFrame((0.0, 0.0), 0.1, free.shape)
    r = GridRoutes(free, f, 0.0, (1.05, 1.05))  # cell (10, 10)
    dy, dx = 30 - 10, 45 - 10
    octile = 0.1 * (max(dy, dx) - min(dy, dx) + math.sqrt(2) * min(dy, dx))
    assert r.dist_m[30, 45] == pytest.approx(octile, rel=1e-9)
    chain = r.cell_chain(30 * 50 + 45)
    cy, cx = np.divmod(chain, 50)
    assert np.all(np.maximum(np.abs(np.diff(cy)), np.abs(np.diff(cx))) == 1)
    # A wall with a gap: the route goes through the gap; without the gap there is none.
    free[:, 25] = False
    free[30:33, 25] = True
    r = GridRoutes(free, f, 0.0, (1.05, 1.05))
    assert 31 * 50 + 25 in r.cell_chain(10 * 50 + 40).tolist()
    free[30:33, 25] = False
    assert np.isinf(GridRoutes(free, f, 0.0, (1.05, 1.05)).dist_m[10, 40])


def test_costly_cells_weigh_their_steps_and_routes_go_round_them_where_they_can():
    """`GridRoutes(costly=, cost_factor=)`: along a corridor every step into or out of a
    costly cell weighs cost_factor x its length (closed form); with a way round, the route
    takes it when the detour is cheaper and goes through when it is not; nothing becomes
    unreachable; no costly cell changes nothing."""
    free = np.zeros((9, 30), dtype=bool)
    free[3:6, :] = True  # 3 cells wide: only the middle row 4 clears the cell diagonal
    f = GridFrame((0.0, 0.0), 0.1, free.shape)
    start = (0.05, 0.45)  # cell (4, 0)
    costly = np.zeros_like(free)
    costly[3:6, 10:13] = True  # across the corridor: 4 steps of row 4 touch it
    r = GridRoutes(free, f, 0.0, start, costly=costly, cost_factor=7.0)
    assert r.dist_m[4, 28] == pytest.approx(0.1 * (28 - 4) + 0.1 * 7.0 * 4, rel=1e-12)
    assert r.dist_m[4, 9] == pytest.approx(0.9, rel=1e-12)  # short of the costly cells
    plain = GridRoutes(free, f, 0.0, start)
    assert plain.dist_m[4, 28] == pytest.approx(2.8, rel=1e-12)
    # A bay beside the costly cells (rows 0-2): a way round them, a little longer.
    free[0:3, 8:15] = True
    for factor, through in ((7.0, False), (1.01, True)):
        r = GridRoutes(free, f, 0.0, start, costly=costly, cost_factor=factor)
        chain = r.cell_chain(4 * 30 + 28)
        assert bool(costly.ravel()[chain].any()) is through
        assert np.isfinite(r.dist_m[4, 11])  # still reachable
    assert np.array_equal(
        GridRoutes(free, f, 0.0, start, costly=np.zeros_like(free), cost_factor=7.0).dist_m,
        GridRoutes(free, f, 0.0, start).dist_m,
    )


def _clearance_m(xy, free, frame, step_m=0.005):
    """[m] the least distance from the polyline xy (sampled every `step_m`) to the centre of a
    cell that is not free (brute force over every such cell)."""
    blocked = frame.cell_to_world(*np.nonzero(~free))
    best = math.inf
    for a, b in zip(xy[:-1], xy[1:], strict=True):
        n = max(2, int(math.hypot(*(b - a)) / step_m) + 1)
        p = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        d = np.hypot(p[:, None, 0] - blocked[None, :, 0], p[:, None, 1] - blocked[None, :, 1])
        best = min(best, float(d.min()))
    return best


def test_shortcut_route_is_straight_in_the_open_and_bends_only_at_a_wall_end():
    free = np.ones((40, 50), dtype=bool)
    f = GridFrame((0.0, 0.0), 0.1, free.shape)
    r = GridRoutes(free, f, 0.0, (1.05, 1.05))
    goal = 30 * 50 + 45
    p = r.path_to(goal, shortcut=True)
    length = np.hypot(*np.diff(p[:, :2], axis=0).T).sum()
    assert length == pytest.approx(math.hypot(3.5, 2.0), rel=1e-9)  # one straight leg
    assert np.allclose(p[0, :2], [1.05, 1.05]) and np.allclose(p[-1, :2], [4.55, 3.05])
    assert np.all(np.hypot(*np.diff(p[:, :2], axis=0).T) <= 0.1 + 1e-9)  # a point every cell
    # A wall from the bottom up to y = 3 m between start and goal: the route goes round its end,
    # keeps the radius from every blocked cell (as the cells it shortcuts do), is not shorter
    # than the straight line and not longer than the staircase.
    free[:30, 25] = False
    r = GridRoutes(free, f, 0.2, (1.05, 1.05))
    goal = 5 * 50 + 45
    chain = f.flat_to_world(r.cell_chain(goal))
    p = r.path_to(goal, shortcut=True)
    length = np.hypot(*np.diff(p[:, :2], axis=0).T).sum()
    assert _clearance_m(p[:, :2], free, f) >= 0.2
    assert math.hypot(3.5, 0.5) < length <= np.hypot(*np.diff(chain, axis=0).T).sum() + 1e-9
    assert np.allclose(p[-1, :2], chain[-1]) and np.allclose(p[0, :2], chain[0])
    turns = np.abs(np.diff(np.unwrap(p[1:, 2])))
    assert np.count_nonzero(turns > 1e-6) <= 3  # straight legs, a bend or two at the wall's end
    assert shortcut_route(chain[:2], r.traversable, f).shape == (2, 2)


def test_traversable_cells_keep_the_robot_radius_from_every_blocked_cell():
    free = np.ones((60, 60), dtype=bool)
    free[30, 30] = False
    f = GridFrame((0.0, 0.0), 0.05, free.shape)
    t = traversable_cells(free, f, 0.2)
    centres = f.centers()
    d = np.hypot(centres[..., 0] - 1.525, centres[..., 1] - 1.525)
    assert not t[d < 0.2 + math.sqrt(2) * 0.05 - 1e-9].any()
    assert t[(d > 0.4) & (d < 1.0)].all()
    assert not t[0, :].any()  # the grid's edge counts as blocked


def test_line_of_sight_is_blocked_by_a_wall():
    clear = np.ones((20, 20), dtype=bool)
    clear[:, 10] = False
    f = GridFrame((0.0, 0.0), 0.1, clear.shape)
    los = line_of_sight(clear, f, np.array([[0.25, 1.0]]), np.array([[0.85, 1.0], [1.5, 1.0]]))
    assert los.tolist() == [True, False]


# -- global goals --------------------------------------------------------------------------------


def test_global_goal_is_the_far_frontier_and_its_route_fits_the_car(tmp_path):
    sc, ex, routes = _corridor_known(tmp_path, "approx-fsmi")
    reach = GlobalReach()
    goal = reach.choose(ex, routes, by_mi=True)
    assert goal is not None
    gxy = ex.frame.flat_to_world(goal.flat)
    # The only live frontier is the corridor's end at x ~ 8 m: the goal looks at it from within
    # the reach, along the corridor.
    assert 8.0 - sc.planner.frontier_reach_m - 0.3 <= gxy[0] < 8.0
    assert 1.05 < gxy[1] < 2.45
    # Its route: connected cells that all fit the car, as long as the reported distance.
    chain = routes.cell_chain(goal.flat)
    assert routes.traversable.ravel()[chain].all()
    xy = ex.frame.flat_to_world(chain)
    assert np.hypot(*np.diff(xy, axis=0).T).sum() == pytest.approx(goal.dist_m, rel=1e-9)
    # Every viewpoint has a frontier cell within reach of its lidar.
    flat, poses = viewpoints(ex, routes, sc.planner.goal_spacing_m)
    assert flat.size > 0 and goal.flat in flat.tolist()


def test_clusters_smaller_than_the_robot_are_goals_last_not_never(tmp_path):
    """With only a 3-cell cluster left (under frontier_min_cluster_cells), there are still
    viewpoints, each with a cell of that cluster within reach of its lidar; once those cells are
    given up too there are none (the run may stop as "explored")."""
    sc, ex, routes = _corridor_known(tmp_path, "approx-fsmi")
    assert sc.planner.frontier_min_cluster_cells > 3
    targets = ex.frontier_targets()
    iy, ix = np.nonzero(targets)
    col = ix == ix.min()  # the corridor's end: one column of cells at x ~ 8 m
    rows = np.sort(iy[col])
    keep = np.zeros_like(targets)
    keep[rows[len(rows) // 2 : len(rows) // 2 + 3], ix.min()] = True
    ex._given_up |= targets & ~keep
    assert ex.frontier_targets().sum() == 3
    flat, poses = viewpoints(ex, routes, sc.planner.goal_spacing_m)
    assert flat.size > 0
    cells = ex.frame.cell_to_world(*np.nonzero(keep))
    ahead = sc.sensor.mount_x_m
    lidar = poses[:, :2] + ahead * np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])
    d = np.hypot(*(lidar[:, None, :] - cells[None, :, :]).transpose(2, 0, 1)).min(axis=1)
    assert np.all(d <= sc.planner.frontier_reach_m + 0.5 * ex.frame.resolution_m + 1e-9)
    ex._given_up |= keep
    assert viewpoints(ex, routes, sc.planner.goal_spacing_m)[0].size == 0


def test_the_path_driven_toward_a_global_goal_is_feasible_and_makes_progress(tmp_path):
    sc, ex, routes = _corridor_known(tmp_path, "frontier")
    reach = GlobalReach()
    goal = reach.choose(ex, routes, by_mi=False)
    tree = ex.grow_tree()
    v = reach.toward(ex, tree, routes, goal)
    assert v > 0
    poses, gears = ex.planner.path_to(tree, v)
    g = ex.grid
    # Feasible: every pose passes the planner's validity rule on the map it planned on, the
    # motion is continuous, gears are +-1.
    assert ex.planner.is_valid_path(poses, ex.planner_free(), g.origin_xy_m, g.resolution_m)
    assert np.max(np.hypot(*np.diff(poses[:, :2], axis=0).T)) <= 0.05 + 1e-9
    assert set(np.unique(gears).tolist()) <= {-1, 1}
    # Progress: the end is closer to the goal by route than the start.
    d_at = _route_to(ex, routes, goal.flat)
    assert d_at(poses[-1]) < d_at(poses[0]) - 0.2


def test_a_tree_path_far_longer_than_its_route_progress_is_not_driven_for_a_goal(tmp_path):
    """`toward` never picks a vertex whose tree cost exceeds _TREE_DETOUR x the route progress
    it makes (at least min_path_m): on the real tree and on the same tree with every cost made
    ten times longer (a winding tree), where the cheapest-total rule alone would pick one."""

    sc, ex, routes = _corridor_known(tmp_path, "frontier")
    reach = GlobalReach()
    goal = reach.choose(ex, routes, by_mi=False)
    tree = ex.grow_tree()
    d_at = _route_to(ex, routes, goal.flat)
    d = np.array([d_at(p) for p in tree.poses])
    winding = dataclasses.replace(tree, cost_m=tree.cost_m * 10.0)
    picked = []
    for t in (tree, winding):
        v = reach.toward(ex, t, routes, goal)
        picked.append(v)
        if v > 0:
            gain = max(d[0] - d[v], sc.planner.min_path_m)
            assert t.cost_m[v] <= strategies._TREE_DETOUR * gain + 1e-9
    assert picked[0] > 0  # the straight corridor: the real tree has a vertex worth driving
    # without the rule the winding tree's cheapest total would have been driven
    ok = np.isfinite(d) & (d <= d[0] - 0.2)
    ok[0] = False
    v_plain = int(np.argmin(np.where(ok, winding.cost_m + d, np.inf)))
    gain = max(d[0] - d[v_plain], sc.planner.min_path_m)
    assert winding.cost_m[v_plain] > strategies._TREE_DETOUR * gain


def test_toward_prefers_facing_the_goal_over_backing_toward_it(tmp_path):
    """Two candidate vertices with the same body centre in the corridor, one facing the goal
    along the route and one facing back (and 0.1 m cheaper): `toward` picks the one facing the
    goal, since the other must turn round later (about pi r)."""
    sc, ex, routes = _corridor_known(tmp_path, "frontier")
    reach = GlobalReach()
    goal = reach.choose(ex, routes, by_mi=False)
    tree = ex.grow_tree()
    r = sc.robot
    off = 0.5 * r.length_m - r.rear_overhang_m
    poses = np.repeat(tree.poses[:1], len(tree.poses), axis=0)  # all others at the root
    y = 1.75
    poses[1] = [6.0 + 2 * off, y, math.pi]  # facing back, body centre at x = 6 + off
    poses[2] = [6.0, y, 0.0]  # facing the corridor's end, same body centre
    cost = np.zeros(len(poses))
    cost[1], cost[2] = 1.9, 2.0
    fake = dataclasses.replace(tree, poses=poses, cost_m=cost)
    d_at = _route_to(ex, routes, goal.flat)
    assert d_at(poses[1]) == d_at(poses[2]) < d_at(poses[0]) - 1.0
    assert reach.toward(ex, fake, routes, goal) == 2


def test_a_nearby_goal_with_no_way_toward_it_is_given_up_after_a_few_replans(tmp_path):
    """Each replan with neither a vertex nor a hop counts; after _MAX_WAITS of them spread over
    at least `stuck_s`, a goal within a hop's reach is given up (marked a bad goal, counted
    unreachable); a farther one is not (it may be beyond a small tree for a while: patience
    applies to it). Replans a tenth of a second apart, or from a tree of the root alone (the car
    boxed in: recovery's job), say nothing about the goal."""
    sc, ex, routes = _corridor_known(tmp_path, "frontier")
    reach = GlobalReach()
    goal = reach.choose(ex, routes, by_mi=False)
    tree = ex.grow_tree()
    assert len(tree.poses) > 1
    root_only = dataclasses.replace(tree, poses=tree.poses[:1], cost_m=tree.cost_m[:1])
    stuck_s = sc.planner.stuck_s

    def wait(n: int, dt_s: float, t=tree) -> None:
        for _ in range(n):
            reach.waited(ex, t)
            ex.t_s += dt_s

    assert goal.dist_m > strategies._HOP_MAX_M  # the corridor's end, far from the left room
    wait(2 * strategies._MAX_WAITS, stuck_s)
    assert reach.goal is not None and reach.unreachable == 0

    near = dataclasses.replace(goal, dist_m=0.5)
    reach.goal = near
    reach._waits = 0
    wait(10 * strategies._MAX_WAITS, stuck_s, root_only)  # boxed in: no count
    assert reach.goal is near and reach._waits == 0
    n_fast = int(stuck_s / 0.1) - 1  # more than _MAX_WAITS, but within stuck_s
    assert n_fast > strategies._MAX_WAITS
    wait(n_fast, 0.1)
    assert reach.goal is near and reach.unreachable == 0
    ex.t_s += stuck_s
    wait(1, 0.1)
    assert reach.goal is None and reach.unreachable == 1
    assert ex.bad_goal.ravel()[goal.flat]


@pytest.mark.parametrize("on", [False, True])
def test_a_goal_the_car_stands_on_is_given_up_at_the_first_wait(tmp_path, on):
    """planner.goal_reached_give_up: a goal within _PROGRESS_M by route is given up at the
    first wait (marked a bad goal) whichever way the car faces, even from a tree of the root
    alone; one farther off is not. Off, the first wait gives nothing up."""
    sc, ex, routes = _corridor_known(tmp_path, "frontier")
    sc = dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, goal_reached_give_up=on))
    ex.scenario = sc
    reach = GlobalReach()
    goal = reach.choose(ex, routes, by_mi=False)
    tree = ex.grow_tree()
    root_only = dataclasses.replace(tree, poses=tree.poses[:1], cost_m=tree.cost_m[:1])
    yaw = float(ex.plan_pose()[2])
    cases = [  # (route distance [m], goal heading off the car's [rad], given up when on)
        (strategies._PROGRESS_M, 0.5, True),
        (0.1, -math.pi, True),
        (strategies._PROGRESS_M + 0.05, 0.0, False),
        (0.4, 2.0, False),
    ]
    for dist, off, gives_up in cases:
        for t in (tree, root_only):
            pose = goal.pose.copy()
            pose[2] = yaw + off
            reach.goal = dataclasses.replace(goal, dist_m=dist, pose=pose)
            reach._waits = 0
            ex.bad_goal[:] = False
            reach.waited(ex, t)
            given_up = reach.goal is None
            assert given_up == (on and gives_up), (dist, off, t is tree)
            assert bool(ex.bad_goal.ravel()[goal.flat]) == given_up


def test_a_nearby_goal_is_given_up_at_its_second_recovery(tmp_path):
    """`planner.goal_recoveries` (2): recoveries the loop begins while the car heads for a goal
    within a hop's reach (the last decision a global drive, hop, turn or wait) count toward it,
    and the second gives it up (a bad goal, counted unreachable). A recovery during a local
    path, or toward a farther goal, does not count; a new goal starts again from none; 0 turns
    the rule off. Driven through `Explorer._recover`, as the loop calls it."""
    sc, ex, routes = _corridor_known(tmp_path, "frontier")
    reach = ex.strategy.reach
    goal = reach.choose(ex, routes, by_mi=False)
    assert goal.dist_m > strategies._HOP_MAX_M
    near = dataclasses.replace(goal, dist_m=0.5)

    def recover(kind: str) -> None:
        ex.last_decision = strategies.Decision(kind=kind)
        ex._recover()

    for kind in ("global", "hop", "turn"):
        reach.goal, reach._recoveries, reach.unreachable = near, 0, 0
        ex.bad_goal[:] = False
        recover(kind)
        assert reach.goal is near and reach.unreachable == 0
        recover(kind)
        assert reach.goal is None and reach.unreachable == 1
        assert ex.bad_goal.ravel()[goal.flat]
    # Each give-up left a trap on the goal's route, 0.6 m from the car: routes now weigh it.
    assert ex.route_trap.any()
    trap_xy = ex.frame.cell_to_world(*np.nonzero(ex.route_trap))
    route = routes.path_to(goal.flat)[:, :2]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route, axis=0).T))])
    at = route[np.searchsorted(s, strategies._TRAP_AHEAD_M)]
    assert np.hypot(*(trap_xy.mean(axis=0) - at)) < 0.1
    assert np.hypot(*(trap_xy - at).T).max() <= strategies._TRAP_RADIUS_M + 0.05
    # In the open room the routes now go round the trap, a little longer than before.
    after = routes_for(ex)
    assert not ex.route_trap.ravel()[after.cell_chain(goal.flat)].any()
    assert routes.dist_m.ravel()[goal.flat] < after.dist_m.ravel()[goal.flat] < math.inf
    ex.route_trap[:] = False

    ex.bad_goal[:] = False
    reach.goal, reach.unreachable = near, 0
    for _ in range(4):
        recover("local")  # a local path's recovery says nothing about the goal
    reach.goal = goal  # the same goal, 3 m or more away by route
    for _ in range(4):
        recover("global")
    assert reach.goal is goal and reach.unreachable == 0

    reach.goal = near
    reach._recoveries = 0
    recover("global")
    other = dataclasses.replace(near, flat=int(np.flatnonzero(routes.reachable.ravel())[0]))
    assert np.hypot(*(ex.frame.flat_to_world(other.flat) - ex.frame.flat_to_world(near.flat))) > 1
    reach.pursue(ex, other)  # a new goal: its count starts from none
    recover("global")
    assert reach.goal is other and reach.unreachable == 0

    # A goal the scans since its replan have cut off (its cell no longer known free): it is
    # given up all the same, with no route to put a trap on.
    reach.goal, reach._recoveries, reach.unreachable = near, 0, 0
    iy, ix = np.unravel_index(goal.flat, ex.grid.shape)
    saved = ex.grid.logodds[iy - 6 : iy + 7, ix - 6 : ix + 7].copy()
    ex.grid.logodds[iy - 6 : iy + 7, ix - 6 : ix + 7] = ex.scenario.map.logodds_max
    assert not routes_for(ex).reachable.ravel()[goal.flat]
    trap_before = ex.route_trap.copy()
    recover("global")
    recover("global")
    assert reach.goal is None and reach.unreachable == 1
    assert np.array_equal(ex.route_trap, trap_before)
    ex.grid.logodds[iy - 6 : iy + 7, ix - 6 : ix + 7] = saved

    ex.scenario = dataclasses.replace(
        sc, planner=dataclasses.replace(sc.planner, goal_recoveries=0)
    )
    reach.goal, reach._recoveries, reach.unreachable = near, 0, 0
    for _ in range(4):
        recover("global")
    assert reach.goal is near and reach.unreachable == 0


def test_a_route_hop_is_one_checked_reeds_shepp_curve_along_the_route(tmp_path):
    """When no tree vertex heads for the goal, `route_hop` drives a Reeds-Shepp curve to a pose
    on the goal's route: valid by the planner's rule, collision-free in the world, continuous,
    and 0.6-3 m closer to the goal by route."""
    sc, ex, routes = _corridor_known(tmp_path, "approx-fsmi")
    goal = GlobalReach().choose(ex, routes, by_mi=False)
    hop = route_hop(ex, routes, goal)
    assert hop is not None
    poses, gears = hop
    g = ex.grid
    assert ex.planner.is_valid_path(
        poses, ex.planner_free(), g.origin_xy_m, g.resolution_m, occupied_mask=g.occupied_mask()
    )
    assert not any(ex.world.collides(p) for p in poses)
    assert np.max(np.hypot(*np.diff(poses[:, :2], axis=0).T)) <= 0.05 + 1e-9
    assert set(np.unique(gears).tolist()) <= {-1, 1}
    d_at = _route_to(ex, routes, goal.flat)
    gain = d_at(poses[0]) - d_at(poses[-1])
    assert 0.5 <= gain <= 3.2


def test_facing_away_at_a_doorway_the_car_turns_round_in_the_corridor(tmp_path):
    """At the far end of the 1.4 m corridor, facing back down it: no Reeds-Shepp curve to the
    doorway's viewpoint fits the corridor, so the decision is a multi-point turn, valid by the
    planner's rule, collision-free in the world, ending at the viewpoint's heading; facing the
    doorway already, no turn is made."""
    start = "x = 8.7\ny = 1.75\nyaw_deg = 180.0"
    text = TWO_ROOMS.replace("x = 1.0\ny = 1.75\nyaw_deg = 0.0", start)
    assert text != TWO_ROOMS
    sc = _scenario(tmp_path, text, "two_rooms")
    ex = Explorer(sc, "frontier", 0, duration_s=1.0)
    ex.start()
    _mark_known(ex, ex.frame.centers()[..., 0] < 9.3)
    routes = routes_for(ex)
    reach = GlobalReach()
    goal = reach.choose(ex, routes, by_mi=False)
    assert goal is not None and goal.dist_m <= 1.0
    assert abs(math.remainder(goal.pose[2], 2 * math.pi)) < 0.5  # it faces the far room
    assert route_hop(ex, routes, goal) is None
    d = strategies._hop_or_wait(ex, reach, routes, goal, ex.grow_tree())
    assert d.kind == "turn"
    poses, gears = d.poses, d.gears
    g = ex.grid
    assert ex.planner.is_valid_path(
        poses, ex.planner_free(), g.origin_xy_m, g.resolution_m, occupied_mask=g.occupied_mask()
    )
    assert not any(ex.world.collides(p) for p in poses)
    assert np.max(np.hypot(*np.diff(poses[:, :2], axis=0).T)) <= 0.05 + 1e-9
    assert np.count_nonzero(np.diff(gears[:-1].astype(int))) >= 2  # no room for a U-turn
    assert abs(math.remainder(poses[-1, 2] - goal.pose[2], 2 * math.pi)) <= math.radians(15.0)
    ex.world.set_pose(poses[-1])
    assert strategies.turn_toward(ex, routes_for(ex), goal) is None


@pytest.mark.parametrize("plan_ahead", [False, True])
def test_two_rooms_end_to_end_needs_global_reach(tmp_path, plan_ahead):
    """With plan_ahead the car backs down the corridor (reverse paths continue without a stop)
    and reaches the far doorway facing away: before multi-point turns it gave the far room up
    there and stopped as "explored" at 68% (approx-fsmi)."""
    sc = _scenario(tmp_path, TWO_ROOMS, "two_rooms")
    # A tree of 5 vertices has at most 4 edges of <= range_m = 1.5 m: it reaches 6 m at most,
    # while the far room's doorway is 8.5 m from the start (in a known corridor a 100-vertex
    # tree would stretch all the way there by itself).
    planner = dataclasses.replace(sc.planner, node_limit=5, plan_ahead=plan_ahead)
    sc = dataclasses.replace(sc, planner=planner)
    for method in ("approx-fsmi", "frontier"):
        ex = Explorer(sc, method, 0)
        ex.start()
        # The near room and the corridor are already mapped up to the far room's doorway: the
        # only information left lies beyond the local tree.
        _mark_known(ex, ex.frame.centers()[..., 0] < 9.3)
        kinds = []
        while not ex.done:
            ex.step()
            if ex.last_decision is not None and ex.replans > len(kinds):
                kinds.append(ex.last_decision.kind)
        s = ex.summary()
        assert s["collisions"] == 0, method
        assert kinds[0] == "global", method
        far = ex.truth_free & (ex.frame.centers()[..., 0] > 9.6)
        assert (ex.grid.free_mask() & far).sum() >= 0.9 * far.sum(), method
        assert s["explored_fraction"] >= 0.95, method
        assert s["stop_reason"] == "explored", method
        if plan_ahead and method == "approx-fsmi":
            assert s["turns"] >= 1  # turned round at the far doorway


# -- the "explored" stop, coverage fields, entropy_initial ---------------------------------------


@pytest.mark.parametrize("scale", [0.0, 1.0])
def test_the_frontier_baseline_ranks_by_travel_time_when_asked(tmp_path, monkeypatch, scale):
    """planner.frontier_cusp_scale reaches choose_frontier_vertex as the tree's travel cost:
    path length plus scale x cusp_cost_m (1 m for the car) per cusp."""
    sc = _scenario(tmp_path, SMALL_ROOM, "small_room")
    sc = dataclasses.replace(
        sc, planner=dataclasses.replace(sc.planner, frontier_cusp_scale=scale)
    )
    ex = Explorer(sc, "frontier", 0, duration_s=1.0)
    ex.start()
    seen = {}
    real = strategies.choose_frontier_vertex

    def spy(tree, *args, **kw):
        seen["tree"], seen["cost"] = tree, kw["cost_m"]
        return real(tree, *args, **kw)

    monkeypatch.setattr(strategies, "choose_frontier_vertex", spy)
    ex.strategy.plan(ex)
    tree = seen["tree"]
    assert tree.cusps is not None and tree.cusps.max() >= 1
    assert np.array_equal(seen["cost"], tree.cost_m + scale * 1.0 * tree.cusps)


@pytest.mark.parametrize(("bridge_m", "link"), [(0.0, True), (0.2, False), (0.27, True)])
def test_the_frontier_clustering_settings_reach_both_rules(tmp_path, monkeypatch, bridge_m, link):
    """planner.frontier_bridge_m reaches the frontier baseline's vertex choice and the global
    goals' clusters as a whole number of the map's cells (0.05 m here), rounded down;
    planner.frontier_link_grazed as the grazed cells (observed, leaning free, not known free),
    or None."""
    sc = _scenario(tmp_path, SMALL_ROOM, "small_room")
    sc = dataclasses.replace(
        sc,
        planner=dataclasses.replace(
            sc.planner, frontier_bridge_m=bridge_m, frontier_link_grazed=link
        ),
    )
    ex = Explorer(sc, "frontier", 0, duration_s=1.0)
    ex.start()
    g = ex.grid
    grazed = (g.logodds < 0) & ~g.free_mask()
    assert grazed.any()  # one scan leaves cells it only grazed
    seen = []
    real_choose, real_clustered = strategies.choose_frontier_vertex, strategies.clustered_frontier

    def check(kind, bridge, links):
        assert (links is None) == (not link)
        if link:
            assert np.array_equal(links, grazed)
        seen.append((kind, bridge))

    def choose(tree, *args, **kw):
        check("vertex", kw["bridge_cells"], kw["links"])
        return real_choose(tree, *args, **kw)

    def clustered(mask, min_cells, bridge, links):
        check("goals", bridge, links)
        return real_clustered(mask, min_cells, bridge, links)

    monkeypatch.setattr(strategies, "choose_frontier_vertex", choose)
    monkeypatch.setattr(strategies, "clustered_frontier", clustered)
    ex.strategy.plan(ex)
    strategies.viewpoints(ex, routes_for(ex), sc.planner.goal_spacing_m)
    cells = {0.0: 0, 0.2: 4, 0.27: 5}[bridge_m]
    assert ("vertex", cells) in seen and ("goals", cells) in seen
    assert {b for _, b in seen} == {cells}


@pytest.mark.parametrize(
    ("factor", "enabled", "short"),
    [(0.99, True, 0.0), (1.01, True, 0.0), (1.01, False, 0.0), (1.01, True, -0.01)],
)
def test_the_frontier_baseline_heads_for_a_viewpoint_nearer_than_its_tree_vertex(
    tmp_path, monkeypatch, factor, enabled, short
):
    """Nearest is nearest (planner.frontier_nearer_viewpoint): where the cheapest tree vertex in
    view of a frontier costs more than the goal hysteresis x the nearest viewpoint's route
    distance (at least min_path_m), and at least frontier_nearer_saving_m more, the car heads
    for that viewpoint (a tree vertex toward it, a hop or a turn), which becomes its goal;
    otherwise, or with the rule off, the vertex is driven and the viewpoint was only weighed
    (no goal, no patience counted)."""
    sc, ex, routes = _corridor_known(tmp_path, "frontier")
    nearest = GlobalReach().choose(ex, routes, by_mi=False, track=False)
    assert nearest is not None
    near_m = max(nearest.dist_m, sc.planner.min_path_m)
    bar = strategies._GOAL_HYSTERESIS * near_m
    # the saving the rule asks for: just what this cost saves (short = 0) or 1 cm more
    saving_m = factor * bar - near_m - short
    ex.scenario = dataclasses.replace(
        sc,
        planner=dataclasses.replace(
            sc.planner, frontier_nearer_viewpoint=enabled, frontier_nearer_saving_m=saving_m
        ),
    )
    real = strategies.choose_frontier_vertex
    picked = {}

    def costlier(tree, *args, **kw):
        v, choice = real(tree, *args, **kw)
        assert v > 0
        picked["pose"] = tree.poses[v].copy()
        return v, dataclasses.replace(choice, cost_m=factor * bar)

    monkeypatch.setattr(strategies, "choose_frontier_vertex", costlier)
    d = ex.strategy.plan(ex)
    reach = ex.strategy.reach
    if factor < 1 or not enabled or short < 0:
        assert d.kind == "local" and reach.goal is None
        assert np.allclose(d.poses[-1], picked["pose"])
    else:
        assert d.kind in ("global", "hop", "turn")
        assert reach.goal is not None and reach.goal.flat == nearest.flat


def test_a_goal_only_weighed_is_not_tracked(tmp_path):
    """choose(track=False) returns the goal without making it the goal or counting patience;
    pursue() then tracks it, and patience runs out goal_patience_s after its pursuit began
    without progress."""
    sc, ex, routes = _corridor_known(tmp_path, "frontier")
    patience = sc.planner.goal_patience_s
    reach = GlobalReach()
    weighed = reach.choose(ex, routes, by_mi=False, track=False)
    assert weighed is not None and reach.goal is None
    ex.t_s += 2 * patience
    reach.pursue(ex, weighed)
    assert reach.goal is not None and reach.unreachable == 0
    ex.t_s += 1.1 * patience  # the same route distance
    assert reach.choose(ex, routes, by_mi=False) is None
    assert reach.unreachable == 1 and ex.bad_goal.ravel()[weighed.flat]


def test_a_small_room_stops_as_explored_with_consistent_summary(tmp_path):
    sc = _scenario(tmp_path, SMALL_ROOM, "small_room")
    rows = _Rows()
    # 150 s: the frontier car gives the last never-observed cells of the wall's faces up at
    # 91.7 s (63.8 s with planner.frontier_view_margin_deg = 0: a vertex with a cell at the
    # field's edge gave it up sooner), past the scenario's 90 s.
    ex = _run(Explorer(sc, "frontier", 0, duration_s=150.0, trajectory_log=rows))
    s = ex.summary()
    assert s["stop_reason"] == "explored"
    assert s["sim_time_s"] < 150.0
    assert s["explored_fraction"] >= 0.95
    # No reachable viewpoint remains.
    assert viewpoints(ex, routes_for(ex), 0.0)[0].size == 0
    # Row 0 is the state before the first scan: its entropy is entropy_initial.
    assert rows.rows[0][0] == 0.0 and rows.rows[0][5] == s["entropy_initial"]
    assert rows.rows[0][6] == 0.0
    from carexplore.explore.coverage import coverage_metrics

    t, d, f = (np.array([r[i] for r in rows.rows]) for i in (0, 4, 6))
    t = np.round(t, 6)  # the times as trajectory.csv writes them: no float noise in t90_s ...
    for k, v in coverage_metrics(t, d, f).items():
        assert s[k] == v
        if k.startswith("t") and v is not None:
            assert v == round(v, 6)
    assert s["recoveries"] >= 0 and s["planner_time_caps"] == 0


def test_empty_replans_do_not_stop_the_run(tmp_path):
    sc = _scenario(tmp_path, SMALL_ROOM, "small_room")
    ex = Explorer(sc, "approx-fsmi", 0, duration_s=8.0)
    ex.start()
    from carexplore.explore.strategies import Decision

    ex.strategy.plan = lambda _ex: Decision(kind="global")  # type: ignore[method-assign]
    _run(ex)
    assert ex.summary()["stop_reason"] == "time budget reached"
    # Nothing to drive for stuck_s: recoveries back the car off instead of a silent livelock.
    assert ex.recoveries >= 1


# -- tight places --------------------------------------------------------------------------------


def test_recovery_retraces_the_driven_trajectory(tmp_path):
    sc = _scenario(tmp_path, POCKET, "pocket")
    ex = Explorer(sc, "approx-fsmi", 0, duration_s=40.0)
    ex.start()
    _drive_into_pocket(ex)
    inside = ex.world.pose.copy()
    assert inside[0] > 4.3 and ex.world.collisions == 0
    # The swept cells count as free for the planner, never for the map.
    iy, ix = ex.frame.world_to_cell(4.2, 1.5)
    assert ex.planner_free()[iy, ix]
    # Nothing to drive for: after stuck_s the car retraces its way out, in reverse.
    from carexplore.explore.strategies import Decision

    ex.strategy.plan = lambda _ex: Decision(kind="global")  # type: ignore[method-assign]
    t_end = ex.t_s + sc.planner.stuck_s + 6.0
    while ex.t_s < t_end:
        ex.step()
    assert ex.recoveries >= 1
    assert ex.world.collisions == 0
    assert ex.world.pose[0] < inside[0] - 0.5 * sc.planner.retrace_m
    assert abs(ex.world.pose[1] - 1.5) < 0.1  # along the way it came


def test_the_car_gets_out_of_a_pocket_it_drove_into(tmp_path):
    sc = _scenario(tmp_path, POCKET, "pocket")
    ex = Explorer(sc, "approx-fsmi", 0, duration_s=40.0)
    ex.start()
    _drive_into_pocket(ex)
    _run(ex)
    assert ex.world.collisions == 0
    assert ex.world.pose[0] < 3.9  # back in the room
    assert ex.summary()["explored_fraction"] > 0.8


def test_a_car_pushed_off_its_path_stops_and_replans(tmp_path):
    """The follower's distance to the path beyond planner.max_path_error_m: the path is left
    (counted in path_aborts) and the next step plans from where the car is."""
    sc = _scenario(tmp_path, SMALL_ROOM, "small_room")
    ex = Explorer(sc, "approx-fsmi", 0, duration_s=20.0)
    ex.start()
    start = ex.world.pose.copy()
    xs = start[0] + np.linspace(0, 1.2, 25)
    line = np.column_stack([xs, np.full(25, start[1]), np.zeros(25)])
    ex._set_path(line, np.ones(25, dtype=np.int8), recovering=False)
    ex.step()
    assert ex._path is not None and ex.path_aborts == 0  # on the path
    p = ex.world.pose
    ex.world.set_pose([p[0], p[1] + 0.1, p[2]])  # within the limit (0.15 m): keeps going
    ex.step()
    assert ex._path is not None and ex.path_aborts == 0
    p = ex.world.pose
    ex.world.set_pose([p[0], p[1] + sc.planner.max_path_error_m, p[2]])  # beyond it
    ex.step()
    assert ex.path_aborts == 1 and ex._path is None
    replans = ex.replans
    ex.step()
    assert ex.replans == replans + 1  # a new plan from the new pose
    assert ex.summary()["path_aborts"] == 1


def test_a_car_off_its_path_by_more_than_the_margin_near_a_wall_backs_out(tmp_path):
    """Between planner.margin_m and max_path_error_m off its path, the car backs out (a
    recovery) only where its bare body fails the validity rule's test on the map's known
    obstacles: the checked path no longer covers it there (three contacts on unseen maps came
    at 0.08-0.12 m off)."""
    sc = _scenario(tmp_path, SMALL_ROOM, "small_room")

    def scanned() -> Explorer:
        e = Explorer(sc, "approx-fsmi", 0, duration_s=20.0)
        e.start()
        for _ in range(10):
            e._advance_time(0.1, 0.0, 0.0)  # scan: the top wall (y = 2.5 m) becomes known
        return e

    ex = scanned()
    x0 = 1.0  # [m] clear of the unseen cells behind the start and of the far wall
    free, origin, res = ex.planner_free(), ex.grid.origin_xy_m, ex.grid.resolution_m
    occ = ex.grid.occupied_mask()

    def line(y: float) -> np.ndarray:
        xs = x0 + np.linspace(0.0, 0.8, 25)
        return np.column_stack([xs, np.full(25, y), np.zeros(25)])

    # The path closest to the wall that the planner accepts, 1 cm steps.
    y = next(
        y for y in np.arange(2.45, 1.25, -0.01)
        if ex.planner.is_valid_path(line(y), free, origin, res, assume_start_free=False)
    )  # fmt: skip
    push = 0.5 * (sc.planner.margin_m + sc.planner.max_path_error_m)  # 0.1 m
    assert not ex.planner.body_clear(line(y + push)[:1], occ, origin, res)  # toward the wall
    assert ex.planner.body_clear(line(y - push)[:1], occ, origin, res)  # away from it

    def pushed(dy: float, y_path: float = y, map_check: bool = True) -> Explorer:
        e = scanned()
        if not map_check:
            e._path_still_valid = lambda: True  # type: ignore[method-assign]
        e.world.set_pose([x0, y_path, 0.0])
        e._set_path(line(y_path), np.ones(25, dtype=np.int8), recovering=False)
        e.step()
        assert e._path is not None and e.path_aborts == 0  # on the path
        p = e.world.pose
        e.world.set_pose([p[0], p[1] + dy, p[2]])
        e.step()
        return e

    away = pushed(-push)
    assert away._path is not None and away.path_aborts == 0  # open space: keeps going
    within = pushed(0.8 * sc.planner.margin_m)  # toward the wall, inside the checked margin
    assert within._path is not None and within.path_aborts == 0
    # On a path whose start the bare-body test fails (as if planned before the map knew the
    # wall; the map's own path check, which would drop it, switched off): within the margin
    # the rule does not ask.
    y_touch = next(
        yy for yy in np.arange(y, 2.5, 0.005)
        if not ex.planner.body_clear(line(yy)[:1], occ, origin, res)
    )  # fmt: skip
    hugging = pushed(0.0, y_touch, map_check=False)
    assert hugging._path is not None and hugging.path_aborts == 0
    assert hugging.world.collisions == 0
    toward = pushed(push)
    # By the wall: backs out as from a contact, without one.
    assert toward.path_aborts == 1 and toward.recoveries == 1 and toward._recovering
    assert toward.world.collisions == 0


def test_body_clear_is_the_bare_body_against_known_obstacles(tmp_path):
    """`Planner.body_clear` against a brute-force box test: a pose it passes has its bare box
    off every occupied cell's square; unknown cells do not count; bad masks are refused."""
    sc = _scenario(tmp_path, SMALL_ROOM, "small_room")
    from carexplore.plan.rrt import Planner

    planner, robot = Planner(sc), sc.robot
    res, origin = 0.05, np.array([0.0, 0.0])
    rng = np.random.default_rng(3)
    occ = rng.random((40, 40)) < 0.01
    x_min, x_max = -robot.rear_overhang_m, robot.length_m - robot.rear_overhang_m
    half_w = 0.5 * robot.width_m
    iy, ix = np.nonzero(occ)
    passed = 0
    for _ in range(300):
        pose = np.array([rng.uniform(0.3, 1.7), rng.uniform(0.3, 1.7), rng.uniform(-np.pi, np.pi)])
        if not planner.body_clear(pose[None, :], occ, origin, res):
            continue
        passed += 1
        c, s = np.cos(pose[2]), np.sin(pose[2])
        for cy, cx in zip(iy, ix, strict=True):
            # Sample the cell's square densely; no sample may fall inside the bare box.
            u, v = np.meshgrid(np.linspace(0, res, 6), np.linspace(0, res, 6))
            px, py = cx * res + u.ravel() - pose[0], cy * res + v.ravel() - pose[1]
            bx, by = c * px + s * py, -s * px + c * py
            inside = (bx > x_min) & (bx < x_max) & (np.abs(by) < half_w)
            assert not inside.any(), (pose, cy, cx)
    assert 20 < passed < 300  # both verdicts occur
    # Unknown cells are not obstacles: an all-unknown map (nothing occupied) is clear.
    assert planner.body_clear(np.array([[1.0, 1.0, 0.3]]), np.zeros((40, 40), bool), origin, res)
    with pytest.raises(ValueError, match="occupied_mask"):
        planner.body_clear(np.array([[1.0, 1.0, 0.0]]), np.zeros((40, 40)), origin, res)


def _boxed_start_map(folder: Path) -> Path:
    """A 6 m x 5 m room as a map_server map, a 1.6 m x 1 m desk whose interior is unknown
    inside a one-pixel occupied rim, and a companion TOML that starts the car 0.3 m from the
    desk, facing it (the office-like map where the car stopped at 0.2 s)."""
    from carexplore.sim.rosmap import write_ros_map

    res = 0.05
    x = (np.arange(140) + 0.5) * res - 0.5
    X, Y = np.meshgrid(x, (np.arange(120) + 0.5) * res - 0.5)
    room = (X > 0) & (X < 6) & (Y > 0) & (Y < 5)
    desk = (X > 2.2) & (X < 3.8) & (Y > 2.0) & (Y < 3.0)
    img = np.full(X.shape, 205, np.uint8)  # unknown
    img[room] = 254
    img[desk] = 205
    rim = desk & ~((X > 2.25) & (X < 3.75) & (Y > 2.05) & (Y < 2.95))
    img[rim] = 0
    wall = room & ~((X > 0.05) & (X < 5.95) & (Y > 0.05) & (Y < 4.95))
    img[wall] = 0
    write_ros_map(folder, "boxed", img, res, (-0.5, -0.5), "test map", "tests/test_reach.py")
    toml = folder / "boxed_start.toml"
    toml.write_text(textwrap.dedent("""
        name = "boxed_start"
        duration_s = 60.0
        [world]
        map = "boxed.yaml"
        [start]
        x = 1.36
        y = 2.5
        yaw_deg = 0.0
        [robot]
        kind = "car"
        [map]
        logodds_min = -12.0
        [planner]
        node_limit = 100
    """))
    return toml


def test_a_car_boxed_in_at_its_start_backs_out_instead_of_stopping(tmp_path):
    """Regression: facing a desk 0.3 m ahead with its back unseen, no route led out and the run
    stopped as "explored" at 0.2 s with a third known. It must not stop before it has driven
    a retrace; the stuck rule backs it off and it explores the room."""
    sc = load_scenario(_boxed_start_map(tmp_path))
    ex = _run(Explorer(sc, "frontier", 0))
    s = ex.summary()
    assert s["collisions"] == 0
    assert s["path_length_m"] >= sc.planner.retrace_m
    assert s["explored_fraction"] > 0.9


# A 4 m x 3 m room with a dead end 1.2 m wide and 2 m long off its top wall; the start is near
# the dead end's end, set per test.
DEAD_END = """
name = "dead_end"
duration_s = 40.0
[world]
bounds_m = [-0.25, -0.25, 4.25, 5.25]
[[world.walls]]
polyline = [[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [2.6, 3.0], [2.6, 5.0], [1.4, 5.0], [1.4, 3.0],
            [0.0, 3.0], [0.0, 0.0]]
[start]
START
""" + TWO_ROOMS[TWO_ROOMS.index("[robot]") :].replace("node_limit = 120", "node_limit = 100")


@pytest.mark.parametrize("start", [(2.0, 4.1, 90.0), (2.0, 3.9, 120.0)])
def test_a_car_at_a_dead_ends_end_turns_to_look_back_instead_of_stopping(tmp_path, start):
    """Regression: started at a dead end's end facing its end wall (or the corner), with the
    way out in the lidar's blind sector behind it, no route led from the start to a frontier;
    after its stuck back-offs the car stopped as "explored" with 8-14% known (approx-fsmi,
    seeds 0 and 1). A checked multi-point turn to face the frontier targets behind it
    (`Explorer._look_around`) shows it the way out; it explores the room without a contact."""
    x, y, yaw = start
    text = DEAD_END.replace("START", f"x = {x}\ny = {y}\nyaw_deg = {yaw}")
    sc = _scenario(tmp_path, text, "dead_end")
    ex = _run(Explorer(sc, "approx-fsmi", 0))
    s = ex.summary()
    assert s["look_arounds"] >= 1
    assert s["collisions"] == 0
    assert s["explored_fraction"] > 0.95


def test_a_look_around_faces_the_most_targets_and_is_not_repeated_in_place(tmp_path):
    """The look-around turn the car takes ends facing at least as many frontier targets as
    every other candidate turn (`_LOOK_TURNS_RAD`) that fits, more than none; asked again
    where it began, there is none; and a run's look-arounds stay few (each gives up the
    targets it faced at its end)."""
    from carexplore.explore import loop as loop_mod
    from carexplore.plan import scoring

    text = DEAD_END.replace("START", "x = 2.0\ny = 4.1\nyaw_deg = 90.0")
    sc = _scenario(tmp_path, text, "dead_end")
    ex = Explorer(sc, "approx-fsmi", 0)
    ex.start()
    taken = []
    orig = ex._look_around

    def spy():
        pose = ex.world.pose.copy()
        ok = orig()
        if ok:
            taken.append((pose, ex._path.copy()))
        return ok

    ex._look_around = spy
    while not ex.done and not taken:
        ex.step()
    assert taken, "no look-around in the run"
    pose, path = taken[0]
    s = sc.sensor
    mount = (s.mount_x_m, s.mount_y_m, s.mount_yaw_rad)
    g = ex.grid

    def faced(end):
        xs, ys, yaw, _ = scoring.sensor_poses(end[None, :], mount, s.fov_rad, 1)
        return ex._targets_faced(np.array([xs[0], ys[0], yaw[0]]))[0].size

    # the map is as it was when the turn was chosen: it is chosen before the car moves
    counts = []
    for rel in loop_mod._LOOK_TURNS_RAD:
        turn = ex.planner.turn(ex.planner_free(), g.origin_xy_m, g.resolution_m, pose,
                               float(pose[2]) + rel, occupied_mask=g.occupied_mask())
        counts.append(-1 if turn is None else faced(turn[0][-1]))
    assert faced(path[-1]) == max(counts) > 0
    assert abs(math.remainder(path[-1, 2] - pose[2], math.tau)) > math.radians(45)
    # where it began, again up to the cap, then not; farther away, again
    ex.world.set_pose(pose)
    for _ in range(loop_mod._LOOKS_PER_PLACE - 1):
        assert orig() is True
    assert orig() is False
    assert ex._looks_here == loop_mod._LOOKS_PER_PLACE
    ex2 = _run(Explorer(sc, "approx-fsmi", 0))
    assert 1 <= ex2.look_arounds <= 3


def test_a_car_boxed_in_at_a_corner_looks_round_when_stuck_instead_of_retracing(tmp_path):
    """Regression (a tight random start on the unseen office floor, frontier, seed 528): in a
    room's corner facing the wall, no tree edge left the car (unseen space behind it); the
    stuck rule's recovery retraced a few centimetres of its trajectory and the car waited
    again, six times in 20 s, 0.07 m from its start with 2.3% known. A stuck recovery where
    the last tree was the root alone looks round first: by 20 s the car is metres away."""
    from tests.test_world import _unseen_maps_module

    mod = _unseen_maps_module()
    mod._render(tmp_path, "floor16", (16, 10), mod._floor_solid, mod._floor_rooms, 2.0, 21, 0.0)
    start = (0.675, 9.075, math.radians(109.26))
    sc = dataclasses.replace(load_scenario(tmp_path / "floor16.yaml"), start_pose=start)
    ex = _run(Explorer(sc, "frontier", 528, duration_s=20.0))
    s = ex.summary()
    assert s["collisions"] == 0
    assert s["look_arounds"] >= 1
    assert math.hypot(ex.world.pose[0] - start[0], ex.world.pose[1] - start[1]) > 1.0
    assert s["explored_fraction"] > 0.1


@pytest.mark.parametrize(
    "faced, best",
    [
        ({1.0: 2, -0.75: 5, 0.5: 9, -0.5: 4}, 0.5),  # the most, not the first that fits
        ({1.0: 4, 0.75: 1, -0.5: 4}, 1.0),  # ties: the first in `_LOOK_TURNS_RAD`
        ({0.75: 0, -0.5: 0}, None),  # none would face a target: none is taken
    ],
)
def test_a_look_around_takes_the_turn_facing_the_most_targets(tmp_path, monkeypatch, faced, best):
    """The choice rule alone: `Planner.turn` fits only the turns (relative headings, in units
    of pi) in `faced`, and `_targets_faced` at each one's end counts what `faced` says."""
    from carexplore.explore import loop as loop_mod

    text = DEAD_END.replace("START", "x = 2.0\ny = 3.5\nyaw_deg = 90.0")
    ex = Explorer(_scenario(tmp_path, text, "dead_end"), "approx-fsmi", 0)
    ex.start()
    pose = ex.world.pose.copy()
    mount_yaw = ex.scenario.sensor.mount_yaw_rad

    def rel_of(yaw):
        return round(math.remainder(yaw - pose[2], math.tau) / math.pi, 2) % 2.0

    table = {r % 2.0: n for r, n in faced.items()}

    def turn(free, origin, res, start, target_yaw, *, occupied_mask=None):
        if rel_of(target_yaw) not in table:
            return None
        end = [start[0], start[1], target_yaw]
        return np.array([start, end]), np.ones(2, dtype=np.int8)

    def targets_faced(sensor):
        n = table[rel_of(sensor[2] - mount_yaw)]
        return np.arange(n), np.arange(n)

    assert set(table) <= {round(r / math.pi, 2) % 2.0 for r in loop_mod._LOOK_TURNS_RAD}
    monkeypatch.setattr(ex.planner, "turn", turn)
    monkeypatch.setattr(ex, "_targets_faced", targets_faced)
    took = ex._look_around()
    if best is None:
        assert took is False and ex.look_arounds == 0
        return
    assert took is True and ex.look_arounds == 1
    assert rel_of(ex._path[-1, 2]) == best % 2.0


@pytest.mark.parametrize("seed", [0, 1])
def test_a_look_around_that_leaves_the_way_out_unseen_is_followed_by_another(tmp_path, seed):
    """Regression: at the dead end's end facing its end wall (frontier, seed 1), the one turn
    that fitted ended at 28 deg with the way out's near half still in the blind sector; with
    one look-around per place the run stopped as "explored" at 25% known. A second turn from
    there faces what the first left unseen."""
    text = DEAD_END.replace("START", "x = 2.0\ny = 4.1\nyaw_deg = 90.0")
    sc = _scenario(tmp_path, text, "dead_end")
    ex = _run(Explorer(sc, "frontier", seed))
    s = ex.summary()
    assert s["collisions"] == 0
    assert s["explored_fraction"] > 0.95


# -- determinism under load ----------------------------------------------------------------------


def test_same_seed_same_trajectory_while_both_cores_are_busy():
    sc = load_scenario("lab")
    sc = dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, node_limit=80))
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        logs = []
        for _ in range(2):
            rows = _Rows()
            ex = _run(Explorer(sc, "approx-fsmi", 3, duration_s=5.0, trajectory_log=rows))
            assert ex.summary()["planner_time_caps"] == 0
            logs.append(rows.rows)
    finally:
        for p in busy:
            p.kill()
            p.wait()
    assert logs[0] == logs[1]


def test_routes_keep_off_unknown_space_next_to_the_swept_trajectory():
    """Regression: routes over the swept stamps (which reach past the body into unknown cells)
    grazed a wall in synthetic18, frontier, seed 1, at 121.2 s; over known-free cells the run
    stays contact-free."""
    from carexplore.sim.scenario import load_scenario

    ex = Explorer(load_scenario("synthetic18"), "frontier", 1, duration_s=130.0)
    while not ex.done:
        ex.step()
    assert ex.world.collisions == 0


def test_viewpoint_fits_keeps_only_car_poses_that_pass_the_validity_rule(tmp_path):
    """planner.viewpoint_fits: the viewpoints kept are those whose car pose, facing its
    frontier, passes the planner's validity rule on the planner's free cells; without it some
    poses by the corridor's unknown end put the car's nose into the unknown."""
    sc, ex, routes = _corridor_known(tmp_path, "frontier")
    sc = dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, viewpoint_fits=False))
    ex.scenario = sc
    flat, poses = viewpoints(ex, routes, sc.planner.goal_spacing_m)
    g = ex.grid
    valid = ex.planner.poses_valid(poses, ex.planner_free(), g.origin_xy_m, g.resolution_m)
    assert flat.size and valid.any() and not valid.all()
    ex.scenario = dataclasses.replace(
        sc, planner=dataclasses.replace(sc.planner, viewpoint_fits=True)
    )
    kept, kept_poses = viewpoints(ex, routes, sc.planner.goal_spacing_m)
    assert np.array_equal(kept, flat[valid]) and np.allclose(kept_poses, poses[valid])


def test_a_viewpoint_heads_along_its_arrival_turned_only_as_far_as_its_frontier_needs(tmp_path):
    """planner.viewpoint_turn_deg: with the corridor and a 1.1 m strip of the far room known,
    each viewpoint keeps its cell and its body centre, and heads along the chord from the cell
    six steps back on its shortest route (brute force: the route's own cell chain) to it, or,
    where that puts its nearest frontier cell (the bearing it faced before) more than the
    setting off the lidar's axis, exactly that far off, on the arrival's side."""
    sc = _scenario(tmp_path, TWO_ROOMS, "two_rooms")
    ex = Explorer(sc, "frontier", 0, duration_s=1.0)
    ex.start()
    _mark_known(ex, ex.frame.centers()[..., 0] < 10.6)
    routes = routes_for(ex)
    flat, facing = viewpoints(ex, routes, sc.planner.goal_spacing_m)
    limit = math.radians(70.0)
    ex.scenario = dataclasses.replace(
        sc, planner=dataclasses.replace(sc.planner, viewpoint_turn_rad=limit)
    )
    flat_t, turned = viewpoints(ex, routes, sc.planner.goal_spacing_m)
    assert flat.size > 10 and np.array_equal(flat_t, flat)
    off = strategies.body_center_offset_m(sc.robot)

    def centre(p):
        return p[:, :2] + off * np.column_stack([np.cos(p[:, 2]), np.sin(p[:, 2])])

    assert np.allclose(centre(turned), centre(facing), atol=1e-9)
    clipped = 0
    for f, p_face, p_turn in zip(flat, facing, turned, strict=True):
        chain = routes.cell_chain(int(f))
        a, b = ex.frame.flat_to_world(chain[[max(0, len(chain) - 7), -1]])
        arrival = math.atan2(b[1] - a[1], b[0] - a[0])
        rel = math.remainder(arrival - p_face[2], 2.0 * math.pi)
        want = arrival if abs(rel) <= limit else p_face[2] + math.copysign(limit, rel)
        clipped += abs(rel) > limit
        assert math.remainder(p_turn[2] - want, 2.0 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert 0 < clipped < len(flat)  # both cases are met
    # near the start the chord begins at the start; at the start itself there is none
    east = routes.start + 3  # three cells east of the start, along the corridor
    assert strategies.arrival_yaw(routes, np.array([routes.start, east])) == pytest.approx(
        [0.0, 0.0], abs=1e-12
    )
    north = routes.start + 3 * ex.frame.shape[1]
    assert strategies.arrival_yaw(routes, np.array([north]))[0] == pytest.approx(math.pi / 2)
    # the closed form, across the wrap at +-180 deg
    got = strategies._toward_arrival(
        np.radians([0.0, 0.0, 170.0, 170.0, -30.0]),
        np.radians([100.0, -100.0, -170.0, -80.0, 20.0]),
        limit,
    )
    assert np.allclose(np.degrees(got), [70.0, -70.0, -170.0, -120.0, 20.0])


def _corridor_goals(tmp_path: Path, **planner):
    """`_corridor_known` for approx-fsmi with `planner` settings, and its viewpoints: (scenario,
    explorer, routes, flat (C,), poses (C, 3), route distances (C,) [m])."""
    sc, ex, routes = _corridor_known(tmp_path, "approx-fsmi")
    sc = dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, **planner))
    ex.scenario = sc
    flat, poses = viewpoints(ex, routes, sc.planner.goal_spacing_m)
    return sc, ex, routes, flat, poses, routes.dist_m.ravel()[flat]


@pytest.mark.parametrize("headings", [1, 8])
def test_mi_goals_are_scored_at_their_best_lidar_heading(tmp_path, headings):
    """planner.goal_headings: each viewpoint's gain is the MI of a scan there at the best of
    `headings` evenly spread lidar headings (the first faces its nearest frontier cell), checked
    against scoring every heading of every viewpoint alone; the body centre stays on the cell."""
    sc, ex, routes, flat, poses, dist = _corridor_goals(tmp_path, goal_headings=headings)
    got_poses, got_gain = strategies._scan_gains(ex, poses, dist)
    root = ex.plan_pose().copy()
    off = strategies.body_center_offset_m(sc.robot)

    def centre(p):
        return p[:, :2] + off * np.column_stack([np.cos(p[:, 2]), np.sin(p[:, 2])])

    def alone(p, d):
        return ex.score(strategies.StarTree.build(root, p[None, :], np.array([d])))[1]

    facing = np.array([alone(p, d) for p, d in zip(poses, dist, strict=True)])
    best = np.full(len(poses), -np.inf)
    for j in range(headings):
        yaw = poses[:, 2] + 2.0 * math.pi * j / headings
        c = centre(poses)
        turned = np.column_stack([c - off * np.column_stack([np.cos(yaw), np.sin(yaw)]), yaw])
        best = np.maximum(best, [alone(p, d) for p, d in zip(turned, dist, strict=True)])
    assert np.allclose(got_gain, best, rtol=1e-9, atol=1e-12)
    assert np.allclose(centre(got_poses), centre(poses), atol=1e-9)
    if headings == 1:
        assert np.array_equal(got_poses, poses)
    else:
        assert np.all(got_gain >= facing - 1e-12)
        assert np.any(got_gain > facing + 1e-6)  # some viewpoint sees more turned
    goal = GlobalReach().choose(ex, routes, by_mi=True)
    i = int(np.flatnonzero(flat == goal.flat)[0])
    assert np.allclose(goal.pose, got_poses[i]) and goal.rate == pytest.approx(
        got_gain[i] / max(dist[i], sc.planner.min_path_m)
    )


@pytest.mark.parametrize("k", [1, 4])
def test_mi_goals_are_scored_along_their_routes(tmp_path, k):
    """planner.goal_route_scans: the k best goals by one scan's rate (and the current goal) are
    scored again by the MI of a scan every mi.pose_spacing_m along their string-pulled route,
    checked against scans placed by hand (at the first route point at or past each mark, body
    centre on the route, lidar along it, the goal's own pose last) and scored as one fan of
    paths; the goal chosen is the best of those by MI per route metre, and no other."""
    sc, ex, routes, flat, poses, dist = _corridor_goals(tmp_path, goal_route_scans=k)
    poses, gain = strategies._scan_gains(ex, poses, dist)
    one = gain / np.maximum(dist, sc.planner.min_path_m)
    top = np.argsort(-one, kind="stable")[:k]
    off = body_center_offset_m(sc.robot)
    spacing = sc.mi.pose_spacing_m
    by_hand = []
    for i in top:
        route = routes.path_to(int(flat[i]), shortcut=True)
        assert routes.traversable.ravel()[ex.frame.flat_of_xy(*route[-1, :2])]
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route[:, :2], axis=0).T))])
        scans = []
        m = spacing
        while m < s[-1] - 0.5 * spacing:
            j = int(np.flatnonzero(s >= m - 1e-9)[0])
            c, yaw = route[j, :2], math.atan2(*(route[j, :2] - route[j - 1, :2])[::-1])
            assert routes.traversable.ravel()[ex.frame.flat_of_xy(*c)]
            scans.append([c[0] - off * math.cos(yaw), c[1] - off * math.sin(yaw), yaw])
            m += spacing
        scans.append(poses[i])
        fan = strategies.fan_tree(
            ex.plan_pose().copy(), [np.array(scans)], poses[i][None, :], dist[i : i + 1],
            root_scan=False,
        )
        by_hand.append(ex.score(fan)[1] / max(dist[i], sc.planner.min_path_m))
    reach = GlobalReach()
    got = reach._route_rates(ex, routes, flat, poses, dist, one)
    assert np.allclose(got[top], by_hand, rtol=1e-9, atol=1e-12)
    assert np.all(np.isneginf(np.delete(got, top)))
    goal = reach.choose(ex, routes, by_mi=True)
    assert goal.flat == flat[top[int(np.argmax(by_hand))]]
    assert goal.rate == pytest.approx(max(by_hand))
    # The current goal is scored along its route too, wherever it ranks by one scan.
    last = int(np.argsort(-one, kind="stable")[-1])
    reach.goal = dataclasses.replace(goal, flat=int(flat[last]))
    assert np.isfinite(reach._route_rates(ex, routes, flat, poses, dist, one)[last])


# -- a map that has stopped growing (planner.stall_s, stall_m2) -----------------------------------


def test_the_map_stalls_when_it_knows_less_than_stall_m2_of_new_free_floor_in_stall_s(tmp_path):
    """`Explorer.map_stalled` against cells counted by hand: a car standing still stops adding
    known-free cells once its scans saturate; the map then stalls `stall_s` later, stays stalled
    while fewer than stall_m2 / cell area cells are newly known free, and not at that count."""
    sc = _scenario(tmp_path, SMALL_ROOM, "small_room")
    ex = Explorer(sc, "approx-fsmi", 0, duration_s=60.0)
    ex.start()
    p, g = sc.planner, ex.grid
    period = 1.0 / sc.sensor.rate_hz
    still = []
    while ex.t_s < 3.0 * p.stall_s:
        ex._advance_time(period, 0.0, 0.0)  # a scan each step, the car not moving
        still.append((ex.t_s, ex.map_stalled()))
    assert not any(s for t, s in still if t < p.stall_s - 1e-9)  # never before stall_s
    assert still[-1][1]
    need = math.ceil(p.stall_m2 / g.resolution_m**2 - 1e-9)  # cells that lift the stall
    unseen = np.flatnonzero((ex.truth_free & ~g.free_mask()).ravel())
    assert unseen.size >= need
    g.logodds.ravel()[unseen[: need - 1]] = g.map_cfg.logodds_min
    ex._advance_time(period, 0.0, 0.0)
    assert ex.map_stalled()  # one cell short
    g.logodds.ravel()[unseen[need - 1]] = g.map_cfg.logodds_min
    ex._advance_time(period, 0.0, 0.0)
    assert not ex.map_stalled()
    ex.scenario = dataclasses.replace(sc, planner=dataclasses.replace(p, stall_s=0.0))
    ex._advance_time(3.0 * p.stall_s, 0.0, 0.0)
    assert not ex.map_stalled()  # the rule is off


@pytest.mark.parametrize("stalled", [False, True])
def test_on_a_stalled_map_the_mi_car_heads_for_its_goal_over_a_richer_local_path(
    tmp_path, monkeypatch, stalled
):
    """The MI rule drives the local path when it beats the best goal's rate; on a stalled map
    (`Explorer.map_stalled`) that local MI is noise on known cells, and it heads for the goal
    instead: a path whose end is nearer the goal by route."""
    sc, ex, routes = _corridor_known(tmp_path, "approx-fsmi")
    st = strategies.TreeMI()
    real = GlobalReach.choose

    def weak(self, ex_, routes_, by_mi, **kw):
        g = real(self, ex_, routes_, by_mi, **kw)
        return None if g is None else dataclasses.replace(g, rate=1e-2)  # below any local path

    monkeypatch.setattr(GlobalReach, "choose", weak)
    monkeypatch.setattr(ex, "map_stalled", lambda: stalled)
    d = st.plan(ex)
    assert d.poses is not None and not d.explored
    if not stalled:
        assert d.kind == "local" and st.local_rate > 1e-2
        return
    assert d.kind in ("global", "hop")
    goal = st.reach.goal
    d_at = _route_to(ex, routes, goal.flat)
    assert d_at(d.poses[-1]) < d_at(d.poses[0]) - 0.2


def test_a_recovery_that_cannot_move_gives_its_steps_back_and_the_car_waits(tmp_path):
    """A retrace blocked at its first step (the next recovery finds the car where it began)
    gives the trajectory steps it took back to the history, and the wedged car waits
    `planner.stuck_s` without moving or recovering again, instead of a recovery every control
    step; after the wait it plans again."""
    sc = _scenario(tmp_path, SMALL_ROOM, "small_room")
    ex = Explorer(sc, "approx-fsmi", 0, duration_s=60.0)
    while ex.path_length_m < 2.0 * sc.planner.retrace_m:
        ex.step()
    before = [(p.copy(), gear, m) for p, gear, m in ex._history]
    n0 = ex.recoveries
    ex._recover()
    assert len(ex._history) < len(before) and ex._recovering
    ex._recover()  # blocked: the car has not moved
    after = list(ex._history)
    assert len(after) == len(before)
    for a, b in zip(after, before, strict=True):
        assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]
    assert ex._path is None
    pose, t0, replans = ex.world.pose.copy(), ex.t_s, ex.replans
    assert ex._wait_until_s == pytest.approx(t0 + sc.planner.stuck_s)
    while ex.t_s < ex._wait_until_s:
        ex.step()
        assert np.array_equal(ex.world.pose, pose) and ex.replans == replans
    assert ex.recoveries == n0 + 2
    ex.step()
    assert ex.replans == replans + 1  # the wait is over: it plans again from where it stands


def test_a_retrace_cut_short_gives_back_the_steps_the_car_did_not_drive(tmp_path):
    """A retrace interrupted halfway (a contact, an abort, a replan) leaves the car partway
    along the steps it took out of the history: they go back up to where the car stands, so
    the next retrace starts from the car's pose with no jump to where the first one ended; a
    retrace driven to its end gives back at most the one step the car stopped short of (the
    follower is done within `goal_tolerance_m` of the end, about one history step)."""
    sc = _scenario(tmp_path, SMALL_ROOM, "small_room")
    ex = Explorer(sc, "approx-fsmi", 0, duration_s=60.0)
    while ex.path_length_m < 2.0 * sc.planner.retrace_m:
        ex.step()
    before = [(p.copy(), gear, m) for p, gear, m in ex._history]
    step_max = max(m for _, _, m in before)
    ex._recover()
    taken = len(before) - len(ex._history)
    assert taken >= 4 and ex._recovering
    start_m = ex.path_length_m
    while ex.path_length_m - start_m < 0.5 * sc.planner.retrace_m:
        ex.step()
        assert ex._recovering and not ex.follower.done
    ex._recover()  # cut short halfway
    poses = ex._path
    assert poses is not None and ex._recovering
    # the second retrace begins where the car stands and steps to the pose one step back
    assert np.hypot(*(poses[1, :2] - poses[0, :2])) <= 2.0 * step_max
    assert np.allclose(poses[0], ex.world.pose)
    assert any(np.array_equal(poses[1], b[0]) for b in before)
    # the history is the one before, cut where the second retrace ends
    kept = list(ex._history)
    assert 0 < len(kept) < len(before) - taken
    for a, b in zip(kept, before, strict=False):
        assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]
    # driven to its end, a retrace gives back at most the step the car stopped short of, and
    # the history ends within the goal tolerance of the car
    while not ex.follower.done:
        ex.step()
        assert ex._path is not None and ex._recovering
    ex._settle_retrace()
    assert len(ex._history) - len(kept) in (0, 1) and not ex._rec_popped
    gap = float(np.hypot(*(ex._history[-1][0][:2] - ex.world.pose[:2])))
    assert gap <= sc.robot.goal_tolerance_m


@pytest.mark.parametrize(
    ("offset", "retraces"),
    [((0.02, 0.0, 0.0), True), ((0.08, 0.0, 0.0), False), ((0.0, 0.0, math.radians(15.0)), False)],
)
def test_off_its_trajectory_the_car_waits_instead_of_a_kinked_retrace(tmp_path, offset, retraces):
    """A recovery that finds the car more than 5 cm or 10 deg from its trajectory's last pose
    (after a retrace it did not track) does not retrace from there, where the first step would
    be a kink the follower takes at full lock: it waits `planner.stuck_s`, as a wedged car does.
    Nearer, it retraces from where it stands."""
    sc = _scenario(tmp_path, SMALL_ROOM, "small_room")
    ex = Explorer(sc, "approx-fsmi", 0, duration_s=60.0)
    while ex.path_length_m < 2.0 * sc.planner.retrace_m:
        ex.step()
    n = len(ex._history)
    last = ex._history[-1][0].copy()
    c, s = math.cos(last[2]), math.sin(last[2])
    # `offset` along and across the heading, and in yaw
    along, across, yaw = offset
    ex.world.set_pose(last + np.array([along * c - across * s, along * s + across * c, yaw]))
    ex._recover()
    if retraces:
        assert ex._recovering and ex._path is not None and len(ex._history) < n
        assert np.allclose(ex._path[0], ex.world.pose)
    else:
        assert ex._path is None and len(ex._history) == n
        assert ex._wait_until_s == pytest.approx(ex.t_s + sc.planner.stuck_s)


def _box_distance(pose: np.ndarray, cells: np.ndarray, robot, res: float) -> float:
    """Brute force: the distance [m] from the bare car box at `pose` to the nearest cell square
    of `cells` ((K, 2) row, column on a grid with origin (0, 0)), 0 where one overlaps it; each
    square sampled every res / 40 over its area (overlap) and its edges (distance)."""
    x_min, x_max = -robot.rear_overhang_m, robot.length_m - robot.rear_overhang_m
    half_w = 0.5 * robot.width_m
    c, s = np.cos(pose[2]), np.sin(pose[2])
    u = np.linspace(0.0, res, 41)
    uu, vv = np.meshgrid(u, u)
    best = np.inf
    for cy, cx in cells:
        px, py = cx * res + uu.ravel() - pose[0], cy * res + vv.ravel() - pose[1]
        bx, by = c * px + s * py, -s * px + c * py
        dx = np.maximum(np.maximum(x_min - bx, bx - x_max), 0.0)
        dy = np.maximum(np.abs(by) - half_w, 0.0)
        best = min(best, float(np.hypot(dx, dy).min()))
    return best


def test_box_clearance_is_a_lower_bound_of_the_brute_force_distance_and_exact_on_overlap():
    """`footprint.box_clearance`: <= 0 exactly where the bare box overlaps a cell square, never
    more than the brute-force distance (2.5 mm sampling allowed), and equal to it for a square
    straight beside an axis-aligned box."""
    from carexplore.config import RobotConfig
    from carexplore.plan.footprint import box_clearance, footprint

    robot, res = RobotConfig(), 0.05
    box = footprint(robot, 0.0).box_m
    rng = np.random.default_rng(5)
    cells = rng.integers(0, 30, size=(6, 2))
    xy = (cells[:, ::-1] + 0.5) * res
    overlaps = 0
    for _ in range(150):
        pose = np.array([rng.uniform(0.3, 1.2), rng.uniform(0.3, 1.2), rng.uniform(-np.pi, np.pi)])
        bound = float(box_clearance(pose[None, :], box, xy, 0.5 * res)[0])
        true = _box_distance(pose, cells, robot, res)
        assert bound <= true + res / 40 + 1e-9, (pose, bound, true)
        assert (bound <= 0.0) == (true <= 1e-9), (pose, bound, true)
        overlaps += true <= 1e-9
    assert 5 < overlaps < 145  # both verdicts occur
    side = np.array([[10, 20]])  # row 10 (y 0.5-0.55 m), column 20 (x 1.0-1.05 m)
    pose = np.array([0.9, 0.3, 0.0])  # the box spans y 0.15-0.45 m: 5 cm below the square
    assert float(box_clearance(pose[None, :], box, (side[:, ::-1] + 0.5) * res, 0.5 * res)[0]) \
        == pytest.approx(0.05)
    assert np.isinf(box_clearance(pose[None, :], box, np.empty((0, 2)), 0.5 * res)).all()


def _grazing_wall_pose(planner, occ, res, x=1.0, yaw=0.0):
    """The pose at `x`, heading `yaw`, nearest the wall of `occ` (rows y < 0.5 m) that
    `Planner.escape` leaves, stepping 5 mm away from the wall."""
    origin = np.zeros(2)
    for y in np.arange(0.5, 1.5, 0.005):
        p = np.array([x, y, yaw])
        if planner.escape(~occ, origin, res, p, occupied_mask=occ) is not None:
            return p
    raise AssertionError("no grazing pose")


def test_escape_leaves_a_pose_the_rule_rejects_by_a_curve_the_bare_body_clears(tmp_path):
    """`Planner.escape` from a car 1-5 cm from a wall (the margin rejects it, every tree is its
    root alone): the curve starts at the car; along it the bare box keeps 3 cm from the wall,
    or where it stood nearer, never comes nearer (brute force); it ends at a pose the rule
    accepts, within the escape's reach. From a box on the wall, or with no room, None."""
    from carexplore.plan.rrt import _ESCAPE_CLEAR_M, _ESCAPE_DETOUR, _ESCAPE_REACH_M, Planner

    sc = _scenario(tmp_path, SMALL_ROOM, "small_room")
    planner, robot, res = Planner(sc), sc.robot, 0.05
    occ = np.zeros((60, 60), bool)
    occ[:10, :] = True  # a wall below y = 0.5 m
    free = ~occ
    walls = np.argwhere(occ[8:10]) + np.array([8, 0])  # its top rows: the ones within reach
    for yaw in (0.0, 0.4, -0.3):
        start = _grazing_wall_pose(planner, occ, res, yaw=yaw)
        gap0 = _box_distance(start, walls, robot, res)
        assert 0.0 < gap0 < sc.planner.margin_m
        assert not planner.poses_valid(start[None, :], free, np.zeros(2), res)[0]
        poses, gears = planner.escape(free, np.zeros(2), res, start, occupied_mask=occ)
        assert np.allclose(poses[0], start) and len(gears) == len(poses)
        assert planner.poses_valid(poses[-1:], free, np.zeros(2), res)[0]
        need = min(_ESCAPE_CLEAR_M, gap0)
        for p in poses[1:]:
            assert _box_distance(p, walls, robot, res) >= need - res / 40, p
        length = float(np.hypot(*np.diff(poses[:, :2], axis=0).T).sum())
        assert length <= _ESCAPE_DETOUR * _ESCAPE_REACH_M + 1e-9
    # the box on the wall's cells: no escape
    touching = np.array([1.0, 0.5 + 0.5 * robot.width_m - 0.01, 0.0])
    assert _box_distance(touching, walls, robot, res) == 0.0
    assert planner.escape(free, np.zeros(2), res, touching, occupied_mask=occ) is None
    # a pocket the car's length fills, the margin rejecting it everywhere: no escape
    pocket = np.ones((60, 60), bool)
    pocket[20:27, 10:30] = False  # 1.0 m x 0.35 m of free floor
    start = np.array([0.5 + robot.rear_overhang_m + 0.03, 1.175, 0.0])
    assert planner.escape(~pocket, np.zeros(2), res, start, occupied_mask=pocket) is None
    # ... nor where the pocket's surroundings are unknown rather than occupied
    nothing = np.zeros_like(pocket)
    assert planner.escape(~pocket, np.zeros(2), res, start, occupied_mask=nothing) is None


def _grazing_explorer(tmp_path) -> Explorer:
    """A frontier car in the small room, after two retraces of driving, put by the bottom wall
    (facing east, the nearest to it that an escape leaves) and off its trajectory."""
    sc = _scenario(tmp_path, SMALL_ROOM, "small_room")
    ex = Explorer(sc, "frontier", 0, duration_s=60.0)
    while ex.path_length_m < 2.0 * sc.planner.retrace_m:
        ex.step()
    g = ex.grid
    pose = None
    for y in np.arange(0.15, 0.6, 0.005):
        p = np.array([1.5, y, 0.0])
        if ex.planner.escape(ex.planner_free(), g.origin_xy_m, g.resolution_m, p,
                             occupied_mask=g.occupied_mask()) is not None:
            pose = p
            break
    assert pose is not None and pose[1] < 0.4
    assert not ex.planner.poses_valid(pose[None, :], ex.planner_free(), g.origin_xy_m,
                                      g.resolution_m)[0]
    ex.world.set_pose(pose)
    ex._path = None
    assert ex._off_trail(ex._history[-1][0])
    return ex


def test_off_its_trajectory_by_a_wall_the_car_escapes_instead_of_waiting(tmp_path):
    """A recovery that finds the car off its trajectory with a wall within the margin (the
    shipped corridor, frontier: it waited there from 126 s to the budget's end, 95.6% known)
    drives `Planner.escape`'s curve: counted in `escapes` and `recoveries`, driven without
    contact, and the car plans a tree again from its end. The trajectory it was off is
    dropped: the history starts again with the escape's steps, so no later retrace jumps from
    their first pose to where the old trajectory ended."""
    ex = _grazing_explorer(tmp_path)
    sc = ex.scenario
    pose = ex.world.pose.copy()
    rec = ex.recoveries
    ex._recover()
    assert ex.escapes == 1 and ex.recoveries == rec + 1 and ex._escaping and ex._recovering
    assert ex._path is not None and np.allclose(ex._path[0], pose)
    assert not ex._history and ex._history_m == 0.0
    end = ex._path[-1].copy()
    while not ex.follower.done:
        ex.step()
        assert ex._escaping
    assert ex.world.collisions == 0
    hist = np.array([p for p, _, _ in ex._history])
    steps = np.array([m for _, _, m in ex._history])
    assert len(hist) > 3 and ex._history_m == pytest.approx(steps.sum())
    assert np.hypot(*(hist[0, :2] - pose[:2])) <= 1.01 * steps[0]
    assert np.allclose(np.hypot(*np.diff(hist[:, :2], axis=0).T), steps[1:], atol=1e-9)
    g = ex.grid
    assert ex.planner.poses_valid(ex.world.pose[None, :], ex.planner_free(), g.origin_xy_m,
                                  g.resolution_m)[0]
    assert np.hypot(*(ex.world.pose[:2] - end[:2])) < sc.robot.goal_tolerance_m
    replans = ex.replans
    ex.step()
    assert ex.replans == replans + 1 and len(ex.grow_tree().poses) > 1
    assert ex.summary()["escapes"] == 1


def test_an_escape_blocked_at_its_first_step_is_not_tried_again_the_car_waits(tmp_path):
    """An escape the car could not start (the next recovery finds it where the escape began)
    is not tried again from there, which would repeat at every control step: the car waits
    `planner.stuck_s` as a wedged car does."""
    ex = _grazing_explorer(tmp_path)
    ex._recover()
    assert ex.escapes == 1 and ex._path is not None
    ex._recover()  # blocked: the car has not moved
    assert ex.escapes == 1 and ex._path is None
    assert ex._wait_until_s == pytest.approx(ex.t_s + ex.scenario.planner.stuck_s)


def test_with_no_trajectory_left_the_car_escapes_before_a_blind_back_off(tmp_path):
    """A recovery with no trajectory to retrace, where the rule rejects the car's pose, drives
    `Planner.escape`'s checked curve rather than the blind back-off, which the map does not
    check (a known wall touched on the 1.2 m grid)."""
    ex = _grazing_explorer(tmp_path)
    ex._history.clear()
    ex._history_m = 0.0
    ex._recover()
    assert ex.escapes == 1 and ex._escaping and not ex._blind and ex._path is not None


def _facing_west_in_corridor(tmp_path, known_below_x_m: float):
    """The two-rooms car at the corridor's east end facing west (away from the far room), the
    map known west of `known_below_x_m`: (explorer, its routes)."""
    start = "x = 8.7\ny = 1.75\nyaw_deg = 180.0"
    sc = _scenario(tmp_path, TWO_ROOMS.replace("x = 1.0\ny = 1.75\nyaw_deg = 0.0", start), "tr")
    ex = Explorer(sc, "frontier", 0, duration_s=1.0)
    ex.start()
    _mark_known(ex, ex.frame.centers()[..., 0] < known_below_x_m)
    return ex, routes_for(ex)


def _end_route_m(ex, routes, goal, poses) -> float:
    """[m] the route distance to `goal` from the body centre of a path's last pose."""
    off = body_center_offset_m(ex.scenario.robot)
    p = poses[-1]
    c = p[:2] + off * np.array([math.cos(p[2]), math.sin(p[2])])
    return float(routes.distances_from(goal.flat).ravel()[ex.frame.flat_of_xy(c[0], c[1])])


def test_a_turn_to_face_a_goal_that_ends_far_from_it_is_not_taken(tmp_path, monkeypatch):
    """Facing a near goal's heading, a multi-point turn whose end lies farther than
    `_FACE_GOAL_M` from the goal by route is not offered (the next replan would hop back and
    turn again): the car waits instead, and the wait rule gives the goal up. The same turn
    ending within it is offered as it was."""
    ex, routes = _facing_west_in_corridor(tmp_path, known_below_x_m=9.3)
    goal = GlobalReach().choose(ex, routes, by_mi=False)
    assert goal is not None and goal.dist_m <= strategies._FACE_GOAL_M
    real = ex.planner.turn(
        ex.planner_free(), ex.grid.origin_xy_m, ex.grid.resolution_m, ex.plan_pose(),
        float(goal.pose[2]), occupied_mask=ex.grid.occupied_mask(),
    )
    assert real is not None
    out = strategies.turn_toward(ex, routes, goal)
    assert out is not None and np.array_equal(out[0], real[0])  # it ends by the goal: offered
    # the same turn, its end moved 2 m back down the corridor (away from the goal by route)
    far = real[0].copy()
    far[-1, 0] -= 2.0
    assert _end_route_m(ex, routes, goal, far) > strategies._FACE_GOAL_M
    monkeypatch.setattr(ex.planner, "turn", lambda *a, **k: (far, real[1]))
    assert strategies.turn_toward(ex, routes, goal) is None


def test_a_turn_to_face_the_route_that_ends_far_back_is_not_taken(tmp_path, monkeypatch):
    """Facing away from a goal beyond `_FACE_GOAL_M`, the car may turn to face the route, but
    not by a turn that ends more than `_TURN_DRIFT_M` farther from the goal by route than it
    began (with room round it, the fewest-leg turn can be a few long arcs away from the goal).
    The real turn in the corridor ends near where it began and is offered."""
    ex, routes = _facing_west_in_corridor(tmp_path, known_below_x_m=11.5)
    flat = int(ex.frame.flat_of_xy(10.6, 1.75))  # in the far room, 2 m on by the corridor
    dist = float(routes.dist_m.ravel()[flat])
    assert strategies._FACE_GOAL_M < dist < strategies._HOP_MAX_M
    goal = strategies.Goal(flat, np.array([10.4, 1.75, 0.0]), dist, -dist)
    out = strategies.turn_toward(ex, routes, goal)
    assert out is not None  # the car faces west, the route runs east
    poses, gears = out
    assert abs(math.remainder(poses[-1, 2], 2 * math.pi)) <= math.radians(75.0)
    assert _end_route_m(ex, routes, goal, poses) <= dist + strategies._TURN_DRIFT_M
    far = poses.copy()
    far[-1, 0] -= 3.5  # the same turn, its end 3.5 m back down the corridor
    assert _end_route_m(ex, routes, goal, far) > dist + strategies._TURN_DRIFT_M
    monkeypatch.setattr(ex.planner, "turn", lambda *a, **k: (far, gears))
    assert strategies.turn_toward(ex, routes, goal) is None
    monkeypatch.setattr(ex.planner, "turn", lambda *a, **k: (poses, gears))
    assert strategies.turn_toward(ex, routes, goal) is not None


# -- planner.end_headings: the paths to re-scored vertices end at other headings too ---------------


def _room_known(tmp_path: Path):
    """TWO_ROOMS for approx-fsmi with the left room and corridor known (`_corridor_known`), the
    car at rest at its start (1.0, 1.75) facing +x."""
    return _corridor_known(tmp_path, "approx-fsmi")[1]


def _valid(ex: Explorer, poses: np.ndarray) -> bool:
    g = ex.grid
    return ex.planner.is_valid_path(
        poses, ex.planner_free(), g.origin_xy_m, g.resolution_m, occupied_mask=g.occupied_mask()
    )


def test_end_variants_drive_straight_to_a_vertex_ahead_and_back_to_one_behind(tmp_path):
    """A vertex straight ahead whatever its own heading: the chord, the car's heading and the
    arc's tangent are one heading, so one variant, the straight line, 2 m forward; 0.3 m behind the
    car, the line backwards (facing +x still, all in reverse). Both checked valid and clear."""
    ex = _room_known(tmp_path)
    start = ex.plan_pose().copy()
    for dx, gear in ((2.0, 1), (-0.3, -1)):
        end = np.array([start[0] + dx, start[1], math.radians(60.0)])
        out = strategies.end_variants(ex, end)
        assert len(out) == 1
        poses, gears = out[0]
        assert np.allclose(poses[-1], [end[0], end[1], 0.0], atol=1e-6)
        assert np.allclose(poses[:, 1], start[1], atol=1e-6) and np.allclose(poses[:, 2], 0.0)
        assert strategies.arc_length_m(poses)[-1] == pytest.approx(abs(dx), abs=1e-6)
        assert set(np.unique(gears[:-1]).tolist()) == {gear}
        assert _valid(ex, poses) and not any(ex.world.collides(p) for p in poses)


def test_end_variants_off_the_axis_end_on_the_chord_the_heading_and_the_arc(tmp_path):
    """A vertex 1.5 m ahead, 0.4 m aside: three variants, ending at its position facing along
    the chord (about 15 deg), the car's heading (0) and the arc's tangent (twice the chord),
    each one continuous Reeds-Shepp curve from the car's pose and no shorter than the chord;
    a vertex already facing the chord gets the other two only."""
    ex = _room_known(tmp_path)
    start = ex.plan_pose().copy()
    end = np.array([start[0] + 1.5, start[1] + 0.4, math.radians(-90.0)])
    chord = math.atan2(0.4, 1.5)
    out = strategies.end_variants(ex, end)
    heads = [float(p[-1, 2]) for p, _ in out]
    assert np.allclose(heads, [chord, 0.0, 2.0 * chord], atol=1e-6)
    for poses, _ in out:
        assert np.allclose(poses[0], start, atol=1e-9)
        assert np.allclose(poses[-1, :2], end[:2], atol=1e-6)
        assert np.max(np.hypot(*np.diff(poses[:, :2], axis=0).T)) <= 0.05 + 1e-9
        assert strategies.arc_length_m(poses)[-1] >= math.hypot(1.5, 0.4) - 1e-9
    end[2] = chord
    assert np.allclose([p[-1, 2] for p, _ in strategies.end_variants(ex, end)], [0.0, 2 * chord])


def test_end_variants_that_cross_a_known_obstacle_are_dropped(tmp_path):
    """A box known occupied on the straight line to a vertex 2 m ahead: the straight variant
    is not offered (it is without the box), and nothing offered crosses the box."""
    ex = _room_known(tmp_path)
    start = ex.plan_pose().copy()
    end = np.array([start[0] + 2.0, start[1], math.radians(60.0)])
    assert len(strategies.end_variants(ex, end)) == 1
    c = ex.frame.centers()
    box = (np.abs(c[..., 0] - (start[0] + 1.0)) < 0.15) & (np.abs(c[..., 1] - start[1]) < 0.15)
    ex.grid.logodds[box] = ex.grid.map_cfg.logodds_max
    assert strategies.end_variants(ex, end) == []


def test_a_frontier_is_seen_only_within_reach_field_of_view_and_sight(tmp_path):
    """`_sees_cluster` (the frontier baseline's rule for a re-headed end): a frontier cell at
    x = 8 m is seen from 1 m before it facing it or turned 70 deg; turned 80 deg (the cell
    88.6 deg off the lidar's axis) only with the whole 230 deg of view, not within the 170 deg
    that `planner.frontier_view_margin_deg` (30) leaves; not with the lidar turned straight away
    from it, not from 4 m away (reach), and a room's corner is not seen through the corridor's
    wall (sight)."""
    ex = _room_known(tmp_path)
    cells = np.array([[8.0, 1.75]])
    assert strategies._sees_cluster(ex, np.array([7.0, 1.75, 0.0]), cells)
    assert strategies._sees_cluster(ex, np.array([7.0, 1.75, math.radians(70.0)]), cells)
    turned = np.array([7.0, 1.75, math.radians(80.0)])
    assert not strategies._sees_cluster(ex, turned, cells)
    sc = ex.scenario
    ex.scenario = dataclasses.replace(
        sc, planner=dataclasses.replace(sc.planner, frontier_view_margin_rad=0.0)
    )
    assert strategies._sees_cluster(ex, turned, cells)
    ex.scenario = sc
    assert not strategies._sees_cluster(ex, np.array([7.0, 1.75, math.pi]), cells)
    assert not strategies._sees_cluster(ex, np.array([4.0, 1.75, 0.0]), cells)
    # the left room's corner behind the corridor wall, from the corridor 0.6 m away
    assert not strategies._sees_cluster(ex, np.array([3.9, 1.3, math.pi]), np.array([[3.3, 0.6]]))


def test_with_end_headings_the_mi_rule_drives_the_best_of_tree_paths_and_variants(
    tmp_path, monkeypatch
):
    """`TreeMI._as_driven` under `planner.end_headings`: the fan it scores holds the best
    vertices' shortcut paths and every variant `end_variants` offers for them, and the path
    driven is the one with the most MI per metre of them all."""
    sc, ex, _ = _corridor_known(tmp_path, "approx-fsmi")
    sc = dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, end_headings=True))
    ex.scenario = sc
    offered: list = []
    real = strategies.end_variants

    def counting(ex_, end):
        out = real(ex_, end)
        offered.extend(out)
        return out

    monkeypatch.setattr(strategies, "end_variants", counting)
    fans: list = []
    real_score = ex.score

    def keep(tree):
        mi = real_score(tree)
        fans.append((tree, mi))
        return mi

    tree = ex.grow_tree()
    score = ex.score(tree)
    v, rate = ex.choose_vertex(tree, score)
    monkeypatch.setattr(ex, "score", keep)
    (poses, _), got = strategies.TreeMI()._as_driven(ex, tree, score, v, rate)
    assert offered, "no variant offered in an open room"
    fan, mi = fans[-1]
    k = min(sc.planner.rescore_paths, len(tree.poses) - 1)
    assert len(fan.poses) - 1 == k + len(offered)
    per_m = mi[1:] / np.maximum(fan.cost_m[1:], sc.planner.min_path_m)
    assert got == pytest.approx(per_m.max())
    assert np.allclose(poses[-1], fan.poses[1 + int(np.argmax(per_m))])
    assert _valid(ex, poses)


def test_with_end_headings_the_frontier_baseline_drives_no_farther_and_still_sees(tmp_path):
    """`TreeFrontier` under `planner.end_headings`: its local path is no longer than the
    shortcut tree path to the same vertex, ends where that vertex stands, and its end pose
    still has a frontier in view (`_sees_cluster`); over four trees, some end is re-headed."""
    sc, ex, _ = _corridor_known(tmp_path, "frontier")
    on = dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, end_headings=True))
    checked = changed = 0
    for seed in range(4):
        ex.rng = np.random.default_rng(seed)
        ex.scenario = sc
        base = strategies.TreeFrontier().plan(ex)
        ex.rng = np.random.default_rng(seed)
        ex.scenario = on
        got = strategies.TreeFrontier().plan(ex)
        if base.kind != "local" or got.kind != "local":
            continue
        checked += 1
        assert np.allclose(got.poses[-1, :2], base.poses[-1, :2], atol=1e-6)
        length = strategies.arc_length_m
        assert length(got.poses)[-1] <= length(base.poses)[-1] + 1e-9
        assert _valid(ex, got.poses)
        g = ex.grid
        clusters = frontier_clusters(
            ex.frontier_targets(), g.origin_xy_m, g.resolution_m,
            sc.planner.frontier_min_cluster_cells, strategies.bridge_cells(sc),
            ex.frontier_links(),
        )
        cells = np.concatenate([c.cell_xy for c in clusters])
        assert strategies._sees_cluster(ex, got.poses[-1], cells)
        changed += not np.allclose(got.poses[-1], base.poses[-1])
    assert checked >= 2 and changed >= 1


def test_the_frontier_baseline_sees_a_cluster_only_inside_the_narrowed_field_of_view(
    tmp_path, monkeypatch
):
    """`planner.frontier_view_margin_deg`: `TreeFrontier` asks `choose_frontier_vertex` for a
    vertex with a frontier cell within the lidar's field of view less the margin on each side,
    and the vertex it drives to has one there (reach, bearing and line of sight checked here
    cell by cell); at the margin 0 the whole field of view counts."""
    sc, ex, _ = _corridor_known(tmp_path, "frontier")
    calls = []
    real = strategies.choose_frontier_vertex

    def spy(tree, *args, **kwargs):
        out = real(tree, *args, **kwargs)
        calls.append((tree, kwargs["fov_rad"], out))
        return out

    monkeypatch.setattr(strategies, "choose_frontier_vertex", spy)
    for margin_deg in (0.0, 30.0):
        margin = math.radians(margin_deg)
        ex.scenario = dataclasses.replace(
            sc, planner=dataclasses.replace(sc.planner, frontier_view_margin_rad=margin)
        )
        ex.rng = np.random.default_rng(0)
        strategies.TreeFrontier().plan(ex)
        tree, fov, (v, choice) = calls[-1]
        assert fov == pytest.approx(sc.sensor.fov_rad - 2.0 * margin)  # 230 deg: > half
        assert v > 0  # the corridor's frontier lies ahead, in view of some vertex
        cells = choice.clusters[choice.cluster].cell_xy
        pose = tree.poses[v]
        sensor = pose[:2] + sc.sensor.mount_x_m * np.array([math.cos(pose[2]), math.sin(pose[2])])
        d = cells - sensor
        bearing = np.abs(np.angle(np.exp(1j * (np.arctan2(d[:, 1], d[:, 0]) - pose[2]))))
        near = (np.hypot(d[:, 0], d[:, 1]) <= sc.planner.frontier_reach_m) & (
            bearing <= 0.5 * sc.sensor.fov_rad - margin
        )
        seen = line_of_sight(ex.planner_free(), ex.frame, sensor[None, :], cells[near])
        assert seen.any()


def test_the_frontier_view_is_the_field_of_view_less_the_margin_but_at_least_half_of_it():
    from carexplore.config import PlannerConfig, Scenario, SensorConfig

    def view_deg(fov_deg: float, margin_deg: float) -> float:
        sc = Scenario(
            "m", Path("."), (0.0, 0.0, 4.0, 4.0), (), (2.0, 2.0, 0.0),
            sensor=SensorConfig(fov_rad=math.radians(fov_deg)),
            planner=PlannerConfig(frontier_view_margin_rad=math.radians(margin_deg)),
        )
        return math.degrees(strategies.frontier_view_rad(sc))

    assert view_deg(230.0, 30.0) == pytest.approx(170.0)
    assert view_deg(230.0, 0.0) == pytest.approx(230.0)
    assert view_deg(100.0, 30.0) == pytest.approx(50.0)  # not 40: half the field stays
    assert view_deg(360.0, 30.0) == pytest.approx(360.0)  # no edge to keep off
    assert PlannerConfig().frontier_view_margin_rad == pytest.approx(math.radians(30.0))


def test_the_frontier_baseline_takes_no_re_headed_end_that_loses_sight_of_its_frontier(
    tmp_path, monkeypatch
):
    """A variant shorter than the tree path but ending with the lidar turned away from every
    frontier cell is not driven; the same variant facing the frontier is."""
    sc, ex, _ = _corridor_known(tmp_path, "frontier")
    ex.scenario = dataclasses.replace(
        sc, planner=dataclasses.replace(sc.planner, end_headings=True)
    )
    g = ex.grid
    cells = np.concatenate([
        c.cell_xy for c in frontier_clusters(
            ex.frontier_targets(), g.origin_xy_m, g.resolution_m,
            sc.planner.frontier_min_cluster_cells, strategies.bridge_cells(sc),
            ex.frontier_links(),
        )
    ])
    for facing, driven in ((False, False), (True, True)):
        def variant(ex_, end, facing=facing):
            d = cells - end[:2]
            k = int(np.argmin(np.hypot(d[:, 0], d[:, 1])))
            yaw = math.atan2(d[k, 1], d[k, 0]) + (0.0 if facing else math.pi)
            return [(np.array([ex_.plan_pose(), [end[0], end[1], yaw]]), np.ones(2, np.int8))]

        monkeypatch.setattr(strategies, "end_variants", variant)
        ex.rng = np.random.default_rng(0)
        got = strategies.TreeFrontier().plan(ex)
        assert got.kind == "local"
        assert (len(got.poses) == 2) is driven


def test_attractors_are_the_viewpoints_within_their_route_distance(tmp_path):
    """`strategies.attractor_poses`: off by default; on, the viewpoints within
    attractor_route_m of the car by route, nearest first, yaw wrapped to [-pi, pi); none beyond
    a short radius."""
    sc, ex, routes = _corridor_known(tmp_path, "approx-fsmi")
    views = strategies.goal_viewpoints(ex, routes)
    assert strategies.attractor_poses(ex, views) is None
    flat, poses = viewpoints(ex, routes, sc.planner.goal_spacing_m)
    np.testing.assert_array_equal(views[0], flat)
    dist = routes.dist_m.ravel()[flat]
    assert flat.size > 0 and dist.min() > 5.0  # the corridor's end, at x ~ 8 m
    for radius, expect in ((4.0, 0), (dist.max() + 1.0, min(flat.size, 128))):
        planner = dataclasses.replace(sc.planner, attractor_bias=0.2, attractor_route_m=radius)
        ex.scenario = dataclasses.replace(sc, planner=planner)
        assert strategies.attractor_poses(ex, None) is None
        got = strategies.attractor_poses(ex, views)
        assert got is not None and len(got) == expect
        if expect:
            index = {tuple(np.round(p[:2], 9)): i for i, p in enumerate(poses)}
            order = [index[tuple(np.round(p[:2], 9))] for p in got]  # each is a viewpoint
            assert np.all(np.diff(dist[order]) >= 0)  # nearest first
            assert np.all((-math.pi <= got[:, 2]) & (got[:, 2] < math.pi))
    np.testing.assert_array_equal(views[1], poses)  # the views were not written to


@pytest.mark.parametrize("kind", ["mi", "frontier"])
@pytest.mark.parametrize("bias", [0.0, 0.2])
def test_a_replan_routes_once_and_attracts_to_its_own_viewpoints(tmp_path, monkeypatch, kind,
                                                                  bias):
    """One replan makes the routes and the goal viewpoints at most once, with the attractors on
    too (they are made before the growth and reused by the goal choice after it), and the tree
    is attracted to exactly `attractor_poses` of them."""
    sc, ex, _ = _corridor_known(tmp_path, "approx-fsmi" if kind == "mi" else "frontier")
    ex.scenario = dataclasses.replace(
        sc, planner=dataclasses.replace(sc.planner, attractor_bias=bias, attractor_route_m=20.0)
    )
    calls = {"routes": 0, "viewpoints": 0}
    made: list = []
    seen: list = []

    def counted_routes(e):
        calls["routes"] += 1
        made.append(routes_for(e))
        return made[-1]

    def counted_views(*args):
        calls["viewpoints"] += 1
        return viewpoints(*args)

    grow = ex.grow_tree

    def spy_grow(attractors=None):
        seen.append(attractors)
        return grow(attractors)

    monkeypatch.setattr(strategies, "routes_for", counted_routes)
    monkeypatch.setattr(strategies, "viewpoints", counted_views)
    monkeypatch.setattr(ex, "grow_tree", spy_grow)
    strategy = strategies.TreeMI() if kind == "mi" else strategies.TreeFrontier()
    strategy.plan(ex)
    assert calls["routes"] <= 1 and calls["viewpoints"] <= 1 and len(seen) == 1
    if kind == "mi":
        assert calls["routes"] == 1  # every branch of the MI rule weighs a global goal
    if bias == 0.0:
        assert seen[0] is None
    else:
        assert calls["routes"] == 1
        want = strategies.attractor_poses(ex, strategies.goal_viewpoints(ex, made[0]))
        assert want is not None and len(want) > 0
        np.testing.assert_array_equal(seen[0], want)


def test_a_goal_chosen_from_given_views_is_the_goal_chosen_without(tmp_path):
    """`GlobalReach.choose` on views made beforehand chooses what it chooses making them."""
    _, ex, routes = _corridor_known(tmp_path, "approx-fsmi")
    for by_mi in (True, False):
        a = GlobalReach().choose(ex, routes, by_mi, track=False)
        b = GlobalReach().choose(
            ex, routes, by_mi, track=False, views=strategies.goal_viewpoints(ex, routes)
        )
        assert a is not None and b is not None
        assert (a.flat, a.dist_m, a.rate) == (b.flat, b.dist_m, b.rate)
        np.testing.assert_array_equal(a.pose, b.pose)
