"""carexplore.plan.rrt against truth: a brute-force footprint rasterisation, tree invariants,
Reeds-Shepp closed forms, reproducibility, and maps that must not be crossed."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from carexplore.config import PlannerConfig, RobotConfig, Scenario
from carexplore.plan.rrt import (
    Planner,
    _make_checker,
    _ok_grid,
    _poses_valid,
    footprint,
)
from carexplore.plan.tree import Tree, cusp_cost_m, travel_cost_m

RES = 0.05  # [m]
ORIGIN = np.zeros(2)


def scenario(node_limit: int = 150, size_m: float = 8.0, **robot: float | str) -> Scenario:
    return Scenario(
        name="test",
        source=Path("."),
        bounds_m=(0.0, 0.0, size_m, size_m),
        walls=(),
        start_pose=(size_m / 2, size_m / 2, 0.0),
        robot=RobotConfig(**robot),  # type: ignore[arg-type]
        planner=PlannerConfig(node_limit=node_limit, max_time_s=60.0),
    )


def open_grid(size_m: float = 8.0) -> np.ndarray:
    n = int(round(size_m / RES))
    return np.ones((n, n), dtype=bool)


# -- brute-force reference: every cell the inflated box touches ----------------------------


def box_cells_free(free: np.ndarray, pose: np.ndarray, robot: RobotConfig, margin: float) -> bool:
    """True iff every grid cell whose square overlaps the car's inflated box is free (cells off
    the grid are not free). Separating-axis test of each nearby cell square against the box."""
    ny, nx = free.shape
    x_min = -robot.rear_overhang_m - margin
    x_max = robot.length_m - robot.rear_overhang_m + margin
    a = 0.5 * (x_max - x_min)  # half length
    b = 0.5 * robot.width_m + margin  # half width
    c, s = math.cos(pose[2]), math.sin(pose[2])
    cx = pose[0] + 0.5 * (x_min + x_max) * c
    cy = pose[1] + 0.5 * (x_min + x_max) * s
    h = 0.5 * RES
    r = a + b
    ix = np.arange(int(math.floor((cx - r) / RES)) - 1, int(math.floor((cx + r) / RES)) + 2)
    iy = np.arange(int(math.floor((cy - r) / RES)) - 1, int(math.floor((cy + r) / RES)) + 2)
    gx, gy = np.meshgrid(ix, iy)
    qx = (gx + 0.5) * RES - cx
    qy = (gy + 0.5) * RES - cy
    eps = 1e-9  # touching is not overlapping
    sep = (np.abs(qx) >= h + a * abs(c) + b * abs(s) - eps) | (
        np.abs(qy) >= h + a * abs(s) + b * abs(c) - eps
    )
    sep |= np.abs(qx * c + qy * s) >= a + h * (abs(c) + abs(s)) - eps
    sep |= np.abs(-qx * s + qy * c) >= b + h * (abs(c) + abs(s)) - eps
    hit_x, hit_y = gx[~sep], gy[~sep]
    inside = (hit_x >= 0) & (hit_x < nx) & (hit_y >= 0) & (hit_y < ny)
    if not inside.all():
        return False
    return bool(free[hit_y, hit_x].all())


def all_tree_poses(planner: Planner, tree: Tree) -> np.ndarray:
    """Vertices, samples and the dense path_to poses of every leaf (covers every edge)."""
    leaves = np.flatnonzero(np.diff(tree.child_start) == 0)
    dense = [planner.path_to(tree, int(v))[0] for v in leaves]
    return np.concatenate([tree.poses, tree.samples, *dense])


# -- fixtures: trees shared by several tests ------------------------------------------------


@pytest.fixture(scope="module")
def open_tree() -> tuple[Planner, Tree]:
    planner = Planner(scenario(node_limit=150))
    tree = planner.grow(open_grid(), ORIGIN, RES, np.array([4.0, 4.0, 0.3]), seed=11)
    return planner, tree


def wall_map(gap_end_m: float = 7.0) -> np.ndarray:
    """8 m x 8 m, a wall along y in [3.9, 4.1) except a gap at x in [5.5, gap_end_m)."""
    free = open_grid()
    ys = slice(int(3.9 / RES), int(4.1 / RES))
    free[ys, :] = False
    free[ys, int(5.5 / RES) : int(round(gap_end_m / RES))] = True
    return free


@pytest.fixture(scope="module")
def wall_tree() -> tuple[Planner, Tree]:
    planner = Planner(scenario(node_limit=400))
    tree = planner.grow(wall_map(), ORIGIN, RES, np.array([3.0, 2.0, 0.0]), seed=3)
    return planner, tree


# -- footprint and the validity rule ------------------------------------------------------


def test_brute_force_reference_itself() -> None:
    robot = RobotConfig()  # inflated box x in [-0.16, 0.49], y in [-0.2, 0.2] about the axle
    free = open_grid(4.0)
    pose = np.array([2.0, 2.0, 0.0])
    assert box_cells_free(free, pose, robot, 0.05)
    blocked = free.copy()
    blocked[int(2.19 / RES), int(2.48 / RES)] = False  # cell under the front-left corner
    assert not box_cells_free(blocked, pose, robot, 0.05)
    beside = free.copy()
    beside[int(2.0 / RES), int(2.50 / RES)] = False  # cell [2.50, 2.55): just past the front
    assert box_cells_free(beside, pose, robot, 0.05)
    # turned 0.3 rad left, the front edge sweeps over that cell (it reaches x = 2.513 at y = 2.0)
    assert not box_cells_free(beside, np.array([2.0, 2.0, 0.3]), robot, 0.05)
    assert not box_cells_free(free, np.array([0.1, 2.0, 0.0]), robot, 0.05)  # off the grid


def test_covering_disks_cover_the_inflated_box() -> None:
    robot = RobotConfig()
    fp = footprint(robot, 0.05)
    assert fp.box_m is not None
    x_min, x_max, half_w = fp.box_m
    assert x_min == pytest.approx(-robot.rear_overhang_m - 0.05)
    assert x_max == pytest.approx(robot.length_m - robot.rear_overhang_m + 0.05)
    assert half_w == pytest.approx(0.5 * robot.width_m + 0.05)
    xs, ys = np.meshgrid(np.linspace(x_min, x_max, 201), np.linspace(-half_w, half_w, 61))
    d = np.min([np.hypot(xs - o, ys) for o in fp.offsets_m], axis=0)
    assert d.max() <= fp.radius_m + 1e-12
    ground = footprint(RobotConfig(kind="ground"), 0.05)
    assert ground.offsets_m == (0.0,) and ground.radius_m == pytest.approx(0.25)


def test_validity_rule_implies_every_touched_cell_is_free() -> None:
    """Random maps and poses: whatever the planner calls valid has its inflated box on free
    cells; and the rule is not vacuous (it accepts many poses)."""
    rng = np.random.default_rng(0)
    robot = RobotConfig()
    planner = Planner(scenario())
    n_valid = 0
    for trial in range(4):
        free = open_grid(4.0)
        for _ in range(12):  # random blocked rectangles
            x, y = rng.integers(0, 80, 2)
            w, h = rng.integers(1, 12, 2)
            free[y : y + h, x : x + w] = False
        poses = np.column_stack(
            [rng.uniform(-0.2, 4.2, 3000), rng.uniform(-0.2, 4.2, 3000), rng.uniform(-4, 4, 3000)]
        )
        valid = planner.poses_valid(poses, free, ORIGIN, RES)
        n_valid += int(valid.sum())
        for p in poses[valid]:
            assert box_cells_free(free, p, robot, planner.cfg.margin_m), (trial, p)
    assert n_valid > 2000


def _disk_clearance_m(free: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Brute force: distance [m] from each (x, y) to the nearest blocked cell's square, the
    outside of the grid counting as blocked."""
    ny, nx = free.shape
    by, bx = np.nonzero(~free)
    out = np.empty(len(centres))
    for k, (x, y) in enumerate(centres):
        edge = min(x, y, nx * RES - x, ny * RES - y)
        dx = np.maximum.reduce([bx * RES - x, np.zeros(len(bx)), x - (bx + 1) * RES])
        dy = np.maximum.reduce([by * RES - y, np.zeros(len(by)), y - (by + 1) * RES])
        out[k] = min(edge, float(np.min(np.hypot(dx, dy)))) if len(bx) else edge
    return out


def test_validity_rule_is_tight_to_a_fraction_of_a_cell() -> None:
    """Random maps and poses: a pose whose covering disks clear every blocked cell by their
    radius plus 1.5 sub-cell diagonals (`_SUBCELLS` per cell: 0.053 m at 0.05 m cells) is valid,
    so the rule gives away no more than that to the map's discretisation."""
    from carexplore.plan.rrt import _SUBCELLS

    rng = np.random.default_rng(3)
    planner = Planner(scenario())
    fp = planner.footprint
    slack = 1.5 * math.sqrt(2.0) * RES / _SUBCELLS
    n_clear = 0
    for _ in range(3):
        free = open_grid(4.0)
        for _ in range(10):
            x, y = rng.integers(0, 80, 2)
            w, h = rng.integers(1, 6, 2)
            free[y : y + h, x : x + w] = False
        poses = np.column_stack(
            [rng.uniform(0.3, 3.7, 600), rng.uniform(0.3, 3.7, 600), rng.uniform(-4, 4, 600)]
        )
        valid = planner.poses_valid(poses, free, ORIGIN, RES)
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        clear = np.ones(len(poses), dtype=bool)
        for off in fp.offsets_m:
            centres = poses[:, :2] + off * np.column_stack([c, s])
            clear &= _disk_clearance_m(free, centres) >= fp.radius_m + slack
        n_clear += int(clear.sum())
        assert np.all(valid[clear])
    assert n_clear > 300


def test_the_car_passes_between_two_posts_with_a_tenth_of_a_metre_either_side() -> None:
    """Two 5 cm posts 0.50 m apart (edge to edge): the car's 0.30 m body, centred between them
    and heading through, has 0.10 m either side, twice its 0.05 m margin; the rule lets it
    through (with 3 disks and one whole cell diagonal of slack it needed 0.55 m). A gap of
    0.40 m, the inflated body's width, is refused."""
    planner = Planner(scenario())
    for gap_cells, ok in ((10, True), (8, False)):
        free = open_grid(4.0)
        iy = 40
        free[iy - 1 - gap_cells // 2, 40] = False  # posts either side of row iy's centre line
        free[iy + gap_cells - gap_cells // 2, 40] = False
        y_mid = (iy - gap_cells // 2 + 0.5 * gap_cells) * RES
        xs = np.linspace(1.0, 3.0, 81)  # rear axle from well before to well past the posts
        poses = np.column_stack([xs, np.full_like(xs, y_mid), np.zeros_like(xs)])
        valid = planner.poses_valid(poses, free, ORIGIN, RES)
        assert bool(valid.all()) is ok, gap_cells


def test_ompl_callback_matches_vectorised_rule() -> None:
    """The Python callback OMPL calls and the numpy rule used for re-checks agree."""

    class FakeState:  # the callback only reads x, y, yaw
        def __init__(self, p: np.ndarray):
            self.p = p

        def getX(self) -> float:  # noqa: N802 (OMPL's names)
            return float(self.p[0])

        def getY(self) -> float:  # noqa: N802
            return float(self.p[1])

        def getYaw(self) -> float:  # noqa: N802
            return float(self.p[2])

    rng = np.random.default_rng(1)
    free = open_grid(4.0)
    free[30:50, 10:60] = False
    planner = Planner(scenario())
    g = _ok_grid(free, ORIGIN, RES, planner.footprint)
    counter = [0]
    check = _make_checker(g, planner.footprint, counter)
    poses = np.column_stack(
        [rng.uniform(-0.5, 4.5, 4000), rng.uniform(-0.5, 4.5, 4000), rng.uniform(-4, 4, 4000)]
    )
    expected = _poses_valid(poses, g, planner.footprint)
    got = [check(FakeState(p)) for p in poses]
    assert all(type(v) is bool for v in got)  # nanobind needs a Python bool
    assert np.array_equal(np.array(got), expected)
    assert counter[0] == len(poses)
    assert 0.2 < expected.mean() < 0.9


# -- the tree ------------------------------------------------------------------------------------


def test_open_box_grows_to_node_limit(open_tree: tuple[Planner, Tree]) -> None:
    planner, tree = open_tree
    stats = planner.last_stats
    assert len(tree.poses) == 150
    assert stats is not None and stats.pruned == 0 and not stats.hit_time_cap
    assert stats.validity_calls > 0 and stats.iterations >= 149
    assert np.array_equal(tree.poses[0], [4.0, 4.0, 0.3])


def test_tree_structure(open_tree: tuple[Planner, Tree]) -> None:
    _, tree = open_tree
    v = len(tree.poses)
    assert tree.parent[0] == -1
    assert np.all(tree.parent[1:] >= 0) and np.all(tree.parent[1:] < np.arange(1, v))
    assert tree.child_start.shape == (v + 1,) and tree.child_index.shape == (v - 1,)
    for u in range(v):
        kids = tree.child_index[tree.child_start[u] : tree.child_start[u + 1]]
        assert np.all(tree.parent[kids] == u)
    assert sorted(tree.child_index.tolist()) == list(range(1, v))
    # samples: contiguous per vertex, sample_vertex consistent, root's sample is the root pose
    assert tree.vertex_samples_count[0] == 1 and tree.vertex_samples_start[0] == 0
    assert np.array_equal(tree.samples[0], tree.poses[0])
    ends = tree.vertex_samples_start + tree.vertex_samples_count
    assert np.array_equal(tree.vertex_samples_start[1:], ends[:-1])
    assert ends[-1] == len(tree.samples)
    assert np.array_equal(np.repeat(np.arange(v), tree.vertex_samples_count), tree.sample_vertex)
    assert not tree.poses.flags.writeable


def test_costs_are_reeds_shepp_lengths_along_the_tree(open_tree: tuple[Planner, Tree]) -> None:
    planner, tree = open_tree
    assert tree.cost_m[0] == 0.0
    for v in range(1, len(tree.poses)):
        p = tree.parent[v]
        d = planner.rs_distance(tree.poses[p], tree.poses[v])
        assert tree.cost_m[v] == pytest.approx(tree.cost_m[p] + d, abs=1e-9)


def test_samples_every_spacing_along_arc_length(open_tree: tuple[Planner, Tree]) -> None:
    """Along a fine path_to polyline (arc length = sum of tiny chords), sample k of a path sits at
    arc length k * 0.2 from the root, and the polyline's length is the vertex's cost."""
    planner, tree = open_tree
    spacing = 0.2
    for v in (len(tree.poses) - 1, len(tree.poses) // 2, 7):
        # 0.5 mm steps: a Reeds-Shepp edge may hold a cusp leg of about a millimetre, which
        # coarser chords cut across (2 mm steps: 1.6 mm short over 7.4 m).
        fine, _ = planner.path_to(tree, v, step_m=0.0005)
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(fine[:, :2], axis=0).T))])
        assert arc[-1] == pytest.approx(tree.cost_m[v], rel=2e-5)
        chain = [v]
        while chain[-1] > 0:
            chain.append(int(tree.parent[chain[-1]]))
        idx = np.concatenate(
            [
                np.arange(tree.vertex_samples_count[u]) + tree.vertex_samples_start[u]
                for u in reversed(chain)
            ]
        )
        samples = tree.samples[idx]
        assert len(samples) == int(math.floor(tree.cost_m[v] / spacing)) + 1
        for k, smp in enumerate(samples):
            j = int(np.argmin(np.abs(arc - k * spacing)))
            assert np.hypot(*(fine[j, :2] - smp[:2])) < 0.004, (v, k)


def test_every_pose_of_the_tree_is_valid_brute_force(wall_tree: tuple[Planner, Tree]) -> None:
    planner, tree = wall_tree
    free = wall_map()
    for p in all_tree_poses(planner, tree):
        assert box_cells_free(free, p, planner.robot, planner.cfg.margin_m), p


def test_path_to_starts_at_root_and_ends_at_vertex(open_tree: tuple[Planner, Tree]) -> None:
    planner, tree = open_tree
    for v in range(len(tree.poses)):
        poses, gears = planner.path_to(tree, v)
        assert np.array_equal(poses[0], tree.poses[0])
        assert np.hypot(*(poses[-1, :2] - tree.poses[v, :2])) < 0.01
        dyaw = (poses[-1, 2] - tree.poses[v, 2] + math.pi) % (2 * math.pi) - math.pi
        assert abs(dyaw) < 0.01
        assert gears.dtype == np.int8 and set(np.unique(gears)) <= {-1, 1}
        assert len(gears) == len(poses)
        if len(poses) > 1:
            step = np.hypot(*np.diff(poses[:, :2], axis=0).T)
            assert step.max() <= 0.05 + 1e-9  # a chord is never longer than its arc


def test_cusps_count_the_gear_changes_on_each_path(open_tree: tuple[Planner, Tree]) -> None:
    """Tree.cusps: the stops the car makes on the way to each vertex, i.e. the gear changes of
    the path it is given (path_to at the check resolution), joints between edges included.
    The motion itself, sampled every 0.5 mm (the sign of the displacement along the heading),
    has as many or more: a reverse blip shorter than a check step is not driven."""
    planner, tree = open_tree
    assert tree.cusps is not None and tree.cusps[0] == 0
    for v in range(1, len(tree.poses)):
        _, gears = planner.path_to(tree, v, step_m=planner.cfg.check_resolution_m)
        assert tree.cusps[v] == np.count_nonzero(np.diff(gears[:-1])), v
        fine, _ = planner.path_to(tree, v, step_m=0.0005)
        d = np.diff(fine[:, :2], axis=0)
        along = d[:, 0] * np.cos(fine[:-1, 2]) + d[:, 1] * np.sin(fine[:-1, 2])
        sign = np.sign(along[np.abs(along) > 1e-7])
        assert tree.cusps[v] <= np.count_nonzero(np.diff(sign)), v
    assert tree.cusps.max() >= 1  # the open box's random headings need some
    assert np.all(tree.cusps[1:] >= tree.cusps[tree.parent[1:]])
    travel = travel_cost_m(tree, 1.0)
    assert np.array_equal(travel, tree.cost_m + tree.cusps)
    assert np.array_equal(travel_cost_m(tree, 0.0), tree.cost_m)


def test_a_cusp_costs_the_time_a_stop_and_restart_lose() -> None:
    """Integrate braking from cruise to 0 and back at a, against driving the same distance
    at cruise: the time lost, times cruise speed, is cusp_cost_m."""
    v, a, dt = 1.0, 1.0, 1e-5
    t = x = 0.0
    speed = v
    while speed > 0:  # brake to a stop, then accelerate back (the same, mirrored)
        speed -= a * dt
        x += max(speed, 0.0) * dt
        t += dt
    lost_s = 2 * (t - x / v)
    assert cusp_cost_m(v, v, a) == pytest.approx(lost_s * v, rel=1e-3)
    assert cusp_cost_m(1.0, 0.5, 2.0) == pytest.approx(1.0 * 1.5 / 4.0)


def test_gears_of_reeds_shepp_manoeuvres() -> None:
    planner = Planner(scenario())
    a = np.array([1.0, 1.0, 0.0])
    poses, gears = planner.rs_path(a, np.array([0.0, 1.0, 0.0]))  # straight back 1 m
    assert planner.rs_distance(a, np.array([0.0, 1.0, 0.0])) == pytest.approx(1.0)
    assert np.all(gears == -1)
    poses, gears = planner.rs_path(a, np.array([2.0, 1.0, 0.0]))
    assert np.all(gears == 1)
    # a half-circle forward to the left: length pi * rho
    rho = planner.turning_radius_m  # the car's minimum x planner.turning_radius_scale
    b = np.array([1.0, 1.0 + 2 * rho, math.pi])
    assert planner.rs_distance(a, b) == pytest.approx(math.pi * rho, rel=1e-6)
    assert np.all(planner.rs_path(a, b)[1] == 1)
    # a sideways shift needs cusps: compare with the signs of a very fine sampling
    c = np.array([1.0, 1.4, 0.0])
    coarse, g_coarse = planner.rs_path(a, c, step_m=0.05)
    fine, g_fine = planner.rs_path(a, c, step_m=0.0005)
    flips_fine = np.flatnonzero(np.diff(g_fine[:-1]) != 0) + 1
    flips_coarse = np.flatnonzero(np.diff(g_coarse[:-1]) != 0) + 1
    assert len(flips_fine) >= 1 and len(flips_coarse) == len(flips_fine)
    assert set(np.unique(g_coarse)) == {-1, 1}
    for i, j in zip(flips_coarse, flips_fine, strict=True):  # the cusp pose is in the path
        assert np.hypot(*(coarse[i, :2] - fine[j, :2])) < 0.002
        assert g_coarse[i] == g_fine[j]
    # every coarse segment moves the way its gear says
    d = np.diff(coarse[:, :2], axis=0)
    along = d[:, 0] * np.cos(coarse[:-1, 2]) + d[:, 1] * np.sin(coarse[:-1, 2])
    moving = np.abs(along) > 1e-6
    assert np.all(np.sign(along[moving]) == g_coarse[:-1][moving])


def test_unknown_space_is_never_entered() -> None:
    """Known-free pocket 3 m x 2.5 m inside unknown space: every pose stays in the pocket."""
    free = np.zeros((160, 160), dtype=bool)
    free[int(2.5 / RES) : int(5.0 / RES), int(2.0 / RES) : int(5.0 / RES)] = True
    planner = Planner(scenario(node_limit=120))
    tree = planner.grow(free, ORIGIN, RES, np.array([3.0, 3.75, 0.0]), seed=5)
    assert len(tree.poses) > 20
    for p in all_tree_poses(planner, tree):
        assert box_cells_free(free, p, planner.robot, planner.cfg.margin_m), p


def test_same_seed_same_tree() -> None:
    """Per-call reseeding: the same seed gives the same tree whatever ran in between."""
    planner = Planner(scenario(node_limit=80))
    start = np.array([4.0, 4.0, 0.0])
    a = planner.grow(open_grid(), ORIGIN, RES, start, seed=21)
    b = planner.grow(open_grid(), ORIGIN, RES, start, seed=22)
    other = Planner(scenario(node_limit=80))
    c = other.grow(open_grid(), ORIGIN, RES, start, seed=21)
    for name in Tree.__dataclass_fields__:
        assert np.array_equal(getattr(a, name), getattr(c, name)), name
    assert not np.array_equal(a.poses, b.poses)


def test_wall_is_crossed_only_through_the_gap(wall_tree: tuple[Planner, Tree]) -> None:
    planner, tree = wall_tree
    beyond = np.flatnonzero(tree.poses[:, 1] > 4.5)
    assert len(beyond) > 0  # the tree found the gap
    for v in beyond:
        poses, _ = planner.path_to(tree, int(v), step_m=0.01)
        crossing = (poses[:-1, 1] - 4.0) * (poses[1:, 1] - 4.0) <= 0
        x = poses[:-1, 0][crossing]
        assert len(x) > 0 and np.all((x > 5.5) & (x < 7.0)), v


def _arc_m(poses: np.ndarray) -> float:
    return float(np.hypot(*np.diff(poses[:, :2], axis=0).T).sum())


def test_shortcut_paths_are_valid_shorter_and_end_at_their_vertex(
    wall_tree: tuple[Planner, Tree],
) -> None:
    """`shortcut_path` against truth: from the root to the vertex's exact pose; never longer
    than the tree path, never shorter than the Reeds-Shepp distance (the shortest curve of
    all); every pose's inflated box on free cells (brute force) and the wall crossed only
    through its gap; gears as `path_to` gives them. Arc lengths are polylines at 2 mm."""
    planner, tree = wall_tree
    free = wall_map()
    gain = []
    for v in range(1, len(tree.poses), 3):
        poses, gears = planner.shortcut_path(tree, v, free, ORIGIN, RES, step_m=0.002)
        assert np.array_equal(poses[0], tree.poses[0])
        assert np.allclose(poses[-1], tree.poses[v], atol=1e-9), v
        assert len(gears) == len(poses) and set(np.unique(gears)) <= {-1, 1}
        tree_m = _arc_m(planner.path_to(tree, v, step_m=0.002)[0])
        short_m = _arc_m(poses)
        rs_m = planner.rs_distance(tree.poses[0], tree.poses[v])
        assert rs_m - 1e-3 <= short_m <= tree_m + 1e-9, v
        gain.append(tree_m - short_m)
        if tree_m - short_m > 1e-6:
            coarse, _ = planner.shortcut_path(tree, v, free, ORIGIN, RES)
            for p in coarse:
                assert box_cells_free(free, p, planner.robot, planner.cfg.margin_m), (v, p)
            crossing = (poses[:-1, 1] - 4.0) * (poses[1:, 1] - 4.0) <= 0
            x = poses[:-1, 0][crossing]
            assert np.all((x > 5.5) & (x < 7.0)), v
    gain_a = np.array(gain)
    # RRT*'s chains of random headings leave room: most multi-edge paths get shorter
    multi = np.array([tree.parent[v] > 0 for v in range(1, len(tree.poses), 3)])
    assert np.mean(gain_a[multi] > 1e-6) > 0.5
    assert np.all(gain_a[~multi] == 0.0)  # one curve is the shortest already


def test_shortcut_is_deterministic_and_off_at_step_zero(open_tree: tuple[Planner, Tree]) -> None:
    planner, tree = open_tree
    free = open_grid()
    v = int(np.argmax(tree.cost_m))
    a = planner.shortcut_path(tree, v, free, ORIGIN, RES)
    b = planner.shortcut_path(tree, v, free, ORIGIN, RES)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert _arc_m(a[0]) < _arc_m(planner.path_to(tree, v)[0])
    off = dataclasses.replace(scenario(node_limit=150), planner=PlannerConfig(
        node_limit=150, max_time_s=60.0, shortcut_step_m=0.0))
    want = planner.path_to(tree, v)
    got = Planner(off).shortcut_path(tree, v, free, ORIGIN, RES)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


def test_shortcut_keeps_to_known_free_cells_and_the_start_exemption() -> None:
    """The map behind the tree path is unknown: the shortcut may not cut through it. The start's
    footprint, unknown, is exempted as in `grow` (the path starts where the car stands)."""
    free = np.zeros((160, 160), dtype=bool)
    free[60:100, 20:140] = True  # a 6 m x 2 m strip ...
    free[20:100, 100:140] = True  # ... turning up into a 2 m x 4 m leg: an L
    free[72:88, 28:44] = False  # unknown under the car
    planner = Planner(scenario(node_limit=300))
    start = np.array([1.8, 4.0, 0.0])
    tree = planner.grow(free, ORIGIN, RES, start, seed=5)
    far = np.flatnonzero(tree.poses[:, 1] < 2.0)
    assert far.size  # the tree turned the corner
    from carexplore.plan.footprint import _assume_free_under

    exempt = _assume_free_under(
        free, ORIGIN, RES, start, planner.footprint, planner.sweep_allowance_m
    )
    shorter = 0
    for v in far[:12]:
        poses, _ = planner.shortcut_path(tree, int(v), free, ORIGIN, RES)
        shorter += _arc_m(poses) < _arc_m(planner.path_to(tree, int(v))[0]) - 1e-6
        assert planner.is_valid_path(poses, free, ORIGIN, RES)
        for p in poses:
            assert box_cells_free(exempt, p, planner.robot, planner.cfg.margin_m), (v, p)
    assert shorter > 0


def test_start_on_unknown_cells_is_assumed_free() -> None:
    """The lidar is blind behind the car: cells under it may be unknown. grow takes the start's
    footprint as free, and is_valid_path exempts the path's first pose the same way."""
    free = open_grid()
    free[70:90, 70:90] = False  # unknown under the car at (4, 4)
    planner = Planner(scenario(node_limit=60))
    start = np.array([4.0, 4.0, 0.0])
    tree = planner.grow(free, ORIGIN, RES, start, seed=2)
    assert planner.last_stats is not None and planner.last_stats.start_assumed_free
    assert len(tree.poses) == 60
    v = int(np.argmax(tree.cost_m))
    poses, _ = planner.path_to(tree, v)
    assert planner.is_valid_path(poses, free, ORIGIN, RES)
    assert not planner.is_valid_path(poses, free, ORIGIN, RES, assume_start_free=False)


def test_is_valid_path_sees_new_obstacles() -> None:
    planner = Planner(scenario())
    free = open_grid()
    poses, _ = planner.rs_path(np.array([1.0, 4.0, 0.0]), np.array([6.0, 4.0, 0.0]))
    assert planner.is_valid_path(poses, free, ORIGIN, RES)
    free[80, 70] = False  # one occupied cell on the way at (3.5, 4.0)
    assert not planner.is_valid_path(poses, free, ORIGIN, RES)


def test_is_valid_path_on_its_window_agrees_with_the_whole_map() -> None:
    """`is_valid_path` runs the rule on a window round the path (`_window`); the verdict is the
    one the whole map gives, with and without the start exemption and a known post under the
    start, near the map's edges and off them (random cluttered maps, random straight paths)."""
    from carexplore.plan.footprint import _assume_free_under

    planner = Planner(scenario(size_m=6.0))
    fp = planner.footprint
    rng = np.random.default_rng(7)
    verdicts = []
    for trial in range(300):
        free = rng.random((120, 120)) > 0.0005
        for _ in range(3):
            y, x = rng.integers(0, 110, 2)
            free[y : y + rng.integers(1, 12), x : x + rng.integers(1, 12)] = False
        blocked = ~free & (rng.random(free.shape) < 0.5)
        start = np.array([rng.uniform(0.0, 6.0), rng.uniform(0.0, 6.0), rng.uniform(-4, 4)])
        heading = rng.uniform(-math.pi, math.pi)
        s_m = np.arange(0.0, rng.uniform(0.05, 1.5), 0.05)
        poses = np.column_stack(
            [start[0] + s_m * math.cos(heading), start[1] + s_m * math.sin(heading),
             np.full(len(s_m), start[2])]
        )
        for assume in (False, True):
            occ = blocked if trial % 2 else None
            want = _poses_valid(poses, _ok_grid(free, ORIGIN, RES, fp), fp)
            if assume and not want[0]:
                freed = _assume_free_under(
                    free, ORIGIN, RES, poses[0], fp, planner.sweep_allowance_m, occ
                )
                want = _poses_valid(poses, _ok_grid(freed, ORIGIN, RES, fp), fp)
            got = planner.is_valid_path(
                poses, free, ORIGIN, RES, assume_start_free=assume, occupied_mask=occ
            )
            assert got == bool(want.all()), (trial, assume)
            verdicts.append(got)
    assert 0.2 < np.mean(verdicts) < 0.8  # both verdicts well represented


def test_bad_input_raises_value_error() -> None:
    planner = Planner(scenario())
    start = np.array([4.0, 4.0, 0.0])
    with pytest.raises(ValueError, match="free_mask"):
        planner.grow(open_grid().astype(np.uint8), ORIGIN, RES, start, seed=0)
    with pytest.raises(ValueError, match="start_pose"):
        planner.grow(open_grid(), ORIGIN, RES, np.array([9.0, 4.0, 0.0]), seed=0)
    with pytest.raises(ValueError, match="seed"):
        planner.grow(open_grid(), ORIGIN, RES, start, seed=-1)
    with pytest.raises(ValueError, match="resolution_m"):
        planner.grow(open_grid(), ORIGIN, 0.0, start, seed=0)


def test_no_nanobind_leak_warnings_at_exit() -> None:
    """A process that grows a tree and exits prints no nanobind 'leaked' warnings."""
    code = (
        "import numpy as np\n"
        "from tests.test_planner import scenario, open_grid\n"
        "from carexplore.plan.rrt import Planner\n"
        "p = Planner(scenario(node_limit=30))\n"
        "t = p.grow(open_grid(), np.zeros(2), 0.05, np.array([4.0, 4.0, 0.0]), seed=1)\n"
        "p.path_to(t, len(t.poses) - 1)\n"
        "print(len(t.poses))\n"
    )
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "30"
    assert "leaked" not in out.stderr, out.stderr


def disk_cells_free(free: np.ndarray, centre: np.ndarray, radius: float) -> bool:
    """True iff every cell whose square overlaps the disk is free (off-grid cells are not)."""
    ny, nx = free.shape
    ix = np.arange(
        int(math.floor((centre[0] - radius) / RES)) - 1,
        int(math.floor((centre[0] + radius) / RES)) + 2,
    )
    iy = np.arange(
        int(math.floor((centre[1] - radius) / RES)) - 1,
        int(math.floor((centre[1] + radius) / RES)) + 2,
    )
    gx, gy = np.meshgrid(ix, iy)
    dx = np.maximum(np.abs((gx + 0.5) * RES - centre[0]) - 0.5 * RES, 0.0)
    dy = np.maximum(np.abs((gy + 0.5) * RES - centre[1]) - 0.5 * RES, 0.0)
    hit = np.hypot(dx, dy) < radius - 1e-9
    hx, hy = gx[hit], gy[hit]
    if not ((hx >= 0) & (hx < nx) & (hy >= 0) & (hy < ny)).all():
        return False
    return bool(free[hy, hx].all())


def test_ground_robot_disk_stays_in_known_free_space() -> None:
    free = np.zeros((160, 160), dtype=bool)
    free[40:110, 30:120] = True
    free[70:75, 30:90] = False  # an occupied wall inside the pocket
    planner = Planner(scenario(node_limit=80, kind="ground"))
    tree = planner.grow(free, ORIGIN, RES, np.array([3.0, 2.8, 0.0]), seed=9)
    assert len(tree.poses) == 80
    r = planner.robot.radius_m + planner.cfg.margin_m
    for p in all_tree_poses(planner, tree):
        assert disk_cells_free(free, p[:2], r), p


def test_boxed_in_start_and_tiny_limits_return_quickly() -> None:
    """Unknown all round: the start's own footprint is taken as free, nothing else, so growth
    stalls (it does not spin until max_time_s); node_limit 1, the root alone, is refused."""
    planner = Planner(scenario(node_limit=50))
    start = np.array([4.0, 4.0, 7.0])  # yaw outside [-pi, pi]: wrapped
    tree = planner.grow(np.zeros((160, 160), bool), ORIGIN, RES, start, seed=1)
    stats = planner.last_stats
    assert stats is not None and stats.stalled and stats.start_assumed_free
    assert not stats.hit_time_cap and len(tree.poses) < 50
    assert tree.poses[0, 2] == pytest.approx(7.0 - 2 * math.pi)
    with pytest.raises(ValueError, match=r"planner\.node_limit: 1 must be >= 2"):
        scenario(node_limit=1)  # PlannerConfig checks itself: a root alone has no path


@pytest.mark.parametrize("yaw", [math.pi, -math.pi, 3 * math.pi])
def test_a_start_heading_exactly_minus_x_grows_a_full_tree(yaw) -> None:
    """yaw = +pi is outside OMPL's SO(2) bounds ([-pi, pi) in effect): such a start was
    skipped and the tree was the root alone. Every heading of -x grows the same full tree."""
    planner = Planner(scenario(node_limit=60))
    tree = planner.grow(open_grid(), ORIGIN, RES, np.array([4.0, 4.0, yaw]), seed=2)
    assert len(tree.poses) == 60
    assert tree.poses[0, 2] == -math.pi


def test_growth_ends_on_the_iteration_cap_and_is_reproducible():
    sc = scenario(node_limit=5000)
    sc = dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, max_iterations=300))
    planner = Planner(sc)
    free = open_grid()
    a = planner.grow(free, ORIGIN, RES, np.array([4.0, 4.0, 0.0]), seed=3)
    stats = planner.last_stats
    assert stats is not None and not stats.hit_time_cap and not stats.stalled
    assert stats.iterations <= 300 + 1 and len(a.poses) < 5000
    b = planner.grow(free, ORIGIN, RES, np.array([4.0, 4.0, 0.0]), seed=3)
    np.testing.assert_array_equal(a.poses, b.poses)
    np.testing.assert_array_equal(a.parent, b.parent)
    with pytest.raises(ValueError, match="max_iterations"):
        Planner(dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, max_iterations=0)))


def test_the_start_exemption_never_frees_a_known_obstacle() -> None:
    """A start pose next to unseen cells is exempt (the car stands there: the cells around its
    footprint count as free), but a post the map knows, within the exemption's reach and clear
    of the start's own footprint, stays an obstacle with `occupied_mask`: a pose beside it is
    invalid, and no tree sample comes closer to it than the validity rule allows."""
    planner = Planner(scenario())
    free = open_grid()
    start = np.array([4.0, 4.0, 0.0])
    free[int(3.9 / RES) : int(4.1 / RES), int(3.82 / RES)] = False  # unseen, behind the bumper
    post = (int(4.37 / RES), int(4.165 / RES))  # ~0.36 m left of the body's middle disk
    occupied = np.zeros_like(free)
    occupied[post] = True
    free[post] = False
    assert not planner.poses_valid(start[None], free, ORIGIN, RES)[0]  # exempt only
    assert planner.poses_valid(start[None], free | (~free & ~occupied), ORIGIN, RES)[0]
    # 0.18 m toward the post: the inflated box (half-width 0.2 m) then reaches y = 4.38, into it
    path = np.array([start, [4.0, 4.09, 0.0], [4.0, 4.18, 0.0]])
    assert planner.is_valid_path(path, free, ORIGIN, RES)  # without the mask: post freed
    assert not planner.is_valid_path(path, free, ORIGIN, RES, occupied_mask=occupied)
    tree = planner.grow(free, ORIGIN, RES, start, seed=3, occupied_mask=occupied)
    assert len(tree.poses) > 10
    seen_free = free | (~free & ~occupied)  # the unseen strip free, the post blocked
    assert planner.poses_valid(tree.samples, seen_free, ORIGIN, RES).all()
    with pytest.raises(ValueError, match="occupied_mask"):
        planner.is_valid_path(path, free, ORIGIN, RES, occupied_mask=occupied[:-1])
    # A post within the margin of the start's footprint: no edge leaves, the root stays.
    occupied[post] = False
    free[post] = True
    near_post = (int(4.24 / RES), int(4.165 / RES))
    occupied[near_post] = True
    free[near_post] = False
    tree = planner.grow(free, ORIGIN, RES, start, seed=3, occupied_mask=occupied)
    assert len(tree.poses) == 1 and tree.parent[0] == -1
    assert np.allclose(tree.poses[0], start)


def test_a_shortcut_past_the_check_cap_is_dropped_for_the_tree_path(
    open_tree: tuple[Planner, Tree], monkeypatch: pytest.MonkeyPatch
) -> None:
    """OMPL's rope shortcutting has no termination condition; past `_ROPE_MAX_CHECKS` validity
    checks every state is invalid, OMPL returns, and the car drives the tree path exactly as
    RRT* made it (counted in `rope_caps`). Under the cap the same call shortens the path."""
    from carexplore.plan import rrt

    planner, tree = open_tree
    free = open_grid()
    v = int(np.argmax(tree.cost_m))
    want = planner.path_to(tree, v)
    before = planner.rope_caps
    short = planner.shortcut_path(tree, v, free, ORIGIN, RES)
    assert _arc_m(short[0]) < _arc_m(want[0]) and planner.rope_caps == before
    monkeypatch.setattr(rrt, "_ROPE_MAX_CHECKS", 5)
    got = planner.shortcut_path(tree, v, free, ORIGIN, RES)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    assert planner.rope_caps == before + 1


# -- attractors: goal-biased samples (planner.attractor_bias) ------------------------------


def _door_planner(bias: float) -> Planner:
    sc = scenario(node_limit=80)
    return Planner(dataclasses.replace(sc, planner=dataclasses.replace(sc.planner,
                                                                       attractor_bias=bias)))


def _door_map() -> np.ndarray:
    """`wall_map` with a 0.9 m door at x in [5.5, 6.4)."""
    return wall_map(6.4)


_BEYOND = np.array([[5.95, 5.5, math.pi / 2], [5.95, 6.5, math.pi / 2], [5.0, 6.0, 0.0],
                    [7.0, 6.0, -math.pi]])


def test_attractors_pull_the_tree_through_a_door_and_it_stays_valid() -> None:
    """Poses beyond a door as attractors: over four seeds more vertices lie beyond it with the
    bias than without; every pose of the pulled trees is on free cells; same seed, same tree."""
    free, start = _door_map(), np.array([3.0, 2.0, 0.0])
    beyond = {}
    for bias in (0.0, 0.3):
        planner = _door_planner(bias)
        trees = [planner.grow(free, ORIGIN, RES, start, seed=s, attractors=_BEYOND)
                 for s in range(4)]
        beyond[bias] = sum(int((t.poses[:, 1] > 4.1).sum()) for t in trees)
        if bias > 0:
            for t in trees:
                for p in all_tree_poses(planner, t):
                    assert box_cells_free(free, p, planner.robot, planner.cfg.margin_m), p
            # Fixed attractor samples made duplicate vertices, and the same seed then grew
            # different trees in 7 of 12 repeats: every vertex is distinct, every repeat equal.
            for t in trees:
                assert len(np.unique(t.poses, axis=0)) == len(t.poses)
            for _ in range(6):
                again = planner.grow(free, ORIGIN, RES, start, seed=2, attractors=_BEYOND)
                np.testing.assert_array_equal(trees[2].poses, again.poses)
    assert beyond[0.3] > 1.5 * beyond[0.0], beyond


def test_without_the_bias_attractors_change_nothing() -> None:
    free, start = _door_map(), np.array([3.0, 2.0, 0.0])
    planner = _door_planner(0.0)
    a = planner.grow(free, ORIGIN, RES, start, seed=5, attractors=_BEYOND)
    b = planner.grow(free, ORIGIN, RES, start, seed=5)
    np.testing.assert_array_equal(a.poses, b.poses)
    c = _door_planner(0.3).grow(free, ORIGIN, RES, start, seed=5, attractors=np.empty((0, 3)))
    np.testing.assert_array_equal(a.poses, c.poses)  # no attractor: no bias


@pytest.mark.parametrize("bad", [np.zeros((3, 2)), np.array([[1.0, np.nan, 0.0]]), np.zeros(3)])
def test_bad_attractors_raise(bad) -> None:
    with pytest.raises(ValueError, match="attractors"):
        _door_planner(0.3).grow(_door_map(), ORIGIN, RES, np.array([3.0, 2.0, 0.0]), seed=0,
                                attractors=bad)
