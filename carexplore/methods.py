"""The one list of methods and their parameters.

`MI_METHODS` are the mutual-information methods of `carexplore.mi` (the paper's order);
`EXPLORE_METHODS` adds the nearest-frontier baseline, which scores nothing. `mi_params` turns a
scenario's `[mi]` and `[map]` sections into the keyword arguments of `carexplore.mi.evaluate`.
This module imports neither numba nor the kernels, so loading a scenario compiles nothing.
"""

from __future__ import annotations

from typing import Any

from carexplore.errors import UserError

MI_METHODS: tuple[str, ...] = (
    "julian",
    "fsmi",
    "approx-fsmi",
    "uniform-fsmi",
    "csqmi",
    "approx-csqmi",
)
# The order the command line lists and times them in: the app's default first, julian last.
INFO_METHODS: tuple[str, ...] = (
    "approx-fsmi",
    "fsmi",
    "uniform-fsmi",
    "approx-csqmi",
    "csqmi",
    "julian",
)
FRONTIER = "frontier"
EXPLORE_METHODS: tuple[str, ...] = (*INFO_METHODS, FRONTIER)
# Numerical integration (Julian et al.): timed only when named, warned about when run.
SLOW_METHODS: tuple[str, ...] = ("julian",)
# The `carexplore.mi.evaluate` keyword arguments each method takes.
MI_PARAMS: dict[str, tuple[str, ...]] = {
    "julian": ("sigma", "dz", "delta_occ", "delta_emp"),
    "fsmi": ("sigma", "delta_occ", "delta_emp"),
    "approx-fsmi": ("sigma", "delta", "delta_occ", "delta_emp"),
    "uniform-fsmi": ("H", "delta_occ", "delta_emp"),
    "csqmi": ("sigma",),
    "approx-csqmi": ("sigma", "delta"),
}

assert set(INFO_METHODS) == set(MI_METHODS) == set(MI_PARAMS)


def validate_methods(methods: list[str], *, allow_frontier: bool = True) -> None:
    """Raise `UserError` naming the first unknown method."""
    known = EXPLORE_METHODS if allow_frontier else INFO_METHODS
    for m in methods:
        if m not in known:
            raise UserError(f"unknown method {m!r}: choose from {', '.join(known)}")


def mi_params(scenario: Any, method: str) -> dict[str, float]:
    """The `carexplore.mi.evaluate` parameters of `method` from a `config.Scenario`'s MI and map
    config (typed Any: config imports this module for the method list, not the other way round)
    (sigma = `mi.sigma_m`, delta = `mi.delta`, H = `mi.H`, the map's delta_occ / delta_emp)."""
    c, m = scenario.mi, scenario.map
    available: dict[str, float] = {
        "sigma": c.sigma_m,
        "delta": c.delta,
        "H": c.H,
        "delta_occ": m.delta_occ,
        "delta_emp": m.delta_emp,
    }
    if method not in MI_PARAMS:
        raise ValueError(f"method must be one of {', '.join(MI_METHODS)}; got {method!r}")
    return {k: available[k] for k in MI_PARAMS[method] if k in available}
