"""Running a trial set on a Ray cluster: the distributed half of a comparison or sweep.

Nothing here assumes a shared filesystem. A worker runs `runner.run_trial` into a private
temporary folder and returns the folder's files as bytes (`run_packed`): the summary, trajectory,
timing rows and final map always, the recording when it is at most `SHIP_RECORDING_MAX_BYTES`
(or, where `worker_recording_dir` names a folder on the workers, the recording is copied there
and only its location comes back). The driver writes the run folders (`unpack`, with the run
folders' `-2` suffix rule) and the comparison.

Failures: a task whose worker process dies is retried once by Ray (`max_retries=1`); a task that
fails again, or raises, is reported in `TaskResults.missing` (with its reason in
`RayResults.reasons`) and never costs the other trials. SIGTERM, SIGINT and SIGHUP on the driver
set a flag that the wait loop checks every `_POLL_S`; it then cancels every pending task
(`ray.cancel(force=True)`) and returns what finished, with `interrupted` set to the signal.
"""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from carexplore.app import outputs
from carexplore.app.pool import TaskResults
from carexplore.app.runner import TrialSpec, catchable_signals, run_trial
from carexplore.errors import UserError

# A recording up to this size travels back to the driver with the trial's other files.
SHIP_RECORDING_MAX_BYTES = 32 * 1024 * 1024
RECORDING = "recording.rrd"
_POLL_S = 0.5  # how often the driver looks at the signal flag while waiting on Ray
_SIGNALS = {signal.SIGTERM: "SIGTERM", signal.SIGINT: "SIGINT", signal.SIGHUP: "SIGHUP"}


@dataclass
class RayResults(TaskResults):
    """TaskResults plus why each missing trial is missing: "method seed N" -> reason."""

    reasons: dict[str, str] = field(default_factory=dict)


def trial_key(method: str, seed: int, scenario: str = "") -> str:
    """How a trial is named in messages and in the `missing` lists of comparison/sweep files."""
    return f"{scenario + ' ' if scenario else ''}{method} seed {seed}"


def run_packed(spec: TrialSpec, worker_recording_dir: str | None = None) -> dict[str, Any]:
    """Run one trial on a worker into a private folder; return {"summary", "files"} where files
    maps each run-folder file name to its bytes. The private folder is removed afterwards."""
    tmp = tempfile.mkdtemp(prefix="carexplore-trial-")
    try:
        summary = run_trial(replace(spec, out_dir=tmp, force=False, spawn=False, quiet=True))
        run_dir = Path(summary["run_dir"])
        files: dict[str, bytes] = {}
        for p in sorted(run_dir.iterdir()):
            if not p.is_file() or p.name == "summary.json":  # the driver rewrites the summary
                continue
            if p.name == RECORDING:
                if worker_recording_dir is not None:
                    dest = Path(worker_recording_dir) / f"{run_dir.name}.rrd"
                    dest.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(p, dest)
                    summary["recording_location"] = f"{os.uname().nodename}:{dest}"
                    continue
                if p.stat().st_size > SHIP_RECORDING_MAX_BYTES:
                    summary["recording_location"] = (
                        f"not sent back ({p.stat().st_size / 2**20:.0f} MiB > "
                        f"{SHIP_RECORDING_MAX_BYTES / 2**20:.0f} MiB); "
                        "pass worker_recording_dir to keep it on the worker"
                    )
                    continue
            files[p.name] = p.read_bytes()
        return {"summary": summary, "files": files}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def unpack(packed: dict[str, Any], out_dir: str, *, force: bool = False) -> dict[str, Any]:
    """Write a packed trial as a run folder under `out_dir` (driver side); returns its summary
    with `run_dir` pointing at the new folder."""
    summary = dict(packed["summary"])
    run_dir = outputs.make_run_dir(
        Path(out_dir), summary["scenario"], summary["method"], summary["seed"], force=force
    )
    for name, data in packed["files"].items():
        if Path(name).name != name:  # a file name, never a path out of the run folder
            raise ValueError(f"packed trial: bad file name {name!r}")
        (run_dir / name).write_bytes(data)
    summary["run_dir"] = str(run_dir)
    outputs.write_summary(run_dir / "summary.json", summary)
    return summary


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise UserError(
            "--ray needs Ray: install the extra with `uv sync --extra cluster` "
            "(or `pip install carexplore[cluster]`)"
        ) from exc
    return ray


def run_on_ray(
    specs: list[TrialSpec],
    address: str,
    progress: Callable[[dict[str, Any]], None] | None = None,
    *,
    worker_recording_dir: str | None = None,
    task: Callable[..., dict[str, Any]] = run_packed,
) -> RayResults:
    """Run every spec as a Ray task (`address`: "local", "auto" or "ray://HOST:10001"); the run
    folders are written here, under each spec's out_dir. `task` is for tests (a task that dies).

    A Ray instance that is already initialised in this process is used as it is and left up."""
    ray = _import_ray()
    owned = not ray.is_initialized()
    if owned:
        # `uv run` would otherwise make Ray rebuild the uv environment on every worker.
        os.environ.setdefault("RAY_ENABLE_UV_RUN_RUNTIME_ENV", "0")
        try:
            ray.init(
                address=None if address == "local" else address,
                include_dashboard=False,
                log_to_driver=False,
            )
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise UserError(f"--ray {address}: cannot connect to a Ray cluster ({exc})") from None
    res = RayResults()
    remote = ray.remote(max_retries=1, retry_exceptions=False)(task)
    pending: dict[Any, TrialSpec] = {}
    previous: dict[int, Any] = {}
    stop: list[str] = []

    def on_signal(signum: int, frame: Any) -> None:
        # Only a flag: an exception raised inside Ray's blocking wait becomes a SystemError.
        stop.append(_SIGNALS.get(signum, str(signum)))

    try:
        for sig in catchable_signals():
            try:
                previous[sig] = signal.signal(sig, on_signal)
            except ValueError:  # not the main thread: no handlers, Ctrl-C still raises
                break
        for spec in specs:
            pending[remote.remote(spec, worker_recording_dir)] = spec
        while pending and not stop:
            done, _ = ray.wait(list(pending), num_returns=1, timeout=_POLL_S)
            if not done:
                continue
            spec = pending.pop(done[0])
            try:
                packed = ray.get(done[0])
            except Exception as exc:  # noqa: BLE001 - a failed trial is reported, not fatal
                res.missing.append(spec)
                text = str(exc).strip()
                res.reasons[trial_key(spec.method, spec.seed, spec.scenario)] = (
                    f"{type(exc).__name__}: {text.splitlines()[-1][:300]}"
                    if text
                    else type(exc).__name__
                )
                continue
            res.summaries.append(unpack(packed, spec.out_dir, force=spec.force))
            if progress:
                progress(res.summaries[-1])
    except KeyboardInterrupt:  # Ctrl-C where no handler could be installed
        stop.append("SIGINT")
    finally:
        if stop:
            res.interrupted = stop[0]
            for ref, spec in pending.items():
                ray.cancel(ref, force=True)
                res.missing.append(spec)
                res.reasons[trial_key(spec.method, spec.seed, spec.scenario)] = (
                    f"cancelled on {res.interrupted}"
                )
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if owned:
            ray.shutdown()
    return res
