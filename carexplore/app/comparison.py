"""Multi-trial comparisons of exploration methods (§VI.B-C, Figs. 3-4 of Zhang et al.).

Every method x trial runs as one `runner.run_trial` task (trial i uses seed base + i, the same
seeds for every method), on a local process pool (`workers`, `pool.run_local`) or on a Ray
cluster (`ray_address`, `cluster.run_on_ray`, the extra `carexplore[cluster]`). The results land
in the usual run folders and in `OUT/<scenario>_comparison/` (`-2`, `-3`, ... when that exists,
unless `force`): `comparison.json`, `comparison.md` and the PNG figures (`figures.py`).

`comparison.json` per method: the trials' summaries, mean/std of each statistic, the coverage
metrics `t90_s`, `d90_m`, `t95_s`, `d95_m` as {"mean", "std", "reached"} (over the trials that
reached the level; null when none did), the MI timings, the stop reasons; at the top `status`
("completed", or "partial" with `missing` trials when some did not finish), `seeds` and
`provenance`. Path lengths are compared with frontier's only at equal coverage (`relative`).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from carexplore.app import outputs
from carexplore.app.pool import TaskResults, run_local
from carexplore.app.runner import TrialSpec
from carexplore.errors import UserError
from carexplore.explore.coverage import coverage_metrics

# The paper's figures, for the tables (µs): §VI.B per beam (Xeon E5-2695), §VI.C per location (TX2).
PAPER_US_PER_BEAM = {"approx-csqmi": 12.4, "approx-fsmi": 8.3, "uniform-fsmi": 4.9}
PAPER_US_PER_LOCATION = {"approx-csqmi": 422.7, "approx-fsmi": 148.7, "uniform-fsmi": 111.4}
PAPER_RATIO = 0.84  # §VI.B: the MI methods' paths about 16% shorter than nearest-frontier's
STAT_KEYS = ("path_length_m", "sim_time_s", "explored_fraction", "collisions", "wall_time_s")
# aggregated when the summaries carry them
OPTIONAL_STAT_KEYS = ("recoveries", "path_aborts", "turns", "reverse_m", "gear_changes")
COVERAGE_KEYS = ("t90_s", "d90_m", "t95_s", "d95_m")
TIMING_KEYS = ("mi_us_per_beam", "mi_us_per_location", "mi_only_us_per_beam")
ENTROPY_STOP = "entropy below threshold"
BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0  # the confidence intervals are reproducible


def trial_specs(
    scenario: str, methods: Sequence[str], trials: int, seed: int, out_dir: str, **common: Any
) -> list[TrialSpec]:
    """method x trial specs; trial i of every method uses seed + i."""
    if trials < 1:
        raise UserError(f"--trials must be >= 1, got {trials}")
    return [
        TrialSpec(scenario=scenario, method=m, seed=seed + i, out_dir=out_dir, **common)
        for m in methods
        for i in range(trials)
    ]


# -- statistics ---------------------------------------------------------------------------------


def _mean_std(values: Sequence[float]) -> dict[str, float | None]:
    a = np.asarray([v for v in values if v is not None], dtype=float)
    if a.size == 0:
        return {"mean": None, "std": None}
    return {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if a.size > 1 else 0.0}


def trial_coverage(summary: dict[str, Any]) -> dict[str, float | None]:
    """t90_s, d90_m, t95_s, d95_m of one trial: from its summary, or computed from its
    trajectory.csv when the summary predates them (None: not reached, or no trajectory)."""
    if all(k in summary for k in COVERAGE_KEYS):
        return {k: summary[k] for k in COVERAGE_KEYS}
    try:
        tr = outputs.read_trajectory(Path(summary["run_dir"]) / "trajectory.csv")
    except (UserError, OSError, KeyError):
        return dict.fromkeys(COVERAGE_KEYS)
    return coverage_metrics(tr["sim_time_s"], tr["path_length_m"], tr["explored_fraction"])


def _reached(values: Sequence[float | None]) -> dict[str, Any]:
    got = [v for v in values if v is not None]
    return {**_mean_std(got), "reached": len(got)}


def method_entry(trials: list[dict[str, Any]], method: str) -> dict[str, Any]:
    """The per-method fields of comparison.json (and of sweep.json's methods)."""
    trials = sorted(trials, key=lambda s: s["seed"])
    for s in trials:
        for k, v in trial_coverage(s).items():
            s.setdefault(k, v)
    entry: dict[str, Any] = {"trials": trials}
    for key in STAT_KEYS:
        entry[key] = _mean_std([s[key] for s in trials])
    for key in OPTIONAL_STAT_KEYS:
        if any(key in s for s in trials):
            entry[key] = _mean_std([s[key] for s in trials if key in s])
    for key in COVERAGE_KEYS:
        entry[key] = _reached([s[key] for s in trials])
    for key in TIMING_KEYS:
        if key != "mi_only_us_per_beam" or any(key in s for s in trials):
            entry[key] = _mean_std([s[key][method] for s in trials if method in s.get(key, {})])
    entry["completed"] = sum(s["status"] == "completed" for s in trials)
    entry["stop_reasons"] = dict(Counter(s.get("stop_reason") or s["status"] for s in trials))
    return entry


def bootstrap_ratio(
    a: Sequence[float], b: Sequence[float], *, seed: int = BOOTSTRAP_SEED
) -> dict[str, float] | None:
    """mean(a) / mean(b) with a 95% percentile-bootstrap interval (trials resampled
    independently in each group, fixed seed); None when either group has under 2 values."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.size < 2 or y.size < 2 or not y.mean() > 0:
        return None
    rng = np.random.default_rng(seed)
    mx = x[rng.integers(0, x.size, (BOOTSTRAP_RESAMPLES, x.size))].mean(axis=1)
    my = y[rng.integers(0, y.size, (BOOTSTRAP_RESAMPLES, y.size))].mean(axis=1)
    ok = my > 0
    lo, hi = np.percentile(mx[ok] / my[ok], [2.5, 97.5])
    return {
        "ratio": float(x.mean() / y.mean()),
        "ci95": [float(lo), float(hi)],
        "n": [x.size, y.size],
    }


def comparable_measure(methods: dict[str, Any]) -> tuple[str | None, str]:
    """Which path-length measure compares methods at equal coverage, and why: the whole path
    when every run stopped at the entropy threshold (§VI.B), else the distance to 95% / 90%
    coverage when every method reached it at least twice, else none."""
    trials = [s for e in methods.values() for s in e["trials"]]
    if trials and all(s.get("stop_reason") == ENTROPY_STOP for s in trials):
        return "path_length_m", "every run stopped at the entropy threshold (as in §VI.B)"
    for key, pct in (("d95_m", 95), ("d90_m", 90)):
        if all(e[key]["reached"] >= 2 for e in methods.values()):
            return key, (
                f"distance driven until {pct}% of the free area was known, over the trials "
                "that got there (runs did not all stop at the entropy threshold)"
            )
    return None, (
        "the runs ended on the time budget or before 90% coverage in fewer "
        "than 2 trials of some method, so their path lengths measure different amounts of "
        "exploration"
    )


def relative(methods: dict[str, Any]) -> dict[str, Any]:
    """Each MI method's path relative to frontier's (and to each other) at equal coverage."""
    key, why = comparable_measure(methods)
    out: dict[str, Any] = {"measure": key, "why": why, "vs_frontier": {}, "pairs": {}}
    if key is None or "frontier" not in methods:
        return out

    def values(m: str) -> list[float]:
        return [s[key] for s in methods[m]["trials"] if s.get(key) is not None]

    mi = [m for m in methods if m != "frontier"]
    for m in mi:
        r = bootstrap_ratio(values(m), values("frontier"))
        if r is not None:
            r["paper_holds"] = r["ratio"] <= PAPER_RATIO
            r["separated"] = r["ci95"][1] < 1.0 or r["ci95"][0] > 1.0
        out["vs_frontier"][m] = r
    for i, m1 in enumerate(mi):
        for m2 in mi[i + 1 :]:
            r = bootstrap_ratio(values(m1), values(m2))
            if r is not None:
                r["separated"] = r["ci95"][1] < 1.0 or r["ci95"][0] > 1.0
            out["pairs"][f"{m1} / {m2}"] = r
    return out


def aggregate(summaries: Sequence[dict[str, Any]], methods: Sequence[str]) -> dict[str, Any]:
    """The `comparison.json` document body: per method its trials and statistics, and the
    equal-coverage path-length comparison."""
    out: dict[str, Any] = {"methods": {}}
    for m in methods:
        out["methods"][m] = method_entry([dict(s) for s in summaries if s["method"] == m], m)
    out["relative"] = relative(out["methods"])
    return out


# -- markdown -----------------------------------------------------------------------------------


def _fmt(d: dict[str, Any] | None, digits: int = 2) -> str:
    if not d or d.get("mean") is None or not math.isfinite(d["mean"]):
        return "-"
    return f"{d['mean']:.{digits}f} ± {d['std']:.{digits}f}"


def _cov(d: dict[str, Any], n: int, digits: int = 1) -> str:
    return f"{_fmt(d, digits)} ({d['reached']}/{n})"


def _stops(e: dict[str, Any]) -> str:
    return ", ".join(f"{r}: {n}" for r, n in e["stop_reasons"].items()) or "-"


def _ratio_text(r: dict[str, Any] | None) -> str:
    if r is None:
        return "- (needs >= 2 trials on each side)"
    lo, hi = r["ci95"]
    return f"{r['ratio']:.3f}× [95% CI {lo:.3f}, {hi:.3f}]"


def markdown(doc: dict[str, Any], scenario: str) -> str:
    """The tables a reader of the paper looks for (Fig. 3b, §VI.B and §VI.C timings)."""
    methods = doc["methods"]
    lines = [f"# {scenario}: comparison of exploration methods", ""]
    if doc.get("status") == "partial":
        lines += [
            f"**Partial**: {len(doc.get('missing', []))} trial(s) did not finish "
            f"({'; '.join(m['trial'] for m in doc.get('missing', []))}).",
            "",
        ]
    lines += [
        "## Trajectory length and exploration (Fig. 3b)",
        "",
        "| method | trials | path length [m] | sim time [s] | explored | collisions "
        "| stop reasons |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for m, e in methods.items():
        lines.append(
            f"| {m} | {len(e['trials'])} | {_fmt(e['path_length_m'])} | {_fmt(e['sim_time_s'], 1)} "
            f"| {_fmt(e['explored_fraction'], 3)} | {_fmt(e['collisions'], 1)} | {_stops(e)} |"
        )
    budget = [
        s for e in methods.values() for s in e["trials"] if s.get("stop_reason") != ENTROPY_STOP
    ]
    if budget:
        why: Counter[str] = Counter()
        for e in methods.values():
            why.update(e["stop_reasons"])
        why.pop(ENTROPY_STOP, None)
        reasons = _stops({"stop_reasons": why})
        lines += [
            "",
            f"Note: {len(budget)} of {sum(len(e['trials']) for e in methods.values())} runs "
            f"did not stop at the entropy threshold ({reasons}); their whole path lengths "
            "measure different amounts of exploration and are not compared.",
        ]
    lines += [
        "",
        "## Coverage (Explore-Bench): time and distance to 90% / 95% of the free area",
        "",
        "mean ± std over the trials that got there (reached/trials).",
        "",
        "| method | t90 [s] | d90 [m] | t95 [s] | d95 [m] |",
        "| --- | --- | --- | --- | --- |",
    ]
    for m, e in methods.items():
        n = len(e["trials"])
        lines.append(
            f"| {m} | {_cov(e['t90_s'], n)} | {_cov(e['d90_m'], n, 2)} | {_cov(e['t95_s'], n)} "
            f"| {_cov(e['d95_m'], n, 2)} |"
        )
    lines += _relative_lines(doc.get("relative") or relative(methods), methods)
    lines += _timing_lines(methods)
    lines.append("")
    return "\n".join(lines)


def _relative_lines(rel: dict[str, Any], methods: dict[str, Any]) -> list[str]:
    lines = ["", "## Path length relative to nearest-frontier, at equal coverage (§VI.B)", ""]
    if "frontier" not in methods:
        return lines + ["(no frontier runs in this comparison)"]
    if all(m == "frontier" for m in methods):
        return lines + ["(no MI method in this comparison to set beside frontier)"]
    if rel["measure"] is None:
        return lines + [f"Not compared: {rel['why']}."]
    lines += [
        f"Measure: `{rel['measure']}`: {rel['why']}. Ratio of means, 95% percentile-bootstrap "
        f"interval over trials ({BOOTSTRAP_RESAMPLES} resamples, seed {BOOTSTRAP_SEED}). "
        f"The paper: MI methods about 16% shorter, i.e. <= {PAPER_RATIO}×.",
        "",
        "| method | / frontier | about 16% shorter? | interval excludes 1? |",
        "| --- | --- | --- | --- |",
    ]
    for m, r in rel["vs_frontier"].items():
        holds = "-" if r is None else ("yes" if r["paper_holds"] else "no")
        sep = "-" if r is None else ("yes" if r["separated"] else "no")
        lines.append(f"| {m} | {_ratio_text(r)} | {holds} | {sep} |")
    rs = [r for r in rel["vs_frontier"].values() if r is not None]
    if rs:
        n_hold = sum(r["paper_holds"] for r in rs)
        n_sep = sum(r["separated"] for r in rs)
        lines += [
            "",
            f'The paper\'s "about 16% shorter" holds for {n_hold} of {len(rs)} MI methods '
            f"(point estimate <= {PAPER_RATIO}×); the interval separates {n_sep} of {len(rs)} "
            "from frontier.",
        ]
    if rel["pairs"]:
        lines += ["", "Between MI methods:", ""]
        for pair, r in rel["pairs"].items():
            verdict = "" if r is None else (" separated" if r["separated"] else " not separated")
            lines.append(f"- {pair}: {_ratio_text(r)}{verdict}")
    return lines


def _timing_lines(methods: dict[str, Any]) -> list[str]:
    timed = [m for m in methods if m != "frontier"]
    if not timed:
        return []
    has_only = any("mi_only_us_per_beam" in methods[m] for m in timed)
    lines = [
        "",
        "## MI evaluation cost (this machine vs the paper)",
        "",
        "Pipeline µs = beam traversal + the independence walk + MI of the counted beams, per "
        "location and per beam (all of a location's beams); MI-only µs = the MI stage alone, per "
        "beam it evaluated (the counted ones, so it can exceed the pipeline's per-beam "
        "figure). The paper's per-beam figure (§VI.B, Xeon) is set "
        "beside the MI-only number, its per-location figure (§VI.C, TX2) beside the pipeline "
        "number. Uniform-FSMI samples each beam at a constant step, so one cell can be counted "
        "twice.",
        "",
        "| method | MI-only µs/beam | paper µs/beam (§VI.B, Xeon) | pipeline µs/beam "
        "| pipeline µs/location | paper µs/location (§VI.C, TX2) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for m in timed:
        e = methods[m]
        only = _fmt(e.get("mi_only_us_per_beam")) if has_only else "- (not measured)"
        lines.append(
            f"| {m} | {only} | {PAPER_US_PER_BEAM.get(m, '-')} | {_fmt(e['mi_us_per_beam'])} "
            f"| {_fmt(e['mi_us_per_location'], 1)} | {PAPER_US_PER_LOCATION.get(m, '-')} |"
        )
    return lines


# -- running ------------------------------------------------------------------------------------


@dataclass
class Outcome:
    """What a comparison or sweep wrote: its folder (or the sweep's DIR), "completed" or
    "partial", the missing trials and the signal that stopped it (None if none)."""

    folder: Path
    status: str
    missing: list[dict[str, Any]] = field(default_factory=list)
    interrupted: str | None = None
    folders: dict[str, Path] = field(default_factory=dict)  # sweep: world -> comparison folder


def output_folder(parent: Path, name: str, *, force: bool) -> Path:
    """`parent/name` under the run folders' suffix rule (`outputs.claim_folder`)."""
    return outputs.claim_folder(parent, name, force=force)


def execute(
    specs: list[TrialSpec],
    *,
    workers: int,
    ray_address: str | None,
    progress: Callable[[dict[str, Any]], None] | None,
    worker_recording_dir: str | None = None,
) -> tuple[TaskResults, dict[str, str]]:
    """Run a trial set on the pool or on Ray; (results, reason per missing trial key)."""
    if ray_address is not None:
        from carexplore.app.cluster import run_on_ray

        res = run_on_ray(specs, ray_address, progress, worker_recording_dir=worker_recording_dir)
        return res, res.reasons
    res = run_local(specs, workers, progress)
    return res, dict(getattr(res, "reasons", {}) or {})


def missing_list(res: TaskResults, reasons: dict[str, str]) -> list[dict[str, Any]]:
    """The missing trials as JSON rows: scenario, method, seed, trial key and reason."""
    from carexplore.app.cluster import trial_key

    out = []
    for spec in res.missing:
        key = trial_key(spec.method, spec.seed, spec.scenario)
        why = reasons.get(key) or (
            f"not run: stopped by {res.interrupted}" if res.interrupted else "failed"
        )
        out.append(
            {
                "scenario": spec.scenario,
                "method": spec.method,
                "seed": spec.seed,
                "trial": key,
                "reason": why,
            }
        )
    return out


def write_comparison(
    folder: Path,
    summaries: Sequence[dict[str, Any]],
    methods: Sequence[str],
    scenario: Any,
    seeds: list[int],
    missing: list[dict[str, Any]],
    interrupted: str | None,
) -> dict[str, Any]:
    """comparison.json, comparison.md and the figures of one world into `folder`."""
    from carexplore.app.figures import comparison_figures

    doc = aggregate(summaries, methods)
    doc = {
        "scenario": scenario.name,
        "status": "partial" if missing or interrupted else "completed",
        "interrupted": interrupted,
        "missing": missing,
        "seeds": seeds,
        **doc,
        "provenance": outputs.provenance(scenario),
    }
    outputs.write_json(folder / "comparison.json", doc)
    (folder / "comparison.md").write_text(markdown(doc, scenario.name))
    comparison_figures(doc, folder)
    return doc


def run_comparison(
    scenario: str,
    methods: Sequence[str],
    trials: int,
    seed: int,
    out_dir: str,
    *,
    workers: int = 1,
    ray_address: str | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    worker_recording_dir: str | None = None,
    **common: Any,
) -> Outcome:
    """Run every method x trial, then write the comparison folder (also when some trials are
    missing or a signal stopped the set: then with "status": "partial")."""
    from carexplore.sim.scenario import load_scenario, with_settings

    sc = with_settings(load_scenario(scenario), common.get("settings", ()))
    specs = trial_specs(scenario, methods, trials, seed, out_dir, **common)
    res, reasons = execute(
        specs,
        workers=workers,
        ray_address=ray_address,
        progress=progress,
        worker_recording_dir=worker_recording_dir,
    )
    folder = output_folder(Path(out_dir), f"{sc.name}_comparison", force=common.get("force", False))
    missing = missing_list(res, reasons)
    write_comparison(
        folder,
        res.summaries,
        methods,
        sc,
        [seed + i for i in range(trials)],
        missing,
        res.interrupted,
    )
    return Outcome(
        folder, "partial" if missing or res.interrupted else "completed", missing, res.interrupted
    )
