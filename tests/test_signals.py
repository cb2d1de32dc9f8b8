"""Signals and worker cleanup, with real processes: a single run and a process-pool comparison
stop cleanly on SIGINT / SIGTERM / SIGHUP (one line, exit 128 + the signal, files complete), no
worker outlives its driver (found by an environment marker every child inherits), and a worker
that dies mid-task costs at most that trial."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from carexplore.app import pool
from carexplore.app.outputs import read_timing, read_trajectory
from carexplore.app.runner import TrialSpec
from carexplore.errors import Interrupted

ROOT = Path(__file__).resolve().parent.parent
RUN = [sys.executable, str(ROOT / "run.py")]
MARKER = "CAREXPLORE_TEST_MARKER"

pytestmark = pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="needs /proc")
_SIGS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@pytest.fixture(autouse=True)
def _signals_not_ignored():
    """These tests send the interrupt signals, which a process started under `nohup` (SIGHUP)
    or `&` in a script (SIGINT) ignores and, by design, keeps ignoring: make them default for
    the test (and the processes it starts), as in a terminal."""
    ignored = [s for s in _SIGS if signal.getsignal(s) is signal.SIG_IGN]
    for s in ignored:
        signal.signal(s, signal.SIG_DFL)
    yield
    for s in ignored:
        signal.signal(s, signal.SIG_IGN)


def _marked(marker: str) -> list[int]:
    """The live processes whose environment holds MARKER=marker (zombies have none)."""
    needle = f"{MARKER}={marker}".encode()
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            env = (d / "environ").read_bytes()
        except OSError:
            continue
        if needle in env.split(b"\0"):
            pids.append(int(d.name))
    return pids


def _start(args: list[str], tmp_path: Path) -> tuple[subprocess.Popen, str]:
    marker = uuid.uuid4().hex
    env = {**os.environ, MARKER: marker}
    env.pop("DISPLAY", None)
    proc = subprocess.Popen([*RUN, *args, "--out", str(tmp_path)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, marker


def _wait_for_rows(paths: list[Path], proc: subprocess.Popen, min_bytes: int = 1500) -> None:
    """Wait until every trajectory.csv has a few rows (the runs are under way)."""
    deadline = time.time() + 180
    while time.time() < deadline:
        if all(p.exists() and p.stat().st_size > min_bytes for p in paths):
            return
        if proc.poll() is not None:
            pytest.fail(f"the run ended early: {proc.communicate()}")
        time.sleep(0.2)
    pytest.fail("the runs did not start")


def _no_leftovers(marker: str, wait_s: float = 30.0) -> None:
    deadline = time.time() + wait_s
    while _marked(marker) and time.time() < deadline:
        time.sleep(0.2)
    assert not _marked(marker), "processes outlived their driver"


def _interrupted_files(run_dir: Path, signal_name: str) -> None:
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["status"] == "interrupted" and signal_name in s["stop_reason"], s["stop_reason"]
    read_timing(run_dir / "timing.csv")
    read_trajectory(run_dir / "trajectory.csv")
    assert (run_dir / "final_map.npz").exists()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_a_signal_stops_a_single_run_cleanly(tmp_path, sig):
    proc, marker = _start(["lab", "--quiet"], tmp_path)
    run_dir = tmp_path / "lab_approx-fsmi_seed0"
    _wait_for_rows([run_dir / "trajectory.csv"], proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert f"interrupted by {sig.name}" in lines[0] and str(run_dir) in lines[0]
    _interrupted_files(run_dir, sig.name)
    if sig == signal.SIGINT:
        assert "Ctrl-C" in json.loads((run_dir / "summary.json").read_text())["stop_reason"]
    # The recording was open: it is closed and readable too.
    verify = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify",
                             str(run_dir / "recording.rrd")], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    _no_leftovers(marker)


def test_the_interrupt_line_is_true_when_no_folder_exists(tmp_path, monkeypatch, capsys):
    from carexplore.app import cli
    from carexplore.sim import scenario

    def interrupted_while_loading(name):
        raise Interrupted("SIGTERM")

    monkeypatch.setattr(scenario, "load_scenario", interrupted_while_loading)
    assert cli.main(["lab", "--out", str(tmp_path)]) == 143
    err = capsys.readouterr().err.strip()
    assert err == "run.py: interrupted by SIGTERM; no run folder had been created yet"
    assert not any(tmp_path.iterdir())


def test_sigterm_on_a_pool_comparison_stops_the_workers(tmp_path):
    proc, marker = _start(["lab", "--trials", "2", "--workers", "2", "--duration", "100",
                           "--no-record", "--quiet"], tmp_path)
    runs = [tmp_path / f"lab_approx-fsmi_seed{i}" for i in (0, 1)]
    _wait_for_rows([r / "trajectory.csv" for r in runs], proc)
    assert len(_marked(marker)) >= 3  # the driver and its two workers
    t0 = time.time()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert time.time() - t0 < 30  # prompt: the workers' trials are stopped, not finished
    ours = [ln for ln in err.splitlines() if ln.startswith("run.py:")]
    assert len(ours) == 1 and "interrupted by SIGTERM" in ours[0], err
    assert "Traceback" not in err
    _no_leftovers(marker, wait_s=5)
    for r in runs:  # each worker wrote its folder as interrupted
        _interrupted_files(r, "SIGTERM")


def test_workers_die_with_a_killed_driver(tmp_path):
    proc, marker = _start(["lab", "--trials", "2", "--workers", "2", "--duration", "100",
                           "--no-record", "--quiet"], tmp_path)
    runs = [tmp_path / f"lab_approx-fsmi_seed{i}" for i in (0, 1)]
    _wait_for_rows([r / "trajectory.csv" for r in runs], proc)
    proc.kill()  # SIGKILL: the driver cannot clean up; the kernel tells the workers
    proc.communicate(timeout=30)
    _no_leftovers(marker)
    for r in runs:  # SIGTERM from PR_SET_PDEATHSIG: the workers still wrote their files
        _interrupted_files(r, "SIGTERM")


# -- a worker dying mid-task, in process: run_trial replaced by a stand-in the workers inherit --


def _fake_trial(flag_dir: str):
    def run(spec: TrialSpec) -> dict:
        flag = Path(flag_dir) / f"died{spec.seed}"
        if spec.seed == 1 and not flag.exists():  # dies on its first attempt only
            flag.touch()
            os._exit(3)
        if spec.seed == 2:  # dies every time
            os._exit(3)
        return {"method": spec.method, "seed": spec.seed, "scenario": spec.scenario}

    return run


def test_a_dead_worker_is_retried_once_then_reported_missing(tmp_path, monkeypatch):
    monkeypatch.setattr(pool, "run_trial", _fake_trial(str(tmp_path)))
    specs = [TrialSpec("lab", "frontier", seed, str(tmp_path)) for seed in range(5)]
    res = pool.run_local(specs, workers=2)
    assert sorted(s["seed"] for s in res.summaries) == [0, 1, 3, 4]
    assert [s.seed for s in res.missing] == [2]
    assert res.interrupted is None
    res.raise_if_interrupted()  # nothing to raise


def test_a_failing_trial_raises_after_the_workers_stop(tmp_path, monkeypatch):
    def fails(spec: TrialSpec) -> dict:
        if spec.seed == 0:
            raise ValueError("bad trial")
        time.sleep(0.1)
        return {"seed": spec.seed}

    marker = uuid.uuid4().hex
    monkeypatch.setenv(MARKER, marker)
    monkeypatch.setattr(pool, "run_trial", fails)
    with pytest.raises(ValueError, match="bad trial"):
        pool.run_local([TrialSpec("lab", "frontier", s, str(tmp_path)) for s in range(4)], 2)
    _no_leftovers(marker, wait_s=5)


def test_task_results_raise_interrupted_with_the_exit_code():
    res = pool.TaskResults(summaries=[{}], missing=[TrialSpec("lab", "frontier", 1, "x")],
                           interrupted="SIGHUP")
    with pytest.raises(Interrupted) as info:
        res.raise_if_interrupted()
    assert info.value.exit_code == 129 and "1 of 2 trials finished" in str(info.value)


def test_one_worker_stops_at_a_signal_during_or_between_trials(tmp_path, monkeypatch):
    def trial(spec: TrialSpec) -> dict:
        if spec.seed == 1:
            raise Interrupted("SIGTERM")  # what run_trial raises after writing its folder
        return {"seed": spec.seed}

    monkeypatch.setattr(pool, "run_trial", trial)
    specs = [TrialSpec("lab", "frontier", s, str(tmp_path)) for s in range(3)]
    res = pool.run_local(specs, 1)
    assert [s["seed"] for s in res.summaries] == [0] and res.interrupted == "SIGTERM"
    assert [s.seed for s in res.missing] == [1, 2]

    monkeypatch.setattr(pool, "run_trial", lambda spec: {"seed": spec.seed})
    before = signal.getsignal(signal.SIGHUP)
    res = pool.run_local(specs, 1, progress=lambda s: os.kill(os.getpid(), signal.SIGHUP))
    assert [s["seed"] for s in res.summaries] == [0] and res.interrupted == "SIGHUP"
    assert [s.seed for s in res.missing] == [1, 2] and pool.last_interrupt == "SIGHUP"
    assert signal.getsignal(signal.SIGHUP) is before  # the handlers are restored


def test_interrupt_signals_raise_once_and_can_be_held_back():
    from carexplore.app.runner import interrupt_signals

    before = signal.getsignal(signal.SIGTERM)
    reached = []
    with pytest.raises(Interrupted) as info:
        with interrupt_signals():
            os.kill(os.getpid(), signal.SIGTERM)
            reached.append("after the signal")  # not reached: the handler raised
    assert info.value.signal_name == "SIGTERM" and info.value.exit_code == 143 and not reached
    with pytest.raises(Interrupted) as info:
        with interrupt_signals() as guard:
            guard.defer()  # e.g. while the summary is written
            os.kill(os.getpid(), signal.SIGHUP)
            os.kill(os.getpid(), signal.SIGTERM)  # a second signal changes nothing
            reached.append("files written")
    assert reached == ["files written"] and info.value.signal_name == "SIGHUP"
    assert signal.getsignal(signal.SIGTERM) is before  # the handler in place before is back


def test_an_ignored_signal_stays_ignored(tmp_path, monkeypatch):
    """Under `nohup` SIGHUP is ignored: a run and a set of trials go on through a hangup, and the
    signal is still ignored afterwards (`runner.catchable_signals`)."""
    from carexplore.app.runner import interrupt_signals

    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with interrupt_signals():
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(0.05)
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
        monkeypatch.setattr(pool, "run_trial", lambda spec: {"seed": spec.seed})
        specs = [TrialSpec("lab", "frontier", s, str(tmp_path)) for s in range(3)]
        res = pool.run_local(specs, 1, progress=lambda s: os.kill(os.getpid(), signal.SIGHUP))
        assert [s["seed"] for s in res.summaries] == [0, 1, 2] and res.interrupted is None
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
        # A real run started under nohup: the hangup changes nothing, the run completes.
        proc, marker = _start(["lab", "--quiet", "--no-record", "--duration", "15"], tmp_path)
    finally:
        signal.signal(signal.SIGHUP, signal.SIG_DFL)  # the fixture restores what it found
    run_dir = tmp_path / "lab_approx-fsmi_seed0"
    _wait_for_rows([run_dir / "trajectory.csv"], proc)
    assert proc.poll() is None  # still running when the hangup comes
    proc.send_signal(signal.SIGHUP)
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["status"] == "completed" and s["sim_time_s"] >= 15.0 - 1e-6
    _no_leftovers(marker)
