"""`review(run_dir)`: text from summary.json and timing.csv, and review.png from the other files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from carexplore.app import outputs
from carexplore.app.review import review
from carexplore.errors import UserError

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _write_run(run: Path) -> None:
    outputs.write_summary(
        run / "summary.json",
        {
            "scenario": "maze",
            "method": "approx-fsmi",
            "seed": 3,
            "path_length_m": np.float64(12.375),
            "collisions": np.int64(2),
            "entropy_final": 4321.5,
            "mi_us_per_location": {"approx-fsmi": 187.25},
        },
    )
    with outputs.TimingLog(run / "timing.csv") as log:
        log.write(1.0, "approx-fsmi", 10, 500, 0.002)
        log.write(2.0, "approx-fsmi", 30, 1500, 0.010)
    with outputs.TrajectoryLog(run / "trajectory.csv") as log:
        for k in range(50):
            t = 0.1 * k
            log.write(t, 0.5 + 0.05 * k, 1.0 + 0.02 * k, 0.1, 0.05 * k, 100.0 - k, k / 60, 0)
    prob = np.full((60, 80), 0.5)
    prob[10:50, 10:70] = 0.05
    prob[30, :] = 0.95
    walls = np.array([[[0.0, 0.0], [4.0, 0.0]], [[4.0, 0.0], [4.0, 3.0]]])
    outputs.save_map(run / "final_map.npz", prob, (0.0, 0.0), 0.05, walls=walls)


def test_review_text_and_png(tmp_path: Path) -> None:
    run = outputs.make_run_dir(tmp_path, "maze", "approx-fsmi", 3)
    _write_run(run)
    text = review(run)
    for needle in ("maze", "approx-fsmi", "12.375", "4321.5", "collisions", "187.25"):
        assert needle in text
    # The timing table: total seconds / total counts = 0.012 s / 40 locations / 2000 beams.
    line = next(
        ln for ln in text.splitlines() if ln.strip().startswith("approx-fsmi") and "40" in ln
    )
    assert line.split()[1:] == ["2", "40", "2000", "0.012", "300", "6"]
    png = run / "review.png"
    data = png.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 10_000
    img = imread(png)
    assert img.shape[0] > 200 and img.shape[1] > 600
    assert img[..., :3].std() > 0.05  # drawn, not a blank canvas


def test_review_without_walls_or_timing_rows(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    _write_run(run)
    outputs.save_map(run / "final_map.npz", np.full((4, 4), 0.5), (0.0, 0.0), 0.5)
    outputs.TimingLog(run / "timing.csv").close()  # header only: no timed method
    outputs.TrajectoryLog(run / "trajectory.csv").close()
    text = review(run)
    assert "no timed MI evaluations" in text
    assert (run / "review.png").read_bytes().startswith(PNG_MAGIC)


@pytest.mark.parametrize("name", ["summary.json", "timing.csv", "final_map.npz", "trajectory.csv"])
def test_missing_files_name_the_file(tmp_path: Path, name: str) -> None:
    run = tmp_path / "run"
    run.mkdir()
    _write_run(run)
    (run / name).unlink()
    with pytest.raises(UserError, match=name) as err:
        review(run)
    assert "\n" not in str(err.value)


def test_unreadable_summary_and_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="not a run folder"):
        review(tmp_path / "nope")
    run = tmp_path / "run"
    run.mkdir()
    _write_run(run)
    (run / "summary.json").write_text("{")
    with pytest.raises(UserError, match="summary.json"):
        review(run)


def test_review_legend_names_the_ground_truth_walls(tmp_path: Path) -> None:
    from carexplore.app.review import figure

    run = outputs.make_run_dir(tmp_path, "maze", "approx-fsmi", 3)
    _write_run(run)
    fig = figure(
        run.name,
        outputs.load_map(run / "final_map.npz"),
        outputs.read_trajectory(run / "trajectory.csv"),
    )
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "walls (ground truth)" in labels and "trajectory" in labels


def test_review_of_a_comparison_folder_points_to_a_run_folder(tmp_path: Path) -> None:
    run = outputs.make_run_dir(tmp_path, "maze", "approx-fsmi", 3)
    _write_run(run)
    comp = tmp_path / "maze_comparison"
    comp.mkdir()
    (comp / "comparison.json").write_text("{}")
    with pytest.raises(UserError, match="a comparison folder") as info:
        review(comp)
    assert "\n" not in str(info.value) and str(run) in str(info.value)
