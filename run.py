"""Thin entry point: `python run.py [SCENARIO] [options]` (see README.md)."""

import sys

from carexplore.app.cli import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
