"""Running many trials on local worker processes: the execution half of a comparison or sweep.

`run_local` runs `runner.run_trial` for every spec, in this process (`workers == 1`) or on
worker processes of its own, and returns what finished; `TaskResults.missing` lists what did not.

Why not `concurrent.futures.ProcessPoolExecutor`: when one of its workers dies, it breaks the
whole pool (`BrokenProcessPool`) and the trials running on the other workers are lost with it,
and on a signal it neither stops its workers nor lets the driver return promptly. Here each
worker is one `multiprocessing.Process` with its own pipe, so the driver knows which trial a
dead worker held (it runs it once more, then reports it missing), and on SIGINT, SIGTERM or
SIGHUP it stops every worker (each writes its run folder as "interrupted") and returns.
Workers also get SIGTERM from the kernel when the driver dies (Linux `PR_SET_PDEATHSIG`), so no
worker outlives a driver that was killed outright.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from typing import Any

from carexplore.app.runner import TrialSpec, catchable_signals, interrupt_signals, run_trial
from carexplore.errors import Interrupted, UserError

POLL_S = 0.2  # [s] longest the driver waits before looking at its signal flag again
STOP_GRACE_S = 10.0  # [s] a stopped worker's time to write its files before it is killed
RETRIES = 1  # times a trial whose worker died is run again before it is reported missing
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


@dataclass
class TaskResults:
    """The summaries of the trials that finished, the specs of those that did not, and why the
    set stopped early (`interrupted`: the signal's name, "SIGTERM", "SIGINT" or "SIGHUP"; None
    when it ran to the end). A trial whose worker died twice is in `missing` with
    `interrupted` None."""

    summaries: list[dict[str, Any]] = field(default_factory=list)
    missing: list[TrialSpec] = field(default_factory=list)
    interrupted: str | None = None

    def raise_if_interrupted(self, detail: str = "") -> None:
        """Raise `errors.Interrupted` for a signal (after the caller wrote what finished)."""
        if self.interrupted is not None:
            n = len(self.summaries) + len(self.missing)
            raise Interrupted(
                self.interrupted, detail or f"{len(self.summaries)} of {n} trials finished"
            )


# The signal that stopped the last `run_local` of this process (None: it ran to the end), for a
# command line whose caller wrote the partial results without re-raising.
last_interrupt: str | None = None


def run_local(
    specs: list[TrialSpec],
    workers: int,
    progress: Callable[[dict[str, Any]], None] | None = None,
) -> TaskResults:
    """Run every spec; `progress` is called with each summary as it arrives. A signal (SIGINT,
    SIGTERM, SIGHUP) stops the set: the running trials write their folders as "interrupted",
    and the result lists every unfinished spec in `missing` with `interrupted` set."""
    global last_interrupt
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    if workers == 1 or len(specs) <= 1:
        res = _run_here(specs, progress)
    else:
        res = _run_pool(specs, min(workers, len(specs), os.cpu_count() or 1), progress)
    last_interrupt = res.interrupted
    return res


def _run_here(
    specs: list[TrialSpec], progress: Callable[[dict[str, Any]], None] | None
) -> TaskResults:
    res = TaskResults()
    caught: list[str] = []
    with _signal_flag(caught):  # between trials a signal is noted; during one run_trial's raises
        for i, spec in enumerate(specs):
            try:
                if caught:
                    raise Interrupted(caught[0])
                res.summaries.append(run_trial(spec))
            except Interrupted as exc:
                res.interrupted, res.missing = exc.signal_name, list(specs[i:])
                return res
            except KeyboardInterrupt:
                res.interrupted, res.missing = "SIGINT", list(specs[i:])
                return res
            if progress:
                progress(res.summaries[-1])
    if caught:  # after the last trial: nothing is missing, but the set was asked to stop
        res.interrupted = caught[0]
    return res


# -- worker side --------------------------------------------------------------------------------


def _die_with_parent(parent_pid: int) -> None:
    """Ask the kernel for SIGTERM when the driver dies (Linux); exit if it is already gone."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):  # no prctl: the driver still stops its workers
            pass
    if os.getppid() != parent_pid:  # the driver died before prctl took effect
        os._exit(1)


def _worker(conn: Connection, parent_pid: int) -> None:
    """A worker's loop: receive (index, spec), run it, send back ("done", index, summary);
    ("error", index, exception) for a failed trial; exit on None, a closed pipe or a signal
    (after run_trial wrote its folder as interrupted)."""
    with interrupt_signals():
        _die_with_parent(parent_pid)
        try:
            while True:
                msg = conn.recv()
                if msg is None:
                    return
                index, spec = msg
                try:
                    conn.send(("done", index, run_trial(spec)))
                except (Interrupted, KeyboardInterrupt):
                    return
                except Exception as exc:  # the driver re-raises it
                    try:
                        conn.send(("error", index, exc))
                    except Exception:  # an exception that does not pickle
                        conn.send(("error", index, RuntimeError(f"{type(exc).__name__}: {exc}")))
        except (Interrupted, KeyboardInterrupt, EOFError, OSError):
            return


# -- driver side --------------------------------------------------------------------------------


@contextmanager
def _signal_flag(caught: list[str]) -> Iterator[None]:
    """While active, the interrupt signals only append their name to `caught` (the driver loop
    polls it), so that the driver is never interrupted halfway through its bookkeeping."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for sig in catchable_signals():
        previous[sig] = signal.signal(sig, lambda signum, frame: caught.append(
            signal.Signals(signum).name))
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


class _Worker:
    def __init__(self, ctx: Any) -> None:
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker, args=(child, os.getpid()), daemon=True)
        self.proc.start()
        child.close()
        self.task: int | None = None

    def give(self, index: int | None, spec: TrialSpec | None) -> None:
        self.task = index
        self.conn.send(None if index is None else (index, spec))


def _context() -> Any:
    # fork starts a worker in milliseconds with the driver's modules already imported; the
    # driver runs no threads of its own here (no numba, no viewer).
    return multiprocessing.get_context("fork" if sys.platform.startswith("linux") else "spawn")


def _run_pool(
    specs: list[TrialSpec], n_workers: int, progress: Callable[[dict[str, Any]], None] | None
) -> TaskResults:
    res = TaskResults()
    ctx = _context()
    pending = deque(range(len(specs)))
    attempts = [0] * len(specs)
    finished: set[int] = set()
    workers: list[_Worker] = []
    error: list[BaseException] = []
    caught: list[str] = []

    def feed(w: _Worker) -> None:
        """Give `w` the next trial (or tell it to exit); a worker that died meanwhile is
        dropped and the trial goes back to the queue."""
        i = pending.popleft() if pending else None
        try:
            w.give(i, None if i is None else specs[i])
        except OSError:
            if i is not None:
                pending.appendleft(i)
            w.task = None
            return
        if i is not None:
            attempts[i] += 1

    def on_message(w: _Worker, msg: tuple) -> None:
        kind, index, payload = msg
        w.task = None
        if kind == "done":
            finished.add(index)
            res.summaries.append(payload)
            if progress:
                progress(payload)
        else:
            error.append(payload)

    def on_death(w: _Worker) -> None:
        workers.remove(w)
        w.proc.join()
        w.conn.close()
        if caught:  # it died of the signal that stops the set (Ctrl-C reaches every worker)
            return
        if w.task is not None and attempts[w.task] <= RETRIES:
            pending.appendleft(w.task)  # run it once more; a second death leaves it missing
        if pending:
            workers.append(_Worker(ctx))
            feed(workers[-1])

    with _signal_flag(caught):
        try:
            for _ in range(n_workers):
                workers.append(_Worker(ctx))
                feed(workers[-1])
            while not error and not caught and any(w.task is not None for w in workers):
                ready = wait([w.conn for w in workers] + [w.proc.sentinel for w in workers],
                             timeout=POLL_S)
                for w in list(workers):
                    if w.conn not in ready and w.proc.sentinel not in ready:
                        continue
                    msg = _receive(w)
                    if msg is not None:
                        on_message(w, msg)
                        if not error:
                            feed(w)
                    elif not w.proc.is_alive():
                        on_death(w)
        finally:
            _stop(workers, on_message)
    if error:
        raise error[0]
    res.interrupted = caught[0] if caught else None
    res.missing = [spec for i, spec in enumerate(specs) if i not in finished]
    return res


def _receive(w: _Worker) -> tuple | None:
    """The worker's next message, or None if its pipe is closed or empty."""
    try:
        if w.conn.poll():
            return w.conn.recv()
    except (EOFError, OSError):
        pass
    return None


def _stop(workers: list[_Worker], on_message: Callable[[_Worker, tuple], None]) -> None:
    """Stop workers: SIGTERM to the busy ones (they write their folders as interrupted), a
    closing message to the idle ones, SIGKILL to any still alive after `STOP_GRACE_S`. A trial
    that finished as the set stopped still counts."""
    for w in workers:
        if not w.proc.is_alive():
            continue
        if w.task is not None:
            w.proc.terminate()
        else:
            try:
                w.conn.send(None)
            except OSError:
                w.proc.terminate()
    deadline = time.monotonic() + STOP_GRACE_S
    for w in workers:
        w.proc.join(max(0.0, deadline - time.monotonic()))
        if w.proc.is_alive():
            w.proc.kill()
            w.proc.join()
        msg = _receive(w)
        if msg is not None and msg[0] == "done":
            on_message(w, msg)
        w.conn.close()
