"""Occupancy grid: Eq. (1) updates by hand and against the reference, entropy, masks, frontiers."""

import math

import numpy as np
import numpy.testing as npt
import pytest

from carexplore.config import MapConfig
from carexplore.mapping.grid import OccupancyGrid
from tests import naive as naive_grid

L_EMP = math.log(1.0 / 1.5)
L_OCC = math.log(1.5)


def _room_scan(x, y, angles, room, range_m):
    """Exact ranges from (x, y) to the walls of the rectangle room = (xmin, ymin, xmax, ymax)."""
    dx, dy = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        tx = np.where(dx > 0, (room[2] - x) / dx, (room[0] - x) / dx)
        ty = np.where(dy > 0, (room[3] - y) / dy, (room[1] - y) / dy)
    t = np.minimum(np.where(dx != 0, tx, np.inf), np.where(dy != 0, ty, np.inf))
    is_max = t > range_m
    return np.where(is_max, range_m, t), is_max


def test_shape_follows_bounds_and_resolution():
    grid = OccupancyGrid((0.0, 0.0, 4.0, 3.0), MapConfig(resolution_m=0.05))
    assert grid.shape == (60, 80) and grid.logodds.shape == (60, 80) and grid.size == 4800
    assert np.all(grid.logodds == 0.0)
    grid = OccupancyGrid((-1.0, 2.0, 0.01, 3.0), MapConfig(resolution_m=0.1))
    assert grid.shape == (10, 11)  # ceil(1.01 / 0.1) = 11 columns
    npt.assert_array_equal(grid.origin_xy_m, [-1.0, 2.0])


def test_a_known_scan_gives_the_hand_computed_logodds():
    grid = OccupancyGrid((0.0, 0.0, 10.0, 10.0), MapConfig(resolution_m=1.0))
    # Beam 1 along +x hits at 3.5 m: cells x = 0, 1, 2 empty, x = 3 occupied, beyond untouched.
    # Beam 2 along +y is a max-range return at 4 m: cells y = 0..4 empty.
    grid.update_scan(0.5, 0.5, [0.0, math.pi / 2], [3.5, 4.0], [False, True], 4.0)
    expected = np.zeros((10, 10))
    expected[0, 0] = L_EMP + L_EMP  # both beams cross the sensor's cell: one update each
    expected[0, 1:3] = L_EMP
    expected[0, 3] = L_OCC
    expected[1:5, 0] = L_EMP
    npt.assert_array_equal(grid.logodds, expected)
    probs = grid.probabilities()
    npt.assert_allclose(probs[0, 3], 0.6)  # odds 1.5
    npt.assert_allclose(probs[0, 1], 0.4)  # odds 1 / 1.5
    assert probs[5, 5] == 0.5


def test_logodds_are_clamped():
    cfg = MapConfig(resolution_m=1.0, logodds_min=-1.0, logodds_max=1.0)
    grid = OccupancyGrid((0.0, 0.0, 5.0, 5.0), cfg)
    for _ in range(5):
        grid.update_scan(0.5, 0.5, [0.0], [2.5], [False], 4.0)
    assert grid.logodds[0, 0] == -1.0 and grid.logodds[0, 1] == -1.0
    assert grid.logodds[0, 2] == 1.0


def test_clamp_then_increment_order():
    cfg = MapConfig(resolution_m=1.0, logodds_min=-1.0, logodds_max=1.0)
    grid = OccupancyGrid((0.0, 0.0, 5.0, 1.0), cfg)
    # Three beams pass cell x = 1 (three empty updates, clamped at -1), then one hits in it.
    grid.update_scan(0.5, 0.5, [0.0, 0.0, 0.0, 0.0], [3.5, 3.5, 3.5, 1.5], [False] * 4, 4.0)
    npt.assert_allclose(grid.logodds[0, 1], -1.0 + L_OCC, atol=1e-15)
    assert grid.logodds[0, 0] == -1.0  # four empty updates, clamped
    assert grid.logodds[0, 3] == 1.0  # three occupied updates, 3 log 1.5 > 1: clamped


def test_update_matches_the_reference_on_random_scans():
    cfg = MapConfig(resolution_m=0.1, logodds_min=-2.0, logodds_max=2.0)
    grid = OccupancyGrid((-1.0, -2.0, 4.0, 2.0), cfg)
    rng = np.random.default_rng(0)
    ref = grid.logodds.copy()
    for _ in range(4):
        b = 150
        xs = rng.uniform(-0.9, 3.9, b)  # per-beam sensor positions, all inside the grid
        ys = rng.uniform(-1.9, 1.9, b)
        angles = rng.uniform(-math.pi, math.pi, b)
        ranges = rng.uniform(0.0, 3.0, b)  # some hits fall outside the grid
        is_max = rng.uniform(size=b) < 0.2
        grid.update_scan(xs, ys, angles, ranges, is_max, 3.0)
        ref = naive_grid.update_scan(
            ref, grid.origin_xy_m, 0.1, xs, ys, angles, ranges, is_max, 3.0, cfg
        )
        npt.assert_array_equal(grid.logodds, ref)
    assert (grid.logodds > 0).any() and (grid.logodds < 0).any()


def test_sensor_outside_the_grid_changes_nothing():
    grid = OccupancyGrid((0.0, 0.0, 2.0, 2.0), MapConfig(resolution_m=0.1))
    grid.update_scan(-0.5, 1.0, [0.0], [1.0], [False], 3.0)
    assert np.all(grid.logodds == 0.0)


def test_unknown_entropy_is_ln2_per_cell():
    grid = OccupancyGrid((0.0, 0.0, 3.0, 2.0), MapConfig(resolution_m=0.05))
    npt.assert_allclose(grid.entropy(), 60 * 40 * math.log(2.0), rtol=1e-12)
    single = OccupancyGrid((0.0, 0.0, 0.05, 0.05), MapConfig(resolution_m=0.05))
    npt.assert_allclose(single.entropy(), math.log(2.0), rtol=1e-15)


def test_entropy_matches_the_reference():
    grid = OccupancyGrid((0.0, 0.0, 2.0, 2.0), MapConfig(resolution_m=0.1))
    rng = np.random.default_rng(1)
    grid.logodds[:] = rng.normal(0.0, 4.0, grid.shape)
    grid.logodds[0, :5] = [0.0, 6.0, -6.0, 40.0, -40.0]
    npt.assert_allclose(grid.entropy(), naive_grid.entropy(grid.logodds), rtol=1e-12)


def test_entropy_never_rises_over_repeated_consistent_scans():
    cfg = MapConfig(resolution_m=0.05)
    grid = OccupancyGrid((0.0, 0.0, 4.0, 4.0), cfg)
    room = (0.33, 0.41, 3.62, 3.27)  # walls off the cell boundaries
    angles = np.linspace(-math.radians(115), math.radians(115), 920) + 0.3
    ranges, is_max = _room_scan(1.2, 1.7, angles, room, 3.0)
    last_total = grid.entropy()
    last_abs = np.abs(grid.logodds)
    for _ in range(25):
        grid.update_scan(1.2, 1.7, angles, ranges, is_max, 3.0)
        total = grid.entropy()
        assert total <= last_total + 1e-9
        # Per cell: repeating one scan is a monotone map of each cell's log-odds, so |l| grows.
        assert np.all(np.abs(grid.logodds) >= last_abs)
        last_total, last_abs = total, np.abs(grid.logodds)
    assert last_total < 0.9 * 80 * 80 * math.log(2.0)


def test_known_fraction_rises_as_scans_accumulate():
    cfg = MapConfig(resolution_m=0.05)
    grid = OccupancyGrid((0.0, 0.0, 6.0, 3.0), cfg)
    room = (0.22, 0.31, 5.77, 2.68)
    # Truly free: cells wholly inside the room. Those only ever get empty updates (a cell the wall
    # crosses can also hold hit points), so the known fraction can only grow.
    c = grid.cell_centers()
    h = 0.5 * grid.resolution_m
    truth = (
        (c[..., 0] - h > room[0])
        & (c[..., 0] + h < room[2])
        & (c[..., 1] - h > room[1])
        & (c[..., 1] + h < room[3])
    )
    angles_rel = np.linspace(-math.radians(115), math.radians(115), 920)
    fractions = [grid.known_fraction(truth)]
    for x in np.linspace(0.6, 5.4, 9):
        ranges, is_max = _room_scan(x, 1.5, angles_rel, room, 3.0)
        for _ in range(3):
            grid.update_scan(x, 1.5, angles_rel, ranges, is_max, 3.0)
        fractions.append(grid.known_fraction(truth))
    assert fractions[0] == 0.0
    assert np.all(np.diff(fractions) >= 0.0)
    assert fractions[-1] > 0.9
    # Beams stop at the walls: cells wholly outside the room are never updated.
    outside = (
        (c[..., 0] + h < room[0])
        | (c[..., 0] - h > room[2])
        | (c[..., 1] + h < room[1])
        | (c[..., 1] - h > room[3])
    )
    assert outside.any() and np.all(grid.logodds[outside] == 0.0)


def test_masks_partition_the_cells_by_the_thresholds():
    cfg = MapConfig(resolution_m=1.0, p_free=0.25, p_occupied=0.75)
    grid = OccupancyGrid((0.0, 0.0, 5.0, 1.0), cfg)
    # o = 0.2, 0.3, 0.5, 0.7, 0.8
    grid.logodds[0] = [math.log(o / (1 - o)) for o in (0.2, 0.3, 0.5, 0.7, 0.8)]
    npt.assert_array_equal(grid.free_mask()[0], [True, False, False, False, False])
    npt.assert_array_equal(grid.occupied_mask()[0], [False, False, False, False, True])
    npt.assert_array_equal(grid.unknown_mask()[0], [False, True, True, True, False])


def test_frontier_on_a_hand_made_map():
    grid = OccupancyGrid((0.0, 0.0, 5.0, 4.0), MapConfig(resolution_m=1.0))
    f, o, u = -3.0, 3.0, 0.0
    # Rows listed top (iy = 3) to bottom (iy = 0).
    grid.logodds[:] = np.array(
        [
            [u, u, u, o, o],
            [f, f, f, f, o],
            [f, f, f, f, o],
            [o, o, f, f, u],
        ]
    )[::-1]
    expected = np.array(
        [
            [0, 0, 0, 0, 0],
            [1, 1, 1, 0, 0],  # below the unknown cells
            [0, 0, 0, 0, 0],
            [0, 0, 0, 1, 0],  # left of the unknown corner cell
        ],
        dtype=bool,
    )[::-1]
    npt.assert_array_equal(grid.frontier_mask(), expected)


def test_frontier_matches_the_reference_on_random_maps():
    grid = OccupancyGrid((0.0, 0.0, 3.0, 2.0), MapConfig(resolution_m=0.1))
    grid.logodds[:] = np.random.default_rng(2).choice([-3.0, 0.0, 3.0], size=grid.shape)
    ref = naive_grid.frontier_mask(grid.free_mask(), grid.unknown_mask())
    npt.assert_array_equal(grid.frontier_mask(), ref)
    assert ref.any()


def test_world_to_cell_and_cell_centers_agree():
    grid = OccupancyGrid((-1.0, 0.5, 2.0, 2.5), MapConfig(resolution_m=0.1))
    centres = grid.cell_centers()
    assert centres.shape == (*grid.shape, 2)
    iy, ix = grid.world_to_cell(centres[..., 0], centres[..., 1])
    npt.assert_array_equal(iy, np.arange(grid.shape[0])[:, None] * np.ones(grid.shape[1], int))
    npt.assert_array_equal(ix, np.ones(grid.shape[0], int)[:, None] * np.arange(grid.shape[1]))
    assert grid.world_to_cell(-1.0, 0.5) == (0, 0)
    assert grid.world_to_cell(-1.05, 0.55) == (0, -1)
    assert not grid.in_grid(*grid.world_to_cell(-1.05, 0.55))


@pytest.mark.parametrize(
    ("bounds", "cfg"),
    [
        ((0.0, 0.0, 0.0, 1.0), {}),
        ((0.0, 0.0, 1.0, 1.0), {"resolution_m": 0.0}),
        ((0.0, 0.0, 1.0, 1.0), {"delta_occ": 0.9}),
        ((0.0, 0.0, 1.0, 1.0), {"p_free": 0.6}),
    ],
)
def test_bad_configuration_raises(bounds, cfg):
    with pytest.raises(ValueError):  # MapConfig checks its own fields; the grid its bounds
        OccupancyGrid(bounds, MapConfig(**cfg))


def test_bad_scan_input_raises():
    grid = OccupancyGrid((0.0, 0.0, 1.0, 1.0), MapConfig(resolution_m=0.1))
    with pytest.raises(ValueError, match="ranges_m"):
        grid.update_scan(0.5, 0.5, [0.0, 1.0], [0.3], [False], 3.0)
    with pytest.raises(ValueError, match="ranges_m"):
        grid.update_scan(0.5, 0.5, [0.0], [np.nan], [False], 3.0)
    with pytest.raises(ValueError, match="x_m"):
        grid.update_scan([0.5, 0.4, 0.3], 0.5, [0.0, 1.0], [0.3, 0.3], [False, False], 3.0)
    with pytest.raises(ValueError, match="truth_free"):
        grid.known_fraction(np.ones((3, 3), bool))


def test_frontier_needs_never_observed_neighbours_not_merely_uncertain_ones():
    grid = OccupancyGrid((0.0, 0.0, 5.0, 1.0), MapConfig(resolution_m=1.0))
    grid.logodds[:] = -5.0  # all known free ...
    grid.logodds[0, 2] = 0.3  # ... but one uncertain cell (observed: hits and misses)
    grid.logodds[0, 4] = 0.0  # ... and one never observed
    assert 0.25 < grid.probabilities()[0, 2] < 0.75  # uncertain by the p thresholds
    npt.assert_array_equal(grid.frontier_mask()[0], [False, False, False, True, False])
