"""Run the command line: ``python -m pgr2m.cli``."""

import sys

from pgr2m.cli import main

sys.exit(main())
