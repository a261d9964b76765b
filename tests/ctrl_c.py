"""coopctrl's command line in a child process that a test interrupts with Ctrl-C.

A child of a test runner that was itself started in the background by a script (``cmd &``
without job control) inherits SIGINT ignored, and Python then installs no
KeyboardInterrupt handler: SIGINT would do nothing. The tests mean a terminal's Ctrl-C,
so the child restores Python's handler before it runs the command line.
"""

from __future__ import annotations

import sys

_RUN_CLI = (
    "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "from coopctrl.cli import main; sys.exit(main(sys.argv[1:]))"
)


def cli_command(*args: str) -> list[str]:
    """The argv that runs ``coopctrl ARGS`` with Ctrl-C's default handling."""
    return [sys.executable, "-c", _RUN_CLI, *args]
