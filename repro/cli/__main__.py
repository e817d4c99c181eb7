"""``python -m repro.cli``: the same command line as ``repro``."""

import sys

from repro.cli import main

sys.exit(main())
