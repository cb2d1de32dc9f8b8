"""The exploration loop: invariants of short seeded runs (no timing is asserted)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from carexplore.errors import UserError
from carexplore.explore.ground import GroundExplorer
from carexplore.explore.loop import Explorer, choose_vertex, score_tree, score_tree_staged
from carexplore.plan.tree import StarTree
from carexplore.sim.scenario import load_scenario


def _short_lab(node_limit: int = 80):
    sc = load_scenario("lab")
    return dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, node_limit=node_limit))


class _Sink:
    """Counts what the loop logs, and checks the shapes it hands over."""

    def __init__(self) -> None:
        self.calls: dict[str, int] = {}

    def __getattr__(self, name: str):
        def log(*args, **kwargs):
            self.calls[name] = self.calls.get(name, 0) + 1

        return log


def _run(explorer: Explorer) -> Explorer:
    while not explorer.done:
        explorer.step()
    return explorer


def test_car_run_scans_plans_and_never_touches_a_wall():
    sink = _Sink()
    ex = Explorer(_short_lab(), "approx-fsmi", 1, duration_s=12.0, sink=sink)
    _run(ex)
    s = ex.summary()
    assert s["stop_reason"] == "time budget reached"
    assert s["sim_time_s"] == pytest.approx(12.0, abs=0.1)
    assert s["collisions"] == 0
    assert s["replans"] >= 1 and s["path_length_m"] > 0.5
    # Entropy falls as the car maps the room; the explored fraction is a fraction.
    assert s["entropy_final"] < s["entropy_initial"]
    assert 0.0 < s["explored_fraction"] <= 1.0
    # ... of the free area 4-connected to the start, the area budget's reference
    from carexplore.sim.scenario import reachable_area_m2

    assert s["reachable_free_m2"] == pytest.approx(reachable_area_m2(ex.scenario), abs=1e-4)
    assert s["mi_us_per_location"]["approx-fsmi"] > 0
    for name in ("log_walls", "log_map", "log_car", "log_lidar", "log_tree", "log_path"):
        assert sink.calls.get(name, 0) >= 1, name
    # The car's final pose is collision-free in the true world.
    assert not ex.world.collides(ex.world.pose)


def test_same_seed_same_trajectory():
    a = _run(Explorer(_short_lab(), "approx-fsmi", 7, duration_s=6.0))
    b = _run(Explorer(_short_lab(), "approx-fsmi", 7, duration_s=6.0))
    assert a.summary()["final_pose"] == b.summary()["final_pose"]
    assert a.path_length_m == b.path_length_m


def test_time_methods_score_the_same_trees():
    ex = _run(
        Explorer(
            _short_lab(),
            "approx-fsmi",
            2,
            duration_s=3.0,
            time_methods=("uniform-fsmi", "approx-csqmi"),
        )
    )
    per_loc, per_beam = ex.mi_means()
    assert set(per_loc) == {"approx-fsmi", "uniform-fsmi", "approx-csqmi"}
    # Same poses and beams for every method: the location counts agree.
    assert len({ex._mi_locations[m] for m in per_loc}) == 1
    assert all(v > 0 for v in per_beam.values())


def test_frontier_run_moves_without_collisions():
    ex = _run(Explorer(_short_lab(), "frontier", 3, duration_s=10.0))
    s = ex.summary()
    assert s["collisions"] == 0
    assert s["path_length_m"] > 0.3
    assert s["mi_us_per_location"] == {}


def test_path_mi_is_nonnegative_and_grows_along_paths():
    ex = Explorer(_short_lab(), "approx-fsmi", 4, duration_s=1.0)
    ex.start()
    g = ex.grid
    tree = ex.planner.grow(g.free_mask(), g.origin_xy_m, g.resolution_m, ex.world.pose, seed=5)
    for method in ("approx-fsmi", "fsmi", "uniform-fsmi", "approx-csqmi", "csqmi"):
        sc = score_tree(tree, g, ex.scenario, method)
        assert np.all(sc.path_mi >= 0)
        child = np.arange(1, len(tree.poses))
        assert np.all(sc.path_mi[child] >= sc.path_mi[tree.parent[child]] - 1e-12)
        v, rate = choose_vertex(tree, sc.path_mi, ex.scenario.planner.min_path_m)
        ok = tree.cost_m >= ex.scenario.planner.min_path_m
        assert rate == pytest.approx(np.max(sc.path_mi[ok] / tree.cost_m[ok]))


def test_star_tree_scores_each_candidate_alone():
    ex = Explorer(_short_lab(), "approx-fsmi", 4, duration_s=1.0)
    ex.start()
    pose = ex.world.pose.copy()
    cands = np.array([pose, pose + [0.3, 0.0, 0.0]])
    sc = ex.scenario
    one = score_tree(StarTree.build(pose, cands[:1], np.ones(1)), ex.grid, sc, "approx-fsmi")
    two = score_tree(StarTree.build(pose, cands, np.ones(2)), ex.grid, sc, "approx-fsmi")
    # The first candidate's score does not depend on the other candidate (siblings are independent).
    assert two.path_mi[1] == pytest.approx(one.path_mi[1], rel=1e-12)
    assert two.path_mi[0] == 0.0


def test_ground_robot_explores_synthetic18_briefly():
    sc = load_scenario("synthetic18")
    ex = _run(GroundExplorer(sc, "approx-fsmi", 0, duration_s=8.0))
    s = ex.summary()
    assert s["collisions"] == 0
    assert s["path_length_m"] > 0.5
    assert s["entropy_final"] < s["entropy_initial"]


def test_bad_method_and_duration_are_user_errors():
    with pytest.raises(UserError, match="unknown method 'fsmi2'"):
        Explorer(_short_lab(), "fsmi2", 0)
    with pytest.raises(UserError, match="duration"):
        Explorer(_short_lab(), "fsmi", 0, duration_s=-1.0)
    with pytest.raises(UserError, match="frontier"):
        Explorer(_short_lab(), "fsmi", 0, time_methods=("frontier",))


def test_fused_scoring_equals_the_staged_pipeline():
    ex = Explorer(_short_lab(), "approx-fsmi", 6, duration_s=1.0)
    ex.start()
    g = ex.grid
    tree = ex.planner.grow(g.free_mask(), g.origin_xy_m, g.resolution_m, ex.world.pose, seed=9)
    for method in ("approx-fsmi", "fsmi", "uniform-fsmi", "approx-csqmi", "csqmi"):
        fused = score_tree(tree, g, ex.scenario, method)
        staged = score_tree_staged(tree, g, ex.scenario, method)
        np.testing.assert_allclose(fused.path_mi, staged.path_mi, rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(fused.counted, staged.counted)
        assert (fused.locations, fused.beams) == (staged.locations, staged.beams)


def test_coverage_metrics_on_a_hand_made_trajectory() -> None:
    from carexplore.explore.coverage import coverage_metrics

    t = [0.0, 1.0, 2.0, 3.0, 4.0]
    d = [0.0, 0.5, 1.5, 2.0, 4.0]
    f = [0.1, 0.5, 0.9, 0.93, 0.96]
    assert coverage_metrics(t, d, f) == {"t90_s": 2.0, "d90_m": 1.5, "t95_s": 4.0, "d95_m": 4.0}
    never = coverage_metrics(t, d, [0.1] * 5)
    assert never == {"t90_s": None, "d90_m": None, "t95_s": None, "d95_m": None}


def test_reverse_metres_and_gear_changes_count_what_the_car_drove():
    """Driven straight by hand (no steering): 0.5 m forward, 0.3 m in reverse, 0.2 m forward,
    with standstills between. `reverse_m` is the reversed part of `path_length_m` (the car's
    displacement, measured on the world's poses) and `gear_changes` counts the two changes; a
    standstill is not a change."""
    ex = Explorer(_short_lab(), "frontier", 0, duration_s=30.0)
    ex.start()
    dt = ex.scenario.robot.control_dt_s
    v = 0.5  # [m/s]
    x0 = float(ex.world.pose[0])
    legs = [(+1, 0.5), (0, 0.3), (-1, 0.3), (0, 0.2), (+1, 0.2)]
    marks = [x0]
    for gear, metres in legs:
        for _ in range(round(metres / (v * dt))):
            ex._advance_time(dt, 0.0, gear * v)
        marks.append(float(ex.world.pose[0]))
    assert ex.world.collisions == 0
    driven = np.abs(np.diff(marks))
    assert driven[0] == pytest.approx(0.5, abs=0.02) and driven[2] == pytest.approx(0.3, abs=0.02)
    assert driven[1] == 0.0 and driven[3] == 0.0
    s = ex.summary()
    assert s["reverse_m"] == pytest.approx(driven[2], abs=1e-9)
    assert s["path_length_m"] == pytest.approx(driven.sum(), abs=1e-9)
    assert s["gear_changes"] == 2
