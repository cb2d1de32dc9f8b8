"""Cauchy-Schwarz quadratic MI (Charrow et al., Eq. 3 with the corrected weight) and its banded
approximation, one beam per call."""

from __future__ import annotations

import math

from numba import njit

from carexplore.mi.tables import _FM, _gauss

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
