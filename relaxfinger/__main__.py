"""``python -m relaxfinger``: the command line (see :mod:`relaxfinger.cli`)."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
