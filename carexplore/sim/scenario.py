"""Loading a scenario: a TOML file of `worlds/` or a ROS map_server map into a `config.Scenario`.

This is the part of configuration that needs the simulation layer: ROS maps become wall
polylines (`sim.rosmap`), and `check_world` tests what needs the world: walls inside the bounds,
a start clear of the walls (a pymunk `World`) and enclosed by them. Each field's own range is
checked by its dataclass in `config`; the loader turns that `ConfigError` into its one line
"FILE: section.key: problem". `scenario_keys_reference` is the README's table of every key.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from carexplore.config import SECTIONS, MapConfig, Scenario, SensorConfig
from carexplore.errors import ConfigError, ScenarioError
from carexplore.sim.rosmap import (
    RosMap,
    load_ros_map,
    ros_map_start,
    ros_map_walls,
    ros_pixel_free,
)
from carexplore.sim.world import World

# ---------------------------------------------------------------------------------------------
# Loading scenario files
# ---------------------------------------------------------------------------------------------
#
# TOML layout (every key optional unless marked; sections' keys are the dataclass field names,
# with angles in degrees: `*_rad` fields written `*_deg`, `*_radps` fields `*_degps`):
#
#   name = "lab"                      # default: the file's stem
#   description = "..."
#   duration_s = 180.0
#   stop_entropy_fraction = 0.0
#   seed = 0
#   [world]
#   bounds_m = [xmin, ymin, xmax, ymax]   # required without `map` (then: its floor + 1.5 m)
#   map = "maps/office.yaml"              # a ROS map_server map, relative to this file
#   open = false                          # true: the walls need not enclose the start
#   [[world.walls]]    polyline = [[x, y], ...]                    # open polyline, >= 2 points
#   [[world.boxes]]    center = [x, y]  size = [w, h]  yaw_deg = 0  # closed rectangle
#   [[world.polygons]] points = [[x, y], ...]                      # closed, >= 3 points
#   [start]  x = ..  y = ..  yaw_deg = 0   # required unless `map` is given (then: most clearance)
#   [robot] [sensor] [map] [planner] [mi]  # RobotConfig, SensorConfig, ... fields

WORLDS_DIR = Path(__file__).resolve().parent.parent.parent / "worlds"

_SECTIONS = SECTIONS
# The top-level keys of a file: the documented fields of `Scenario` (duration_s, seed, ...).
_TOP_TYPES = {"name": "str", **{
    f.name: str(f.type) for f in dataclasses.fields(Scenario) if "doc" in f.metadata}}
_TOP_KEYS = tuple(_TOP_TYPES)
# [m] walls drawn as polylines are solid slabs this thick (centred on the line). A wall of zero
# thickness that lies on a grid-cell boundary is seen from either side as a row of *free* cells
# by grazing beams (the wall is on their boundary, not inside them), and its free-looking tip
# cells let planned paths clip it; a slab always shows the map a face and an unseen interior.
DEFAULT_WALL_THICKNESS_M = 0.1
# The keys of [world] and [start], which are not dataclass fields: (section, key, type, unit,
# default, meaning), for the loader's key checks and the README's reference.
GEOMETRY_KEYS: tuple[tuple[str, str, str, str, str, str], ...] = (
    ("world", "bounds_m", "[xmin, ymin, xmax, ymax]", "m", "the map's floor + 1.5 m (required "
     "without `map`)", "the mapped rectangle; every wall must lie inside it"),
    ("world", "map", "str", "", "none", "a ROS map_server .yaml, relative to this file; its "
     "occupied pixels become walls"),
    ("world", "wall_thickness_m", "float", "m", f"{DEFAULT_WALL_THICKNESS_M:g}",
     "polyline walls are solid slabs this thick (0: thin segments)"),
    ("world", "open", "bool", "", "false", "true: the walls need not enclose the start (by "
     "default a start whose free space reaches the bounds' edge is an error)"),
    ("world.walls", "polyline", "[[x, y], ...]", "m", "", "an open polyline wall, >= 2 points"),
    ("world.boxes", "center, size, yaw_deg", "[x, y], [w, h], float", "m, m, deg", "yaw 0",
     "a solid rectangle"),
    ("world.polygons", "points", "[[x, y], ...]", "m", "", "a solid polygon, >= 3 points "
     "(closed automatically)"),
    ("start", "x, y", "float", "m", "required (with `map`: the free pixel of most clearance)",
     "the robot's start position (the rear axle for the car)"),
    ("start", "yaw_deg", "float", "deg", "0", "the robot's start heading"),
)
_WORLD_KEYS = ("bounds_m", "map", "walls", "boxes", "polygons", "wall_thickness_m", "open")
_START_KEYS = ("x", "y", "yaw_deg")


def _fail(path: Path, key: str, problem: str) -> ScenarioError:
    """The one-line error every loading problem becomes: file, key, what is wrong."""
    return ScenarioError(f"{path}: {key}: {problem}")


def _typed(path: Path, key: str, value, kind: str):
    """`value` checked against a field type name ("float", "int", "str", "bool")."""
    got = type(value).__name__
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise _fail(path, key, f"expected a number, got {got} {value!r}")
        if not math.isfinite(value):
            raise _fail(path, key, f"expected a finite number, got {value!r}")
        return float(value)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise _fail(path, key, f"expected an integer, got {got} {value!r}")
        return int(value)
    if kind == "str":
        if not isinstance(value, str):
            raise _fail(path, key, f"expected a string, got {got} {value!r}")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise _fail(path, key, f"expected true or false, got {got} {value!r}")
        return value
    raise TypeError(f"unsupported field type {kind}")  # a programming error, not a user error


def _table(path: Path, key: str, value) -> dict:
    if not isinstance(value, dict):
        raise _fail(path, key, f"expected a table ([{key}]), got {type(value).__name__}")
    return value


def _unknown(path: Path, key: str, known: list[str]) -> ScenarioError:
    return _fail(path, key, f"unknown key (known: {', '.join(known)})")


def _file_key(field_name: str) -> str:
    """A field's key in files, angles in degrees: `*_rad` -> `*_deg`, `*_radps` -> `*_degps`."""
    for rad, deg in (("_rad", "_deg"), ("_radps", "_degps")):
        if field_name.endswith(rad):
            return field_name[: -len(rad)] + deg
    return field_name


def _load_section(path: Path, section: str, cls: type, table: dict):
    """A config dataclass from its TOML table; `*_deg` keys fill the `*_rad` fields. The
    dataclass checks the ranges; its `ConfigError` becomes the file's one-line error."""
    return _built(path, cls, **_section_kwargs(path, section, cls, table))


def _section_kwargs(path: Path, section: str, cls: type, table: dict) -> dict:
    """The field values of a section's TOML table: keys checked, types checked, degrees in
    files to radians."""
    fields_ = {f.name: f for f in dataclasses.fields(cls)}
    to_file = {n: _file_key(n) for n in fields_}
    from_file = {k: n for n, k in to_file.items()}
    kwargs = {}
    for key, value in table.items():
        full = f"{section}.{key}"
        if key in fields_ and to_file[key] != key:
            raise _fail(path, full, f"angles are written in degrees in files: use {to_file[key]}")
        if key not in from_file:
            raise _unknown(path, full, list(to_file.values()))
        name = from_file[key]
        v = _typed(path, full, value, str(fields_[name].type))
        kwargs[name] = math.radians(v) if name != key else v
    return kwargs


def with_settings(scenario: Scenario, settings: tuple[str, ...] | list[str]) -> Scenario:
    """`scenario` with `SECTION.KEY=VALUE` settings applied as the same keys in its file would
    be: the value is TOML (`true`, `8`, `0.5`, `"text"`), angles in degrees (`*_deg`), the same
    type and range checks, the later of two settings of one key winning. For benches and sweeps
    over worlds whose files are not to be edited (a ROS map's .yaml has no sections)."""
    src = Path("--set")
    for item in settings:
        key, eq, text = (t.strip() for t in item.partition("="))
        if not eq or not key:
            raise ScenarioError(
                f"--set {item!r}: expected SECTION.KEY=VALUE, e.g. planner.node_limit=300")
        section, _, name = key.partition(".")
        if section not in _SECTIONS or not name:
            raise _fail(src, key, f"expected SECTION.KEY with SECTION one of "
                        f"{', '.join(_SECTIONS)}")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            raise _fail(src, key, f"{text!r} is not a TOML value (a string needs quotes: "
                        f"'{key}=\"...\"')") from None
        kwargs = _section_kwargs(src, section, _SECTIONS[section], {name: value})
        # the section's own range checks, failing as a file's keys do
        new = _built(src, functools.partial(dataclasses.replace, getattr(scenario, section)),
                     **kwargs)
        scenario = dataclasses.replace(scenario, **{section: new})
    return scenario


def _built(path: Path, cls: Callable[..., Any], **kwargs):
    """`cls(**kwargs)` (a config class, or a `dataclasses.replace` of one), its own range
    checks failing as "FILE: section.key: problem"."""
    try:
        return cls(**kwargs)
    except ConfigError as e:
        raise _fail(path, e.key, e.problem) from None


def _point(path: Path, key: str, value) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise _fail(path, key, f"expected a point [x, y], got {value!r}")
    return (_typed(path, key, value[0], "float"), _typed(path, key, value[1], "float"))


def _points(path: Path, key: str, value, min_points: int) -> NDArray[np.float64]:
    if not isinstance(value, list) or len(value) < min_points:
        raise _fail(path, key, f"expected a list of at least {min_points} points [[x, y], ...]")
    pts = np.array([_point(path, f"{key}[{i}]", p) for i, p in enumerate(value)], dtype=np.float64)
    steps = np.hypot(*np.diff(pts, axis=0).T)
    if np.any(steps == 0.0):
        i = int(np.argmax(steps == 0.0))
        raise _fail(path, f"{key}[{i + 1}]", "repeats the previous point (a zero-length wall)")
    return pts


def _array_of_tables(path: Path, key: str, value) -> list[dict]:
    if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
        raise _fail(path, key, f"expected an array of tables ([[{key}]])")
    return value


def _check_keys(path: Path, prefix: str, table: dict, known: tuple[str, ...]) -> None:
    for k in table:
        if k not in known:
            raise _unknown(path, f"{prefix}.{k}" if prefix else k, list(known))


def box_polyline(center: tuple[float, float], size: tuple[float, float],
                 yaw_rad: float = 0.0) -> NDArray[np.float64]:
    """(5, 2) closed polyline of a rectangle of size (w, h) [m] centred at `center`, rotated."""
    w, h = size
    corners = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2],
                        [-w / 2, -h / 2]])
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return corners @ np.array([[c, s], [-s, c]]) + np.asarray(center, dtype=np.float64)


def slab_polylines(polyline: NDArray[np.float64], thickness_m: float) -> list[NDArray[np.float64]]:
    """Closed (5, 2) outlines of a wall polyline of the given thickness: one rectangle per
    segment, centred on it and lengthened by half the thickness at both ends so joints close."""
    out = []
    for a, b in zip(polyline[:-1], polyline[1:], strict=True):
        d = b - a
        length = float(np.hypot(d[0], d[1]))
        centre = 0.5 * (a + b)
        size = (length + thickness_m, thickness_m)
        out.append(box_polyline((float(centre[0]), float(centre[1])), size, math.atan2(d[1], d[0])))
    return out


def _load_walls(
    path: Path, world: dict
) -> tuple[list[NDArray[np.float64]], list[int], list[tuple[str, NDArray[np.float64]]]]:
    """The polylines of walls, boxes and polygons, the indices of the solid (closed) ones, and
    the geometry as written (key, points) for the bounds check. Wall polylines become solid
    slabs of `world.wall_thickness_m` (0: thin segments)."""
    walls: list[NDArray[np.float64]] = []
    solids: list[int] = []
    drawn: list[tuple[str, NDArray[np.float64]]] = []
    thickness = _typed(path, "world.wall_thickness_m",
                       world.get("wall_thickness_m", DEFAULT_WALL_THICKNESS_M), "float")
    if thickness < 0:
        raise _fail(path, "world.wall_thickness_m", f"{thickness} must be >= 0")
    for i, t in enumerate(_array_of_tables(path, "world.walls", world.get("walls", []))):
        key = f"world.walls[{i}]"
        _check_keys(path, key, t, ("polyline",))
        if "polyline" not in t:
            raise _fail(path, f"{key}.polyline", "missing (a list of points [[x, y], ...])")
        line = _points(path, f"{key}.polyline", t["polyline"], 2)
        drawn.append((key, line))
        if thickness > 0:
            for slab in slab_polylines(line, thickness):
                solids.append(len(walls))
                walls.append(slab)
        else:
            walls.append(line)
    for i, t in enumerate(_array_of_tables(path, "world.boxes", world.get("boxes", []))):
        key = f"world.boxes[{i}]"
        _check_keys(path, key, t, ("center", "size", "yaw_deg"))
        for k in ("center", "size"):
            if k not in t:
                raise _fail(path, f"{key}.{k}", "missing (a pair [x, y] / [w, h] in metres)")
        center = _point(path, f"{key}.center", t["center"])
        size = _point(path, f"{key}.size", t["size"])
        if min(size) <= 0:
            raise _fail(path, f"{key}.size", f"{list(size)} must be positive")
        yaw = math.radians(_typed(path, f"{key}.yaw_deg", t.get("yaw_deg", 0.0), "float"))
        solids.append(len(walls))
        walls.append(box_polyline(center, size, yaw))
        drawn.append((key, walls[-1]))
    for i, t in enumerate(_array_of_tables(path, "world.polygons", world.get("polygons", []))):
        key = f"world.polygons[{i}]"
        _check_keys(path, key, t, ("points",))
        if "points" not in t:
            raise _fail(path, f"{key}.points", "missing (a list of points [[x, y], ...])")
        pts = _points(path, f"{key}.points", t["points"], 3)
        if not np.array_equal(pts[0], pts[-1]):
            pts = np.vstack([pts, pts[:1]])
        solids.append(len(walls))
        walls.append(pts)
        drawn.append((key, pts))
    return walls, solids, drawn


def _read_toml(path: Path) -> dict:
    try:
        # utf-8-sig: a byte-order mark (Windows editors write one) is not TOML's first statement
        return tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise ScenarioError(
            f"{path}: not UTF-8 text (byte {e.start}); save the file as UTF-8") from None
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read: {e.strerror}") from None


def _load_toml_scenario(path: Path) -> Scenario:
    data = _read_toml(path)
    known = list(_TOP_KEYS) + ["world", "start"] + list(_SECTIONS)
    for k in data:
        if k not in known:
            raise _unknown(path, k, known)
    top = {k: _typed(path, k, data[k], _TOP_TYPES[k]) for k in _TOP_KEYS if k in data}
    sections = {s: _load_section(path, s, cls, _table(path, s, data.get(s, {})))
                for s, cls in _SECTIONS.items()}

    world = _table(path, "world", data.get("world", {}))
    _check_keys(path, "world", world, _WORLD_KEYS)
    walls, solids, drawn = _load_walls(path, world)
    open_world = _typed(path, "world.open", world.get("open", False), "bool")
    ros = None
    if "map" in world:
        ros_path = (path.parent / _typed(path, "world.map", world["map"], "str")).resolve()
        if not ros_path.is_file():
            raise _fail(path, "world.map", f"no such file {ros_path}")
        ros = load_ros_map(ros_path)
        ros_walls = ros_map_walls(ros)
        walls = [*ros_walls, *walls]
        solids = [i + len(ros_walls) for i in solids]
        drawn = [*((f"world.map ({ros_path.name})", w) for w in ros_walls), *drawn]
    if "bounds_m" in world:
        b = world["bounds_m"]
        if not isinstance(b, list) or len(b) != 4:
            raise _fail(path, "world.bounds_m", f"expected [xmin, ymin, xmax, ymax], got {b!r}")
        bounds = tuple(_typed(path, "world.bounds_m", v, "float") for v in b)
    elif ros is not None:
        bounds = _map_bounds(ros, walls[len(ros_walls):])
    else:
        raise _fail(path, "world.bounds_m", "missing ([xmin, ymin, xmax, ymax] in metres)")

    if "start" in data:
        st = _table(path, "start", data["start"])
        _check_keys(path, "start", st, _START_KEYS)
        for k in ("x", "y"):
            if k not in st:
                raise _fail(path, f"start.{k}", "missing (the start position in metres)")
        start = (_typed(path, "start.x", st["x"], "float"),
                 _typed(path, "start.y", st["y"], "float"),
                 math.radians(_typed(path, "start.yaw_deg", st.get("yaw_deg", 0.0), "float")))
        if ros is not None and not ros_pixel_free(ros, start[0], start[1]):
            raise _fail(path, "start", (
                f"({start[0]:g}, {start[1]:g}) is not on a free pixel of {ros.source.name}; "
                "move the start into the map's free space"))
    elif ros is not None:
        start = ros_map_start(ros)
    else:
        raise _fail(path, "start", "missing ([start] x = .., y = .., yaw_deg = ..)")

    scenario = _built(
        path, Scenario, name=top.get("name", path.stem), source=path, bounds_m=bounds,
        walls=tuple(walls), solids=tuple(solids), start_pose=start, open_world=open_world,
        **sections, **{k: v for k, v in top.items() if k != "name"})
    check_world(scenario, [label for label, _ in drawn], [pts for _, pts in drawn])
    return scenario


def _map_bounds(
    ros: RosMap, drawn: list[NDArray[np.float64]]
) -> tuple[float, float, float, float]:
    """The cropped map's bounds (`sim.rosmap.crop_to_floor`), grown to hold the walls a world
    file draws beside the map as far as the whole image reaches: a world whose walls lay on the
    image before maps were cropped loads as it did. Grown by whole pixels, so the grid's cells
    stay the map's pixels."""
    x0, y0, x1, y1 = ros.bounds_m
    wx0, wy0, wx1, wy1 = ros.image_bounds_m
    res = ros.resolution_m
    for w in drawn:
        (lx, ly), (hx, hy) = w.min(axis=0), w.max(axis=0)
        x0 = max(min(x0, wx0 + math.floor((lx - wx0) / res) * res), wx0)
        y0 = max(min(y0, wy0 + math.floor((ly - wy0) / res) * res), wy0)
        x1 = min(max(x1, wx0 + math.ceil((hx - wx0) / res) * res), wx1)
        y1 = min(max(y1, wy0 + math.ceil((hy - wy0) / res) * res), wy1)
    return (float(x0), float(y0), float(x1), float(y1))


# A bare map.yaml is a real room or hall: the shipped car worlds' sensor and map settings.
# [m] Hokuyo UST-10LX range noise (specified at +-40 mm; the MI model keeps sigma = 0.05 m)
CAR_LIDAR_NOISE_STD_M = 0.03
# At the default -6, the MI residual of known-free cells outbid every distant frontier in lab
# and the car circled the doorway (measured); -12 lets known space go quiet.
CAR_LOGODDS_MIN = -12.0
# [s] the shortest time budget, and the budget per m^2 of reachable free area (issue targets)
MIN_BUDGET_S = 180.0
BUDGET_S_PER_M2 = 0.7


def reachable_area_m2(scenario: Scenario) -> float:
    """[m^2] the free area 4-connected to the start (the explored fraction's reference)."""
    res = scenario.map.resolution_m
    return float(World(scenario).truth_free_mask(scenario.bounds_m, res).sum()) * res * res


def area_budget_s(scenario: Scenario) -> float:
    """[s] max(180 s, 0.7 s per m^2 of reachable free area): the time budget by area."""
    return max(MIN_BUDGET_S, BUDGET_S_PER_M2 * reachable_area_m2(scenario))


def name_clash(
    worlds: list[str], scenarios: dict[str, Scenario]
) -> tuple[str, list[str], bool] | None:
    """The first scenario name that two or more of `worlds` (as given; `scenarios[w]` is each
    one loaded) share, the worlds that share it, and whether they are one file given twice
    (`lab,lab`, or a name and its path) rather than different files of one name (every
    map_saver writes `map.yaml`); None when every name is distinct. Run folders, comparisons
    and table rows are keyed by the name, so the callers refuse a clash."""
    by_name: dict[str, list[str]] = {}
    for w in worlds:
        by_name.setdefault(scenarios[w].name, []).append(w)
    for name, ws in by_name.items():
        if len(ws) > 1:
            return name, ws, len({str(scenarios[w].source.resolve()) for w in ws}) < len(ws)
    return None


def _load_yaml_scenario(path: Path) -> Scenario:
    """A ROS map_server map alone: the car with the shipped car worlds' lidar noise
    (`CAR_LIDAR_NOISE_STD_M`) and log-odds floor (`CAR_LOGODDS_MIN`), the start of most
    clearance (`sim.rosmap.ros_map_start`, yaw 0), seed 0, and the area budget
    (`area_budget_s`) as its duration."""
    ros = load_ros_map(path)
    walls = ros_map_walls(ros)
    scenario = _built(path, Scenario, name=path.stem, source=path, bounds_m=ros.bounds_m,
                      walls=tuple(walls), start_pose=ros_map_start(ros),
                      sensor=SensorConfig(noise_std_m=CAR_LIDAR_NOISE_STD_M),
                      map=MapConfig(logodds_min=CAR_LOGODDS_MIN),
                      description=f"ROS map {path.name}")
    x, y, _ = scenario.start_pose
    r = scenario.robot
    # check_world's own line says "move the start", but a bare map has no start to move.
    blocked = (
        f"at the free pixel of most clearance, ({x:g}, {y:g}), yaw 0, the car's body "
        f"({r.length_m:g} m x {r.width_m:g} m) touches a non-free pixel: the map's free space "
        "is narrower than the car there; give a companion TOML with [world] map = ... and a "
        "[start] where it fits")
    check_world(scenario, [f"the occupied pixels of {path.name}"] * len(walls),
                start_blocked=blocked)
    return dataclasses.replace(scenario, duration_s=round(area_budget_s(scenario), 1))


# [m] slack of the walls-in-bounds test: coordinates written with a few decimals may round.
_BOUNDS_SLACK_M = 1e-9


def check_world(
    scenario: Scenario,
    labels: list[str] | None = None,
    drawn: list[NDArray[np.float64]] | None = None,
    *,
    start_blocked: str | None = None,
) -> None:
    """The checks that need the world; each failure is one `ScenarioError` line naming the file
    (`scenario.source`) and the key:

    - every wall lies inside `bounds_m` (an error naming the wall: the grid would cut it off and
      the explored fraction would count only part of the world);
    - the start lies in the bounds, with the robot's body clear of every wall;
    - the walls enclose the start: the free cells 4-connected to the start's cell
      (`World.truth_free_mask`, a flood fill at the map's resolution) do not reach the edge of
      the bounds, unless `scenario.open_world` (`[world] open = true`).

    `drawn` are the walls as written (before thick walls became slabs), with their keys in
    `labels`; by default `scenario.walls` as `walls[i]`. `start_blocked`: the problem to name
    when the robot's body at the start touches a wall, instead of the default (a world file's
    "move the start").
    """
    path = scenario.source
    drawn = list(scenario.walls) if drawn is None else drawn
    labels = [f"walls[{i}]" for i in range(len(drawn))] if labels is None else labels
    xmin, ymin, xmax, ymax = scenario.bounds_m
    for label, pts in zip(labels, drawn, strict=True):
        p = np.asarray(pts, dtype=np.float64)
        out = ((p[:, 0] < xmin - _BOUNDS_SLACK_M) | (p[:, 0] > xmax + _BOUNDS_SLACK_M)
               | (p[:, 1] < ymin - _BOUNDS_SLACK_M) | (p[:, 1] > ymax + _BOUNDS_SLACK_M))
        if out.any():
            q = p[int(np.argmax(out))]
            raise _fail(path, label, (
                f"the point ({q[0]:g}, {q[1]:g}) lies outside world.bounds_m "
                f"{list(scenario.bounds_m)}; widen bounds_m to [{min(xmin, p[:, 0].min()):g}, "
                f"{min(ymin, p[:, 1].min()):g}, {max(xmax, p[:, 0].max()):g}, "
                f"{max(ymax, p[:, 1].max()):g}] or more"))
    x, y, yaw = scenario.start_pose
    where = f"({x:g}, {y:g}, yaw {math.degrees(yaw):g} deg)"
    if not (xmin <= x <= xmax and ymin <= y <= ymax):
        raise _fail(path, "start", f"{where} lies outside world.bounds_m {list(scenario.bounds_m)}")
    world = World(scenario)
    if world.collides(np.array(scenario.start_pose)):
        raise _fail(path, "start", start_blocked or (
            f"{where}: the robot's body there touches or lies inside a wall/obstacle; "
            "move the start into free space"))
    if not scenario.open_world:
        free = world.truth_free_mask(scenario.bounds_m, scenario.map.resolution_m)
        if free[0].any() or free[-1].any() or free[:, 0].any() or free[:, -1].any():
            raise _fail(path, "start", (
                f"{where}: the free space around the start reaches the edge of world.bounds_m "
                f"{list(scenario.bounds_m)}, so the walls do not enclose it; close the walls, "
                "move the start inside them, or set `open = true` in [world]"))


def list_scenarios() -> list[str]:
    """Names of the scenarios shipped in `worlds/` (the stems of its .toml files), sorted."""
    return sorted(p.stem for p in WORLDS_DIR.glob("*.toml"))


def _bare_name(p: Path) -> bool:
    """One part and no suffix: a name looked up in `worlds/` (`lab`, `./lab`), not a path."""
    return p.suffix == "" and len(p.parts) == 1


# a folder among the worlds named stands for the world files in it
WORLD_SUFFIXES = (".toml", ".yaml", ".yml")


def expand_worlds(items: list[str], what: str = "the worlds") -> list[str]:
    """`items` (names, paths to a world TOML or a ROS map .yaml, and folders) with each folder
    replaced by its world files in name order (not its subfolders): a folder of map_server
    maps runs as it is. A shipped world's name stays that world, whatever folder of that name
    the current directory holds (`run.py lab` beside a folder `lab/`). `ScenarioError` for a
    folder with no world file."""
    out: list[str] = []
    for t in items:
        p = Path(t)
        shipped = _bare_name(p) and (WORLDS_DIR / f"{t}.toml").is_file()
        if shipped or not p.is_dir():
            out.append(t)
            continue
        files = sorted(str(f) for f in p.iterdir()
                       if f.is_file() and f.suffix.lower() in WORLD_SUFFIXES)
        if not files:
            raise ScenarioError(f"{what}: the folder {t} holds no world file (.toml, or a map "
                                ".yaml); give it files, or list the worlds themselves")
        out += files
    return out


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A `Scenario` from a name in `worlds/`, a path to a .toml file, or a ROS map .yaml.

    A bare name (no directory, no suffix) is looked up in `worlds/`; a relative path that does
    not exist from the current directory is tried in `worlds/` too. Any problem raises
    `ScenarioError` with one line naming the file, the key and what is wrong.
    """
    text = str(name_or_path)
    p = Path(text)
    if isinstance(name_or_path, str) and _bare_name(p):
        path = WORLDS_DIR / f"{text}.toml"
        if not path.is_file():
            raise ScenarioError(
                f"unknown scenario {text!r}: available are {', '.join(list_scenarios())} "
                f"(or give a path to a .toml or ROS map .yaml file)")
    else:
        path = p
        if not path.is_file() and not p.is_absolute() and (WORLDS_DIR / p).is_file():
            path = WORLDS_DIR / p  # e.g. "lab.toml" or "maps/office.yaml"
        if not path.is_file():
            raise ScenarioError(f"{path}: no such scenario file (nor in {WORLDS_DIR})")
    if path.suffix.lower() in (".yaml", ".yml"):
        return _load_yaml_scenario(path)
    if path.suffix.lower() != ".toml":
        raise ScenarioError(f"{path}: a scenario file must be .toml or a ROS map .yaml")
    return _load_toml_scenario(path)


# -- the reference of every key (README "Scenario keys") -------------------------------------

_UNITS = (("_mps2", "m/s²"), ("_mps", "m/s"), ("_degps", "deg/s"), ("_deg", "deg"),
          ("_hz", "Hz"), ("_m", "m"), ("_s", "s"))


def _unit(file_key: str) -> str:
    return next((u for suffix, u in _UNITS if file_key.endswith(suffix)), "")


def _default_text(value, degrees: bool) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{math.degrees(value) if degrees else value:.6g}"
    if isinstance(value, str):
        return f'"{value}"'
    return str(value)


def _rule(f, degrees: bool = False) -> str:
    """A field's allowed range in words (in degrees for an angle written in degrees)."""
    rule = getattr(f.metadata.get("check"), "rule", None)
    return rule(180.0 / math.pi if degrees else 1.0) if rule is not None else ""


def scenario_key_rows() -> list[tuple[str, ...]]:
    """(section, key, type, unit, default, allowed, meaning) of every key a scenario file may
    hold, read from the config dataclasses (their fields, types, defaults and metadata) and
    from `GEOMETRY_KEYS`; angles as written in files (degrees; their range in radians)."""
    rows: list[tuple[str, ...]] = [
        ("(top)", "name", "str", "", "the file's stem", "", "the scenario's name in folder names")
    ]
    for f in dataclasses.fields(Scenario):
        if "doc" in f.metadata:
            rows.append(("(top)", f.name, str(f.type), f.metadata["unit"] or _unit(f.name),
                         _default_text(f.default, False), _rule(f), f.metadata["doc"]))
    rows += [(s, k, t, u, d, "", m) for s, k, t, u, d, m in GEOMETRY_KEYS]
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            key = _file_key(f.name)
            degrees = key != f.name
            rows.append((section, key, str(f.type), f.metadata["unit"] or _unit(key),
                         _default_text(f.default, degrees), _rule(f, degrees), f.metadata["doc"]))
    return rows


def scenario_keys_reference() -> str:
    """The README's table of scenario keys, as Markdown (`tests/test_config.py` checks that the
    README holds exactly this between its `scenario-keys` markers)."""
    lines = ["| section | key | type | unit | default | allowed | meaning |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for row in scenario_key_rows():
        section, key, *rest = (c.replace("|", "\\|") for c in row)
        lines.append(f"| `{section}` | `{key}` | " + " | ".join(rest) + " |")
    return "\n".join(lines)
