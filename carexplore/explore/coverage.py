"""Coverage metrics in the Explore-Bench sense: when (simulated time) and after how much driving
(path length) a run first knew a given fraction of the reachable free area."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

# The coverage levels reported as t90_s / d90_m and t95_s / d95_m.
COVERAGE_LEVELS: tuple[float, ...] = (0.90, 0.95)


def first_reached(values: ArrayLike, at: ArrayLike, level: float) -> float | None:
    """`at` where `values` first reaches `level` (>=), or None if it never does."""
    v = np.asarray(values, dtype=float)
    a = np.asarray(at, dtype=float)
    if v.shape != a.shape or v.ndim != 1:
        raise ValueError(f"values and at must be equal-length 1-D arrays, got {v.shape}, {a.shape}")
    hit = np.flatnonzero(v >= level)
    return float(a[hit[0]]) if hit.size else None


def coverage_metrics(
    t_s: ArrayLike, path_length_m: ArrayLike, explored_fraction: ArrayLike
) -> dict[str, float | None]:
    """{t90_s, d90_m, t95_s, d95_m}: the simulated time [s] and path length [m] at which the
    explored fraction first reached 90% / 95% (None if never), from per-scan samples."""
    out: dict[str, float | None] = {}
    for level in COVERAGE_LEVELS:
        pct = round(100 * level)
        out[f"t{pct}_s"] = first_reached(explored_fraction, t_s, level)
        out[f"d{pct}_m"] = first_reached(explored_fraction, path_length_m, level)
    return out
