"""`python -m carexplore.bench`: each subcommand's --help lists its own options only; an option
the subcommand does not take, or a bad value, is one line on stderr and exit status 2."""

from __future__ import annotations

import pytest

from carexplore.bench import main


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
        (["--seeds", "0,0"], "--seeds names 0 twice"),
        (["--seeds", "0,x"], "--seeds must be integers"),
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
