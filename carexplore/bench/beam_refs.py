"""Exact single-beam references and beam generators for ``bench beam`` (no lookup tables):
the Theorem 1 double sum with Phi from math.erf, the exact Eq. 3 CSQMI, the Theorem 4 double sum,
and the naive O(n^3 lambda_z) form of Julian et al. tests/test_mi.py checks them against
tests/naive.py."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from carexplore import mi

DELTA_OCC = 1.5
RES = 0.1  # [m] cell size of the generated beams


# ---------------------------------------------------------------------------------------------
# Exact references (no lookup tables); tests/test_mi.py checks them against tests/naive.py
# ---------------------------------------------------------------------------------------------


@njit(cache=True)
def _exact_fsmi_kernel(p, edges, n, sigma, d_occ, d_emp, out):
    for r in range(p.shape[0]):
        nr = n[r]
        P = np.empty(nr + 1)
        C = np.empty(nr + 1)
        e = 1.0
        q = 0.0
        for k in range(nr):
            P[k + 1] = e * p[r, k]
            e *= 1.0 - p[r, k]
            C[k + 1] = q + mi._f_exact(d_occ, p[r, k])
            q += mi._f_exact(d_emp, p[r, k])
        total = e * q
        s2 = sigma * math.sqrt(2.0)
        for j in range(1, nr + 1):
            mu = 0.5 * (edges[r, j - 1] + edges[r, j])
            for k in range(1, nr + 1):
                g = 0.5 * (
                    math.erf((edges[r, k] - mu) / s2) - math.erf((edges[r, k - 1] - mu) / s2)
                )
                total += P[j] * C[k] * g
        out[r] = total


@njit(cache=True)
def _exact_csqmi_kernel(p, edges, n, sigma, out):
    """Eq. 3 as printed (w_l corrected to prod_{j>l}), exact Gaussians."""
    for r in range(p.shape[0]):
        nr = n[r]
        P = np.empty(nr + 1)
        s = np.empty(nr + 1)
        w = np.empty(nr + 1)
        loc = np.empty(nr + 1)
        e = 1.0
        for k in range(nr):
            o = p[r, k]
            P[k + 1] = e * o
            e *= 1.0 - o
            s[k + 1] = o * o + (1.0 - o) * (1.0 - o)
            loc[k + 1] = 0.5 * (edges[r, k] + edges[r, k + 1])
        P[0] = e
        loc[0] = edges[r, nr]
        suffix = 1.0
        for k in range(nr, 0, -1):
            w[k] = P[k] * P[k] * suffix
            suffix *= s[k]
        big_pi = suffix
        w[0] = P[0] * P[0]
        var2 = 2.0 * sigma * sigma
        norm = 1.0 / math.sqrt(2.0 * math.pi * var2)
        t1 = 0.0
        t2 = 0.0
        t3 = 0.0
        for j in range(nr + 1):
            t1 += w[j] * norm
            for k in range(nr + 1):
                d = loc[k] - loc[j]
                g = norm * math.exp(-0.5 * d * d / var2)
                t2 += P[j] * P[k] * g
                t3 += P[j] * w[k] * g
        out[r] = math.log(t1) + math.log(big_pi * t2) - 2.0 * math.log(t3)


@njit(cache=True)
def _exact_uniform_kernel(p, n, h, d_occ, d_emp, out):
    for r in range(p.shape[0]):
        nr = n[r]
        P = np.empty(nr + 1)
        C = np.empty(nr + 1)
        e = 1.0
        q = 0.0
        for k in range(nr):
            P[k + 1] = e * p[r, k]
            e *= 1.0 - p[r, k]
            C[k + 1] = q + mi._f_exact(d_occ, p[r, k])
            q += mi._f_exact(d_emp, p[r, k])
        total = e * q
        for j in range(1, nr + 1):
            for k in range(1, nr + 1):
                if abs(k - j) <= h:
                    total += P[j] * C[k] / (2 * h + 1)
        out[r] = total


def exact_fsmi(p, edges, n, sigma, delta_occ=DELTA_OCC, delta_emp=None):
    """Theorem 1 double sum, exact Phi (math.erf) and exact f, per row of a padded batch."""
    out = np.empty(p.shape[0])
    d_emp = 1.0 / delta_occ if delta_emp is None else delta_emp
    _exact_fsmi_kernel(
        np.ascontiguousarray(p, float),
        np.ascontiguousarray(edges, float),
        np.asarray(n, np.int64),
        float(sigma),
        float(delta_occ),
        float(d_emp),
        out,
    )
    return out


def exact_csqmi(p, edges, n, sigma):
    """Eq. 3 (w_l corrected), exact Gaussians, per row of a padded batch."""
    out = np.empty(p.shape[0])
    _exact_csqmi_kernel(
        np.ascontiguousarray(p, float),
        np.ascontiguousarray(edges, float),
        np.asarray(n, np.int64),
        float(sigma),
        out,
    )
    return out


def exact_uniform(p, n, h, delta_occ=DELTA_OCC, delta_emp=None):
    """Theorem 4 as a double sum with exact f, per row of a padded batch."""
    out = np.empty(p.shape[0])
    d_emp = 1.0 / delta_occ if delta_emp is None else delta_emp
    _exact_uniform_kernel(
        np.ascontiguousarray(p, float),
        np.asarray(n, np.int64),
        int(h),
        float(delta_occ),
        float(d_emp),
        out,
    )
    return out


# ---------------------------------------------------------------------------------------------
# Beams
# ---------------------------------------------------------------------------------------------


def paper_beams(rng: np.random.Generator, trials: int, cells: int):
    p = rng.uniform(0.0, 1.0, (trials, cells))
    edges = np.tile(np.arange(cells + 1) * RES, (trials, 1))
    return p, edges, np.full(trials, cells, dtype=np.int64)


def grid_ray_beams(rng: np.random.Generator, trials: int, length_m: float):
    """Rays of length_m from a random point at a random angle through a RES grid (uneven cells)."""
    rows = []
    for _ in range(trials):
        x0, y0 = rng.uniform(0.0, RES, 2)
        ang = rng.uniform(0.0, 2.0 * math.pi)
        cuts = [np.array([0.0, length_m])]
        for start, d in ((x0, math.cos(ang)), (y0, math.sin(ang))):
            if abs(d) > 1e-12:
                ks = np.arange(-int(length_m / RES) - 2, int(length_m / RES) + 3)
                t = (ks * RES - start) / d
                cuts.append(t[(t > 0.0) & (t < length_m)])
        rows.append(np.unique(np.concatenate(cuts)))
    n = np.array([r.size - 1 for r in rows], dtype=np.int64)
    width = int(n.max())
    edges = np.empty((trials, width + 1))
    for i, r in enumerate(rows):
        edges[i, : r.size] = r
        edges[i, r.size :] = r[-1]
    p = rng.uniform(0.0, 1.0, (trials, width))
    p[np.arange(width)[None, :] >= n[:, None]] = 0.0
    return p, edges, n


@njit(cache=True)
def _julian_naive_kernel(p, edges, n, sigma, dz, delta_occ, delta_emp, P, out):
    """Julian et al. in the naive O(n^3 lambda_z) form, for a labelled timing row only: P(Z = z)
    recomputed inside the loop over cells (what `mi.julian_mi` was before it followed §II-B's
    O(n^2 lambda_z)). Bit-identical values; tests/test_mi.py checks it."""
    norm = 1.0 / (sigma * math.sqrt(2.0 * math.pi))
    for r in range(p.shape[0]):
        nr = n[r]
        e = 1.0
        for j in range(nr):
            P[j + 1] = e * p[r, j]
            e = e * (1.0 - p[r, j])
        p0 = e
        length = edges[r, nr] - edges[r, 0]
        steps = max(1, int(math.ceil(length / dz - 1e-9))) if length > 0.0 else 0
        h = length / steps if steps > 0 else 0.0
        total = 0.0
        for i in range(nr):
            cell_mi = 0.0
            k = 0
            for m in range(steps):
                z = edges[r, 0] + (m + 0.5) * h
                while k < nr - 1 and z >= edges[r, k + 1]:
                    k += 1
                pz = 0.0
                for j in range(nr):
                    u = (z - 0.5 * (edges[r, j] + edges[r, j + 1])) / sigma
                    pz += P[j + 1] * norm * math.exp(-0.5 * u * u)
                dlt = delta_emp if i < k else (delta_occ if i == k else 1.0)
                cell_mi += pz * mi._f_exact(dlt, p[r, i]) * h
            cell_mi += p0 * mi._f_exact(delta_emp, p[r, i])
            total += cell_mi
        out[r] = max(total, 0.0)


def julian_naive(p, edges, n, sigma, dz, delta_occ=DELTA_OCC, delta_emp=None):
    """(B,) MI of the naive O(n^3 lambda_z) Julian et al. loop (`_julian_naive_kernel`)."""
    p = np.ascontiguousarray(p, dtype=np.float64)
    edges = np.ascontiguousarray(edges, dtype=np.float64)
    n = np.ascontiguousarray(n, dtype=np.int64)
    d_emp = 1.0 / delta_occ if delta_emp is None else delta_emp
    out = np.empty(p.shape[0])
    _julian_naive_kernel(p, edges, n, sigma, dz, delta_occ, d_emp, np.empty(p.shape[1] + 1), out)
    return out
