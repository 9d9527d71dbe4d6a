"""``python -m canon.units``: the command of :mod:`canon.matching.units`."""
import sys

from .matching.units import main

if __name__ == "__main__":
    sys.exit(main())
