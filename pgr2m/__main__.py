import sys

from pgr2m.cli import main

sys.exit(main())
