"""Beam traversal: closed forms, the brute-force reference, fine sampling, stop_tolerance."""

import math

import numpy as np
import numpy.testing as npt
import pytest
from numba import njit

from carexplore.mapping.raycast import (
    BeamBatch,
    _dda,
    dda_beam,
    max_cells,
    traverse,
    traverse_uniform,
)
from tests import naive as naive_grid

RES = 0.1  # [m]
ORIGIN = (-1.0, -2.0)  # [m] a grid not at the origin, to catch offset mistakes
SHAPE = (40, 50)  # (ny, nx): x in [-1, 4), y in [-2, 2)


def _random_prob(seed, shape=SHAPE):
    return np.random.default_rng(seed).uniform(0.0, 1.0, shape)


def _centre(iy, ix):
    return ORIGIN[0] + (ix + 0.5) * RES, ORIGIN[1] + (iy + 0.5) * RES


def _row(batch: BeamBatch, b: int):
    k = int(batch.n[b])
    return batch.cells[b, :k], batch.edges[b, : k + 1], batch.p[b, :k]


@pytest.mark.parametrize(
    ("angle", "d_iy", "d_ix"),
    [(0.0, 0, 1), (math.pi / 2, 1, 0), (math.pi, 0, -1), (-math.pi / 2, -1, 0)],
)
def test_axis_aligned_beam_from_cell_centre(angle, d_iy, d_ix):
    prob = _random_prob(0)
    iy, ix = 20, 25
    x, y = _centre(iy, ix)
    batch = traverse(prob, ORIGIN, RES, [x], [y], [angle], 1.0)
    cells, edges, p = _row(batch, 0)
    # 0.5 cell to the first boundary, then one cell per 0.1 m; 1.0 m ends mid-cell: 11 cells.
    expected_cells = [(iy + k * d_iy) * SHAPE[1] + ix + k * d_ix for k in range(11)]
    npt.assert_array_equal(cells, expected_cells)
    npt.assert_allclose(edges, [0.0, *(0.05 + 0.1 * np.arange(10)), 1.0], atol=1e-12)
    npt.assert_array_equal(p, prob.ravel()[expected_cells])


def test_diagonal_beam_steps_through_corners():
    prob = _random_prob(1)
    iy, ix = 5, 5
    x, y = _centre(iy, ix)
    batch = traverse(prob, ORIGIN, RES, [x], [y], [math.pi / 4], 2.0)
    cells, edges, _ = _row(batch, 0)
    # Through the corners: the diagonal cells only, boundaries every sqrt(2) * 0.1 m.
    k = np.arange(len(cells))
    npt.assert_array_equal(cells, (iy + k) * SHAPE[1] + ix + k)
    half_diag = math.sqrt(2.0) * RES / 2
    expected = [0.0, *(half_diag + math.sqrt(2.0) * RES * np.arange(len(cells) - 1)), 2.0]
    npt.assert_allclose(edges, expected, atol=1e-12)
    assert np.all(np.diff(edges) > 0.0)


def test_beam_leaving_the_grid_ends_at_the_edge():
    prob = _random_prob(2)
    x, y = _centre(3, 47)  # 0.25 m from the right edge x = 4
    batch = traverse(prob, ORIGIN, RES, [x], [y], [0.0], 3.0)
    cells, edges, _ = _row(batch, 0)
    npt.assert_array_equal(cells, [3 * 50 + 47, 3 * 50 + 48, 3 * 50 + 49])
    npt.assert_allclose(edges[-1], 0.25, atol=1e-12)
    # Padding: p = 0, cells = -1, edges repeat the last boundary.
    k = int(batch.n[0])
    assert np.all(batch.cells[0, k:] == -1) and np.all(batch.p[0, k:] == 0.0)
    assert np.all(batch.edges[0, k:] == edges[-1])


def test_sensor_outside_the_grid_gives_an_empty_beam():
    prob = _random_prob(3)
    batch = traverse(prob, ORIGIN, RES, [-1.5, 0.0], [0.0, 0.0], [0.0, 0.0], 1.0)
    assert batch.n[0] == 0 and batch.edges[0, 0] == 0.0 and batch.cells[0, 0] == -1
    assert batch.n[1] > 0


def test_sensor_on_a_boundary_heading_away_skips_the_zero_length_cell():
    prob = _random_prob(4)
    x = ORIGIN[0] + 10 * RES  # on the boundary between columns 9 and 10
    y = _centre(7, 0)[1]
    batch = traverse(prob, ORIGIN, RES, [x], [y], [math.pi], 0.35)
    cells, edges, _ = _row(batch, 0)
    npt.assert_array_equal(cells, [7 * 50 + 9, 7 * 50 + 8, 7 * 50 + 7, 7 * 50 + 6])
    npt.assert_allclose(edges, [0.0, 0.1, 0.2, 0.3, 0.35], atol=1e-12)


def _random_rays(seed, n_rays):
    rng = np.random.default_rng(seed)
    xs = rng.uniform(ORIGIN[0], ORIGIN[0] + SHAPE[1] * RES, n_rays)
    ys = rng.uniform(ORIGIN[1], ORIGIN[1] + SHAPE[0] * RES, n_rays)
    angles = rng.uniform(-math.pi, math.pi, n_rays)
    return xs, ys, angles


def test_traverse_matches_the_brute_force_reference_on_random_rays():
    prob = _random_prob(5)
    xs, ys, angles = _random_rays(6, 300)
    # A few exact corner and axis cases among them.
    xs[:4] = _centre(10, 10)[0]
    ys[:4] = _centre(10, 10)[1]
    angles[:4] = [math.pi / 4, 3 * math.pi / 4, -math.pi / 4, math.pi / 2]
    batch = traverse(prob, ORIGIN, RES, xs, ys, angles, 3.0)
    assert batch.p.shape[1] == max_cells(3.0, RES) and batch.edges.shape[1] == batch.p.shape[1] + 1
    for b in range(len(xs)):
        cells, edges, p = _row(batch, b)
        ref_cells, ref_edges, ref_p = naive_grid.traverse_beam(
            prob, ORIGIN, RES, xs[b], ys[b], angles[b], 3.0
        )
        npt.assert_array_equal(cells, ref_cells)
        npt.assert_allclose(edges, ref_edges, atol=1e-9)
        npt.assert_array_equal(p, ref_p)
        assert np.all(np.diff(edges) > 0.0)
        assert edges[-1] <= 3.0


def test_traverse_agrees_with_fine_sampling_of_the_ray():
    """Every point sampled along the ray every 1e-4 m lies in the cell that covers its distance."""
    prob = _random_prob(7)
    xs, ys, angles = _random_rays(8, 40)
    batch = traverse(prob, ORIGIN, RES, xs, ys, angles, 3.0)
    t = np.arange(0.5e-4, 3.0, 1e-4)
    for b in range(len(xs)):
        cells, edges, _ = _row(batch, b)
        ts = t[t < edges[-1]]
        ts = ts[np.min(np.abs(ts[:, None] - edges[None, :]), axis=1) > 1e-9]
        ix = np.floor((xs[b] + ts * math.cos(angles[b]) - ORIGIN[0]) / RES).astype(int)
        iy = np.floor((ys[b] + ts * math.sin(angles[b]) - ORIGIN[1]) / RES).astype(int)
        k = np.searchsorted(edges, ts, side="right") - 1
        npt.assert_array_equal(cells[k], iy * SHAPE[1] + ix)
        # The beam ends at the range or at the grid's edge.
        end = xs[b] + edges[-1] * math.cos(angles[b]), ys[b] + edges[-1] * math.sin(angles[b])
        at_edge = (
            min(
                abs(end[0] - ORIGIN[0]),
                abs(end[0] - ORIGIN[0] - SHAPE[1] * RES),
                abs(end[1] - ORIGIN[1]),
                abs(end[1] - ORIGIN[1] - SHAPE[0] * RES),
            )
            < 1e-9
        )
        assert at_edge or edges[-1] == 3.0


def test_stop_tolerance_cuts_after_the_first_cell_below_it():
    prob = np.full(SHAPE, 0.5)
    x, y = _centre(20, 0)
    # P(pass k cells) = 0.5^k; below 1e-3 first at k = 10.
    batch = traverse(prob, ORIGIN, RES, [x], [y], [0.0], 3.0, stop_tolerance=1e-3)
    assert batch.n[0] == 10
    npt.assert_allclose(batch.edges[0, 10], 0.95, atol=1e-12)
    assert traverse(prob, ORIGIN, RES, [x], [y], [0.0], 3.0).n[0] == 31
    # A near-certain wall stops the beam at the wall.
    prob = np.full(SHAPE, 0.01)
    prob[:, 6] = 0.9999
    batch = traverse(prob, ORIGIN, RES, [x], [y], [0.0], 3.0, stop_tolerance=1e-3)
    assert batch.n[0] == 7 and batch.cells[0, 6] == 20 * 50 + 6


def test_stop_tolerance_matches_the_reference():
    prob = _random_prob(9) ** 4  # mostly low, a few high: beams stop at varied depths
    xs, ys, angles = _random_rays(10, 100)
    batch = traverse(prob, ORIGIN, RES, xs, ys, angles, 3.0, stop_tolerance=0.05)
    assert batch.p.shape[1] == batch.n.max() < max_cells(3.0, RES)  # sized to the longest beam
    for b in range(len(xs)):
        cells, edges, _ = _row(batch, b)
        ref_cells, ref_edges, _ = naive_grid.traverse_beam(
            prob, ORIGIN, RES, xs[b], ys[b], angles[b], 3.0, stop_tolerance=0.05
        )
        npt.assert_array_equal(cells, ref_cells)
        npt.assert_allclose(edges, ref_edges, atol=1e-9)


def test_uniform_cells_have_equal_width_and_midpoint_cells():
    prob = _random_prob(11)
    xs, ys, angles = _random_rays(12, 50)
    step = 0.04
    batch = traverse_uniform(prob, ORIGIN, RES, xs, ys, angles, 1.0, step)
    assert batch.p.shape[1] == 25
    for b in range(len(xs)):
        cells, edges, p = _row(batch, b)
        npt.assert_allclose(np.diff(edges), step, atol=1e-12)
        mid = 0.5 * (edges[:-1] + edges[1:])
        ix = np.floor((xs[b] + mid * math.cos(angles[b]) - ORIGIN[0]) / RES).astype(int)
        iy = np.floor((ys[b] + mid * math.sin(angles[b]) - ORIGIN[1]) / RES).astype(int)
        npt.assert_array_equal(cells, iy * SHAPE[1] + ix)
        npt.assert_array_equal(p, prob.ravel()[cells])
        if len(cells) < 25:  # cut short: the next midpoint is outside the grid
            t = (len(cells) + 0.5) * step
            nx_ = math.floor((xs[b] + t * math.cos(angles[b]) - ORIGIN[0]) / RES)
            ny_ = math.floor((ys[b] + t * math.sin(angles[b]) - ORIGIN[1]) / RES)
            assert not (0 <= nx_ < SHAPE[1] and 0 <= ny_ < SHAPE[0])


def test_uniform_stop_tolerance():
    prob = np.full(SHAPE, 0.5)
    x, y = _centre(20, 0)
    batch = traverse_uniform(prob, ORIGIN, RES, [x], [y], [0.0], 3.0, 0.05, stop_tolerance=1e-3)
    assert batch.n[0] == 10  # 0.5^10 < 1e-3 <= 0.5^9, two samples per grid cell


@pytest.mark.parametrize(
    "kwargs",
    [
        {"prob": np.zeros(5)},
        {"prob": np.full((4, 4), 1.5)},
        {"resolution_m": 0.0},
        {"range_m": -1.0},
        {"x_m": [0.0, 1.0]},
        {"stop_tolerance": -0.1},
        {"angle_rad": [np.nan]},
    ],
)
def test_bad_input_raises_value_error(kwargs):
    args = {
        "prob": np.zeros((4, 4)),
        "origin_xy_m": (0.0, 0.0),
        "resolution_m": 0.1,
        "x_m": [0.2],
        "y_m": [0.2],
        "angle_rad": [0.0],
        "range_m": 1.0,
    }
    stop = kwargs.pop("stop_tolerance", 0.0)
    args.update(kwargs)
    with pytest.raises(ValueError):
        traverse(**args, stop_tolerance=stop)


def test_uniform_bad_step_raises():
    with pytest.raises(ValueError, match="step_m"):
        traverse_uniform(np.zeros((4, 4)), (0.0, 0.0), 0.1, [0.2], [0.2], [0.0], 1.0, 0.0)


# Not cached: numba does not notice when a cached caller's callee in another file changes.
@njit(cache=False)
def _trace_both(prob, x0, y0, res, xs, ys, angles, length, tol, cap, geometry_only, out_n):
    """Run raycast._dda and raycast.dda_beam on each ray into cap-sized buffers pre-filled with
    -7; out_n[b] = (n_ref, n_fast); returns the first ray whose outputs differ, or -1."""
    ny, nx = prob.shape
    flat = prob.ravel()
    cells_r = np.full(cap, -7, dtype=np.int64)
    cells_f = np.full(cap, -7, dtype=np.int64)
    edges_r, edges_f = np.full(cap + 1, -7.0), np.full(cap + 1, -7.0)
    p_r, p_f = np.full(cap, -7.0), np.full(cap, -7.0)
    for b in range(xs.shape[0]):
        cells_r[:] = -7
        cells_f[:] = -7
        edges_r[:] = -7.0
        edges_f[:] = -7.0
        p_r[:] = -7.0
        p_f[:] = -7.0
        if geometry_only:
            n_r = _dda(ny, nx, x0, y0, res, xs[b], ys[b], angles[b], length, None, tol,
                       cells_r, edges_r, None)  # fmt: skip
            n_f = dda_beam(ny, nx, x0, y0, res, xs[b], ys[b], angles[b], length, None, tol,
                            cells_f, edges_f, None)  # fmt: skip
        else:
            n_r = _dda(ny, nx, x0, y0, res, xs[b], ys[b], angles[b], length, flat, tol,
                       cells_r, edges_r, p_r)  # fmt: skip
            n_f = dda_beam(ny, nx, x0, y0, res, xs[b], ys[b], angles[b], length, flat, tol,
                            cells_f, edges_f, p_f)  # fmt: skip
        out_n[b, 0] = n_r
        out_n[b, 1] = n_f
        # everything written, padding included, must be the same bits
        for j in range(cap):
            if cells_r[j] != cells_f[j] or not (p_r[j] == p_f[j]):
                return b
        for j in range(cap + 1):
            if not (edges_r[j] == edges_f[j]):
                return b
        if n_r != n_f:
            return b
    return -1


@pytest.mark.parametrize("seed", range(6))
def test_dda_fast_is_bit_identical_to_dda(seed):
    """The fast traversal on rays made to hit every special case: sensors on cell boundaries and
    corners, rays along axes and diagonals (corner crossings, ties), tiny angle offsets, rays
    from outside the grid, short and long ranges, stop tolerances that cut, small caps."""
    rng = np.random.default_rng(100 + seed)
    k = 20_000
    prob = _random_prob(seed) ** 3
    frac = rng.choice([0.0, 0.5, 0.25, 1e-17, 1.0 - 1e-16, 1e-9], k)
    frac = np.where(rng.random(k) < 0.3, rng.random(k), frac)
    xs = ORIGIN[0] + RES * (rng.integers(-2, SHAPE[1] + 2, k) + frac)
    ys = ORIGIN[1] + RES * (rng.integers(-2, SHAPE[0] + 2, k) + rng.permutation(frac))
    special = np.array([0.0, 1.0, 2.0, 3.0, 0.5, 1.5, -0.5, -1.5]) * (math.pi / 2)
    special = np.concatenate([special, [math.atan2(1, 2), math.atan2(2, 1), math.atan2(1, 3)]])
    angles = rng.choice(special, k) + rng.choice([0.0, 0.0, 1e-15, -1e-15, 1e-9, 1e-12], k)
    angles = np.where(rng.random(k) < 0.4, rng.uniform(-4.0, 4.0, k), angles)
    length = float(rng.choice([0.05, 0.1, 0.37, 1.0, 3.0, 10.0]))
    tol = float(rng.choice([0.0, 1e-4, 0.3]))
    cap = int(rng.choice([1, 4, max_cells(length, RES)]))
    out_n = np.zeros((k, 2), dtype=np.int64)
    for geometry_only in (False, True):
        bad = _trace_both(
            prob, *ORIGIN, RES, xs, ys, angles, length, tol, cap, geometry_only, out_n
        )
        assert bad == -1, (
            f"ray {bad}: x={xs[bad]!r} y={ys[bad]!r} angle={angles[bad]!r} length={length} "
            f"tol={tol} cap={cap} geometry_only={geometry_only} n={out_n[bad]}"
        )
    assert out_n[:, 0].max() >= min(cap, 2)  # the rays did go somewhere


@pytest.mark.parametrize("seed", [0, 1])
def test_a_mark_stops_the_beam_at_the_first_shared_cell(seed):
    """dda_beam / sample_beam with a mark stop at the first cell whose hit probability (summed
    over a cell's visits for constant steps) and mark both exceed the threshold, return -n, and
    leave the cells before it as the unmarked traversal does."""
    from carexplore.mapping.raycast import max_cells, sample_beam

    rng = np.random.default_rng(seed)
    ny, nx, res = 30, 40, 0.1
    flat = rng.uniform(0.0, 1.0, ny * nx)
    mark = np.where(rng.random(ny * nx) < 0.3, 0.5, 0.0)
    thr = 0.1
    cap = max_cells(2.5, res)
    stopped = 0
    for _ in range(300):
        x, y = rng.uniform(0.2, 3.8), rng.uniform(0.2, 2.8)
        ang = rng.uniform(-math.pi, math.pi)
        for kind in ("dda", "uniform"):
            bufs = [np.empty(cap, np.int64), np.empty(cap + 1), np.empty(cap)]
            ref = [np.empty(cap, np.int64), np.empty(cap + 1), np.empty(cap)]
            if kind == "dda":
                n_ref = dda_beam(ny, nx, 0.0, 0.0, res, x, y, ang, 2.5, flat, 0.0, *ref)
                n = dda_beam(ny, nx, 0.0, 0.0, res, x, y, ang, 2.5, flat, 0.0, *bufs, mark, thr)
            else:
                own = np.zeros(ny * nx)
                n_ref = sample_beam(ny, nx, 0.0, 0.0, res, x, y, ang, 25, res, flat, 0.0, *ref)
                n = sample_beam(
                    ny, nx, 0.0, 0.0, res, x, y, ang, 25, res, flat, 0.0, *bufs, own, mark, thr
                )
            # the first shared cell of the whole beam, by brute force
            acc = {}
            passes = 1.0
            first = None
            for j in range(n_ref):
                c = int(ref[0][j])
                acc[c] = acc.get(c, 0.0) + ref[2][j] * passes
                passes *= 1.0 - ref[2][j]
                if acc[c] > thr and mark[c] > thr:
                    first = j
                    break
            if first is None:
                assert n == n_ref
            else:
                stopped += 1
                assert n == -(first + 1)
            k = abs(n)
            assert np.array_equal(bufs[0][:k], ref[0][:k])
            assert np.array_equal(bufs[1][: k + 1], ref[1][: k + 1])
    assert stopped > 50
