"""``python -m relaxfinger.cli``: the command line (see :mod:`relaxfinger.cli`)."""

from . import main

if __name__ == "__main__":
    raise SystemExit(main())
