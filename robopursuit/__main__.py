"""`python -m robopursuit ...`: the same command line as `robopursuit ...`."""

import sys

from robopursuit.cli import main

sys.exit(main())
