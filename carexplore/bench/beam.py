"""``python -m carexplore.bench beam``: single-beam accuracy and speed of every MI method.

Reproduces Fig. 2 / §VI.A of Zhang et al. (ICRA 2019): a 10 m beam of 0.1 m cells, occupancy
uniform at random, sigma = 0.05 m, delta_occ = 1 / delta_emp = 1.5; then the same at 50 cells
(5 m, the §VI.B beams). Every method is timed in one process through :func:`carexplore.mi.evaluate`
on whole batches (time per beam = batch time / batch size), after a JIT warm-up, single thread.

Ground truth: the exact Theorem 1 double sum with Phi from math.erf and f evaluated exactly
(the dz -> 0 limit of Julian et al.'s integral, tests/test_mi.py shows the convergence), because
Julian et al. at dz = 10 um would take seconds per beam here. Uniform-FSMI and CSQMI are
different quantities from Shannon MI under Gaussian noise, so each is compared with its own exact
reference: Uniform-FSMI with the Theorem 4 double sum, CSQMI and Approx-CSQMI with the exact
Eq. 3 double sum (corrected w_l, exp from math.exp).
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

import numpy as np

from carexplore import mi
from carexplore.bench.beam_refs import (  # noqa: F401  (re-exported for the tests)
    DELTA_OCC,
    RES,
    exact_csqmi,
    exact_fsmi,
    exact_uniform,
    grid_ray_beams,
    julian_naive,
    paper_beams,
)
from carexplore.bench.common import cpu_name, fail, parse_list, wrote_line

PROG = "python -m carexplore.bench beam"

SIGMA = 0.05  # [m]
DELTA = 3  # [cells] Gaussian truncation of the approximate methods
H = 1  # [cells] half-width of the uniform noise (Uniform-FSMI)
JULIAN_DZ = 0.01  # [m] the paper's lambda_z for the original algorithm

# §VI.A and §VI.B, for the table
PAPER_RATIOS = {
    "fsmi / julian": (">1000", 1000.0),
    "approx-fsmi / fsmi": ("7", 7.0),
    "approx-fsmi / approx-csqmi": ("1.7", 1.7),
    "uniform-fsmi / approx-csqmi": ("3", 3.0),
}
PAPER_US_5M = {"approx-csqmi": 12.4, "approx-fsmi": 8.3, "uniform-fsmi": 4.9}  # §VI.B, Xeon E5-2695


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--trials", type=int, default=10_000, help="random beams per cell count (default 10000)"
    )
    parser.add_argument(
        "--julian-trials",
        type=int,
        default=20,
        help="beams for the slow original algorithm (default 20; ~0.1 s each at 100 cells)",
    )
    parser.add_argument(
        "--cells", default="100,50", help="comma list of cell counts (default 100,50)"
    )
    parser.add_argument(
        "--repeats", type=int, default=7, help="timed whole-batch calls per method (default 7)"
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--out", default="bench_out", help="output folder (default bench_out/)")


# ---------------------------------------------------------------------------------------------
# Timing
# ---------------------------------------------------------------------------------------------


def _time(method: str, p, edges, n, params: dict, repeats: int) -> tuple[float, float, np.ndarray]:
    """(median, best) us per beam over `repeats` whole-batch mi.evaluate calls, and the values."""
    mi.evaluate(method, p[:2], edges[:2], n[:2], **params)  # JIT compile / cache load
    times = []
    values = np.empty(0)
    for _ in range(repeats):
        t0 = time.perf_counter()
        values = mi.evaluate(method, p, edges, n, **params)
        times.append(time.perf_counter() - t0)
    scale = 1e6 / p.shape[0]
    return float(np.median(times)) * scale, float(np.min(times)) * scale, values


def _time_small_batches(method: str, p, edges, n, params: dict, batch: int, calls: int) -> float:
    """us per mi.evaluate call on batches of `batch` beams (the app's beams per pose)."""
    mi.evaluate(method, p[:batch], edges[:batch], n[:batch], **params)
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for c in range(calls):
            s = (c * batch) % max(1, p.shape[0] - batch)
            mi.evaluate(method, p[s : s + batch], edges[s : s + batch], n[s : s + batch], **params)
        best = min(best, (time.perf_counter() - t0) / calls)
    return best * 1e6


def _rel_err(values: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    err = np.abs(values - ref) / np.abs(ref)
    return float(err.mean()), float(err.max())


def _run_cells(
    cells: int, args: argparse.Namespace, rng: np.random.Generator
) -> tuple[list[dict], dict]:
    trials = args.trials
    p, edges, n = paper_beams(rng, trials, cells)
    length = cells * RES
    pu, eu, nu = grid_ray_beams(rng, trials, length)
    t0 = time.perf_counter()
    truth = exact_fsmi(p, edges, n, SIGMA)
    truth_u = exact_fsmi(pu, eu, nu, SIGMA)
    truth_cs = exact_csqmi(p, edges, n, SIGMA)
    truth_cs_u = exact_csqmi(pu, eu, nu, SIGMA)
    truth_unif = exact_uniform(p, n, H)
    ref_s = time.perf_counter() - t0
    gauss = {"sigma": SIGMA}
    fam = {"delta_occ": DELTA_OCC}
    ref_mi = "exact Thm 1 double sum"
    jt = max(1, min(args.julian_trials, trials))
    specs = [
        (
            "julian",
            f"dz={JULIAN_DZ:g} m",
            (p[:jt], edges[:jt], n[:jt]),
            {**gauss, **fam, "dz": JULIAN_DZ},
            truth[:jt],
            ref_mi,
            max(1, min(args.repeats, 3)),
        ),
        ("fsmi", "", (p, edges, n), {**gauss, **fam}, truth, ref_mi, args.repeats),
        (
            "approx-fsmi",
            f"D={DELTA}",
            (p, edges, n),
            {**gauss, **fam, "delta": DELTA},
            truth,
            ref_mi,
            args.repeats,
        ),
        (
            "uniform-fsmi",
            f"H={H}",
            (p, edges, n),
            {**fam, "H": H},
            truth_unif,
            "own: Thm 4 double sum",
            args.repeats,
        ),
        ("csqmi", "", (p, edges, n), gauss, truth_cs, "own: exact Eq. 3 CSQMI", args.repeats),
        (
            "approx-csqmi",
            f"D={DELTA}",
            (p, edges, n),
            {**gauss, "delta": DELTA},
            truth_cs,
            "own: exact Eq. 3 CSQMI",
            args.repeats,
        ),
        (
            "approx-fsmi",
            f"D={DELTA} uneven",
            (pu, eu, nu),
            {**gauss, **fam, "delta": DELTA},
            truth_u,
            ref_mi,
            args.repeats,
        ),
        (
            "approx-csqmi",
            f"D={DELTA} uneven",
            (pu, eu, nu),
            {**gauss, "delta": DELTA},
            truth_cs_u,
            "own: exact Eq. 3 CSQMI",
            args.repeats,
        ),
    ]
    rows = []
    for method, variant, (pp, ee, nn), params, ref, ref_name, reps in specs:
        med, best, values = _time(method, pp, ee, nn, params, reps)
        mean_err, max_err = _rel_err(values, ref)
        rows.append(
            {
                "cells": cells,
                "beam_m": length,
                "method": method,
                "variant": variant,
                "mean_cells": float(nn.mean()),
                "beams": int(pp.shape[0]),
                "reference": ref_name,
                "mean_rel_err": mean_err,
                "max_rel_err": max_err,
                "us_per_beam_median": med,
                "us_per_beam_best": best,
            }
        )
    # the naive O(n^3 lambda_z) form of julian, labelled: what the >1000x claims of older
    # versions of this benchmark were measured against
    pj, ej, nj = p[:jt], edges[:jt], n[:jt]
    julian_naive(pj[:1], ej[:1], nj[:1], SIGMA, JULIAN_DZ)  # compile / load the cache
    times = []
    for _ in range(max(1, min(args.repeats, 3))):
        t0 = time.perf_counter()
        values = julian_naive(pj, ej, nj, SIGMA, JULIAN_DZ)
        times.append(time.perf_counter() - t0)
    mean_err, max_err = _rel_err(values, truth[:jt])
    rows.append(
        {
            "cells": cells,
            "beam_m": length,
            "method": "julian",
            "variant": f"naive O(n^3) dz={JULIAN_DZ:g} m",
            "mean_cells": float(nj.mean()),
            "beams": int(pj.shape[0]),
            "reference": ref_mi,
            "mean_rel_err": mean_err,
            "max_rel_err": max_err,
            "us_per_beam_median": float(np.median(times)) * 1e6 / pj.shape[0],
            "us_per_beam_best": float(np.min(times)) * 1e6 / pj.shape[0],
        }
    )
    extra = {"ref_seconds": ref_s}
    small = min(50, trials)
    for method, params in (
        ("approx-fsmi", {**gauss, **fam, "delta": DELTA}),
        ("uniform-fsmi", {**fam, "H": H}),
        ("approx-csqmi", {**gauss, "delta": DELTA}),
    ):
        extra[f"{method} per call of {small}"] = _time_small_batches(
            method, p, edges, n, params, small, 200
        )
    return rows, extra


def _ratios(rows: list[dict]) -> list[dict]:
    out = []
    for cells in sorted({r["cells"] for r in rows}, reverse=True):
        best = {
            r["method"]: r["us_per_beam_best"]
            for r in rows
            if r["cells"] == cells and "uneven" not in r["variant"] and "naive" not in r["variant"]
        }
        med = {
            r["method"]: r["us_per_beam_median"]
            for r in rows
            if r["cells"] == cells and "uneven" not in r["variant"] and "naive" not in r["variant"]
        }
        naive = [r for r in rows if r["cells"] == cells and "naive" in r["variant"]]
        uneven = {
            r["method"]: r["us_per_beam_best"]
            for r in rows
            if r["cells"] == cells and "uneven" in r["variant"]
        }
        for name, (paper_text, paper_val) in PAPER_RATIOS.items():
            slow, fast = name.split(" / ")[1], name.split(" / ")[0]
            ratio = best[slow] / best[fast]
            entry = {
                "cells": cells,
                "ratio": f"{fast} faster than {slow}",
                "ours_best": ratio,
                "ours_median": med[slow] / med[fast],
                "paper": paper_text,
                "met": ratio >= paper_val,
            }
            if slow in uneven and fast in uneven:
                entry["ours_uneven"] = uneven[slow] / uneven[fast]
            out.append(entry)
            if name == "fsmi / julian" and naive:
                ratio = naive[0]["us_per_beam_best"] / best["fsmi"]
                out.append(
                    {
                        "cells": cells,
                        "ratio": "fsmi faster than julian (naive O(n^3))",
                        "ours_best": ratio,
                        "ours_median": naive[0]["us_per_beam_median"] / med["fsmi"],
                        "paper": paper_text,
                        "met": ratio >= paper_val,
                    }
                )
    return out


def _print_table(rows: list[dict], ratios: list[dict], extras: dict[int, dict], args) -> str:
    lines = [
        "Single-beam MI (Zhang et al. ICRA 2019, Fig. 2 / §VI.A): sigma = 0.05 m,",
        "delta_occ = 1/delta_emp = 1.5, p ~ U(0, 1), 0.1 m cells. Times via mi.evaluate on whole",
        f"batches, 1 thread, after JIT warm-up: best and median of {args.repeats} calls "
        f"(julian: of {min(args.repeats, 3)}), divided by the batch size.",
        f"CPU: {cpu_name()} (shared 2-core machine: timings are noisy; ratios are side by side).",
        "Shannon-MI rows are compared with the exact Theorem 1 double sum (erf, exact f: the",
        "dz -> 0 limit of julian); 'own:' rows are other quantities, compared with their own exact",
        "reference. 'uneven' rows: rays at random angles through a 0.1 m grid (the general code",
        "path; mean cells per beam in parentheses).",
        "",
    ]
    head = (
        f"{'cells':>5} {'method':<13} {'variant':<24} {'beams':>6} {'reference':<24} "
        f"{'mean rel err':>12} {'max rel err':>11} {'us/beam best':>12} {'median':>9}"
    )
    lines += [head, "-" * len(head)]
    for r in rows:
        variant = r["variant"] + (f" ({r['mean_cells']:.0f})" if "uneven" in r["variant"] else "")
        lines.append(
            f"{r['cells']:>5} {r['method']:<13} {variant:<24} {r['beams']:>6} {r['reference']:<24} "
            f"{r['mean_rel_err']:>12.2e} {r['max_rel_err']:>11.2e} "
            f"{r['us_per_beam_best']:>12.3f} {r['us_per_beam_median']:>9.3f}"
        )
    lines.append("")
    head = (
        f"{'cells':>5} {'speed-up':<42} {'ours (best)':>11} {'(median)':>9} {'uneven':>7} "
        f"{'paper':>6}  met"
    )
    lines += [head, "-" * len(head)]
    for q in ratios:
        unev = f"{q['ours_uneven']:.2f}" if "ours_uneven" in q else "-"
        lines.append(
            f"{q['cells']:>5} {q['ratio']:<42} {q['ours_best']:>11.2f} {q['ours_median']:>9.2f} "
            f"{unev:>7} {q['paper']:>6}  {'yes' if q['met'] else 'NO'}"
        )
    lines.append("")
    cts = sorted({r["cells"] for r in rows})
    for variant, order in (("dz=", "O(n^2 lambda_z)"), ("naive", "O(n^3 lambda_z)")):
        jt = {
            r["cells"]: r["us_per_beam_best"]
            for r in rows
            if r["method"] == "julian" and r["variant"].startswith(variant)
        }
        if len(cts) >= 2 and cts[0] in jt and cts[-1] in jt:
            k = cts[-1] / cts[0]
            lines.append(
                f"julian {order}: {cts[-1]} cells take {jt[cts[-1]] / jt[cts[0]]:.2f}x the time of "
                f"{cts[0]} (the order predicts {k ** (2 if 'n^2' in order else 3):.0f}x)"
            )
    for cells, extra in extras.items():
        bits = ", ".join(f"{k}: {v:.1f} us" for k, v in extra.items() if k != "ref_seconds")
        lines.append(f"{cells} cells, app-sized mi.evaluate calls ({bits})")
    if 50 in extras:
        got = {
            r["method"]: r["us_per_beam_best"]
            for r in rows
            if r["cells"] == 50 and "uneven" not in r["variant"]
        }
        paper = ", ".join(
            f"{m} {v} us (ours {got[m]:.2f})" for m, v in PAPER_US_5M.items() if m in got
        )
        lines.append(f"§VI.B, 5 m beams, Xeon E5-2695: {paper}")
    return "\n".join(lines)


def _plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    floor = 1e-17
    markers = {
        "julian": "s",
        "fsmi": "o",
        "approx-fsmi": "^",
        "uniform-fsmi": "D",
        "csqmi": "v",
        "approx-csqmi": "<",
    }
    colors = {
        "julian": "tab:red",
        "fsmi": "tab:blue",
        "approx-fsmi": "tab:green",
        "uniform-fsmi": "tab:purple",
        "csqmi": "tab:orange",
        "approx-csqmi": "tab:brown",
    }
    cell_counts = sorted({r["cells"] for r in rows}, reverse=True)
    fig, axes = plt.subplots(
        1, len(cell_counts), figsize=(6.5 * len(cell_counts), 5.2), sharey=True, squeeze=False
    )
    for ax, cells in zip(axes[0], cell_counts, strict=True):
        for r in (r for r in rows if r["cells"] == cells):
            hollow = "uneven" in r["variant"]
            c = colors[r["method"]]
            label = f"{r['method']} {r['variant']}".strip()
            if r["reference"].startswith("own"):
                label += " (vs own exact)"
            ax.scatter(
                [r["us_per_beam_best"]],
                [max(r["mean_rel_err"], floor)],
                marker=markers[r["method"]],
                s=70,
                facecolors="none" if hollow else c,
                edgecolors=c,
                label=label,
            )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("time per beam [us] (best of whole-batch calls, 1 thread)")
        ax.set_title(f"{cells} cells of 0.1 m ({cells * RES:g} m beam)", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[0][0].set_ylabel("mean relative error")
    fig.suptitle(
        "Single-beam MI: relative error vs time (cf. Fig. 2). Hollow: uneven cells (grid rays); "
        "errors of 0 drawn at 1e-17",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    import numba

    numba.set_num_threads(1)  # the kernels have no prange; this keeps it that way if one is added
    if args.trials < 1 or args.julian_trials < 1 or args.repeats < 1:
        fail(PROG, "--trials, --julian-trials and --repeats must be >= 1")
    cell_counts = parse_list(PROG, args.cells, int, "--cells")
    if min(cell_counts) < 1:
        fail(PROG, f"--cells must list positive integers, got {args.cells!r}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    rows: list[dict] = []
    extras: dict[int, dict] = {}
    for cells in cell_counts:
        r, extra = _run_cells(cells, args, rng)
        rows += r
        extras[cells] = extra
    ratios = _ratios(rows)
    text = _print_table(rows, ratios, extras, args)
    print(text)
    with open(out / "beam.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    with open(out / "beam_ratios.csv", "w", newline="") as fh:
        fields = ["cells", "ratio", "ours_best", "ours_median", "ours_uneven", "paper", "met"]
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(ratios)
    (out / "beam.txt").write_text(text + "\n")
    _plot(rows, out / "beam.png")
    print(
        "\n"
        + wrote_line([out / n for n in ("beam.csv", "beam_ratios.csv", "beam.txt", "beam.png")])
    )
    return 0
