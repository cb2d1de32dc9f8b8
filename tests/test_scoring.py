"""Tree scoring with the Charrow et al. independence rule: reference, closed cases, invariants."""

import math
from dataclasses import dataclass

import numpy as np
import numpy.testing as npt
import pytest

from carexplore.mapping.raycast import BeamBatch, traverse, traverse_uniform
from carexplore.plan.scoring import location_batch, score_tree
from tests import naive as naive_grid

RES = 0.1  # [m]
ORIGIN = (0.0, 0.0)


@dataclass(frozen=True)
class FakeTree:
    """The attributes of carexplore.plan.tree.Tree that scoring reads."""

    poses: np.ndarray
    parent: np.ndarray
    cost_m: np.ndarray
    samples: np.ndarray
    sample_vertex: np.ndarray
    vertex_samples_start: np.ndarray
    vertex_samples_count: np.ndarray
    child_start: np.ndarray
    child_index: np.ndarray


def _make_tree(parent, counts, samples=None, rng=None, shuffle_blocks=False):
    """A FakeTree from parent pointers and per-vertex sample counts (children CSR derived)."""
    parent = np.asarray(parent, dtype=np.int64)
    counts = np.asarray(counts, dtype=np.int64)
    n_vertices = len(parent)
    order = np.arange(n_vertices)
    if shuffle_blocks:
        rng.shuffle(order)  # sample blocks stored in a vertex order unrelated to the labels
    start = np.zeros(n_vertices, dtype=np.int64)
    offset = 0
    for v in order:
        start[v] = offset
        offset += counts[v]
    if samples is None:
        samples = np.zeros((offset, 3))
    sample_vertex = np.empty(offset, dtype=np.int64)
    for v in range(n_vertices):
        sample_vertex[start[v] : start[v] + counts[v]] = v
    children = [[u for u in range(n_vertices) if parent[u] == v] for v in range(n_vertices)]
    child_start = np.cumsum([0] + [len(c) for c in children]).astype(np.int64)
    child_index = np.array([u for c in children for u in c], dtype=np.int64)
    return FakeTree(
        poses=np.zeros((n_vertices, 3)),
        parent=parent,
        cost_m=np.zeros(n_vertices),
        samples=np.asarray(samples, dtype=np.float64),
        sample_vertex=sample_vertex,
        vertex_samples_start=start,
        vertex_samples_count=counts,
        child_start=child_start,
        child_index=child_index,
    )


def _random_tree(rng, n_vertices, max_samples):
    """Random tree whose labels are shuffled (a parent's index may exceed its child's)."""
    labels = np.concatenate([[0], 1 + rng.permutation(n_vertices - 1)])
    parent = np.full(n_vertices, -1, dtype=np.int64)
    for k in range(1, n_vertices):
        parent[labels[k]] = labels[rng.integers(0, k)]
    counts = rng.integers(0, max_samples + 1, n_vertices)
    counts[0] = 1  # the root pose
    samples_per_vertex = int(counts.sum())
    samples = np.column_stack(
        [
            rng.uniform(1.5, 2.5, samples_per_vertex),
            rng.uniform(1.5, 2.5, samples_per_vertex),
            rng.uniform(-math.pi, math.pi, samples_per_vertex),
        ]
    )
    return _make_tree(parent, counts, samples, rng=rng, shuffle_blocks=True)


def _random_map(rng):
    prob = rng.uniform(0.0, 0.2, (40, 40))
    walls = rng.uniform(size=prob.shape) < 0.08
    prob[walls] = rng.uniform(0.6, 0.99, walls.sum())
    return prob


@pytest.mark.parametrize("uniform", [False, True])
def test_score_tree_matches_walking_every_path_from_scratch(uniform):
    rng = np.random.default_rng(3 + uniform)
    prob = _random_map(rng)
    a_count = 6
    for _ in range(3):
        tree = _random_tree(rng, 40, 3)
        xs, ys, angles = location_batch(tree.samples, (0.15, 0.0, 0.0), math.radians(230), a_count)
        if uniform:  # 0.05 m steps on 0.1 m cells: beams meet grid cells twice
            batch = traverse_uniform(prob, ORIGIN, RES, xs, ys, angles, 1.5, 0.05)
        else:
            batch = traverse(prob, ORIGIN, RES, xs, ys, angles, 1.5, stop_tolerance=1e-3)
        mi = rng.uniform(0.0, 1.0, len(xs))
        path_mi, counted = score_tree(tree, batch, mi, a_count, 0.1)
        ref_mi, ref_counted = naive_grid.score_tree(
            tree, batch.p, batch.n, batch.cells, mi, a_count, 0.1
        )
        npt.assert_array_equal(counted, ref_counted)
        npt.assert_allclose(path_mi, ref_mi, rtol=1e-12, atol=1e-12)
        assert counted.any() and not counted.all()
        # MI >= 0: a path's MI never falls along it.
        assert np.all(path_mi[1:] >= path_mi[tree.parent[1:]])


def _batch(rows):
    """A BeamBatch from explicit (p list, cells list) rows with unit-width cells."""
    width = max(len(p) for p, _ in rows)
    p = np.zeros((len(rows), width))
    cells = np.full((len(rows), width), -1, dtype=np.int64)
    edges = np.zeros((len(rows), width + 1))
    n = np.array([len(r[0]) for r in rows], dtype=np.int64)
    for b, (pr, cr) in enumerate(rows):
        p[b, : len(pr)] = pr
        cells[b, : len(cr)] = cr
        edges[b, 1:] = np.minimum(np.arange(1, width + 1), len(pr))
    return BeamBatch(p=p, edges=edges, n=n, cells=cells)


def test_two_identical_beams_on_a_path_count_once():
    tree = _make_tree([-1], [1])
    beam = ([0.05, 0.5, 0.9], [7, 8, 9])  # P(e) = 0.05, 0.475, 0.4275
    path_mi, counted = score_tree(tree, _batch([beam, beam]), [0.3, 0.3], 2, 0.1)
    npt.assert_array_equal(counted, [True, False])
    assert path_mi[0] == 0.3


def test_a_beam_sharing_only_low_hit_probability_cells_counts():
    tree = _make_tree([-1], [1])
    # Both start in the sensor's cell 5 (P(e) = 0.05 < 0.1), then go separate ways.
    first = ([0.05, 0.9], [5, 6])
    second = ([0.05, 0.9], [5, 4])
    path_mi, counted = score_tree(tree, _batch([first, second]), [0.25, 0.5], 2, 0.1)
    npt.assert_array_equal(counted, [True, True])
    assert path_mi[0] == 0.75
    # Identical beams whose hit probabilities all stay below the threshold both count.
    faint = ([0.01, 0.01, 0.01], [1, 2, 3])
    _, counted = score_tree(tree, _batch([faint, faint]), [0.1, 0.1], 2, 0.1)
    npt.assert_array_equal(counted, [True, True])


def test_threshold_needs_both_own_and_accounted_probability_above_it():
    tree = _make_tree([-1], [1])
    strong = ([0.9], [3])  # P(e) = 0.9 at cell 3
    weak = ([0.5, 0.5], [2, 3])  # P(e) = 0.5 at 2, 0.25 at 3: shares 3 above the threshold
    hidden = ([0.95, 0.5], [1, 3])  # P(e) = 0.025 at 3: its own probability there is too small
    _, counted = score_tree(tree, _batch([strong, weak, hidden]), [1.0, 1.0, 1.0], 3, 0.1)
    npt.assert_array_equal(counted, [True, False, True])


def test_sibling_paths_are_independent_and_prefixes_are_shared():
    # Root 0 with children 1 and 2; vertex 3 is a child of 1. Every sample sees the same beam,
    # except the root's, which looks elsewhere.
    tree = _make_tree([-1, 0, 0, 1], [1, 1, 1, 1])
    elsewhere = ([0.9], [0])
    beam = ([0.1, 0.8], [10, 11])
    batch = _batch([elsewhere, beam, beam, beam])
    path_mi, counted = score_tree(tree, batch, [0.5, 1.0, 1.0, 1.0], 1, 0.1)
    npt.assert_array_equal(counted, [True, True, True, False])
    npt.assert_array_equal(path_mi, [0.5, 1.5, 1.5, 1.5])


def test_root_samples_count_first():
    tree = _make_tree([-1, 0], [1, 1])
    beam = ([0.7], [4])
    path_mi, counted = score_tree(tree, _batch([beam, beam]), [2.0, 3.0], 1, 0.1)
    npt.assert_array_equal(counted, [True, False])
    npt.assert_array_equal(path_mi, [2.0, 2.0])


def test_n_cells_sizes_the_accounted_array():
    tree = _make_tree([-1, 0], [1, 1])
    beam = ([0.7], [4])
    default = score_tree(tree, _batch([beam, beam]), [2.0, 3.0], 1, 0.1)
    sized = score_tree(tree, _batch([beam, beam]), [2.0, 3.0], 1, 0.1, 100)
    npt.assert_array_equal(default[0], sized[0])
    with pytest.raises(ValueError, match="n_cells"):
        score_tree(tree, _batch([beam, beam]), [2.0, 3.0], 1, 0.1, 4)


def test_location_batch_closed_form():
    samples = np.array([[1.0, 2.0, math.pi / 2], [0.0, 0.0, 0.0]])
    xs, ys, angles = location_batch(samples, (0.15, 0.05, 0.1), math.pi, 3)
    # Sensor = pose o mount: at yaw pi/2 the mount's +x points along +y, its +y along -x.
    npt.assert_allclose(xs, [0.95] * 3 + [0.15] * 3, atol=1e-12)
    npt.assert_allclose(ys, [2.15] * 3 + [0.05] * 3, atol=1e-12)
    yaw0 = math.pi / 2 + 0.1
    npt.assert_allclose(
        angles,
        [yaw0 - math.pi / 2, yaw0, yaw0 + math.pi / 2, 0.1 - math.pi / 2, 0.1, 0.1 + math.pi / 2],
    )
    # A full circle spreads A beams without repeating the endpoint.
    _, _, angles = location_batch(samples[1:], (0.0, 0.0, 0.0), 2 * math.pi, 4)
    npt.assert_allclose(angles, [-math.pi, -math.pi / 2, 0.0, math.pi / 2])
    _, _, angles = location_batch(samples[1:], (0.0, 0.0, 0.0), math.radians(230), 1)
    npt.assert_allclose(angles, [0.0])


def test_bad_input_raises():
    tree = _make_tree([-1, 0], [1, 1])
    beam = ([0.7], [4])
    with pytest.raises(ValueError, match="S\\*A"):
        score_tree(tree, _batch([beam, beam]), [1.0, 1.0], 2, 0.1)
    broken = _make_tree([-1, 0], [1, 1])
    broken = FakeTree(**{**broken.__dict__, "child_index": np.array([0], dtype=np.int64)})
    with pytest.raises(ValueError, match="child_index"):
        score_tree(broken, _batch([beam, beam]), [1.0, 1.0], 1, 0.1)
    with pytest.raises(ValueError, match="samples"):
        location_batch(np.zeros((3, 2)), (0.0, 0.0, 0.0), 1.0, 3)
    with pytest.raises(ValueError, match="fov_rad"):
        location_batch(np.zeros((3, 3)), (0.0, 0.0, 0.0), 7.0, 3)
