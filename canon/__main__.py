"""``python -m canon COMMAND``: the dispatcher of :mod:`canon.cli.commands`."""
import sys

from .cli.commands import main

if __name__ == "__main__":
    sys.exit(main())
