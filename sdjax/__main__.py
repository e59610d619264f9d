"""``python -m sdjax`` and the ``sdjax`` command (``main``).

Until the command line has imported JAX (seconds) and put its own handlers in place,
SIGINT and SIGTERM end the process at once with a line and the shell's code (130, 143):
nothing has been read or written yet, and an exception raised in the middle of an import
would end in a traceback (or worse, inside a C extension).
"""

import os
import signal
import sys


def _stopped_while_starting(signum, frame):
    print(f"sdjax: stopped by {signal.Signals(signum).name} while starting; nothing was written", file=sys.stderr)
    os._exit(128 + signum)


for _sig in (signal.SIGINT, signal.SIGTERM):
    signal.signal(_sig, _stopped_while_starting)

from sdjax.cli import run  # noqa: E402


def main() -> int:
    return run()


if __name__ == "__main__":
    sys.exit(main())
