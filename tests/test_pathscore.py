"""Fused path scoring against the staged pipeline it replaces, for every method.

The reference is `explore.score_tree`'s pipeline as it was written before the fusion, step by step
on public functions: `scoring.location_batch` -> `raycast.traverse` (or `traverse_uniform`) ->
`mi.evaluate` -> `scoring.score_tree`. `score_paths` must give the same `counted` beams exactly
and the same path MI to round-off, on seeded random maps and trees chosen so that the
independence rule both counts and rejects beams.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from pathlib import Path

import numpy as np
import numpy.testing as npt
import pytest

from carexplore import mi
from carexplore.config import MapConfig, MIConfig, PlannerConfig, Scenario, SensorConfig
from carexplore.mapping import raycast
from carexplore.methods import mi_params
from carexplore.plan import pathscore, scoring
from carexplore.plan.rrt import Planner

RES = 0.1  # [m]
ORIGIN = (-0.5, -1.0)  # [m]
SHAPE = (40, 45)  # (ny, nx)
FREE = 1.0 / (1.0 + math.exp(6.0))  # the clamped free cell of the default map config


@dataclasses.dataclass(frozen=True)
class FakeTree:
    """The `carexplore.plan.tree.Tree` attributes that scoring reads."""

    parent: np.ndarray
    samples: np.ndarray
    vertex_samples_start: np.ndarray
    vertex_samples_count: np.ndarray
    child_start: np.ndarray
    child_index: np.ndarray


def _random_tree(rng, n_vertices: int, max_samples: int, centre, spread: float) -> FakeTree:
    """Random labels (a parent's index may exceed its child's), sample blocks stored in an order
    unrelated to the labels, poses scattered around `centre` [m]; some vertices hold no sample."""
    labels = np.concatenate([[0], 1 + rng.permutation(n_vertices - 1)])
    parent = np.full(n_vertices, -1, dtype=np.int64)
    for k in range(1, n_vertices):
        parent[labels[k]] = labels[rng.integers(0, k)]
    counts = rng.integers(0, max_samples + 1, n_vertices)
    counts[0] = 1  # the root pose
    start = np.zeros(n_vertices, dtype=np.int64)
    offset = 0
    for v in rng.permutation(n_vertices):
        start[v] = offset
        offset += counts[v]
    samples = np.column_stack(
        [
            rng.uniform(centre[0] - spread, centre[0] + spread, offset),
            rng.uniform(centre[1] - spread, centre[1] + spread, offset),
            rng.uniform(-math.pi, math.pi, offset),
        ]
    )
    # repeat some poses exactly: identical beams must share
    dup = rng.random(offset) < 0.15
    samples[dup] = samples[rng.integers(0, offset, int(dup.sum()))]
    children = [np.nonzero(parent == v)[0] for v in range(n_vertices)]
    child_start = np.cumsum([0] + [len(c) for c in children]).astype(np.int64)
    child_index = np.concatenate(children).astype(np.int64)
    return FakeTree(parent, samples, start, counts.astype(np.int64), child_start, child_index)


def _random_map(rng) -> np.ndarray:
    """Clamped free space, unknown (0.5) blobs, near-certain walls, some partly known cells,
    and exact 0s and 1s."""
    prob = np.full(SHAPE, FREE)
    u = rng.random(SHAPE)
    prob[u < 0.25] = 0.5
    prob[(u >= 0.25) & (u < 0.33)] = 1.0 - FREE
    mixed = (u >= 0.33) & (u < 0.45)
    prob[mixed] = rng.uniform(0.0, 1.0, int(mixed.sum()))
    prob[(u >= 0.45) & (u < 0.47)] = 0.0
    prob[(u >= 0.47) & (u < 0.48)] = 1.0
    return prob


def _scenario(**mi_fields) -> Scenario:
    sensor = SensorConfig(range_m=1.2, mount_x_m=0.1, mount_y_m=0.02, mount_yaw_rad=0.05)
    return Scenario(
        name="test",
        source=Path("."),
        bounds_m=(ORIGIN[0], ORIGIN[1], ORIGIN[0] + SHAPE[1] * RES, ORIGIN[1] + SHAPE[0] * RES),
        walls=(),
        start_pose=(1.5, 1.0, 0.0),
        sensor=sensor,
        map=MapConfig(resolution_m=RES),
        mi=MIConfig(**{"beams_per_location": 9, "sigma_m": 0.05, **mi_fields}),
    )


def staged(tree, prob, origin, res, scenario, method, sampling=None):
    """The staged reference, `scoring.score_tree_staged`: traverse -> mi.evaluate -> walk."""
    st = scoring.score_tree_staged(tree, prob, origin, res, scenario, method, sampling=sampling)
    return st.score.path_mi, st.score.counted, st.beam_mi


def test_the_staged_reference_is_the_plain_pipeline():
    """`scoring.score_tree_staged` is exactly location_batch -> traverse -> mi.evaluate ->
    score_tree, written out here on public functions."""
    rng = np.random.default_rng(21)
    prob = _random_map(rng)
    scenario = _scenario(stop_tolerance=1e-4)
    tree = _random_tree(rng, 12, 3, centre=(1.6, 0.9), spread=0.9)
    c, s = scenario.mi, scenario.sensor
    for method, sampling in (("approx-fsmi", "grid"), ("uniform-fsmi", "uniform")):
        x, y, ang = scoring.location_batch(
            tree.samples, (s.mount_x_m, s.mount_y_m, s.mount_yaw_rad), s.fov_rad, 9
        )
        if sampling == "uniform":
            batch = raycast.traverse_uniform(
                prob, ORIGIN, RES, x, y, ang, s.range_m, RES, stop_tolerance=c.stop_tolerance
            )
        else:
            batch = raycast.traverse(
                prob, ORIGIN, RES, x, y, ang, s.range_m, stop_tolerance=c.stop_tolerance
            )
        beam_mi = mi.evaluate(method, batch.p, batch.edges, batch.n, **mi_params(scenario, method))
        path_mi, counted = scoring.score_tree(
            tree, batch, beam_mi, 9, c.independence_threshold, prob.size
        )
        st = scoring.score_tree_staged(tree, prob, ORIGIN, RES, scenario, method)
        npt.assert_array_equal(st.beam_mi, beam_mi)
        npt.assert_array_equal(st.score.path_mi, path_mi)
        npt.assert_array_equal(st.score.counted, counted)
        assert st.score.mi_beams == len(x) and st.score.mi_seconds > 0.0
        assert set(st.stage_seconds) == {"traverse", "mi", "walk"}


def _check_equal(tree, prob, scenario, method, sampling=None):
    ref_mi, ref_counted, beam_mi = staged(tree, prob, ORIGIN, RES, scenario, method, sampling)
    got = pathscore.score_paths(tree, prob, ORIGIN, RES, scenario, method, sampling=sampling)
    npt.assert_array_equal(got.counted, ref_counted)
    npt.assert_allclose(got.path_mi, ref_mi, rtol=1e-9, atol=0.0)
    assert got.locations == len(tree.samples)
    # the MI stage: exactly the counted beams, timed on its own
    assert got.mi_beams == int(ref_counted.sum())
    assert 0.0 <= got.mi_seconds <= got.seconds
    assert got.beams == len(tree.samples) * scenario.mi.beams_per_location
    assert got.seconds > 0.0
    # MI >= 0, so a path's MI never falls along it
    assert np.all(got.path_mi >= 0.0)
    assert np.all(got.path_mi[1:] >= got.path_mi[tree.parent[1:]] - 1e-15)
    return got, beam_mi


FAST_METHODS = [m for m in mi.METHODS if m != "julian"]


@pytest.mark.parametrize("method", FAST_METHODS)
@pytest.mark.parametrize(("tol", "threshold"), [(1e-4, 0.1), (0.0, 0.1), (0.05, 0.3)])
def test_matches_the_staged_pipeline(method, tol, threshold):
    rng = np.random.default_rng(zlib.crc32(f"{method} {tol} {threshold}".encode()))
    prob = _random_map(rng)
    scenario = _scenario(stop_tolerance=tol, independence_threshold=threshold)
    tree = _random_tree(rng, 25, 4, centre=(1.6, 0.9), spread=0.9)
    got, _ = _check_equal(tree, prob, scenario, method)
    # the rule did both: some beams counted, some rejected as dependent
    assert got.counted.any() and not got.counted.all()


@pytest.mark.parametrize("method", FAST_METHODS)
def test_constant_step_sampling_matches(method):
    """sampling='uniform' for any method is traverse_uniform + the method (Theorem 3's cells)."""
    rng = np.random.default_rng(7)
    prob = _random_map(rng)
    tree = _random_tree(rng, 15, 3, centre=(1.6, 0.9), spread=0.9)
    got, _ = _check_equal(tree, prob, _scenario(), method, sampling="uniform")
    assert got.counted.any() and not got.counted.all()


def test_julian_matches_on_a_small_tree():
    rng = np.random.default_rng(8)
    prob = _random_map(rng)
    tree = _random_tree(rng, 5, 2, centre=(1.6, 0.9), spread=0.5)
    _check_equal(tree, prob, _scenario(), "julian")


def test_cells_met_twice_by_constant_steps_are_walked():
    """Constant steps of one cell width meet a cell up to twice: a cell of p = 0.07 < 0.1 then
    takes an own hit probability up to 1 - 0.93^2 = 0.135 > 0.1, so it must be a candidate of
    the walk. Identical poses make the second one's beams share those cells near the sensor."""
    prob = np.full(SHAPE, 0.07)
    pose = np.array([[1.52, 0.93, 0.4]])
    tree = FakeTree(
        parent=np.array([-1, 0], dtype=np.int64),
        samples=np.repeat(pose, 3, axis=0),
        vertex_samples_start=np.array([0, 1], dtype=np.int64),
        vertex_samples_count=np.array([1, 2], dtype=np.int64),
        child_start=np.array([0, 1, 1], dtype=np.int64),
        child_index=np.array([1], dtype=np.int64),
    )
    scenario = _scenario(beams_per_location=25, stop_tolerance=0.0)
    got, _ = _check_equal(tree, prob, scenario, "uniform-fsmi")
    a = scenario.mi.beams_per_location
    assert got.counted[:a].all()  # the root's beams see nothing accounted
    assert not got.counted[a:].all()  # some repeats share a twice-met cell
    # on Amanatides–Woo cells (met once) p = 0.07 stays below the threshold: all count
    got, _ = _check_equal(tree, prob, scenario, "approx-fsmi")
    assert got.counted.all()


def _room_map() -> tuple[float, np.ndarray, np.ndarray]:
    """A 4 m map of 0.05 m cells: a known-free room, a wall along its bottom, unknown around."""
    size = 4.0
    n = int(round(size / 0.05))
    free = np.zeros((n, n), dtype=bool)
    free[10:70, 10:70] = True
    prob = np.full((n, n), 0.5)
    prob[free] = FREE
    prob[8:10, 8:72] = 1.0 - FREE  # a wall along the bottom
    return size, free, prob


def test_a_real_tree_on_an_open_map():
    """A small RRT* tree from the planner (Reeds-Shepp samples every 0.2 m) on a known-free room
    with walls and unknown space around it."""
    size, free, prob = _room_map()
    scenario = Scenario(
        name="test",
        source=Path("."),
        bounds_m=(0.0, 0.0, size, size),
        walls=(),
        start_pose=(2.0, 2.0, 0.0),
        planner=PlannerConfig(node_limit=30, max_time_s=60.0),
    )
    tree = Planner(scenario).grow(free, np.zeros(2), 0.05, np.array([2.0, 2.0, 0.3]), seed=4)
    assert len(tree.poses) == 30
    for method in ("approx-fsmi", "uniform-fsmi", "approx-csqmi"):
        ref_mi, ref_counted, _ = staged(tree, prob, np.zeros(2), 0.05, scenario, method)
        got = pathscore.score_paths(tree, prob, np.zeros(2), 0.05, scenario, method)
        npt.assert_array_equal(got.counted, ref_counted)
        npt.assert_allclose(got.path_mi, ref_mi, rtol=1e-12, atol=1e-14)
        assert got.path_mi.max() > 0.0


def test_workspace_reuse():
    rng = np.random.default_rng(9)
    prob = _random_map(rng)
    scenario = _scenario(independence_threshold=0.05)
    tree = _random_tree(rng, 30, 4, centre=(1.6, 0.9), spread=0.9)
    ref = pathscore.score_paths(tree, prob, ORIGIN, RES, scenario, "approx-fsmi")
    ws = pathscore.Workspace()
    got = pathscore.score_paths(tree, prob, ORIGIN, RES, scenario, "approx-fsmi", workspace=ws)
    npt.assert_array_equal(got.path_mi, ref.path_mi)
    npt.assert_array_equal(got.counted, ref.counted)
    # the scratch arrays come back all zero, so the next call (another map) starts clean
    assert not ws.accounted.any() and not ws.own.any()
    prob2 = _random_map(np.random.default_rng(10))
    again = pathscore.score_paths(tree, prob2, ORIGIN, RES, scenario, "approx-fsmi", workspace=ws)
    fresh = pathscore.score_paths(tree, prob2, ORIGIN, RES, scenario, "approx-fsmi")
    npt.assert_array_equal(again.path_mi, fresh.path_mi)


def test_mi_is_evaluated_in_chunks_that_return_to_python(monkeypatch):
    """In the cached form (the one julian takes) the MI stage runs as several kernel calls
    (signal handlers run between them) and gives the inline form's numbers."""
    rng = np.random.default_rng(13)
    prob = _random_map(rng)
    tree = _random_tree(rng, 20, 4, centre=(1.6, 0.9), spread=0.9)
    whole = pathscore.score_paths(tree, prob, ORIGIN, RES, _scenario(), "approx-csqmi")
    calls = []
    real = pathscore._mi_kernel

    def spy(b0, b1, *args):
        calls.append((b0, b1))
        real(b0, b1, *args)

    from carexplore.mi import beam

    monkeypatch.setattr(beam, "FIRST_CHUNK", 3)
    monkeypatch.setattr(beam, "CHUNK_S", 1e-12)  # every chunk "too slow": stays small
    monkeypatch.setattr(pathscore, "_mi_kernel", spy)
    got = pathscore.score_paths(
        tree, prob, ORIGIN, RES, _scenario(), "approx-csqmi", _mode=pathscore._CACHED
    )
    assert len(calls) > 3 and calls[0] == (0, 3)
    assert [b for _, b in calls[:-1]] == [a for a, _ in calls[1:]]  # contiguous, none skipped
    assert calls[-1][1] == got.mi_beams
    npt.assert_array_equal(got.path_mi, whole.path_mi)


def test_root_only_tree_and_empty_beams():
    """A tree of one vertex; a sensor outside the grid gives empty beams (no cell, no MI)."""
    prob = _random_map(np.random.default_rng(11))
    tree = FakeTree(
        parent=np.array([-1], dtype=np.int64),
        samples=np.array([[1.0, 0.5, 0.0], [-3.0, -3.0, 0.0]]),
        vertex_samples_start=np.array([0], dtype=np.int64),
        vertex_samples_count=np.array([2], dtype=np.int64),
        child_start=np.array([0, 0], dtype=np.int64),
        child_index=np.array([], dtype=np.int64),
    )
    for method in FAST_METHODS:
        _check_equal(tree, prob, _scenario(), method)


def test_bad_input_raises():
    rng = np.random.default_rng(12)
    prob = _random_map(rng)
    tree = _random_tree(rng, 6, 2, centre=(1.6, 0.9), spread=0.5)
    sc = _scenario()
    with pytest.raises(ValueError, match="method"):
        pathscore.score_paths(tree, prob, ORIGIN, RES, sc, "frontier")
    with pytest.raises(ValueError, match="sampling"):
        pathscore.score_paths(tree, prob, ORIGIN, RES, sc, "fsmi", sampling="dda")
    with pytest.raises(ValueError, match="prob"):
        pathscore.score_paths(tree, prob + 1.0, ORIGIN, RES, sc, "fsmi")
    with pytest.raises(ValueError, match="resolution_m"):
        pathscore.score_paths(tree, prob, ORIGIN, 0.0, sc, "fsmi")
    bad = dataclasses.replace(tree, child_index=tree.child_index[::-1].copy())
    with pytest.raises(ValueError, match="tree"):
        pathscore.score_paths(bad, prob, ORIGIN, RES, sc, "fsmi")
    nan = dataclasses.replace(tree, samples=np.full_like(tree.samples, np.nan))
    with pytest.raises(ValueError, match="finite"):
        pathscore.score_paths(nan, prob, ORIGIN, RES, sc, "fsmi")


@pytest.mark.parametrize("method", mi.METHODS)
def test_the_cached_form_equals_the_inline_form(method):
    """MI right after each counted beam's traversal, or of the cached counted beams afterwards
    (the form a slow method takes): the same numbers, the same counted beams."""
    rng = np.random.default_rng(zlib.crc32(method.encode()))
    prob = _random_map(rng)
    n = 6 if method == "julian" else 20
    tree = _random_tree(rng, n, 3, centre=(1.6, 0.9), spread=0.9)
    a = pathscore.score_paths(tree, prob, ORIGIN, RES, _scenario(), method, _mode=pathscore._FULL)
    b = pathscore.score_paths(
        tree, prob, ORIGIN, RES, _scenario(), method, _mode=pathscore._CACHED
    )
    npt.assert_array_equal(a.path_mi, b.path_mi)
    npt.assert_array_equal(a.counted, b.counted)
    assert a.mi_beams == b.mi_beams == int(a.counted.sum())


def test_a_fan_of_tree_paths_scores_as_the_tree_does():
    """`plan.tree.fan_tree`: each root -> v path of a real tree, laid out as one leaf of a fan
    holding that path's samples in order, gets the tree's path MI (the same scans, the same
    independence walk), to round-off; the fan is a tree the scorer accepts (`check_tree`)."""
    from carexplore.plan.tree import fan_tree

    size, free, prob = _room_map()
    scenario = Scenario(
        name="test", source=Path("."), bounds_m=(0.0, 0.0, size, size), walls=(),
        start_pose=(2.0, 2.0, 0.0), planner=PlannerConfig(node_limit=40, max_time_s=60.0),
    )
    tree = Planner(scenario).grow(free, np.zeros(2), 0.05, np.array([2.0, 2.0, 0.3]), seed=4)
    vs = [v for v in range(1, len(tree.poses)) if tree.parent[v] > 0][:12]
    assert len(vs) >= 5
    chains = []
    for v in vs:
        chain = [v]
        while tree.parent[chain[-1]] > 0:
            chain.append(int(tree.parent[chain[-1]]))
        a = tree.vertex_samples_start
        k = tree.vertex_samples_count
        chains.append(np.concatenate([tree.samples[a[u]: a[u] + k[u]] for u in reversed(chain)]))
    fan = fan_tree(tree.poses[0], chains, tree.poses[vs], tree.cost_m[vs])
    scoring.check_tree(fan)
    for method in ("approx-fsmi", "fsmi", "approx-csqmi"):
        want = pathscore.score_paths(tree, prob, np.zeros(2), 0.05, scenario, method).path_mi
        got = pathscore.score_paths(fan, prob, np.zeros(2), 0.05, scenario, method).path_mi
        npt.assert_allclose(got[1:], want[vs], rtol=1e-10)
        assert got[0] == want[0] and got.max() > 0.0


def test_a_fan_without_its_root_scan_scores_single_scans_as_a_star_tree_does():
    """`fan_tree(root_scan=False)`: leaves holding one sample each (their own pose) score
    exactly as `StarTree.build`'s candidates (the root carries no sample in either); with it,
    the root's own scan has MI."""
    from carexplore.plan.tree import StarTree, fan_tree

    size, free, prob = _room_map()
    scenario = Scenario(
        name="test", source=Path("."), bounds_m=(0.0, 0.0, size, size), walls=(),
        start_pose=(2.0, 2.0, 0.0),
    )
    rng = np.random.default_rng(3)
    cand = np.column_stack([rng.uniform(1.0, 3.0, (9, 2)), rng.uniform(-np.pi, np.pi, 9)])
    dist = rng.uniform(0.5, 2.0, 9)
    root = np.array([2.0, 2.0, 0.3])
    star = StarTree.build(root, cand, dist)
    bare = fan_tree(root, [c[None, :] for c in cand], cand, dist, root_scan=False)
    full = fan_tree(root, [c[None, :] for c in cand], cand, dist)
    scoring.check_tree(bare)
    for method in ("approx-fsmi", "fsmi"):
        want = pathscore.score_paths(star, prob, np.zeros(2), 0.05, scenario, method).path_mi
        got = pathscore.score_paths(bare, prob, np.zeros(2), 0.05, scenario, method).path_mi
        npt.assert_array_equal(got, want)
        more = pathscore.score_paths(full, prob, np.zeros(2), 0.05, scenario, method).path_mi
        assert got.max() > 0.0 and more[0] > 0.0


def test_path_samples_are_spaced_along_the_path():
    from carexplore.plan.tree import path_samples

    s_m = np.linspace(0.0, 1.05, 22)  # a straight 1.05 m path, poses 5 cm apart
    poses = np.column_stack([1.0 + s_m, np.full_like(s_m, 2.0), np.zeros_like(s_m)])
    got = path_samples(poses, 0.2)
    npt.assert_allclose(got[:, 0] - 1.0, [0.2, 0.4, 0.6, 0.8, 1.0], atol=1e-12)
    assert len(path_samples(poses[:3], 0.2)) == 0  # shorter than one spacing: none
