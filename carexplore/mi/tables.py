"""Lookup tables (§III-C) and the small kernels every MI method shares.

Phi (the standard normal CDF), the CSQMI Gaussian kernel exp(-y^2/4) and the per-cell KL term f
are piecewise cubic Hermite tables, accurate to ~1e-11 absolute. `first_hit` is Algorithm 2's
P(e_j); `uniform_width` tells whether a beam's cells all have one width (the Theorem 3 paths).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy.special import ndtr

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
