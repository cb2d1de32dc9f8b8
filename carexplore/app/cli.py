"""Command line of `run.py`.

    python run.py [SCENARIO] [--method M[,M...]] [--seed N] [--duration S] [--out DIR]
                  [--time-methods LIST|all] [--quiet] [--spawn] [--force]
    python run.py review DIR [--video] [--speedup X]
    python run.py W1,W2,... --method M1,M2 --trials N    (a sweep over worlds)

SIGINT, SIGTERM and SIGHUP stop a run (or a set of trials) cleanly: its files are complete, one
line says where they are, and the exit status is 128 + the signal's number (130, 143, 129).

Bad input (an unknown world or method, a negative duration, a malformed file) prints one line
naming the problem and exits with status 2, before anything is written.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from carexplore.errors import Interrupted, UserError

DEFAULT_SCENARIO = "lab"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        raise UserError(f"{message} (see `python run.py --help`)")


def _comma_list(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def build_parser() -> argparse.ArgumentParser:
    from carexplore.methods import EXPLORE_METHODS, INFO_METHODS

    p = _Parser(
        prog="run.py",
        description="Explore a simulated world with a 1/10-scale car (or the §VI.B ground robot), "
        "choosing paths by mutual information. `python run.py review DIR` summarises a finished "
        "run.",
    )
    p.add_argument(
        "scenario",
        nargs="?",
        default=DEFAULT_SCENARIO,
        help="a name in worlds/ or a path to a TOML or ROS map .yaml, or a comma list of "
        "them for a sweep over worlds (OUT/sweep.json, sweep.md, one comparison per world); "
        "a folder stands for the world files in it "
        f"(default: {DEFAULT_SCENARIO})",
    )
    p.add_argument(
        "--method",
        default=None,
        help=f"exploration method, or a comma list to run each: {', '.join(EXPLORE_METHODS)} "
        "(default: the scenario's, approx-fsmi)",
    )
    p.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="simulated seconds (default: the scenario's duration_s)",
    )
    p.add_argument("--out", default="runs", help="output folder (default: runs/)")
    p.add_argument(
        "--time-methods",
        default="",
        help="also evaluate these MI methods on the same poses and beams at every replan "
        f"and time them: a comma list of {', '.join(INFO_METHODS)}, or `all` (every one but "
        "the slow julian)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar; one line per run")
    p.add_argument("--spawn", action="store_true", help="also open a live rerun viewer")
    p.add_argument(
        "--force",
        action="store_true",
        help="overwrite an existing run folder instead of adding a suffix",
    )
    p.add_argument("--no-record", action="store_true", help="skip the rerun recording")
    p.add_argument(
        "--set", action="append", default=[], metavar="SECTION.KEY=VALUE", dest="settings",
        help="a scenario key over the file's, as in a file (TOML value, angles in degrees), "
        "e.g. planner.plan_ahead=true; repeat for more; every run and world gets it",
    )
    p.add_argument(
        "--trials",
        type=int,
        default=None,
        help="run every method this many times (seeds SEED, SEED+1, ...) and write "
        "OUT/<scenario>_comparison/ with tables and figures",
    )
    p.add_argument(
        "--workers", type=int, default=1, help="parallel worker processes for --trials (default 1)"
    )
    p.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="run the trials as Ray tasks: a cluster address, `auto` (an existing "
        "cluster) or `local` (start one here); needs the extra carexplore[cluster]",
    )
    return p


def build_review_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="run.py review",
        description="Summarise a finished run folder: its summary, a timing table, and "
        "review.png (the final map with the ground-truth walls and the path).",
    )
    p.add_argument("dir", metavar="DIR", help="a run folder (holding summary.json)")
    return p


def _review(argv: list[str]) -> int:
    if not argv:
        raise UserError("usage: python run.py review DIR (one run folder)")
    args = build_review_parser().parse_args(argv)
    from carexplore.app.review import review

    print(review(Path(args.dir)))
    return 0


def _check_job(args: argparse.Namespace, methods: list[str], worlds: list[str]) -> None:
    """Options that would do nothing are errors (one line, exit 2)."""
    seen: set[str] = set()
    for m in methods:
        if m in seen:
            raise UserError(f"--method names {m} twice; name each method once")
        seen.add(m)
    if args.workers < 1:
        raise UserError(f"--workers must be >= 1, got {args.workers}")
    if args.workers > 1 and args.trials is None and args.ray is None and len(worlds) == 1:
        what = "a single run" if len(methods) == 1 else "runs without --trials (they run in turn)"
        raise UserError(
            f"--workers {args.workers} on {what} does nothing: it runs the trials of --trials "
            "in parallel (add --trials K, or drop --workers)"
        )


def _run(argv: list[str]) -> int:
    if argv[:1] == ["review"]:
        return _review(argv[1:])

    from carexplore.app.runner import TrialSpec, format_summary, run_trial
    from carexplore.methods import INFO_METHODS, SLOW_METHODS, validate_methods
    from carexplore.sim.scenario import expand_worlds, load_scenario, with_settings

    args = build_parser().parse_args(argv)
    worlds = _comma_list(args.scenario)
    expanded = expand_worlds(worlds, "SCENARIO")  # a folder: its world files
    if expanded != worlds:
        worlds = expanded
        if len(worlds) == 1:
            args.scenario = worlds[0]
    names = worlds if len(worlds) > 1 else [args.scenario]
    # every world loaded once and failing early, before any file is written
    scenario = [with_settings(load_scenario(w), args.settings) for w in names][0]
    methods = _comma_list(args.method) if args.method else [scenario.mi.method]
    if not methods:
        raise UserError("--method is empty: give one method or a comma list")
    validate_methods(methods)
    if args.time_methods.strip() == "all":
        # julian only when named: at ~0.5 s per location it would turn each replan into minutes.
        time_methods = [m for m in INFO_METHODS if m not in SLOW_METHODS]
    else:
        time_methods = _comma_list(args.time_methods)
        validate_methods(time_methods, allow_frontier=False)
    if args.duration is not None and not args.duration > 0:
        raise UserError(
            f"--duration must be a positive number of simulated seconds, got {args.duration}"
        )
    seed = scenario.seed if args.seed is None else args.seed
    if seed < 0:
        raise UserError(f"--seed must be >= 0, got {seed}")

    _check_job(args, methods, worlds)
    if args.trials is not None or args.ray is not None or len(worlds) > 1:
        return _compare(args, methods, time_methods, seed, worlds)
    finished: list[str] = []
    for method in methods:
        spec = TrialSpec(
            scenario=str(args.scenario),
            method=method,
            seed=seed,
            out_dir=args.out,
            duration_s=args.duration,
            time_methods=tuple(time_methods),
            quiet=args.quiet,
            spawn=args.spawn,
            force=args.force,
            record=not args.no_record,
            settings=tuple(args.settings),
        )
        try:
            summary = run_trial(spec)
        except Interrupted as exc:
            if exc.run_dir is None and finished:  # between runs: say where the earlier ones are
                exc.detail = f"the finished runs are in {', '.join(finished)}"
            raise
        finished.append(summary["run_dir"])
        if args.quiet:
            print(
                f"{summary['run_dir']}: {summary['status']}, explored "
                f"{100 * summary['explored_fraction']:.1f}%, path {summary['path_length_m']:.1f} m"
            )
        else:
            print(format_summary(summary))
    return 0


class _ReviewParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:
        raise UserError(f"usage: python run.py review DIR [--video] [--speedup X] ({message})")


def _review(argv: list[str]) -> int:
    rp = _ReviewParser(
        prog="run.py review",
        description="Summarise a finished run folder (text + review.png); --video also renders "
        "the exploration from its recording.",
    )
    rp.add_argument("dir", help="a run folder")
    rp.add_argument(
        "--video",
        action="store_true",
        help="render DIR/exploration.mp4 (or .gif without an mp4 encoder) from recording.rrd",
    )
    rp.add_argument(
        "--speedup", type=float, default=4.0, help="video speed-up over simulated time (default 4)"
    )
    args = rp.parse_args(argv)
    if not args.speedup > 0:
        raise UserError(f"--speedup must be a positive number, got {args.speedup}")
    from carexplore.app.review import review

    run_dir = Path(args.dir)
    print(review(run_dir))
    if args.video:
        from carexplore.app.video import render_video

        print(f"video: {render_video(run_dir / 'recording.rrd', speedup=args.speedup)}")
    return 0


def _progress_bar(total: int, quiet: bool):  # noqa: ANN202 - (callback, close)
    """One progress bar over a whole trial set (done/total, ETA); the callback takes a summary."""
    if quiet:
        return None, lambda: None
    if not sys.stderr.isatty():  # a log: one plain line per finished trial, no bar redraws
        import time

        done, start = [0], time.monotonic()

        def line(summary: dict) -> None:
            done[0] += 1
            eta = (time.monotonic() - start) / done[0] * (total - done[0])
            print(
                f"[{done[0]}/{total}, ETA {eta:.0f} s] {summary['scenario']} {summary['method']} "
                f"seed {summary['seed']}: {summary['status']}, explored "
                f"{100 * summary['explored_fraction']:.1f}%, {summary['wall_time_s']:.0f} s wall",
                file=sys.stderr,
                flush=True,
            )

        return line, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=total, unit="run", desc="trials", dynamic_ncols=True)

    def progress(summary: dict) -> None:
        bar.update(1)
        bar.set_postfix_str(
            f"last: {summary['scenario']} {summary['method']} seed {summary['seed']} "
            f"{100 * summary['explored_fraction']:.0f}%"
        )

    return progress, bar.close


def _compare(
    args: argparse.Namespace,
    methods: list[str],
    time_methods: list[str],
    seed: int,
    worlds: list[str],
) -> int:
    from carexplore.app.comparison import run_comparison
    from carexplore.app.sweep import run_sweep

    trials = 1 if args.trials is None else args.trials
    if trials < 1:
        raise UserError(f"--trials must be >= 1, got {trials}")
    progress, close = _progress_bar(trials * len(methods) * len(worlds), args.quiet)
    common = dict(
        workers=args.workers,
        ray_address=args.ray,
        progress=progress,
        duration_s=args.duration,
        time_methods=tuple(time_methods),
        quiet=True,
        force=args.force,
        record=not args.no_record,
        settings=tuple(args.settings),
    )
    try:
        if len(worlds) > 1:
            outcome = run_sweep(worlds, methods, trials, seed, args.out, **common)
        else:
            outcome = run_comparison(str(args.scenario), methods, trials, seed, args.out, **common)
    except Interrupted as exc:  # stopped outside the task set's own handling
        if not exc.detail:
            exc.detail = (f"the run folders under {args.out} hold what was recorded so far; "
                          "no comparison was written")
        raise
    finally:
        close()
    if len(worlds) > 1:
        if not args.quiet:
            print(outcome.folder.with_suffix(".md").read_text())
        print(f"sweep written to {outcome.folder} ({outcome.status})")
    else:
        if not args.quiet:
            print((outcome.folder / "comparison.md").read_text())
        print(f"comparison written to {outcome.folder} ({outcome.status})")
    if outcome.interrupted:  # what finished is written (status "partial"); one line, 128 + N
        raise Interrupted(
            outcome.interrupted,
            f"{len(outcome.missing)} trial(s) missing; what finished is in {outcome.folder} "
            '(status "partial")',
        )
    return 0


def _interrupt_line(exc: Interrupted) -> str:
    """The one true line about an interruption: what holds the files, if anything does."""
    if exc.detail:
        where = exc.detail
    elif exc.run_dir is not None:
        where = f'{exc.run_dir} holds what was recorded so far (summary status "interrupted")'
    else:
        where = "no run folder had been created yet"
    return f"run.py: interrupted by {exc.signal_name}; {where}"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    warnings.simplefilter("default")
    from carexplore.app.runner import interrupt_signals

    try:
        with interrupt_signals():
            return _run(argv)
    except UserError as exc:
        print(f"run.py: error: {exc}", file=sys.stderr)
        return 2
    except Interrupted as exc:
        print(_interrupt_line(exc), file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:  # SIGINT before our handler was installed
        print(_interrupt_line(Interrupted("SIGINT")), file=sys.stderr)
        return 130
