"""`python -m carexplore.bench worlds`: the area budget, the table, the registration (the runs
themselves are a benchmark, not a test)."""

from __future__ import annotations

import subprocess
import sys

from carexplore.bench import SUBCOMMANDS
from carexplore.bench.worlds import budget_s, reachable_area_m2, table
from carexplore.sim.scenario import load_scenario
from carexplore.sim.world import World


def test_budget_is_fixed_by_reachable_area():
    assert budget_s(10.0) == 180.0
    assert budget_s(400.0) == 0.7 * 400.0
    sc = load_scenario("lab")
    truth = World(sc).truth_free_mask(sc.bounds_m, sc.map.resolution_m)
    # Free cells 4-connected to the start: the lab room less its boxes and partition.
    assert reachable_area_m2("lab") == truth.sum() * 0.05**2
    assert 40.0 < reachable_area_m2("lab") < 7.8 * 6.6


def test_table_shows_missing_levels_as_dashes():
    row = dict(
        world="w",
        method="m",
        seed=0,
        budget_s=180.0,
        explored=0.931,
        t90_s=12.0,
        d90_m=3.25,
        t95_s=None,
        d95_m=None,
        path_m=5.0,
        collisions=0,
        recoveries=2,
        path_aborts=1,
        stop_reason="time budget reached",
        wall_s=7.0,
    )
    text = table([row])
    assert "| 93.1% | 12.0 / 3.2 | — / — | 0 | 2 | 1 | time budget reached |" in text
    assert len(text.splitlines()) == 3  # header, rule, one row


def test_worlds_is_a_registered_subcommand():
    assert "worlds" in SUBCOMMANDS
    out = subprocess.run(
        [sys.executable, "-m", "carexplore.bench", "worlds", "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "--seeds" in out and "--workers" in out


def test_a_bad_setting_stops_the_bench_before_any_file(tmp_path):
    out = tmp_path / "bench"
    r = subprocess.run(
        [sys.executable, "-m", "carexplore.bench", "worlds", "--worlds", "lab",
         "--set", "planner.goal_route_scans=-1", "--out", str(out)],
        capture_output=True, text=True,
    )
    assert r.returncode == 2 and not out.exists()
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "planner.goal_route_scans" in lines[0]
    assert "Traceback" not in r.stderr


def test_settings_reach_the_run_and_its_provenance(tmp_path):
    """A trial's `settings` are applied where the worker loads its scenario (so a bench's
    `--set` reaches every run, in any process) and recorded in the summary's provenance."""
    from carexplore.app.runner import TrialSpec, run_trial

    spec = TrialSpec("lab", "approx-fsmi", 0, str(tmp_path), duration_s=0.5, record=False,
                     settings=("planner.goal_route_scans=3", "planner.node_limit=20"))
    s = run_trial(spec)
    planner = s["provenance"]["scenario"]["planner"]
    assert planner["goal_route_scans"] == 3 and planner["node_limit"] == 20
    plain = run_trial(TrialSpec("lab", "approx-fsmi", 0, str(tmp_path / "plain"),
                                duration_s=0.5, record=False))
    assert plain["provenance"]["scenario"]["planner"]["goal_route_scans"] == 0
