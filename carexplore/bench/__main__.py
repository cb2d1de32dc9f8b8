"""`python -m carexplore.bench SUBCOMMAND [options]`."""

import sys

from carexplore.bench import main

sys.exit(main())
