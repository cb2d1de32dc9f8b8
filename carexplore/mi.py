"""Mutual information between one range beam and the occupancy cells it crosses.

Zhang, Henderson, Sze, Karaman, "FSMI: Fast computation of Shannon Mutual Information for
information-theoretic mapping", ICRA 2019 (§II-V), and Charrow et al., ICRA 2015 (CSQMI).

A beam crosses cells 1..n, nearest first. ``p[i-1] = o_i`` is the occupancy probability of cell i,
``edges[i-1] = l_i`` its near boundary [m] (``l_1 = 0`` for a beam that starts at the sensor) and
``edges[n] = l_{n+1}`` the beam's end [m]; the cell centre is ``mu_i = (l_i + l_{i+1}) / 2``.
``P(e_j) = o_j prod_{i<j} (1 - o_i)`` is the probability that cell j is the first occupied one
(Algorithm 2) and ``P(e_0) = prod_i (1 - o_i)`` that none is.

Shannon MI (the FSMI family: ``julian``, ``fsmi``, ``approx-fsmi``, ``uniform-fsmi``) is the sum of
the per-cell terms of Eq. 4, ``sum_i int P(z) f(delta_i(z), r_i) dz`` with
``f(delta, r) = log((r + 1) / (r + 1/delta)) - log(delta) / (r delta + 1)`` (the KL divergence of
the updated cell from its prior) and the odds-ratio inverse sensor model ``delta_i(z)``:
``delta_emp`` for the cells before the cell z falls in, ``delta_occ`` for that cell, 1 after it
(Lemma 1).

Conventions (every method follows them):

- ``e_0`` (no cell occupied) is a max-range return. In the FSMI family it adds
  ``P(e_0) * sum_i f(delta_emp, r_i)``: every cell is seen empty, which is how the mapper updates on
  a max-range return. The ``j >= 1`` terms are Theorem 1 with k = 1..n, so a measurement z outside
  ``[l_1, l_{n+1})`` carries no information (F(z) = 0 there). In CSQMI, ``e_0`` is a Gaussian
  return at the beam's end, ``mu_0 = l_{n+1}``; in Approx-CSQMI's band it takes index n + 1.
- ``p`` exactly 0 or 1 gives finite MI: f(delta, r) -> 0 as r -> 0 or r -> inf, and the kernels
  evaluate f as a function of o in [0, 1] so no odds ratio is ever formed. MI is never negative
  (results are clipped at 0, which only ever removes rounding noise or a truncation artefact).
- ``delta_emp`` defaults to ``1 / delta_occ``.
- Bad input (wrong shapes, p outside [0, 1], edges decreasing or not finite, sigma <= 0, an unknown
  method or parameter, H < 0) raises ``ValueError`` whose message names the argument.
- Cells of zero width (a ray through a grid corner) are allowed: edges must be non-decreasing.

Implementation: numba kernels fill preallocated outputs; tables replace the expensive functions
as §III-C describes. Phi (the standard normal CDF), the CSQMI Gaussian kernel and f are each a
piecewise cubic Hermite table, accurate to ~1e-11 absolute, so FSMI stays within ~1e-9 of the
exact double sum. ``f(delta_emp, o)`` is read off the ``f(delta_occ, .)`` table through the identity
``f(delta_emp, r) = f(delta_occ, 1/r)`` (i.e. o -> 1 - o) when ``delta_emp * delta_occ = 1``; other
pairs get their own directly evaluated column. Approx-FSMI / Approx-CSQMI switch to a path that
computes the Gaussian terms once per beam when the beam's cells all have the same width (the
Theorem 3 operation count relies on it); uneven beams (rays through a grid) take the general
path, one table look-up per (boundary, cell) or (cell, cell) pair in the band, ordered by
diagonal so that consecutive look-ups are independent. FSMI and CSQMI always take the general
path (Algorithm 1 and Eq. 3 as written). Kernels are single-threaded (no prange).

Use :func:`evaluate` for batches (the form all app code uses) and the single-beam functions for
one beam; they give identical results.
"""

from __future__ import annotations

import math
import operator
from functools import lru_cache

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy.special import ndtr

__all__ = [
    "METHODS",
    "approx_csqmi",
    "approx_fsmi",
    "csqmi",
    "evaluate",
    "fsmi",
    "julian_mi",
    "uniform_fsmi",
]

METHODS: tuple[str, ...] = (
    "julian",
    "fsmi",
    "approx-fsmi",
    "uniform-fsmi",
    "csqmi",
    "approx-csqmi",
)

FloatArray = NDArray[np.float64]

# ---------------------------------------------------------------------------------------------
# Lookup tables (§III-C): piecewise cubic Hermite interpolation, one row of 4 polynomial
# coefficients per interval, evaluated at t in [0, 1] as c0 + t (c1 + t (c2 + t c3)).
# ---------------------------------------------------------------------------------------------

_PHI_X = 8.5  # Phi is tabulated on [-8.5, 8.5]; Phi(-8.5) = 9.5e-18, so clamping beyond is exact
_PHI_K = 2048  # intervals: max abs error 7e-12 (tests/test_mi.py checks it)
_GAUSS_Y = 17.5  # exp(-y^2/4) is tabulated on [0, 17.5]; exp(-17.5^2/4) = 4e-34
_GAUSS_K = 2048
_F_K_MIN = 256  # f tables start with this many intervals and double until accurate
_F_K_MAX = 1 << 16
_F_TOL = 1e-12  # max abs error of an f table relative to max f


def _hermite_rows(y: FloatArray, dy: FloatArray, h: float) -> FloatArray:
    """(K, 4) cubic Hermite coefficients in t = (x - x_i) / h from K+1 node values/derivatives."""
    y0, y1, d0, d1 = y[:-1], y[1:], h * dy[:-1], h * dy[1:]
    return np.stack([y0, d0, 3.0 * (y1 - y0) - 2.0 * d0 - d1, 2.0 * (y0 - y1) + d0 + d1], axis=1)


def _build_phi_table() -> FloatArray:
    x = np.linspace(-_PHI_X, _PHI_X, _PHI_K + 1)
    h = 2.0 * _PHI_X / _PHI_K
    return np.ascontiguousarray(
        _hermite_rows(ndtr(x), np.exp(-0.5 * x * x) / math.sqrt(2 * math.pi), h)
    )


def _build_gauss_table() -> FloatArray:
    y = np.linspace(0.0, _GAUSS_Y, _GAUSS_K + 1)
    h = _GAUSS_Y / _GAUSS_K
    e = np.exp(-0.25 * y * y)
    return np.ascontiguousarray(_hermite_rows(e, -0.5 * y * e, h))


_PHI_TAB = _build_phi_table()
_PHI_INV_H = _PHI_K / (2.0 * _PHI_X)
_GAUSS_TAB = _build_gauss_table()
_GAUSS_INV_H = _GAUSS_K / _GAUSS_Y


def _f_of_o(delta: float, o: FloatArray) -> tuple[FloatArray, FloatArray]:
    """f(delta, r) and df/do as functions of o = r / (1 + r), exact on [0, 1] including the ends.

    With d = 1 + (delta - 1) o: f = log(delta) - log(d) - (1 - o) log(delta) / d.
    """
    lg = math.log(delta)
    d = 1.0 + (delta - 1.0) * o
    f = lg - np.log(d) - (1.0 - o) * lg / d
    df = -(delta - 1.0) / d + lg / d + (1.0 - o) * lg * (delta - 1.0) / (d * d)
    return f, df


@lru_cache(maxsize=32)
def _f_table(delta_occ: float, delta_emp: float) -> FloatArray:
    """(K, 8) table over o in [0, 1]: columns 0-3 interpolate f(delta_occ, .), 4-7 f(delta_emp, .).

    K doubles from 256 until the table is within _F_TOL (relative to max f) of the exact f at
    the interval midpoints and quarter points. When delta_emp * delta_occ = 1 the emp columns are
    the occ columns mirrored, f(delta_emp, o) = f(delta_occ, 1 - o), so only f(delta_occ) is ever
    evaluated (the single table of §III-C); otherwise f(delta_emp) is evaluated directly.
    """
    mirror = math.isclose(delta_occ * delta_emp, 1.0, rel_tol=1e-14, abs_tol=0.0)
    k = _F_K_MIN
    while True:
        o = np.linspace(0.0, 1.0, k + 1)
        h = 1.0 / k
        fo, dfo = _f_of_o(delta_occ, o)
        if mirror:
            fe, dfe = fo[::-1].copy(), -dfo[::-1]
        else:
            fe, dfe = _f_of_o(delta_emp, o)
        tab = np.ascontiguousarray(
            np.hstack([_hermite_rows(fo, dfo, h), _hermite_rows(fe, dfe, h)])
        )
        # accuracy check off the nodes
        xs = (np.arange(k)[:, None] + np.array([0.25, 0.5, 0.75])[None, :]).ravel() / k
        got_o, got_e = _f_pair_numpy(tab, xs)
        want_o, _ = _f_of_o(delta_occ, xs)
        want_e, _ = _f_of_o(delta_emp, xs)
        scale = max(np.abs(fo).max(), np.abs(fe).max(), 1e-300)
        err = max(np.abs(got_o - want_o).max(), np.abs(got_e - want_e).max()) / scale
        if err <= _F_TOL or k >= _F_K_MAX:
            return tab
        k *= 2


def _f_pair_numpy(tab: FloatArray, o: FloatArray) -> tuple[FloatArray, FloatArray]:
    k = tab.shape[0]
    u = o * k
    i = np.minimum(u.astype(np.int64), k - 1)
    t = u - i
    c = tab[i]
    fo = c[:, 0] + t * (c[:, 1] + t * (c[:, 2] + t * c[:, 3]))
    fe = c[:, 4] + t * (c[:, 5] + t * (c[:, 6] + t * c[:, 7]))
    return fo, fe


# ---------------------------------------------------------------------------------------------
# Small kernels shared by the methods
# ---------------------------------------------------------------------------------------------

_FM = {"contract", "reassoc", "arcp"}  # fastmath subset: no nnan/ninf, clamps stay meaningful


@njit(cache=True, fastmath=_FM)
def _phi(tab, inv_h, x):
    """Phi(x) from the cubic table (Lemma 4); clamped to Phi(+-8.5) outside the table."""
    kmax = tab.shape[0]
    u = (x + _PHI_X) * inv_h
    u = min(max(u, 0.0), float(kmax))
    i = min(int(u), kmax - 1)
    t = u - i
    return tab[i, 0] + t * (tab[i, 1] + t * (tab[i, 2] + t * tab[i, 3]))


@njit(cache=True, fastmath=_FM)
def _gauss(tab, inv_h, y):
    """exp(-y^2 / 4) from the cubic table: the unnormalised N(sigma y; 0, 2 sigma^2) of Eq. 3."""
    kmax = tab.shape[0]
    u = min(abs(y) * inv_h, float(kmax))
    i = min(int(u), kmax - 1)
    t = u - i
    return tab[i, 0] + t * (tab[i, 1] + t * (tab[i, 2] + t * tab[i, 3]))


@njit(cache=True)
def _f_exact(delta, o):
    """f(delta, r) of Eq. 2 as a function of o = r / (1 + r): exact, finite at o = 0 and o = 1."""
    lg = math.log(delta)
    d = 1.0 + (delta - 1.0) * o
    return lg - math.log(d) - (1.0 - o) * lg / d


@njit(cache=True, fastmath=_FM)
def _first_hit(p, n, P):
    """Algorithm 2: P[j] = P(e_j) for j = 1..n, P[0] = P(e_0). Returns P(e_0)."""
    e = 1.0
    for j in range(n):
        P[j + 1] = e * p[j]
        e = e * (1.0 - p[j])  # not e - P[j]: keeps relative precision when o_j is close to 1
    P[0] = e
    return e


@njit(cache=True, fastmath=_FM)
def _f_pair(ftab, o):
    """(f(delta_occ, o), f(delta_emp, o)) from the (K, 8) table: one index, one table row."""
    kf = ftab.shape[0]
    u = o * kf
    i = min(int(u), kf - 1)
    t = u - i
    focc = ftab[i, 0] + t * (ftab[i, 1] + t * (ftab[i, 2] + t * ftab[i, 3]))
    femp = ftab[i, 4] + t * (ftab[i, 5] + t * (ftab[i, 6] + t * ftab[i, 7]))
    return focc, femp


@njit(cache=True, fastmath=_FM)
def _pc_terms(p, n, ftab, P, C, off):
    """Algorithms 2 and 3 in one pass (their recurrences then overlap in the pipeline).

    Fills P[j] = P(e_j) (j = 1..n), P[0] = P(e_0), and C[off + k - 1] = C_k (k = 1..n) with
    C_k = f(delta_occ, r_k) + sum_{i<k} f(delta_emp, r_i). Returns (P(e_0), q_n) where
    q_n = sum_i f(delta_emp, r_i) is the information of a max-range return (e_0).
    """
    e = 1.0
    q = 0.0
    for k in range(n):
        o = p[k]
        focc, femp = _f_pair(ftab, o)
        C[off + k] = q + focc
        q += femp
        P[k + 1] = e * o
        e = e * (1.0 - o)  # not e - P: keeps relative precision when o is close to 1
    P[0] = e
    return e, q


@njit(cache=True, fastmath=_FM)
def _uniform_width(edges, n):
    """Cell width w if the boundaries sit at l_1 + (k - 1) w to within 1e-9 w in total, else -1.

    A sum of deviations rather than an early exit, so the loop vectorises.
    """
    if n == 0:
        return -1.0
    e0 = edges[0]
    w = (edges[n] - e0) / n
    if not w > 0.0:
        return -1.0
    dev = 0.0
    for k in range(1, n):
        dev += abs(edges[k] - (e0 + k * w))
    return w if dev <= 1e-9 * w else -1.0


# ---------------------------------------------------------------------------------------------
# FSMI family, one beam per call; the batch kernels below loop over rows.
# ---------------------------------------------------------------------------------------------


@njit(cache=True, fastmath=_FM)
def _fsmi_window_beam(p, edges, n, inv_sigma, delta, phitab, phi_inv_h, ftab, P, C, s):
    """Theorem 1 (delta >= n) or Eq. 6 (Approx-FSMI, window |k - j| <= delta) for one beam.

    Per first-hit event j the window sum sum_{k=a}^{b} C_k G_{k,j} is summed by parts,
    C_b Phi_{b+1} - C_a Phi_a + sum_{k=a+1}^{b} Phi_k (C_{k-1} - C_k), so each cell boundary's
    Phi((l_k - mu_j) / sigma) is looked up once and shared by the two cells it separates.
    """
    C[0] = 0.0
    p0, qn = _pc_terms(p, n, ftab, P, C, 1)
    C[n + 1] = 0.0
    for b in range(n + 1):
        s[b] = edges[b] * inv_sigma  # boundaries in units of sigma: no division per query
    total = p0 * qn
    for j in range(1, n + 1):
        m = 0.5 * (s[j - 1] + s[j])  # mu_j / sigma
        a = max(1, j - delta)
        bh = min(n, j + delta)
        acc = C[bh] * _phi(phitab, phi_inv_h, s[bh] - m) - C[a] * _phi(
            phitab, phi_inv_h, s[a - 1] - m
        )
        for k in range(a + 1, bh + 1):
            acc += _phi(phitab, phi_inv_h, s[k - 1] - m) * (C[k - 1] - C[k])
        total += P[j] * acc
    return max(total, 0.0)


@njit(cache=True, fastmath=_FM)
def _fsmi_exact_beam(p, edges, n, inv_sigma, phitab, phi_inv_h, ftab, P, C, s, m):
    """Theorem 1 for one beam: sum_j P(e_j) sum_k C_k G_{k,j} over all j, k in 1..n.

    Summed by parts over the cell boundaries, sum_b (C_{b-1} - C_b) sum_j P(e_j) Phi((l_b - mu_j)
    / sigma) with C_0 = C_{n+1} = 0: one Phi look-up per (boundary, cell) pair, n (n + 1) in all,
    each shared by the two cells the boundary separates. The inner loop over j has independent
    iterations, so the look-ups overlap.
    """
    C[0] = 0.0
    p0, qn = _pc_terms(p, n, ftab, P, C, 1)
    C[n + 1] = 0.0
    for b in range(n + 1):
        s[b] = edges[b] * inv_sigma  # boundaries in units of sigma: no division per query
    for j in range(n):
        m[j] = 0.5 * (s[j] + s[j + 1])  # mu_{j+1} / sigma
    pm = P[1 : n + 1]
    total = 0.0
    for b in range(n + 1):  # boundary l_{b+1}
        acc = 0.0
        sb = s[b]
        for j in range(n):
            acc += pm[j] * _phi(phitab, phi_inv_h, sb - m[j])
        total += (C[b] - C[b + 1]) * acc
    return max(total + p0 * qn, 0.0)


@njit(cache=True, fastmath=_FM)
def _approx_fsmi_diag_beam(
    p, edges, n, inv_sigma, delta, phitab, phi_inv_h, ftab, P, cpad, spad, m
):
    """Eq. 6 on a beam of uneven cells, looping over diagonals b - j rather than over j.

    The same sum by parts as `_fsmi_window_beam`, S_j = sum_b Phi((l_b - mu_j) / sigma) c_{b,j} over
    the boundaries b = j - delta .. j + delta + 1, with c = C_{b-1} - C_b inside the window and
    -C_{j-delta}, +C_{j+delta} at its two ends. C is zero-padded (cpad[delta + k] = C_k for
    k = 1 - delta .. n + delta), so the clamp of the window to cells 1..n costs nothing and each
    diagonal is one branch-free pass over j: the table look-ups of consecutive j are independent
    and overlap, where the per-j loop waits on its accumulator. spad (the boundaries in units of
    sigma, padded with the end values where the coefficient is 0) and m (mu_j / sigma) likewise.
    """
    for i in range(delta + 1):
        cpad[i] = 0.0
        cpad[delta + n + 1 + i] = 0.0
    p0, qn = _pc_terms(p, n, ftab, P, cpad, delta + 1)
    s_first = edges[0] * inv_sigma
    s_last = edges[n] * inv_sigma
    for i in range(delta + 1):
        spad[i] = s_first
        spad[delta + n + 2 + i] = s_last
    for b in range(n + 1):
        spad[delta + 1 + b] = edges[b] * inv_sigma  # spad[delta + b] = l_b / sigma, b = 1..n+1
    for j in range(n):
        m[j] = 0.5 * (spad[delta + 1 + j] + spad[delta + 2 + j])  # mu_{j+1} / sigma
    pm = P[1 : n + 1]
    total = 0.0
    # boundary b = j - delta (window start): coefficient -C_{j-delta}
    cb = cpad[1 : 1 + n]
    sb = spad[1 : 1 + n]
    for j in range(n):
        total -= pm[j] * cb[j] * _phi(phitab, phi_inv_h, sb[j] - m[j])
    # inside the window: b = j + d, coefficient C_{b-1} - C_b
    for d in range(-delta + 1, delta + 1):
        c_lo = cpad[delta + d : delta + d + n]  # C_{j+d-1}
        c_hi = cpad[delta + d + 1 : delta + d + 1 + n]  # C_{j+d}
        sb = spad[delta + d + 1 : delta + d + 1 + n]
        for j in range(n):
            total += pm[j] * (c_lo[j] - c_hi[j]) * _phi(phitab, phi_inv_h, sb[j] - m[j])
    # boundary b = j + delta + 1 (window end): coefficient +C_{j+delta}
    cb = cpad[2 * delta + 1 : 2 * delta + 1 + n]
    sb = spad[2 * delta + 2 : 2 * delta + 2 + n]
    for j in range(n):
        total += pm[j] * cb[j] * _phi(phitab, phi_inv_h, sb[j] - m[j])
    return max(total + p0 * qn, 0.0)


@njit(cache=True, fastmath=_FM)
def _approx_fsmi_uniform_beam(p, n, ws, delta, phitab, phi_inv_h, ftab, P, cpad, g):
    """Eq. 6 for a beam of constant cell width w (ws = w / sigma).

    Then G_{k,j} = g_{|k-j|} with g_d = Phi((d + 1/2) ws) - Phi((d - 1/2) ws), computed once per
    beam, and Eq. 6 is
    g_0 sum_j P(e_j) C_j + sum_{d=1}^{delta} g_d sum_j P(e_j) (C_{j+d} + C_{j-d}):
    (delta + 1) n multiplications, plus the 2 n of P(e_j), as Theorem 3 counts. C is stored
    zero-padded by delta cells on both sides (cpad[delta + k - 1] = C_k), which is exactly the
    clamp of the window to cells 1..n, so each diagonal is one branch-free dot product.
    """
    for i in range(delta):
        cpad[i] = 0.0
        cpad[delta + n + i] = 0.0
    p0, qn = _pc_terms(p, n, ftab, P, cpad, delta)
    for d in range(delta + 1):
        g[d] = _phi(phitab, phi_inv_h, (d + 0.5) * ws) - _phi(phitab, phi_inv_h, (d - 0.5) * ws)
    pm = P[1 : n + 1]
    mid = cpad[delta : delta + n]
    s0 = 0.0
    for j in range(n):
        s0 += pm[j] * mid[j]
    total = g[0] * s0
    for d in range(1, delta + 1):
        hi = cpad[delta + d : delta + d + n]
        lo = cpad[delta - d : delta - d + n]
        sd = 0.0
        for j in range(n):
            sd += pm[j] * (hi[j] + lo[j])
        total += g[d] * sd
    return max(total + p0 * qn, 0.0)


@njit(cache=True, fastmath=_FM)
def _uniform_fsmi_beam(p, n, H, ftab, P, dpad):
    """Theorem 4 / Algorithm 4: sum_j P(e_j) (D_{min(n, j+H)} - D_{max(0, j-H-1)}) / (2H + 1).

    D_k = sum_{i<=k} C_i is accumulated in the same pass as P and C, into dpad padded so that the
    clamps are free: dpad[h + 1 + k] = D_k for k = 0..n, zeros before (D_k = 0 for k <= 0), D_n
    after, with h = min(H, n) (a wider window reads nothing more). The j = 0 term is the
    max-range convention P(e_0) q_n, not Theorem 4's D_H / (2H + 1).
    """
    h = min(H, n)
    for i in range(h + 2):
        dpad[i] = 0.0
    e = 1.0
    q = 0.0
    dsum = 0.0
    for k in range(n):
        o = p[k]
        focc, femp = _f_pair(ftab, o)
        dsum += q + focc
        dpad[h + 2 + k] = dsum
        q += femp
        P[k + 1] = e * o
        e = e * (1.0 - o)
    for i in range(h):
        dpad[h + 2 + n + i] = dsum
    pm = P[1 : n + 1]
    hi = dpad[2 * h + 2 : 2 * h + 2 + n]  # D_{j+H}, j = 1..n
    lo = dpad[1 : 1 + n]  # D_{j-H-1}
    acc = 0.0
    for j in range(n):
        acc += pm[j] * (hi[j] - lo[j])
    return max(e * q + acc / (2 * H + 1), 0.0)


@njit(cache=True)
def _julian_beam(p, edges, n, sigma, dz, delta_occ, delta_emp, P):
    """Julian et al. as §II-B describes it, O(n^2 / lambda_z): faithful, not optimised.

    Each cell's I(M_i; Z) is its own midpoint-rule sum over z of P(Z = z) f(delta_i(z), r_i) dz,
    with P(Z = z) = sum_j P(e_j) N(z; mu_j, sigma^2) re-evaluated for every cell and every z.
    z runs over [l_1, l_{n+1}] in ceil(length / dz) equal steps (the integrand is 0 outside);
    f and the Gaussian are evaluated exactly. The e_0 point mass (max-range return) adds
    P(e_0) f(delta_emp, r_i) to each cell.
    """
    p0 = _first_hit(p, n, P)
    length = edges[n] - edges[0]
    # a beam of zero length has no z to integrate over; its e_0 term remains
    steps = max(1, int(math.ceil(length / dz - 1e-9))) if length > 0.0 else 0
    h = length / steps if steps > 0 else 0.0
    norm = 1.0 / (sigma * math.sqrt(2.0 * math.pi))
    total = 0.0
    for i in range(n):
        cell_mi = 0.0
        k = 0  # the cell z falls in
        for m in range(steps):
            z = edges[0] + (m + 0.5) * h
            while k < n - 1 and z >= edges[k + 1]:
                k += 1
            pz = 0.0
            for j in range(n):
                u = (z - 0.5 * (edges[j] + edges[j + 1])) / sigma
                pz += P[j + 1] * norm * math.exp(-0.5 * u * u)
            if i < k:
                dlt = delta_emp
            elif i == k:
                dlt = delta_occ
            else:
                dlt = 1.0
            cell_mi += pz * _f_exact(dlt, p[i]) * h
        cell_mi += p0 * _f_exact(delta_emp, p[i])
        total += cell_mi
    return max(total, 0.0)


# ---------------------------------------------------------------------------------------------
# CSQMI (Eq. 3, corrected)
# ---------------------------------------------------------------------------------------------
#
# Charrow et al.: I_CS = log A + log B - 2 log C with A = int int p(m, z)^2,
# B = int int p(m)^2 p(z)^2,
# C = int int p(m, z) p(m) p(z); P(m) is a product of Bernoullis and p(z | m) = N(z; mu_k, sigma^2)
# around the first occupied cell k (mu_0 = l_{n+1} when none is). Summing over the 2^n maps by
# their first occupied cell gives, with E_jl = N(mu_j - mu_l; 0, 2 sigma^2) and
# s_i = o_i^2 + (1 - o_i)^2, Pi = prod_i s_i,
#     A = E_00 sum_{k=0}^n w_k,  B = Pi sum_{j,l} P(e_j) P(e_l) E_jl,
#     C = sum_{j,l} P(e_j) w_l E_jl,
#     w_k = P(e_k)^2 prod_{i>k} s_i (k >= 1),  w_0 = P(e_0)^2
# (the paper's transcription has prod_{j<l}: a typo; tests/naive.py enumerates maps to check).
# Now w_k = Pi v_k where v is the first-hit distribution of the cells with o'_i = o_i^2 / s_i
# (v_k = o'_k prod_{i<k} (1 - o'_i), v_0 = prod_i (1 - o'_i)), so sum_k v_k = 1, Pi cancels, and
#     I_CS = log sum_{j,l} P(e_j) P(e_l) K_jl - 2 log sum_{j,l} P(e_j) v_l K_jl,
# with the unnormalised kernel K_jl = exp(-(mu_j - mu_l)^2 / (4 sigma^2)) (constants cancel too).
# This is the same number as Eq. 3 without its 2^-n underflow. Approx-CSQMI keeps the pairs with
# index distance |j - l| <= delta in both double sums, e_0 taking index n + 1 (its return sits
# at the beam's far end).


@njit(cache=True, fastmath=_FM)
def _csq_weights(p, n, P, V):
    """P = first-hit probabilities, V = first-hit probabilities for o'_i = o_i^2 / s_i."""
    e = 1.0
    ev = 1.0
    for j in range(n):
        o = p[j]
        o2 = o * o
        b = o2 / (o2 + (1.0 - o) * (1.0 - o))
        P[j + 1] = e * o
        V[j + 1] = ev * b
        e = e * (1.0 - o)
        ev = ev * (1.0 - b)
    P[0] = e
    V[0] = ev


@njit(cache=True, fastmath=_FM)
def _csqmi_window_beam(p, edges, n, inv_sigma, delta, gtab, g_inv_h, P, V, mu):
    """Eq. 3 (delta >= n + 1) or Approx-CSQMI (pairs with |j - l| <= delta) for one beam.

    Each unordered pair {j, l} looks its kernel value up once and feeds both double sums; the
    pairs are visited diagonal by diagonal (l = j + d), so consecutive look-ups are independent.
    """
    _csq_weights(p, n, P, V)
    for j in range(1, n + 1):
        mu[j] = 0.5 * (edges[j - 1] + edges[j]) * inv_sigma
    mu[0] = edges[n] * inv_sigma
    pm = P[1 : n + 1]
    vm = V[1 : n + 1]
    mm = mu[1 : n + 1]
    bsum = 0.0
    csum = 0.0
    for j in range(n):
        bsum += pm[j] * pm[j]
        csum += pm[j] * vm[j]
    bb = 0.0
    cc = 0.0
    for d in range(1, min(delta, n - 1) + 1):
        for j in range(n - d):
            e = _gauss(gtab, g_inv_h, mm[j + d] - mm[j])
            bb += pm[j] * pm[j + d] * e
            cc += (pm[j] * vm[j + d] + pm[j + d] * vm[j]) * e
    # pairs with the max-range event e_0, which takes index n + 1
    p0 = P[0]
    v0 = V[0]
    b0 = 0.0
    c0 = 0.0
    for j in range(max(0, n - delta), n):  # cells j + 1 with n + 1 - (j + 1) <= delta
        e = _gauss(gtab, g_inv_h, mu[0] - mm[j])
        b0 += pm[j] * e
        c0 += (p0 * vm[j] + v0 * pm[j]) * e
    bsum += p0 * p0 + 2.0 * (bb + p0 * b0)
    csum += p0 * v0 + cc + c0
    return max(math.log(bsum) - 2.0 * math.log(csum), 0.0)


@njit(cache=True, fastmath=_FM)
def _approx_csqmi_uniform_beam(p, n, ws, delta, gtab, g_inv_h, P, V, ppad, vpad, e, eh):
    """Approx-CSQMI for a beam of constant cell width w (ws = w / sigma).

    K depends only on the index distance d, e_d = K(d w), and e_0's return at l_{n+1} sits
    (d - 1/2) w from the centre of cell n + 1 - d, eh_d = K((d - 1/2) w): all computed once per
    beam. P and V are stored zero-padded by delta cells (ppad[delta + j - 1] = P(e_j)), so each
    band diagonal is one branch-free dot product that vectorises.
    """
    for i in range(delta):
        ppad[i] = 0.0
        ppad[delta + n + i] = 0.0
        vpad[i] = 0.0
        vpad[delta + n + i] = 0.0
    _csq_weights(p, n, P, V)
    for k in range(n):
        ppad[delta + k] = P[k + 1]
        vpad[delta + k] = V[k + 1]
    for d in range(delta + 1):
        e[d] = _gauss(gtab, g_inv_h, d * ws)
        eh[d] = _gauss(gtab, g_inv_h, (d - 0.5) * ws)
    pm = ppad[delta : delta + n]
    vm = vpad[delta : delta + n]
    b0 = 0.0
    c0 = 0.0
    for j in range(n):
        b0 += pm[j] * pm[j]
        c0 += pm[j] * vm[j]
    bsum = e[0] * b0
    csum = e[0] * c0
    for d in range(1, delta + 1):
        ph = ppad[delta + d : delta + d + n]
        vh = vpad[delta + d : delta + d + n]
        vl = vpad[delta - d : delta - d + n]
        bd = 0.0
        cd = 0.0
        for j in range(n):
            bd += pm[j] * ph[j]
            cd += pm[j] * (vh[j] + vl[j])
        bsum += 2.0 * e[d] * bd
        csum += e[d] * cd
    # pairs with e_0 (index n + 1): cells n + 1 - d for d = 1..delta
    p0 = P[0]
    v0 = V[0]
    bb = 0.0
    cc = 0.0
    for d in range(1, min(delta, n) + 1):
        bb += eh[d] * P[n + 1 - d]
        cc += eh[d] * (p0 * V[n + 1 - d] + v0 * P[n + 1 - d])
    bsum += p0 * p0 + 2.0 * p0 * bb
    csum += p0 * v0 + cc
    return max(math.log(bsum) - 2.0 * math.log(csum), 0.0)


# ---------------------------------------------------------------------------------------------
# Batch kernels: rows of (B, N) padded arrays, one output per row
# ---------------------------------------------------------------------------------------------


@njit(cache=True)
def _fsmi_batch(p, edges, n, sigma, delta, allow_uniform, phitab, ftab, out):
    """FSMI (allow_uniform False) or Approx-FSMI (Eq. 6, allow_uniform True) over a batch.

    Approx-FSMI takes the constant-width path where a beam's cells allow it, the diagonal path
    where the window is narrower than the beam, else the per-j window (a short beam).
    """
    rows, width = p.shape
    dmax = min(delta, width)
    inv_sigma = 1.0 / sigma
    phi_inv_h = phitab.shape[0] / (2.0 * _PHI_X)
    P = np.empty(width + 1)
    C = np.empty(width + 2)
    s = np.empty(width + 1)
    m = np.empty(width + 1)
    cpad = np.empty(width + 2 * dmax + 2)
    spad = np.empty(width + 2 * dmax + 3)
    g = np.empty(dmax + 1)
    for r in range(rows):
        nr = n[r]
        dr = min(delta, nr)
        w = _uniform_width(edges[r], nr) if allow_uniform else -1.0
        if w > 0.0:
            out[r] = _approx_fsmi_uniform_beam(
                p[r], nr, w * inv_sigma, dr, phitab, phi_inv_h, ftab, P, cpad, g
            )
        elif allow_uniform and 2 * dr + 2 <= nr:  # the window is narrower than the beam
            out[r] = _approx_fsmi_diag_beam(
                p[r], edges[r], nr, inv_sigma, dr, phitab, phi_inv_h, ftab, P, cpad, spad, m
            )
        elif not allow_uniform:  # FSMI
            out[r] = _fsmi_exact_beam(
                p[r], edges[r], nr, inv_sigma, phitab, phi_inv_h, ftab, P, C, s, m
            )
        else:
            out[r] = _fsmi_window_beam(
                p[r], edges[r], nr, inv_sigma, min(delta, nr), phitab, phi_inv_h, ftab, P, C, s
            )


@njit(cache=True)
def _uniform_fsmi_batch(p, n, H, ftab, out):
    rows, width = p.shape
    P = np.empty(width + 1)
    dpad = np.empty(width + 2 * min(H, width) + 2)
    for r in range(rows):
        out[r] = _uniform_fsmi_beam(p[r], n[r], H, ftab, P, dpad)


@njit(cache=True)
def _julian_batch(p, edges, n, sigma, dz, delta_occ, delta_emp, out):
    rows, width = p.shape
    P = np.empty(width + 1)
    for r in range(rows):
        out[r] = _julian_beam(p[r], edges[r], n[r], sigma, dz, delta_occ, delta_emp, P)


@njit(cache=True)
def _csqmi_batch(p, edges, n, sigma, delta, allow_uniform, gtab, out):
    """CSQMI (delta >= N + 1, allow_uniform False) or Approx-CSQMI over a batch of beams."""
    rows, width = p.shape
    dmax = min(delta, width + 1)
    inv_sigma = 1.0 / sigma
    g_inv_h = gtab.shape[0] / _GAUSS_Y
    P = np.empty(width + 1)
    V = np.empty(width + 1)
    mu = np.empty(width + 1)
    ppad = np.empty(width + 2 * dmax + 1)
    vpad = np.empty(width + 2 * dmax + 1)
    e = np.empty(dmax + 1)
    eh = np.empty(dmax + 1)
    for r in range(rows):
        nr = n[r]
        w = _uniform_width(edges[r], nr) if allow_uniform else -1.0
        if w > 0.0:
            out[r] = _approx_csqmi_uniform_beam(
                p[r], nr, w * inv_sigma, min(delta, nr + 1), gtab, g_inv_h, P, V, ppad, vpad, e, eh
            )
        else:
            out[r] = _csqmi_window_beam(
                p[r], edges[r], nr, inv_sigma, min(delta, nr + 1), gtab, g_inv_h, P, V, mu
            )


# ---------------------------------------------------------------------------------------------
# Parameters and validation
# ---------------------------------------------------------------------------------------------

_PARAMS: dict[str, tuple[str, ...]] = {
    "julian": ("sigma", "dz", "delta_occ", "delta_emp"),
    "fsmi": ("sigma", "delta_occ", "delta_emp"),
    "approx-fsmi": ("sigma", "delta", "delta_occ", "delta_emp"),
    "uniform-fsmi": ("H", "delta_occ", "delta_emp"),
    "csqmi": ("sigma",),
    "approx-csqmi": ("sigma", "delta"),
}
_REQUIRED: dict[str, tuple[str, ...]] = {
    "julian": ("sigma",),
    "fsmi": ("sigma",),
    "approx-fsmi": ("sigma",),
    "uniform-fsmi": ("H",),
    "csqmi": ("sigma",),
    "approx-csqmi": ("sigma",),
}
_DEFAULTS = {"dz": 0.01, "delta": 3, "delta_occ": 1.5, "delta_emp": None}


def _positive(name: str, value: object, unit: str = "") -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number{unit}, got {value!r}") from None
    if not (math.isfinite(x) and x > 0.0):
        raise ValueError(f"{name} must be a positive finite number{unit}, got {value!r}")
    return x


def _count(name: str, value: object, what: str) -> int:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a non-negative integer ({what}), got {value!r}")
    try:
        k = operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise ValueError(f"{name} must be a non-negative integer ({what}), got {value!r}") from None
    if k < 0:
        raise ValueError(f"{name} must be a non-negative integer ({what}), got {k}")
    return k


def _resolve(method: str, params: dict[str, object]) -> dict[str, object]:
    """Check the scalar parameters of `method` and fill defaults; ValueError names the culprit."""
    if method not in _PARAMS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    allowed = _PARAMS[method]
    for key in params:
        if key not in allowed:
            raise ValueError(
                f"parameter {key!r} does not apply to method {method!r} "
                f"(it takes {', '.join(allowed)})"
            )
    for key in _REQUIRED[method]:
        if key not in params:
            raise ValueError(f"method {method!r} needs parameter {key}")
    out: dict[str, object] = {}
    for key in allowed:
        value = params.get(key, _DEFAULTS.get(key))
        if key == "sigma":
            out[key] = _positive("sigma", value, " [m]")
        elif key == "dz":
            out[key] = _positive("dz", value, " [m]")
        elif key == "delta":
            out[key] = _count("delta", value, "cells")
        elif key == "H":
            out[key] = _count("H", value, "cells")
        elif key == "delta_occ":
            out[key] = _positive("delta_occ", value)
        elif key == "delta_emp":
            out[key] = None if value is None else _positive("delta_emp", value)
    if "delta_occ" in out and out["delta_emp"] is None:
        out["delta_emp"] = 1.0 / float(out["delta_occ"])  # type: ignore[arg-type]
    return out


@njit(cache=True)
def _count_bad(p, edges, n):
    """Number of bad entries in the used part of each row (p[:n], edges[:n+1]) of a padded batch,
    or -1 if some n lies outside [0, N].

    Branch-free sums, so the loops vectorise; `_first_bad` then locates one for the message.
    """
    width = p.shape[1]
    bad = 0
    for r in range(p.shape[0]):
        nr = n[r]
        if nr < 0 or nr > width:
            return -1
        pr = p[r]
        er = edges[r]
        for c in range(nr):
            bad += not (pr[c] >= 0.0 and pr[c] <= 1.0)
        for c in range(nr + 1):
            bad += not (abs(er[c]) < math.inf)
        for c in range(nr):
            bad += er[c + 1] < er[c]
    return bad


@njit(cache=True)
def _first_bad(p, edges, n):
    """(code, row, col) of the first bad entry: 1 p outside [0, 1] or NaN; 2 an edge not finite;
    3 edges[row, col] < edges[row, col - 1]; (0, 0, 0) if none."""
    for r in range(p.shape[0]):
        nr = n[r]
        for c in range(nr):
            if not (p[r, c] >= 0.0 and p[r, c] <= 1.0):
                return 1, r, c
        for c in range(nr + 1):
            if not math.isfinite(edges[r, c]):
                return 2, r, c
        for c in range(1, nr + 1):
            if edges[r, c] < edges[r, c - 1]:
                return 3, r, c
    return 0, 0, 0


def _check_batch(
    p: object, edges: object, n: object
) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
    """Check a padded batch without a Python loop over rows; returns contiguous arrays."""
    p_arr = np.ascontiguousarray(p, dtype=np.float64)
    e_arr = np.ascontiguousarray(edges, dtype=np.float64)
    n_in = np.asarray(n)
    if p_arr.ndim != 2:
        raise ValueError(f"p must have shape (B, N), got shape {p_arr.shape}")
    rows, width = p_arr.shape
    if e_arr.shape != (rows, width + 1):
        raise ValueError(f"edges must have shape (B, N+1) = {(rows, width + 1)}, got {e_arr.shape}")
    if n_in.shape != (rows,):
        raise ValueError(f"n must have shape (B,) = {(rows,)}, got {n_in.shape}")
    if rows and not np.issubdtype(n_in.dtype, np.integer):
        raise ValueError(f"n must hold integers (cells used per row), got dtype {n_in.dtype}")
    n_arr = np.ascontiguousarray(n_in, dtype=np.int64)
    if rows == 0:
        return p_arr, e_arr, n_arr
    bad = _count_bad(p_arr, e_arr, n_arr)
    if bad == 0:
        return p_arr, e_arr, n_arr
    if bad < 0:
        lo, hi = int(n_arr.min()), int(n_arr.max())
        raise ValueError(f"n must lie in [0, N] = [0, {width}], got values in [{lo}, {hi}]")
    code, r, c = _first_bad(p_arr, e_arr, n_arr)
    if code == 1:
        raise ValueError(f"p must lie in [0, 1]; p[{r}, {c}] = {p_arr[r, c]!r}")
    if code == 2:
        raise ValueError(f"edges must be finite; edges[{r}, {c}] = {e_arr[r, c]!r}")
    if code == 3:
        raise ValueError(
            f"edges must be non-decreasing along each beam; edges[{r}, {c}] = {e_arr[r, c]!r} "
            f"< edges[{r}, {c - 1}] = {e_arr[r, c - 1]!r}"
        )
    return p_arr, e_arr, n_arr


def _evaluate_unchecked(
    method: str, p: FloatArray, edges: FloatArray, n: NDArray[np.int64], **params: object
) -> FloatArray:
    """:func:`evaluate` without the array checks, for app code that has validated its batch once.

    `p`, `edges`, `n` must already be C-contiguous float64 / float64 / int64 arrays of shapes
    (B, N), (B, N+1), (B,) that :func:`evaluate` would accept. Scalar parameters are still checked
    (that costs a microsecond). Passing anything else is undefined behaviour, not an error.
    """
    return _run(method, _resolve(method, params), p, edges, n)


def _run(
    method: str, q: dict, p: FloatArray, edges: FloatArray, n: NDArray[np.int64]
) -> FloatArray:
    out = np.empty(p.shape[0])
    if p.shape[0] == 0:
        return out
    if method == "approx-fsmi":
        ftab = _f_table(q["delta_occ"], q["delta_emp"])
        _fsmi_batch(p, edges, n, q["sigma"], q["delta"], True, _PHI_TAB, ftab, out)
    elif method == "uniform-fsmi":
        _uniform_fsmi_batch(p, n, q["H"], _f_table(q["delta_occ"], q["delta_emp"]), out)
    elif method == "approx-csqmi":
        _csqmi_batch(p, edges, n, q["sigma"], q["delta"], True, _GAUSS_TAB, out)
    elif method == "fsmi":
        ftab = _f_table(q["delta_occ"], q["delta_emp"])
        _fsmi_batch(p, edges, n, q["sigma"], p.shape[1] + 1, False, _PHI_TAB, ftab, out)
    elif method == "csqmi":
        _csqmi_batch(p, edges, n, q["sigma"], p.shape[1] + 2, False, _GAUSS_TAB, out)
    else:  # julian
        _julian_batch(p, edges, n, q["sigma"], q["dz"], q["delta_occ"], q["delta_emp"], out)
    return out


# ---------------------------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------------------------


def evaluate(method: str, p: object, edges: object, n: object, **params: object) -> FloatArray:
    """MI of each beam of a padded batch: the form all app code uses.

    Args:
        method: one of :data:`METHODS`.
        p: (B, N) occupancy probabilities o_1..o_n of the crossed cells, nearest first.
        edges: (B, N+1) cell boundaries l_1..l_{n+1} [m].
        n: (B,) int, cells used in each row; entries past n (padding) are ignored.
        **params: ``sigma`` [m] (Gaussian methods, required), ``delta`` [cells] (approx-fsmi,
            approx-csqmi; default 3), ``H`` [cells] (uniform-fsmi, required), ``dz`` [m] (julian;
            default 0.01), ``delta_occ`` (default 1.5), ``delta_emp`` (default 1/delta_occ).

    Returns:
        (B,) MI per beam [nats], identical to the single-beam functions.
    """
    q = _resolve(method, params)  # a bad method or parameter is named before the arrays are read
    p_arr, e_arr, n_arr = _check_batch(p, edges, n)
    return _run(method, q, p_arr, e_arr, n_arr)


def _single(method: str, p: object, edges: object, **params: object) -> float:
    p_arr = np.asarray(p, dtype=np.float64)
    e_arr = np.asarray(edges, dtype=np.float64)
    if p_arr.ndim != 1:
        raise ValueError(
            f"p must be a 1-D array of the cells' occupancy probabilities, got shape {p_arr.shape}"
        )
    if e_arr.shape != (p_arr.shape[0] + 1,):
        raise ValueError(
            f"edges must have shape (n+1,) = ({p_arr.shape[0] + 1},), got {e_arr.shape}"
        )
    n = np.array([p_arr.shape[0]], dtype=np.int64)
    return float(evaluate(method, p_arr[None, :], e_arr[None, :], n, **params)[0])


def julian_mi(
    p: object,
    edges: object,
    sigma: float,
    *,
    dz: float = 0.01,
    delta_occ: float = 1.5,
    delta_emp: float | None = None,
) -> float:
    """Julian et al.'s MI (§II-B, Eq. 2 summed over cells), O(n^2 / lambda_z), the baseline.

    Each cell's I(M_i; Z) is its own midpoint-rule sum over z (step <= dz [m]) of
    P(Z = z) f(delta_i(z), r_i) dz, P(Z = z) the mixture of the cells' Gaussians. Converges to
    :func:`fsmi` as dz -> 0.
    """
    return _single("julian", p, edges, sigma=sigma, dz=dz, delta_occ=delta_occ, delta_emp=delta_emp)


def fsmi(
    p: object,
    edges: object,
    sigma: float,
    *,
    delta_occ: float = 1.5,
    delta_emp: float | None = None,
) -> float:
    """FSMI, Algorithm 1 / Theorem 1: sum_j sum_k P(e_j) C_k G_{k,j}, O(n^2); noise sigma [m]."""
    return _single("fsmi", p, edges, sigma=sigma, delta_occ=delta_occ, delta_emp=delta_emp)


def approx_fsmi(
    p: object,
    edges: object,
    sigma: float,
    *,
    delta: int = 3,
    delta_occ: float = 1.5,
    delta_emp: float | None = None,
) -> float:
    """Approx-FSMI, Eq. 6: Theorem 1 with k restricted to |k - j| <= delta cells, O(n delta)."""
    return _single(
        "approx-fsmi", p, edges, sigma=sigma, delta=delta, delta_occ=delta_occ, delta_emp=delta_emp
    )


def uniform_fsmi(
    p: object, edges: object, H: int, *, delta_occ: float = 1.5, delta_emp: float | None = None
) -> float:
    """Uniform-FSMI, Algorithm 4 / Theorem 4, O(n): noise uniform over the hit cell +- H cells.

    Exact Shannon MI under Eq. 7 for beams of constant cell width; the formula works in cell
    indices, so on an uneven beam it is MI under noise spread over H whole cells either side.
    `edges` is only checked, not used.
    """
    return _single("uniform-fsmi", p, edges, H=H, delta_occ=delta_occ, delta_emp=delta_emp)


def csqmi(p: object, edges: object, sigma: float) -> float:
    """CSQMI of Charrow et al., Eq. 3 (w_l corrected, see the comment above the kernels), O(n^2)."""
    return _single("csqmi", p, edges, sigma=sigma)


def approx_csqmi(p: object, edges: object, sigma: float, *, delta: int = 3) -> float:
    """Approx-CSQMI: Eq. 3 keeping the pairs |j - l| <= delta in both double sums, O(n delta)."""
    return _single("approx-csqmi", p, edges, sigma=sigma, delta=delta)
