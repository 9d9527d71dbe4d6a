"""``python -m canon.frame``: the command of :mod:`canon.training.frame`."""
import sys

from .training.frame import main

if __name__ == "__main__":
    sys.exit(main())
