"""Slow, obviously-correct reference implementations that the fast kernels are tested against.

Each reference is written the plain way (Python loops, exact math, no lookup tables, no
algebraic shortcuts) so that it can be checked by reading it against the paper. They are meant
for small inputs in tests, never for app code.

Sections:
  1. Shared helpers (exact f, exact Phi, first-hit probabilities) -- carexplore.mi
  2. FSMI family: Theorem 1 double sum, Eq. 6 window, the per-cell numerical integral of
     Julian et al., Theorem 4 double sum -- carexplore.mi
  3. CSQMI: enumeration of all 2^n maps, and Eq. 3 as written (w_l corrected) -- carexplore.mi
Later helpers append sections for their own kernels at the end of this file.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

# =============================================================================================
# 1. Shared helpers (carexplore.mi)
# =============================================================================================


def f_r(delta: float, r: float) -> float:
    """f(delta, r) exactly as printed in §II-B, a function of the odds ratio r (r > 0, finite)."""
    return math.log((r + 1.0) / (r + 1.0 / delta)) - math.log(delta) / (r * delta + 1.0)


def f_o(delta: float, o: float) -> float:
    """f(delta, r) with r = o / (1 - o), including its limits at o = 0 and o = 1 (both 0)."""
    if o <= 0.0 or o >= 1.0:
        return 0.0
    return f_r(delta, o / (1.0 - o))


def phi(x: float) -> float:
    """Standard normal CDF via math.erf."""
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))


def gauss_pdf(x: float, var: float) -> float:
    """N(x; 0, var)."""
    return math.exp(-0.5 * x * x / var) / math.sqrt(2.0 * math.pi * var)


def first_hit(p) -> list[float]:
    """[P(e_0), P(e_1), ..., P(e_n)]: P(e_j) = o_j prod_{i<j} (1 - o_i), P(e_0) = prod (1 - o_i)."""
    n = len(p)
    out = [0.0] * (n + 1)
    for j in range(1, n + 1):
        v = p[j - 1]
        for i in range(1, j):
            v *= 1.0 - p[i - 1]
        out[j] = v
    v = 1.0
    for i in range(n):
        v *= 1.0 - p[i]
    out[0] = v
    return out


def centres(edges) -> list[float]:
    """mu_i = (l_i + l_{i+1}) / 2 for i = 1..n (index 0 unused: None)."""
    return [None] + [0.5 * (edges[i] + edges[i + 1]) for i in range(len(edges) - 1)]  # type: ignore[list-item]


def c_terms(p, delta_occ: float, delta_emp: float) -> list[float]:
    """[_, C_1, ..., C_n] with C_k = f(delta_occ, r_k) + sum_{i<k} f(delta_emp, r_i) (Lemma 1)."""
    n = len(p)
    out = [0.0] * (n + 1)
    for k in range(1, n + 1):
        out[k] = f_o(delta_occ, p[k - 1]) + sum(f_o(delta_emp, p[i - 1]) for i in range(1, k))
    return out


def _deltas(delta_occ: float, delta_emp: float | None) -> tuple[float, float]:
    return delta_occ, (1.0 / delta_occ if delta_emp is None else delta_emp)


# =============================================================================================
# 2. FSMI family (carexplore.mi)
# =============================================================================================


def fsmi(p, edges, sigma, delta_occ=1.5, delta_emp=None, window=None) -> float:
    """Theorem 1 as a plain double sum over j = 1..n, k = 1..n of P(e_j) C_k G_{k,j}, plus the
    max-range term P(e_0) sum_i f(delta_emp, r_i). With `window`, Eq. 6: only |k - j| <= window."""
    d_occ, d_emp = _deltas(delta_occ, delta_emp)
    n = len(p)
    pe = first_hit(p)
    c = c_terms(p, d_occ, d_emp)
    mu = centres(edges)
    total = pe[0] * sum(f_o(d_emp, p[i]) for i in range(n))
    for j in range(1, n + 1):
        for k in range(1, n + 1):
            if window is not None and abs(k - j) > window:
                continue
            g = phi((edges[k] - mu[j]) / sigma) - phi((edges[k - 1] - mu[j]) / sigma)
            total += pe[j] * c[k] * g
    return total


def julian_integral(p, edges, sigma, dz, delta_occ=1.5, delta_emp=None) -> float:
    """sum_i I(M_i; Z) of Eq. 4, each I(M_i; Z) = int P(z) f(delta_i(z), r_i) dz by midpoint rule
    on ceil(length / dz) equal steps over [l_1, l_{n+1}] (outside it delta_i(z) = 1, f = 0), plus
    the e_0 point mass P(e_0) f(delta_emp, r_i). Converges to `fsmi` as dz -> 0."""
    d_occ, d_emp = _deltas(delta_occ, delta_emp)
    n = len(p)
    pe = first_hit(p)
    mu = centres(edges)
    length = edges[n] - edges[0]
    steps = max(1, math.ceil(length / dz - 1e-9))
    h = length / steps
    z = edges[0] + (np.arange(steps) + 0.5) * h
    pz = np.zeros(steps)
    for j in range(1, n + 1):
        pz += pe[j] * np.exp(-0.5 * ((z - mu[j]) / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi))
    # cell index k (1-based) that each z falls in: l_k <= z < l_{k+1}
    k_of_z = np.searchsorted(np.asarray(edges, dtype=float), z, side="right")
    total = 0.0
    for i in range(1, n + 1):
        f_emp, f_occ = f_o(d_emp, p[i - 1]), f_o(d_occ, p[i - 1])
        f_z = np.where(k_of_z > i, f_emp, np.where(k_of_z == i, f_occ, 0.0))
        total += float(np.sum(pz * f_z) * h) + pe[0] * f_emp
    return total


def uniform_fsmi(p, H, delta_occ=1.5, delta_emp=None) -> float:
    """Theorem 4 as a double sum: G_{k,j} = 1 / (2H + 1) if |k - j| <= H (k in 1..n) else 0,
    plus the max-range term P(e_0) sum_i f(delta_emp, r_i)."""
    d_occ, d_emp = _deltas(delta_occ, delta_emp)
    n = len(p)
    pe = first_hit(p)
    c = c_terms(p, d_occ, d_emp)
    total = pe[0] * sum(f_o(d_emp, p[i]) for i in range(n))
    for j in range(1, n + 1):
        for k in range(1, n + 1):
            if abs(k - j) <= H:
                total += pe[j] * c[k] / (2 * H + 1)
    return total


# =============================================================================================
# 3. CSQMI (carexplore.mi)
# =============================================================================================


def csqmi_enumerate(p, edges, sigma) -> float:
    """Charrow et al.'s CSQMI by enumerating all 2^n maps (small n only):

        log int int p(m,z)^2 + log int int p(m)^2 p(z)^2 - 2 log int int p(m,z) p(m) p(z),

    P(m) a product of Bernoullis, p(z | m) = N(z; mu_k, sigma^2) around the first occupied cell
    k (mu_0 = l_{n+1} when none is), z over the whole real line so that
    int N(z; a, s^2) N(z; b, s^2) dz = N(a - b; 0, 2 s^2) in closed form.
    """
    n = len(p)
    mu = centres(edges)
    maps = list(itertools.product((0, 1), repeat=n))
    pm = []
    loc = []
    for m in maps:
        prob = 1.0
        for i, mi in enumerate(m):
            prob *= p[i] if mi else 1.0 - p[i]
        pm.append(prob)
        hit = next((i + 1 for i, mi in enumerate(m) if mi), 0)
        loc.append(mu[hit] if hit else edges[n])
    var2 = 2.0 * sigma * sigma
    a = sum(pr * pr * gauss_pdf(0.0, var2) for pr in pm)
    sum_pm2 = sum(pr * pr for pr in pm)
    pz2 = sum(
        pm[x] * pm[y] * gauss_pdf(loc[x] - loc[y], var2)
        for x in range(len(maps))
        for y in range(len(maps))
    )
    b = sum_pm2 * pz2
    c = sum(
        pm[x] * pm[x] * pm[y] * gauss_pdf(loc[x] - loc[y], var2)
        for x in range(len(maps))
        for y in range(len(maps))
    )
    return math.log(a) + math.log(b) - 2.0 * math.log(c)


def csqmi_eq3(p, edges, sigma, window=None, paper_typo=False) -> float:
    """Eq. 3 as printed, with w_l = P(e_l)^2 prod_{j>l} (o_j^2 + (1 - o_j)^2) for l >= 1 and
    w_0 = P(e_0)^2 (the print has prod_{j<l}: `paper_typo=True` reproduces it). mu_0 = l_{n+1}.

    With `window`, Approx-CSQMI: both double sums keep only the pairs with |j - l| <= window,
    where e_0 takes index n + 1 (its return is at the far end of the beam). The code spells the
    paper's index l as m.
    """
    n = len(p)
    pe = first_hit(p)
    mu = centres(edges)
    loc = [edges[n]] + mu[1:]
    s = [None] + [p[i] ** 2 + (1 - p[i]) ** 2 for i in range(n)]
    big_pi = math.prod(s[1:])
    w = [pe[0] ** 2]
    for m in range(1, n + 1):
        rng = range(1, m) if paper_typo else range(m + 1, n + 1)
        w.append(pe[m] ** 2 * math.prod(s[j] for j in rng))
    var2 = 2.0 * sigma * sigma

    def idx(j: int) -> int:
        return n + 1 if j == 0 else j

    def kept(j: int, m: int) -> bool:
        return window is None or abs(idx(j) - idx(m)) <= window

    t1 = sum(w[m] for m in range(n + 1)) * gauss_pdf(0.0, var2)
    t2 = big_pi * sum(
        pe[j] * pe[m] * gauss_pdf(loc[m] - loc[j], var2)
        for j in range(n + 1)
        for m in range(n + 1)
        if kept(j, m)
    )
    t3 = sum(
        pe[j] * w[m] * gauss_pdf(loc[m] - loc[j], var2)
        for j in range(n + 1)
        for m in range(n + 1)
        if kept(j, m)
    )
    return math.log(t1) + math.log(t2) - 2.0 * math.log(t3)


# ==============================================================================================
# Grid, raycast and scoring references
#
# Slow, obviously-correct references for the grid, raycast and scoring kernels (plain Python).
#
# Each mirrors a fast function's definition directly, with no cleverness:
# - `traverse_beam`: list every crossing of the ray with every grid line, sort them, and name the
#   cell of each piece by the cell containing its midpoint.
# - `update_scan`: Eq. (1) per beam on top of `traverse_beam`.
# - `entropy`: -o ln o - (1 - o) ln(1 - o) per cell.
# - `frontier_mask`: loops over cells and their 4-neighbours.
# - `score_tree`: for every vertex, walk its root-to-vertex path from scratch with a dict of
#   accounted hit probabilities (the Charrow et al. rule), no sharing between paths.
# ==============================================================================================

# Same sliver length as carexplore.raycast (pieces shorter than this are merged away).
SLIVER_FRACTION = 1e-8


def traverse_beam(prob, origin_xy, res, x, y, angle, range_m, stop_tolerance=0.0):
    """(cells list of flat indices, edges list, p list) of one beam."""
    ny, nx = prob.shape
    x0, y0 = origin_xy
    dx, dy = math.cos(angle), math.sin(angle)
    eps = SLIVER_FRACTION * res
    ts = [0.0, range_m]
    for k in range(nx + 1):
        if dx != 0.0:
            t = (x0 + k * res - x) / dx
            if 0.0 < t < range_m:
                ts.append(t)
    for k in range(ny + 1):
        if dy != 0.0:
            t = (y0 + k * res - y) / dy
            if 0.0 < t < range_m:
                ts.append(t)
    ts.sort()
    # Merge crossings closer than eps (corners); a crossing within eps of the end is the end.
    merged = [0.0]
    for t in ts[1:]:
        if t - merged[-1] > eps:
            merged.append(t)
    if merged[-1] != range_m:  # the end was merged into the crossing just before it
        if len(merged) > 1:
            merged[-1] = range_m
        else:
            merged.append(range_m)
    cells, edges, ps = [], [0.0], []
    passes = 1.0
    for a, b in zip(merged[:-1], merged[1:], strict=True):
        tm = 0.5 * (a + b)
        ix = math.floor((x + tm * dx - x0) / res)
        iy = math.floor((y + tm * dy - y0) / res)
        if not (0 <= ix < nx and 0 <= iy < ny):
            break
        c = iy * nx + ix
        cells.append(c)
        edges.append(b)
        ps.append(float(prob.flat[c]))
        passes *= 1.0 - ps[-1]
        if passes < stop_tolerance:
            break
    return cells, edges, ps


def update_scan(logodds, origin_xy, res, xs, ys, angles, ranges, is_max, range_m, map_cfg):
    """Eq. (1) per beam: a copy of logodds after the scan. The hit cell is the cell containing
    the hit point (if inside the grid); every other cell of the beam up to the hit is empty."""
    out = np.array(logodds, dtype=np.float64, copy=True)
    ny, nx = out.shape
    l_emp, l_occ = math.log(map_cfg.delta_emp), math.log(map_cfg.delta_occ)
    for b in range(len(angles)):
        length = range_m if is_max[b] else ranges[b]
        cells, _, _ = traverse_beam(out, origin_xy, res, xs[b], ys[b], angles[b], length)
        hit_cell = -1
        if not is_max[b]:
            hx = xs[b] + ranges[b] * math.cos(angles[b])
            hy = ys[b] + ranges[b] * math.sin(angles[b])
            ix = math.floor((hx - origin_xy[0]) / res)
            iy = math.floor((hy - origin_xy[1]) / res)
            if 0 <= ix < nx and 0 <= iy < ny:
                hit_cell = iy * nx + ix
        for c in cells:
            if c != hit_cell:
                out.flat[c] = max(out.flat[c] + l_emp, map_cfg.logodds_min)
        if hit_cell >= 0:
            out.flat[hit_cell] = min(out.flat[hit_cell] + l_occ, map_cfg.logodds_max)
    return out


def entropy(logodds):
    """Sum of binary entropies [nats]."""
    total = 0.0
    for v in np.asarray(logodds).ravel():
        o = 1.0 / (1.0 + math.exp(-v))
        for q in (o, 1.0 - o):
            if q > 0.0:
                total -= q * math.log(q)
    return total


def frontier_mask(free, unknown):
    ny, nx = free.shape
    out = np.zeros((ny, nx), dtype=bool)
    for iy in range(ny):
        for ix in range(nx):
            if not free[iy, ix]:
                continue
            for jy, jx in ((iy - 1, ix), (iy + 1, ix), (iy, ix - 1), (iy, ix + 1)):
                if 0 <= jy < ny and 0 <= jx < nx and unknown[jy, jx]:
                    out[iy, ix] = True
    return out


def frontier_partition(mask, bridge_cells=0, links=None):
    """The frontier clustering by its definition: two frontier cells are in one cluster when a
    chain of frontier or `links` cells joins them, each step at most 2 (bridge_cells // 2) + 1
    cells apart along both axes (plain 8-connectivity at bridge_cells < 2). Union-find over
    every pair; a set of frozensets of the frontier cells (iy, ix)."""
    chain = mask if links is None else (mask | links)
    cells = [tuple(c) for c in np.argwhere(chain)]
    reach = 2 * (bridge_cells // 2) + 1
    parent = list(range(len(cells)))

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i

    for i, (ay, ax) in enumerate(cells):
        for j in range(i):
            by, bx = cells[j]
            if max(abs(ay - by), abs(ax - bx)) <= reach:
                parent[root(i)] = root(j)
    groups = {}
    for i, c in enumerate(cells):
        if mask[c]:
            groups.setdefault(root(i), set()).add(c)
    return {frozenset(g) for g in groups.values()}


def score_tree(tree, p, n, cells, beam_mi, beams_per_location, threshold):
    """(path_mi (V,), counted (S*A,)) walking every root-to-vertex path from scratch."""
    n_vertices = len(tree.parent)
    path_mi = np.zeros(n_vertices)
    counted = np.zeros(len(beam_mi), dtype=bool)
    a_count = beams_per_location
    for v in range(n_vertices):
        chain = []
        u = v
        while u != -1:
            chain.append(u)
            u = int(tree.parent[u])
        chain.reverse()
        accounted: dict[int, float] = {}
        total = 0.0
        for u in chain:
            start = int(tree.vertex_samples_start[u])
            for s in range(start, start + int(tree.vertex_samples_count[u])):
                for a in range(a_count):
                    r = s * a_count + a
                    hit = []  # (cell, P(e_j)) with P(e_j) = p_j prod_{i<j} (1 - p_i)
                    passes = 1.0
                    for j in range(int(n[r])):
                        hit.append((int(cells[r, j]), p[r, j] * passes))
                        passes *= 1.0 - p[r, j]
                    own: dict[int, float] = {}
                    for c, h in hit:
                        own[c] = own.get(c, 0.0) + h
                    shared = any(
                        own[c] > threshold and accounted.get(c, 0.0) > threshold for c in own
                    )
                    if shared:
                        continue
                    total += beam_mi[r]
                    for c, h in hit:
                        accounted[c] = accounted.get(c, 0.0) + h
                    if u == v:
                        counted[r] = True
        path_mi[v] = total
    return path_mi, counted


def exact_open_tour(start_cost, cost):
    """Every visiting order of the places, tried: (the cheapest order's cost, the cheapest cost
    with each place first) for `carexplore.plan.tour.exact_open_tour`."""
    n = len(start_cost)
    by_first = [math.inf] * n
    for order in itertools.permutations(range(n)):
        total = start_cost[order[0]]
        for a, b in zip(order, order[1:], strict=False):
            total += cost[a][b]
        by_first[order[0]] = min(by_first[order[0]], total)
    return min(by_first), by_first
