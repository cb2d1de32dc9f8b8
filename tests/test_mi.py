"""carexplore.mi against the brute-force references of tests/naive.py, closed forms, invariants."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.special import ndtr

from carexplore import mi

from . import naive

SIGMA = 0.05  # [m] the paper's range noise (§VI.A)
RES = 0.1  # [m] the paper's cell size


def paper_beam(seed: int, n: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """§VI.A: n cells of 0.1 m (10 m for n = 100), occupancy uniform at random."""
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, 1.0, n), np.arange(n + 1) * RES


def grid_ray(seed: int, length_m: float, res: float = RES) -> tuple[np.ndarray, np.ndarray]:
    """A ray from a random point at a random angle through a square grid: uneven cell widths."""
    rng = np.random.default_rng(seed)
    x0, y0 = rng.uniform(0.0, res, 2)
    ang = rng.uniform(0.0, 2.0 * math.pi)
    c, s = math.cos(ang), math.sin(ang)
    cuts = [0.0, length_m]
    for start, d in ((x0, c), (y0, s)):
        if abs(d) > 1e-12:
            ks = np.arange(-int(length_m / res) - 2, int(length_m / res) + 3)
            t = (ks * res - start) / d
            cuts.extend(t[(t > 0.0) & (t < length_m)])
    edges = np.unique(np.array(cuts))
    p = rng.uniform(0.0, 1.0, edges.size - 1)
    # a few cells known: free, occupied, exactly 0 / 1, as a real map has
    p[rng.random(p.size) < 0.2] = 0.0
    p[rng.random(p.size) < 0.05] = 1.0
    return p, edges


def rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300)


PAPER = [paper_beam(s) for s in range(3)]
UNEVEN = [grid_ray(s, 1.0 + 0.3 * s) for s in range(5)]

# ---------------------------------------------------------------------------------------------
# f, Phi and the lookup tables
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("delta_occ", [1.5, 2.0, 7.0])
def test_f_identity_emp_occ(delta_occ):
    """§III-C: with delta_emp = 1 / delta_occ, f(delta_emp, r) = f(delta_occ, 1 / r)."""
    for r in [1e-6, 0.01, 0.3, 1.0, 2.5, 40.0, 1e5]:
        assert naive.f_r(1.0 / delta_occ, r) == pytest.approx(
            naive.f_r(delta_occ, 1.0 / r), rel=1e-12, abs=1e-15
        )


def test_f_is_kl_and_vanishes_at_the_ends():
    """f(delta, r) is the KL divergence of the updated cell from its prior: >= 0, 0 at o = 0, 1."""
    o = np.linspace(0.0, 1.0, 101)
    for delta in (1.5, 1 / 1.5, 5.0):
        f, _ = mi._f_of_o(delta, o)
        assert f[0] == pytest.approx(0.0, abs=1e-15) and f[-1] == pytest.approx(0.0, abs=1e-15)
        assert np.all(f >= -1e-15)
        want = [naive.f_o(delta, float(x)) for x in o]
        np.testing.assert_allclose(f, want, rtol=1e-10, atol=1e-15)
        post = delta * o / (delta * o + 1 - o)  # Eq. 1 update of o by odds factor delta
        with np.errstate(divide="ignore", invalid="ignore"):
            kl = np.where(post > 0, post * np.log(post / o), 0) + np.where(
                post < 1, (1 - post) * np.log((1 - post) / (1 - o)), 0
            )
        np.testing.assert_allclose(f[1:-1], kl[1:-1], rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("d_occ,d_emp", [(1.5, 1 / 1.5), (2.0, 0.3), (10.0, 0.1), (1.2, 0.95)])
def test_f_table_accuracy(d_occ, d_emp):
    tab = mi._f_table(d_occ, d_emp)
    o = np.random.default_rng(1).uniform(0, 1, 20000)
    o[:3] = [0.0, 1.0, 0.5]
    got_occ, got_emp = mi._f_pair_numpy(tab, o)
    want_occ = np.array([naive.f_o(d_occ, x) for x in o])
    want_emp = np.array([naive.f_o(d_emp, x) for x in o])
    scale = max(want_occ.max(), want_emp.max())
    assert np.abs(got_occ - want_occ).max() <= 1e-10 * scale
    assert np.abs(got_emp - want_emp).max() <= 1e-10 * scale


def test_phi_and_gauss_tables():
    x = np.random.default_rng(2).uniform(-10, 10, 20000)
    phi = np.array([mi._phi(mi._PHI_TAB, mi._PHI_INV_H, v) for v in x])
    assert np.abs(phi - ndtr(x)).max() < 2e-11
    assert mi._phi(mi._PHI_TAB, mi._PHI_INV_H, -50.0) < 1e-17
    assert mi._phi(mi._PHI_TAB, mi._PHI_INV_H, 50.0) == pytest.approx(1.0, abs=1e-16)
    y = np.random.default_rng(3).uniform(-20, 20, 20000)
    g = np.array([mi._gauss(mi._GAUSS_TAB, mi._GAUSS_INV_H, v) for v in y])
    assert np.abs(g - np.exp(-0.25 * y * y)).max() < 2e-11


# ---------------------------------------------------------------------------------------------
# The references agree with each other (so that testing against them means something)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("beam", [paper_beam(7, 6), grid_ray(8, 0.45)], ids=["uniform", "uneven"])
def test_naive_eq3_with_corrected_w_is_the_enumeration(beam):
    p, edges = beam
    assert p.size <= 8
    exact = naive.csqmi_enumerate(p, edges, SIGMA)
    assert naive.csqmi_eq3(p, edges, SIGMA) == pytest.approx(exact, rel=1e-10)
    # the transcribed prod_{j<l} is a typo: it does not give CSQMI
    assert abs(naive.csqmi_eq3(p, edges, SIGMA, paper_typo=True) - exact) > 1e-3


def test_naive_per_cell_integral_converges_to_theorem_1():
    p, edges = grid_ray(4, 0.6)
    exact = naive.fsmi(p, edges, SIGMA)
    errs = [
        abs(naive.julian_integral(p, edges, SIGMA, dz) - exact)
        for dz in (0.02, 0.005, 0.00125, 0.0003)
    ]
    assert all(b < a for a, b in zip(errs, errs[1:], strict=False))
    assert errs[-1] < 1e-3 * exact


# ---------------------------------------------------------------------------------------------
# Each kernel against its reference
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("beam", PAPER + UNEVEN)
def test_fsmi_is_theorem_1(beam):
    p, edges = beam
    assert rel(mi.fsmi(p, edges, SIGMA), naive.fsmi(p, edges, SIGMA)) < 1e-8


@pytest.mark.parametrize("d_occ,d_emp", [(2.0, 0.3), (1.2, 0.95), (4.0, None)])
def test_fsmi_with_other_inverse_sensor_models(d_occ, d_emp):
    for p, edges in (PAPER[0], UNEVEN[1]):
        want = naive.fsmi(p, edges, SIGMA, delta_occ=d_occ, delta_emp=d_emp)
        assert rel(mi.fsmi(p, edges, SIGMA, delta_occ=d_occ, delta_emp=d_emp), want) < 1e-8


@pytest.mark.parametrize("delta", [0, 1, 2, 3, 5])
@pytest.mark.parametrize("beam", [PAPER[0], paper_beam(11, 17), UNEVEN[0], UNEVEN[3]])
def test_approx_fsmi_is_eq_6(beam, delta):
    """Both the constant-width path and the general path compute the windowed double sum."""
    p, edges = beam
    want = naive.fsmi(p, edges, SIGMA, window=delta)
    assert rel(mi.approx_fsmi(p, edges, SIGMA, delta=delta), want) < 1e-8


def test_approx_fsmi_error_on_paper_beams():
    """§VI.A reports < 1e-5 relative error at delta = 3; we need < 1e-6."""
    for p, edges in PAPER:
        assert rel(mi.approx_fsmi(p, edges, SIGMA, delta=3), naive.fsmi(p, edges, SIGMA)) < 1e-6


@pytest.mark.parametrize("beam", [paper_beam(5, 30), UNEVEN[2]], ids=["uniform", "uneven"])
def test_approx_fsmi_converges_to_fsmi(beam):
    p, edges = beam
    sigma = 0.3  # wide noise, so that the truncation error is visible for several delta
    exact = mi.fsmi(p, edges, sigma)
    errs = [abs(mi.approx_fsmi(p, edges, sigma, delta=d) - exact) for d in range(0, p.size + 2)]
    assert all(b <= a + 1e-13 for a, b in zip(errs, errs[1:], strict=False))
    assert errs[0] > 1e-3 * exact
    assert errs[p.size - 1] < 1e-12 * exact  # the window covers the whole beam: Theorem 1


@pytest.mark.parametrize("H", [0, 1, 2, 5, 300])
@pytest.mark.parametrize("beam", [PAPER[1], paper_beam(12, 9), UNEVEN[4]])
def test_uniform_fsmi_is_theorem_4(beam, H):
    p, edges = beam
    assert rel(mi.uniform_fsmi(p, edges, H), naive.uniform_fsmi(p, H)) < 1e-8


@pytest.mark.parametrize(
    "beam", [paper_beam(3, 8), paper_beam(4, 1), grid_ray(5, 0.4), grid_ray(6, 0.3)]
)
def test_csqmi_is_the_map_enumeration(beam):
    p, edges = beam
    assert p.size <= 8
    assert mi.csqmi(p, edges, SIGMA) == pytest.approx(
        naive.csqmi_enumerate(p, edges, SIGMA), rel=1e-8, abs=1e-12
    )


@pytest.mark.parametrize("beam", [PAPER[2], UNEVEN[1]], ids=["uniform", "uneven"])
def test_csqmi_is_eq_3_on_long_beams(beam):
    p, edges = beam
    assert rel(mi.csqmi(p, edges, SIGMA), naive.csqmi_eq3(p, edges, SIGMA)) < 1e-8


@pytest.mark.parametrize("delta", [0, 1, 3, 6])
@pytest.mark.parametrize(
    "beam", [paper_beam(9, 40), paper_beam(10, 3), UNEVEN[0], grid_ray(13, 0.35)]
)
def test_approx_csqmi_is_banded_eq_3(beam, delta):
    p, edges = beam
    want = naive.csqmi_eq3(p, edges, SIGMA, window=delta)
    assert mi.approx_csqmi(p, edges, SIGMA, delta=delta) == pytest.approx(
        max(want, 0.0), rel=1e-8, abs=1e-12
    )


def test_approx_csqmi_converges_to_csqmi():
    p, edges = paper_beam(14, 25)
    sigma = 0.3
    exact = mi.csqmi(p, edges, sigma)
    errs = [abs(mi.approx_csqmi(p, edges, sigma, delta=d) - exact) for d in range(0, p.size + 3)]
    assert errs[0] > 1e-3 * exact
    assert errs[p.size + 1] < 1e-12 * exact
    assert errs[8] < 1e-3 * errs[0]


@pytest.mark.parametrize("beam", [paper_beam(15, 12), grid_ray(16, 0.7)], ids=["uniform", "uneven"])
def test_julian_is_the_per_cell_integral(beam):
    p, edges = beam
    for dz in (0.01, 0.0037):
        assert (
            rel(mi.julian_mi(p, edges, SIGMA, dz=dz), naive.julian_integral(p, edges, SIGMA, dz))
            < 1e-10
        )


def test_julian_converges_to_fsmi_as_dz_shrinks():
    # cell boundaries on the z grid: the midpoint rule is second order, error / 4 per halving
    p, edges = paper_beam(17, 12)
    exact = naive.fsmi(p, edges, SIGMA)
    errs = [rel(mi.julian_mi(p, edges, SIGMA, dz=RES / 2**k), exact) for k in range(1, 8)]
    assert all(3.5 < a / b < 4.5 for a, b in zip(errs, errs[1:], strict=False))
    assert errs[-1] < 3e-6
    # uneven cells: a boundary falls inside a z step, so first order (and not monotone)
    p, edges = grid_ray(17, 0.8)
    exact = naive.fsmi(p, edges, SIGMA)
    coarse = [rel(mi.julian_mi(p, edges, SIGMA, dz=dz), exact) for dz in (0.03, 0.02, 0.01)]
    fine = [rel(mi.julian_mi(p, edges, SIGMA, dz=dz), exact) for dz in (3e-4, 2e-4, 1e-4)]
    assert max(fine) < 0.1 * min(coarse)
    assert fine[-1] < 1e-4


# ---------------------------------------------------------------------------------------------
# Properties
# ---------------------------------------------------------------------------------------------

PARAMS = {
    "julian": {"sigma": SIGMA, "dz": 0.01},
    "fsmi": {"sigma": SIGMA},
    "approx-fsmi": {"sigma": SIGMA, "delta": 3},
    "uniform-fsmi": {"H": 1},
    "csqmi": {"sigma": SIGMA},
    "approx-csqmi": {"sigma": SIGMA, "delta": 2},
}
SINGLE = {
    "julian": lambda p, e: mi.julian_mi(p, e, SIGMA, dz=0.01),
    "fsmi": lambda p, e: mi.fsmi(p, e, SIGMA),
    "approx-fsmi": lambda p, e: mi.approx_fsmi(p, e, SIGMA, delta=3),
    "uniform-fsmi": lambda p, e: mi.uniform_fsmi(p, e, 1),
    "csqmi": lambda p, e: mi.csqmi(p, e, SIGMA),
    "approx-csqmi": lambda p, e: mi.approx_csqmi(p, e, SIGMA, delta=2),
}


def test_methods_tuple():
    assert mi.METHODS == ("julian", "fsmi", "approx-fsmi", "uniform-fsmi", "csqmi", "approx-csqmi")
    assert set(PARAMS) == set(mi.METHODS)


@st.composite
def beams(draw, max_cells: int = 10):
    n = draw(st.integers(0, max_cells))
    p = draw(
        st.lists(
            st.one_of(st.sampled_from([0.0, 1.0, 0.5]), st.floats(0.0, 1.0)), min_size=n, max_size=n
        )
    )
    uniform = draw(st.booleans())
    if uniform:
        w = draw(st.sampled_from([0.02, 0.05, 0.1]))
        edges = np.arange(n + 1) * w
    else:
        widths = draw(st.lists(st.floats(0.0, 0.15), min_size=n, max_size=n))
        edges = np.concatenate([[0.0], np.cumsum(widths)])
    start = draw(st.sampled_from([0.0, 0.0, 0.37]))
    return np.array(p, dtype=float), edges + start


SETTINGS = settings(
    max_examples=40, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


@SETTINGS
@given(beam=beams())
def test_mi_is_finite_and_non_negative(beam):
    p, edges = beam
    for method, f in SINGLE.items():
        v = f(p, edges)
        assert math.isfinite(v) and v >= 0.0, method


@SETTINGS
@given(rows=st.lists(beams(), min_size=1, max_size=5), pad=st.integers(0, 4))
def test_batch_equals_single_and_ignores_padding(rows, pad):
    width = max(p.size for p, _ in rows) + pad
    bsz = len(rows)
    P = np.full((bsz, width), np.nan)  # padding is never read: NaN would poison any sum
    E = np.full((bsz, width + 1), np.nan)
    n = np.zeros(bsz, dtype=np.int64)
    for r, (p, e) in enumerate(rows):
        P[r, : p.size] = p
        E[r, : e.size] = e
        n[r] = p.size
    for method in mi.METHODS:
        got = mi.evaluate(method, P, E, n, **PARAMS[method])
        assert got.shape == (bsz,)
        for r, (p, e) in enumerate(rows):
            assert got[r] == SINGLE[method](p, e), method


def test_certain_cells_give_finite_mi():
    p = np.array([0.0, 0.0, 1.0, 0.3, 1.0])
    edges = np.arange(6) * RES
    for method, f in SINGLE.items():
        v = f(p, edges)
        assert math.isfinite(v) and v >= 0.0, method
    # all cells known empty: a max-range return teaches nothing (f(delta, 0) = 0), nor a hit
    assert mi.fsmi(np.zeros(5), edges, SIGMA) == pytest.approx(0.0, abs=1e-15)
    assert mi.csqmi(np.zeros(5), edges, SIGMA) == pytest.approx(0.0, abs=1e-15)
    assert mi.fsmi(np.ones(5), edges, SIGMA) == pytest.approx(0.0, abs=1e-12)


def test_max_range_convention():
    """e_0 adds P(e_0) sum_i f(delta_emp, r_i) in the FSMI family."""
    p = np.array([0.1, 0.2])
    edges = np.array([0.0, 0.1, 0.2])
    pe0 = 0.9 * 0.8
    e0_term = pe0 * (naive.f_o(1 / 1.5, 0.1) + naive.f_o(1 / 1.5, 0.2))
    assert mi.uniform_fsmi(np.array([0.0, 0.0]), edges, 1) == pytest.approx(0.0, abs=1e-15)
    # with H large every k is in the window and C_k sums are easy to write down
    c1 = naive.f_o(1.5, 0.1)
    c2 = naive.f_o(1 / 1.5, 0.1) + naive.f_o(1.5, 0.2)
    want = e0_term + (0.1 + 0.9 * 0.2) * (c1 + c2) / 11
    assert mi.uniform_fsmi(p, edges, 5) == pytest.approx(want, rel=1e-10)


def test_empty_batch_and_empty_beam():
    for method in mi.METHODS:
        out = mi.evaluate(
            method,
            np.zeros((0, 4)),
            np.zeros((0, 5)),
            np.zeros(0, dtype=np.int64),
            **PARAMS[method],
        )
        assert out.shape == (0,)
        assert SINGLE[method](np.zeros(0), np.zeros(1)) == 0.0


# ---------------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------------

P3 = np.array([[0.2, 0.5, 0.9]])
E3 = np.array([[0.0, 0.1, 0.2, 0.3]])
N3 = np.array([3])


@pytest.mark.parametrize(
    "call,name",
    [
        (lambda: mi.evaluate("nope", P3, E3, N3, sigma=SIGMA), "method"),
        (lambda: mi.evaluate("fsmi", P3, E3, N3, sigma=SIGMA, H=1), "'H'"),
        (lambda: mi.evaluate("csqmi", P3, E3, N3, sigma=SIGMA, delta_occ=2.0), "'delta_occ'"),
        (lambda: mi.evaluate("fsmi", P3, E3, N3), "sigma"),
        (lambda: mi.evaluate("uniform-fsmi", P3, E3, N3), "H"),
        (lambda: mi.evaluate("fsmi", P3, E3, N3, sigma=0.0), "sigma"),
        (lambda: mi.evaluate("fsmi", P3, E3, N3, sigma=-1.0), "sigma"),
        (lambda: mi.evaluate("fsmi", P3, E3, N3, sigma=float("nan")), "sigma"),
        (lambda: mi.evaluate("uniform-fsmi", P3, E3, N3, H=-1), "H"),
        (lambda: mi.evaluate("uniform-fsmi", P3, E3, N3, H=1.5), "H"),
        (lambda: mi.evaluate("approx-fsmi", P3, E3, N3, sigma=SIGMA, delta=-2), "delta"),
        (lambda: mi.evaluate("approx-csqmi", P3, E3, N3, sigma=SIGMA, delta=2.5), "delta"),
        (lambda: mi.evaluate("julian", P3, E3, N3, sigma=SIGMA, dz=0.0), "dz"),
        (lambda: mi.evaluate("fsmi", P3, E3, N3, sigma=SIGMA, delta_occ=0.0), "delta_occ"),
        (lambda: mi.evaluate("fsmi", P3, E3, N3, sigma=SIGMA, delta_emp=-0.5), "delta_emp"),
        (lambda: mi.evaluate("fsmi", P3 + 1.0, E3, N3, sigma=SIGMA), "p"),
        (lambda: mi.evaluate("fsmi", -P3, E3, N3, sigma=SIGMA), "p"),
        (lambda: mi.evaluate("fsmi", P3 * np.nan, E3, N3, sigma=SIGMA), "p"),
        (lambda: mi.evaluate("fsmi", P3[0], E3, N3, sigma=SIGMA), "p"),
        (lambda: mi.evaluate("fsmi", P3, E3[:, :3], N3, sigma=SIGMA), "edges"),
        (lambda: mi.evaluate("fsmi", P3, E3[:, ::-1], N3, sigma=SIGMA), "edges"),
        (
            lambda: mi.evaluate("fsmi", P3, np.where(E3 > 0.15, np.inf, E3), N3, sigma=SIGMA),
            "edges",
        ),
        (lambda: mi.evaluate("fsmi", P3, E3, np.array([4]), sigma=SIGMA), "n"),
        (lambda: mi.evaluate("fsmi", P3, E3, np.array([-1]), sigma=SIGMA), "n"),
        (lambda: mi.evaluate("fsmi", P3, E3, np.array([2.0]), sigma=SIGMA), "n"),
        (lambda: mi.evaluate("fsmi", P3, E3, np.array([3, 3]), sigma=SIGMA), "n"),
        (lambda: mi.fsmi(P3[0], E3[0, :3], SIGMA), "edges"),
        (lambda: mi.fsmi(P3, E3, SIGMA), "p"),
        (lambda: mi.csqmi([0.2, 1.5], [0.0, 0.1, 0.2], SIGMA), "p"),
        (lambda: mi.approx_fsmi([0.2, 0.5], [0.0, 0.2, 0.1], SIGMA), "edges"),
        (lambda: mi.uniform_fsmi([0.2, 0.5], [0.0, 0.1, 0.2], -3), "H"),
        (lambda: mi.julian_mi([0.2], [0.0, 0.1], -SIGMA), "sigma"),
    ],
)
def test_bad_input_names_the_argument(call, name):
    with pytest.raises(ValueError) as info:
        call()
    msg = str(info.value)
    assert re.search(rf"(^|\W){re.escape(name)}(\W|$)", msg), msg
    assert "\n" not in msg


def test_padding_is_not_validated():
    P = np.array([[0.2, 7.0]])  # 7.0 lies in the padding
    E = np.array([[0.0, 0.1, -np.inf]])
    assert mi.evaluate("fsmi", P, E, np.array([1]), sigma=SIGMA)[0] == mi.fsmi(
        [0.2], [0.0, 0.1], SIGMA
    )


def test_unchecked_entry_point_matches():
    p, edges = PAPER[0]
    got = mi._evaluate_unchecked(
        "approx-fsmi",
        p[None, :].copy(),
        edges[None, :].copy(),
        np.array([p.size]),
        sigma=SIGMA,
        delta=3,
    )
    assert got[0] == mi.approx_fsmi(p, edges, SIGMA, delta=3)


# ---------------------------------------------------------------------------------------------
# The benchmark's own exact references
# ---------------------------------------------------------------------------------------------


def test_bench_references_are_the_naive_ones():
    from carexplore.bench import beam as bb

    for p, edges in (paper_beam(20, 30), grid_ray(21, 0.9)):
        P, E, n = p[None, :], edges[None, :], np.array([p.size])
        assert rel(bb.exact_fsmi(P, E, n, SIGMA)[0], naive.fsmi(p, edges, SIGMA)) < 1e-12
        assert rel(bb.exact_csqmi(P, E, n, SIGMA)[0], naive.csqmi_eq3(p, edges, SIGMA)) < 1e-10
        assert rel(bb.exact_uniform(P, n, 1)[0], naive.uniform_fsmi(p, 1)) < 1e-12


def test_zero_length_beam_keeps_the_max_range_term():
    """Cells of zero width (a ray through a grid corner) are allowed; with no length at all only
    the e_0 term P(e_0) sum_i f(delta_emp, r_i) is left, in every FSMI-family method."""
    p = np.array([0.3, 0.6, 0.2])
    edges = np.full(4, 0.4)
    want = 0.7 * 0.4 * 0.8 * sum(naive.f_o(1 / 1.5, o) for o in p)
    for value in (
        mi.julian_mi(p, edges, SIGMA),
        mi.fsmi(p, edges, SIGMA),
        mi.approx_fsmi(p, edges, SIGMA),
        naive.fsmi(p, edges, SIGMA),
        naive.julian_integral(p, edges, SIGMA, 0.01),
    ):
        assert value == pytest.approx(want, rel=1e-9)


@pytest.mark.parametrize(
    "beam,delta",
    [
        (paper_beam(22, 60), 3),  # constant width: g_d once per beam
        (grid_ray(23, 4.0), 3),  # uneven, window narrower than the beam: diagonals
        (grid_ray(24, 0.35), 3),  # uneven and short (2 delta + 2 > n): per-j window
        (grid_ray(25, 4.0), 0),
    ],
    ids=["uniform", "diagonal", "per-j", "diagonal-0"],
)
def test_every_approx_path_is_eq_6(beam, delta):
    p, edges = beam
    n = p.size
    uniform = mi._uniform_width(edges, n) > 0
    assert uniform == (n == 60)
    assert (2 * delta + 2 <= n) == (n > 10)
    want = naive.fsmi(p, edges, SIGMA, window=delta)
    assert rel(mi.approx_fsmi(p, edges, SIGMA, delta=delta), want) < 1e-8
    want = naive.csqmi_eq3(p, edges, SIGMA, window=delta)
    assert mi.approx_csqmi(p, edges, SIGMA, delta=delta) == pytest.approx(want, rel=1e-8)


def test_julian_is_its_naive_cubic_loop_bit_for_bit():
    """The O(n^2 lambda_z) kernel shares P(z) across cells; the naive O(n^3) loop recomputes
    it per cell. Same sums in the same order per cell: the same numbers to the last bit."""
    from carexplore.bench.beam import julian_naive

    rng = np.random.default_rng(3)
    for n in (1, 7, 30):
        p = rng.uniform(size=(4, n))
        p[0, :2] = [0.0, 1.0][: min(n, 2)]
        w = rng.uniform(0.01, 0.1, size=(4, n))
        edges = np.concatenate([np.zeros((4, 1)), np.cumsum(w, axis=1)], axis=1)
        nn = np.full(4, n)
        got = mi.evaluate("julian", p, edges, nn, sigma=SIGMA, dz=0.007)
        want = julian_naive(p, edges, nn, SIGMA, 0.007)
        assert np.array_equal(got, want)


def test_evaluate_runs_in_chunks_with_the_same_values(monkeypatch):
    """mi.evaluate returns to Python between chunks of rows (signal handlers run there, even in
    a long julian batch); chunking changes no value."""
    from carexplore.mi import beam

    rng = np.random.default_rng(5)
    p = rng.uniform(size=(40, 12))
    edges = np.concatenate([np.zeros((40, 1)), np.cumsum(rng.uniform(0.02, 0.1, (40, 12)), 1)], 1)
    n = rng.integers(0, 13, 40)
    whole = mi.evaluate("approx-fsmi", p, edges, n, sigma=SIGMA)
    calls = []
    code = beam.METHOD_CODES["approx-fsmi"]
    real = beam._BATCH[code]

    def spy(r0, r1, *args):
        calls.append((r0, r1))
        real(r0, r1, *args)

    monkeypatch.setattr(beam, "FIRST_CHUNK", 3)
    monkeypatch.setattr(beam, "CHUNK_S", 1e-12)
    monkeypatch.setitem(beam._BATCH, code, spy)
    got = mi.evaluate("approx-fsmi", p, edges, n, sigma=SIGMA)
    assert len(calls) > 3 and calls[0] == (0, 3) and calls[-1][1] == 40
    assert [b for _, b in calls[:-1]] == [a for a, _ in calls[1:]]
    assert np.array_equal(got, whole)
