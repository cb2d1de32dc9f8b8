"""The exact open tour (`plan.tour.exact_open_tour`) against trying every visiting order
(`tests/naive.py`)."""

from __future__ import annotations

import numpy as np
import pytest

from carexplore.plan.tour import MAX_NODES, exact_open_tour
from tests import naive


def _cost(order, c0, c) -> float:
    return float(c0[order[0]] + sum(c[a, b] for a, b in zip(order, order[1:], strict=False)))


@pytest.mark.parametrize("n", [1, 2, 3, 5, 7])
def test_the_open_tour_is_the_cheapest_visiting_order(n):
    rng = np.random.default_rng(n)
    for _ in range(10):
        c0 = rng.uniform(0.0, 10.0, n)
        c = rng.uniform(0.0, 10.0, (n, n))  # not symmetric: the tour must not assume it
        order, by_first = exact_open_tour(c0, c)
        best, naive_first = naive.exact_open_tour(c0, c)
        assert sorted(order.tolist()) == list(range(n))
        assert _cost(order, c0, c) == pytest.approx(best, abs=1e-9)
        np.testing.assert_allclose(by_first, naive_first, atol=1e-9)
        assert order[0] == int(np.argmin(by_first))


def test_a_dead_end_on_the_way_is_visited_before_the_corridor_on():
    """Places on a tree of corridors, costs by path length: the car stands at a junction, a dead
    end 2 m off it, the corridor's next place 1.5 m on and a far place 6 m beyond that. Nearest
    first drives 1.5 + 6 + 9.5 = 17 m; the tour takes the dead end first: 2 + 3.5 + 6 = 11.5 m."""
    at = {"dead": 2.0, "next": 1.5, "far": 7.5}  # route distance from the junction [m]
    names = list(at)
    c0 = np.array([at[k] for k in names])
    path = {("dead", "next"): 3.5, ("dead", "far"): 9.5, ("next", "far"): 6.0}
    c = np.zeros((3, 3))
    for (a, b), d in path.items():
        c[names.index(a), names.index(b)] = c[names.index(b), names.index(a)] = d
    order, by_first = exact_open_tour(c0, c)
    assert [names[k] for k in order] == ["dead", "next", "far"]
    assert by_first[names.index("dead")] == pytest.approx(11.5)
    assert by_first[names.index("next")] == pytest.approx(1.5 + 3.5 + 9.5)  # next, dead, far


def test_unreachable_places_cost_inf_and_ties_go_to_the_lower_index():
    c0 = np.array([1.0, 1.0, np.inf])
    c = np.array([[0.0, 1.0, np.inf], [1.0, 0.0, np.inf], [np.inf, np.inf, 0.0]])
    order, by_first = exact_open_tour(c0, c)
    assert order.tolist() == [0, 1, 2]
    assert np.isinf(by_first).all()  # no tour reaches the third place
    order, by_first = exact_open_tour(c0[:2], c[:2, :2])
    assert order.tolist() == [0, 1] and by_first.tolist() == [2.0, 2.0]


def test_bad_shapes_and_too_many_places_are_refused():
    assert exact_open_tour(np.empty(0), np.empty((0, 0)))[0].size == 0
    with pytest.raises(ValueError, match=r"cost must be \(2, 2\)"):
        exact_open_tour(np.zeros(2), np.zeros((3, 3)))
    n = MAX_NODES + 1
    with pytest.raises(ValueError, match="at most"):
        exact_open_tour(np.zeros(n), np.zeros((n, n)))
