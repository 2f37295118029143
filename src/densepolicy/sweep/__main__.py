"""`python -m densepolicy.sweep`: the sweep's command line (cli.py)."""

import os
import sys

from .cli import main

try:
    sys.exit(main())
except BrokenPipeError:
    # The reader stopped early (`--dry-run | head`): say nothing more, as other command-line tools do.
    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    sys.exit(1)
