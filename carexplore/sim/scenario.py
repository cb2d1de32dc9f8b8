"""Loading a scenario: a TOML file of `worlds/` or a ROS map_server map into a `config.Scenario`.

This is the part of configuration that needs the simulation layer: ROS maps become wall
polylines (`sim.rosmap`) and the start pose is checked against a pymunk `World`.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from carexplore.config import (
    MapConfig,
    MIConfig,
    PlannerConfig,
    RobotConfig,
    Scenario,
    SensorConfig,
)
from carexplore.errors import ScenarioError
from carexplore.methods import MI_METHODS
from carexplore.sim.rosmap import load_ros_map, ros_map_start, ros_map_walls, ros_pixel_free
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
#   bounds_m = [xmin, ymin, xmax, ymax]   # required unless `map` is given (then: the map's extent)
#   map = "maps/office.yaml"              # a ROS map_server map, relative to this file
#   [[world.walls]]    polyline = [[x, y], ...]                    # open polyline, >= 2 points
#   [[world.boxes]]    center = [x, y]  size = [w, h]  yaw_deg = 0  # closed rectangle
#   [[world.polygons]] points = [[x, y], ...]                      # closed, >= 3 points
#   [start]  x = ..  y = ..  yaw_deg = 0   # required unless `map` is given (then: most clearance)
#   [robot] [sensor] [map] [planner] [mi]  # RobotConfig, SensorConfig, ... fields

WORLDS_DIR = Path(__file__).resolve().parent.parent.parent / "worlds"

_SECTIONS: dict[str, type] = {
    "robot": RobotConfig,
    "sensor": SensorConfig,
    "map": MapConfig,
    "planner": PlannerConfig,
    "mi": MIConfig,
}
_TOP_KEYS = ("name", "description", "duration_s", "stop_entropy_fraction", "seed")
_TOP_TYPES = {"name": "str", "description": "str", "duration_s": "float",
              "stop_entropy_fraction": "float", "seed": "int"}
_WORLD_KEYS = ("bounds_m", "map", "walls", "boxes", "polygons", "wall_thickness_m")
# [m] walls drawn as polylines are solid slabs this thick (centred on the line). A wall of zero
# thickness that lies on a grid-cell boundary is seen from either side as a row of *free* cells
# by grazing beams (the wall is on their boundary, not inside them), and its free-looking tip
# cells let planned paths clip it; a slab always shows the map a face and an unseen interior.
DEFAULT_WALL_THICKNESS_M = 0.1
_START_KEYS = ("x", "y", "yaw_deg")
_ROBOT_KINDS = ("car", "ground")


def _gt(lo: float):
    return lambda v: None if v > lo else f"must be > {lo:g}"


def _ge(lo: float):
    return lambda v: None if v >= lo else f"must be >= {lo:g}"


def _between(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False):
    def check(v):
        ok_lo = v > lo if lo_open else v >= lo
        ok_hi = v < hi if hi_open else v <= hi
        if ok_lo and ok_hi:
            return None
        return f"must be in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    return check


def _one_of(options: tuple[str, ...]):
    return lambda v: None if v in options else f"must be one of {', '.join(options)}"


# Range checks per "section.field" (values in SI units, radians).
_CHECKS = {
    "duration_s": _gt(0.0),
    "stop_entropy_fraction": _between(0.0, 1.0, hi_open=True),
    "seed": _ge(0),
    "robot.kind": _one_of(_ROBOT_KINDS),
    "robot.length_m": _gt(0.0),
    "robot.width_m": _gt(0.0),
    "robot.wheelbase_m": _gt(0.0),
    "robot.rear_overhang_m": _ge(0.0),
    "robot.max_steer_rad": _between(0.0, math.pi / 2, lo_open=True, hi_open=True),
    "robot.max_speed_mps": _gt(0.0),
    "robot.max_reverse_mps": _gt(0.0),
    "robot.radius_m": _gt(0.0),
    "robot.lookahead_m": _gt(0.0),
    "robot.control_dt_s": _gt(0.0),
    "robot.max_yaw_rate_radps": _gt(0.0),
    "robot.max_accel_mps2": _gt(0.0),
    "robot.goal_tolerance_m": _gt(0.0),
    "sensor.fov_rad": _between(0.0, 2 * math.pi, lo_open=True),
    "sensor.range_m": _gt(0.0),
    "sensor.n_beams": _ge(1),
    "sensor.noise_std_m": _ge(0.0),
    "sensor.rate_hz": _gt(0.0),
    "map.resolution_m": _gt(0.0),
    "map.delta_occ": _gt(1.0),
    "map.delta_emp": _between(0.0, 1.0, lo_open=True, hi_open=True),
    "map.logodds_min": lambda v: None if v < 0 else "must be < 0",
    "map.logodds_max": _gt(0.0),
    "map.p_free": _between(0.0, 0.5, lo_open=True, hi_open=True),
    "map.p_occupied": _between(0.5, 1.0, lo_open=True, hi_open=True),
    "planner.node_limit": _ge(2),
    "planner.range_m": _gt(0.0),
    "planner.margin_m": _ge(0.0),
    "planner.check_resolution_m": _gt(0.0),
    "planner.max_time_s": _gt(0.0),
    "planner.min_path_m": _ge(0.0),
    "mi.method": _one_of(MI_METHODS),
    "mi.sigma_m": _gt(0.0),
    "mi.delta": _ge(1),
    "mi.H": _ge(1),
    "mi.beams_per_location": _ge(1),
    "mi.pose_spacing_m": _gt(0.0),
    "mi.independence_threshold": _between(0.0, 1.0),
    "mi.stop_tolerance": _between(0.0, 1.0, hi_open=True),
}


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


def _check_range(path: Path, key: str, value) -> None:
    check = _CHECKS.get(key)
    problem = check(value) if check is not None else None
    if problem is not None:
        raise _fail(path, key, f"{value!r} {problem}")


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
    """A config dataclass from its TOML table; `*_deg` keys fill the `*_rad` fields."""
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
        if name != key:
            v = math.radians(v)
        _check_range(path, f"{section}.{name}", v)
        kwargs[name] = v
    cfg = cls(**kwargs)
    _check_consistency(path, section, cfg)
    return cfg


def _check_consistency(path: Path, section: str, cfg) -> None:
    """Checks that involve two fields of one section."""
    if section == "robot" and cfg.rear_overhang_m + cfg.wheelbase_m > cfg.length_m:
        raise _fail(path, "robot.length_m", (
            f"{cfg.length_m:g} m is shorter than rear_overhang_m + wheelbase_m = "
            f"{cfg.rear_overhang_m + cfg.wheelbase_m:g} m"))
    if section == "map" and not cfg.p_free < cfg.p_occupied:
        raise _fail(path, "map.p_free", "must be < map.p_occupied")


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


def _load_walls(path: Path, world: dict) -> tuple[list[NDArray[np.float64]], list[int]]:
    """The polylines of walls, boxes and polygons, and the indices of the solid (closed) ones.
    Wall polylines become solid slabs of `world.wall_thickness_m` (0: thin segments)."""
    walls: list[NDArray[np.float64]] = []
    solids: list[int] = []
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
    return walls, solids


def _read_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from None
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read: {e.strerror}") from None


def _load_toml_scenario(path: Path) -> Scenario:
    data = _read_toml(path)
    known = list(_TOP_KEYS) + ["world", "start"] + list(_SECTIONS)
    for k in data:
        if k not in known:
            raise _unknown(path, k, known)
    top = {k: _typed(path, k, data[k], _TOP_TYPES[k]) for k in _TOP_KEYS if k in data}
    for k, v in top.items():
        _check_range(path, k, v)
    sections = {s: _load_section(path, s, cls, _table(path, s, data.get(s, {})))
                for s, cls in _SECTIONS.items()}

    world = _table(path, "world", data.get("world", {}))
    _check_keys(path, "world", world, _WORLD_KEYS)
    walls, solids = _load_walls(path, world)
    ros = None
    if "map" in world:
        ros_path = (path.parent / _typed(path, "world.map", world["map"], "str")).resolve()
        if not ros_path.is_file():
            raise _fail(path, "world.map", f"no such file {ros_path}")
        ros = load_ros_map(ros_path)
        ros_walls = ros_map_walls(ros)
        walls = [*ros_walls, *walls]
        solids = [i + len(ros_walls) for i in solids]
    if "bounds_m" in world:
        b = world["bounds_m"]
        if not isinstance(b, list) or len(b) != 4:
            raise _fail(path, "world.bounds_m", f"expected [xmin, ymin, xmax, ymax], got {b!r}")
        bounds = tuple(_typed(path, "world.bounds_m", v, "float") for v in b)
        if not (bounds[0] < bounds[2] and bounds[1] < bounds[3]):
            raise _fail(path, "world.bounds_m", f"{list(bounds)}: need xmin < xmax and ymin < ymax")
    elif ros is not None:
        bounds = ros.bounds_m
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

    scenario = Scenario(
        name=top.get("name", path.stem), source=path, bounds_m=bounds,  # type: ignore[arg-type]
        walls=tuple(walls), solids=tuple(solids), start_pose=start, **sections,
        duration_s=top.get("duration_s", 180.0),
        stop_entropy_fraction=top.get("stop_entropy_fraction", 0.0),
        seed=top.get("seed", 0), description=top.get("description", ""))
    _check_start(path, scenario)
    return scenario


def _load_yaml_scenario(path: Path) -> Scenario:
    """A ROS map_server map alone: default (car) parameters, the start pose of most clearance."""
    ros = load_ros_map(path)
    scenario = Scenario(name=path.stem, source=path, bounds_m=ros.bounds_m,
                        walls=tuple(ros_map_walls(ros)), start_pose=ros_map_start(ros),
                        description=f"ROS map {path.name}")
    _check_start(path, scenario)
    return scenario


def _check_start(path: Path, scenario: Scenario) -> None:
    """The start pose must lie in the bounds with the robot's body clear of every wall."""
    x, y, yaw = scenario.start_pose
    xmin, ymin, xmax, ymax = scenario.bounds_m
    where = f"({x:g}, {y:g}, yaw {math.degrees(yaw):g} deg)"
    if not (xmin <= x <= xmax and ymin <= y <= ymax):
        raise _fail(path, "start", f"{where} lies outside world.bounds_m {list(scenario.bounds_m)}")
    if World(scenario).collides(np.array(scenario.start_pose)):
        raise _fail(path, "start", (
            f"{where}: the robot's body there touches or lies inside a wall/obstacle; "
            "move the start into free space"))


def list_scenarios() -> list[str]:
    """Names of the scenarios shipped in `worlds/` (the stems of its .toml files), sorted."""
    return sorted(p.stem for p in WORLDS_DIR.glob("*.toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A `Scenario` from a name in `worlds/`, a path to a .toml file, or a ROS map .yaml.

    A bare name (no directory, no suffix) is looked up in `worlds/`; a relative path that does
    not exist from the current directory is tried in `worlds/` too. Any problem raises
    `ScenarioError` with one line naming the file, the key and what is wrong.
    """
    text = str(name_or_path)
    p = Path(text)
    if isinstance(name_or_path, str) and p.suffix == "" and len(p.parts) == 1:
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
