"""The original numerical-integration MI of Julian et al. (§II-B), one beam per call."""

from __future__ import annotations

import math

from numba import njit

from carexplore.mi.tables import _f_exact, _first_hit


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
