"""Run folders, the CSV logs, the summary and the final map file."""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np
import numpy.testing as npt
import pytest

from carexplore.app import outputs
from carexplore.errors import UserError


def _csv(path: Path) -> list[list[str]]:
    with open(path, newline="") as f:
        return list(csv.reader(f))


def test_make_run_dir_never_clobbers(tmp_path: Path) -> None:
    first = outputs.make_run_dir(tmp_path / "out", "maze", "approx-fsmi", 3)
    assert first == tmp_path / "out" / "maze_approx-fsmi_seed3" and first.is_dir()
    (first / "summary.json").write_text("old")
    second = outputs.make_run_dir(tmp_path / "out", "maze", "approx-fsmi", 3)
    third = outputs.make_run_dir(tmp_path / "out", "maze", "approx-fsmi", 3)
    assert second.name == "maze_approx-fsmi_seed3-2" and third.name == "maze_approx-fsmi_seed3-3"
    assert (first / "summary.json").read_text() == "old"
    other = outputs.make_run_dir(tmp_path / "out", "maze", "approx-fsmi", 4)
    assert other.name == "maze_approx-fsmi_seed4"
    spaced = outputs.make_run_dir(tmp_path / "out", "floor 1", "fsmi", np.int64(0))
    assert spaced.name == "floor 1_fsmi_seed0"  # scenario names are file stems


def test_make_run_dir_force_empties_the_old_run(tmp_path: Path) -> None:
    first = outputs.make_run_dir(tmp_path, "maze", "csqmi", 0)
    (first / "timing.csv").write_text("old")
    (first / "sub").mkdir()
    again = outputs.make_run_dir(tmp_path, "maze", "csqmi", 0, force=True)
    assert again == first and list(again.iterdir()) == []


@pytest.mark.parametrize(
    ("scenario", "method", "seed", "match"),
    [
        ("a/b", "fsmi", 0, "scenario"),
        ("..", "fsmi", 0, "scenario"),
        ("maze", "fs\\mi", 0, "method"),
        ("maze", "fsmi", 1.5, "seed"),
    ],
)
def test_make_run_dir_rejects_bad_names(
    tmp_path: Path, scenario: str, method: str, seed: object, match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        outputs.make_run_dir(tmp_path, scenario, method, seed)  # type: ignore[arg-type]


def test_timing_log_rows_means_and_flush(tmp_path: Path) -> None:
    path = tmp_path / "timing.csv"
    log = outputs.TimingLog(path)
    log.write(1.0, "fsmi", 10, 500, 0.002)
    log.write(2.0, "fsmi", 30, 1500, 0.010)
    log.write(2.0, "csqmi", 0, 0, 0.0)
    rows = _csv(path)  # read while the log is still open: every row is already flushed
    assert tuple(rows[0]) == outputs.TIMING_COLUMNS
    assert rows[1][:5] == ["1.0", "fsmi", "10", "500", "0.002"]
    npt.assert_allclose([float(rows[1][5]), float(rows[1][6])], [200.0, 4.0])
    assert math.isnan(float(rows[3][5])) and math.isnan(float(rows[3][6]))
    means = log.means()
    # Total seconds / total count (not the mean of the per-row rates: that would be 266.7).
    npt.assert_allclose(means["fsmi"], (1e6 * 0.012 / 40, 1e6 * 0.012 / 2000))
    assert all(math.isnan(v) for v in means["csqmi"])
    log.close()
    log.close()  # idempotent
    totals = outputs.read_timing(path)
    assert totals["fsmi"]["rows"] == 2 and totals["fsmi"]["locations"] == 40
    npt.assert_allclose(
        (totals["fsmi"]["us_per_location"], totals["fsmi"]["us_per_beam"]), means["fsmi"]
    )
    with pytest.raises(ValueError, match="closed"):
        log.write(3.0, "fsmi", 1, 1, 0.1)


def test_timing_log_rejects_negative_values(tmp_path: Path) -> None:
    with outputs.TimingLog(tmp_path / "timing.csv") as log:
        with pytest.raises(ValueError, match="locations"):
            log.write(0.0, "fsmi", -1, 10, 0.1)
        with pytest.raises(ValueError, match="seconds"):
            log.write(0.0, "fsmi", 1, 10, float("nan"))


def test_trajectory_log_rows_and_partial_last_line(tmp_path: Path) -> None:
    path = tmp_path / "trajectory.csv"
    log = outputs.TrajectoryLog(path)
    log.write(0.0, 1.0, 2.0, 0.5, 0.0, 100.0, 0.0, 0)
    log.write(0.05, np.float64(1.05), 2.0, 0.5, 0.05, 99.5, 0.01, np.int64(1))
    assert tuple(_csv(path)[0]) == outputs.TRAJECTORY_COLUMNS and len(_csv(path)) == 3
    log.close()
    with open(path, "a") as f:
        f.write("0.1,1.1,2.0")  # a run killed in the middle of a row
    tr = outputs.read_trajectory(path)
    npt.assert_allclose(tr["sim_time_s"], [0.0, 0.05])
    npt.assert_allclose(tr["x_m"], [1.0, 1.05])
    npt.assert_allclose(tr["entropy"], [100.0, 99.5])
    assert tr["collisions"].dtype == np.int64 and list(tr["collisions"]) == [0, 1]


def test_read_csv_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="trajectory.csv: file not found"):
        outputs.read_trajectory(tmp_path / "trajectory.csv")
    (tmp_path / "timing.csv").write_text("a,b\n1,2\n")
    with pytest.raises(UserError, match="timing.csv: expected the header"):
        outputs.read_timing(tmp_path / "timing.csv")
    (tmp_path / "t2.csv").write_text(",".join(outputs.TIMING_COLUMNS) + "\n1,fsmi,x,1,1,1,1,0,0\n")
    with pytest.raises(UserError, match="t2.csv: bad value in column locations"):
        outputs.read_timing(tmp_path / "t2.csv")


def test_write_summary_converts_numpy_and_is_atomic(tmp_path: Path) -> None:
    path = tmp_path / "summary.json"
    summary = {
        "entropy_final": np.float64(12.25),
        "collisions": np.int64(2),
        "ok": np.bool_(True),
        "pose": np.array([1.0, 2.0, 0.5]),
        "bounds": (0, 0, 4, 3),
        "mi_us_per_location": {"fsmi": np.float32(3.5)},
        "nan": float("nan"),
        "path": Path("out/run"),
    }
    outputs.write_summary(path, summary)
    doc = json.loads(path.read_text())  # plain JSON: a strict parser reads it
    assert doc == {
        "entropy_final": 12.25,
        "collisions": 2,
        "ok": True,
        "pose": [1.0, 2.0, 0.5],
        "bounds": [0, 0, 4, 3],
        "mi_us_per_location": {"fsmi": 3.5},
        "nan": None,
        "path": "out/run",
    }
    assert outputs.read_summary(path) == doc
    # A summary that cannot be written leaves the previous file whole and no temporary behind.
    with pytest.raises(ValueError, match="summary"):
        outputs.write_summary(path, {"bad": object()})
    assert outputs.read_summary(path) == doc
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_read_summary_errors(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="summary.json: file not found"):
        outputs.read_summary(tmp_path / "summary.json")
    (tmp_path / "summary.json").write_text("{not json")
    with pytest.raises(UserError, match="summary.json: not a readable JSON"):
        outputs.read_summary(tmp_path / "summary.json")
    (tmp_path / "summary.json").write_text("[1, 2]")
    with pytest.raises(UserError, match="expected a JSON object"):
        outputs.read_summary(tmp_path / "summary.json")


def test_map_round_trip_with_and_without_walls(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    prob = rng.random((5, 7))
    walls = rng.random((4, 2, 2))
    outputs.save_map(tmp_path / "final_map.npz", prob, (-1.5, 2.0), 0.05, walls=walls)
    m = outputs.load_map(tmp_path / "final_map.npz")
    npt.assert_array_equal(m["prob"], prob)
    npt.assert_array_equal(m["origin_xy_m"], [-1.5, 2.0])
    assert m["resolution_m"] == 0.05 and isinstance(m["resolution_m"], float)
    npt.assert_array_equal(m["walls"], walls)
    outputs.save_map(tmp_path / "bare.npz", prob, np.array([0.0, 0.0]), 0.1)
    assert outputs.load_map(tmp_path / "bare.npz")["walls"] is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bare.npz", "final_map.npz"]


def test_map_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="walls"):
        outputs.save_map(tmp_path / "m.npz", np.zeros((2, 2)), (0, 0), 0.1, walls=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="resolution_m"):
        outputs.save_map(tmp_path / "m.npz", np.zeros((2, 2)), (0, 0), 0.0)
    with pytest.raises(UserError, match="final_map.npz: file not found"):
        outputs.load_map(tmp_path / "final_map.npz")
    (tmp_path / "final_map.npz").write_bytes(b"garbage")
    with pytest.raises(UserError, match="final_map.npz: not a readable map"):
        outputs.load_map(tmp_path / "final_map.npz")
    np.savez(tmp_path / "partial.npz", prob=np.zeros((2, 2)))
    with pytest.raises(UserError, match="partial.npz: missing array"):
        outputs.load_map(tmp_path / "partial.npz")


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_every_file_gets_the_umask_mode(tmp_path: Path, umask: int) -> None:
    """The atomically written files (summary, map) get the same mode as the CSV logs: 0666
    less the umask, not mkstemp's 0600."""
    old = os.umask(umask)
    try:
        outputs.write_summary(tmp_path / "summary.json", {"a": 1})
        outputs.save_map(tmp_path / "final_map.npz", np.zeros((2, 3)), (0.0, 0.0), 0.5)
        with outputs.TimingLog(tmp_path / "timing.csv"):
            pass
    finally:
        os.umask(old)
    modes = {p.name: p.stat().st_mode & 0o777 for p in tmp_path.iterdir()}
    assert modes == dict.fromkeys(["summary.json", "final_map.npz", "timing.csv"], 0o666 & ~umask)


def test_simulated_times_are_written_without_float_noise(tmp_path: Path) -> None:
    t = 0.0
    for _ in range(3600):  # 180 s of 0.05 s steps, summed as the loop does
        t += 0.05
    assert t != 180.0  # the noise this guards against
    with outputs.TrajectoryLog(tmp_path / "trajectory.csv") as log:
        log.write(t, 0.0, 0.0, 0.0, 0.0, 1.0, 0.5, 0)
    with outputs.TimingLog(tmp_path / "timing.csv") as timing:
        timing.write(t, "fsmi", 1, 50, 0.001)
    for name in ("trajectory.csv", "timing.csv"):
        assert (tmp_path / name).read_text().splitlines()[1].startswith("180.0,"), name


def test_write_json_is_strict_and_provenance_is_complete(tmp_path: Path) -> None:
    from carexplore.sim.scenario import load_scenario

    doc = {"nan": math.nan, "inf": np.float64(np.inf), "prov": outputs.provenance(
        load_scenario("lab"))}
    outputs.write_json(tmp_path / "d.json", doc)

    def reject(name: str) -> None:
        raise ValueError(name)

    back = json.loads((tmp_path / "d.json").read_text(), parse_constant=reject)
    assert back["nan"] is None and back["inf"] is None
    prov = back["prov"]
    assert set(prov) == {"schema_version", "carexplore_version", "git_commit", "libraries",
                         "scenario"}
    assert set(prov["libraries"]) >= {"numpy", "numba", "ompl", "pymunk", "rerun-sdk"}
    sc = prov["scenario"]
    assert {"robot", "sensor", "map", "planner", "mi", "walls", "start_pose", "open_world"} <= set(
        sc
    )
    assert sc["sensor"]["fov_rad"] == pytest.approx(math.radians(230.0))
