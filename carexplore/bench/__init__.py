"""Benchmarks: ``python -m carexplore.bench SUBCOMMAND [options]``.

Each subcommand lives in its own module, registered in :data:`SUBCOMMANDS` as
``name -> (module, one-line help)``. The module defines ``add_arguments(parser)`` and
``run(args) -> int``; it is imported only when its subcommand runs, so one benchmark's imports
never slow down or break another. A benchmark prints a table and writes CSV (and figures) under
``--out``; it never asserts a time.

    python -m carexplore.bench beam [--trials N] [--out DIR]    # Fig. 2 / §VI.A, single beams
    python -m carexplore.bench location [--out DIR]             # §VI.C, per sensor location
    python -m carexplore.bench replan [--quality] [--out DIR]   # planning cost vs node limit
    python -m carexplore.bench worlds [--seeds 0,1] [--out DIR] # every world, MI vs frontier
    python -m carexplore.bench oracle [--worlds W] [--out DIR]  # the drive an oracle needs
    python -m carexplore.bench paired BASE NEW [--out DIR]      # two benches, pair by pair
"""

from __future__ import annotations

import argparse
import importlib
import sys

SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "beam": (
        "carexplore.bench.beam",
        "accuracy and speed of every MI method on single beams (Fig. 2, §VI.A)",
    ),
    "location": (
        "carexplore.bench.location",
        "cost per sensor location of every MI method on identical tree poses (§VI.C)",
    ),
    "replan": (
        "carexplore.bench.replan",
        "tree growth and scoring time against the RRT* node limit (and --quality runs)",
    ),
    "worlds": (
        "carexplore.bench.worlds",
        "every shipped world with approx-fsmi and frontier: coverage, collisions, recoveries",
    ),
    "oracle": (
        "carexplore.bench.oracle",
        "the drive an oracle that knew the map needs to see most of it (--cover), by the budget",
    ),
    "paired": (
        "carexplore.bench.paired",
        "two bench worlds results, run by run: paired differences, Wilcoxon p, d90 ratios",
    ),
}


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (usage errors exit 2 with `prog: error: message`; --help
    still prints the full usage). An option the chosen subcommand does not take is such an
    error, naming the subcommand."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(selected: str | None = None) -> argparse.ArgumentParser:
    """The parser; only the `selected` subcommand's module is imported to add its options, so
    each subcommand's --help lists its own options only."""
    parser = _Parser(prog="python -m carexplore.bench", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="SUBCOMMAND", parser_class=_Parser
    )
    for name, (module, help_text) in SUBCOMMANDS.items():
        sp = sub.add_parser(name, help=help_text, description=help_text)
        if name == selected:
            importlib.import_module(module).add_arguments(sp)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    selected = argv[0] if argv and argv[0] in SUBCOMMANDS else None
    parser = build_parser(selected)
    args, extra = parser.parse_known_args(argv)
    if extra:
        prog = f"{parser.prog} {args.command}"
        parser.exit(
            2,
            f"{prog}: error: {' '.join(extra)}: not an option of {args.command} "
            f"(its options: {prog} --help)\n",
        )
    module = importlib.import_module(SUBCOMMANDS[args.command][0])
    return int(module.run(args))
