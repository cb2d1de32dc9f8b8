"""The FSMI family on one beam: FSMI (Theorem 1, Algorithm 1), Approx-FSMI (Eq. 6, Theorem 3)
and Uniform-FSMI (Theorem 4). Each kernel fills caller-provided scratch and returns MI [nats]."""

from __future__ import annotations

from numba import njit

from carexplore.mi.tables import _FM, _f_pair, _pc_terms, _phi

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
