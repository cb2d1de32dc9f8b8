"""`review --video`: the exploration rendered from a short recording (gif or mp4)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from carexplore.app.recording import Recorder
from carexplore.app.video import render_video
from carexplore.config import RobotConfig
from carexplore.errors import UserError


def _short_recording(path: Path) -> None:
    """A 2 s run: the map unknown at t=0, its left half known free from t=1 s."""
    prob = np.full((40, 40), 0.5)
    with Recorder(path) as rec:
        rec.log_walls(np.array([[[0.0, 0.0], [2.0, 0.0]], [[2.0, 0.0], [2.0, 2.0]]]))
        for k in range(21):
            t = 0.1 * k
            if k in (0, 10):
                if k == 10:
                    prob[:, :20] = 0.05
                rec.log_map(t, prob, (0.0, 0.0), 0.05)
            rec.log_car(t, np.array([0.5 + 0.02 * k, 1.0, 0.0]), RobotConfig())
            rec.log_lidar(t, np.array([[1.9, 1.0], [1.9, 1.2]]))
        rec.log_path(0.0, np.array([[0.5, 1.0], [1.5, 1.0]]))


def test_video_from_a_short_recording(tmp_path: Path) -> None:
    from PIL import Image

    rrd = tmp_path / "recording.rrd"
    _short_recording(rrd)
    out = render_video(rrd, speedup=1.0, fps=5, progress=False)
    assert out.parent == tmp_path and out.suffix in (".gif", ".mp4")
    if out.suffix == ".mp4":  # an encoder is installed: nothing more to read without one
        assert out.stat().st_size > 1000
        return
    with Image.open(out) as im:
        assert im.n_frames == 11  # 2 s at 1x and 5 fps, both ends included
        frames = []
        for i in (0, im.n_frames - 1):
            im.seek(i)
            frames.append(np.asarray(im.convert("L"), dtype=float))
    # The map as known at each moment: the last frame has far more white (free) pixels.
    white = [int((f > 240).sum()) for f in frames]
    assert white[1] > white[0] + 5000


def test_video_needs_a_recording(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="no recording"):
        render_video(tmp_path / "recording.rrd")


def test_review_video_option_writes_the_video_beside_the_run(tmp_path: Path, capsys) -> None:
    from carexplore.app.cli import main
    from tests.test_review import _write_run

    run = tmp_path / "maze_approx-fsmi_seed3"
    run.mkdir()
    _write_run(run)
    _short_recording(run / "recording.rrd")
    assert main(["review", str(run), "--video", "--speedup", "2"]) == 0
    out = capsys.readouterr().out
    assert "video:" in out and any((run / f"exploration.{e}").is_file() for e in ("gif", "mp4"))
    assert main(["review", str(run), "--speedup", "0"]) == 2
