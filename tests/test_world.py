"""The world: collisions on contact, the ground-truth free mask, rasterisation against a brute-force
reference, the shipped worlds' drivability, and ROS map walls against the map's pixels."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from scipy import ndimage

from carexplore.config import RobotConfig, Scenario
from carexplore.sim.rosmap import (
    free_pixel_edge_count,
    load_ros_map,
    ros_map_walls,
    trinary_image,
)
from carexplore.sim.scenario import box_polyline, list_scenarios, load_scenario
from carexplore.sim.vehicle import PathFollower, bicycle_step
from carexplore.sim.world import World, car_outline, grid_shape, rasterize_segments

MAPS = Path(__file__).resolve().parent.parent / "worlds" / "maps"


def _scenario(walls, start=(0.0, 0.0, 0.0), robot=None, bounds=(-5.0, -5.0, 5.0, 5.0), solids=()):
    return Scenario(name="t", source=Path("t.toml"), bounds_m=bounds,
                    walls=tuple(np.asarray(w, dtype=np.float64) for w in walls),
                    solids=tuple(solids), start_pose=start, robot=robot or RobotConfig())


def _seg_dist(p, q):
    """Distance between segments p and q, each (2, 2)."""
    def pt(x, a, b):
        ab = b - a
        ab2 = np.dot(ab, ab)
        t = np.clip(np.dot(x - a, ab) / ab2, 0.0, 1.0) if ab2 > 0 else 0.0
        return float(np.hypot(*(a + t * ab - x)))

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    a, b = p
    c, d = q
    if cross(a, b, c) * cross(a, b, d) < 0 and cross(c, d, a) * cross(c, d, b) < 0:
        return 0.0
    return min(pt(a, c, d), pt(b, c, d), pt(c, a, b), pt(d, a, b))


def _poly_dist(p, q):
    return min(_seg_dist(p[i:i + 2], q[j:j + 2]) for i in range(len(p) - 1)
               for j in range(len(q) - 1))


def _footprint(sc):
    x, y, th = sc.start_pose
    if sc.robot.kind != "car":
        return None
    o = car_outline(sc.robot)
    o = np.vstack([o, o[:1]])
    c, s = math.cos(th), math.sin(th)
    return o @ np.array([[c, s], [-s, c]]) + [x, y]


# --------------------------------------------------------------------------- shipped worlds

def test_the_shipped_worlds_are_there():
    assert {"lab", "synthetic18", "warehouse", "corridor", "office"} <= set(list_scenarios())


@pytest.mark.parametrize("name", list_scenarios())
def test_every_shipped_world_starts_collision_free_with_half_a_metre_of_clearance(name):
    sc = load_scenario(name)
    w = World(sc)
    assert not w.collides(np.array(sc.start_pose))
    segs = w.wall_segments()
    if sc.robot.kind == "car":
        fp = _footprint(sc)
        clearance = min(_poly_dist(fp, s) for s in segs)
    else:
        clearance = min(_seg_dist(np.array([sc.start_pose[:2]] * 2), s) for s in segs)
        clearance -= sc.robot.radius_m
    assert clearance >= 0.5
    # the start's free region is a large part of the map, not a pocket
    free = w.truth_free_mask(sc.bounds_m, sc.map.resolution_m)
    assert free.shape == grid_shape(sc.bounds_m, sc.map.resolution_m)
    x0, y0, x1, y1 = sc.bounds_m
    assert free.sum() * sc.map.resolution_m**2 > 0.6 * (x1 - x0) * (y1 - y0)


@pytest.mark.parametrize("name", ["lab", "warehouse", "corridor"])
def test_car_worlds_leave_lanes_of_at_least_1_1_m(name):
    """Any two obstacles that do not touch are >= 1.1 m apart (the car's 0.3 m width and 0.92 m
    turning radius need it; the worlds were drawn with 1.2 m lanes between wall centre lines, less
    the 0.1 m wall slabs); touching polylines (a partition on the outline) are one obstacle."""
    walls = [np.asarray(w) for w in load_scenario(name).walls]
    n = len(walls)
    dist = np.array([[_poly_dist(walls[i], walls[j]) if i != j else 0.0 for j in range(n)]
                     for i in range(n)])
    group = list(range(n))

    def root(i):
        while group[i] != i:
            i = group[i]
        return i

    for i in range(n):
        for j in range(n):
            if dist[i, j] < 1e-9:
                group[root(i)] = root(j)
    gaps = [dist[i, j] for i in range(n) for j in range(n) if root(i) != root(j)]
    assert min(gaps) >= 1.1 - 1e-9


def test_lab_is_the_papers_room():
    sc = load_scenario("lab")
    xs = np.concatenate([w[:, 0] for w in sc.walls])
    ys = np.concatenate([w[:, 1] for w in sc.walls])
    assert xs.max() - xs.min() < 8.0 and ys.max() - ys.min() < 8.0
    assert len(sc.solids) >= 3  # boxes as obstacles


# --------------------------------------------------------------------------- collisions

def test_driving_into_a_wall_stops_the_car_counts_one_collision_and_never_penetrates():
    wall_x = 2.0
    w = World(_scenario([[[wall_x, -3.0], [wall_x, 3.0]]]))
    front = RobotConfig().length_m - RobotConfig().rear_overhang_m
    moved = [w.step(0.0, 1.0, 0.05) for _ in range(100)]
    assert w.collisions == 1
    assert not all(moved) and moved[0]
    x = w.pose[0]
    assert x + front < wall_x  # never touches
    assert x + front > wall_x - 0.05 - 1e-9  # stopped within one step of the wall
    assert not w.collides(w.pose)
    # backing away clears the contact; driving in again is a second collision
    for _ in range(10):
        assert w.step(0.0, -1.0, 0.05)
    for _ in range(20):
        w.step(0.0, 1.0, 0.05)
    assert w.collisions == 2


def test_a_big_time_step_cannot_tunnel_through_a_thin_wall():
    w = World(_scenario([[[1.0, -3.0], [1.0, 3.0]]]))
    assert not w.step(0.0, 1.0, 3.0)  # 3 m in one call, across the wall at x = 1
    assert w.collisions == 1
    assert w.pose[0] + 0.44 < 1.0


def test_turning_into_a_wall_is_caught_by_the_body_box():
    # A wall beside the car: steering toward it at full lock swings the front corner into it.
    w = World(_scenario([[[-3.0, 0.5], [3.0, 0.5]]]))
    for _ in range(60):
        w.step(0.34, 1.0, 0.05)
    assert w.collisions == 1
    corners = car_outline(RobotConfig())
    c, s = math.cos(w.pose[2]), math.sin(w.pose[2])
    world_corners = corners @ np.array([[c, s], [-s, c]]) + w.pose[:2]
    assert world_corners[:, 1].max() < 0.5


def test_ground_robot_stops_at_a_wall_but_can_still_turn():
    robot = RobotConfig(kind="ground", radius_m=0.2)
    w = World(_scenario([[[1.0, -3.0], [1.0, 3.0]]], robot=robot))
    for _ in range(40):
        w.step(0.0, 1.0, 0.05)
    assert w.collisions == 1 and 0.75 <= w.pose[0] < 0.8
    yaw = w.pose[2]
    w.step(1.0, 1.0, 0.05)  # blocked, but turns in place
    assert w.pose[2] == pytest.approx(yaw + 0.05)
    w.set_pose(np.array([w.pose[0], w.pose[1], math.pi]))
    assert w.step(0.0, 1.0, 0.05)  # facing away it drives again


def test_collides_touching_inside_a_solid_and_out_of_bounds():
    box = box_polyline((2.0, 0.0), (3.0, 3.0))
    w = World(_scenario([box], solids=[0]))
    assert not w.collides(np.array([-1.0, 0.0, 0.0]))
    assert w.collides(np.array([0.2, 0.0, 0.0]))  # the front overlaps the box's edge
    assert w.collides(np.array([2.0, 0.0, 0.3]))  # wholly inside the solid box
    assert w.collides(np.array([-4.9, 0.0, 0.0]))  # the rear leaves the bounds
    # a closed polyline that is not solid (a room) is only its outline
    room = World(_scenario([box], solids=[]))
    assert not room.collides(np.array([2.0, 0.0, 0.3]))


def test_sensor_pose_composes_the_mount():
    sc = _scenario([[[4.0, -1.0], [4.0, 1.0]]], start=(1.0, 2.0, math.pi / 2))
    w = World(sc)
    assert np.allclose(w.sensor_pose(), [1.0, 2.0 + sc.sensor.mount_x_m, math.pi / 2])


def test_set_pose_and_pose_is_a_copy():
    w = World(_scenario([[[4.0, -1.0], [4.0, 1.0]]]))
    w.set_pose(np.array([0.5, -0.5, 3 * math.pi]))
    p = w.pose
    p[0] = 99.0
    assert np.allclose(w.pose, [0.5, -0.5, -math.pi])
    assert tuple(w.body.position) == pytest.approx((0.5, -0.5))
    with pytest.raises(ValueError, match="pose"):
        w.set_pose(np.array([0.0, np.nan, 0.0]))


# --------------------------------------------------------------------------- ground truth

def _naive_raster(segs, bounds, res):
    """Reference: a cell is blocked if an end of the segment lies in its closed square or the
    segment comes within 1e-10 m of one of the square's sides."""
    ny, nx = grid_shape(bounds, res)
    out = np.zeros((ny, nx), dtype=bool)
    x0, y0 = bounds[0], bounds[1]
    for (a, b) in segs:
        for iy in range(ny):
            for ix in range(nx):
                lo = np.array([x0 + ix * res, y0 + iy * res])
                hi = lo + res
                sq = np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]], lo])
                inside = np.all((a >= lo) & (a <= hi)) or np.all((b >= lo) & (b <= hi))
                if inside or any(_seg_dist(np.array([a, b]), sq[k:k + 2]) <= 1e-10
                                 for k in range(4)):
                    out[iy, ix] = True
    return out


def test_rasterize_matches_a_brute_force_reference():
    rng = np.random.default_rng(5)
    bounds = (0.0, 0.0, 2.0, 1.5)
    segs = rng.uniform([-0.2, -0.2], [2.2, 1.7], size=(12, 2, 2))
    segs = np.concatenate([segs, [[[0.3, 0.2], [1.7, 0.2]], [[0.5, 0.1], [0.5, 1.3]]]])
    got = rasterize_segments(segs, bounds, 0.1)
    assert np.array_equal(got, _naive_raster(segs, bounds, 0.1))


def test_truth_free_mask_of_a_box_room_counts_its_cells():
    # Room [0, 4] x [0, 3] on a 0.1 m grid over [-1, 5] x [-1, 4]; walls on cell boundaries
    # block the cells on both sides, so the free cells are the 38 x 28 inner ones, minus the
    # 6 x 6 cells of a 0.5 m box over [1.85, 2.35] x [1.35, 1.85] (its sides lie inside cells).
    room = np.array([[0, 0], [4, 0], [4, 3], [0, 3], [0, 0]], dtype=float)
    box = box_polyline((2.1, 1.6), (0.5, 0.5))
    w = World(_scenario([room, box], start=(0.5, 0.5, 0.0), solids=[1], bounds=(-1, -1, 5, 4)))
    m = w.truth_free_mask((-1.0, -1.0, 5.0, 4.0), 0.1)
    assert m.shape == (50, 60)
    assert m.sum() == 38 * 28 - 6 * 6
    assert not m[:10].any() and not m[:, :10].any()  # outside the room
    assert m[12, 12] and not m[25, 30]  # inside the room; inside the box


def test_truth_free_mask_does_not_leak_through_a_diagonal_wall():
    # A closed diamond: the cells inside are reachable from its centre only.
    d = np.array([[0, -1.5], [1.5, 0], [0, 1.5], [-1.5, 0], [0, -1.5]], dtype=float)
    w = World(_scenario([d], start=(0.0, 0.0, 0.0), robot=RobotConfig(kind="ground", radius_m=0.1)))
    m = w.truth_free_mask((-2.0, -2.0, 2.0, 2.0), 0.05)
    ny, nx = m.shape
    yc = -2.0 + (np.arange(ny) + 0.5) * 0.05
    xc = -2.0 + (np.arange(nx) + 0.5) * 0.05
    X, Y = np.meshgrid(xc, yc)
    inside = np.abs(X) + np.abs(Y) < 1.5
    assert not (m & ~inside).any()  # nothing outside the diamond
    assert m.sum() > 0.9 * (inside.sum() - 4 * 1.5 / 0.05 * 2)  # most inner cells, bar the rim


def test_truth_free_mask_joins_rooms_through_a_door_only():
    walls = [[[0, 0], [6, 0], [6, 3], [0, 3], [0, 0]], [[3, 0], [3, 1.0]], [[3, 2.0], [3, 3]]]
    sc = _scenario(walls, start=(1.0, 1.5, 0.0), bounds=(0, 0, 6, 3))
    m = World(sc).truth_free_mask((0.0, 0.0, 6.0, 3.0), 0.1)
    assert m[15, 10] and m[15, 50]  # both rooms
    closed = _scenario([*walls, [[3, 1.0], [3, 2.0]]], start=(1.0, 1.5, 0.0), bounds=(0, 0, 6, 3))
    m2 = World(closed).truth_free_mask((0.0, 0.0, 6.0, 3.0), 0.1)
    assert m2[15, 10] and not m2[:, 31:].any()


# --------------------------------------------------------------------------- ROS maps

def _check_walls_on_pixel_edges(ros):
    """Every wall segment lies on pixel edges with a free pixel on exactly one side along its
    whole length, and the walls' total length is that of all free/non-free pixel edges."""
    segs = np.array(ros_map_walls(ros))
    res = ros.resolution_m
    x0, y0 = ros.origin_xy_m
    fp = np.pad(ros.floor, 1, constant_values=False)

    def free_at(x, y):
        return fp[int(math.floor((y - y0) / res)) + 1, int(math.floor((x - x0) / res)) + 1]

    total = 0.0
    for a, b in segs:
        length = float(np.hypot(*(b - a)))
        total += length
        d = (b - a) / length
        normal = np.array([-d[1], d[0]])
        for k in range(round(length / res)):
            mid = a + (k + 0.5) * res * d
            assert free_at(*(mid + 0.5 * res * normal)) != free_at(*(mid - 0.5 * res * normal))
    assert total == pytest.approx(free_pixel_edge_count(ros.floor) * res)
    return segs


def test_ros_map_walls_match_the_occupied_pixels():
    ros = load_ros_map(MAPS / "office.yaml")
    assert ros.free.shape == (120, 160) and ros.resolution_m == 0.05
    assert ros.bounds_m == (-1.0, -0.5, 7.0, 5.5)
    segs = _check_walls_on_pixel_edges(ros)
    assert len(segs) < 200  # merged runs, not one segment per pixel edge
    # the pixel at the pillar's centre (world (1.0, 2.5)) is occupied, the start's is free
    assert ros.occupied[60, 40] and ros.free[20, 20]


def test_ros_map_scenario_loads_its_walls_and_start(tmp_path):
    sc = load_scenario("office")
    ros = load_ros_map(MAPS / "office.yaml")
    assert len(sc.walls) == len(ros_map_walls(ros))
    assert sc.bounds_m == ros.bounds_m
    # a yaml passed directly: default car, start at the free pixel of most clearance
    direct = load_scenario(MAPS / "office.yaml")
    assert direct.robot.kind == "car" and direct.name == "office"
    w = World(direct)
    assert not w.collides(np.array(direct.start_pose))
    segs = w.wall_segments()
    clearance = min(_seg_dist(np.array([direct.start_pose[:2]] * 2), s) for s in segs)
    assert clearance > 1.0
    # the truth mask of the ROS world is (about) the map's free pixels reachable from the start
    m = w.truth_free_mask(ros.bounds_m, ros.resolution_m)
    assert m.shape == ros.free.shape
    assert not (m & ~ros.free).any()


def test_unknown_specks_with_only_free_neighbours_are_floor_obstacles_stay_solid(tmp_path):
    """A 1-pixel and a 2x2 unknown speck in open floor are unobserved floor: no wall around
    them, the lidar sees through them, and they count as free ground truth. Unknown pixels that
    touch an occupied one (an obstacle's interior behind a broken rim), a 3x3 unknown patch
    (0.0225 m^2, more than a speck) and a speck on the image border stay solid. The map's own
    free pixels are unchanged."""
    from carexplore.sim.rosmap import SPECK_MAX_M2, unobserved_floor, write_ros_map

    res = 0.05
    assert SPECK_MAX_M2 == pytest.approx(4 * res**2)
    img = np.full((60, 80), 254, np.uint8)  # row iy along +y
    img[[0, -1], :] = 0
    img[:, [0, -1]] = 0
    img[30, 20] = 205  # a 1-pixel speck
    img[30:32, 40:42] = 205  # a 2x2 speck
    img[10:13, 60:63] = 205  # a 3x3 unknown patch
    img[44:49, 20:25] = 0  # a pillar: occupied rim 5x5 ...
    img[45:48, 21:24] = 205  # ... unknown interior
    img[46, 20] = 254  # ... a gap in the rim (interior seen through it)
    img[50, 50], img[50, 51] = 0, 205  # unknown beside an occupied pixel
    img[0, 70] = 205  # in the border wall row, off-image on one side
    write_ros_map(tmp_path, "m", img, res, (0.0, 0.0), "test", "test")
    ros = load_ros_map(tmp_path / "m.yaml")
    floor = ros.floor & ~ros.free
    assert np.array_equal(np.argwhere(floor), [[30, 20], [30, 40], [30, 41], [31, 40], [31, 41]])
    assert np.array_equal(ros.free, img == 254)
    assert np.array_equal(unobserved_floor(ros.free, ros.occupied, res), floor)
    _check_walls_on_pixel_edges(ros)
    sc = load_scenario(tmp_path / "m.yaml")
    w = World(sc)
    truth = w.truth_free_mask(ros.bounds_m, res)
    assert truth[30, 20] and truth[31, 41]  # floor, and so are the cells around it
    assert not truth[11, 61] and not truth[46, 22] and not truth[50, 51]
    # a ray along row 30 (y = 1.525 m) from x = 0.3 m passes both specks, ends at the wall
    from carexplore.sim.lidar import cast_rays

    hit = cast_rays(np.array([0.3, 1.525]), np.array([0.0]), 10.0, w.wall_segments())
    assert hit[0] == pytest.approx(3.95 - 0.3, abs=1e-6)


def _room_image(ny: int = 50, nx: int = 70) -> np.ndarray:
    """A walled room with a pillar (row iy along +y): 254 free, 0 occupied, 205 unknown."""
    img = np.full((ny, nx), 205, np.uint8)
    img[3:-3, 4:-4] = 0
    img[4:-4, 5:-5] = 254
    img[20:24, 30:34] = 0
    return img


def test_crop_to_floor_keeps_the_floor_box_and_the_margin_as_a_brute_force_scan():
    from carexplore.sim.rosmap import CROP_MARGIN_M, crop_to_floor

    rng = np.random.default_rng(3)
    for res in (0.05, 0.1, 1.0):
        pad = max(1, math.ceil(CROP_MARGIN_M / res - 1e-9))
        for _ in range(20):
            ny, nx = rng.integers(1, 120, size=2)
            floor = rng.random((ny, nx)) < rng.choice([0.001, 0.05, 0.5])
            if not floor.any():
                floor[rng.integers(ny), rng.integers(nx)] = True
            rows = [iy for iy in range(ny) if any(floor[iy, ix] for ix in range(nx))]
            cols = [ix for ix in range(nx) if any(floor[iy, ix] for iy in range(ny))]
            want = ((max(0, rows[0] - pad), min(ny, rows[-1] + 1 + pad)),
                    (max(0, cols[0] - pad), min(nx, cols[-1] + 1 + pad)))
            assert crop_to_floor(floor, res) == want


def test_a_map_on_a_wide_unknown_canvas_loads_as_the_map_cropped_to_its_floor(tmp_path):
    """A SLAM package's whole canvas (the building in one corner of a sea of unknown) loads as
    the same map with `CROP_MARGIN_M` of unknown around its floor: the same walls, start,
    reachable area and bounds, whatever the canvas. A map with a narrower border loads whole."""
    from carexplore.sim.rosmap import CROP_MARGIN_M, ros_map_start, write_ros_map
    from carexplore.sim.scenario import reachable_area_m2

    res = 0.05
    pad = round(CROP_MARGIN_M / res)
    room = _room_image()
    write_ros_map(tmp_path, "tight", room, res, (1.0, -2.0), "test", "test")
    # the floor (rows 4..45, columns 5..64) with exactly the margin around it
    fitted = np.full((42 + 2 * pad, 60 + 2 * pad), 205, np.uint8)
    fitted[pad - 4 : pad - 4 + 50, pad - 5 : pad - 5 + 70] = room
    x_fit, y_fit = 1.0 + (5 - pad) * res, -2.0 + (4 - pad) * res
    write_ros_map(tmp_path, "fitted", fitted, res, (x_fit, y_fit), "test", "test")
    canvas = np.full((700, 500), 205, np.uint8)
    canvas[410:460, 37:107] = room  # off centre, far from every image edge
    write_ros_map(tmp_path, "canvas", canvas, res, (1.0 - 37 * res, -2.0 - 410 * res),
                  "test", "test")

    tight = load_ros_map(tmp_path / "tight.yaml")
    assert tight.free.shape == room.shape  # a 4-5 pixel border: nothing to crop
    assert tight.bounds_m == tight.image_bounds_m == pytest.approx((1.0, -2.0, 4.5, 0.5))
    fit = load_ros_map(tmp_path / "fitted.yaml")
    assert fit.free.shape == fitted.shape
    big = load_ros_map(tmp_path / "canvas.yaml")
    assert big.free.shape == fitted.shape
    assert big.image_bounds_m == pytest.approx((1.0 - 37 * res, -2.0 - 410 * res,
                                                1.0 + 463 * res, -2.0 + 290 * res))
    assert big.bounds_m == pytest.approx(fit.bounds_m, abs=1e-9)
    for a in ("free", "occupied", "floor"):
        assert np.array_equal(getattr(big, a), getattr(fit, a))
    # every pixel keeps its world position: the tight map's free pixels' centres are the same
    def free_centres(m):
        iy, ix = np.nonzero(m.free)
        return np.column_stack([m.origin_xy_m[0] + (ix + 0.5) * res,
                                m.origin_xy_m[1] + (iy + 0.5) * res])
    assert np.allclose(free_centres(big), free_centres(tight), atol=1e-9)
    walls = np.array(ros_map_walls(tight)).reshape(-1, 4)
    for m in (fit, big):
        assert np.allclose(np.array(ros_map_walls(m)).reshape(-1, 4), walls, atol=1e-9)
        assert ros_map_start(m) == pytest.approx(ros_map_start(tight), abs=1e-9)
    sc_big = load_scenario(tmp_path / "canvas.yaml")
    sc_fit = load_scenario(tmp_path / "fitted.yaml")
    assert sc_big.bounds_m == pytest.approx(sc_fit.bounds_m, abs=1e-9)
    assert sc_big.start_pose == pytest.approx(sc_fit.start_pose, abs=1e-9)
    assert sc_big.duration_s == sc_fit.duration_s
    area = reachable_area_m2(sc_big)
    assert area == pytest.approx(reachable_area_m2(sc_fit))
    assert area == pytest.approx(reachable_area_m2(load_scenario(tmp_path / "tight.yaml")))


def test_a_world_file_may_draw_walls_on_the_unknown_beyond_the_cropped_map(tmp_path):
    """The bounds of a world file on a map (no `bounds_m`) grow to hold its drawn walls, as far
    as the image reaches: such a world loaded before maps were cropped and still does."""
    from carexplore.sim.rosmap import write_ros_map

    res = 0.05
    canvas = np.full((300, 300), 205, np.uint8)
    canvas[100:150, 100:170] = _room_image()
    write_ros_map(tmp_path, "m", canvas, res, (0.0, 0.0), "test", "test")
    wall = "[[world.walls]]\npolyline = [[13.0, 1.0], [13.98, 1.0]]\n"
    (tmp_path / "w.toml").write_text(  # a thin wall: its points are its extent
        f'[world]\nmap = "m.yaml"\nwall_thickness_m = 0.0\n{wall}[start]\nx = 6.0\ny = 6.0\n')
    sc = load_scenario(tmp_path / "w.toml")
    cropped = load_ros_map(tmp_path / "m.yaml").bounds_m
    assert cropped[2] < 13.0  # the wall lies beyond the cropped map ...
    # ... held, on a whole pixel of the map
    assert sc.bounds_m[2] == pytest.approx(14.0) and sc.bounds_m[0] == pytest.approx(cropped[0])
    beyond = wall.replace("13.98, 1.0]]", "16.0, 1.0]]")  # past the image's 15 m edge
    (tmp_path / "x.toml").write_text(
        f"[world]\nmap = \"m.yaml\"\n{beyond}[start]\nx = 6.0\ny = 6.0\n")
    from carexplore.errors import ScenarioError

    with pytest.raises(ScenarioError, match="world.walls"):
        load_scenario(tmp_path / "x.toml")


def test_a_bare_map_too_narrow_for_the_car_is_refused_with_a_line_that_says_so(tmp_path):
    from carexplore.errors import ScenarioError
    from carexplore.sim.rosmap import write_ros_map

    img = np.full((60, 200), 205, np.uint8)
    img[20:40, 10:190] = 0
    img[27:32, 12:188] = 254  # a 0.25 m corridor; the car is 0.30 m wide
    write_ros_map(tmp_path, "narrow", img, 0.05, (0.0, 0.0), "test", "test")
    with pytest.raises(ScenarioError, match=r"narrow.yaml: start: at the free pixel of most "
                       r"clearance.*narrower than the car.*companion TOML"):
        load_scenario(tmp_path / "narrow.yaml")
    img[25:34, 12:188] = 254  # 0.45 m: it fits
    write_ros_map(tmp_path, "wide", img, 0.05, (0.0, 0.0), "test", "test")
    assert not World(load_scenario(tmp_path / "wide.yaml")).collides(
        np.array(load_scenario(tmp_path / "wide.yaml").start_pose))


def test_a_map_whose_yaml_names_its_image_by_a_path_from_another_machine_loads(tmp_path):
    """ROS 1's map_saver writes the absolute image path it was given; copied elsewhere, the
    image lies beside the yaml under the same name."""
    from carexplore.errors import ScenarioError

    yaml = (MAPS / "office.yaml").read_text()
    (tmp_path / "office.pgm").write_bytes((MAPS / "office.pgm").read_bytes())
    (tmp_path / "abs.yaml").write_text(
        yaml.replace("image: office.pgm", "image: /home/someone/maps/office.pgm"))
    ros = load_ros_map(tmp_path / "abs.yaml")
    assert np.array_equal(ros.free, load_ros_map(MAPS / "office.yaml").free)
    (tmp_path / "gone.yaml").write_text(
        yaml.replace("image: office.pgm", "image: /home/someone/maps/other.pgm"))
    with pytest.raises(ScenarioError, match="image: no such file /home/someone/maps/other.pgm"):
        load_ros_map(tmp_path / "gone.yaml")


def test_a_nav2_trinary_map_with_free_thresh_025_keeps_its_unknown_grey_unknown(tmp_path):
    """Nav2's map_saver wrote trinary maps with free_thresh 0.25, under which map_server's rule
    reads the savers' unknown grey 205 (p = 0.196) as free. It stays unknown; every other grey
    keeps map_server's rule (200, p = 0.216, is free at 0.25 and unknown at 0.196), and so does
    scale mode."""
    from carexplore.sim.rosmap import SAVER_UNKNOWN, write_ros_map

    res = 0.05
    room = _room_image()
    room[10, 10] = 200
    canvas = np.full((200, 200), SAVER_UNKNOWN, np.uint8)
    canvas[50:100, 60:130] = room
    write_ros_map(tmp_path, "ros1", canvas, res, (0.0, 0.0), "test", "test")
    yaml = (tmp_path / "ros1.yaml").read_text()
    (tmp_path / "nav2.yaml").write_text(yaml.replace("free_thresh: 0.196", "free_thresh: 0.25"))
    ros1 = load_ros_map(tmp_path / "ros1.yaml")
    nav2 = load_ros_map(tmp_path / "nav2.yaml")
    assert nav2.free.shape == ros1.free.shape  # cropped alike: the exterior is not floor
    iy, ix = np.nonzero(nav2.free & ~ros1.free)  # the grey-200 pixel alone
    assert len(iy) == 1
    assert nav2.origin_xy_m[0] + (ix[0] + 0.5) * res == pytest.approx((60 + 10 + 0.5) * res)
    assert nav2.origin_xy_m[1] + (iy[0] + 0.5) * res == pytest.approx((50 + 10 + 0.5) * res)
    assert np.array_equal(nav2.occupied, ros1.occupied)
    (tmp_path / "scale.yaml").write_text(
        yaml.replace("free_thresh: 0.196", "free_thresh: 0.25").replace("trinary", "scale"))
    assert load_ros_map(tmp_path / "scale.yaml").free.sum() > 150 * 150  # map_server's rule


def test_a_map_yaml_with_a_byte_order_mark_and_crlf_lines_loads_and_non_utf8_is_refused(tmp_path):
    from carexplore.errors import ScenarioError

    (tmp_path / "office.pgm").write_bytes((MAPS / "office.pgm").read_bytes())
    text = (MAPS / "office.yaml").read_text()
    (tmp_path / "win.yaml").write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode())
    assert np.array_equal(load_ros_map(tmp_path / "win.yaml").free,
                          load_ros_map(MAPS / "office.yaml").free)
    (tmp_path / "latin.yaml").write_bytes(b"# caf\xe9\n" + text.encode())
    with pytest.raises(ScenarioError, match="latin.yaml: not UTF-8 text"):
        load_ros_map(tmp_path / "latin.yaml")


def test_ros_map_png_and_ascii_pgm_give_the_same_walls(tmp_path):
    ros = load_ros_map(MAPS / "office.yaml")
    grey = trinary_image(ros)[::-1]
    yaml = (MAPS / "office.yaml").read_text()
    mpimg.imsave(tmp_path / "office.png", np.stack([grey] * 3, axis=2))
    (tmp_path / "png.yaml").write_text(yaml.replace("office.pgm", "office.png"))
    h, w = grey.shape
    body = "\n".join(" ".join(str(v) for v in row) for row in grey)
    (tmp_path / "office_ascii.pgm").write_text(f"P2\n# ascii\n{w} {h}\n255\n{body}\n")
    (tmp_path / "ascii.yaml").write_text(yaml.replace("office.pgm", "office_ascii.pgm"))
    # A colour PPM (P6) and a free/occupied bitmap (P4, free = 0 bits) under .pgm / .pnm names:
    # the two-level bitmap cannot hold unknown, so it is compared on its free pixels only.
    (tmp_path / "colour.pgm").write_bytes(
        f"P6\n{w} {h}\n255\n".encode() + np.stack([grey] * 3, axis=2).tobytes())
    (tmp_path / "ppm.yaml").write_text(yaml.replace("office.pgm", "colour.pgm"))
    bits = np.packbits(grey != 254, axis=1)  # PBM: 1 = black, rows padded to whole bytes
    (tmp_path / "bits.pnm").write_bytes(f"P4\n{w} {h}\n".encode() + bits.tobytes())
    (tmp_path / "pbm.yaml").write_text(yaml.replace("office.pgm", "bits.pnm"))
    assert np.array_equal(load_ros_map(tmp_path / "pbm.yaml").free, ros.free)
    base = np.array(ros_map_walls(ros))
    for name in ("png.yaml", "ascii.yaml", "ppm.yaml"):
        other = load_ros_map(tmp_path / name)
        assert np.array_equal(other.free, ros.free)
        assert np.allclose(np.array(ros_map_walls(other)), base)


def test_a_map_at_half_the_pixel_size_is_the_same_world(tmp_path):
    """Real maps come at 0.025, 0.05 or 0.1 m per pixel. The office map with a 2 x 2 unknown
    speck in open floor (0.01 m^2, `SPECK_MAX_M2`), written at 0.05 m and again with every pixel
    split into 2 x 2 at 0.025 m, draws the same world: the same walls, bounds and reachable free
    area, and the speck is floor at both sizes (the speck and crop rules are in metres, not
    pixels). A rule counted in pixels would double the margin or drop the speck."""
    from carexplore.sim.rosmap import write_ros_map
    from carexplore.sim.scenario import reachable_area_m2

    ros = load_ros_map(MAPS / "office.yaml")
    img = trinary_image(ros)
    img[20:22, 60:62] = 205  # a speck well inside the floor (the start room's lower part)
    assert ros.free[19:23, 59:63].all()  # open floor round the speck-to-be
    img = np.pad(img, 40, constant_values=205)  # 2 m of unknown canvas round it: crops
    fine = img.repeat(2, axis=0).repeat(2, axis=1)
    origin = (ros.origin_xy_m[0] - 2.0, ros.origin_xy_m[1] - 2.0)
    write_ros_map(tmp_path, "coarse", img, 0.05, origin, "test", "test")
    write_ros_map(tmp_path, "fine", fine, 0.025, origin, "test", "test")
    coarse_map = load_ros_map(tmp_path / "coarse.yaml")
    fine_map = load_ros_map(tmp_path / "fine.yaml")
    assert fine_map.resolution_m == 0.025
    assert fine_map.free.shape == (2 * coarse_map.free.shape[0], 2 * coarse_map.free.shape[1])
    assert coarse_map.free.shape[0] < img.shape[0]  # the canvas was cropped
    assert fine_map.bounds_m == pytest.approx(coarse_map.bounds_m, abs=1e-9)
    cx, cy = coarse_map.origin_xy_m  # the speck's pixel in the cropped coarse map:
    iy = round((ros.origin_xy_m[1] - cy) / 0.05) + 20
    ix = round((ros.origin_xy_m[0] - cx) / 0.05) + 60
    assert coarse_map.floor[iy : iy + 2, ix : ix + 2].all()
    assert fine_map.floor[2 * iy : 2 * iy + 4, 2 * ix : 2 * ix + 4].all()

    def walls(m):
        return sorted(tuple(np.round(s.ravel(), 9)) for s in ros_map_walls(m))

    assert walls(fine_map) == walls(coarse_map)
    a, b = load_scenario(tmp_path / "coarse.yaml"), load_scenario(tmp_path / "fine.yaml")
    assert b.bounds_m == pytest.approx(a.bounds_m, abs=1e-9)
    assert reachable_area_m2(b) == pytest.approx(reachable_area_m2(a), rel=1e-12)
    assert not World(b).collides(np.array(b.start_pose))


def _integrate(start, pieces, wheelbase, ds=0.02):
    """Poses and gears of a path driven by (steer [rad], signed length [m]) pieces."""
    p = np.array(start, dtype=np.float64)
    poses, gears = [p], []
    for steer, length in pieces:
        n = max(1, round(abs(length) / ds))
        for _ in range(n):
            p = bicycle_step(p, steer, math.copysign(1.0, length), wheelbase, abs(length) / n)
            poses.append(p)
            gears.append(1 if length > 0 else -1)
    gears.append(gears[-1])
    return np.array(poses), np.array(gears, dtype=np.int8)


def test_the_car_drives_from_the_lab_start_through_the_doorway_and_back_without_a_collision():
    sc = load_scenario("lab")
    r = sc.robot
    steer = math.atan(r.wheelbase_m / 1.15)  # 1.15 m turns: left, then right through the door
    quarter = 1.15 * math.pi / 2
    poses, gears = _integrate(sc.start_pose, [(0.0, 1.9), (steer, quarter), (-steer, quarter),
                                              (0.0, 1.6), (0.0, -1.0)], r.wheelbase_m)
    w = World(sc)
    assert not any(w.collides(p) for p in poses)  # the path itself is collision-free
    f = PathFollower(r)
    f.set_path(poses, gears)
    for _ in range(2000):
        u, v = f.control(w.pose)
        if f.done:
            break
        w.step(u, v, r.control_dt_s)
    assert f.done and w.collisions == 0
    assert math.hypot(*(w.pose[:2] - poses[-1, :2])) < 0.1
    assert w.pose[0] > 4.6 + 0.5  # in the right-hand room


def test_a_bare_maps_start_is_in_its_largest_region_of_floor(tmp_path):
    """A closed 4 m x 4 m room (seen through glass by the SLAM lidar, say) has more clearance
    than anywhere in the 1.2 m wide corridor loop beside it, but less floor: the start of most
    clearance is taken in the loop, the largest 4-connected region (brute force: the loop's
    pixel of most clearance by a scan), and the reachable area is the loop's. It was the room's
    centre, and the run explored that room alone."""
    from scipy import ndimage

    from carexplore.sim.rosmap import ros_map_start, write_ros_map
    from carexplore.sim.scenario import reachable_area_m2

    res = 0.05
    img = np.full((200, 300), 205, np.uint8)
    loop = np.zeros(img.shape, bool)
    loop[10:190, 10:34] = loop[10:190, 106:130] = True  # two 1.2 m wide legs, 9 m long
    loop[10:34, 10:130] = loop[166:190, 10:130] = True  # joined top and bottom
    room = np.zeros(img.shape, bool)
    room[50:130, 180:260] = True  # 4 m x 4 m, walled off
    img[ndimage.binary_dilation(loop | room, iterations=2)] = 0
    img[loop | room] = 254
    assert loop.sum() > room.sum()
    write_ros_map(tmp_path, "glass", img, res, (0.0, 0.0), "test", "tests/test_world.py")
    ros = load_ros_map(tmp_path / "glass.yaml")
    x, y, yaw = ros_map_start(ros)
    iy, ix = int((y - ros.origin_xy_m[1]) / res), int((x - ros.origin_xy_m[0]) / res)
    oy, ox = int(round(-ros.origin_xy_m[1] / res)), int(round(-ros.origin_xy_m[0] / res))
    assert loop[iy + oy, ix + ox] and yaw == 0.0  # in the loop (image rows are +y here)
    blocked = np.argwhere(~np.pad(ros.free, 1, constant_values=False)) - 1

    def clearance(c):
        return float(np.min(np.hypot(*(blocked - c).T)))

    best = max(clearance(c) for c in np.argwhere(loop)[::5] - (oy, ox))
    assert clearance((iy, ix)) >= best - 1e-9
    assert clearance((iy, ix)) < clearance(np.array([90, 220]) - (oy, ox))  # the room has more
    area = reachable_area_m2(load_scenario(tmp_path / "glass.yaml"))
    assert 0.8 * loop.sum() * res**2 < area <= loop.sum() * res**2  # the loop's, not the room's


def _unseen_maps_module(name: str = "make_unseen_maps"):
    """`worlds/maps/NAME.py`, a script outside the package, loaded as a module."""
    import importlib.util

    path = Path(__file__).resolve().parent.parent / "worlds" / "maps" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_resampling_script_splits_pixels_and_joins_blocks_as_a_brute_force_loop(tmp_path):
    """`worlds/maps/resample_map.py`: split, every pixel becomes factor x factor copies; joined,
    a block is occupied if any pixel is, else unknown if any is, else free (a wall never
    opens), checked block by block on a seeded random map; and a map written with it loads at
    the new pixel size with the same free area when split."""
    mod = _unseen_maps_module("resample_map")
    rng = np.random.default_rng(4)
    img = rng.choice(np.array([254, 0, 205], np.uint8), size=(9, 11), p=[0.8, 0.1, 0.1])
    up = mod.resampled(img, 3)
    assert up.shape == (27, 33)
    assert all(up[y, x] == img[y // 3, x // 3] for y in range(27) for x in range(33))
    down = mod.resampled(img, -2)
    assert down.shape == (4, 5)  # the last row and column fill no block
    for y in range(4):
        for x in range(5):
            b = set(img[2 * y : 2 * y + 2, 2 * x : 2 * x + 2].ravel().tolist())
            assert down[y, x] == (0 if 0 in b else 205 if 205 in b else 254)
    mod.main(MAPS / "office.yaml", tmp_path / "fine.yaml", 2)
    fine, ros = load_ros_map(tmp_path / "fine.yaml"), load_ros_map(MAPS / "office.yaml")
    assert fine.resolution_m == 0.025
    assert fine.free.sum() * 0.025**2 == pytest.approx(ros.free.sum() * 0.05**2)


def test_the_unseen_map_generator_writes_its_documented_maps(tmp_path):
    """`worlds/maps/make_unseen_maps.py` (the README's maps not in the repository) writes the
    twelve maps its docstring tables, the same bytes on a second run, and each loads as a bare
    map scenario (start, walls, area budget; the loader's checks pass)."""
    mod = _unseen_maps_module()
    mod.main(tmp_path / "a")
    mod.main(tmp_path / "b")
    names = sorted(p.stem for p in (tmp_path / "a").glob("*.yaml"))
    assert names == sorted([
        "apt12", "apt12_clean", "floor16", "floor16_canvas", "floor16_specks", "hall20",
        "hall28", "hall28_clean", "lab10", "office6", "office6_clean", "ring30"])
    for name in names:
        assert name in mod.__doc__
        a = (tmp_path / "a" / f"{name}.pgm").read_bytes()
        assert a == (tmp_path / "b" / f"{name}.pgm").read_bytes(), name
        sc = load_scenario(tmp_path / "a" / f"{name}.yaml")
        assert sc.robot.kind == "car" and sc.duration_s >= 180.0 and len(sc.walls) > 4, name


@pytest.mark.parametrize(
    "kind, expected",
    [
        ("held_out", ["apt12_r8", "floor16_r5", "hall28_r2", "lab10_r11", "office6_r15"]),
        ("fresh", ["clinic10", "hall25", "house14", "open12", "school18"]),
        ("slam", ["apt12_slam", "clinic10_slam", "hall25_slam", "house14_slam", "school18_slam"]),
        ("blind", ["dorm20_slam", "flat9", "garage22", "library16", "lobby26_slam"]),
    ],
)
def test_the_held_out_maps_load_and_keep_their_plans_inside_the_image(tmp_path, kind, expected):
    """`make_unseen_maps.py --held-out` writes its five rotated re-renders (`--fresh` and
    `--blind` their five new layouts each, `--slam` its five scanned maps), each loads as a
    bare map scenario, and no rotated plan reaches its image's border: no free pixel lies
    within 2 px of it, so the 2 px wall drawn round the free space is whole and no room opens
    onto the edge of the grid (the closest, lab10_r11, has its wall 2 px inside)."""
    from PIL import Image

    mod = _unseen_maps_module()
    getattr(mod, kind)(tmp_path)
    names = sorted(p.stem for p in tmp_path.glob("*.yaml"))
    assert names == expected
    for name in names:
        assert kind == "held_out" or name in mod.__doc__
        img = np.asarray(Image.open(tmp_path / f"{name}.pgm"))
        free = img == mod.FREE
        border = np.ones_like(free)
        border[2:-2, 2:-2] = False
        assert free.any() and not (free & border).any(), name
        sc = load_scenario(tmp_path / f"{name}.yaml")
        assert sc.robot.kind == "car" and len(sc.walls) > 4, name


def test_the_blind_flats_bedroom_is_free_but_out_of_the_cars_reach(tmp_path):
    """`make_unseen_maps.py --blind`'s flat9 says its bedroom's door opens onto the side of a bed
    that no car passes: the bedroom is part of the reachable free area (free cells 4-connected
    to the start, as the targets count it), yet a robot that knows the map, its body needing
    only the car's radius from the walls (`bench.oracle`), sees at most 85% of that area; the
    bedroom's middle lies beyond its routes."""
    from carexplore.bench.oracle import oracle_tour
    from carexplore.mapping.frame import GridFrame

    mod = _unseen_maps_module()
    mod.blind(tmp_path)
    sc = load_scenario(tmp_path / "flat9.yaml")
    tour = oracle_tour(sc)
    assert 0.7 < tour.covered < 0.85
    res = sc.map.resolution_m
    reach = World(sc).truth_free_mask(sc.bounds_m, res)  # 4-connected to the start
    frame = GridFrame.of(reach, sc.bounds_m[:2], res)
    c = math.radians(-8.0)  # the plan's point (6.0, 3.2), above the bed, turned about (4.5, 3.5)
    x = 4.5 + 1.5 * math.cos(c) + 0.3 * math.sin(c)
    y = 3.5 + 1.5 * math.sin(c) - 0.3 * math.cos(c)
    assert reach[frame.clip(*frame.world_to_cell(x, y))]


def test_a_scanned_map_is_what_its_scans_saw_of_the_true_plan(tmp_path):
    """`make_unseen_maps._slam_render` on a 4 m x 3 m room with a box, scanned along a line
    0.5 m from one wall, against the true plan: no free pixel lies more than 3 px (the largest
    drift plus noise at this range) inside a true wall or the box, every occupied pixel lies
    within 3 px of one, the box's interior and the floor right behind it (which no ray from the
    route reaches) stay unknown, the floor along the route is free, and the same bytes come out
    twice."""
    from PIL import Image

    mod = _unseen_maps_module()
    room = lambda U, V: mod._box(U, V, 0, 0, 4, 3)  # noqa: E731
    box = lambda U, V: mod._box(U, V, 1.5, 1.5, 2.5, 2.0)  # noqa: E731
    route = [(0.5, 0.5), (3.5, 0.5)]
    for out in ("a", "b"):
        (tmp_path / out).mkdir()
        mod._slam_render(tmp_path / out, "scan", (4, 3), box, room, 0.0, 7, route)
    raw = (tmp_path / "a" / "scan.pgm").read_bytes()
    assert raw == (tmp_path / "b" / "scan.pgm").read_bytes()
    img = np.asarray(Image.open(tmp_path / "a" / "scan.pgm"))[::-1]  # row iy along +y
    h, w = img.shape
    X, Y = np.meshgrid((np.arange(w) + 0.5) * mod.RES - 1.0, (np.arange(h) + 0.5) * mod.RES - 1.0)
    solid = ~room(X, Y) | box(X, Y)
    near = ndimage.binary_dilation(solid, iterations=3) & ~ndimage.binary_erosion(
        solid, iterations=3, border_value=1)
    free, occ = img == mod.FREE, img == mod.OCC
    assert not (free & ndimage.binary_erosion(solid, iterations=3, border_value=1)).any()
    assert occ.any() and not (occ & ~near).any()
    inner = mod._box(X, Y, 1.65, 1.65, 2.35, 1.85)
    behind = mod._box(X, Y, 1.9, 2.1, 2.1, 2.3)
    assert (img[inner | behind] == mod.UNK).all()
    assert free[mod._box(X, Y, 0.5, 0.3, 3.5, 0.7)].all()
    assert free.sum() > 0.8 * (~solid).sum()  # most of the floor was seen
