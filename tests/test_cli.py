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
        (["lab", "--method", "fsmi,approx-fsmi,fsmi"], "--method names fsmi twice"),
        (["lab", "--workers", "2"], "--workers 2 on a single run does nothing"),
        (["lab", "--method", "fsmi,frontier", "--workers", "2"], "runs without --trials"),
        (["lab", "--set", "planner.node_limit=1"], "planner.node_limit: 1 must be >= 2"),
        (["lab,corridor", "--set", "mi.nope=1"], "mi.nope: unknown key"),
        (["lab", "--trials", "2", "--set", "planner.plan_ahead"], "expected SECTION.KEY=VALUE"),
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


def _strict_json(path: Path):
    """json.loads that rejects NaN / Infinity, as JavaScript's JSON.parse and jq do."""

    def reject(name):
        raise ValueError(f"{path}: {name} is not JSON")

    return json.loads(path.read_text(), parse_constant=reject)


def _same_modes(folder: Path) -> None:
    """Every file written has the mode a plain open() gives under the current umask."""
    umask = os.umask(0)
    os.umask(umask)
    for p in folder.rglob("*"):
        if p.is_file():
            assert p.stat().st_mode & 0o777 == 0o666 & ~umask, p


def test_a_world_outside_its_walls_exits_2(tmp_path):
    room = tmp_path / "room.toml"
    room.write_text("[world]\nbounds_m = [-0.5, -0.5, 4, 4]\n[[world.walls]]\npolyline = [[0, 0], "
                    "[8, 0], [8, 4], [0, 4], [0, 0]]\n[start]\nx = 1\ny = 1\n")
    r = _run(str(room), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "world.walls[0]" in r.stderr and not (tmp_path / "out").exists()


def test_review_help_gives_help():
    r = _run("review", "--help")
    assert r.returncode == 0 and "usage: run.py review" in r.stdout and "DIR" in r.stdout


def test_spawn_without_a_display_is_one_line_and_the_recording_is_written(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = subprocess.run([*RUN, "lab", "--duration", "0.5", "--spawn", "--quiet", "--out",
                        str(tmp_path)], capture_output=True, text=True, timeout=240, cwd=ROOT,
                       env=env)
    assert r.returncode == 0, r.stderr
    rrd = tmp_path / "lab_approx-fsmi_seed0" / "recording.rrd"
    assert r.stderr.strip() == f"run.py: --spawn needs a display; the recording is still " \
        f"written to {rrd}"
    assert rrd.stat().st_size > 0


def test_off_a_terminal_progress_is_a_line_per_tenth(tmp_path):
    r = _run("lab", "--duration", "2", "--out", str(tmp_path), "--no-record")
    assert r.returncode == 0, r.stderr
    progress = [ln for ln in r.stdout.splitlines() if ln.startswith("lab approx-fsmi:")]
    s = json.loads((tmp_path / "lab_approx-fsmi_seed0" / "summary.json").read_text())
    # One line per 10% of the run, plus one per 30 s of wall time at most.
    assert 10 <= len(progress) <= 10 + int(s["wall_time_s"] // 30) + 1, r.stdout
    assert progress[-1].startswith("lab approx-fsmi: 100%")
    assert "\r" not in r.stdout + r.stderr and "completed" in r.stdout


def test_run_writes_its_files_and_review_reads_them(tmp_path):
    r = _run("lab", "--duration", "4", "--seed", "3", "--out", str(tmp_path), "--quiet",
             "--time-methods", "uniform-fsmi")
    assert r.returncode == 0, r.stderr
    run_dir = tmp_path / "lab_approx-fsmi_seed3"
    s = _strict_json(run_dir / "summary.json")
    assert SUMMARY_KEYS <= set(s)
    prov = s["provenance"]
    assert prov["schema_version"] >= 2 and prov["libraries"]["numpy"]
    assert prov["scenario"]["planner"]["node_limit"] == 200  # the resolved scenario
    assert prov["scenario"]["duration_s"] == 180.0 and s["duration_s"] == 4.0
    _same_modes(tmp_path)
    # Simulated times are exact multiples of the 0.05 s step as written.
    for t in [*read_trajectory(run_dir / "trajectory.csv")["sim_time_s"],
              *(float(line.split(",")[0]) for line in
                (run_dir / "timing.csv").read_text().splitlines()[1:])]:
        assert t == round(round(t / 0.05) * 0.05, 6), t
    assert s["status"] == "completed" and s["collisions"] == 0
    # Each RRT* iteration adds at most one vertex to the root.
    assert s["trees"] >= 1 and s["tree_growth_s"] > 0
    assert 1 <= s["tree_vertices_mean"] <= 200
    assert s["tree_iterations_mean"] >= s["tree_vertices_mean"] - 1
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
    for p in tmp_path.rglob("*.json"):  # every JSON a comparison writes parses strictly
        _strict_json(p)
    _same_modes(tmp_path)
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


def test_settings_reach_a_run_and_a_comparison(tmp_path):
    """`--set`: a single run's summary and a --trials comparison (its runs and its own
    provenance) carry the settings; the file's other values stay."""
    r = _run("lab", "--duration", "0.5", "--no-record", "--quiet", "--out", str(tmp_path / "one"),
             "--set", "planner.node_limit=30", "--set", "robot.max_steer_deg=15")
    assert r.returncode == 0, r.stderr
    (run,) = (tmp_path / "one").iterdir()
    sc = json.loads((run / "summary.json").read_text())["provenance"]["scenario"]
    assert sc["planner"]["node_limit"] == 30 and sc["planner"]["range_m"] == 1.5
    assert abs(sc["robot"]["max_steer_rad"] - 0.2617993877991494) < 1e-12
    r = _run("lab", "--method", "frontier", "--trials", "1", "--duration", "0.5", "--no-record",
             "--quiet", "--out", str(tmp_path / "cmp"), "--set", "planner.node_limit=30")
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "cmp" / "lab_comparison" / "comparison.json").read_text())
    assert doc["provenance"]["scenario"]["planner"]["node_limit"] == 30
    runs = [p for p in (tmp_path / "cmp").iterdir() if p.name != "lab_comparison"]
    assert runs
    for p in runs:
        s = json.loads((p / "summary.json").read_text())
        assert s["provenance"]["scenario"]["planner"]["node_limit"] == 30
