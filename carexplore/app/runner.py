"""One run of one method on one scenario, with its files: the unit that sweeps fan out.

`run_trial` is a plain top-level function of picklable arguments so that a process pool or a
distributed engine (Ray) can call it. Everything it writes lands in one run folder:
`summary.json`, `timing.csv`, `trajectory.csv`, `final_map.npz`, `recording.rrd`. An interrupted
run (SIGINT, SIGTERM, SIGHUP, an exception) still closes its logs and the recording and writes a
summary whose `status` is `"interrupted"` with the reason; a signal then leaves `run_trial` as
`errors.Interrupted`, whose `run_dir` names the folder.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from carexplore.app import outputs
from carexplore.errors import Interrupted
from carexplore.explore.ground import GroundExplorer
from carexplore.explore.loop import Explorer
from carexplore.sim.scenario import load_scenario, with_settings

# The signals that stop a run cleanly (files complete, exit 128 + the signal's number).
INTERRUPT_SIGNALS: tuple[str, ...] = ("SIGINT", "SIGTERM", "SIGHUP")


def catchable_signals() -> list[signal.Signals]:
    """The `INTERRUPT_SIGNALS` this process catches: those that exist here and that it does not
    ignore. One ignored when the process started stays ignored, as the user asked: `nohup`
    ignores SIGHUP (a sweep started with it must outlive the terminal), and a non-interactive
    shell's `&` ignores SIGINT."""
    out = []
    for name in INTERRUPT_SIGNALS:
        sig = getattr(signal, name, None)
        if sig is not None and signal.getsignal(sig) is not signal.SIG_IGN:
            out.append(sig)
    return out
BAR_REFRESH_SIM_S = 0.5  # [s simulated] between progress-bar refreshes on a terminal
LOG_EVERY_FRACTION = 0.1  # off a terminal: one progress line per this fraction of the run...
LOG_EVERY_WALL_S = 30.0  # [s wall] ...or after this long without one, whichever comes first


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
    settings: tuple[str, ...] = ()  # `SECTION.KEY=VALUE` over the scenario's (`with_settings`)


# -- signals ------------------------------------------------------------------------------------


class SignalGuard:
    """What `interrupt_signals` yields: `defer()` makes later signals wait (noted, not raised)
    until the context ends, for code that must finish writing files."""

    def __init__(self) -> None:
        self.raised = False
        self.deferring = False
        self.deferred: str | None = None

    def defer(self) -> None:
        self.deferring = True


@contextmanager
def interrupt_signals() -> Iterator[SignalGuard]:
    """While active (in the main thread), SIGINT, SIGTERM and SIGHUP raise `errors.Interrupted`
    (those not ignored, `catchable_signals`).

    Only the first signal raises: one that arrives while the run's files are being closed is
    ignored, so that the summary is complete. After `guard.defer()` a first signal is held back
    and raised when the context ends (the files written first). Elsewhere than the main thread
    it does nothing (Python delivers signals to the main thread only). The previous handlers
    come back on exit.
    """
    guard = SignalGuard()
    if threading.current_thread() is not threading.main_thread():
        yield guard
        return

    def handler(signum: int, frame: Any) -> None:
        if guard.raised or guard.deferred is not None:
            return
        if guard.deferring:
            guard.deferred = signal.Signals(signum).name
            return
        guard.raised = True
        raise Interrupted(signal.Signals(signum).name)

    previous = {}
    for sig in catchable_signals():
        previous[sig] = signal.signal(sig, handler)
    try:
        yield guard
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
    if guard.deferred is not None:
        raise Interrupted(guard.deferred, "it came as the run was ending")


def _reason(signal_name: str) -> str:
    return f"interrupted by {signal_name}" + (" (Ctrl-C)" if signal_name == "SIGINT" else "")


# -- progress -----------------------------------------------------------------------------------


def _progress_text(explorer: Explorer) -> str:
    return f"explored {100 * explorer.explored:.1f}% H={explorer.entropy:.0f} nats"


class _Progress:
    """A tqdm bar on a terminal; off one (piped, redirected) a line per tenth of the run or per
    half minute of wall time, so that a log stays short; nothing when quiet."""

    def __init__(self, explorer: Explorer, label: str, quiet: bool) -> None:
        self.explorer = explorer
        self.label = label
        self.total_s = explorer.duration_s
        self.bar = None
        self.lines = not quiet and not (sys.stdout.isatty() and sys.stderr.isatty())
        self._shown_s = 0.0
        self._next_s = 0.0
        self._last_wall = time.monotonic()
        self._next_fraction = LOG_EVERY_FRACTION
        if not quiet and not self.lines:
            from tqdm import tqdm

            self.bar = tqdm(
                total=round(self.total_s, 1),
                unit="s",
                desc=label,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.0f} s sim "
                "[{elapsed}<{remaining}]{postfix}",
                dynamic_ncols=True,
            )

    def update(self, final: bool = False) -> None:
        t = min(self.explorer.t_s, self.total_s)
        if self.bar is not None and (final or self.explorer.t_s >= self._next_s):
            self.bar.update(t - self._shown_s)
            self._shown_s = t
            self.bar.set_postfix_str(_progress_text(self.explorer))
            self._next_s = self.explorer.t_s + BAR_REFRESH_SIM_S
        elif self.lines:
            fraction = t / self.total_s
            now = time.monotonic()
            # The 1e-9 absorbs float noise in t_s, a sum of control steps.
            at_step = fraction + 1e-9 >= self._next_fraction
            if at_step or now - self._last_wall >= LOG_EVERY_WALL_S:
                print(f"{self.label}: {100 * fraction:3.0f}% {t:.1f}/{self.total_s:g} s sim, "
                      f"{_progress_text(self.explorer)}", flush=True)
                self._last_wall = now
                while self._next_fraction <= fraction + 1e-9:
                    self._next_fraction += LOG_EVERY_FRACTION

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# -- one run ------------------------------------------------------------------------------------


class _Outcome:
    """How a run ended, filled in as the run unwinds; the summary is written from it."""

    def __init__(self) -> None:
        self.status = "completed"
        self.reason: str | None = None
        self.summary: dict[str, Any] = {}


def _make_explorer(spec: TrialSpec) -> Explorer:
    scenario = with_settings(load_scenario(spec.scenario), spec.settings)
    # A slow method (julian) warns with a cost estimate measured on its first real tree
    # (plan.pathscore.warn_slow), not here.
    cls = GroundExplorer if scenario.robot.kind == "ground" else Explorer
    return cls(
        scenario, spec.method, spec.seed, duration_s=spec.duration_s, time_methods=spec.time_methods
    )


def has_display() -> bool:
    """Whether a viewer window can open: on Linux a DISPLAY or WAYLAND_DISPLAY must be set."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _open_recorder(spec: TrialSpec, run_dir: Path) -> Any:
    from carexplore.app.recording import Recorder  # rerun is imported only where one is made

    path = run_dir / "recording.rrd"
    spawn = spec.spawn
    if spawn and not has_display():
        print(f"run.py: --spawn needs a display; the recording is still written to {path}",
              file=sys.stderr, flush=True)
        spawn = False
    return Recorder(path, spawn=spawn, run_name=run_dir.name)


@contextmanager
def _noting_outcome(outcome: _Outcome, run_dir: Path) -> Iterator[None]:
    """Record why the run stopped early (and the traceback of an unexpected exception)."""
    try:
        yield
    except Interrupted as exc:
        outcome.status, outcome.reason = "interrupted", _reason(exc.signal_name)
        exc.run_dir = str(run_dir)
        raise
    except KeyboardInterrupt:  # SIGINT where no handler of ours was installed
        outcome.status, outcome.reason = "interrupted", _reason("SIGINT")
        raise
    except BaseException as exc:
        outcome.status, outcome.reason = "interrupted", f"exception: {type(exc).__name__}: {exc}"
        (run_dir / "error.txt").write_text(traceback.format_exc())
        raise


def _write_results(
    explorer: Explorer, spec: TrialSpec, run_dir: Path, outcome: _Outcome
) -> None:
    """The final map and summary.json (with provenance), whatever ended the run."""
    summary = explorer.summary(outcome.status, outcome.reason)
    summary["run_dir"] = str(run_dir)
    summary["time_methods"] = list(spec.time_methods)
    summary["provenance"] = outputs.provenance(explorer.scenario)
    outcome.summary = summary
    try:
        outputs.save_map(
            run_dir / "final_map.npz",
            explorer.grid.probabilities(),
            explorer.grid.origin_xy_m,
            explorer.grid.resolution_m,
            walls=explorer.world.wall_segments(),
        )
    finally:
        outputs.write_summary(run_dir / "summary.json", summary)


def run_trial(spec: TrialSpec) -> dict[str, Any]:
    """Run one exploration and write its folder; returns the summary (with `run_dir`)."""
    outcome = _Outcome()
    try:
        return _run_trial(spec, outcome)
    except Interrupted as exc:
        if exc.run_dir is None and outcome.summary:  # held back until the files were written
            exc.detail = (f"the run had {outcome.summary['status']}; its files are complete in "
                          f"{outcome.summary['run_dir']}")
        raise


def _run_trial(spec: TrialSpec, outcome: _Outcome) -> dict[str, Any]:
    with ExitStack() as stack:  # unwinds in reverse: the summary is written last but one
        guard = stack.enter_context(interrupt_signals())
        explorer = _make_explorer(spec)
        run_dir = outputs.make_run_dir(
            Path(spec.out_dir), explorer.scenario.name, spec.method, spec.seed, force=spec.force
        )
        stack.callback(_write_results, explorer, spec, run_dir, outcome)
        stack.enter_context(_noting_outcome(outcome, run_dir))
        explorer.timing_log = stack.enter_context(outputs.TimingLog(run_dir / "timing.csv"))
        explorer.trajectory_log = stack.enter_context(
            outputs.TrajectoryLog(run_dir / "trajectory.csv")
        )
        if spec.record:
            explorer.sink = stack.enter_context(_open_recorder(spec, run_dir))
        progress = _Progress(explorer, f"{explorer.scenario.name} {spec.method}", spec.quiet)
        stack.callback(progress.close)
        stack.callback(guard.defer)  # unwinding first of all: files before any later signal
        explorer.start()
        while not explorer.done:
            explorer.step()
            progress.update()
        progress.update(final=True)
    return outcome.summary


def format_summary(s: dict[str, Any]) -> str:
    """A few lines a person reads at the end of a run."""
    lines = [
        f"{s['scenario']} / {s['method']} / seed {s['seed']}: {s['status']} ({s['stop_reason']})",
        f"  sim {s['sim_time_s']:.1f} s in {s['wall_time_s']:.1f} s wall, "
        f"path {s['path_length_m']:.2f} m"
        + (f" ({s['reverse_m']:.2f} m in reverse, {s['gear_changes']} gear changes)"
           if s.get("reverse_m") is not None else "")
        + f", {s['replans']} replans, {s['collisions']} collisions",
        f"  explored {100 * s['explored_fraction']:.1f}% of the free area"
        + (f" ({s['reachable_free_m2']:.1f} m^2 reachable from the start)"
           if s.get("reachable_free_m2") is not None else "")
        + ", entropy "
        f"{s['entropy_initial']:.0f} -> {s['entropy_final']:.0f} nats",
    ]
    for m, us in s["mi_us_per_location"].items():
        us_beam = s["mi_us_per_beam"][m]
        if math.isfinite(us) and math.isfinite(us_beam):
            lines.append(f"  MI {m}: {us:.1f} us/location, {us_beam:.2f} us/beam")
    lines.append(f"  files: {s['run_dir']}")
    return "\n".join(lines)
