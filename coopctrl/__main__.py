"""``python -m coopctrl``: the command line (coopctrl.cli)."""

import sys

from .cli import main

sys.exit(main())
