"""Run the command line: ``python -m pgr2m``."""

import sys

from pgr2m.cli import entry

sys.exit(entry())
