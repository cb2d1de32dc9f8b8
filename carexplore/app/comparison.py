"""Multi-trial comparisons of exploration methods (§VI.B-C, Figs. 3-4 of Zhang et al.).

Every method x trial runs as one `runner.run_trial` task (trial i uses seed base + i, the same
seeds for every method), on a local process pool (`workers`) or on a Ray cluster (`ray_address`,
the optional extra `carexplore[cluster]`). The results land in the usual run folders and in
`OUT/<scenario>_comparison/`: `comparison.json`, `comparison.md` and the PNG figures.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from carexplore.app import outputs
from carexplore.app.pool import run_local
from carexplore.app.runner import TrialSpec, run_trial
from carexplore.errors import UserError

# The paper's figures, for the tables (µs): §VI.B per beam (Xeon E5-2695), §VI.C per location (TX2).
PAPER_US_PER_BEAM = {"approx-csqmi": 12.4, "approx-fsmi": 8.3, "uniform-fsmi": 4.9}
PAPER_US_PER_LOCATION = {"approx-csqmi": 422.7, "approx-fsmi": 148.7, "uniform-fsmi": 111.4}
STAT_KEYS = ("path_length_m", "sim_time_s", "explored_fraction", "collisions", "wall_time_s")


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


def _mean_std(values: Sequence[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return {"mean": math.nan, "std": math.nan}
    return {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if a.size > 1 else 0.0}


def aggregate(summaries: Sequence[dict[str, Any]], methods: Sequence[str]) -> dict[str, Any]:
    """The `comparison.json` document: per method, its trials and mean/std of each statistic."""
    out: dict[str, Any] = {"methods": {}}
    for m in methods:
        trials = sorted((s for s in summaries if s["method"] == m), key=lambda s: s["seed"])
        entry: dict[str, Any] = {"trials": trials}
        for key in STAT_KEYS:
            entry[key] = _mean_std([s[key] for s in trials])
        for key in ("mi_us_per_beam", "mi_us_per_location"):
            entry[key] = _mean_std([s[key][m] for s in trials if m in s.get(key, {})])
        entry["completed"] = sum(s["status"] == "completed" for s in trials)
        out["methods"][m] = entry
    return out


def _fmt(d: dict[str, float], digits: int = 2) -> str:
    if not np.isfinite(d["mean"]):
        return "-"
    return f"{d['mean']:.{digits}f} ± {d['std']:.{digits}f}"


def markdown(doc: dict[str, Any], scenario: str) -> str:
    """The tables a reader of the paper looks for (Fig. 3b, §VI.B and §VI.C timings)."""
    methods = doc["methods"]
    lines = [f"# {scenario}: comparison of exploration methods", ""]
    lines += [
        "## Trajectory length and exploration (Fig. 3b)",
        "",
        "| method | trials | path length [m] | sim time [s] | explored | collisions |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for m, e in methods.items():
        lines.append(
            f"| {m} | {len(e['trials'])} | {_fmt(e['path_length_m'])} | {_fmt(e['sim_time_s'], 1)} "
            f"| {_fmt(e['explored_fraction'], 3)} | {_fmt(e['collisions'], 1)} |"
        )
    if "frontier" in methods and np.isfinite(methods["frontier"]["path_length_m"]["mean"]):
        f_len = methods["frontier"]["path_length_m"]["mean"]
        lines += [
            "",
            "Path length relative to nearest-frontier (the paper: MI methods ~16% shorter):",
            "",
        ]
        for m, e in methods.items():
            if m != "frontier" and np.isfinite(e["path_length_m"]["mean"]) and f_len > 0:
                gain = 100 * (1 - e["path_length_m"]["mean"] / f_len)
                word = "shorter" if gain >= 0 else "longer"
                lines.append(f"- {m}: {abs(gain):.1f}% {word}")
    lines += [
        "",
        "## MI evaluation cost (this machine vs the paper)",
        "",
        "| method | µs/beam | paper µs/beam (§VI.B, Xeon) | µs/location "
        "| paper µs/location (§VI.C, TX2) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for m, e in methods.items():
        if m == "frontier":
            continue
        lines.append(
            f"| {m} | {_fmt(e['mi_us_per_beam'])} | {PAPER_US_PER_BEAM.get(m, '-')} "
            f"| {_fmt(e['mi_us_per_location'], 1)} | {PAPER_US_PER_LOCATION.get(m, '-')} |"
        )
    lines.append("")
    return "\n".join(lines)


def _figures(doc: dict[str, Any], folder: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from carexplore.app.outputs import load_map

    methods = doc["methods"]
    names = list(methods)
    written = []

    fig, ax = plt.subplots(figsize=(5, 3.5))
    means = [methods[m]["path_length_m"]["mean"] for m in names]
    stds = [methods[m]["path_length_m"]["std"] for m in names]
    ax.bar(names, means, yerr=stds, capsize=4, color="tab:blue")
    ax.set_ylabel("trajectory length [m]")
    ax.set_title("Trajectory length per method (Fig. 3b)")
    fig.tight_layout()
    written.append(folder / "trajectory_length.png")
    fig.savefig(written[-1], dpi=120)
    plt.close(fig)

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for i, m in enumerate(names):
        for k, s in enumerate(methods[m]["trials"]):
            tr = _read_trajectory(Path(s["run_dir"]) / "trajectory.csv")
            if tr is None:
                continue
            kw = {"color": f"C{i}", "alpha": 0.8, "label": m if k == 0 else None}
            a1.plot(tr["sim_time_s"], tr["entropy"], **kw)
            a2.plot(tr["path_length_m"], tr["entropy"], **kw)
    a1.set_xlabel("simulated time [s]")
    a2.set_xlabel("distance travelled [m]")
    for a in (a1, a2):
        a.set_ylabel("map entropy [nats]")
        a.legend(fontsize=8)
    fig.suptitle("Map entropy during exploration (Fig. 4d)")
    fig.tight_layout()
    written.append(folder / "entropy.png")
    fig.savefig(written[-1], dpi=120)
    plt.close(fig)

    timed = [m for m in names if np.isfinite(methods[m]["mi_us_per_beam"]["mean"])]
    if timed:
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.5))
        a1.bar(
            timed,
            [methods[m]["mi_us_per_beam"]["mean"] for m in timed],
            yerr=[methods[m]["mi_us_per_beam"]["std"] for m in timed],
            capsize=4,
        )
        a1.set_ylabel("µs per beam")
        a2.bar(
            timed,
            [methods[m]["mi_us_per_location"]["mean"] for m in timed],
            yerr=[methods[m]["mi_us_per_location"]["std"] for m in timed],
            capsize=4,
            color="tab:orange",
        )
        a2.set_ylabel("µs per sensor location")
        fig.suptitle("MI evaluation cost, traversal and independence included")
        fig.tight_layout()
        written.append(folder / "timing.png")
        fig.savefig(written[-1], dpi=120)
        plt.close(fig)

    fig, axes = plt.subplots(1, len(names), figsize=(4 * len(names), 4), squeeze=False)
    for ax, m in zip(axes[0], names, strict=True):
        ax.set_title(m)
        ax.set_aspect("equal")
        if not methods[m]["trials"]:
            continue
        run = Path(methods[m]["trials"][0]["run_dir"])
        try:
            mp = load_map(run / "final_map.npz")
        except Exception:  # a run that died before saving its map: leave the panel empty
            continue
        prob, (x0, y0), res = mp["prob"], mp["origin_xy_m"], float(mp["resolution_m"])
        ny, nx = prob.shape
        ax.imshow(
            1 - prob,
            cmap="gray",
            origin="lower",
            vmin=0,
            vmax=1,
            extent=(x0, x0 + nx * res, y0, y0 + ny * res),
        )
        tr = _read_trajectory(run / "trajectory.csv")
        if tr is not None:
            ax.plot(tr["x_m"], tr["y_m"], color="tab:red", lw=1)
    fig.suptitle("Final map and trajectory, first trial of each method (Fig. 3a)")
    fig.tight_layout()
    written.append(folder / "final_maps.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)
    return written


def _read_trajectory(path: Path) -> dict[str, np.ndarray] | None:
    from carexplore.app.outputs import read_trajectory

    try:
        return read_trajectory(path)
    except (UserError, OSError):  # a run that died early: leave its curve out
        return None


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
    **common: Any,
) -> Path:
    """Run every method x trial, then write the comparison folder; returns its path."""
    from carexplore.sim.scenario import load_scenario

    name = load_scenario(scenario).name
    specs = trial_specs(scenario, methods, trials, seed, out_dir, **common)
    if ray_address is not None:
        summaries = _run_on_ray(specs, ray_address, progress)
    else:
        summaries = run_local(specs, workers, progress).summaries
    folder = Path(out_dir) / f"{name}_comparison"
    folder.mkdir(parents=True, exist_ok=True)
    doc = aggregate(summaries, methods)
    doc["scenario"] = name
    doc["seeds"] = [seed + i for i in range(trials)]
    outputs.write_json(folder / "comparison.json", doc)
    (folder / "comparison.md").write_text(markdown(doc, name))
    _figures(doc, folder)
    return folder


def _run_on_ray(specs: list[TrialSpec], address: str, progress: Any) -> list[dict[str, Any]]:
    try:
        import ray
    except ImportError as exc:
        raise UserError(
            "--ray needs Ray: install the extra with `uv sync --extra cluster`"
        ) from exc
    ray.init(
        address=None if address == "local" else address,
        ignore_reinit_error=True,
        include_dashboard=False,
        log_to_driver=False,
    )
    try:
        remote = ray.remote(run_trial)
        pending = [remote.remote(spec) for spec in specs]
        results = []
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            results.append(ray.get(done[0]))
            if progress:
                progress(results[-1])
        return results
    finally:
        ray.shutdown()
