"""Running many trials on local worker processes: the execution half of a comparison or sweep.

`run_local` runs `runner.run_trial` for every spec, in this process (`workers == 1`) or on a
process pool, and returns what finished; `TaskResults.missing` lists what did not.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any

from carexplore.app.runner import TrialSpec, run_trial
from carexplore.errors import UserError


@dataclass
class TaskResults:
    """The summaries of the trials that finished, the specs of those that did not, and why the
    set stopped early (`interrupted`: None when it ran to the end)."""

    summaries: list[dict[str, Any]] = field(default_factory=list)
    missing: list[TrialSpec] = field(default_factory=list)
    interrupted: str | None = None


def run_local(
    specs: list[TrialSpec],
    workers: int,
    progress: Callable[[dict[str, Any]], None] | None = None,
) -> TaskResults:
    """Run every spec; `progress` is called with each summary as it arrives."""
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    res = TaskResults()
    if workers == 1:
        for spec in specs:
            res.summaries.append(run_trial(spec))
            if progress:
                progress(res.summaries[-1])
        return res
    # Worker processes share the numba on-disk cache, so JIT compiles happen once.
    with ProcessPoolExecutor(max_workers=min(workers, len(specs), os.cpu_count() or 1)) as pool:
        futures = [pool.submit(run_trial, spec) for spec in specs]
        for fut in as_completed(futures):
            res.summaries.append(fut.result())
            if progress:
                progress(res.summaries[-1])
    return res
