"""One run of one method on one scenario, with its files: the unit that sweeps fan out.

`run_trial` is a plain top-level function of picklable arguments so that a process pool or a
distributed engine (Ray) can call it. Everything it writes lands in one run folder:
`summary.json`, `timing.csv`, `trajectory.csv`, `final_map.npz`, `recording.rrd`. An interrupted
run (Ctrl-C, SIGTERM, an exception) still closes the recording and writes a summary whose `status`
is `"interrupted"` with the reason.
"""

from __future__ import annotations

import signal
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from carexplore.app import outputs
from carexplore.explore.ground import GroundExplorer
from carexplore.explore.loop import Explorer
from carexplore.methods import SLOW_METHODS
from carexplore.sim.scenario import load_scenario


@dataclass(frozen=True)
class TrialSpec:
    """Everything one run needs; picklable."""

    scenario: str  # a name in worlds/ or a path
    method: str
    seed: int
    out_dir: str
    duration_s: float | None = None
    time_methods: tuple[str, ...] = ()
    quiet: bool = True
    spawn: bool = False
    force: bool = False
    record: bool = True


class _Terminated(Exception):
    """SIGTERM, turned into an exception so the run's `finally` still writes its files."""


def _on_sigterm(signum: int, frame: Any) -> None:
    raise _Terminated("terminated by SIGTERM")


def _progress_text(explorer: Explorer) -> str:
    return f"explored {100 * explorer.explored:.1f}% H={explorer.entropy:.0f} nats"


def run_trial(spec: TrialSpec) -> dict[str, Any]:
    """Run one exploration and write its folder; returns the summary (with `run_dir`)."""
    scenario = load_scenario(spec.scenario)
    if spec.method in SLOW_METHODS:
        warnings.warn(
            f"{spec.method} is the slow numerical-integration baseline: expect long replans",
            stacklevel=2,
        )
    cls = GroundExplorer if scenario.robot.kind == "ground" else Explorer
    explorer = cls(
        scenario, spec.method, spec.seed, duration_s=spec.duration_s, time_methods=spec.time_methods
    )
    run_dir = outputs.make_run_dir(
        Path(spec.out_dir), scenario.name, spec.method, spec.seed, force=spec.force
    )
    timing = outputs.TimingLog(run_dir / "timing.csv")
    trajectory = outputs.TrajectoryLog(run_dir / "trajectory.csv")
    recorder = None
    if spec.record:
        from carexplore.app.recording import (
            Recorder,  # rerun is imported only where a recording is made
        )

        recorder = Recorder(run_dir / "recording.rrd", spawn=spec.spawn, run_name=run_dir.name)
    status, reason = "completed", None
    previous = None
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread (e.g. a worker thread): no handler
        previous = None
    bar = None
    try:
        explorer.sink = recorder if recorder is not None else explorer.sink
        explorer.timing_log = timing
        explorer.trajectory_log = trajectory
        explorer.start()
        if not spec.quiet:
            from tqdm import tqdm

            bar = tqdm(
                total=round(explorer.duration_s, 1),
                unit="s",
                desc=f"{scenario.name} {spec.method}",
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.0f} s sim "
                "[{elapsed}<{remaining}]{postfix}",
                dynamic_ncols=True,
            )
        last = 0.0
        next_bar = 0.0
        while not explorer.done:
            explorer.step()
            if bar is not None and explorer.t_s >= next_bar:
                bar.update(min(explorer.t_s, explorer.duration_s) - last)
                last = min(explorer.t_s, explorer.duration_s)
                bar.set_postfix_str(_progress_text(explorer))
                next_bar = explorer.t_s + 0.5
        if bar is not None:  # the last steps since the final refresh
            bar.update(min(explorer.t_s, explorer.duration_s) - last)
            bar.set_postfix_str(_progress_text(explorer))
    except KeyboardInterrupt:
        status, reason = "interrupted", "interrupted by the user (Ctrl-C / SIGINT)"
        raise
    except _Terminated as exc:
        status, reason = "interrupted", str(exc)
        raise
    except BaseException as exc:
        status, reason = "interrupted", f"exception: {type(exc).__name__}: {exc}"
        (run_dir / "error.txt").write_text(traceback.format_exc())
        raise
    finally:
        if bar is not None:
            bar.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        summary = explorer.summary(status, reason)
        summary["run_dir"] = str(run_dir)
        summary["time_methods"] = list(spec.time_methods)
        try:
            outputs.save_map(
                run_dir / "final_map.npz",
                explorer.grid.probabilities(),
                explorer.grid.origin_xy_m,
                explorer.grid.resolution_m,
                walls=explorer.world.wall_segments(),
            )
        finally:
            timing.close()
            trajectory.close()
            if recorder is not None:
                recorder.close()
            outputs.write_summary(run_dir / "summary.json", summary)
    return summary


def format_summary(s: dict[str, Any]) -> str:
    """A few lines a person reads at the end of a run."""
    lines = [
        f"{s['scenario']} / {s['method']} / seed {s['seed']}: {s['status']} ({s['stop_reason']})",
        f"  sim {s['sim_time_s']:.1f} s in {s['wall_time_s']:.1f} s wall, "
        f"path {s['path_length_m']:.2f} m, "
        f"{s['replans']} replans, {s['collisions']} collisions",
        f"  explored {100 * s['explored_fraction']:.1f}% of the free area, entropy "
        f"{s['entropy_initial']:.0f} -> {s['entropy_final']:.0f} nats",
    ]
    for m, us in s["mi_us_per_location"].items():
        lines.append(f"  MI {m}: {us:.1f} us/location, {s['mi_us_per_beam'][m]:.2f} us/beam")
    lines.append(f"  files: {s['run_dir']}")
    return "\n".join(lines)
