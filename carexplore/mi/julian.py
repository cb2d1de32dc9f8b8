"""The original numerical-integration MI of Julian et al. (§II-B), one beam per call."""

from __future__ import annotations

import math

from numba import njit

from carexplore.mi.tables import _f_exact, _first_hit


@njit(cache=True)
def _julian_beam(p, edges, n, sigma, dz, delta_occ, delta_emp, P, acc, f_emp, f_occ):
    """Julian et al. as §II-B states it: O(n^2 lambda_z) for n cells and lambda_z = res / dz
    integration points per cell (not optimised beyond that).

    I(M; Z) = sum_i I(M_i; Z), each I(M_i; Z) a midpoint-rule integral over z of
    P(Z = z) f(delta_i(z), r_i) dz. P(Z = z) = sum_j P(e_j) N(z; mu_j, sigma^2) is computed once
    per z (O(n)) and then shared by every cell's term (O(n)), as §II-B counts; z runs over
    [l_1, l_{n+1}] in ceil(length / dz) equal steps (the integrand is 0 outside). delta_i(z) is
    delta_emp for the cells before the one z falls in, delta_occ there and 1 beyond it, where
    f(1, r) = 0 adds nothing. f and the Gaussian are evaluated exactly. The e_0 point mass
    (max-range return) adds P(e_0) f(delta_emp, r_i) to each cell.
    Scratch: P (n + 1), acc, f_emp, f_occ (n each). Each cell's sum runs over z in the same order
    as a per-cell loop would, so the result is that loop's (the O(n^3) form that recomputes P(z)
    inside the loop over cells) to the last bit.
    """
    p0 = _first_hit(p, n, P)
    length = edges[n] - edges[0]
    # a beam of zero length has no z to integrate over; its e_0 term remains
    steps = max(1, int(math.ceil(length / dz - 1e-9))) if length > 0.0 else 0
    h = length / steps if steps > 0 else 0.0
    norm = 1.0 / (sigma * math.sqrt(2.0 * math.pi))
    for i in range(n):
        acc[i] = 0.0
        f_emp[i] = _f_exact(delta_emp, p[i])
        f_occ[i] = _f_exact(delta_occ, p[i])
    k = 0  # the cell z falls in
    for m in range(steps):
        z = edges[0] + (m + 0.5) * h
        while k < n - 1 and z >= edges[k + 1]:
            k += 1
        pz = 0.0
        for j in range(n):
            u = (z - 0.5 * (edges[j] + edges[j + 1])) / sigma
            pz += P[j + 1] * norm * math.exp(-0.5 * u * u)
        for i in range(k):
            acc[i] += pz * f_emp[i] * h
        acc[k] += pz * f_occ[k] * h
    total = 0.0
    for i in range(n):
        total += acc[i] + p0 * f_emp[i]
    return max(total, 0.0)
