"""Scenario configuration: frozen dataclasses loaded from the TOML files in `worlds/`.

SI units everywhere inside (metres, seconds, radians); angles are degrees only in the files
(keys ending in `_deg`), converted at load time. The defaults are the paper's values
(§VI.A-C of Zhang et al., ICRA 2019): sigma = 0.05 m, delta_occ = 1/delta_emp = 1.5,
0.05 m cells for the car, a 230 deg / 3 m / 920-beam lidar.

Every dataclass checks its own fields when it is built (`__post_init__`), so a scenario made in
code is held to the same ranges as one loaded from a file; a bad value raises `ConfigError`
naming "section.field". Each field's metadata holds its meaning (`doc`) and its check, which
`sim.scenario.scenario_keys_reference` turns into the README's table of scenario keys. Checks
that need the world (the start pose, the walls) live in `sim.scenario`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from carexplore.errors import ConfigError
from carexplore.methods import MI_METHODS

# (3,) x [m], y [m], yaw [rad]
Pose2 = NDArray[np.float64]

Check = Callable[[Any], "str | None"]  # a value -> None if fine, else what is wrong


def _rule(check: Check, fmt: str, *bounds: float) -> Check:
    """`check` with its allowed range in words: `check.rule(scale)` formats `fmt` with the
    bounds times `scale` (180/pi shows a range in radians in degrees, as files write it)."""
    check.rule = lambda scale=1.0: fmt.format(*(f"{b * scale:g}" for b in bounds))  # type: ignore[attr-defined]
    return check


def _gt(lo: float) -> Check:
    return _rule(lambda v: None if v > lo else f"must be > {lo:g}", "> {}", lo)


def _ge(lo: float) -> Check:
    return _rule(lambda v: None if v >= lo else f"must be >= {lo:g}", ">= {}", lo)


def _lt(hi: float) -> Check:
    return _rule(lambda v: None if v < hi else f"must be < {hi:g}", "< {}", hi)


def _between(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False) -> Check:
    fmt = f"{'(' if lo_open else '['}{{}}, {{}}{')' if hi_open else ']'}"
    text = fmt.format(f"{lo:g}", f"{hi:g}")

    def check(v: Any) -> str | None:
        ok_lo = v > lo if lo_open else v >= lo
        ok_hi = v < hi if hi_open else v <= hi
        return None if ok_lo and ok_hi else f"must be in {text}"

    return _rule(check, "in " + fmt, lo, hi)


def _one_of(options: tuple[str, ...]) -> Check:
    text = ", ".join(options)
    return _rule(lambda v: None if v in options else f"must be one of {text}", "one of " + text)


def _f(default: Any, doc: str, check: Check | None = None, unit: str = "") -> Any:
    """A dataclass field with its meaning, its range check and (where the name does not say
    it) its unit in the metadata."""
    return field(default=default, metadata={"doc": doc, "check": check, "unit": unit})


_TYPES: dict[str, tuple[type, ...]] = {
    "float": (int, float, np.integer, np.floating),
    "int": (int, np.integer),
    "str": (str,),
    "bool": (bool, np.bool_),
}


def check_fields(obj: Any, section: str, *, documented_only: bool = False) -> None:
    """Check the fields of a config dataclass against their types and their metadata's ranges;
    raise `ConfigError("section.field", ...)` at the first bad one. `documented_only`: only the
    fields that are keys of a scenario file (the scenario's geometry is checked by its loader)."""
    for f in fields(obj):
        if documented_only and "doc" not in f.metadata:
            continue
        value = getattr(obj, f.name)
        key = f"{section}.{f.name}" if section else f.name
        kinds = _TYPES.get(str(f.type))
        if kinds is not None:
            if (isinstance(value, bool) and bool not in kinds) or not isinstance(value, kinds):
                raise ConfigError(key, f"expected {f.type}, got {type(value).__name__} {value!r}")
            if isinstance(value, float | np.floating) and not math.isfinite(value):
                raise ConfigError(key, f"expected a finite number, got {value!r}")
        check = f.metadata.get("check")
        problem = check(value) if check is not None else None
        if problem is not None:
            raise ConfigError(key, f"{value!r} {problem}")


@dataclass(frozen=True)
class SensorConfig:
    """A planar lidar. Defaults: Hokuyo UST-10LX limited as in §VI.C."""

    SECTION: ClassVar[str] = "sensor"

    fov_rad: float = _f(math.radians(230.0), "total field of view, centred on the mount yaw",
                        _between(0.0, 2 * math.pi, lo_open=True))
    range_m: float = _f(3.0, "maximum range; returns at range_m are max-range returns", _gt(0.0))
    n_beams: int = _f(920, "beams per scan, evenly spread over the field of view", _ge(1),
                      "beams")
    mount_x_m: float = _f(0.15, "sensor position in the robot frame (forward)")
    mount_y_m: float = _f(0.0, "sensor position in the robot frame (left)")
    mount_yaw_rad: float = _f(0.0, "sensor heading in the robot frame")
    noise_std_m: float = _f(0.0, "Gaussian range noise of the simulated scans (0: none)", _ge(0.0))
    rate_hz: float = _f(10.0, "scans per simulated second", _gt(0.0))

    def __post_init__(self) -> None:
        check_fields(self, self.SECTION)


@dataclass(frozen=True)
class MapConfig:
    """The occupancy grid and its inverse sensor model (Eq. 1)."""

    SECTION: ClassVar[str] = "map"

    resolution_m: float = _f(0.05, "cell size", _gt(0.0))
    delta_occ: float = _f(1.5, "odds ratio of the inverse sensor model for a hit cell (Eq. 1)",
                          _gt(1.0))
    delta_emp: float = _f(1.0 / 1.5, "odds ratio of the inverse sensor model for a passed cell",
                          _between(0.0, 1.0, lo_open=True, hi_open=True))
    logodds_min: float = _f(-6.0, "lower clamp of a cell's log-odds", _lt(0.0))
    logodds_max: float = _f(6.0, "upper clamp of a cell's log-odds", _gt(0.0))
    p_free: float = _f(0.25, "a cell is known free below this occupancy probability",
                       _between(0.0, 0.5, lo_open=True, hi_open=True))
    p_occupied: float = _f(0.75, "a cell is known occupied above this occupancy probability",
                           _between(0.5, 1.0, lo_open=True, hi_open=True))

    def __post_init__(self) -> None:
        check_fields(self, self.SECTION)
        if not self.p_free < self.p_occupied:
            raise ConfigError("map.p_free", "must be < map.p_occupied")


@dataclass(frozen=True)
class RobotConfig:
    """The robot body. `kind = "car"`: a 1/10-scale car (MIT RACECAR-like) driven by a kinematic
    bicycle model, forward and reverse. `kind = "ground"`: the disk robot of §VI.B."""

    SECTION: ClassVar[str] = "robot"
    KINDS: ClassVar[tuple[str, ...]] = ("car", "ground")

    kind: str = _f("car", "`car` (bicycle model, Reeds-Shepp RRT*) or `ground` (§VI.B disk robot)",
                   _one_of(("car", "ground")))
    length_m: float = _f(0.55, "body length (car)", _gt(0.0))
    width_m: float = _f(0.30, "body width (car)", _gt(0.0))
    wheelbase_m: float = _f(0.325, "rear axle to front axle (car)", _gt(0.0))
    rear_overhang_m: float = _f(0.11, "rear axle to the back of the body (car)", _ge(0.0))
    max_steer_rad: float = _f(0.34, "maximum steering angle (car)",
                              _between(0.0, math.pi / 2, lo_open=True, hi_open=True))
    max_speed_mps: float = _f(1.0, "maximum forward speed", _gt(0.0))
    max_reverse_mps: float = _f(1.0, "maximum reverse speed (car)", _gt(0.0))
    radius_m: float = _f(0.2, "body radius (ground robot)", _gt(0.0))
    lookahead_m: float = _f(0.4, "follower length scale: the disk's look-ahead; the car's gains",
                            _gt(0.0))
    control_dt_s: float = _f(0.05, "simulation and control step", _gt(0.0))
    max_yaw_rate_radps: float = _f(1.5, "maximum turn rate (ground robot)", _gt(0.0))
    max_accel_mps2: float = _f(1.0, "braking the follower plans with (cusps, path end)", _gt(0.0))
    # A 1/10-scale car on a floor holds ~5 m/s^2 sideways before it slides; 2 keeps a margin.
    # At the default 1 m/s it never binds (v^2 / r_min = 1.09 m/s^2): the car takes its
    # minimum-radius arcs, most of a Reeds-Shepp path, at full speed.
    max_lateral_accel_mps2: float = _f(2.0, "the follower keeps v^2 |curvature| within this",
                                       _gt(0.0))
    goal_tolerance_m: float = _f(0.05, "the follower is done within this of the final pose",
                                 _gt(0.0))
    # A leg that ends short of its cusp starts the next one off its checked start, and on
    # full-lock legs the follower has little steering left to close the gap: the error grows
    # from cusp to cusp. A 180 deg multi-point turn (`plan.turn`) in a 1.1 / 1.2 / 1.3 m strip,
    # followed by the kinematic model from its start: at 0.05 m the car ended 0.40 / 0.15 /
    # 0.14 m off its path; at 0.01 m, 2 mm in each (the car creeps there at >= 0.1 m/s). Other
    # paths' cusps keep goal_tolerance_m: at 0.01 m everywhere, the 48-run bench shifted on
    # every map (docs/exploration-log.md, "After 242e629").
    cusp_tolerance_m: float = _f(
        0.01, "the follower starts the next leg of a multi-point turn within this of each cusp "
        "(or once past it); other paths' cusps use goal_tolerance_m", _gt(0.0),
    )

    def __post_init__(self) -> None:
        check_fields(self, self.SECTION)
        if self.rear_overhang_m + self.wheelbase_m > self.length_m:
            raise ConfigError("robot.length_m", (
                f"{self.length_m:g} m is shorter than rear_overhang_m + wheelbase_m = "
                f"{self.rear_overhang_m + self.wheelbase_m:g} m"))

    @property
    def turning_radius_m(self) -> float:
        """[m] minimum turning radius of the rear axle: wheelbase / tan(max steer)."""
        return self.wheelbase_m / math.tan(self.max_steer_rad)


@dataclass(frozen=True)
class PlannerConfig:
    """RRT* in a Reeds-Shepp state space (§VI.C)."""

    SECTION: ClassVar[str] = "planner"

    # Measured in lab (180 s, seeds 0 and 9, min_path 1 m): 100 -> 95-96% explored, 12 s wall;
    # 150 / 200 -> 99.2-99.4%, 18-21 s / 25-26 s; 300 -> 97%, 43 s (python -m carexplore.bench
    # replan --quality prints the sweep). At least 2: a tree of the root alone has no path.
    node_limit: int = _f(200, "tree vertices grown before scoring", _ge(2), "vertices")
    range_m: float = _f(1.5, "RRT* maximum edge length (OMPL's range)", _gt(0.0))
    margin_m: float = _f(0.05, "footprint inflation for validity checks", _ge(0.0))
    # Paths planned at the car's own minimum radius leave the follower no steering to correct
    # with: on a min-radius arc it saturates, and the heading error grows from cusp to cusp
    # (warehouse seed 1: 0.03 -> 0.46 rad over 8 short legs, the car 0.45 m off its path and
    # into a shelf). At 1.15 the planned arcs need 0.298 of the 0.34 rad of steering.
    turning_radius_scale: float = _f(
        1.15, "the planner's Reeds-Shepp turning radius over the car's minimum (steering held "
        "in reserve for the follower)", _ge(1.0),
    )
    check_resolution_m: float = _f(0.05, "motion validity-check step", _gt(0.0))
    # Seed 0, area budget, frontier (% known): hall28 80.5 -> 98.8, floor16 89.9 -> 99.0, clean
    # hall28 91.8 -> 97.0; the paths it drove on hall28 198.6 m as tree paths, 166.1 shortcut.
    shortcut_step_m: float = _f(
        1.0, "step of OMPL's rope shortcutting of the tree path the car drives (the "
        "PathSimplifier default); 0 drives the tree path as RRT* made it", _ge(0.0),
    )
    # With shortcuts but choosing on tree paths, approx-fsmi, seeds 0-4, specked office floor:
    # 3 of 5 seeds >= 95% known (1 of 5 without shortcuts); re-scoring the best 8: 5 of 5.
    rescore_paths: int = _f(
        8, "MI rule: the paths this many best tree vertices by MI per metre are re-scored as "
        "the car would drive them (shortcut, §VI.C's sampling) and the best of those is "
        "driven; 0: chosen on the tree paths", _ge(0), "paths",
    )
    # Off: measured neutral on e4fe402 + this key, seeds 0-2 on lab, corridor, ring30, maze20,
    # cafe14 and fan8 (36 runs): d90 geometric-mean ratio 0.999 (approx-fsmi) and 1.002
    # (frontier), runs >= 95% 12 -> 12 for both; frontier on maze20 fell 84.6 -> 51.1% (seed 0).
    end_headings: bool = _f(
        False, "the paths to the re-scored vertices (`rescore_paths`) also end, by one checked "
        "Reeds-Shepp curve from the car, at the vertex's position facing along the chord from "
        "the car, or the car's own heading, or the arc's tangent; the MI rule chooses among "
        "them all, and the frontier baseline takes the shortest that still sees its frontier",
    )
    # explore.strategies `TreeMI`: after the map is complete the MI of the known cells does not
    # vanish (cells by noisy walls and chair legs stay short of certain): an unseen cafe, seed 0,
    # was 100% known at 86 s and the car drove local paths at 0.1-0.3 nats/m until the budget
    # ended, while a viewpoint beside a counter's unseen corner (0.01 nats/m) waited; the run
    # never stopped as "explored". While it explores, 10 s windows there gained at least
    # 0.008 m^2 (p10 1.0 m^2); once complete, 0 (median). 0 turns the rule off.
    stall_s: float = _f(
        10.0, "MI rule: when less than stall_m2 of cells were known free for the first time over "
        "this long, local MI is taken for noise and the car heads for the best global goal "
        "(0: off)", _ge(0.0),
    )
    stall_m2: float = _f(0.1, "the newly known free area that ends a stall", _ge(0.0), "m^2")
    # Decisions never depend on max_time_s: growth ends on node_limit, max_iterations or the
    # stall rule; a growth that hits the wall clock instead is counted in the summary's
    # `planner_time_caps` (the run is then not reproducible).
    max_time_s: float = _f(30.0, "wall-clock safety net on one tree growth", _gt(0.0))
    # A 200-vertex tree in lab takes 300-3000 iterations; a boxed-in start ends on the stall
    # rule sooner.
    max_iterations: int = _f(
        20000, "RRT* iterations (samples drawn) per tree growth: the deterministic cap", _ge(1),
        "iterations",
    )
    # plan.rrt, explore.strategies `attractor_poses`. ring30's rooms (one 0.9 m door each) stay
    # unseen when the car passes their doors: a tree of uniform samples seldom threads a door,
    # and a room's viewpoint, one scan per route metre, loses to the corridor's paths, a scan
    # every 0.2 m (docs/exploration-log.md, "After f0adf93"). Opt-in: at 0.1, ring30 seeds 0-19
    # 82.4 -> 86.3% mean (13 seeds up, 7 down, p 0.09; 95% at 4 seeds, greedy 1), maze20 seeds
    # 0-12 81.9 -> 83.5% (5 up, 8 down) ("After b1a6822"). On the 24 bench worlds at seeds 0-2
    # (144 runs) frontier gains 59 -> 63 runs at 95% and approx-fsmi none (66 -> 66), and
    # approx-fsmi drives farther than frontier to 90% in 19 pairs, not 15
    # (docs/exploration-log.md, "After 10437d1").
    attractor_bias: float = _f(
        0.0, "the fraction of RRT*'s samples drawn from the global-goal viewpoints (poses "
        "facing a frontier, `goal_spacing_m` apart) within attractor_route_m of the car by "
        "route, at most 128 of them (OMPL's goal bias; 0: every sample uniform)",
        _between(0.0, 1.0, hi_open=True),
    )
    attractor_route_m: float = _f(
        8.0, "the route distance within which viewpoints attract the tree (`attractor_bias`)",
        _gt(0.0),
    )
    # MI per metre favours short paths; at 0.4 m the car replanned every ~1.8 s (104 replans in
    # 180 s), at 1.0 m about every 3 s, exploring as well.
    min_path_m: float = _f(1.0, "shortest path worth following", _ge(0.0))
    # --- global reach, the frontier rule, recovery (explore.strategies, explore.loop) ---
    # Measured with frontier, seed 0, area budget (distance to 95% known): lab 1.0 / 1.5 / 2.0 /
    # 2.5 m -> 21.9 / 19.6 / 35.6 / 40.0 m; warehouse 1.0 / 1.5 / 2.0 / 2.5 m -> 48.4 / 47.2 m /
    # never (87.1% at 180 s) / 62.1 m.
    frontier_reach_m: float = _f(
        1.5, "a pose sees a frontier cell within this distance of its lidar, in its field of "
        "view and line of sight (frontier goals; cells still unknown after that are given up)",
        _gt(0.0),
    )
    # Yamauchi (1997) drives to the frontier and sweeps a 360 deg sensor there; a car's lidar
    # sees 230 deg, and the cheapest vertex in view of a cluster mostly has it at the field's
    # edge: the car arrives seeing a sliver, then turns on the spot (fresh school18, seed 0:
    # 32 s with 0.3 m^2 gained, in a room's corner and a 1.5 m corridor). Measured with
    # frontier, area budget (docs/exploration-log.md, "After 22b3a8b"), 0 -> 30 deg: the 23
    # car bench worlds at seeds 0-2, runs at 95% 57 -> 63 of 69 (24 up / 13 down, Wilcoxon p
    # 0.001), d90 geometric-mean ratio 0.944; the 20 other unseen maps at seed 0, 16 -> 18 of 20.
    # A better baseline: on the 24 bench worlds at seeds 0-2 approx-fsmi drives farther to 90%
    # in 22 of 70 world-seed pairs, not 15 of 69.
    frontier_view_margin_rad: float = _f(
        math.radians(30.0), "the frontier baseline on the car: a tree vertex sees a frontier "
        "cell only within the lidar's field of view less this on each side, but never less "
        "than half the field (0, or a 360 deg lidar: the whole field)",
        _between(0.0, 0.5 * math.pi, hi_open=True),
    )
    # About the car's width (0.30 m) in 0.05 m cells: Yamauchi (1997) counts frontier regions
    # "larger than a certain minimum size (roughly the size of the robot)". Measured with
    # frontier on hall, seeds 0 / 1 / 2, area budget: 3 cells -> 91.4 / 97.0 / 75.5% known,
    # 6 cells -> 98.4 / 97.4 / 92.0% (the car kept coming back for slivers of an aisle).
    frontier_min_cluster_cells: int = _f(
        6,
        "smallest frontier cluster that counts (about the robot's size; smaller ones flicker "
        "with range noise)",
        _ge(1),
        "cells",
    )
    # Measured (docs/exploration-log.md, "This round: frontier clusters through grazed
    # cells"): at 0.2 m the frontier baseline lost coverage over seeds on the specked office
    # floor and ring30.
    frontier_bridge_m: float = _f(
        0.0, "frontier cells this close belong to one cluster, whatever lies between them; 0: "
        "8-connected cells (and frontier_link_grazed) only", _ge(0.0),
    )
    frontier_link_grazed: bool = _f(
        True, "frontier cells joined by cells that a beam grazed (observed, leaning free, not "
        "yet known free: a scan's edge) belong to one cluster",
    )
    frontier_nearer_viewpoint: bool = _f(
        True, "the frontier baseline on the car heads for the nearest viewpoint by route when it "
        "is nearer (by the goal hysteresis and frontier_nearer_saving_m) than its cheapest tree "
        "vertex that sees a frontier",
    )
    # Measured with frontier, seed 0, area budget (explored % on the unseen office floor / its
    # specked copy / the specked 28 m hall / ring30): 0 m 76.2 / 95.5 / 98.2 / 79.0, 1.5 m
    # 100 / 93.2 / 99.6 / 82.4, 3 m 100 / 90.5 / 99.6 / 86.5, 6 m 87.8 / 79.3 / 100 / 83.6;
    # the rule off 89.8 / 89.2 / 92.1 / 83.6.
    frontier_nearer_saving_m: float = _f(
        3.0, "the least route saving [m] for which frontier_nearer_viewpoint heads for the "
        "viewpoint", _ge(0.0),
    )
    # Opt-in. Measured on, seed 0, every shipped car world and unseen map: frontier
    # floor16_specks 90.5 -> 97.8%, ring30 86.5 -> 93.0%, but floor16 100 -> 89.4%, and
    # approx-fsmi floor16_specks 98.2 -> 88.4% (docs/exploration-log.md, "This round").
    viewpoint_fits: bool = _f(
        False, "opt-in: a car's viewpoint counts only where its footprint, facing the frontier, "
        "passes the planner's validity rule on the known-free cells (off: where a disk fits)",
    )
    goal_spacing_m: float = _f(0.25, "lattice spacing of the global goal candidates", _gt(0.0))
    # explore.strategies `arrival_yaw`. A viewpoint facing its frontier may face across the way
    # the car comes: by the unseen grid's post junction (maze20, approx-fsmi, seeds 1 and 3)
    # the car waited and recovered there for 19-26 s, 1-2 m from viewpoints it could not turn
    # to. Opt-in: at 70 deg those two runs rose 93.4 -> 99.7% and 59.6 -> 91.6%, but over the
    # 48-run bench (seed 0) the mean known fell 98.00 -> 97.07% (approx-fsmi) and 97.52 ->
    # 95.99% (frontier), at 35 deg to 97.25% and 97.33%; maze20 approx-fsmi 83.9 -> 57.2% (35)
    # / 67.5% (70) (docs/exploration-log.md, "After dfaf1d0").
    viewpoint_turn_rad: float = _f(
        0.0, "a car's global-goal viewpoint heads along its route's last leg (the way the car "
        "arrives), turned toward its nearest frontier cell only as far as keeps that cell "
        "within this of the lidar's axis (0: facing the cell)",
        _between(0.0, math.pi),
    )
    # Opt-in. Measured at 8, seed 0, approx-fsmi: hall28 d90 110.9 -> 96.9 m, but warehouse
    # 28.9 -> 50.7 m and apt12 45.3 -> 52.2 m, farther than frontier (docs/exploration-log.md,
    # "After 155b051").
    goal_headings: int = _f(
        1, "MI methods on the car score a scan at each global-goal viewpoint at this many "
        "lidar headings, evenly spread from the one facing its nearest frontier cell, and keep "
        "the best (1: that heading only)", _ge(1), "headings",
    )
    # A viewpoint's one scan against a local path's scan every 0.2 m: on ring30 (seed 0) the
    # viewpoint inside an unseen room, 2.6 m away (2.2 nats, 0.87 nats/m), lost to 1.5 m
    # corridor paths for the whole run; the route into the room passes its door. Opt-in:
    # measured at 8, seed 0, approx-fsmi drove farther than frontier to 90% in 11 of 24 worlds
    # (7 at 0), ring30 81.2 -> 76.7%, hall20 100 -> 96.3% (docs/exploration-log.md, "After
    # 63e5290").
    goal_route_scans: int = _f(
        0, "MI methods on the car score again the goals this many best by one scan's MI per "
        "route metre, with a scan every mi.pose_spacing_m along the string-pulled route "
        "(lidar along it) and the goal's own scan, as a local path is scored; the best of "
        "those is the goal (0: one scan)", _ge(0), "goals",
    )
    # explore.strategies `TreeMI._plan_tour`. The greedy rule leaves dead ends behind: on ring30
    # (seed 0) the car passed an unseen room's door at 93 s for the corridor beyond and never
    # came back (81.2% known at the budget). Opt-in: measured with tour_min_gain 0.5, seed 0,
    # approx-fsmi on the 23 car worlds of the bench, mean known 98.07 -> 98.55%, d90 geometric-
    # mean ratio 0.924, maze20 83.0 -> 91.9%, ring30 81.2 -> 86.2%, but approx-fsmi drives
    # farther than frontier to 90% on warehouse, floor16 and lab10 instead of fan8, maze20w
    # and floor16_specks (docs/exploration-log.md, "After cc331aa").
    tour: bool = _f(
        False, "MI methods on the car visit the regions that hold global-goal viewpoints (squares "
        "of tour_bin_m) in the order of the shortest open tour over them by route (at most 10, "
        "the nearest), and drive only local paths that keep within tour_bin_m of the tour's "
        "first region's best viewpoint or bring the car nearer to it",
    )
    tour_bin_m: float = _f(2.0, "the side of a tour region (`tour`)", _gt(0.0))
    # Seed 0, approx-fsmi, at 0 / 0.5 (d90 m): lab 21.7 / 11.9, warehouse 50.1 / 37.6, apt12
    # 76.6 / 34.5, floor16 80.6% known / 134.1 m; low-MI regions near the car led the tour.
    tour_min_gain: float = _f(
        0.5, "a region counts on the tour only if its best viewpoint's one-scan MI is at "
        "least this fraction of the best region's (0: every region with MI)", _between(0.0, 1.0),
    )
    tour_unknown_cost: float = _f(
        0.0, "the tour's legs between regions may cross cells not yet seen, each metre there "
        "weighing this many metres (0: legs over known-free cells only)", _ge(0.0), "m/m",
    )
    # explore.strategies `GlobalReach.waited`. On after 908a066: seeds 0-2 on the 24 bench
    # worlds, 144 runs, 118 identical, the same runs >= 95% and the same d90 pairs won,
    # recoveries 98 -> 80, frontier mean 96.32 -> 96.46%, approx-fsmi 98.30 -> 98.29%; the
    # held-out maps and lab seeds 0-9 the same but for one frontier run's recoveries
    # (docs/exploration-log.md, "After dfaf1d0: a goal the car stands on").
    goal_reached_give_up: bool = _f(
        True, "a global goal the car stands on (within 0.2 m by route) that no hop or turn "
        "gets it to is given up at the first wait, not after five over stuck_s",
    )
    stuck_s: float = _f(
        3.0, "a car that has not moved stuck_radius_m for this long recovers by retracing its "
        "own trajectory", _gt(0.0),
    )
    stuck_radius_m: float = _f(0.25, "the stuck rule's radius", _gt(0.0))
    max_path_error_m: float = _f(
        0.15, "a car farther than this from the path it follows stops and replans (the path "
        "was checked, the car's actual sweep beside it was not); beyond margin_m, one whose "
        "bare body comes by a known obstacle backs out as from a contact",
        _gt(0.0),
    )
    retrace_m: float = _f(1.0, "how far a recovery backs along the driven trajectory", _gt(0.0))
    goal_patience_s: float = _f(
        20.0, "a global goal whose route distance has not shrunk by 0.2 m for this long is "
        "marked unreachable", _gt(0.0),
    )
    # explore.strategies `GlobalReach.recovered`. A viewpoint the car reaches only into a pose
    # where no tree leaves it: on the unseen fan room (approx-fsmi, seed 0) the car drove back
    # to one 0.3 m away after each of four recoveries, 18 s standing, before the patience rule
    # gave it up; by the pillar junction of the unseen grid (frontier, seed 0) 40 s went on
    # recoveries among neighbouring viewpoints. Measured with trap_cost
    # (docs/exploration-log.md, "After 8163fbb"): it acted in 6 of 72 runs; frontier on
    # maze20, seeds 0-4, 66.9 -> 71.2% mean known (seed 0 84.6 -> 68.7%), recoveries 44 -> 24;
    # fan8 changed only after 95% known.
    goal_recoveries: int = _f(
        2, "a global goal within a route hop (3 m) is given up at this many recoveries "
        "begun while the car headed for it (0: off)", _ge(0), "recoveries",
    )
    trap_cost: float = _f(
        50.0, "a goal given up by goal_recoveries leaves a trap on the way to it (0.7 m round "
        "the point 0.8 m along its route): routes weigh each metre through it as 1 + this "
        "many (0: no traps)", _ge(0.0), "m/m",
    )
    # explore.loop `Explorer._plan_ahead`; off, the car brakes to a stop at every path's end and
    # plans there. Off by default: it lifts coverage on large maps, but with it approx-fsmi
    # drives farther than frontier to 90% on hall, slam_room and warehouse (seed 0; without
    # it, on hall only). The measured trade-off: docs/exploration-log.md, "Every world, MI
    # against nearest-frontier".
    plan_ahead: bool = _f(
        False, "plan the next path from a path's end while the car brakes toward it; one that "
        "starts in the same gear is driven on without a stop",
    )
    # Off by default: alone it changed nothing on the unseen 16 m office floor and 28 m hall
    # (frontier, seeds 0-4); with plan_ahead frontier reached 95% in 12 of 15 runs on three
    # unseen maps (5 without either; the office floor 3 of 5, 0 with plan_ahead alone). The
    # table: docs/exploration-log.md, "Every world, MI against nearest-frontier".
    frontier_cusp_scale: float = _f(
        0.0, "the frontier baseline ranks tree vertices by path length plus this x "
        "plan.tree.cusp_cost_m per cusp (0: by length; 1: by travel time, a stop and restart "
        "costing v (v + v_reverse) / (2 a), 1 m for the car)", _ge(0.0),
    )

    def __post_init__(self) -> None:
        check_fields(self, self.SECTION)


@dataclass(frozen=True)
class MIConfig:
    """Mutual-information scoring of candidate paths (§VI.C)."""

    SECTION: ClassVar[str] = "mi"

    method: str = _f("approx-fsmi", "the run's method (overridden by --method)",
                     _one_of(MI_METHODS))
    sigma_m: float = _f(0.05, "Gaussian range noise of the MI sensor model", _gt(0.0))
    delta: int = _f(3, "Gaussian truncation width (Approx-FSMI / -CSQMI, Eq. 6)", _ge(1), "cells")
    H: int = _f(1, "half-width of the uniform noise (Uniform-FSMI, Theorem 4)", _ge(1), "cells")
    beams_per_location: int = _f(50, "beams over the field of view at each scored pose", _ge(1),
                                 "beams")
    pose_spacing_m: float = _f(0.2, "distance between scored poses along each path", _gt(0.0))
    independence_threshold: float = _f(0.1, "Charrow et al.'s shared-cell hit-probability "
                                       "threshold", _between(0.0, 1.0))
    # Off by default: at 1e-4 it cost approx-fsmi up to ~6% of a path's MI (Eq. 6's window needs
    # cells past the wall) and saved only 5-10% of the time (bench location prints both).
    stop_tolerance: float = _f(0.0, "a beam stops once P(it passes every cell so far) is below "
                               "this (0: off)", _between(0.0, 1.0, hi_open=True))

    def __post_init__(self) -> None:
        check_fields(self, self.SECTION)


SECTIONS: dict[str, type] = {
    "robot": RobotConfig,
    "sensor": SensorConfig,
    "map": MapConfig,
    "planner": PlannerConfig,
    "mi": MIConfig,
}


@dataclass(frozen=True)
class Scenario:
    """One world: its walls, the robot, the sensor and every algorithm parameter.

    Fields with a `doc` in their metadata are top-level keys of a scenario file; the world's
    geometry (bounds, walls, start, `open_world`) comes from its `[world]` and `[start]` tables.
    """

    SECTION: ClassVar[str] = ""

    name: str
    source: Path  # the file it was loaded from
    bounds_m: tuple[float, float, float, float]  # [m] xmin, ymin, xmax, ymax of the map
    walls: tuple[NDArray[np.float64], ...]  # polylines, each (k, 2) [m]; closed ones repeat p0
    start_pose: tuple[float, float, float]  # x [m], y [m], yaw [rad]
    robot: RobotConfig = field(default_factory=RobotConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    map: MapConfig = field(default_factory=MapConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    mi: MIConfig = field(default_factory=MIConfig)
    duration_s: float = _f(180.0, "simulated time budget of one run (overridden by --duration)",
                           _gt(0.0))
    stop_entropy_fraction: float = _f(0.0, "stop once the map's entropy is below this x its "
                                      "initial entropy (0: off)",
                                      _between(0.0, 1.0, hi_open=True))
    seed: int = _f(0, "default seed of a run (overridden by --seed)", _ge(0))
    description: str = _f("", "one line shown in listings")
    # Indices into `walls` of the closed polylines whose inside is solid (boxes, polygons): a
    # robot inside one collides even without touching its outline. Room outlines are not solid.
    solids: tuple[int, ...] = ()
    # `[world] open = true`: the walls need not enclose the start (the free space may reach the
    # bounds' edge); off, `sim.scenario` rejects a start whose free space leaks to the edge.
    open_world: bool = False

    def __post_init__(self) -> None:
        check_fields(self, self.SECTION, documented_only=True)
        for name, cls in SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(name, f"expected a {cls.__name__}, got "
                                  f"{type(getattr(self, name)).__name__}")
        b = [float(v) for v in self.bounds_m]
        if len(b) != 4 or not all(math.isfinite(v) for v in b):
            raise ConfigError("world.bounds_m", f"expected [xmin, ymin, xmax, ymax], got {b!r}")
        if not (b[0] < b[2] and b[1] < b[3]):
            raise ConfigError("world.bounds_m", f"{b}: need xmin < xmax and ymin < ymax")
        pose = [float(v) for v in self.start_pose]
        if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
            raise ConfigError("start", f"expected a finite (x, y, yaw), got {pose!r}")

