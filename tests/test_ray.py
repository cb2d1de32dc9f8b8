"""A real local Ray instance (2 CPUs) runs comparisons: the same per-trial results as the process
pool, the run folders written by the driver from what the workers send back, a worker that dies
retried once, one that keeps dying reported without losing the others, a signal cancelling the
pending tasks. One Ray instance serves the whole module (it takes several seconds to start)."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from carexplore.app import cluster, comparison  # noqa: E402
from carexplore.app.runner import TrialSpec  # noqa: E402

# A tiny comparison: lab, two methods, one trial each, a few simulated seconds.
TINY = {"duration_s": 4.0, "quiet": True, "record": True}
SAME = (
    "path_length_m",
    "explored_fraction",
    "sim_time_s",
    "collisions",
    "replans",
    "entropy_final",
    "t90_s",
    "d90_m",
    "t95_s",
    "d95_m",
    "final_pose",
    "stop_reason",
)


@pytest.fixture(scope="module")
def local_ray():
    os.environ["RAY_ENABLE_UV_RUN_RUNTIME_ENV"] = "0"  # else Ray rebuilds the uv env per worker
    # ray.init installs its own SIGTERM handler in the driver and keeps it after shutdown: give
    # the rest of the test session back the handlers it had.
    handlers = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)}
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()
    for s, h in handlers.items():
        signal.signal(s, h)


def _by_trial(doc: dict) -> dict:
    return {(m, s["seed"]): s for m, e in doc["methods"].items() for s in e["trials"]}


def test_local_ray_gives_the_pool_results(local_ray, tmp_path):
    methods = ["approx-fsmi", "frontier"]
    pool = comparison.run_comparison("lab", methods, 1, 5, str(tmp_path / "pool"), **TINY)
    on_ray = comparison.run_comparison(
        "lab", methods, 1, 5, str(tmp_path / "ray"), ray_address="local", **TINY
    )
    assert pool.status == on_ray.status == "completed"
    a = _by_trial(json.loads((pool.folder / "comparison.json").read_text()))
    b = _by_trial(json.loads((on_ray.folder / "comparison.json").read_text()))
    assert a.keys() == b.keys() == {(m, 5) for m in methods}
    for key in a:
        for field in SAME:
            assert a[key][field] == b[key][field], (key, field)
        # The driver wrote the Ray run folder from the files the worker sent back.
        run = Path(b[key]["run_dir"])
        assert run.parent == tmp_path / "ray"
        for name in (
            "summary.json",
            "trajectory.csv",
            "timing.csv",
            "final_map.npz",
            "recording.rrd",
        ):
            assert (run / name).is_file(), name
        assert json.loads((run / "summary.json").read_text())["run_dir"] == str(run)
        pool_traj = (Path(a[key]["run_dir"]) / "trajectory.csv").read_text()
        assert (run / "trajectory.csv").read_text() == pool_traj


def _fake_packed(spec: TrialSpec) -> dict:
    summary = {
        "scenario": "lab",
        "method": spec.method,
        "seed": spec.seed,
        "status": "completed",
        "path_length_m": 1.0 + spec.seed,
    }
    return {"summary": summary, "files": {"trajectory.csv": b"x\n"}}


def die_once(spec: TrialSpec, worker_recording_dir=None) -> dict:
    """Kills its worker process the first time it runs for a spec (marker file), then works."""
    marker = Path(spec.out_dir) / f"died-{spec.method}-{spec.seed}"
    if spec.seed == 1 and not marker.exists():
        marker.write_text("died")
        os._exit(1)
    return _fake_packed(spec)


def die_always(spec: TrialSpec, worker_recording_dir=None) -> dict:
    """Seed 1 kills its worker every time; the other seeds work."""
    if spec.seed == 1:
        os._exit(1)
    return _fake_packed(spec)


def sleepy(spec: TrialSpec, worker_recording_dir=None) -> dict:
    """Seed 0 returns at once; the others would take a minute."""
    import time

    if spec.seed != 0:
        time.sleep(60)
    return _fake_packed(spec)


def _specs(out: Path, n: int) -> list[TrialSpec]:
    return [
        TrialSpec(scenario="lab", method="frontier", seed=i, out_dir=str(out)) for i in range(n)
    ]


def test_a_worker_that_dies_is_retried_once(local_ray, tmp_path):
    res = cluster.run_on_ray(_specs(tmp_path, 3), "local", task=die_once)
    assert (tmp_path / "died-frontier-1").exists()  # it did die once
    assert not res.missing and res.interrupted is None
    assert sorted(s["seed"] for s in res.summaries) == [0, 1, 2]
    assert all(Path(s["run_dir"], "trajectory.csv").read_bytes() == b"x\n" for s in res.summaries)


def test_a_worker_that_keeps_dying_is_reported_and_the_others_kept(local_ray, tmp_path):
    res = cluster.run_on_ray(_specs(tmp_path, 3), "local", task=die_always)
    assert sorted(s["seed"] for s in res.summaries) == [0, 2]
    assert [s.seed for s in res.missing] == [1]
    assert "lab frontier seed 1" in res.reasons


def test_sigterm_cancels_the_pending_tasks(local_ray, tmp_path):
    before = signal.getsignal(signal.SIGTERM)  # Ray's driver installs its own

    def terminate(summary):  # SIGTERM to the driver once the fast trial is in
        os.kill(os.getpid(), signal.SIGTERM)

    res = cluster.run_on_ray(_specs(tmp_path, 3), "local", terminate, task=sleepy)
    assert res.interrupted == "SIGTERM"
    assert [s["seed"] for s in res.summaries] == [0]
    assert sorted(s.seed for s in res.missing) == [1, 2]
    assert all("cancelled" in res.reasons[f"lab frontier seed {i}"] for i in (1, 2))
    assert signal.getsignal(signal.SIGTERM) is before  # the handler is restored
