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
