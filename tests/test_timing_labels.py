"""What the scoring timings measure (issue 10 §2, issue 13): the pipeline vs the MI stage alone,
in the summary and timing.csv; the warm-up leaves no compilation for the first timed replan; a
slow method warns with a cost measured on the first tree; one beam-angle rule."""

from __future__ import annotations

import csv
import dataclasses
import math
import warnings

import numpy as np
import pytest

from carexplore.app import outputs
from carexplore.explore.loop import Explorer
from carexplore.mapping.raycast import beam_angles
from carexplore.plan import pathscore, scoring
from carexplore.sim.lidar import beam_angles as lidar_beam_angles
from carexplore.sim.scenario import load_scenario


def _short_lab(node_limit: int = 40):
    sc = load_scenario("lab")
    return dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, node_limit=node_limit))


def test_summary_and_timing_csv_carry_both_quantities(tmp_path):
    log = outputs.TimingLog(tmp_path / "timing.csv")
    ex = Explorer(_short_lab(), "approx-fsmi", 1, duration_s=3.0, timing_log=log)
    while not ex.done:
        ex.step()
    log.close()
    s = ex.summary()
    pipeline = s["mi_us_per_beam"]["approx-fsmi"]
    alone = s["mi_only_us_per_beam"]["approx-fsmi"]
    assert pipeline > 0 and alone > 0
    with open(tmp_path / "timing.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == outputs.TIMING_COLUMNS
    assert list(outputs.TIMING_COLUMNS[-2:]) == ["mi_seconds", "mi_beams"]
    for r in rows:
        # the MI stage is part of the pipeline; it evaluates the counted beams only
        assert 0.0 < float(r["mi_seconds"]) <= float(r["seconds"])
        assert 0 < int(r["mi_beams"]) <= int(r["beams"])
    tot = outputs.read_timing(tmp_path / "timing.csv")["approx-fsmi"]
    assert tot["mi_only_us_per_beam"] == pytest.approx(alone, rel=1e-9)
    assert tot["us_per_beam"] == pytest.approx(pipeline, rel=1e-9)


def test_timing_files_from_before_the_mi_columns_still_read(tmp_path):
    path = tmp_path / "timing.csv"
    path.write_text(",".join(outputs.TIMING_COLUMNS[:7]) + "\n1.0,fsmi,10,500,0.002,200,4\n")
    t = outputs.read_timing(path)["fsmi"]
    assert t["locations"] == 10 and math.isnan(t["mi_only_us_per_beam"])


def test_the_warm_up_compiles_what_the_first_real_tree_needs():
    """The planner's trees hold read-only arrays, the warm-up's tree writable ones; the scorer
    passes both read-only, so the first real replan adds no kernel specialisation."""
    ex = Explorer(_short_lab(), "approx-fsmi", 2, duration_s=1.0)
    ex.start()
    kernels = (pathscore._walk_kernel, pathscore._mi_kernel, pathscore._sum_paths)
    before = [len(k.signatures) for k in kernels]
    g = ex.grid
    tree = ex.planner.grow(g.free_mask(), g.origin_xy_m, g.resolution_m, ex.world.pose, seed=3)
    assert not tree.child_start.flags.writeable  # what the real trees look like
    pathscore.score_paths(tree, g.probabilities(), g.origin_xy_m, g.resolution_m, ex.scenario,
                          "approx-fsmi")  # fmt: skip
    assert [len(k.signatures) for k in kernels] == before


def test_check_tree_hands_out_read_only_views():
    sc = _short_lab()
    ex = Explorer(sc, "approx-fsmi", 2, duration_s=1.0)
    from carexplore.plan.tree import StarTree

    pose = ex.world.pose.copy()
    tree = StarTree.build(pose, pose[None, :], np.ones(1))
    arrays = scoring.check_tree(tree)[:4]
    assert all(not a.flags.writeable for a in arrays)


def test_julian_warns_with_a_cost_measured_on_the_first_tree():
    ex = Explorer(_short_lab(node_limit=3), "julian", 0, duration_s=0.2)
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        while ex.replans < 2 and not ex.done:
            ex.step()
    slow = [str(w.message) for w in got if "per replan" in str(w.message)]
    assert len(slow) == 1  # the first tree only
    assert slow[0].startswith("julian: about ") and " locations x " in slow[0]


def test_estimate_scales_the_timed_beams_to_the_counted_ones():
    ex = Explorer(_short_lab(), "approx-fsmi", 2, duration_s=1.0)
    ex.start()
    g = ex.grid
    tree = ex.planner.grow(g.free_mask(), g.origin_xy_m, g.resolution_m, ex.world.pose, seed=3)
    args = (tree, g.probabilities(), g.origin_xy_m, g.resolution_m, ex.scenario, "approx-fsmi")
    est = pathscore.estimate(*args, sample_beams=5)
    full = pathscore.score_paths(*args)
    assert est.counted == full.mi_beams and est.sampled == 5
    assert est.locations == full.locations and est.seconds > 0.0


@pytest.mark.parametrize("fov", [math.radians(230), 2 * math.pi])
def test_one_beam_looks_straight_ahead(fov):
    """One rule for the lidar and the scored beams; a single beam is centred on the heading
    (not at -pi, behind the sensor, as the full-circle spacing alone would put it)."""
    assert beam_angles(fov, 1).tolist() == [0.0]
    from carexplore.config import SensorConfig

    cfg = SensorConfig(fov_rad=fov, n_beams=1)
    assert lidar_beam_angles(cfg).tolist() == [0.0]
    _, _, yaw, rel = scoring.sensor_poses(np.zeros((1, 3)), (0.0, 0.0, 0.0), fov, 1)
    assert rel.tolist() == [0.0]


def test_beam_angles_are_the_lidars_and_the_scorers():
    for fov, n in ((math.radians(230), 50), (2 * math.pi, 4), (math.pi, 3)):
        a = beam_angles(fov, n)
        _, _, _, rel = scoring.sensor_poses(np.zeros((1, 3)), (0.0, 0.0, 0.0), fov, n)
        np.testing.assert_array_equal(a, rel)
        if fov < 2 * math.pi:
            assert a[0] == -fov / 2 and a[-1] == fov / 2
        else:  # a full circle: n steps of 2 pi / n from -pi, the end point not repeated
            np.testing.assert_allclose(np.diff(a), 2 * math.pi / n)
            assert a[0] == -math.pi
    with pytest.raises(ValueError, match="n_beams"):
        beam_angles(1.0, 0)
