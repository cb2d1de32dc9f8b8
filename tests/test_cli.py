"""`run.py` end to end in subprocesses: outputs, bad input (exit 2, one line), interruption."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from carexplore.app.outputs import read_timing, read_trajectory
from carexplore.app.recording import read_scalars

ROOT = Path(__file__).resolve().parent.parent
RUN = [sys.executable, str(ROOT / "run.py")]
SUMMARY_KEYS = {
    "scenario", "method", "seed", "sim_time_s", "wall_time_s", "path_length_m", "collisions",
    "replans", "entropy_initial", "entropy_final", "explored_fraction", "mi_us_per_location",
    "mi_us_per_beam", "status",
}


def _run(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([*RUN, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["nowhere"], "unknown scenario 'nowhere'"),
        (["lab", "--method", "fsmi2"], "unknown method 'fsmi2'"),
        (["lab", "--duration", "-3"], "--duration must be a positive"),
        (["lab", "--time-methods", "frontier"], "unknown method 'frontier'"),
        (["lab", "--seed", "x"], "invalid int value"),
        (["lab", "--trials", "0"], "--trials must be >= 1"),
        (["review"], "usage: python run.py review DIR"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, args, needle):
    r = _run(*args, "--out", str(tmp_path)) if args[0] != "review" else _run(*args)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert needle in lines[0]
    assert "Traceback" not in r.stderr
    assert not any(tmp_path.iterdir()), "nothing may be written on bad input"


def test_malformed_world_file_exits_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'name = "bad"\n[world]\nbounds_m = [0, 0, 5, 5]\nwalls = 3\n[start]\nx = 1\ny = 1\n'
    )
    r = _run(str(bad), "--out", str(tmp_path / "out"))
    assert r.returncode == 2
    assert "bad.toml" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_run_writes_its_files_and_review_reads_them(tmp_path):
    r = _run("lab", "--duration", "4", "--seed", "3", "--out", str(tmp_path), "--quiet",
             "--time-methods", "uniform-fsmi")
    assert r.returncode == 0, r.stderr
    run_dir = tmp_path / "lab_approx-fsmi_seed3"
    s = json.loads((run_dir / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(s)
    assert s["status"] == "completed" and s["collisions"] == 0
    assert set(s["mi_us_per_location"]) == {"approx-fsmi", "uniform-fsmi"}
    timing = read_timing(run_dir / "timing.csv")
    assert set(timing) == {"approx-fsmi", "uniform-fsmi"}
    assert timing["approx-fsmi"]["locations"] == timing["uniform-fsmi"]["locations"] > 0
    assert len(read_trajectory(run_dir / "trajectory.csv")["sim_time_s"]) > 10
    t, v = read_scalars(run_dir / "recording.rrd", "metrics/entropy")
    assert len(t) > 10 and v[-1] == pytest.approx(s["entropy_final"], rel=1e-6)
    # A second run with the same name gets a suffix; the first is untouched.
    r2 = _run("lab", "--duration", "1", "--seed", "3", "--out", str(tmp_path), "--quiet")
    assert r2.returncode == 0, r2.stderr
    assert (tmp_path / "lab_approx-fsmi_seed3-2" / "summary.json").exists()
    assert json.loads((run_dir / "summary.json").read_text()) == s
    rv = _run("review", str(run_dir))
    assert rv.returncode == 0, rv.stderr
    assert "approx-fsmi" in rv.stdout and (run_dir / "review.png").stat().st_size > 1000


@pytest.mark.skipif(os.cpu_count() is None, reason="needs a process pool")
def test_comparison_with_two_workers(tmp_path):
    r = _run("lab", "--method", "approx-fsmi,frontier", "--trials", "2", "--workers", "2",
             "--duration", "3", "--out", str(tmp_path), "--quiet", "--no-record", timeout=400)
    assert r.returncode == 0, r.stderr
    folder = tmp_path / "lab_comparison"
    doc = json.loads((folder / "comparison.json").read_text())
    assert set(doc["methods"]) == {"approx-fsmi", "frontier"}
    for m, e in doc["methods"].items():
        assert [t["seed"] for t in e["trials"]] == [0, 1], m
        assert set(e["path_length_m"]) == {"mean", "std"}
    assert "Trajectory length" in (folder / "comparison.md").read_text()
    for png in ("trajectory_length.png", "entropy.png", "final_maps.png"):
        assert (folder / png).stat().st_size > 1000


def test_time_methods_all_times_every_method_but_julian(tmp_path):
    r = _run("lab", "--duration", "1", "--out", str(tmp_path), "--quiet", "--no-record",
             "--time-methods", "all")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "lab_approx-fsmi_seed0" / "summary.json").read_text())
    assert set(s["mi_us_per_location"]) == {
        "approx-fsmi", "fsmi", "uniform-fsmi", "approx-csqmi", "csqmi"
    }
