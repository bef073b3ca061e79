"""`python -m soaprl` runs the command-line interface."""

import sys

try:
    from soaprl.cli.main import run
except KeyboardInterrupt:  # Ctrl-C while the interpreter is still importing: nothing started
    print("interrupted: nothing was recorded yet", file=sys.stderr)
    sys.exit(130)

run()
