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

import numpy as np
from numba import njit
from numpy.typing import NDArray

from carexplore.methods import MI_METHODS, MI_PARAMS
from carexplore.mi.beam import evaluate_batch
from carexplore.mi.tables import (  # noqa: F401  (the tables' internals, for the tests)
    _GAUSS_INV_H,
    _GAUSS_TAB,
    _PHI_INV_H,
    _PHI_TAB,
    _f_exact,
    _f_of_o,
    _f_pair_numpy,
    _f_table,
    _gauss,
    _phi,
    _uniform_width,
)

__all__ = [
    "METHODS",
    "approx_csqmi",
    "approx_fsmi",
    "csqmi",
    "evaluate",
    "resolve_params",
    "fsmi",
    "julian_mi",
    "uniform_fsmi",
]

METHODS: tuple[str, ...] = MI_METHODS  # the one list lives in carexplore.methods

FloatArray = NDArray[np.float64]


# ---------------------------------------------------------------------------------------------
# Parameters and validation
# ---------------------------------------------------------------------------------------------

_PARAMS: dict[str, tuple[str, ...]] = MI_PARAMS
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
    return evaluate_batch(method, q, p, edges, n)


def resolve_params(method: str, params: dict[str, object]) -> dict[str, object]:
    """`method`'s keyword parameters checked and completed with their defaults (what
    `evaluate` applies); `ValueError` names a bad one. For callers of `beam.kernel_args`."""
    return _resolve(method, params)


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
    """Julian et al.'s MI (§II-B, Eq. 2 summed over cells), the baseline: O(n^2 lambda_z) for n
    cells and lambda_z integration points per cell.

    Each cell's I(M_i; Z) is a midpoint-rule sum over z (step <= dz [m]) of
    P(Z = z) f(delta_i(z), r_i) dz, P(Z = z) the mixture of the cells' Gaussians, computed once
    per z and shared by every cell. Converges to :func:`fsmi` as dz -> 0.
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

