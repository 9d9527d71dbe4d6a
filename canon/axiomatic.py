"""``python -m canon.axiomatic``: the command of :mod:`canon.cli.axiomatic`."""
import sys

from .cli.axiomatic import main

if __name__ == "__main__":
    sys.exit(main())
