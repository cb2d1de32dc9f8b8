"""What the benchmarks share: a mid-exploration map, a tree on it, the CPU's name, CSV writing,
comma lists, world lists and the one-line usage error."""

from __future__ import annotations

import argparse
import csv
import platform
import sys
from pathlib import Path
from typing import Any

from carexplore.config import Scenario
from carexplore.errors import UserError
from carexplore.sim.scenario import expand_worlds, list_scenarios


def add_map_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of the mid-exploration map both benchmarks time on (`mid_exploration`)."""
    parser.add_argument("--scenario", default="lab", help="world to explore (default lab)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the mapping run (default 0)")
    parser.add_argument(
        "--sim-s",
        type=float,
        default=15.0,
        help="simulated seconds of approx-fsmi exploration that make the map (default 15)",
    )


def fail(prog: str, message: str) -> None:
    """A bad option: one line on stderr, exit status 2 (nothing written)."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def mid_exploration(scenario: Scenario, seed: int, sim_s: float):
    """An approx-fsmi `Explorer` stepped for `sim_s` simulated seconds: a map part explored."""
    from carexplore.explore.loop import Explorer

    ex = Explorer(scenario, "approx-fsmi", seed)
    while ex.t_s < sim_s and not ex.done:
        ex.step()
    return ex


def grow(explorer, planner, seed: int):
    """A tree from the explorer's pose on its current map."""
    g = explorer.grid
    return planner.grow(
        g.free_mask(),
        g.origin_xy_m,
        g.resolution_m,
        explorer.world.pose,
        seed=seed,
        spacing_m=explorer.scenario.mi.pose_spacing_m,
    )


def fmt_cell(v: Any, digits: int = 1) -> str:
    """A table cell: "—" for a missing value (a level never reached), a float to `digits`
    places, anything else as it prints."""
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def write_csv(path: Path, rows: list[dict], written: list[Path]) -> None:
    """rows as CSV at path (a header line only when there are none); path joins `written`."""
    with open(path, "w", newline="") as fh:
        if rows:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    written.append(path)


def wrote_line(written: list[Path]) -> str:
    """The closing line that names every file a benchmark wrote."""
    return "wrote " + ", ".join(str(p) for p in written)


_KIND_NAMES = {int: "integers", float: "numbers", str: "names"}


def parse_list(prog: str, text: str, kind, what: str, *, unique: bool = False) -> list:
    """A comma list option as values of `kind`; with `unique`, a value given twice is refused
    (it would run, and be tabled, twice). Bad input: one line, exit 2."""
    try:
        values = [kind(v.strip()) for v in text.split(",") if v.strip()]
    except ValueError:
        fail(prog, f"{what} must be a comma list of {_KIND_NAMES.get(kind, kind.__name__)}, "
                   f"got {text!r}")
    if not values:
        fail(prog, f"{what} is empty")
    if unique:
        refuse_repeats(prog, values, what)
    return values


def world_list(prog: str, text: str) -> list[str]:
    """`--worlds` of `bench worlds` and `bench oracle`: "all" (every world in `worlds/`), or a
    comma list of names, files (a world TOML or a ROS map .yaml) and folders, each folder
    standing for its world files (`sim.scenario.expand_worlds`). Each world once."""
    if text == "all":
        return list_scenarios()
    try:  # a folder never expands to nothing (expand_worlds refuses it), so items is not empty
        items = expand_worlds(parse_list(prog, text, str, "--worlds"), "--worlds")
    except UserError as e:
        fail(prog, str(e))
    refuse_repeats(prog, items, "--worlds")
    return items


def refuse_repeats(prog: str, items: list, what: str) -> None:
    """An item listed twice would run (and be tabled) twice: one line, exit 2."""
    twice = sorted({str(t) for t in items if items.count(t) > 1})
    if twice:
        fail(prog, f"{what} names {', '.join(twice)} twice; list each once")
