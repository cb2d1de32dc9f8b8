"""Comparison plumbing: trial specs, aggregation (coverage, timings, stop reasons), the
equal-coverage path-length ratios and their bootstrap intervals, the markdown tables, strict
JSON, the folder suffix rule and partial comparisons. The real Ray path is tests/test_ray.py;
only a missing Ray installation is simulated here (a stand-in `ray` module)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from carexplore.app import cluster, comparison, outputs
from carexplore.app.figures import final_maps_figure
from carexplore.app.pool import TaskResults
from carexplore.errors import UserError


def _summary(method, seed, length, us=None, **extra):
    return {
        "scenario": "lab",
        "method": method,
        "seed": seed,
        "status": "completed",
        "stop_reason": "time budget reached",
        "path_length_m": length,
        "sim_time_s": 10.0 * seed,
        "explored_fraction": 0.5,
        "collisions": 0,
        "wall_time_s": 1.0,
        "mi_us_per_beam": {} if us is None else {method: us},
        "mi_us_per_location": {} if us is None else {method: 50 * us},
        "t90_s": None,
        "d90_m": None,
        "t95_s": None,
        "d95_m": None,
        **extra,
    }


def test_trial_specs_use_the_same_seeds_for_every_method(tmp_path):
    specs = comparison.trial_specs("lab", ["approx-fsmi", "frontier"], 3, 10, str(tmp_path))
    assert [(s.method, s.seed) for s in specs] == [
        ("approx-fsmi", 10),
        ("approx-fsmi", 11),
        ("approx-fsmi", 12),
        ("frontier", 10),
        ("frontier", 11),
        ("frontier", 12),
    ]
    with pytest.raises(UserError, match="--trials"):
        comparison.trial_specs("lab", ["fsmi"], 0, 0, str(tmp_path))


def test_aggregate_mean_and_sample_std():
    runs = [
        _summary("fsmi", 0, 10.0, 1.0),
        _summary("fsmi", 1, 14.0, 3.0),
        _summary("frontier", 0, 20.0),
        _summary("frontier", 1, 20.0),
    ]
    doc = comparison.aggregate(runs, ["fsmi", "frontier"])
    f = doc["methods"]["fsmi"]
    assert f["path_length_m"] == {"mean": 12.0, "std": pytest.approx(np.std([10, 14], ddof=1))}
    assert f["mi_us_per_beam"]["mean"] == 2.0
    assert "mi_only_us_per_beam" not in f  # not measured: not invented
    assert doc["methods"]["frontier"]["path_length_m"] == {"mean": 20.0, "std": 0.0}
    assert doc["methods"]["frontier"]["mi_us_per_beam"] == {"mean": None, "std": None}
    assert f["stop_reasons"] == {"time budget reached": 2}
    md = comparison.markdown(doc, "lab")
    assert "| fsmi | 2 | 12.00 ± 2.83 |" in md
    # Every run ended on the time budget: the path lengths are not compared, no paper line.
    assert doc["relative"]["measure"] is None
    assert "shorter" not in md.split("## MI evaluation")[0].replace("16% shorter", "")
    assert "did not stop at the entropy threshold (time budget reached: 4)" in md
    assert "Not compared" in md


def test_markdown_says_why_runs_ended_and_when_no_mi_method_ran():
    """The note names the stop reasons it counts (it said "most on the time budget" for runs
    that had all stopped as explored); a frontier-only comparison says it has nothing to set
    beside frontier instead of an empty ratio table."""
    runs = [_summary("frontier", k, 20.0) for k in range(2)]
    for r in runs:
        r["stop_reason"] = "explored"
    md = comparison.markdown(comparison.aggregate(runs, ["frontier"]), "lab")
    assert "did not stop at the entropy threshold (explored: 2)" in md
    assert "(no MI method in this comparison to set beside frontier)" in md
    assert "| method | / frontier |" not in md


def test_coverage_stats_count_only_the_trials_that_reached():
    runs = [
        _summary("fsmi", 0, 5.0, t90_s=30.0, d90_m=6.0, t95_s=None, d95_m=None),
        _summary("fsmi", 1, 5.0, t90_s=50.0, d90_m=8.0, t95_s=70.0, d95_m=9.0),
        _summary("fsmi", 2, 5.0),
    ]
    e = comparison.aggregate(runs, ["fsmi"])["methods"]["fsmi"]
    assert e["t90_s"] == {
        "mean": 40.0,
        "std": pytest.approx(np.std([30, 50], ddof=1)),
        "reached": 2,
    }
    assert e["t95_s"] == {"mean": 70.0, "std": 0.0, "reached": 1}
    none = comparison.aggregate([_summary("fsmi", 0, 1.0)], ["fsmi"])["methods"]["fsmi"]
    assert none["d95_m"] == {"mean": None, "std": None, "reached": 0}


def test_coverage_from_trajectory_when_the_summary_lacks_it(tmp_path):
    run = outputs.make_run_dir(tmp_path, "lab", "fsmi", 0)
    with outputs.TrajectoryLog(run / "trajectory.csv") as log:
        for k, f in enumerate([0.2, 0.5, 0.89, 0.9, 0.94, 0.96]):
            log.write(1.0 * k, 0, 0, 0, 2.0 * k, 100 - k, f, 0)
    s = _summary("fsmi", 0, 10.0, run_dir=str(run))
    for k in ("t90_s", "d90_m", "t95_s", "d95_m"):
        del s[k]
    assert comparison.trial_coverage(s) == {"t90_s": 3.0, "d90_m": 6.0, "t95_s": 5.0, "d95_m": 10.0}


def test_bootstrap_ratio_interval():
    a, b = [8.0, 8.5, 7.5, 8.2, 7.8], [10.0, 10.5, 9.5, 10.2, 9.8]
    r = comparison.bootstrap_ratio(a, b)
    assert r["ratio"] == pytest.approx(np.mean(a) / np.mean(b))
    lo, hi = r["ci95"]
    assert lo < r["ratio"] < hi < 1.0  # clearly shorter: the interval excludes 1
    assert comparison.bootstrap_ratio(a, b) == r  # fixed seed: reproducible
    same = comparison.bootstrap_ratio(b, b)
    assert same["ci95"][0] < 1.0 < same["ci95"][1]
    assert comparison.bootstrap_ratio([1.0], b) is None  # one trial carries no interval


def _entropy_stopped(method, seed, length):
    return _summary(method, seed, length, stop_reason=comparison.ENTROPY_STOP)


def test_paths_compared_at_the_entropy_threshold_with_a_verdict():
    runs = [_entropy_stopped("approx-fsmi", i, v) for i, v in enumerate([7.9, 8.1, 8.0, 7.7])]
    runs += [_entropy_stopped("uniform-fsmi", i, v) for i, v in enumerate([9.6, 9.9, 9.7, 9.8])]
    runs += [_entropy_stopped("frontier", i, v) for i, v in enumerate([10.1, 9.9, 10.0, 10.2])]
    doc = comparison.aggregate(runs, ["approx-fsmi", "uniform-fsmi", "frontier"])
    rel = doc["relative"]
    assert rel["measure"] == "path_length_m"
    fs, uni = rel["vs_frontier"]["approx-fsmi"], rel["vs_frontier"]["uniform-fsmi"]
    assert fs["paper_holds"] and fs["separated"]  # ~0.79x, interval below 1
    assert not uni["paper_holds"]  # ~0.97x
    assert rel["pairs"]["approx-fsmi / uniform-fsmi"]["separated"]
    md = comparison.markdown(doc, "lab")
    assert "holds for 1 of 2 MI methods" in md
    assert f"| approx-fsmi | {31.7 / 40.2:.3f}× [95% CI" in md


def test_paths_compared_at_95_percent_coverage_when_runs_hit_the_budget():
    runs = [_summary("fsmi", i, 30.0, t95_s=50.0, d95_m=d) for i, d in enumerate([8.0, 8.4])]
    runs += [_summary("frontier", i, 20.0, t95_s=90.0, d95_m=d) for i, d in enumerate([10, 11])]
    rel = comparison.aggregate(runs, ["fsmi", "frontier"])["relative"]
    assert rel["measure"] == "d95_m"
    assert rel["vs_frontier"]["fsmi"]["ratio"] == pytest.approx(8.2 / 10.5)


def test_timing_table_labels_pipeline_and_mi_only():
    runs = [
        _summary("approx-fsmi", 0, 1.0, 20.0, mi_only_us_per_beam={"approx-fsmi": 6.0}),
        _summary("approx-fsmi", 1, 1.0, 22.0, mi_only_us_per_beam={"approx-fsmi": 7.0}),
    ]
    doc = comparison.aggregate(runs, ["approx-fsmi"])
    assert doc["methods"]["approx-fsmi"]["mi_only_us_per_beam"]["mean"] == 6.5
    md = comparison.markdown(doc, "lab")
    row = next(ln for ln in md.splitlines() if ln.startswith("| approx-fsmi | 6.50"))
    # MI-only beside the paper's per-beam figure, pipeline per location beside the paper's.
    assert row.split(" | ")[1:3] == ["6.50 ± 0.71", "8.3"]
    assert "1050.0 ± 70.7 | 148.7" in row
    assert "counted twice" in md


def test_output_folder_never_replaces_a_comparison(tmp_path):
    a = comparison.output_folder(tmp_path, "lab_comparison", force=False)
    (a / "comparison.json").write_text("{}")
    b = comparison.output_folder(tmp_path, "lab_comparison", force=False)
    assert (a.name, b.name) == ("lab_comparison", "lab_comparison-2")
    c = comparison.output_folder(tmp_path, "lab_comparison", force=True)
    assert c == a and not (a / "comparison.json").exists()


def _strict(text):
    def bad(name):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=bad)


def test_partial_comparison_lists_missing_trials_in_strict_json(tmp_path, monkeypatch):
    specs = comparison.trial_specs("lab", ["approx-fsmi", "frontier"], 2, 0, str(tmp_path))

    def fake_run_local(specs, workers, progress=None):
        done = [_summary(s.method, s.seed, 3.0, run_dir=str(tmp_path / "none")) for s in specs[:3]]
        return TaskResults(done, [specs[3]], "SIGTERM")

    monkeypatch.setattr(comparison, "run_local", fake_run_local)
    out = comparison.run_comparison("lab", ["approx-fsmi", "frontier"], 2, 0, str(tmp_path))
    assert out.status == "partial" and out.interrupted == "SIGTERM"
    doc = _strict((out.folder / "comparison.json").read_text())
    assert doc["status"] == "partial"
    assert [(m["method"], m["seed"]) for m in doc["missing"]] == [(specs[3].method, 1)]
    assert doc["provenance"]["scenario"]["name"] == "lab"
    assert doc["methods"]["frontier"]["mi_us_per_beam"] == {"mean": None, "std": None}
    assert "**Partial**" in (out.folder / "comparison.md").read_text()
    for png in ("coverage.png", "trajectory_length.png", "final_maps.png", "entropy.png"):
        assert (out.folder / png).stat().st_size > 1000


def test_final_maps_axes_are_in_metres():
    fig = final_maps_figure(
        {"fsmi": {"trials": []}, "frontier": {"trials": []}}, ["fsmi", "frontier"]
    )
    for ax in fig.axes:
        assert (ax.get_xlabel(), ax.get_ylabel()) == ("x [m]", "y [m]")


def test_missing_ray_is_a_user_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(UserError, match="--extra cluster"):
        cluster.run_on_ray([], "auto", None)


def test_packed_trial_is_written_by_the_driver_with_the_suffix_rule(tmp_path):
    packed = {
        "summary": {"scenario": "lab", "method": "fsmi", "seed": 2, "status": "completed"},
        "files": {"trajectory.csv": b"a,b\n"},
    }
    first = cluster.unpack(packed, str(tmp_path))
    second = cluster.unpack(packed, str(tmp_path))
    assert Path(first["run_dir"]).name == "lab_fsmi_seed2"
    assert Path(second["run_dir"]).name == "lab_fsmi_seed2-2"
    assert (
        json.loads(Path(second["run_dir"], "summary.json").read_text())["run_dir"]
        == second["run_dir"]
    )
    with pytest.raises(ValueError, match="bad file name"):
        cluster.unpack({**packed, "files": {"../x": b""}}, str(tmp_path))


def test_coverage_band_mean_and_std_across_trials():
    from carexplore.app.figures import band

    a = (np.array([0.0, 10.0]), np.array([0.0, 1.0]))  # reaches 1.0 at x = 10
    b = (np.array([0.0, 5.0]), np.array([0.0, 0.25]))  # stopped at x = 5 with 0.25
    axis, mean, std, count = band([a, b], hold_last=True)
    assert axis[0] == 0.0 and axis[-1] == 10.0
    i = int(np.argmin(abs(axis - 5.0)))
    ya, yb = axis[i] / 10.0, min(axis[i], 5.0) * 0.05
    assert mean[i] == pytest.approx((ya + yb) / 2)
    assert std[i] == pytest.approx(np.std([ya, yb], ddof=1))
    assert mean[-1] == pytest.approx((1.0 + 0.25) / 2) and count[-1] == 2  # b keeps 0.25
    _, m2, _, c2 = band([a, b], hold_last=False)
    assert c2[-1] == 1 and m2[-1] == pytest.approx(1.0)
