"""``python -m canon.train``: the command of :mod:`canon.training.loop`."""
import sys

from .training.loop import main

if __name__ == "__main__":
    sys.exit(main())
