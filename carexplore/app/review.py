"""`python run.py review DIR`: a finished (or interrupted) run's summary, timing and figure.

Reads the run folder's files (`carexplore.app.outputs`): `summary.json` and `timing.csv` for
the text; `final_map.npz` (with its optional walls) and `trajectory.csv` for `review.png`: the final
map with the trajectory, and the entropy and explored fraction over simulated time. A missing or
unreadable file is a `UserError` naming it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from carexplore.app import outputs
from carexplore.errors import UserError

FIGURE_NAME = "review.png"


def _fmt(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.6g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def _flatten(d: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """Nested dicts as dotted keys, in the file's order."""
    out: list[tuple[str, Any]] = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping) and v:
            out.extend(_flatten(v, key + "."))
        else:
            out.append((key, v))
    return out


def summary_text(summary: Mapping[str, Any]) -> str:
    """The summary as aligned `key  value` lines (nested keys dotted)."""
    items = _flatten(summary)
    if not items:
        return "  (empty summary)"
    width = max(len(k) for k, _ in items)
    return "\n".join(f"  {k:<{width}}  {_fmt(v)}" for k, v in items)


def timing_text(timing: Mapping[str, Mapping[str, float]]) -> str:
    """The per-method timing table (means as total seconds / total locations or beams)."""
    if not timing:
        return "  (no timed MI evaluations)"
    head = ("method", "rows", "locations", "beams", "seconds", "us/location", "us/beam")
    rows = [
        (
            m,
            str(int(t["rows"])),
            str(int(t["locations"])),
            str(int(t["beams"])),
            f"{t['seconds']:.6g}",
            _fmt(float(t["us_per_location"])),
            _fmt(float(t["us_per_beam"])),
        )
        for m, t in timing.items()
    ]
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]

    def line(r: tuple[str, ...]) -> str:
        cells = [r[0].ljust(widths[0])] + [
            c.rjust(w) for c, w in zip(r[1:], widths[1:], strict=True)
        ]
        return "  " + "  ".join(cells)

    return "\n".join([line(head), *(line(r) for r in rows)])


def render(run_dir: Path, map_doc: Mapping[str, Any], traj: Mapping[str, np.ndarray]) -> Path:
    """Draw `run_dir/review.png`: map + walls + trajectory | entropy | explored fraction."""
    fig = figure(run_dir.name, map_doc, traj)
    path = run_dir / FIGURE_NAME
    fig.savefig(path, dpi=100)
    return path


def figure(title: str, map_doc: Mapping[str, Any], traj: Mapping[str, np.ndarray]) -> Any:
    """The review figure (a matplotlib Figure): map + walls + trajectory | entropy | explored."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    # A bare Figure on the Agg canvas: no pyplot global state, safe in worker processes.
    fig = Figure(figsize=(13, 4.2))
    FigureCanvasAgg(fig)
    ax_map, ax_h, ax_x = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1.3, 1, 1]})

    prob = np.asarray(map_doc["prob"])
    x0, y0 = (float(v) for v in map_doc["origin_xy_m"])
    res = float(map_doc["resolution_m"])
    ny, nx = prob.shape
    # Row iy runs along +y (origin="lower"); 0 free = white, 1 occupied = black.
    ax_map.imshow(
        prob,
        cmap="gray_r",
        vmin=0.0,
        vmax=1.0,
        origin="lower",
        extent=(x0, x0 + nx * res, y0, y0 + ny * res),
        interpolation="nearest",
    )
    walls = map_doc.get("walls")
    if walls is not None and len(walls):
        ax_map.add_collection(
            LineCollection(walls, colors="tab:orange", linewidths=1.5, label="walls (ground truth)")
        )
    t = traj["sim_time_s"]
    if len(t):
        ax_map.plot(traj["x_m"], traj["y_m"], color="tab:red", lw=1.2, label="trajectory")
        ax_map.plot(traj["x_m"][:1], traj["y_m"][:1], "o", color="tab:green", ms=5, label="start")
    if ax_map.get_legend_handles_labels()[0]:
        ax_map.legend(loc="upper right", fontsize=7)
    ax_map.set_aspect("equal")
    # A small margin so walls on the map's border stay visible.
    pad = 0.02 * max(nx, ny) * res
    ax_map.set_xlim(x0 - pad, x0 + nx * res + pad)
    ax_map.set_ylim(y0 - pad, y0 + ny * res + pad)
    ax_map.set_xlabel("x [m]")
    ax_map.set_ylabel("y [m]")
    ax_map.set_title("final map")

    marker = "." if len(t) < 30 else None  # a short (interrupted) run still shows its points
    ax_h.plot(t, traj["entropy"], color="tab:purple", marker=marker)
    ax_h.set_xlabel("simulated time [s]")
    ax_h.set_ylabel("map entropy [nats]")
    ax_h.set_title("entropy")
    ax_x.plot(t, traj["explored_fraction"], color="tab:green", marker=marker)
    ax_x.set_xlabel("simulated time [s]")
    ax_x.set_ylabel("explored fraction")
    ax_x.set_ylim(0.0, 1.0)
    ax_x.set_title("explored")
    for ax in (ax_h, ax_x):
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def review(run_dir: Path) -> str:
    """A run's summary and timing table as text; also renders `run_dir/review.png`."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise UserError(f"{run_dir}: not a run folder (expected a folder with summary.json)")
    if not (run_dir / "summary.json").exists() and (run_dir / "comparison.json").exists():
        runs = sorted(q.parent.name for q in run_dir.parent.glob("*/summary.json"))
        example = f" (e.g. {run_dir.parent / runs[0]})" if runs else ""
        raise UserError(
            f"{run_dir}: a comparison folder (its tables are comparison.md); review takes one "
            f"run's folder{example}")
    summary = outputs.read_summary(run_dir / "summary.json")
    timing = outputs.read_timing(run_dir / "timing.csv")
    map_doc = outputs.load_map(run_dir / "final_map.npz")
    traj = outputs.read_trajectory(run_dir / "trajectory.csv")
    figure = render(run_dir, map_doc, traj)
    return "\n".join(
        [
            f"run {run_dir}",
            "summary:",
            summary_text(summary),
            "MI timing (timing.csv):",
            timing_text(timing),
            f"figure: {figure}",
        ]
    )
