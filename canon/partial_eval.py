"""``python -m canon.partial_eval``: the command of :mod:`canon.evaluation.partial`."""
import sys

from .evaluation.partial import main

if __name__ == "__main__":
    sys.exit(main())
