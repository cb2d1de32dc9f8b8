"""carexplore.frontier: clusters of a hand-made mask, nearest cluster by path length (not
Euclidean distance), and the choice against a brute-force search over a grown tree."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from carexplore.config import PlannerConfig, Scenario
from carexplore.plan.frontier import choose_frontier_vertex, frontier_clusters, frontier_labels
from carexplore.plan.rrt import Planner
from carexplore.plan.tree import Tree, travel_cost_m

from . import naive

RES = 0.1  # [m]
ORIGIN = np.array([-1.0, -2.0])


def cell_centre(iy: int, ix: int) -> np.ndarray:
    return ORIGIN + (np.array([ix, iy]) + 0.5) * RES


def hand_tree(
    poses: list[tuple[float, float, float]], parent: list[int], cost: list[float]
) -> Tree:
    """A Tree from explicit vertices (one sample: the root's)."""
    p = np.asarray(parent, dtype=np.int64)
    n = len(p)
    kids = np.flatnonzero(p >= 0)
    order = np.argsort(p[kids], kind="stable")
    counts = np.bincount(p[kids], minlength=n)
    return Tree(
        poses=np.asarray(poses, dtype=np.float64),
        parent=p,
        cost_m=np.asarray(cost, dtype=np.float64),
        samples=np.asarray(poses[:1], dtype=np.float64),
        sample_vertex=np.zeros(1, dtype=np.int64),
        vertex_samples_start=np.zeros(n, dtype=np.int64),
        vertex_samples_count=np.r_[1, np.zeros(n - 1, dtype=np.int64)],
        child_start=np.r_[0, np.cumsum(counts)].astype(np.int64),
        child_index=kids[order].astype(np.int64),
    )


def _partition(labels: np.ndarray) -> set[frozenset]:
    return {
        frozenset(map(tuple, np.argwhere(labels == k))) for k in np.unique(labels[labels > 0])
    }


@pytest.mark.parametrize("bridge", [0, 1, 2, 3, 4, 6])
def test_bridged_clusters_match_the_brute_force_definition(bridge: int) -> None:
    """`frontier_labels` against union-find over every pair of cells (tests/naive.py), on
    sparse random masks where cells lie 1-6 cells apart, with random link cells in every other
    trial; labels and sizes are of the frontier cells alone."""
    rng = np.random.default_rng(bridge)
    for trial in range(20):
        mask = rng.random((24, 30)) < rng.choice([0.03, 0.08, 0.2])
        mask[0, :] |= trial == 0  # a full edge row: dilation must not leave the grid
        links = (rng.random(mask.shape) < 0.15) & ~mask if trial % 2 else None
        labels, keep = frontier_labels(mask, 3, bridge, links)
        assert np.array_equal(labels > 0, mask)
        assert _partition(labels) == naive.frontier_partition(mask, bridge, links)
        sizes = np.bincount(labels.ravel(), minlength=len(keep))
        assert np.array_equal(keep[1:], sizes[1:] >= 3) and not keep[0]


def test_a_scan_edge_broken_by_grazed_cells_is_one_cluster() -> None:
    """The ring30 pattern: a staircase of 2-3 frontier cells per row, each run 2-4 cells from
    the next (cells between were grazed by a beam: observed, not yet known free). 8-connected,
    every piece is under the robot-sized minimum of 6 cells; bridged across 0.2 m, or linked
    through the grazed cells between them, one cluster of all of them."""
    mask = np.zeros((12, 70), dtype=bool)
    x = 0
    for iy in range(10):
        n = 2 + iy % 2
        mask[iy, x : x + n] = True
        x += n + 2 + iy % 3  # gaps of 2, 3, 4 cells along the staircase
    assert mask[:10].any(axis=1).all()
    assert frontier_clusters(mask, ORIGIN, 0.05, min_cluster_cells=6) == []
    (one,) = frontier_clusters(mask, ORIGIN, 0.05, min_cluster_cells=6, bridge_cells=4)
    assert one.n_cells == mask.sum()
    # The same through the grazed cells alone: those in each gap of the staircase's rows.
    grazed = np.zeros_like(mask)
    for iy in range(10):
        run = np.flatnonzero(mask[iy])
        nxt = np.flatnonzero(mask[iy + 1]) if iy < 9 else run
        grazed[iy, run[-1] + 1 : nxt[0]] = True
    (one,) = frontier_clusters(mask, ORIGIN, 0.05, min_cluster_cells=6, links=grazed)
    assert one.n_cells == mask.sum()
    # A wall between two pieces is not a link: with the gap cells of row 4 occupied instead
    # of grazed, the staircase splits there.
    grazed[4] = False
    two = frontier_clusters(mask, ORIGIN, 0.05, min_cluster_cells=6, links=grazed)
    assert sorted(c.n_cells for c in two) == sorted(
        [int(mask[:5].sum()), int(mask[5:].sum())]
    )
    with pytest.raises(ValueError, match="links"):
        frontier_labels(mask, 6, 0, np.zeros((3, 3), bool))
    with pytest.raises(ValueError, match="bridge_cells"):
        frontier_labels(mask, 6, -1)


def test_clusters_of_a_hand_made_mask() -> None:
    mask = np.zeros((20, 30), dtype=bool)
    a = [(2, 2), (2, 3), (2, 4), (3, 5), (4, 5)]  # (3, 5) touches (2, 4) only diagonally
    b = [(10, 20), (10, 21), (10, 22)]
    single = [(15, 3)]
    for iy, ix in a + b + single:
        mask[iy, ix] = True
    clusters = frontier_clusters(mask, ORIGIN, RES, min_cluster_cells=2)
    assert [c.n_cells for c in clusters] == [5, 3]  # the single cell is dropped
    for cluster, cells in zip(clusters, (a, b), strict=True):
        expected = np.array([cell_centre(iy, ix) for iy, ix in cells])
        assert np.allclose(cluster.centroid_xy, expected.mean(axis=0))
        got = {tuple(np.round(xy, 9)) for xy in cluster.cell_xy}
        assert got == {tuple(np.round(xy, 9)) for xy in expected}
    everything = frontier_clusters(mask, ORIGIN, RES, min_cluster_cells=1)
    assert [c.n_cells for c in everything] == [5, 3, 1]
    assert frontier_clusters(np.zeros((5, 5), bool), ORIGIN, RES) == []


def test_nearest_cluster_by_path_length_not_euclidean() -> None:
    """Cluster `near` is 1.2 m from the robot but behind a wall: the tree reaches a view of it
    only after 6.1 m. Cluster `far` is 3.5 m away in the open, in view after 2 m of path."""
    mask = np.zeros((60, 60), dtype=bool)  # x in [-1, 5), y in [-2, 4)
    near_cell = (32, 10)  # centre (0.05, 1.25)
    far_cells = [(19, 45), (20, 45), (21, 45)]  # centres (3.55, -0.05 .. 0.15)
    mask[near_cell] = True
    mask[near_cell[0] + 1, near_cell[1]] = True
    for c in far_cells:
        mask[c] = True
    tree = hand_tree(
        [(0, 0, 0), (2, 0, 0), (2, 2, 1.57), (0, 1.6, 3.14)],
        [-1, 0, 1, 2],
        [0.0, 2.0, 4.0, 6.1],
    )
    clusters = frontier_clusters(mask, ORIGIN, RES, min_cluster_cells=2)
    euclid = [np.min(np.hypot(*(c.cell_xy - tree.poses[0, :2]).T)) for c in clusters]
    nearest_euclid = int(np.argmin(euclid))
    v, choice = choose_frontier_vertex(tree, mask, ORIGIN, RES, reach_m=1.6, min_cluster_cells=2)
    assert v == 1 and choice.cost_m == 2.0
    assert choice.cluster != nearest_euclid
    assert np.allclose(clusters[choice.cluster].centroid_xy[0], 3.55)
    # without the far cluster, the long way round to the near one is taken
    mask_near = mask.copy()
    for c in far_cells:
        mask_near[c] = False
    v, choice = choose_frontier_vertex(
        tree, mask_near, ORIGIN, RES, reach_m=1.6, min_cluster_cells=2
    )
    assert v == 3 and choice.cost_m == pytest.approx(6.1)


def test_field_of_view_and_root_are_respected() -> None:
    mask = np.zeros((60, 60), dtype=bool)
    mask[20, 5] = mask[20, 6] = True  # centres (-0.45 .. -0.35, 0.05): behind vertex 1
    tree = hand_tree([(0, 0, 0), (0.5, 0, 0)], [-1, 0], [0.0, 0.5])
    v, _ = choose_frontier_vertex(tree, mask, ORIGIN, RES, reach_m=1.5, min_cluster_cells=2)
    assert v == 1  # in reach all round (the root, closer, is not a candidate)
    v, choice = choose_frontier_vertex(
        tree, mask, ORIGIN, RES, reach_m=1.5, min_cluster_cells=2, fov_rad=math.radians(230)
    )
    assert v == -1 and choice.cluster == -1 and choice.cost_m == math.inf
    v, _ = choose_frontier_vertex(
        tree, mask, ORIGIN, RES, reach_m=1.5, min_cluster_cells=2, min_cost_m=1.0
    )
    assert v == -1
    v, _ = choose_frontier_vertex(tree, mask, ORIGIN, RES, reach_m=1.5, min_cluster_cells=3)
    assert v == -1  # the only cluster is too small


def test_preferred_cost_puts_farther_vertices_first_and_falls_back_to_cheaper_ones() -> None:
    mask = np.zeros((60, 60), dtype=bool)
    mask[20, 5] = mask[20, 6] = True  # centres (-0.45 .. -0.35, 0.05)
    tree = hand_tree([(0, 0, 0), (0.5, 0, 0), (1.2, 0, 0)], [-1, 0, 1], [0.0, 0.5, 1.2])
    kw = dict(reach_m=1.7, min_cluster_cells=2)
    assert choose_frontier_vertex(tree, mask, ORIGIN, RES, **kw)[0] == 1  # the cheapest
    assert choose_frontier_vertex(tree, mask, ORIGIN, RES, preferred_cost_m=1.0, **kw)[0] == 2
    # Only vertex 1 in reach: it is still chosen (min_cost_m would drop it).
    kw["reach_m"] = 1.2
    assert choose_frontier_vertex(tree, mask, ORIGIN, RES, preferred_cost_m=1.0, **kw)[0] == 1
    assert choose_frontier_vertex(tree, mask, ORIGIN, RES, min_cost_m=1.0, **kw)[0] == -1


def test_a_cost_per_vertex_ranks_them_instead_of_path_length() -> None:
    """Vertices 1 and 2 both see the cluster; 1 is shorter but has two cusps on its way. By
    path length 1 is nearest; by travel time (`travel_cost_m`, 1 m a cusp) 2 is."""
    mask = np.zeros((60, 60), dtype=bool)
    mask[20, 45] = mask[21, 45] = True  # centres (3.55, 0.05 .. 0.10)
    tree = dataclasses.replace(
        hand_tree([(0, 0, 0), (2.5, 0, 0), (2.6, 0.2, 0)], [-1, 0, 0], [0.0, 2.0, 2.5]),
        cusps=np.array([0, 2, 0], dtype=np.int64),
    )
    kw = dict(reach_m=1.5, min_cluster_cells=2)
    assert choose_frontier_vertex(tree, mask, ORIGIN, RES, **kw)[0] == 1
    v, choice = choose_frontier_vertex(
        tree, mask, ORIGIN, RES, cost_m=travel_cost_m(tree, 1.0), **kw
    )
    assert v == 2 and choice.cost_m == 2.5
    with pytest.raises(ValueError, match="cost_m"):
        choose_frontier_vertex(tree, mask, ORIGIN, RES, cost_m=np.zeros(2), **kw)


def test_sensor_offset_and_line_of_sight_decide_what_a_vertex_sees() -> None:
    # A cluster 1.6 m ahead of vertex 1: out of reach from the pose, in reach from a lidar
    # 0.15 m ahead of it.
    mask = np.zeros((60, 60), dtype=bool)
    mask[20, 31] = mask[21, 31] = True  # centres x = 2.15, y = 0.05 / 0.15
    tree = hand_tree([(0, 0, 0), (0.5, 0.1, 0)], [-1, 0], [0.0, 0.5])
    kw = dict(reach_m=1.55, min_cluster_cells=2, fov_rad=math.radians(230))
    assert choose_frontier_vertex(tree, mask, ORIGIN, RES, **kw)[0] == -1
    assert choose_frontier_vertex(tree, mask, ORIGIN, RES, sensor_offset_m=0.15, **kw)[0] == 1
    # A wall between the lidar and the cluster hides it; without the wall it is seen.
    clear = np.ones_like(mask)
    assert choose_frontier_vertex(
        tree, mask, ORIGIN, RES, sensor_offset_m=0.15, sight_mask=clear, **kw
    )[0] == 1
    clear[:, 25] = False  # x = 1.5 .. 1.6
    assert choose_frontier_vertex(
        tree, mask, ORIGIN, RES, sensor_offset_m=0.15, sight_mask=clear, **kw
    )[0] == -1


def test_choice_matches_brute_force_on_a_grown_tree() -> None:
    sc = Scenario(
        name="t",
        source=Path("."),
        bounds_m=(0.0, 0.0, 6.0, 6.0),
        walls=(),
        start_pose=(3.0, 3.0, 0.0),
        planner=PlannerConfig(node_limit=120, max_time_s=60.0),
    )
    planner = Planner(sc)
    res = 0.05
    tree = planner.grow(
        np.ones((120, 120), bool), np.zeros(2), res, np.array(sc.start_pose), seed=4
    )
    rng = np.random.default_rng(8)
    found = 0
    for trial in range(5):
        mask = np.zeros((120, 120), dtype=bool)
        for _ in range(6):
            iy, ix = rng.integers(0, 116, 2)
            mask[iy : iy + rng.integers(1, 4), ix : ix + rng.integers(1, 4)] = True
        reach = float(rng.uniform(0.5, 1.5))
        fov = None if trial % 2 else math.radians(230)
        v, choice = choose_frontier_vertex(
            tree, mask, np.zeros(2), res, reach_m=reach, min_cluster_cells=2, fov_rad=fov
        )
        cells = np.concatenate(
            [c.cell_xy for c in frontier_clusters(mask, np.zeros(2), res, min_cluster_cells=2)]
            or [np.empty((0, 2))]
        )
        best, best_cost = -1, math.inf
        for u in range(1, len(tree.poses)):
            d = cells - tree.poses[u, :2]
            ok = np.hypot(d[:, 0], d[:, 1]) <= reach
            if fov is not None:
                rel = np.arctan2(d[:, 1], d[:, 0]) - tree.poses[u, 2]
                ok &= np.abs((rel + math.pi) % (2 * math.pi) - math.pi) <= fov / 2
            if ok.any() and tree.cost_m[u] < best_cost:
                best, best_cost = u, tree.cost_m[u]
        assert v == best, trial
        assert choice.cost_m == best_cost
        found += v > 0
    assert found >= 3  # not a vacuous comparison of -1 with -1


def test_bad_input_raises_value_error() -> None:
    tree = hand_tree([(0, 0, 0), (0.5, 0, 0)], [-1, 0], [0.0, 0.5])
    with pytest.raises(ValueError, match="frontier_mask"):
        frontier_clusters(np.zeros((4, 4), np.uint8), ORIGIN, RES)
    with pytest.raises(ValueError, match="min_cluster_cells"):
        frontier_clusters(np.zeros((4, 4), bool), ORIGIN, RES, min_cluster_cells=0)
    with pytest.raises(ValueError, match="reach_m"):
        choose_frontier_vertex(
            tree, np.zeros((4, 4), bool), ORIGIN, RES, reach_m=-1.0, min_cluster_cells=1
        )
