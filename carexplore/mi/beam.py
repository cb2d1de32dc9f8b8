"""The one per-beam MI dispatch: `beam_mi` picks each method's kernel for a traversed beam.

Batch evaluation (`carexplore.mi.evaluate`) and fused path scoring (`carexplore.plan.pathscore`)
both call it, so a method's kernel choice lives here alone:

- approx-fsmi (Eq. 6): the constant-width path (Theorem 3) when the beam's cells all have one
  width, the diagonal path when the 2Δ+2 window is narrower than the beam, else the per-j window;
- fsmi (Theorem 1, Algorithm 1): the exact double sum;
- uniform-fsmi (Theorem 4): its own kernel (beams sampled at a constant step);
- approx-csqmi / csqmi (Eq. 3): the banded constant-width path where it applies, else the window
  (the full band for csqmi);
- julian (§II-B): numerical integration over z, O(n^2 lambda_z).

`kernel_args` resolves a method's parameters into the scalars and tables `beam_mi` takes, and
`beam_scratch` allocates the work arrays for beams of up to `width` cells.
"""

from __future__ import annotations

import time

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from carexplore.methods import MI_METHODS
from carexplore.mi.csqmi import _approx_csqmi_uniform_beam, _csqmi_window_beam
from carexplore.mi.fsmi import (
    _approx_fsmi_diag_beam,
    _approx_fsmi_uniform_beam,
    _fsmi_exact_beam,
    _fsmi_window_beam,
    _uniform_fsmi_beam,
)
from carexplore.mi.julian import _julian_beam
from carexplore.mi.tables import _GAUSS_TAB, _GAUSS_Y, _PHI_TAB, _PHI_X, _f_table, _uniform_width

# The kernel's method codes: one compiled dispatch serves every method (the branch is per beam
# and always goes the same way, so it costs nothing measurable).
METHOD_CODES: dict[str, int] = {
    "approx-fsmi": 0,
    "fsmi": 1,
    "uniform-fsmi": 2,
    "approx-csqmi": 3,
    "csqmi": 4,
    "julian": 5,
}
assert set(METHOD_CODES) == set(MI_METHODS)

PHI_TABLE = _PHI_TAB  # (K, 4) Hermite rows of Phi on [-8.5, 8.5]
GAUSS_TABLE = _GAUSS_TAB  # (K, 4) Hermite rows of exp(-y^2 / 4) on [0, 17.5]


def kernel_args(
    method: str, q: dict
) -> tuple[int, float, int, int, float, float, float, np.ndarray]:
    """(code, sigma, delta, H, dz, delta_occ, delta_emp, f table) of `method` from its resolved
    parameters `q` (`carexplore.mi.resolve_params`); unused entries get harmless values."""
    d_occ = float(q.get("delta_occ", 1.5))  # type: ignore[arg-type]
    d_emp = float(q.get("delta_emp", 1.0 / d_occ))  # type: ignore[arg-type]
    return (
        METHOD_CODES[method],
        float(q.get("sigma", 1.0)),  # type: ignore[arg-type]
        int(q.get("delta", 0)),  # type: ignore[arg-type]
        int(q.get("H", 0)),  # type: ignore[arg-type]
        float(q.get("dz", 1.0)),  # type: ignore[arg-type]
        d_occ,
        d_emp,
        _f_table(d_occ, d_emp),
    )


@njit(cache=True)
def beam_scratch(width, delta, hh):
    """Work arrays of `beam_mi` for beams of up to `width` cells (delta, H as passed to it)."""
    dmax = max(min(delta, width + 1), 0)
    return (
        np.empty(width + 1),  # 0 P: first-hit probabilities
        np.empty(width + 2),  # 1 C
        np.empty(width + 1),  # 2 s
        np.empty(width + 1),  # 3 m
        np.empty(width + 2 * dmax + 2),  # 4 cpad
        np.empty(width + 2 * dmax + 3),  # 5 spad
        np.empty(dmax + 1),  # 6 g
        np.empty(width + 1),  # 7 V
        np.empty(width + 1),  # 8 mu
        np.empty(width + 2 * dmax + 1),  # 9 ppad
        np.empty(width + 2 * dmax + 1),  # 10 vpad
        np.empty(dmax + 1),  # 11 e
        np.empty(dmax + 1),  # 12 eh
        np.empty(width + 2 * max(min(hh, width), 0) + 2),  # 13 dpad
    )


@njit(cache=True, inline="always")
def beam_mi(code, p, edges, nr, sigma, delta, hh, dz, delta_occ, delta_emp, phitab, ftab, gtab, w):
    """MI [nats] of one traversed beam, p[:nr] and edges[:nr+1], with method `code`
    (`METHOD_CODES`); `w` is `beam_scratch(width >= nr, delta, hh)`."""
    P, C, s, m, cpad, spad, g, V, mu, ppad, vpad, e, eh, dpad = w
    inv_sigma = 1.0 / sigma
    if code == 0:  # approx-fsmi (Eq. 6)
        phi_inv_h = phitab.shape[0] / (2.0 * _PHI_X)
        dr = min(delta, nr)
        uw = _uniform_width(edges, nr)
        if uw > 0.0:
            return _approx_fsmi_uniform_beam(
                p, nr, uw * inv_sigma, dr, phitab, phi_inv_h, ftab, P, cpad, g
            )
        if 2 * dr + 2 <= nr:  # the window is narrower than the beam
            return _approx_fsmi_diag_beam(
                p, edges, nr, inv_sigma, dr, phitab, phi_inv_h, ftab, P, cpad, spad, m
            )
        return _fsmi_window_beam(p, edges, nr, inv_sigma, dr, phitab, phi_inv_h, ftab, P, C, s)
    if code == 1:  # fsmi (Theorem 1)
        phi_inv_h = phitab.shape[0] / (2.0 * _PHI_X)
        return _fsmi_exact_beam(p, edges, nr, inv_sigma, phitab, phi_inv_h, ftab, P, C, s, m)
    if code == 2:  # uniform-fsmi (Theorem 4)
        return _uniform_fsmi_beam(p, nr, hh, ftab, P, dpad)
    if code == 3 or code == 4:  # approx-csqmi, csqmi (Eq. 3)
        g_inv_h = gtab.shape[0] / _GAUSS_Y
        d = min(delta, nr + 1) if code == 3 else nr + 1
        uw = _uniform_width(edges, nr) if code == 3 else -1.0
        if uw > 0.0:
            return _approx_csqmi_uniform_beam(
                p, nr, uw * inv_sigma, d, gtab, g_inv_h, P, V, ppad, vpad, e, eh
            )
        return _csqmi_window_beam(p, edges, nr, inv_sigma, d, gtab, g_inv_h, P, V, mu)
    return _julian_beam(p, edges, nr, sigma, dz, delta_occ, delta_emp, P, m, V, mu)


@intrinsic
def cycle_counter(typingctx):
    """The CPU's cycle counter (LLVM's readcyclecounter: rdtsc on x86, a constant-rate clock where
    the CPU has constant_tsc), for timing one stage inside a kernel that does several: a stage's
    share of the ticks times the call's wall time. 0 where the target has no counter."""

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.IntType(64), [])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.readcyclecounter")
        return builder.call(fn, [])

    return types.int64(), codegen


CHUNK_S = 0.2  # [s] target wall time of one kernel call: how soon a Python signal handler runs
FIRST_CHUNK = 64  # rows in the first call (julian: well under CHUNK_S); later ones sized from it


def run_chunked(kernel, n_rows: int, args: tuple, out: np.ndarray) -> None:
    """`kernel(r0, r1, *args, out)` over rows 0..n_rows-1 in chunks of about `CHUNK_S` wall time
    each, sized from the time the previous chunk took, so that control returns to Python (and
    its signal handlers: SIGTERM, SIGINT) that often even in a long julian evaluation. A fast
    method takes a few calls per batch (the chunk grows up to 8x per call)."""
    r = 0
    chunk = FIRST_CHUNK
    while r < n_rows:
        e = min(n_rows, r + chunk)
        t0 = time.perf_counter()
        kernel(r, e, *args, out)
        dt = time.perf_counter() - t0
        r = e
        grow = CHUNK_S / dt if dt > 0.0 else 8.0
        chunk = max(1, int(chunk * min(8.0, grow)))


def _make_batch(code: int):
    """The batch loop of one method: `beam_mi` with `code` frozen in as a constant (a closure
    constant is a compile-time constant to numba), so the compiler keeps only that method's
    branch of the inlined dispatch and the loop is as tight as a hand-written per-method one.
    With the code a runtime value, `bench beam` measured 0.69-0.73 us per 100-cell approx-fsmi
    beam against 0.45 us."""

    @njit(cache=True)
    def batch(r0, r1, p, edges, n, sigma, delta, hh, dz, delta_occ, delta_emp, phitab, ftab, gtab,
              out):  # fmt: skip
        w = beam_scratch(p.shape[1], delta, hh)
        for r in range(r0, r1):
            out[r] = beam_mi(code, p[r], edges[r], n[r], sigma, delta, hh, dz, delta_occ,
                             delta_emp, phitab, ftab, gtab, w)  # fmt: skip

    return batch


_BATCH = {c: _make_batch(c) for c in sorted(set(METHOD_CODES.values()))}


def evaluate_batch(
    method: str, q: dict, p: np.ndarray, edges: np.ndarray, n: np.ndarray
) -> np.ndarray:
    """MI of each row of an already-checked padded batch with resolved parameters `q`."""
    out = np.empty(p.shape[0])
    if p.shape[0] == 0:
        return out
    code, sigma, delta, hh, dz, d_occ, d_emp, ftab = kernel_args(method, q)
    args = (p, edges, n, sigma, delta, hh, dz, d_occ, d_emp, _PHI_TAB, ftab, _GAUSS_TAB)
    run_chunked(_BATCH[code], p.shape[0], args, out)
    return out
