"""The rerun recording, read back with rerun's own reader (rerun.chunk.RrdReader, rerun 0.41)."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import numpy.testing as npt
import pyarrow as pa
import pytest
import rerun.chunk as rc

from carexplore.app.recording import (
    Recorder,
    pad_strips,
    probability_image,
    read_maps,
    read_scalars,
)
from carexplore.config import RobotConfig

REPO = Path(__file__).resolve().parents[1]


def _rows(path: Path, entity: str) -> list[dict]:
    """Every row logged to `entity` as {column: python value}, static first, then by time."""
    rows = []
    for c in rc.RrdReader(path).stream().to_chunks():
        if c.entity_path != f"/{entity}":
            continue
        b = c.to_record_batch()
        cols = {n: b.column(n) for n in b.schema.names if n not in ("rerun.controls.RowId",)}
        if "sim_time" in cols:
            cols["sim_time"] = cols["sim_time"].cast(pa.int64())
        cols.pop("log_time", None)
        for i in range(b.num_rows):
            rows.append({"static": c.is_static, **{n: col[i].as_py() for n, col in cols.items()}})
    return sorted(rows, key=lambda r: (not r["static"], r.get("sim_time", -1)))


def _rerun_cli() -> str | None:
    exe = Path(sys.executable).with_name("rerun")
    return str(exe) if exe.exists() else shutil.which("rerun")


@pytest.fixture()
def rrd(tmp_path: Path) -> Path:
    return tmp_path / "run" / "recording.rrd"


def test_walls_are_static_segments_and_timeline_is_sim_time(rrd: Path) -> None:
    seg = np.array([[[0.0, 0.0], [4.0, 0.0]], [[4.0, 0.0], [4.0, 2.5]], [[-1.5, 3.0], [0.25, 3.0]]])
    with Recorder(rrd) as rec:
        rec.log_walls(seg)
        rec.log_metrics(1.5, entropy=2.0, explored=0.1)
    (walls,) = _rows(rrd, "world/walls")
    assert walls["static"]
    npt.assert_array_equal(np.array(walls["LineStrips2D:strips"]), seg)
    chunks = [
        c for c in rc.RrdReader(rrd).stream().to_chunks() if c.entity_path == "/metrics/entropy"
    ]
    assert chunks and all("sim_time" in c.timeline_names for c in chunks)


def test_car_pose_transform_and_body(rrd: Path) -> None:
    robot = RobotConfig()
    poses = np.array([[1.0, 2.0, 0.3], [1.5, 2.25, -2.0], [-3.0, 0.5, math.pi]])
    with Recorder(rrd) as rec:
        for k, pose in enumerate(poses):
            rec.log_car(0.05 * k, pose, robot)
    rows = _rows(rrd, "car")
    assert [r["sim_time"] for r in rows] == [0, 50_000_000, 100_000_000]  # [ns]
    for r, (x, y, yaw) in zip(rows, poses, strict=True):
        npt.assert_allclose(r["Transform3D:translation"], [[x, y, 0.0]], atol=1e-6)
        qx, qy, qz, qw = r["Transform3D:quaternion"][0]
        assert abs(qx) < 1e-7 and abs(qy) < 1e-7
        got = 2.0 * math.atan2(qz, qw)
        assert abs(math.remainder(got - yaw, 2.0 * math.pi)) < 1e-6
    (body,) = _rows(rrd, "car/body")  # logged once although log_car ran three times
    assert body["static"]
    # Car frame = rear axle: the box spans x in [-rear_overhang, length - rear_overhang].
    (cx, cy), (hx, hy) = body["Boxes2D:centers"][0], body["Boxes2D:half_sizes"][0]
    npt.assert_allclose(
        [cx - hx, cx + hx, cy - hy, cy + hy],
        [-robot.rear_overhang_m, robot.length_m - robot.rear_overhang_m, -0.15, 0.15],
        atol=1e-6,
    )


def test_ground_robot_body_is_a_disk(rrd: Path) -> None:
    robot = RobotConfig(kind="ground", radius_m=0.25)
    with Recorder(rrd) as rec:
        rec.log_car(0.0, np.zeros(3), robot)
    (body,) = _rows(rrd, "car/body")
    npt.assert_allclose(body["Ellipses2D:half_sizes"], [[0.25, 0.25]])


def test_scalar_series_values(rrd: Path) -> None:
    with Recorder(rrd) as rec:
        for k in range(5):
            rec.log_metrics(0.5 * k, entropy=100.0 - k, explored=0.1 * k)
        rec.log_timing(1.0, "approx-fsmi", 12.5)
        rec.log_timing(2.0, "approx-fsmi", 14.0)
        rec.log_timing(2.0, "csqmi", 99.0)
    t, h = read_scalars(rrd, "metrics/entropy")
    npt.assert_allclose(t, 0.5 * np.arange(5))
    npt.assert_allclose(h, 100.0 - np.arange(5))
    npt.assert_allclose(read_scalars(rrd, "metrics/explored")[1], 0.1 * np.arange(5))
    t, us = read_scalars(rrd, "timing/approx-fsmi")
    npt.assert_allclose(t, [1.0, 2.0])
    npt.assert_allclose(us, [12.5, 14.0])
    npt.assert_allclose(read_scalars(rrd, "timing/csqmi")[1], [99.0])


def test_tree_is_one_padded_batch(rrd: Path) -> None:
    rng = np.random.default_rng(7)
    strips = [rng.normal(size=(int(k), 2)) for k in rng.integers(1, 9, size=1000)]
    with Recorder(rrd) as rec:
        rec.log_tree(3.0, strips)
        rec.log_tree(4.0, [])  # an empty tree clears the entity
    rows = _rows(rrd, "plan/tree")
    assert [r["sim_time"] for r in rows] == [3_000_000_000, 4_000_000_000]
    logged = rows[0]["LineStrips2D:strips"]
    assert len(logged) == 1000
    k = max(len(s) for s in strips)
    for s, got in zip(strips, logged, strict=True):
        got = np.array(got)
        assert got.shape == (k, 2)
        npt.assert_allclose(got[: len(s)], s, rtol=1e-6, atol=1e-6)  # float32 in the file
        npt.assert_allclose(got[len(s) :], np.repeat(s[-1:], k - len(s), 0), rtol=1e-6, atol=1e-6)
    assert rows[1]["LineStrips2D:strips"] == []


def test_pad_strips_matches_a_loop() -> None:
    rng = np.random.default_rng(3)
    strips = [rng.random((int(k), 2)) for k in (2, 5, 0, 1, 3)]
    got = pad_strips(strips)
    kept = [s for s in strips if len(s)]
    want = np.zeros((len(kept), 5, 2))
    for i, s in enumerate(kept):
        for j in range(5):
            want[i, j] = s[min(j, len(s) - 1)]
    npt.assert_array_equal(got, want)
    arr = rng.random((4, 3, 2))
    assert pad_strips(arr) is not None and np.array_equal(pad_strips(arr), arr)
    assert pad_strips([]).shape == (0, 2, 2)
    with pytest.raises(ValueError, match="strips"):
        pad_strips([np.zeros((3, 3))])


def test_map_image_and_world_placement(rrd: Path) -> None:
    prob = np.full((3, 4), 0.5)
    prob[0, 0] = 0.0  # cell (iy=0, ix=0): x in [-1, -0.95), y in [-2, -1.95)
    prob[2, 3] = 1.0
    prob[1, 2] = 0.2
    origin, res = (-1.0, -2.0), 0.05
    with Recorder(rrd) as rec:
        rec.log_map(0.0, prob, origin, res)
        rec.log_map(2.0, np.zeros((3, 4)), origin, res)
    (row, _) = _rows(rrd, "map")
    img = np.array(row["Image:buffer"][0], dtype=np.uint8).reshape(3, 4)
    assert row["Image:format"][0]["width"] == 4 and row["Image:format"][0]["height"] == 3
    assert img[0, 0] == 255 and img[2, 3] == 0 and img[0, 1] == 128  # free white, unknown grey
    npt.assert_array_equal(img, probability_image(prob))
    npt.assert_allclose(row["Transform3D:translation"], [[-1.0, -2.0, 0.0]])
    npt.assert_allclose(row["Transform3D:scale"], [[res, res, 1.0]], rtol=1e-6)
    assert row["origin_xy_m"] == [-1.0, -2.0] and row["resolution_m"] == [0.05]
    maps = read_maps(rrd)
    assert [m[0] for m in maps] == [0.0, 2.0]
    t, p, o, r = maps[0]
    npt.assert_allclose(p, prob, atol=0.5 / 255 + 1e-12)
    npt.assert_array_equal(o, origin)
    assert r == res
    npt.assert_allclose(maps[1][1], 0.0)


def test_lidar_path_and_scores(rrd: Path) -> None:
    pts = np.array([[0.5, 1.0], [2.0, -1.0], [3.0, 3.0]])
    poses = np.array([[0.0, 0.0, 0.0], [0.5, 0.25, 0.1], [1.0, 0.5, 0.2]])
    with Recorder(rrd) as rec:
        rec.log_lidar(1.0, pts)
        rec.log_path(1.0, poses)
        rec.log_scores(1.0, pts, np.array([0.0, 1.0, 2.0]))
    npt.assert_allclose(_rows(rrd, "lidar")[0]["Points2D:positions"], pts)
    npt.assert_allclose(_rows(rrd, "plan/path")[0]["LineStrips2D:strips"], [poses[:, :2]])
    (scores,) = _rows(rrd, "plan/scores")
    npt.assert_allclose(scores["Points2D:positions"], pts)
    assert len(set(scores["Points2D:colors"])) == 3  # distinct colours for distinct scores


def test_closed_midway_is_a_valid_file(rrd: Path) -> None:
    with pytest.raises(RuntimeError, match="boom"):
        with Recorder(rrd) as rec:
            rec.log_walls(np.zeros((1, 2, 2)))
            rec.log_metrics(0.0, entropy=5.0, explored=0.0)
            raise RuntimeError("boom")
    rec.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        rec.log_metrics(1.0, entropy=4.0, explored=0.1)
    npt.assert_allclose(read_scalars(rrd, "metrics/entropy")[1], [5.0])
    assert len(rc.RrdReader(rrd).blueprints()) == 1  # the default layout travels with the file
    cli = _rerun_cli()
    if cli is None:
        pytest.skip("no `rerun` CLI next to the interpreter or on PATH")
    out = subprocess.run([cli, "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_unclosed_and_killed_runs_leave_readable_files(tmp_path: Path) -> None:
    script = textwrap.dedent(
        """
        import os, sys
        import numpy as np
        from carexplore.app.recording import Recorder
        rec = Recorder(sys.argv[1])
        rec.log_walls(np.zeros((1, 2, 2)))
        rec.log_metrics(1.0, entropy=3.0, explored=0.5)
        if sys.argv[2] == "kill":
            rec._rec.flush()
            os._exit(3)  # no close, no finalizer: the file has no footer
        """
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    for mode in ("exit", "kill"):
        path = tmp_path / f"{mode}.rrd"
        subprocess.run([sys.executable, "-c", script, str(path), mode], env=env, check=False)
        if mode == "kill":  # rerun reads a footer-less file by a whole-file scan, with a warning
            with pytest.warns(Warning, match="footer"):
                npt.assert_allclose(read_scalars(path, "metrics/entropy")[1], [3.0])
        else:
            npt.assert_allclose(read_scalars(path, "metrics/entropy")[1], [3.0])
    cli = _rerun_cli()
    if cli is None:
        pytest.skip("no `rerun` CLI next to the interpreter or on PATH")
    # Interpreter exit without close() still writes the footer (weakref.finalize).
    assert subprocess.run([cli, "rrd", "verify", str(tmp_path / "exit.rrd")]).returncode == 0


def test_two_recorders_do_not_mix(tmp_path: Path) -> None:
    a, b = Recorder(tmp_path / "a.rrd"), Recorder(tmp_path / "b.rrd")
    a.log_metrics(1.0, entropy=1.0, explored=0.0)
    b.log_metrics(1.0, entropy=2.0, explored=0.0)
    a.close()
    b.log_metrics(2.0, entropy=3.0, explored=0.0)
    b.close()
    npt.assert_allclose(read_scalars(tmp_path / "a.rrd", "metrics/entropy")[1], [1.0])
    npt.assert_allclose(read_scalars(tmp_path / "b.rrd", "metrics/entropy")[1], [2.0, 3.0])


def test_bad_input_raises_one_line_value_errors(rrd: Path) -> None:
    with Recorder(rrd) as rec:
        for call, match in [
            (lambda: rec.log_walls(np.zeros((3, 2))), "segments"),
            (lambda: rec.log_map(0.0, np.zeros(4), (0, 0), 0.05), "prob"),
            (lambda: rec.log_map(0.0, np.zeros((2, 2)), (0, 0, 0), 0.05), "origin_xy_m"),
            (lambda: rec.log_map(0.0, np.zeros((2, 2)), (0, 0), 0.0), "resolution_m"),
            (lambda: rec.log_lidar(0.0, np.zeros((4, 3))), "points_xy"),
            (lambda: rec.log_path(0.0, np.zeros(4)), "poses"),
            (lambda: rec.log_scores(0.0, np.zeros((3, 2)), np.zeros(2)), "score"),
            (lambda: rec.log_timing(0.0, "a/b", 1.0), "method"),
            (lambda: rec.log_car(0.0, np.zeros(3), RobotConfig(kind="boat")), "robot.kind"),
        ]:
            with pytest.raises(ValueError, match=match) as err:
                call()
            assert "\n" not in str(err.value)


def test_default_view_shows_plus_y_up_with_world_coordinates_kept(rrd: Path) -> None:
    from carexplore.app.recording import (
        DISPLAY_FRAME,
        ROOT_FRAME,
        read_display_transform,
        read_view_target_frames,
    )

    with Recorder(rrd) as rec:
        rec.log_lidar(0.5, np.array([[1.25, 2.0], [-0.5, 3.5]]))
    rot, child, parent = read_display_transform(rrd)
    # The root entity's frame hangs below the display frame the default map view renders in.
    assert (child, parent) == (ROOT_FRAME, DISPLAY_FRAME)
    assert read_view_target_frames(rrd) == [DISPLAY_FRAME]
    # A logged world point (x, y) is displayed at (x, -y): a 2D view draws +y down, so +y is up.
    (lidar,) = _rows(rrd, "lidar")
    pts = np.array(lidar["Points2D:positions"])
    npt.assert_array_equal(pts, [[1.25, 2.0], [-0.5, 3.5]])  # the data: world coordinates
    shown = (rot @ np.c_[pts, np.zeros(len(pts))].T).T
    npt.assert_allclose(shown[:, :2], pts * [1.0, -1.0], atol=1e-6)
    npt.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-6)  # a rotation, not a mirror
