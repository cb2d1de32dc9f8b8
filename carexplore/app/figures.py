"""The PNG figures of a comparison folder (Figs. 3-4 of Zhang et al., Explore-Bench curves).

- `trajectory_length.png`  mean ± std path length per method (Fig. 3b);
- `coverage.png`           explored fraction against simulated time and against distance driven,
                           one line per method with a mean ± std band across trials (Fig. 4d
                           / Explore-Bench style);
- `entropy.png`            map entropy of every trial against time and distance (Fig. 4d);
- `timing.png`             MI cost per beam and per location (pipeline; MI-only when measured);
- `final_maps.png`         the first trial's final map and trajectory per method (Fig. 3a).

Each figure is a bare matplotlib `Figure` on the Agg canvas (no pyplot state), safe anywhere.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from carexplore.app import outputs
from carexplore.errors import UserError

COVERAGE_SAMPLES = 200  # points of the common axis the trials are resampled onto


def _figure(w: float, h: float, ncols: int = 1) -> tuple[Any, Any]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    return fig, axes


def _save(fig: Any, path: Path, dpi: int = 120) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    return path


def _trajectory(summary: dict[str, Any]) -> dict[str, np.ndarray] | None:
    try:
        return outputs.read_trajectory(Path(summary["run_dir"]) / "trajectory.csv")
    except (UserError, OSError, KeyError):  # a run that died early: leave its curve out
        return None


def band(
    curves: list[tuple[np.ndarray, np.ndarray]], *, hold_last: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(axis, mean, std, count) of curves (x ascending, y) resampled on a common axis from 0 to
    the largest x. `hold_last`: a curve that ended keeps its last value (a run that stopped early
    keeps what it explored); else it leaves the average where it ends."""
    xmax = max((float(x[-1]) for x, _ in curves if len(x)), default=0.0)
    axis = np.linspace(0.0, xmax, COVERAGE_SAMPLES)
    ys = np.full((len(curves), axis.size), np.nan)
    for i, (x, y) in enumerate(curves):
        if not len(x):
            continue
        ys[i] = np.interp(axis, x, y)
        if not hold_last:
            ys[i, axis > x[-1]] = np.nan
    count = np.sum(np.isfinite(ys), axis=0)
    with np.errstate(invalid="ignore"):
        mean = np.where(count > 0, np.nansum(ys, axis=0) / np.maximum(count, 1), np.nan)
        dev = np.where(np.isfinite(ys), ys - mean, 0.0)
        std = np.sqrt(np.sum(dev**2, axis=0) / np.maximum(count - 1, 1))
    return axis, mean, np.where(count > 1, std, 0.0), count


def comparison_figures(doc: dict[str, Any], folder: Path) -> list[Path]:
    """Write the comparison's PNGs into `folder`; returns their paths."""
    methods = doc["methods"]
    names = list(methods)
    traj = {m: [t for t in map(_trajectory, methods[m]["trials"]) if t is not None] for m in names}
    written = [_lengths(methods, names, folder), _coverage(traj, names, folder)]
    written.append(_entropy(traj, names, folder))
    timed = [m for m in names if (methods[m]["mi_us_per_beam"].get("mean") is not None)]
    if timed:
        written.append(_timing(methods, timed, folder))
    written.append(_final_maps(methods, names, folder))
    return written


def _lengths(methods: dict[str, Any], names: list[str], folder: Path) -> Path:
    fig, (ax,) = _figure(5, 3.5)
    mean = [methods[m]["path_length_m"]["mean"] or 0.0 for m in names]
    std = [methods[m]["path_length_m"]["std"] or 0.0 for m in names]
    ax.bar(names, mean, yerr=std, capsize=4, color="tab:blue")
    ax.set_ylabel("trajectory length [m]")
    ax.set_title("Trajectory length per method (Fig. 3b)")
    return _save(fig, folder / "trajectory_length.png")


def _coverage(traj: dict[str, list], names: list[str], folder: Path) -> Path:
    fig, (a1, a2) = _figure(10, 3.8, 2)
    for i, m in enumerate(names):
        if not traj[m]:
            continue
        for ax, xkey, hold in ((a1, "sim_time_s", True), (a2, "path_length_m", True)):
            axis, mean, std, count = band(
                [(t[xkey], t["explored_fraction"]) for t in traj[m]], hold_last=hold
            )
            ax.plot(axis, mean, color=f"C{i}", label=f"{m} (n={len(traj[m])})")
            ax.fill_between(axis, mean - std, mean + std, color=f"C{i}", alpha=0.2, lw=0)
    a1.set_xlabel("simulated time [s]")
    a2.set_xlabel("distance driven [m]")
    for ax in (a1, a2):
        ax.set_ylabel("explored fraction")
        ax.set_ylim(0.0, 1.02)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="lower right")
    fig.suptitle("Coverage, mean ± std across trials (a finished run keeps its final value)")
    return _save(fig, folder / "coverage.png")


def _entropy(traj: dict[str, list], names: list[str], folder: Path) -> Path:
    fig, (a1, a2) = _figure(10, 3.8, 2)
    for i, m in enumerate(names):
        for k, tr in enumerate(traj[m]):
            kw = {"color": f"C{i}", "alpha": 0.8, "label": m if k == 0 else None}
            a1.plot(tr["sim_time_s"], tr["entropy"], **kw)
            a2.plot(tr["path_length_m"], tr["entropy"], **kw)
    a1.set_xlabel("simulated time [s]")
    a2.set_xlabel("distance driven [m]")
    for a in (a1, a2):
        a.set_ylabel("map entropy [nats]")
        if any(traj.values()):
            a.legend(fontsize=8)
    fig.suptitle("Map entropy during exploration (Fig. 4d)")
    return _save(fig, folder / "entropy.png")


def _timing(methods: dict[str, Any], timed: list[str], folder: Path) -> Path:
    fig, (a1, a2) = _figure(9, 3.5, 2)
    x = np.arange(len(timed))
    has_only = any(methods[m].get("mi_only_us_per_beam", {}).get("mean") for m in timed)
    w = 0.4 if has_only else 0.8

    def col(key: str, what: str) -> list[float]:
        return [(methods[m].get(key) or {}).get(what) or 0.0 for m in timed]

    a1.bar(
        x - (w / 2 if has_only else 0),
        col("mi_us_per_beam", "mean"),
        w,
        yerr=col("mi_us_per_beam", "std"),
        capsize=4,
        label="pipeline",
    )
    if has_only:
        a1.bar(
            x + w / 2,
            col("mi_only_us_per_beam", "mean"),
            w,
            yerr=col("mi_only_us_per_beam", "std"),
            capsize=4,
            label="MI only",
        )
        a1.legend(fontsize=8)
    a1.set_xticks(x, timed)
    a1.set_ylabel("µs per beam")
    a2.bar(
        timed,
        col("mi_us_per_location", "mean"),
        yerr=col("mi_us_per_location", "std"),
        capsize=4,
        color="tab:orange",
    )
    a2.set_ylabel("µs per sensor location (pipeline)")
    fig.suptitle("MI evaluation cost (pipeline: traversal + independence walk + MI)")
    return _save(fig, folder / "timing.png")


def _final_maps(methods: dict[str, Any], names: list[str], folder: Path) -> Path:
    return _save(final_maps_figure(methods, names), folder / "final_maps.png", dpi=110)


def final_maps_figure(methods: dict[str, Any], names: list[str]) -> Any:
    """The Fig. 3a panel figure: first trial's map and trajectory per method, axes in metres."""
    fig, axes = _figure(4 * len(names), 4, len(names))
    for ax, m in zip(axes, names, strict=True):
        ax.set_title(m)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        if not methods[m]["trials"]:
            continue
        first = methods[m]["trials"][0]
        try:
            mp = outputs.load_map(Path(first["run_dir"]) / "final_map.npz")
        except (UserError, KeyError):  # a run that died before saving its map: empty panel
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
        tr = _trajectory(first)
        if tr is not None:
            ax.plot(tr["x_m"], tr["y_m"], color="tab:red", lw=1)
    fig.suptitle("Final map and trajectory, first trial of each method (Fig. 3a)")
    return fig
