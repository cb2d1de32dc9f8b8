"""`python -m carexplore.bench`: each subcommand's --help lists its own options only; an option
the subcommand does not take, or a bad value, is one line on stderr and exit status 2."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from carexplore.bench import main
from carexplore.sim.rosmap import write_ros_map

ROOT = Path(__file__).resolve().parent.parent


def _help(capsys, sub: str) -> str:
    with pytest.raises(SystemExit) as exc:
        main([sub, "--help"])
    assert exc.value.code == 0
    return capsys.readouterr().out


def test_each_subcommand_lists_only_its_own_options(capsys):
    loc = _help(capsys, "location")
    rep = _help(capsys, "replan")
    beam = _help(capsys, "beam")
    assert "--julian-locations" in loc and "--node-limits" not in loc and "--quality" not in loc
    assert "--node-limits" in rep and "--methods" not in rep and "--julian-locations" not in rep
    assert "--cells" in beam and "--node-limits" not in beam


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["replan", "--methods", "fsmi"], "--methods fsmi: not an option of replan"),
        (["location", "--quality"], "--quality: not an option of location"),
        (["beam", "--trials", "0"], "--trials"),
        (["location", "--methods", "nope"], "unknown method 'nope'"),
        (["replan", "--node-limits", "a,b"], "--node-limits must be a comma list"),
        (["beam", "--cells", "50,x"], "--cells must be a comma list of integers"),
        (["beam", "--cells", ","], "--cells is empty"),
        (["beam", "--cells", "50,0"], "--cells must list positive integers"),
    ],
)
def test_bad_options_are_one_line_and_exit_2(capsys, argv, needle):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and needle in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--worlds", "nope"], "unknown scenario 'nope'"),
        (["--methods", "nope"], "unknown method 'nope'"),
        (["--worlds", "lab,lab"], "--worlds names lab twice"),
        (["--worlds", f"lab,{ROOT / 'worlds' / 'lab.toml'}"], "--worlds names one world twice"),
        (["--worlds", ","], "--worlds is empty"),
        (["--seeds", "0,0"], "--seeds names 0 twice"),
        (["--seeds", "0,x"], "--seeds must be a comma list of integers"),
        (["--seeds", "0,00"], "--seeds names 0 twice"),
        (["--seeds", ","], "--seeds is empty"),
        (["--workers", "0"], "--workers must be >= 1"),
    ],
)
def test_bench_worlds_bad_input_is_one_line_exit_2_and_writes_nothing(
    capsys, tmp_path, argv, needle
):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        main(["worlds", *argv, "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and needle in err and "Traceback" not in err
    assert not out.exists()


def _room_map(folder: Path, name: str = "map") -> Path:
    """A 2.5 m x 2 m room as map_server's trinary map (map_saver's default name)."""
    folder.mkdir(parents=True, exist_ok=True)
    img = np.full((50, 60), 205, np.uint8)
    img[4:46, 4:56] = 0
    img[6:44, 6:54] = 254
    write_ros_map(folder, name, img, 0.05, (0.0, 0.0), "test room", "tests/test_bench_cli.py")
    return folder / f"{name}.yaml"


def test_bench_worlds_takes_map_yaml_paths_named_by_their_file(capsys, tmp_path):
    """A world given as a path runs and is tabled under its scenario name (the file's stem):
    the table was keyed by the argument, and the run crashed with a KeyError after every run
    had finished."""
    y = _room_map(tmp_path / "maps", "room")
    out = tmp_path / "out"
    assert main(["worlds", "--worlds", str(y), "--methods", "frontier", "--out", str(out)]) == 0
    rows = json.loads((out / "worlds.json").read_text())
    assert [(r["world"], r["method"], r["seed"], r["budget_s"]) for r in rows] == [
        ("room", "frontier", 0, 180.0)]
    assert "| room | frontier | 0 | 180 |" in (out / "worlds.md").read_text()


def test_bench_worlds_refuses_two_maps_of_one_name(capsys, tmp_path):
    a, b = _room_map(tmp_path / "a"), _room_map(tmp_path / "b")
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        main(["worlds", "--worlds", f"{a},{b}", "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "are all named 'map'" in err
    assert not out.exists()


def test_bench_worlds_takes_a_folder_of_maps_as_its_world_files_in_name_order(capsys, tmp_path):
    """A folder in `--worlds` (`bench worlds`, `bench oracle`) stands for the world files in it
    (.toml, .yaml), in name order: a folder of map_server maps runs as it is. An image is not a
    world; a folder and a
    file in it name that file twice; a folder with no world file is one line, exit 2."""
    folder = tmp_path / "maps"
    _room_map(folder, "room_b")
    _room_map(folder, "room_a")
    out = tmp_path / "out"
    argv = ["worlds", "--worlds", str(folder), "--methods", "frontier", "--out", str(out)]
    assert main(argv) == 0
    rows = json.loads((out / "worlds.json").read_text())
    assert [r["world"] for r in rows] == ["room_a", "room_b"]
    assert main(["oracle", "--worlds", str(folder), "--out", str(tmp_path / "oracle")]) == 0
    rows = json.loads((tmp_path / "oracle" / "oracle.json").read_text())
    assert [r["world"] for r in rows] == ["room_a", "room_b"]
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "room.pgm").write_bytes((folder / "room_a.pgm").read_bytes())
    for bad, needle in [
        (f"{folder},{folder / 'room_a.yaml'}", "room_a.yaml twice"),
        (str(tmp_path / "notes"), "holds no world file"),
    ]:
        with pytest.raises(SystemExit) as exc:
            main(["worlds", "--worlds", bad, "--out", str(tmp_path / "none")])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and needle in err, err
    assert not (tmp_path / "none").exists()
