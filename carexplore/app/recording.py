"""The rerun recording of a run: the only module of carexplore that imports rerun.

`Recorder` writes `DIR/<run>/recording.rrd` through its own `rr.RecordingStream` (never the global
one, so several runs in one process do not mix) with a file sink, plus a live viewer when
`spawn=True`. Time is the `sim_time` timeline, a duration in seconds of simulated time.

Entity paths (a user contract; scripts read them back):

- `world/walls`   static LineStrips2D, one two-point strip per ground-truth wall segment [m].
- `map`           the occupancy grid as a grayscale uint8 `Image`, one row per map update, with on
                  the same row a `Transform3D` (translation (x0, y0, 0), scale (res, res, 1)) that
                  puts it in the world, and `AnyValues` `origin_xy_m` (2,) and `resolution_m`.
                  Pixel value v = round(255 * (1 - p)): free white, occupied black, unknown grey
                  (128); p ~= 1 - v / 255 (quantised to 1/255). Image row iy is the grid row iy
                  (along +y) and column ix along +x, so pixel (iy, ix) covers
                  x in [x0 + ix*res, x0 + (ix+1)*res), y in [y0 + iy*res, y0 + (iy+1)*res).
- `car`           the pose: Transform3D translation (x, y, 0), quaternion about +z (x, y, z, w).
- `car/body`      static, in the car frame: Boxes2D from -rear_overhang to length - rear_overhang
                  (car, pose = rear axle) or Ellipses2D of radius radius_m (ground robot).
- `lidar`         Points2D, the scan's hit points in the world frame [m].
- `plan/tree`     LineStrips2D, the RRT* tree edges (padded to one (N, k, 2) batch).
- `plan/path`     LineStrips2D, the chosen path (x, y) [m].
- `plan/scores`   Points2D coloured by score (viridis, per-call min..max).
- `metrics/entropy`, `metrics/explored`   Scalars series.
- `timing/<method>`   Scalars series, microseconds per sensor location.

`read_maps` and `read_scalars` read a recording back (with rerun's own `RrdReader`); a script
without carexplore does the same: `rr.chunk.RrdReader(path).stream().filter(content="/map")
.to_chunks()`, then each chunk's `to_record_batch()` columns `sim_time` (duration[ns]),
`Image:buffer`, `Image:format` (width, height), `origin_xy_m`, `resolution_m` (float64; the
Transform3D copies are float32).

- `display`       static Transform3D with explicit frames: child_frame `tf#/` (the root entity's
                  own frame, which every entity above hangs off), parent_frame `display`, a
                  rotation of 180° about +x: (x, y, z) -> (x, -y, -z).

+y up: rerun's 2D views draw +y downward (image convention; rerun-io/rerun#1387, view
coordinates are ignored in 2D views), and a transform on a view's own origin entity is not
applied. So the default blueprint's map view renders in the `display` frame
(`SpatialInformation(target_frame="display")`), into which the root frame is rotated 180° about
x: a world point (x, y) is drawn at (x, -y) in view coordinates, i.e. with +y up. The logged data
stay plain world coordinates (x right, y up); a user's own view with the default frame shows the
raw (mirrored) picture.
"""

from __future__ import annotations

import re
import weakref
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import ArrayLike, NDArray

from carexplore.config import RobotConfig

APPLICATION_ID = "carexplore"
TIMELINE = "sim_time"  # duration timeline [s] of simulated time
VIEWER_PORT = 9876
_FLUSH_TIMEOUT_S = 10.0  # a dead viewer connection must not hang close()

# Entity paths (the user contract documented above).
WALLS = "world/walls"
MAP = "map"
CAR = "car"
CAR_BODY = "car/body"
LIDAR = "lidar"
TREE = "plan/tree"
PATH = "plan/path"
SCORES = "plan/scores"
ENTROPY = "metrics/entropy"
EXPLORED = "metrics/explored"
TIMING = "timing"
DISPLAY = "display"  # the flip's entity (see the module docstring)
DISPLAY_FRAME = "display"  # the frame the default map view renders in
ROOT_FRAME = "tf#/"  # rerun's implicit frame of the root entity

_METHOD_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")

_WALL_COLOR = (40, 40, 40)
_LIDAR_COLOR = (230, 40, 40)
_TREE_COLOR = (90, 160, 230)
_PATH_COLOR = (20, 170, 60)
_CAR_COLOR = (240, 140, 20)


def blueprint() -> rrb.Blueprint:
    """The default layout: the map view (walls, map, car, lidar, plan) beside the plots."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(
                name="map (+y up)",
                origin="/",
                contents=["/world/**", "/map/**", "/car/**", "/lidar/**", "/plan/**"],
                spatial_information=rrb.archetypes.SpatialInformation(target_frame=DISPLAY_FRAME),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="entropy [nats]", origin=f"/{ENTROPY}"),
                rrb.TimeSeriesView(name="explored fraction", origin=f"/{EXPLORED}"),
                rrb.TimeSeriesView(name="MI time [us / location]", origin=f"/{TIMING}"),
            ),
            column_shares=[3, 2],
        ),
    )


def display_flip() -> rr.Transform3D:
    """The static transform from the root frame to the `display` frame: 180° about +x."""
    return rr.Transform3D(
        rotation=rr.RotationAxisAngle(axis=[1.0, 0.0, 0.0], degrees=180.0),
        child_frame=ROOT_FRAME,
        parent_frame=DISPLAY_FRAME,
    )


def pad_strips(strips: Sequence[ArrayLike]) -> NDArray[np.float64]:
    """Pad polylines (k_i, 2) to one (N, max k_i, 2) array by repeating each one's last point.

    rerun logs an (N, k, 2) array as N strips ~20x faster than a list of N arrays; the repeated
    points draw nothing. Empty polylines are dropped.
    """
    if isinstance(strips, np.ndarray):
        arr = np.asarray(strips, dtype=np.float64)
        if arr.ndim != 3 or arr.shape[2] != 2:
            raise ValueError(f"strips: expected (N, k, 2) or a list of (k, 2), got {arr.shape}")
        return arr
    parts = [np.asarray(s, dtype=np.float64) for s in strips]
    for i, s in enumerate(parts):
        if s.ndim != 2 or s.shape[1] != 2:
            raise ValueError(f"strips[{i}]: expected a (k, 2) polyline, got shape {s.shape}")
    parts = [s for s in parts if len(s) > 0]
    if not parts:
        return np.zeros((0, 2, 2))
    lengths = np.fromiter((len(s) for s in parts), dtype=np.int64, count=len(parts))
    flat = np.concatenate(parts)
    starts = np.cumsum(lengths) - lengths
    k = int(lengths.max())
    # Index of the point at slot j of strip i: its own point j, or its last point past the end.
    idx = starts[:, None] + np.minimum(np.arange(k)[None, :], lengths[:, None] - 1)
    return flat[idx]


def probability_image(prob: NDArray[np.floating]) -> NDArray[np.uint8]:
    """Occupancy probability (ny, nx) -> uint8 gray: round(255 (1 - p)), free white, unknown 128."""
    return np.rint(255.0 * (1.0 - np.clip(prob, 0.0, 1.0))).astype(np.uint8)


def _yaw_quaternion(yaw_rad: float) -> list[float]:
    """Quaternion (x, y, z, w) of a rotation by yaw about +z."""
    half = 0.5 * yaw_rad
    return [0.0, 0.0, float(np.sin(half)), float(np.cos(half))]


def _score_colors(score: NDArray[np.float64]) -> NDArray[np.uint8]:
    from matplotlib import colormaps  # lazy: only the scores stream needs a colormap

    lo, hi = (float(np.min(score)), float(np.max(score))) if score.size else (0.0, 1.0)
    t = (score - lo) / (hi - lo) if hi > lo else np.zeros_like(score)
    return (colormaps["viridis"](t)[:, :3] * 255.0).astype(np.uint8)


def _finish(rec: rr.RecordingStream) -> None:
    """Flush and close a stream's sinks; errors of a dead viewer connection do not stop it."""
    try:
        rec.flush(timeout_sec=_FLUSH_TIMEOUT_S)
    except Exception:  # noqa: BLE001 - a failed viewer sink must not lose the file's footer
        pass
    rec.disconnect()


class Recorder:
    """Log one run to `path` (a .rrd file) and, with `spawn=True`, to a live viewer.

    Closing is idempotent and also happens at garbage collection / interpreter exit, so a run
    stopped by an exception or Ctrl-C still leaves a complete file (with its footer).
    """

    def __init__(self, path: Path, *, spawn: bool = False, run_name: str = "carexplore") -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise ValueError(f"recording path {self.path} is a directory; pass a .rrd file path")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rec = rr.RecordingStream(APPLICATION_ID)
        sinks: list[rr.FileSink | rr.GrpcSink] = [rr.FileSink(str(self.path))]
        if spawn:
            self._rec.spawn(port=VIEWER_PORT, connect=False)
            sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{VIEWER_PORT}/proxy"))
        self._rec.set_sinks(*sinks, default_blueprint=blueprint())
        self._rec.send_recording_name(run_name)
        self._rec.log(DISPLAY, display_flip(), static=True)
        self._finalizer = weakref.finalize(self, _finish, self._rec)
        self._body_robot: RobotConfig | None = None
        self._closed = False

    # -- lifecycle ----------------------------------------------------------------------------

    def close(self) -> None:
        """Flush and close the file (and the viewer connection). Idempotent."""
        self._closed = True
        self._finalizer()  # runs _finish at most once

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _at(self, t_s: float) -> rr.RecordingStream:
        if self._closed:
            raise ValueError(f"recorder for {self.path} is closed; log before close()")
        self._rec.set_time(TIMELINE, duration=float(t_s))
        return self._rec

    # -- streams ------------------------------------------------------------------------------

    def log_walls(self, segments: np.ndarray) -> None:
        """The ground-truth walls, (S, 2, 2) segments [m], static."""
        seg = np.asarray(segments, dtype=np.float64)
        if seg.ndim != 3 or seg.shape[1:] != (2, 2):
            raise ValueError(f"segments: expected (S, 2, 2) wall segments, got {seg.shape}")
        if self._closed:
            raise ValueError(f"recorder for {self.path} is closed; log before close()")
        self._rec.log(
            WALLS,
            rr.LineStrips2D(seg, colors=_WALL_COLOR, radii=0.02, draw_order=20.0),
            static=True,
        )

    def log_map(
        self, t_s: float, prob: np.ndarray, origin_xy_m: ArrayLike, resolution_m: float
    ) -> None:
        """The occupancy grid (ny, nx) of probabilities at grid origin (x0, y0) [m], cell [m]."""
        p = np.asarray(prob)
        if p.ndim != 2 or p.size == 0:
            raise ValueError(f"prob: expected a non-empty (ny, nx) grid, got shape {p.shape}")
        origin = np.asarray(origin_xy_m, dtype=np.float64).reshape(-1)
        if origin.shape != (2,):
            raise ValueError(f"origin_xy_m: expected (x0, y0), got {origin_xy_m!r}")
        res = float(resolution_m)
        if not res > 0.0:
            raise ValueError(f"resolution_m: must be > 0, got {resolution_m!r}")
        self._at(t_s).log(
            MAP,
            rr.Image(probability_image(p), color_model="L", draw_order=-10.0),
            rr.Transform3D(translation=[origin[0], origin[1], 0.0], scale=[res, res, 1.0]),
            rr.AnyValues(origin_xy_m=origin, resolution_m=res),
        )

    def log_car(self, t_s: float, pose: np.ndarray, robot: RobotConfig) -> None:
        """The robot pose (x, y, yaw) as the `car` transform; its body once, static."""
        x, y, yaw = (float(v) for v in pose[:3])
        if robot is not self._body_robot and robot != self._body_robot:
            self._log_body(robot)
        self._at(t_s).log(
            CAR, rr.Transform3D(translation=[x, y, 0.0], quaternion=_yaw_quaternion(yaw))
        )

    def _log_body(self, robot: RobotConfig) -> None:
        if self._closed:
            raise ValueError(f"recorder for {self.path} is closed; log before close()")
        if robot.kind == "car":
            body: rr.Boxes2D | rr.Ellipses2D = rr.Boxes2D(
                mins=[-robot.rear_overhang_m, -0.5 * robot.width_m],
                sizes=[robot.length_m, robot.width_m],
                colors=_CAR_COLOR,
                draw_order=40.0,
            )
        elif robot.kind == "ground":
            body = rr.Ellipses2D(
                half_sizes=[robot.radius_m, robot.radius_m], colors=_CAR_COLOR, draw_order=40.0
            )
        else:
            raise ValueError(f"robot.kind: expected 'car' or 'ground', got {robot.kind!r}")
        self._rec.log(CAR_BODY, body, static=True)
        self._body_robot = robot

    def log_lidar(self, t_s: float, points_xy: np.ndarray) -> None:
        """The scan's hit points (B, 2) in the world frame [m]."""
        pts = np.asarray(points_xy, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"points_xy: expected (B, 2) points, got shape {pts.shape}")
        self._at(t_s).log(
            LIDAR, rr.Points2D(pts, colors=_LIDAR_COLOR, radii=0.015, draw_order=30.0)
        )

    def log_tree(self, t_s: float, strips: Sequence[np.ndarray]) -> None:
        """The RRT* tree: polylines (k_i, 2) [m], or one (N, k, 2) array; logged as one batch."""
        self._at(t_s).log(
            TREE,
            rr.LineStrips2D(
                pad_strips(strips),
                colors=_TREE_COLOR,
                radii=rr.Radius.ui_points(0.5),
                draw_order=25.0,
            ),
        )

    def log_path(self, t_s: float, poses: np.ndarray) -> None:
        """The chosen path: poses (K, 3) or points (K, 2) [m], one strip."""
        p = np.asarray(poses, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] < 2:
            raise ValueError(f"poses: expected (K, 3) poses or (K, 2) points, got {p.shape}")
        self._at(t_s).log(
            PATH,
            rr.LineStrips2D(
                [p[:, :2]], colors=_PATH_COLOR, radii=rr.Radius.ui_points(2.0), draw_order=35.0
            ),
        )

    def log_scores(self, t_s: float, xy: np.ndarray, score: np.ndarray) -> None:
        """Candidate scores (e.g. MI per metre) at points (V, 2) [m], coloured min..max."""
        pts = np.asarray(xy, dtype=np.float64)
        s = np.asarray(score, dtype=np.float64).reshape(-1)
        if pts.ndim != 2 or pts.shape[1] < 2 or len(pts) != len(s):
            raise ValueError(
                f"xy, score: expected (V, 2) points and (V,) scores, got {pts.shape}, {s.shape}"
            )
        self._at(t_s).log(
            SCORES,
            rr.Points2D(
                pts[:, :2],
                colors=_score_colors(s),
                radii=rr.Radius.ui_points(3.0),
                draw_order=36.0,
            ),
        )

    def log_metrics(self, t_s: float, *, entropy: float, explored: float) -> None:
        """Map entropy [nats] and explored fraction, one point of each series."""
        rec = self._at(t_s)
        rec.log(ENTROPY, rr.Scalars(float(entropy)))
        rec.log(EXPLORED, rr.Scalars(float(explored)))

    def log_timing(self, t_s: float, method: str, us_per_location: float) -> None:
        """Microseconds per sensor location of one MI method, series `timing/<method>`."""
        if not _METHOD_RE.match(method):
            raise ValueError(f"method: {method!r} must be letters, digits, '_', '-' or '.'")
        self._at(t_s).log(f"{TIMING}/{method}", rr.Scalars(float(us_per_location)))


# -- reading a recording back ---------------------------------------------------------------


def _batches(path: Path, entity: str) -> list:
    """Arrow record batches of the temporal chunks of one entity (rows in any order)."""
    reader = rr.chunk.RrdReader(Path(path))
    chunks = reader.stream().filter(content=f"/{entity}", has_timeline=TIMELINE).to_chunks()
    return [c.to_record_batch() for c in chunks]


def _seconds(batch) -> NDArray[np.float64]:  # noqa: ANN001 - a pyarrow RecordBatch
    import pyarrow as pa  # rerun's own dependency: chunks come back as Arrow record batches

    return batch.column(TIMELINE).cast(pa.int64()).to_numpy() * 1e-9


def read_scalars(path: Path, entity: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The series `entity` (e.g. "metrics/entropy") of a recording: times [s] and values."""
    ts, vs = [], []
    for b in _batches(path, entity):
        ts.append(_seconds(b))
        # One scalar per row: the list column's flat values line up with the rows.
        vs.append(b.column("Scalars:scalars").flatten().to_numpy())
    if not ts:
        return np.zeros(0), np.zeros(0)
    t, v = np.concatenate(ts), np.concatenate(vs)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def read_maps(
    path: Path,
) -> list[tuple[float, NDArray[np.float64], NDArray[np.float64], float]]:
    """Every logged map: (t [s], prob (ny, nx) quantised to 1/255, origin_xy_m (2,), res [m])."""
    out = []
    for b in _batches(path, MAP):
        t = _seconds(b)
        bufs = b.column("Image:buffer").flatten()  # one image per row
        fmts = b.column("Image:format").to_pylist()
        origins = b.column("origin_xy_m").to_pylist()
        resolutions = b.column("resolution_m").to_pylist()
        for i in range(b.num_rows):
            fmt = fmts[i][0]
            img = bufs[i].values.to_numpy().reshape(fmt["height"], fmt["width"])
            prob = 1.0 - img.astype(np.float64) / 255.0
            out.append((float(t[i]), prob, np.asarray(origins[i]), float(resolutions[i][0])))
    out.sort(key=lambda m: m[0])
    return out


def _rotation_matrix(axis: Sequence[float], angle_rad: float) -> NDArray[np.float64]:
    """Rodrigues' formula: the rotation by `angle_rad` about `axis`."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle_rad) * k + (1.0 - np.cos(angle_rad)) * (k @ k)


def read_display_transform(path: Path) -> tuple[NDArray[np.float64], str, str]:
    """The logged display flip: (3x3 rotation, child_frame, parent_frame). A ValueError when the
    recording has none (one made before the flip existed)."""
    reader = rr.chunk.RrdReader(Path(path))
    for c in reader.stream().filter(content=f"/{DISPLAY}").to_chunks():
        row = c.to_record_batch().to_pylist()[0]
        rot = row["Transform3D:rotation_axis_angle"][0]
        return (
            _rotation_matrix(rot["axis"], rot["angle"]),
            row["Transform3D:child_frame"][0],
            row["Transform3D:parent_frame"][0],
        )
    raise ValueError(f"{path}: no {DISPLAY} transform (a recording from before +y-up views)")


def read_view_target_frames(path: Path) -> list[str]:
    """The target frames of the spatial views in the recording's default blueprint."""
    reader = rr.chunk.RrdReader(Path(path))
    frames = []
    for store in reader.blueprints():
        for c in reader.stream(store=store).to_chunks():
            b = c.to_record_batch()
            if "SpatialInformation:target_frame" in b.schema.names:
                frames += [v[0] for v in b.column("SpatialInformation:target_frame").to_pylist()]
    return frames


def read_series(path: Path, entity: str, column: str) -> list[tuple[float, list]]:
    """(t [s], the row's values of `column`) of a temporal entity, sorted by time; e.g.
    ("car", "Transform3D:translation") or ("lidar", "Points2D:positions")."""
    rows = []
    for b in _batches(path, entity):
        if column not in b.schema.names:
            continue
        t = _seconds(b)
        vals = b.column(column).to_pylist()
        rows += [(float(ti), v) for ti, v in zip(t, vals, strict=True) if v is not None]
    rows.sort(key=lambda r: r[0])
    return rows


def read_walls(path: Path) -> NDArray[np.float64]:
    """The static ground-truth walls (S, 2, 2) [m] (empty when none were logged)."""
    reader = rr.chunk.RrdReader(Path(path))
    segs = []
    for c in reader.stream().filter(content=f"/{WALLS}").to_chunks():
        b = c.to_record_batch()
        if "LineStrips2D:strips" in b.schema.names:
            for strips in b.column("LineStrips2D:strips").to_pylist():
                segs += [np.asarray(s, dtype=np.float64)[:2] for s in strips or []]
    return np.asarray(segs, dtype=np.float64).reshape(-1, 2, 2)


def read_static(path: Path, entity: str) -> dict | None:
    """The first static row of `entity` as {column: values} (e.g. "car/body"), None if absent."""
    reader = rr.chunk.RrdReader(Path(path))
    for c in reader.stream().filter(content=f"/{entity}").to_chunks():
        if c.is_static:
            return c.to_record_batch().to_pylist()[0]
    return None
