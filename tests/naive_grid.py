"""Slow, obviously-correct references for the grid, raycast and scoring kernels (plain Python).

Each mirrors a fast function's definition directly, with no cleverness:
- `traverse_beam`: list every crossing of the ray with every grid line, sort them, and name the cell
  of each piece by the cell containing its midpoint.
- `update_scan`: Eq. (1) per beam on top of `traverse_beam`.
- `entropy`: -o ln o - (1 - o) ln(1 - o) per cell.
- `frontier_mask`: loops over cells and their 4-neighbours.
- `score_tree`: for every vertex, walk its root-to-vertex path from scratch with a dict of
  accounted hit probabilities (the Charrow et al. rule), no sharing between paths.
"""

from __future__ import annotations

import math

import numpy as np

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
