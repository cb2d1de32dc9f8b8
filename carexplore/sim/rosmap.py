"""ROS map_server maps (`map.yaml` + a PGM/PNG image) as simulator walls.

map_server's convention (ROS wiki, map_server): pixel value x in [0, 255] (averaged over the colour
channels), p = (255 - x) / 255 (or x / 255 with `negate: 1`); p > occupied_thresh is occupied,
p < free_thresh is free, anything else unknown. The image's top row is the map's largest y; `origin`
is the pose of the lower-left pixel's corner. One exception (`SAVER_UNKNOWN`): in trinary mode the
grey 205 that map savers write for unknown cells stays unknown even where free_thresh would make
it free. Nav2's map_saver (Humble, until navigation2#5278) writes trinary maps with free_thresh
0.25, under which map_server's own rule reloads 205 (p = 0.196) as free: the unknown beyond the
walls and inside every obstacle became floor (the office floor on a 100 m canvas: 4.0 million
floor pixels instead of 55 thousand, 0.6% known after 10 s).

The simulator needs a closed world, so every pixel that is not free (occupied or unknown) is solid,
with one exception: unobserved floor (`unobserved_floor`), a speck of unknown pixels (at most
`SPECK_MAX_M2`) whose every neighbour is free. A lidar SLAM map marks the surfaces its rays end on
as occupied, so an obstacle shows an occupied face; a speck that rays passed on every side without
ending in is floor that no ray happened to cross (ray gaps at range), not a post. Unknown obstacle
interiors (behind an occupied rim, even a broken one) and unknown areas larger than a speck stay
solid. The map's free pixels are unchanged (`RosMap.free`); the simulator's floor is
`RosMap.floor`. The walls are the pixel edges between a floor pixel and any other (or the image
border), merged along each pixel row/column into maximal straight segments. That keeps the
segment count to the number of straight runs of the floor's boundary (a few hundred for an
office map).

A map is cropped to its floor's bounding box plus `CROP_MARGIN_M` (`crop_to_floor`). SLAM
packages save their whole canvas (gmapping's default is 4000 x 4000 pixels, 200 m), where
the building fills a corner; the unknown beyond the floor is solid and never seen, but the
grid, RRT*'s sampling bounds and every whole-grid step scaled with the canvas (measured: the
16 m unseen office floor padded to a 100 m canvas ran 7.6x slower, 152 s for 20 s simulated,
and its RRT* samples fell in the unknown: 16.3% known at 20 s against 29.1%). The margin is
wider than the border that map_saver-style crops leave (0.3-1.05 m on every map the project
ships or is tested on), so those load unchanged.
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray
from scipy import ndimage

from carexplore.errors import ScenarioError

_YAML_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode")
_REQUIRED = ("image", "resolution", "origin", "occupied_thresh", "free_thresh")


# [m^2] the largest unknown speck with only free neighbours that counts as unobserved floor: a
# 10 cm square (4 pixels at 0.05 m), about a ray gap at range, far smaller than any obstacle the
# car could meet (a chair leg shows an occupied face).
SPECK_MAX_M2 = 0.01
# The grey value map savers (ROS 1 map_saver, Nav2 map_saver_cli) write for an unknown cell in
# trinary mode; with negate 0 it is never free (see the module docstring).
SAVER_UNKNOWN = 205
# [m] the unknown border kept around the floor's bounding box (`crop_to_floor`)
CROP_MARGIN_M = 1.5


@dataclass(frozen=True)
class RosMap:
    """A loaded map. `free (ny, nx)` bool with row iy along +y (flipped from the image's rows);
    `floor` = `free` plus the unobserved-floor specks (`unobserved_floor`): what the simulator
    drives on."""

    source: Path
    free: NDArray[np.bool_]
    occupied: NDArray[np.bool_]
    floor: NDArray[np.bool_]
    resolution_m: float  # [m] pixel size
    origin_xy_m: tuple[float, float]  # [m] lower-left corner of pixel (0, 0)
    # [m] (xmin, ymin, xmax, ymax) of the whole image, before `crop_to_floor`
    image_bounds_m: tuple[float, float, float, float]

    @property
    def bounds_m(self) -> tuple[float, float, float, float]:
        ny, nx = self.free.shape
        x0, y0 = self.origin_xy_m
        return (x0, y0, x0 + nx * self.resolution_m, y0 + ny * self.resolution_m)


# A plain decimal number, as a C++ stream reads a double (map_server's yaml-cpp `as<double>`);
# Python's float() would also take "1_000", "nan" and "inf".
_NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?")
# difflib ratio from which an unread key is taken for a misspelling of one map_server reads
_TYPO_RATIO = 0.65


class _MapYamlLoader(yaml.BaseLoader):
    """PyYAML without type resolution: every scalar stays the text it is, as yaml-cpp (which
    map_server reads with) keeps it until asked for a type; explicit tags (`!!python/tuple`
    from `yaml.dump` of a tuple) are read as the plain node they tag. A key given twice is
    refused instead of the last one silently winning."""

    def construct_mapping(self, node, deep=False):  # type: ignore[override]
        seen: dict[str, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            if isinstance(key, str) and key in seen and key in _YAML_KEYS:
                raise yaml.constructor.ConstructorError(
                    None, None, f"{key}: given twice (lines {seen[key]} and {line})",
                    key_node.start_mark)
            if isinstance(key, str):
                seen[key] = line
        return super().construct_mapping(node, deep=deep)


def _scalar(path: Path, key: str, v: object) -> str:
    if not isinstance(v, str):
        raise ScenarioError(f"{path}: {key}: expected a single value, got {v!r}")
    return v


def _number(path: Path, key: str, v: object) -> float:
    text = _scalar(path, key, v).strip()
    if not _NUMBER.fullmatch(text):
        raise ScenarioError(f"{path}: {key}: expected a number, got {text!r}")
    return float(text)


def _typed_map_value(path: Path, key: str, v: object):
    """One of map_server's keys as the type map_server reads it (yaml-cpp: numbers from their
    text, `negate` an int or, as Nav2 also takes, a bool)."""
    if key == "origin":
        if not isinstance(v, list):
            raise ScenarioError(f"{path}: origin: expected [x, y, yaw], got {v!r}")
        return [_number(path, "origin", x) for x in v]
    if key in ("image", "mode"):
        return _scalar(path, key, v)
    if key == "negate":
        text = _scalar(path, key, v).strip()
        bools = {"true": 1, "false": 0}
        if text.lower() in bools:
            return bools[text.lower()]
        if text in ("0", "1"):
            return int(text)
        raise ScenarioError(f"{path}: negate: expected 0 or 1, got {text!r}")
    return _number(path, key, v)


def parse_map_yaml(path: Path) -> dict:
    """map_server's yaml: its seven keys (`_YAML_KEYS`), typed as map_server reads them.

    Read with PyYAML as any YAML (flow or block lists: `yaml.dump` writes `origin` as a block
    list, scenery_builder as well; quotes, comments, tags). Keys map_server does not read are
    ignored as map_server ignores them (scenery_builder writes `derived_from` and a nested
    `metadata`), except one that looks like a misspelling of a key it reads (`negat: 1` would
    otherwise load a different map silently): that is refused, naming the key it resembles.
    """
    try:
        # utf-8-sig: a byte-order mark (Windows editors write one) is not part of the first key
        text = path.read_text(encoding="utf-8-sig")
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise ScenarioError(
            f"{path}: not UTF-8 text (byte {e.start}); save the yaml as UTF-8") from None
    try:
        doc = yaml.load(text, Loader=_MapYamlLoader)  # noqa: S506 (BaseLoader: no objects)
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        where = f"line {mark.line + 1}: " if mark is not None else ""
        context = ""
        if e.context and e.context_mark is not None:  # e.g. "while parsing a flow sequence"
            context = f" ({e.context} from line {e.context_mark.line + 1})"
        raise ScenarioError(f"{path}: {where}not valid YAML: {e.problem or e}{context}") from None
    except yaml.YAMLError as e:
        raise ScenarioError(f"{path}: not valid YAML: {e}") from None
    if doc is None:
        doc = {}
    if not isinstance(doc, dict):
        raise ScenarioError(f"{path}: expected 'key: value' lines, got {type(doc).__name__}")
    out: dict = {}
    for key, value in doc.items():
        if key in _YAML_KEYS:
            out[key] = _typed_map_value(path, key, value)
            continue
        near = difflib.get_close_matches(str(key), _YAML_KEYS, n=1, cutoff=_TYPO_RATIO)
        if near and near[0] not in doc:
            raise ScenarioError(
                f"{path}: {key}: unknown key; did you mean {near[0]}? (map_server reads "
                f"{', '.join(_YAML_KEYS)}; other keys are ignored)")
    return out


def _read_pgm(path: Path) -> NDArray[np.float64]:
    """(H, W) grey values in [0, 1] of a binary (P5) or ASCII (P2) PGM, top row first."""
    data = path.read_bytes()
    tokens: list[bytes] = []
    pos = 0
    # Header: magic, width, height, maxval, separated by whitespace; '#' starts a comment.
    while len(tokens) < 4:
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if data[pos : pos + 1] == b"#":
            while pos < len(data) and data[pos : pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < len(data) and not data[pos : pos + 1].isspace():
            pos += 1
        if start == pos:
            raise ValueError("truncated PGM header")
        tokens.append(data[start:pos])
    magic, w, h, maxval = tokens[0], int(tokens[1]), int(tokens[2]), int(tokens[3])
    if magic == b"P5":
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        raw = np.frombuffer(data, dtype=dtype, count=w * h, offset=pos + 1)
    elif magic == b"P2":
        raw = np.array(data[pos:].split()[: w * h], dtype=np.int64)
        if raw.size != w * h:
            raise ValueError(f"expected {w * h} pixel values, got {raw.size}")
    else:
        raise ValueError(f"not a PGM (magic {magic!r}; expected P5 or P2)")
    return raw.reshape(h, w).astype(np.float64) / maxval


def _read_image(path: Path) -> NDArray[np.float64]:
    """(H, W) grey values in [0, 1], top row first; colour channels averaged (alpha ignored)."""
    if path.suffix.lower() in (".pgm", ".pnm"):
        with path.open("rb") as f:
            magic = f.read(2)
        if magic in (b"P2", b"P5"):  # grey: read here, 16-bit included
            return _read_pgm(path)
        # Bitmaps (P1, P4) and colour (P3, P6) under a .pgm/.pnm name: Pillow reads them, as
        # SDL_image does for map_server.
    import matplotlib.image as mpimg

    img = np.asarray(mpimg.imread(path), dtype=np.float64)
    if img.dtype.kind in "ui" or img.max() > 1.0:
        img = img / 255.0
    if img.ndim == 3:
        img = img[..., :3].mean(axis=2) if img.shape[2] >= 3 else img[..., 0]
    return img


def load_ros_map(path: str | Path) -> RosMap:
    """A ROS map_server map from its yaml; the image path is relative to the yaml's folder."""
    path = Path(path)
    meta = parse_map_yaml(path)
    for k in _REQUIRED:
        if k not in meta:
            raise ScenarioError(f"{path}: {k}: missing (map_server needs {', '.join(_REQUIRED)})")

    # parse_map_yaml has typed every value (numbers float, negate 0 or 1, image and mode text)
    def number(key: str, lo: float, hi: float) -> float:
        v = meta[key]
        if not lo <= v <= hi:
            raise ScenarioError(f"{path}: {key}: expected a number in [{lo:g}, {hi:g}], got {v!r}")
        return v

    res = number("resolution", 1e-6, 1e6)
    occ_th = number("occupied_thresh", 0.0, 1.0)
    free_th = number("free_thresh", 0.0, 1.0)
    if free_th >= occ_th:
        raise ScenarioError(
            f"{path}: free_thresh: {free_th:g} must be < occupied_thresh {occ_th:g}")
    negate = meta.get("negate", 0)
    mode = meta.get("mode", "trinary")
    if mode not in ("trinary", "scale"):
        raise ScenarioError(f"{path}: mode: {mode!r} is not supported (use trinary or scale)")
    origin = meta["origin"]
    if len(origin) != 3:
        raise ScenarioError(f"{path}: origin: expected [x, y, yaw], got {origin!r}")
    if abs(origin[2]) > 1e-12:
        # Walls are axis-aligned pixel edges and world bounds are an axis-aligned box; map_server
        # itself ignores the yaw in most of ROS.
        raise ScenarioError(f"{path}: origin: yaw {origin[2]!r} is not supported (use 0)")
    image_path = path.parent / meta["image"]
    beside = path.parent / Path(meta["image"]).name
    if not image_path.is_file() and Path(meta["image"]).is_absolute() and beside.is_file():
        # ROS 1's `map_saver -f /abs/name` writes the image's absolute path into the yaml; a
        # map copied to another machine keeps that path, with the image beside the yaml.
        image_path = beside
    if not image_path.is_file():
        raise ScenarioError(f"{path}: image: no such file {image_path}")
    try:
        grey = _read_image(image_path)
    except (ValueError, OSError) as e:
        raise ScenarioError(f"{path}: image: cannot read {image_path.name}: {e}") from None
    p = grey if negate else 1.0 - grey  # occupancy probability of each pixel
    p = p[::-1]  # row iy along +y
    free = p < free_th
    if mode == "trinary" and not negate:
        free &= np.abs(grey[::-1] - SAVER_UNKNOWN / 255.0) > 0.5 / 255.0
    if not free.any():
        raise ScenarioError(f"{path}: image: no free pixel (p < free_thresh {free_th:g})")
    occupied = p > occ_th
    floor = free | unobserved_floor(free, occupied, res)
    x0, y0 = float(origin[0]), float(origin[1])
    ny, nx = free.shape
    whole = (x0, y0, x0 + nx * res, y0 + ny * res)
    (iy0, iy1), (ix0, ix1) = crop_to_floor(floor, res)
    return RosMap(source=path, free=np.ascontiguousarray(free[iy0:iy1, ix0:ix1]),
                  occupied=np.ascontiguousarray(occupied[iy0:iy1, ix0:ix1]),
                  floor=np.ascontiguousarray(floor[iy0:iy1, ix0:ix1]), resolution_m=res,
                  origin_xy_m=(round(x0 + ix0 * res, 9), round(y0 + iy0 * res, 9)),
                  image_bounds_m=whole)


def crop_to_floor(
    floor: NDArray[np.bool_], resolution_m: float
) -> tuple[tuple[int, int], tuple[int, int]]:
    """((iy0, iy1), (ix0, ix1)): the pixel rows and columns to keep, the floor's bounding box
    grown by `CROP_MARGIN_M` (at least one pixel, for the walls around the floor's edge) and
    clipped to the image. Cropping at whole pixels keeps every pixel's world position."""
    pad = max(1, math.ceil(CROP_MARGIN_M / resolution_m - 1e-9))
    out = []
    for axis in (1, 0):  # rows (iy), then columns (ix)
        idx = np.flatnonzero(floor.any(axis=axis))
        n = floor.shape[1 - axis]
        out.append((max(0, int(idx[0]) - pad), min(n, int(idx[-1]) + 1 + pad)))
    return out[0], out[1]


def unobserved_floor(
    free: NDArray[np.bool_], occupied: NDArray[np.bool_], resolution_m: float
) -> NDArray[np.bool_]:
    """(ny, nx) bool: the unknown pixels of specks (8-connected unknown components of at most
    `SPECK_MAX_M2`) whose 8-neighbours are all free pixels (none occupied, none off the image)."""
    unknown = ~free & ~occupied
    eight = np.ones((3, 3), dtype=bool)
    labels, n = ndimage.label(unknown, structure=eight)
    if n == 0:
        return np.zeros_like(free)
    idx = np.arange(1, n + 1)
    size = ndimage.sum(unknown, labels, idx)
    # a component's rim is its 8-neighbourhood; off the image counts as not free
    not_free = np.pad(~free, 1, constant_values=True)
    labels_p = np.pad(labels, 1)
    rim_bad = ndimage.maximum(ndimage.binary_dilation(not_free & (labels_p == 0), eight),
                              labels_p, idx)
    max_px = max(1, int(math.floor(SPECK_MAX_M2 / resolution_m**2 + 1e-9)))
    keep = np.zeros(n + 1, dtype=bool)
    keep[1:] = (size <= max_px) & (rim_bad == 0)
    return keep[labels]


def _runs(mask: NDArray[np.bool_]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Start and end (exclusive) indices of the runs of True in a 1-D mask."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def free_boundary_segments(free: NDArray[np.bool_], origin_xy_m: tuple[float, float],
                           resolution_m: float) -> NDArray[np.float64]:
    """(S, 2, 2) segments [m]: the edges between free and non-free pixels, merged along lines.

    `free (ny, nx)` with row iy along +y; outside the image counts as non-free."""
    fp = np.pad(free, 1, constant_values=False)
    x0, y0 = origin_xy_m
    res = resolution_m
    segs = []
    ny, nx = free.shape
    for j in range(ny + 1):  # the horizontal line y = y0 + j res, between rows j-1 and j
        a, b = _runs(fp[j, 1:-1] != fp[j + 1, 1:-1])
        y = y0 + j * res
        segs.extend([[[x0 + s * res, y], [x0 + e * res, y]] for s, e in zip(a, b, strict=True)])
    for i in range(nx + 1):  # the vertical line x = x0 + i res, between columns i-1 and i
        a, b = _runs(fp[1:-1, i] != fp[1:-1, i + 1])
        x = x0 + i * res
        segs.extend([[[x, y0 + s * res], [x, y0 + e * res]] for s, e in zip(a, b, strict=True)])
    return np.array(segs, dtype=np.float64).reshape(-1, 2, 2)


def ros_map_walls(ros: RosMap) -> list[NDArray[np.float64]]:
    """The map's walls as (2, 2) polylines, one per merged boundary segment."""
    return list(free_boundary_segments(ros.floor, ros.origin_xy_m, ros.resolution_m))


def ros_map_start(ros: RosMap) -> tuple[float, float, float]:
    """The start pose used when none is given: in the largest 4-connected region of floor, the
    centre of the free pixel farthest from any non-free pixel (most clearance, by Euclidean
    distance transform), facing +x (yaw 0).

    The largest region, not the whole map: a SLAM map also holds free space the lidar saw
    through glass or a gap the car cannot use. A closed room seen that way may have the most
    clearance of the map, and a car started there explores only that room ("explored", 100% of
    what it can reach)."""
    labels, n = ndimage.label(ros.floor)  # the default structure is 4-connected
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    sizes[0] = 0
    padded = np.pad(ros.free, 1, constant_values=False)  # outside the image is not free
    clearance = ndimage.distance_transform_edt(padded)[1:-1, 1:-1]
    clearance[labels != int(np.argmax(sizes))] = 0.0
    iy, ix = np.unravel_index(int(np.argmax(clearance)), clearance.shape)
    x0, y0 = ros.origin_xy_m
    return (x0 + (ix + 0.5) * ros.resolution_m, y0 + (iy + 0.5) * ros.resolution_m, 0.0)


def ros_pixel_free(ros: RosMap, x_m: float, y_m: float) -> bool:
    """Whether the point lies on a free pixel of the map (outside the image: not free)."""
    x0, y0 = ros.origin_xy_m
    ix = math.floor((x_m - x0) / ros.resolution_m)
    iy = math.floor((y_m - y0) / ros.resolution_m)
    ny, nx = ros.free.shape
    return bool(0 <= ix < nx and 0 <= iy < ny and ros.free[iy, ix])


def free_pixel_edge_count(free: NDArray[np.bool_]) -> int:
    """Number of unit pixel edges between a free pixel and a non-free one (or the border)."""
    fp = np.pad(free, 1, constant_values=False)
    return int((fp[1:, :] != fp[:-1, :]).sum() + (fp[:, 1:] != fp[:, :-1]).sum())




def trinary_image(ros: RosMap) -> NDArray[np.uint8]:
    """(ny, nx) uint8, row iy along +y: the map in map_server's trinary grey as `write_ros_map`
    takes it (254 free, 0 occupied, `SAVER_UNKNOWN` otherwise; unobserved floor stays unknown)."""
    return np.where(ros.free, 254, np.where(ros.occupied, 0, SAVER_UNKNOWN)).astype(np.uint8)


def write_ros_map(
    folder: Path, name: str, img: NDArray[np.uint8], resolution_m: float,
    origin_xy_m: tuple[float, float], comment: str, writer: str,
) -> None:
    """Write `folder/name.pgm` and `folder/name.yaml` in map_server's trinary convention (what
    `load_ros_map` reads). `img` (ny, nx) has row iy along +y; `comment` goes into the PGM
    header, `writer` (the script's name) into the YAML's first line."""
    ny, nx = img.shape
    with open(Path(folder) / f"{name}.pgm", "wb") as f:
        f.write(f"P5\n# {comment}\n{nx} {ny}\n255\n".encode())
        f.write(img[::-1].tobytes())  # PGM rows run top to bottom
    (Path(folder) / f"{name}.yaml").write_text(
        f"# ROS map_server map written by {writer}\n"
        f"image: {name}.pgm\n"
        f"resolution: {resolution_m}\n"
        f"origin: [{origin_xy_m[0]}, {origin_xy_m[1]}, 0.0]\n"
        "negate: 0\n"
        "occupied_thresh: 0.65\n"
        "free_thresh: 0.196\n"
        "mode: trinary\n"
    )
