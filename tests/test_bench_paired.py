"""`python -m carexplore.bench paired`: pairing, the statistics against hand sums and a
brute-force signed-rank test, the sources it reads and the one-line errors."""

from __future__ import annotations

import csv
import itertools
import json
import math
import subprocess
import sys

import pytest

from carexplore.bench import SUBCOMMANDS
from carexplore.bench.paired import (
    SourceError,
    compare,
    farther_than_frontier,
    format_p,
    read_side,
    wilcoxon_p,
)
from carexplore.bench.worlds import COLUMNS


def _write_csv(path, rows):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({c: r.get(c) for c in COLUMNS})  # None as "" (as bench worlds writes)


def _r(world, method, seed, explored, d90=None, collisions=0):
    return dict(world=world, method=method, seed=seed, explored=explored, d90_m=d90,
                collisions=collisions, budget_s=180.0, stop_reason="time budget reached")


def _exact_signed_rank_p(diffs):
    """Two-sided exact p of Wilcoxon's signed-rank statistic by enumerating every sign
    assignment (valid without ties among |d| and without zeros, as in the cases below)."""
    d = [x for x in diffs if x != 0]
    order = sorted(range(len(d)), key=lambda i: abs(d[i]))
    rank = {i: r + 1 for r, i in enumerate(order)}
    w_obs = sum(rank[i] for i in range(len(d)) if d[i] > 0)
    ranks = list(rank.values())
    ws = [sum(r for r, s in zip(ranks, signs, strict=True) if s) for signs in
          itertools.product((0, 1), repeat=len(d))]
    lo = sum(w <= w_obs for w in ws) / len(ws)
    hi = sum(w >= w_obs for w in ws) / len(ws)
    return min(1.0, 2 * min(lo, hi))


@pytest.mark.parametrize("diffs", [
    [3.0, -1.0, 2.5, 4.0, 0.5, 6.0],
    [-2.0, -3.5, 1.0, -0.25, -7.0, 5.5, -4.0, -1.5],
    [1.0, 2.0],
])
def test_wilcoxon_p_is_the_exact_signed_rank_test(diffs):
    assert wilcoxon_p(diffs) == pytest.approx(_exact_signed_rank_p(diffs), rel=1e-12)


def test_wilcoxon_p_needs_two_pairs_that_differ():
    assert wilcoxon_p([0.0, 0.0, 5.0]) is None
    assert wilcoxon_p([0.0, 2.0, 5.0]) == pytest.approx(_exact_signed_rank_p([2.0, 5.0]))


def _sides(tmp_path):
    base = [
        _r("ring", "approx-fsmi", 0, 0.80, None), _r("ring", "approx-fsmi", 1, 0.90, 170.0),
        _r("ring", "approx-fsmi", 2, 0.96, 150.0), _r("ring", "frontier", 0, 0.85, None),
        _r("ring", "frontier", 1, 0.92, 160.0), _r("ring", "frontier", 2, 0.70, None),
        _r("lab", "approx-fsmi", 0, 1.0, 16.0), _r("lab", "frontier", 0, 1.0, 15.0),
        _r("lab", "approx-fsmi", 9, 1.0, 12.0),  # base only
    ]
    new = [
        _r("ring", "approx-fsmi", 0, 0.90, 160.0), _r("ring", "approx-fsmi", 1, 0.88, None),
        _r("ring", "approx-fsmi", 2, 0.99, 120.0), _r("ring", "frontier", 0, 0.85, 190.0),
        _r("ring", "frontier", 1, 0.95, 140.0), _r("ring", "frontier", 2, 0.72, None),
        _r("lab", "approx-fsmi", 0, 1.0, 14.0), _r("lab", "frontier", 0, 1.0, 15.0, 1),
    ]
    _write_csv(tmp_path / "base" / "worlds.csv", base)
    # NEW in two parts, as two benches run side by side write it
    _write_csv(tmp_path / "n1" / "worlds.csv", new[:4])
    _write_csv(tmp_path / "n2" / "worlds.csv", new[4:])
    return str(tmp_path / "base"), f"{tmp_path / 'n1'},{tmp_path / 'n2' / 'worlds.csv'}"


def test_pairs_are_compared_run_by_run(tmp_path):
    b, n = _sides(tmp_path)
    doc = compare(read_side("BASE", b), read_side("NEW", n))
    assert doc["pairs"] == 8
    assert doc["only_base"] == [["lab", "approx-fsmi", 9]] and doc["only_new"] == []
    ring = next(g for g in doc["worlds"] if g["world"] == "ring" and g["method"] == "approx-fsmi")
    d = [10.0, -2.0, 3.0]  # new - base in points
    assert ring["pairs"] == 3
    assert ring["explored_base"] == pytest.approx((80 + 90 + 96) / 3)
    assert ring["explored_new"] == pytest.approx((90 + 88 + 99) / 3)
    assert ring["diff_mean"] == pytest.approx(sum(d) / 3)
    m = sum(d) / 3
    assert ring["diff_sd"] == pytest.approx(math.sqrt(sum((x - m) ** 2 for x in d) / 2))
    assert (ring["up"], ring["down"]) == (2, 1)
    assert (ring["at95_base"], ring["at95_new"]) == (1, 1)
    assert ring["wilcoxon_p"] == pytest.approx(_exact_signed_rank_p(d))
    # d90 reached: base seeds 1, 2; new seeds 0, 2; both only at seed 2
    assert (ring["d90_reached_base"], ring["d90_reached_new"], ring["d90_pairs"]) == (2, 2, 1)
    assert ring["d90_ratio_gm"] == pytest.approx(120.0 / 150.0)
    approx = doc["methods"]["approx-fsmi"]  # ring's three pairs and lab seed 0
    assert approx["pairs"] == 4 and approx["d90_pairs"] == 2
    assert approx["d90_ratio_gm"] == pytest.approx(math.sqrt(120.0 / 150.0 * 14.0 / 16.0))
    assert (approx["up"], approx["down"]) == (2, 1)  # lab's pair is a tie
    assert doc["collisions"] == {"base": 0, "new": 1}


def test_the_frontier_target_is_counted_on_each_side(tmp_path):
    b, n = _sides(tmp_path)
    doc = compare(read_side("BASE", b), read_side("NEW", n))
    t = doc["farther_than_frontier"]["approx-fsmi"]
    # base: ring/1 170 > 160; lab/0 16 > 15; ring/0 neither reaches (not counted);
    # ring/2 frontier never reaches (not counted)
    assert t["base"] == ["lab/0", "ring/1"]
    # new: ring/0 160 < 190 no; ring/1 approx never reaches, frontier does: yes; lab 14 < 15 no
    assert t["new"] == ["ring/1"]
    assert "frontier" not in doc["farther_than_frontier"]


def test_farther_than_frontier_skips_world_seeds_that_lack_a_method():
    runs = {("w", "approx-fsmi", 0): {"d90_m": 5.0}}
    assert farther_than_frontier(runs, [("w", 0)], "approx-fsmi") == []


def _summary(run_dir, world, method, seed, explored, d90, bias):
    run_dir.mkdir(parents=True)
    s = {
        "scenario": world, "method": method, "seed": seed, "explored_fraction": explored,
        "d90_m": d90, "collisions": 0, "run_dir": str(run_dir),
        "provenance": {"git_commit": "abcdef0123", "scenario": {
            "planner": {"attractor_bias": bias, "node_limit": 200}, "mi": {"sigma_m": 0.05},
            "duration_s": 180.0, "stop_entropy_fraction": 0.0}},
    }
    (run_dir / "summary.json").write_text(json.dumps(s))


def test_a_stopped_bench_is_read_from_its_run_summaries_and_settings_are_compared(tmp_path):
    # BASE: a finished bench (worlds.json and its runs/); NEW: stopped before its table
    rows = [_r("lab", "approx-fsmi", s, 1.0, 16.0 + s) for s in (0, 1)]
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "worlds.json").write_text(json.dumps(rows))
    for s in (0, 1):
        _summary(tmp_path / "b" / "runs" / f"lab_approx-fsmi_seed{s}", "lab", "approx-fsmi", s,
                 1.0, 16.0 + s, 0.0)
        _summary(tmp_path / "n" / "runs" / f"lab_approx-fsmi_seed{s}", "lab", "approx-fsmi", s,
                 0.99, 15.0, 0.1)
    doc = compare(read_side("BASE", str(tmp_path / "b")), read_side("NEW", str(tmp_path / "n")))
    assert doc["pairs"] == 2
    assert doc["methods"]["approx-fsmi"]["explored_new"] == pytest.approx(99.0)
    s = doc["settings"]
    assert s["pairs_checked"] == 2
    assert s["keys"] == {"planner.attractor_bias": {"values": ["0.0 -> 0.1"], "pairs": 2}}
    assert s["commits"] == {"base": ["abcdef0"], "new": ["abcdef0"]}


def test_one_run_twice_on_a_side_is_an_error(tmp_path):
    _write_csv(tmp_path / "a" / "worlds.csv", [_r("lab", "frontier", 0, 1.0)])
    _write_csv(tmp_path / "b" / "worlds.csv", [_r("lab", "frontier", 0, 0.9)])
    with pytest.raises(SourceError, match="lab frontier seed 0 is in both"):
        read_side("NEW", f"{tmp_path / 'a'},{tmp_path / 'b'}")


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "carexplore.bench", "paired", *args],
                          capture_output=True, text=True, cwd=cwd)


def test_the_command_writes_its_report(tmp_path):
    b, n = _sides(tmp_path)
    p = _cli(b, n, "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    md = (tmp_path / "out" / "paired.md").read_text()
    assert "| approx-fsmi | ring | 3 | 88.7 / 92.3 | 1 / 1 | +3.7 (6.0) | 2 / 1 |" in md
    assert "base 2 (lab/0, ring/1); new 1 (ring/1)" in md
    assert "collisions: base 0, new 1" in md
    assert "not paired: 1 runs in BASE only, 0 in NEW only" in md
    doc = json.loads((tmp_path / "out" / "paired.json").read_text())
    assert doc["pairs"] == 8 and doc["new"] == n
    assert "paired" in SUBCOMMANDS


@pytest.mark.parametrize("make, message", [
    (lambda t: (str(t / "nowhere"), str(t / "nowhere")), "no such file or folder"),
    (lambda t: (str(t), str(t)), "holds no worlds.csv"),
    (lambda t: (str(t / "x.csv"), str(t / "x.csv")), "lacks world, method, seed or explored"),
    (lambda t: (str(t / "a"), str(t / "c")), "share no (world, method, seed)"),
])
def test_bad_sources_are_one_line_and_exit_2_with_nothing_written(tmp_path, make, message):
    (tmp_path / "x.csv").write_text("name,value\nlab,1\n")
    _write_csv(tmp_path / "a" / "worlds.csv", [_r("lab", "frontier", 0, 1.0)])
    _write_csv(tmp_path / "c" / "worlds.csv", [_r("lab", "frontier", 1, 1.0)])
    base, new = make(tmp_path)
    p = _cli(base, new, "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in p.stderr
    assert not (tmp_path / "out").exists()


def test_the_frontier_target_counts_only_world_seeds_paired_for_both_methods(tmp_path):
    # approx-fsmi is paired at lab seed 5, frontier only ran there on the BASE side
    _write_csv(tmp_path / "b" / "worlds.csv", [
        _r("lab", "approx-fsmi", 5, 1.0, 20.0), _r("lab", "frontier", 5, 1.0, 10.0),
        _r("hall", "approx-fsmi", 0, 1.0, 30.0), _r("hall", "frontier", 0, 1.0, 25.0)])
    _write_csv(tmp_path / "n" / "worlds.csv", [
        _r("lab", "approx-fsmi", 5, 1.0, 20.0),
        _r("hall", "approx-fsmi", 0, 1.0, 20.0), _r("hall", "frontier", 0, 1.0, 25.0)])
    doc = compare(read_side("BASE", str(tmp_path / "b")), read_side("NEW", str(tmp_path / "n")))
    assert doc["farther_than_frontier"]["approx-fsmi"] == {"base": ["hall/0"], "new": []}


def test_small_p_values_are_printed_as_a_bound():
    assert (format_p(None), format_p(0.0004), format_p(0.0123)) == ("—", "< 0.001", "0.012")
