"""`planner.tour`: the MI rule visits global-goal regions in the order of the shortest open tour
(`explore.strategies.GlobalReach.choose_tour`, `TreeMI._plan_tour`), on small worlds written
inside the tests; the tour itself is checked in `tests/test_tour.py`."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from carexplore.explore import strategies
from carexplore.explore.loop import Explorer
from carexplore.mapping.frame import GridFrame
from carexplore.plan.routes import GridRoutes, body_center_offset_m, open_distances
from tests import naive
from tests.test_reach import TWO_ROOMS, _corridor_known, _mark_known, _scenario


def _with_tour(sc, **planner):
    return dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, tour=True, **planner))


def test_open_distances_cross_unseen_cells_at_their_cost_or_not_at_all():
    """A 4 m strip 0.6 m wide at 5 cm cells, its middle metre unseen: over known cells two places
    3.45 m apart along it are not connected; through the unseen metre at cost 1 they are
    3.45 m apart, at cost 3 the steps into, through and out of it weigh 3x: 3.45 + 2 x (1.0 +
    0.05) m (the step out of the last unseen cell counts too)."""
    ny, nx = 12, 80
    known = np.ones((ny, nx), bool)
    unknown = np.zeros((ny, nx), bool)
    known[:, 30:50] = False
    unknown[:, 30:50] = True
    frame = GridFrame.of(known, np.zeros(2), 0.05)
    a, b = 6 * nx + 5, 6 * nx + 74  # (0.275, 0.325) and (3.725, 0.325)
    d0 = open_distances(known, unknown, frame, 0.1, np.array([a, b]), 0.0)
    assert d0[0, 0] == 0.0 and np.isinf(d0[0, 1])
    d1 = open_distances(known, unknown, frame, 0.1, np.array([a, b]), 1.0)
    assert d1[0, 1] == pytest.approx(3.45) and d1[1, 0] == pytest.approx(3.45)
    d3 = open_distances(known, unknown, frame, 0.1, np.array([a, b]), 3.0)
    assert d3[0, 1] == pytest.approx(3.45 + 2 * 1.05)
    # the known-free cells alone: as GridRoutes would route there
    known[:, 30:50] = True
    routes = GridRoutes(known, frame, 0.1, frame.flat_to_world(np.array([a]))[0])
    assert open_distances(known, ~known, frame, 0.1, np.array([a, b]), 0.0)[0, 1] == (
        pytest.approx(routes.dist_m.ravel()[b])
    )


@pytest.mark.parametrize("unknown_cost", [0.0, 1.0])
def test_the_tour_goal_is_the_first_region_of_the_shortest_tour(
    tmp_path, monkeypatch, unknown_cost
):
    """On TWO_ROOMS with the left room and corridor known to x = 8 m and a strip of the near room
    unseen, the goal `choose_tour` pursues is the best viewpoint of the region that the cheapest
    of every visiting order (`tests/naive.py`) visits first, with the car's legs by known route
    and the others by `open_distances`; and a current goal whose tour is as short stays."""
    sc, ex, routes = _corridor_known(tmp_path, "approx-fsmi")
    ex.scenario = sc = _with_tour(sc, tour_unknown_cost=unknown_cost)
    c = ex.frame.centers()
    ex.grid.logodds[(c[..., 0] < 1.0) & (c[..., 1] > 2.5)] = 0.0  # a second frontier, behind
    routes = strategies.routes_for(ex)
    seen = {}
    real = strategies.open_distances

    def spy(known, unknown, frame, radius_m, flat, cost):
        seen["flat"] = np.array(flat)
        seen["between"] = real(known, unknown, frame, radius_m, flat, cost)
        assert cost == unknown_cost
        return seen["between"]

    monkeypatch.setattr(strategies, "open_distances", spy)
    reach = strategies.GlobalReach()
    goal = reach.choose_tour(ex, routes)
    assert goal is not None and reach.goal is goal
    places = seen["flat"]
    assert len(places) >= 2  # the corridor's end and the strip behind
    regions = strategies.GlobalReach._region_ids(ex, places)
    assert len(set(regions.tolist())) == len(places)  # one viewpoint per region
    c0 = routes.dist_m.ravel()[places]
    best, by_first = naive.exact_open_tour(c0, seen["between"])
    k = list(places).index(goal.flat)
    assert by_first[k] == pytest.approx(best)
    assert goal.dist_m == pytest.approx(c0[k])
    # the goal's region holds the most one-scan MI among its viewpoints
    flat, poses = strategies.viewpoints(ex, routes, sc.planner.goal_spacing_m)
    _, gain = strategies._scan_gains(ex, poses, routes.dist_m.ravel()[flat])
    mine = strategies.GlobalReach._region_ids(ex, flat) == regions[k]
    assert gain[list(flat).index(goal.flat)] == pytest.approx(gain[mine].max())
    # asked again from the same place, the goal stays
    assert reach.choose_tour(ex, routes).flat == goal.flat


def test_local_paths_keep_to_the_tour_goal_or_bring_the_car_nearer(tmp_path, monkeypatch):
    """`TreeMI._plan_tour` scores the tree as §VI.C does but drives no vertex that ends (body
    centre) farther than `tour_bin_m` from the goal by route and no nearer to it than the car:
    the scores it hands `choose_vertex` are zero exactly there."""
    sc, ex, _ = _corridor_known(tmp_path, "approx-fsmi")
    ex.scenario = sc = _with_tour(sc, tour_bin_m=1.0)
    got = {}
    real = ex.choose_vertex

    def spy(tree, path_mi):
        got["tree"], got["mi"] = tree, np.array(path_mi)
        return real(tree, path_mi)

    monkeypatch.setattr(ex, "choose_vertex", spy)
    strategy = ex.strategy
    d = strategy.plan(ex)
    goal = strategy.reach.goal
    assert goal is not None and d.poses is not None
    tree, mi = got["tree"], got["mi"]
    routes = strategies.routes_for(ex)
    to_goal = routes.distances_from(goal.flat).ravel()
    off = body_center_offset_m(sc.robot)
    centre = tree.poses[:, :2] + off * np.column_stack(
        [np.cos(tree.poses[:, 2]), np.sin(tree.poses[:, 2])]
    )
    dv = to_goal[ex.frame.flat_of_xy(centre[:, 0], centre[:, 1])]
    barred = ~((dv <= 1.0) | (dv <= dv[0] - strategies._PROGRESS_M))
    assert barred[1:].any() and (~barred[1:]).any()  # both kinds are in the tree
    assert np.all(mi[barred] == 0.0)
    full = ex.score(tree)
    assert np.allclose(mi[~barred], full[~barred])


@pytest.mark.parametrize("unknown_cost", [0.0, 1.0])
def test_two_rooms_end_to_end_with_the_tour(tmp_path, unknown_cost):
    """TWO_ROOMS from the near room, the tour on: both rooms known, no contact, "explored"."""
    sc = _with_tour(_scenario(tmp_path, TWO_ROOMS, "two_rooms"), tour_unknown_cost=unknown_cost)
    ex = Explorer(sc, "approx-fsmi", 0)
    ex.start()
    _mark_known(ex, ex.frame.centers()[..., 0] < 3.5)  # the near room: the rest lies beyond
    while not ex.done:
        ex.step()
    s = ex.summary()
    assert s["collisions"] == 0
    assert s["explored_fraction"] >= 0.95
    assert s["stop_reason"] == "explored"
    far = ex.truth_free & (ex.frame.centers()[..., 0] > 9.6)
    assert (ex.grid.free_mask() & far).sum() >= 0.9 * far.sum()
    assert math.isfinite(s["t95_s"])


def test_with_tour_min_gain_one_only_the_richest_region_is_on_the_tour(tmp_path, monkeypatch):
    """`planner.tour_min_gain` = 1: the tour holds the region whose best viewpoint has the most
    one-scan MI, alone, and the goal is that viewpoint."""
    sc, ex, routes = _corridor_known(tmp_path, "approx-fsmi")
    ex.scenario = sc = _with_tour(sc, tour_min_gain=1.0)
    c = ex.frame.centers()
    ex.grid.logodds[(c[..., 0] < 1.0) & (c[..., 1] > 2.5)] = 0.0  # a second frontier, behind
    routes = strategies.routes_for(ex)
    seen = {}
    real = strategies.exact_open_tour

    def spy(c0, between):
        seen["n"] = len(c0)
        return real(c0, between)

    monkeypatch.setattr(strategies, "exact_open_tour", spy)
    goal = strategies.GlobalReach().choose_tour(ex, routes)
    flat, poses = strategies.viewpoints(ex, routes, sc.planner.goal_spacing_m)
    _, gain = strategies._scan_gains(ex, poses, routes.dist_m.ravel()[flat])
    assert seen["n"] == 1
    assert gain[list(flat).index(goal.flat)] == pytest.approx(gain.max())
