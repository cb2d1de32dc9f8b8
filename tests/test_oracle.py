"""`carexplore.bench.oracle`: the drive a robot that knew the map would need (worlds built here)."""

from __future__ import annotations

import itertools
import json
import math
import textwrap

import numpy as np
import pytest

from carexplore.bench import main as bench_main
from carexplore.bench.oracle import (
    COLUMNS,
    greedy_cover,
    open_tour,
    oracle_tour,
    prune_tour,
    visible_cells,
)
from carexplore.mapping.frame import GridFrame
from tests.test_reach import TWO_ROOMS, _scenario

# A straight corridor 12 m x 1.4 m, the car at its west end facing east.
CORRIDOR = """
name = "straight"
duration_s = 60.0
[world]
bounds_m = [-0.25, -0.25, 12.25, 1.65]
[[world.walls]]
polyline = [[0.0, 0.0], [12.0, 0.0], [12.0, 1.4], [0.0, 1.4], [0.0, 0.0]]
[start]
x = 0.6
y = 0.7
yaw_deg = 0.0
[robot]
kind = "car"
"""

# Two 1.6 m arms 10 m long, joined at the east end only (a wall from x = 0 to 8.5 m between
# them): the upper arm's west end is 1.6 m from the start across the wall, 17 m by route.
U_TURN = """
name = "u_turn"
duration_s = 60.0
[world]
bounds_m = [-0.25, -0.25, 10.25, 3.45]
[[world.walls]]
polyline = [[0.0, 0.0], [10.0, 0.0], [10.0, 3.2], [0.0, 3.2], [0.0, 0.0]]
[[world.walls]]
polyline = [[0.0, 1.6], [8.5, 1.6]]
[start]
x = 0.5
y = 0.8
yaw_deg = 0.0
[robot]
kind = "car"
"""

# Two 3 m rooms through a 0.55 m door: the car (0.3 m wide, 0.05 m margins) fits it with 7.5 cm
# to spare on each side, which the explorers' route rule on the rasterised truth would not grant.
NARROW_DOOR = """
name = "narrow_door"
duration_s = 60.0
[world]
bounds_m = [-0.25, -0.25, 6.35, 3.25]
[[world.walls]]
polyline = [[0.0, 0.0], [6.1, 0.0], [6.1, 3.0], [0.0, 3.0], [0.0, 0.0]]
[[world.walls]]
polyline = [[3.05, 0.0], [3.05, 1.2]]
[[world.walls]]
polyline = [[3.05, 1.75], [3.05, 3.0]]
[start]
x = 1.0
y = 1.5
yaw_deg = 0.0
[robot]
kind = "car"
"""


def _length(d: np.ndarray, order: list[int]) -> float:
    return float(sum(d[a, b] for a, b in zip(order[:-1], order[1:], strict=True)))


def test_open_tour_visits_collinear_points_in_order():
    x = np.array([0.0, 5.0, 1.0, 3.0, 2.0, 4.0])
    d = np.abs(x[:, None] - x[None, :])
    order = open_tour(d)
    assert order[0] == 0 and sorted(order) == list(range(6))
    assert _length(d, order) == pytest.approx(5.0)


def test_open_tour_is_two_opt_optimal_and_near_the_brute_force_optimum():
    rng = np.random.default_rng(4)
    for _ in range(5):
        p = rng.uniform(0, 10, size=(8, 2))
        d = np.hypot(*(p[:, None, :] - p[None, :, :]).transpose(2, 0, 1))
        order = open_tour(d)
        assert order[0] == 0 and sorted(order) == list(range(8))
        length = _length(d, order)
        # no segment reversal shortens it (what 2-opt stops at)
        for i in range(1, 7):
            for j in range(i + 1, 8):
                alt = order[:i] + order[i : j + 1][::-1] + order[j + 1 :]
                assert _length(d, alt) >= length - 1e-9
        best = min(_length(d, [0, *perm]) for perm in itertools.permutations(range(1, 8)))
        assert best <= length <= 1.25 * best


def test_greedy_cover_takes_the_largest_new_set_first_and_stops_at_the_target():
    sets = [np.array([0, 1]), np.array([0, 1, 2, 3]), np.array([4]), np.array([3, 4, 5])]
    chosen, covered = greedy_cover(sets, 6, 6)
    assert chosen == [1, 3] and covered == 6
    chosen, covered = greedy_cover(sets, 6, 4)
    assert chosen == [1] and covered == 4
    # a cell no set holds: the cover stops when nothing new can be added
    chosen, covered = greedy_cover(sets, 7, 7)
    assert covered == 6 and chosen == [1, 3]


def test_visible_cells_see_the_open_disk_and_nothing_behind_a_wall():
    res = 0.05
    seeable = np.ones((120, 160), dtype=bool)  # 8 m x 6 m, origin (0, 0)
    seeable[:, 100] = False  # a wall at x = 5.0-5.05 m, floor to ceiling
    frame = GridFrame.of(seeable, (0.0, 0.0), res)
    p = np.array([[3.0, 3.0]])
    (seen,) = visible_cells(seeable, frame, p, 1.5)
    c = frame.flat_to_world(seen)
    r = np.hypot(c[:, 0] - 3.0, c[:, 1] - 3.0)
    assert r.max() <= 1.5 + res  # nothing beyond the range (a cell's centre half a cell out)
    iy, ix = np.nonzero(seeable)
    centres = frame.cell_to_world(iy, ix)
    inner = np.hypot(centres[:, 0] - 3.0, centres[:, 1] - 3.0) <= 1.5 - 2 * res
    assert set((iy * 160 + ix)[inner]) <= set(seen.tolist())  # the open disk is all seen
    (beyond,) = visible_cells(seeable, frame, np.array([[4.5, 3.0]]), 3.0)
    assert (frame.flat_to_world(beyond)[:, 0] < 5.0).all()  # the wall hides the far side
    assert seeable.ravel()[beyond].all()


def test_the_oracle_drives_down_the_corridor_to_within_range_of_its_end(tmp_path):
    sc = _scenario(tmp_path, CORRIDOR, "straight")
    t = oracle_tour(sc, cover=1.0)
    assert t.covered == pytest.approx(1.0, abs=0.01)
    centre_x = 0.6 + 0.5 * sc.robot.length_m - sc.robot.rear_overhang_m
    far = 12.0 - 0.05  # the last floor cells' centres lie within a cell of the east wall
    # to see the east end it must come within range of it; no farther than the corridor's end
    assert t.tour_m >= far - sc.sensor.range_m - centre_x - 0.1
    assert t.tour_m <= far - centre_x + 0.5
    # a route along a straight corridor is as long as the straight line between its ends
    assert t.viewpoints_xy[:, 0].max() >= far - sc.sensor.range_m - 0.1


def test_the_oracle_enters_the_far_room_and_covers_the_target(tmp_path):
    sc = _scenario(tmp_path, TWO_ROOMS, "two_rooms")
    t = oracle_tour(sc, cover=0.95)
    assert t.covered >= 0.95
    assert (t.viewpoints_xy[:, 0] > 9.5).any()  # inside the far room
    # the legs are route distances: no shorter than the straight lines between their ends
    pts = np.vstack([[1.0 + 0.5 * sc.robot.length_m - sc.robot.rear_overhang_m, 1.75],
                     t.viewpoints_xy])
    straight = np.hypot(*np.diff(pts, axis=0).T)
    assert (t.legs_m >= straight - 0.1).all()
    assert t.tour_m == pytest.approx(t.legs_m.sum())
    # a lower fraction needs no longer a drive
    assert oracle_tour(sc, cover=0.5).tour_m <= t.tour_m + 1e-9


def test_the_tour_is_measured_along_routes_not_across_walls(tmp_path):
    sc = _scenario(tmp_path, U_TURN, "u_turn")
    t = oracle_tour(sc, cover=1.0)
    centre_x = 0.5 + 0.5 * sc.robot.length_m - sc.robot.rear_overhang_m
    # the upper arm's west end is seen only from x <= range in that arm, reached round x = 8.5 m
    r = sc.sensor.range_m
    assert t.tour_m >= (8.5 - centre_x) + (8.5 - r) - 0.2
    upper = t.viewpoints_xy[:, 1] > 1.6
    assert upper.any() and t.viewpoints_xy[upper, 0].min() <= r + 0.05


def test_the_oracle_passes_a_door_the_car_fits(tmp_path):
    sc = _scenario(tmp_path, NARROW_DOOR, "narrow_door")
    t = oracle_tour(sc, cover=0.95)
    assert t.covered >= 0.95
    assert (t.viewpoints_xy[:, 0] > 3.3).any()


def test_the_coverage_along_the_tour_rises_to_its_distances(tmp_path):
    sc = _scenario(tmp_path, TWO_ROOMS, "two_rooms")
    t = oracle_tour(sc, cover=0.95)
    along, at = t.covered_along, t.along_m
    assert (np.diff(along) >= 0).all() and (np.diff(at) > 0).all()
    assert t.start_covered < along[0] and t.covered == along[-1] >= 0.95
    # every viewpoint is a view, at the tour's distance when it is reached
    assert set(np.round(np.cumsum(t.legs_m), 9)) <= set(np.round(at, 9))
    assert at[-1] == pytest.approx(t.tour_m)
    # views on the way: no two more than the spacing (0.5 m) and a cell's diagonal apart
    assert np.diff(np.concatenate([[0.0], at])).max() <= 0.5 + 0.071
    d50, d90, d95 = (t.distance_to(f) for f in (0.5, 0.9, 0.95))
    assert d50 <= d90 <= d95 <= t.tour_m
    k = int(np.flatnonzero(along >= 0.9)[0])
    assert d90 == at[k] and (k == 0 or along[k - 1] < 0.9)
    assert t.distance_to(t.start_covered) == 0.0


def test_pruning_drops_a_viewpoint_the_others_make_redundant():
    # five nodes on a line; node 2's cells are all seen by nodes 1 and 3 as well
    x = np.array([0.0, 1.0, 2.0, 3.0, 10.0])
    d = np.abs(x[:, None] - x[None, :])
    views = [np.array([0]), np.array([1, 2]), np.array([2, 3]), np.array([3, 4]), np.array([5])]
    order = open_tour(d)
    assert order == [0, 1, 2, 3, 4]
    assert prune_tour(d, order, views, 6, 6) == [0, 1, 3, 4]
    # a lower target lets the far node go too (it saves the most)
    assert prune_tour(d, order, views, 6, 5) == [0, 1, 3]
    assert prune_tour(d, order, views, 6, 7) == order  # nothing can go
    # what the legs see counts: the drive 1 -> 3 passes cell 5's view, so node 4 can go as well
    def on_way(a, b):
        return np.array([5]) if {a, b} == {1, 3} else np.empty(0, np.int64)

    assert prune_tour(d, order, views, 6, 6, on_way) == [0, 1, 3]


def test_a_start_that_sees_enough_needs_no_drive(tmp_path):
    room = CORRIDOR.replace("12.0", "2.5").replace("12.25", "2.75")  # a 2.5 m x 1.4 m room
    t = oracle_tour(_scenario(tmp_path, room, "cell"), cover=0.9)
    assert len(t.legs_m) == 0 and t.tour_m == 0.0
    assert t.covered == t.start_covered >= 0.9 and t.distance_to(0.9) == 0.0


def test_the_cli_writes_its_table_and_refuses_a_bad_cover(tmp_path, capsys):
    world = tmp_path / "two_rooms.toml"
    world.write_text(textwrap.dedent(TWO_ROOMS))
    out = tmp_path / "bad"
    with pytest.raises(SystemExit) as e:
        bench_main(["oracle", "--worlds", str(world), "--cover", "1.5", "--out", str(out)])
    assert e.value.code == 2 and not out.exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--cover" in err[0]
    out = tmp_path / "good"
    assert bench_main(["oracle", "--worlds", str(world), "--out", str(out)]) == 0
    rows = json.loads((out / "oracle.json").read_text())
    assert [r["world"] for r in rows] == ["two_rooms"]
    r = rows[0]
    assert r["covered"] >= 0.95 and r["tour_m"] > 0
    assert 0 < r["d90_m"] <= r["d95_m"] <= r["tour_m"]
    assert r["tour_s_at_max_speed"] == pytest.approx(r["tour_m"] / r["max_speed_mps"], abs=0.1)
    assert r["budget_s"] == 180 and math.isclose(r["cover"], 0.95)
    assert (out / "oracle.csv").read_text().splitlines()[0] == ",".join(COLUMNS)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--worlds", "nope"], "unknown scenario 'nope'"),
        (["--worlds", "lab,lab"], "--worlds names lab twice"),
        (["--cover", "0"], "--cover must be a fraction"),
        (["--spacing", "0"], "--spacing must be a positive length"),
        (["--spacing", "nan"], "--spacing must be a positive length"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(capsys, tmp_path, argv, needle):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as e:
        bench_main(["oracle", *argv, "--out", str(out)])
    assert e.value.code == 2 and not out.exists()
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and needle in err and "Traceback" not in err
