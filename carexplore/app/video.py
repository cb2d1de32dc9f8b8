"""`python run.py review DIR --video`: the exploration as a video, rendered from the recording.

Everything drawn comes from `DIR/recording.rrd` itself (not from a re-run): the map as it was
known at each moment (`map`), the car (`car` pose and `car/body`), the lidar hits (`lidar`), the
chosen path (`plan/path`) and the ground-truth walls (`world/walls`), at `speedup` times
simulated time (default 4x), `fps` frames per second. World coordinates, +y up (matplotlib,
unlike rerun's 2D views, draws +y up by itself).

The file is `exploration.mp4` when matplotlib finds an mp4 encoder (ffmpeg), else
`exploration.gif` (Pillow, which matplotlib always has).
"""

from __future__ import annotations

import bisect
import math
from pathlib import Path
from typing import Any

import numpy as np

from carexplore.errors import UserError

DEFAULT_SPEEDUP = 4.0
DEFAULT_FPS = 10
_CAR_OUTLINE_M = (0.33, 0.2)  # the drawn car when the recording has no car/body (length, width)


def writer_for(folder: Path, fps: int) -> tuple[Any, Path]:
    """(matplotlib movie writer, output path): mp4 through ffmpeg where installed, else gif."""
    from matplotlib import animation

    if animation.writers.is_available("ffmpeg"):
        return animation.FFMpegWriter(fps=fps, codec="h264"), folder / "exploration.mp4"
    return animation.PillowWriter(fps=fps), folder / "exploration.gif"


def _latest(times: list[float], t: float) -> int:
    """Index of the last sample at or before t (-1 if none)."""
    return bisect.bisect_right(times, t + 1e-9) - 1


def _body_outline(path: Path) -> np.ndarray:
    """The car body's corners (5, 2) in the car frame from `car/body` (Boxes2D), or a default
    box; a ground robot's disc as a 24-gon."""
    from carexplore.app import recording

    row = recording.read_static(path, recording.CAR_BODY) or {}
    if row.get("Boxes2D:half_sizes"):
        (cx, cy), (hx, hy) = row["Boxes2D:centers"][0], row["Boxes2D:half_sizes"][0]
        return np.array(
            [
                [cx - hx, cy - hy],
                [cx + hx, cy - hy],
                [cx + hx, cy + hy],
                [cx - hx, cy + hy],
                [cx - hx, cy - hy],
            ]
        )
    if row.get("Ellipses2D:half_sizes"):
        r = row["Ellipses2D:half_sizes"][0][0]
        a = np.linspace(0.0, 2.0 * np.pi, 25)
        return np.c_[r * np.cos(a), r * np.sin(a)]
    length, width = _CAR_OUTLINE_M
    return np.array(
        [
            [0, -width / 2],
            [length, -width / 2],
            [length, width / 2],
            [0, width / 2],
            [0, -width / 2],
        ]
    )


def render_video(
    recording_path: Path,
    *,
    speedup: float = DEFAULT_SPEEDUP,
    fps: int = DEFAULT_FPS,
    out_dir: Path | None = None,
    progress: bool = True,
    dpi: int = 80,
) -> Path:
    """Render the recording to `out_dir` (default: the recording's folder); returns the file."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure
    from tqdm import tqdm

    from carexplore.app import recording

    path = Path(recording_path)
    if not path.is_file():
        raise UserError(f"{path}: no recording (was the run made with --no-record?)")
    if not speedup > 0 or fps < 1:
        raise UserError(f"--speedup must be > 0 and fps >= 1, got {speedup}, {fps}")
    maps = recording.read_maps(path)
    if not maps:
        raise UserError(f"{path}: the recording holds no map; nothing to render")
    poses = recording.read_series(path, recording.CAR, "Transform3D:translation")
    quats = dict(recording.read_series(path, recording.CAR, "Transform3D:quaternion"))
    scans = recording.read_series(path, recording.LIDAR, "Points2D:positions")
    plans = recording.read_series(path, recording.PATH, "LineStrips2D:strips")
    walls = recording.read_walls(path)
    body = _body_outline(path)

    t_end = max([maps[-1][0]] + [r[-1][0] for r in (poses, scans, plans) if r])
    n_frames = max(1, math.floor(t_end / speedup * fps) + 1)
    map_t = [m[0] for m in maps]
    pose_t, scan_t, plan_t = ([r[0] for r in rows] for rows in (poses, scans, plans))

    fig = Figure(figsize=(6.4, 6.0))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    _, prob, (x0, y0), res = maps[0]
    ny, nx = prob.shape
    extent = (x0, x0 + nx * res, y0, y0 + ny * res)
    image = ax.imshow(
        prob, cmap="gray_r", vmin=0, vmax=1, origin="lower", extent=extent, interpolation="nearest"
    )
    if len(walls):
        ax.add_collection(
            LineCollection(
                walls, colors="tab:orange", linewidths=1.0, alpha=0.6, label="walls (ground truth)"
            )
        )
    (lidar,) = ax.plot([], [], ".", color="tab:red", ms=2, label="lidar hits")
    (plan,) = ax.plot([], [], "-", color="tab:green", lw=2, label="chosen path")
    (car,) = ax.plot([], [], "-", color="tab:blue", lw=2, label="car")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper right", fontsize=7)
    title = ax.set_title("")

    writer, out = writer_for(Path(out_dir) if out_dir else path.parent, fps)
    bar = tqdm(total=n_frames, unit="frame", desc=f"video {out.name}", disable=not progress)
    with writer.saving(fig, str(out), dpi=dpi):
        for k in range(n_frames):
            t = k * speedup / fps
            i = _latest(map_t, t)
            _, prob, (x0, y0), res = maps[max(i, 0)]
            image.set_data(prob)
            image.set_extent((x0, x0 + prob.shape[1] * res, y0, y0 + prob.shape[0] * res))
            j = _latest(pose_t, t)
            if j >= 0:
                px, py, _ = poses[j][1][0]
                qx, qy, qz, qw = quats.get(poses[j][0], [[0.0, 0.0, 0.0, 1.0]])[0]
                yaw = 2.0 * math.atan2(qz, qw)
                c, s = math.cos(yaw), math.sin(yaw)
                outline = body @ np.array([[c, s], [-s, c]]) + [px, py]
                car.set_data(outline[:, 0], outline[:, 1])
            j = _latest(scan_t, t)
            pts = (
                np.asarray(scans[j][1], dtype=float).reshape(-1, 2) if j >= 0 else np.zeros((0, 2))
            )
            lidar.set_data(pts[:, 0], pts[:, 1])
            j = _latest(plan_t, t)
            strip = (
                np.asarray(plans[j][1][0], dtype=float).reshape(-1, 2)
                if j >= 0 and plans[j][1]
                else np.zeros((0, 2))
            )
            plan.set_data(strip[:, 0], strip[:, 1])
            title.set_text(f"{path.parent.name}  t = {t:5.1f} s sim ({speedup:g}x)")
            writer.grab_frame()
            bar.update(1)
    bar.close()
    return out
