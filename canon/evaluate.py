"""``python -m canon.evaluate``: the command of :mod:`canon.evaluation.evaluate`."""
import sys

from .evaluation.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
