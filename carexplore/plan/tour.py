"""An open tour: the order in which to visit places from a start, each once, ending anywhere.

The global layer of a hierarchical explorer (TARE, Cao et al., RSS 2021; FUEL, Zhou et al.,
RA-L 2021) orders the regions still to explore by a travelling-salesman tour, so that a dead
end passed on the way is finished then, not driven back to later. Here the tour is open (the
robot does not come back to where it started) and exact: `explore.strategies` keeps at most
`MAX_NODES` places, and Held-Karp's dynamic programme over their subsets (Held & Karp, 1962)
costs 2^n n^2 steps, 16 ms at n = 10 on this machine. Hand-written because scipy has no tour
solver and networkx (not a dependency) has only approximations for closed tours. The oracle of
`bench.oracle` tours tens of viewpoints, beyond an exact table, with its own nearest-neighbour
and 2-opt heuristic (`bench.oracle.open_tour`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

# The most places `exact_open_tour` accepts: its table has 2^n x n entries.
MAX_NODES = 12


def exact_open_tour(
    start_cost: NDArray[np.float64], cost: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """The cheapest open tour from a start through n places.

    start_cost (n,): the cost of going from the start to each place; cost (n, n): from place
    i to place j (need not be symmetric; the diagonal is ignored). Returns (order (n,), the
    places in the cheapest visiting order; by_first (n,), the least total cost of a tour that
    visits place k first). Ties go to the lower index. Costs may be inf (no way); where every
    tour is, the order is the first place and then the rest in index order."""
    c0 = np.asarray(start_cost, dtype=np.float64)
    c = np.asarray(cost, dtype=np.float64)
    n = c0.shape[0]
    if c.shape != (n, n):
        raise ValueError(f"cost must be ({n}, {n}), got {c.shape}")
    if n > MAX_NODES:
        raise ValueError(f"exact_open_tour takes at most {MAX_NODES} places, got {n}")
    if n == 0:
        return np.empty(0, np.int64), np.empty(0)
    full = (1 << n) - 1
    # h[S, j]: the least cost of a path that starts at j, visits every place of the set S
    # (j in S) and ends anywhere; nxt[S, j] the place it goes to after j (-1: none left).
    h = np.full((full + 1, n), np.inf)
    nxt = np.full((full + 1, n), -1, dtype=np.int64)
    idx = np.arange(n)
    for j in range(n):
        h[1 << j, j] = 0.0
    for s in range(1, full + 1):
        members = idx[(s >> idx) & 1 == 1]
        if members.size < 2:
            continue
        subs = s ^ (1 << members)  # S less each member j
        # cost[j, i] + h[S - j, i]; h is inf for i outside S - j
        vals = c[members] + h[subs]
        best = np.argmin(vals, axis=1)  # the first minimum: lower index on ties
        h[s, members] = vals[np.arange(members.size), best]
        nxt[s, members] = best
    by_first = c0 + h[full]
    k = int(np.argmin(by_first))
    order = [k]
    s = full
    while nxt[s, k] >= 0 and (s >> int(nxt[s, k])) & 1 and nxt[s, k] != k:
        s, k = s ^ (1 << k), int(nxt[s, k])
        order.append(k)
    # Where no tour is finite the table's choices say nothing: the rest in index order.
    order += [j for j in range(n) if j not in order]
    return np.asarray(order, dtype=np.int64), by_first
