"""Sweeps over worlds: one task set for every world x method x trial, one comparison per world,
sweep.json / sweep.md, the suffix rule, one progress line set over all tasks."""

from __future__ import annotations

import json
from pathlib import Path

from carexplore.app import comparison, sweep
from carexplore.app.cli import main
from carexplore.app.pool import TaskResults


def _strict(text):
    def bad(name):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=bad)


def _summary(spec, explored):
    return {
        "scenario": spec.scenario,
        "method": spec.method,
        "seed": spec.seed,
        "status": "completed",
        "stop_reason": "time budget reached",
        "path_length_m": 5.0,
        "sim_time_s": 10.0,
        "explored_fraction": explored,
        "collisions": 0,
        "wall_time_s": 1.0,
        "mi_us_per_beam": {},
        "mi_us_per_location": {},
        "run_dir": "/nonexistent",
        "t90_s": None,
        "d90_m": None,
        "t95_s": None,
        "d95_m": None,
    }


def test_sweep_runs_one_task_set_and_writes_every_world(tmp_path, monkeypatch):
    seen = []

    def fake_execute(specs, **kw):
        seen.append([(s.scenario, s.method, s.seed) for s in specs])
        done = [_summary(s, 0.9 if s.method == "approx-fsmi" else 0.6) for s in specs]
        return TaskResults(done), {}

    monkeypatch.setattr(sweep, "execute", fake_execute)
    worlds, methods = ["lab", "corridor"], ["approx-fsmi", "frontier"]
    out = sweep.run_sweep(worlds, methods, 2, 7, str(tmp_path))
    # One task set, the same seeds for every world and method.
    assert len(seen) == 1 and len(seen[0]) == 8
    assert {(w, m, s) for w, m, s in seen[0]} == {
        (w, m, s) for w in worlds for m in methods for s in (7, 8)
    }
    doc = _strict((tmp_path / "sweep.json").read_text())
    assert out.status == doc["status"] == "completed" and doc["seeds"] == [7, 8]
    assert set(doc["worlds"]) == {"lab", "corridor"}
    for w in worlds:
        assert set(doc["worlds"][w]["methods"]) == set(methods)
        assert doc["worlds"][w]["methods"]["frontier"]["explored_fraction"]["mean"] == 0.6
        assert (tmp_path / f"{w}_comparison" / "comparison.json").is_file()
    assert doc["provenance"]["scenarios"]["corridor"]["name"] == "corridor"
    md = (tmp_path / "sweep.md").read_text()
    row = next(ln for ln in md.splitlines() if ln.startswith("| lab | explored |"))
    assert row.split(" | ")[2:] == ["**0.900 ± 0.000**", "0.600 ± 0.000 |"]
    # A second sweep into the same folder replaces nothing.
    sweep.run_sweep(worlds, methods, 2, 7, str(tmp_path))
    assert (tmp_path / "sweep-2.json").is_file() and (tmp_path / "lab_comparison-2").is_dir()
    assert _strict((tmp_path / "sweep.json").read_text()) == doc


def test_partial_sweep_names_its_missing_trials(tmp_path, monkeypatch):
    def fake_execute(specs, **kw):
        return TaskResults([_summary(s, 0.5) for s in specs[1:]], [specs[0]], "SIGINT"), {}

    monkeypatch.setattr(sweep, "execute", fake_execute)
    out = sweep.run_sweep(["lab", "corridor"], ["frontier"], 1, 0, str(tmp_path))
    doc = _strict((tmp_path / "sweep.json").read_text())
    assert out.status == doc["status"] == "partial" and doc["interrupted"] == "SIGINT"
    assert [(m["scenario"], m["method"], m["seed"]) for m in doc["missing"]] == [
        ("lab", "frontier", 0)
    ]
    assert doc["worlds"]["lab"]["status"] == "partial"
    assert doc["worlds"]["corridor"]["status"] == "partial"  # the same signal stopped the set
    assert "**Partial**" in (tmp_path / "sweep.md").read_text()


def test_cli_comma_list_runs_a_real_tiny_sweep(tmp_path, capsys):
    rc = main(
        [
            "lab,corridor",
            "--method",
            "frontier",
            "--trials",
            "1",
            "--duration",
            "2",
            "--no-record",
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 0
    err = capsys.readouterr().err
    # One progress sequence over all tasks (stderr is not a terminal here: plain lines).
    assert "[1/2, ETA" in err and "[2/2, ETA 0 s]" in err and "[1/1" not in err
    doc = _strict((tmp_path / "sweep.json").read_text())
    for w in ("lab", "corridor"):
        trials = doc["worlds"][w]["methods"]["frontier"]["trials"]
        assert [t["seed"] for t in trials] == [0]
        comp = _strict((tmp_path / f"{w}_comparison" / "comparison.json").read_text())
        assert (
            comp["methods"]["frontier"]["trials"][0]["path_length_m"] == trials[0]["path_length_m"]
        )
        assert Path(trials[0]["run_dir"]).parent == tmp_path
    assert comparison.COVERAGE_KEYS[0] in doc["worlds"]["lab"]["methods"]["frontier"]


def test_a_world_listed_twice_or_two_worlds_of_one_name_are_refused_before_any_run(
    tmp_path, capsys
):
    """ "lab,lab" ran lab twice into one comparison (two seed-0 trials). Two map.yaml files in
    different folders (every map_saver's default name) are two worlds named "map": their run
    folders and tables would collide. Both get one line, exit 2, and nothing is written."""
    maps = Path(__file__).resolve().parent.parent / "worlds" / "maps"
    for d in ("a", "b"):
        (tmp_path / d).mkdir()
        (tmp_path / d / "office.pgm").write_bytes((maps / "office.pgm").read_bytes())
        (tmp_path / d / "map.yaml").write_text((maps / "office.yaml").read_text())
    out = tmp_path / "out"
    cases = {
        "lab,lab": "names a world twice (lab, lab)",
        f"lab,{maps.parent / 'lab.toml'}": "names a world twice",
        f"{tmp_path / 'a' / 'map.yaml'},{tmp_path / 'b' / 'map.yaml'}": "are all named 'map'",
    }
    for arg, words in cases.items():
        rc = main([arg, "--duration", "1", "--no-record", "--quiet", "--out", str(out)])
        err = capsys.readouterr().err
        assert rc == 2 and words in err and "Traceback" not in err, (arg, err)
        assert not out.exists()


def test_coverage_rows_rank_only_the_methods_that_reached_most_often():
    def entry(t95, reached):
        e = {
            k: {"mean": 0.9, "std": 0.0}
            for k in ("explored_fraction", "path_length_m", "collisions")
        }
        e.update(
            {k: {"mean": None, "std": None, "reached": 0} for k in ("t90_s", "d90_m", "d95_m")}
        )
        e["t95_s"] = {"mean": t95, "std": 0.0, "reached": reached}
        return {**e, "stop_reasons": {}, "trials": [{}] * 3}

    doc = {
        "status": "completed",
        "missing": [],
        "seeds": [0, 1, 2],
        "methods": ["a", "b"],
        "worlds": {"lab": {"methods": {"a": entry(50.0, 2), "b": entry(80.0, 3)}}},
    }
    row = next(ln for ln in sweep.markdown(doc).splitlines() if ln.startswith("| lab | t95"))
    assert row == "| lab | t95 [s] | 50.0 ± 0.0 (2/3) | **80.0 ± 0.0 (3/3)** |"
    row = next(ln for ln in sweep.markdown(doc).splitlines() if ln.startswith("| lab | explored"))
    assert "**" not in row  # a tie is not a win


def test_a_folder_is_swept_as_its_world_files_and_one_file_runs_alone(tmp_path, capsys):
    """`run.py FOLDER`: a folder stands for the world files in it (`.toml`, `.yaml`, in name
    order; an image is not a world), so a folder of maps is a sweep over them; a folder holding
    one map is a plain run of it; a folder with none is one line, exit 2, nothing written."""
    maps = Path(__file__).resolve().parent.parent / "worlds" / "maps"
    folder = tmp_path / "maps"
    folder.mkdir()
    for name in ("room_b", "room_a"):
        (folder / f"{name}.yaml").write_text(
            (maps / "office.yaml").read_text().replace("office.pgm", str(maps / "office.pgm")))
    argv = ["--method", "frontier", "--duration", "1", "--no-record", "--quiet"]
    assert main([str(folder), *argv, "--out", str(tmp_path / "sweep")]) == 0
    doc = _strict((tmp_path / "sweep" / "sweep.json").read_text())
    assert list(doc["worlds"]) == ["room_a", "room_b"]
    (folder / "room_b.yaml").unlink()
    assert main([str(folder), *argv, "--out", str(tmp_path / "one")]) == 0
    assert json.loads((tmp_path / "one" / "room_a_frontier_seed0" / "summary.json").read_text())[
        "scenario"] == "room_a"
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "office.pgm").write_bytes((maps / "office.pgm").read_bytes())
    rc = main([str(tmp_path / "empty"), *argv, "--out", str(tmp_path / "none")])
    err = capsys.readouterr().err
    assert rc == 2 and "holds no world file" in err and "Traceback" not in err
    assert not (tmp_path / "none").exists()


def test_a_shipped_world_name_stays_that_world_beside_a_folder_of_that_name(tmp_path, monkeypatch):
    """`run.py lab` run where the current directory holds a folder `lab/` (of maps, or of
    anything) still means the shipped world, as `load_scenario` reads a one-part name (`./lab`
    too); a longer path means the folder."""
    from carexplore.sim.scenario import expand_worlds

    monkeypatch.chdir(tmp_path)
    (tmp_path / "lab").mkdir()
    (tmp_path / "lab" / "room.yaml").write_text("image: room.pgm\n")
    assert expand_worlds(["lab", "corridor"]) == ["lab", "corridor"]
    assert expand_worlds([str(tmp_path / "lab")]) == [str(tmp_path / "lab" / "room.yaml")]
    assert expand_worlds(["./lab"]) == ["./lab"]
