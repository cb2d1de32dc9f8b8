"""Command line of `run.py`. The explorer is not built yet: this says what is available."""

from __future__ import annotations


def main(argv: list[str]) -> int:
    print("carexplore: the explorer is not built yet. Available now: the MI library")
    print("(`carexplore.mi`) and its benchmark, `python -m carexplore.bench beam`.")
    return 0
