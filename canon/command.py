"""The shape every ``main(argv=None)`` of a canon command shares: parse the arguments, run,
and turn the errors a user can cause (a missing file, a bad option) into a message on stderr
and exit status 2 instead of a traceback."""
from __future__ import annotations

import argparse
import sys
from typing import Callable


def run_command(parser: argparse.ArgumentParser, run: Callable[[argparse.Namespace], int | None],
                argv=None, errors: tuple[type[BaseException], ...] = (ValueError,),
                prefix: str = "error") -> int:
    """``run(parser.parse_args(argv))`` -> its exit status (None counts as 0); an exception
    of ``errors`` is printed as ``"{prefix}: {message}"`` on stderr and gives 2."""
    args = parser.parse_args(argv)
    try:
        return run(args) or 0
    except errors as e:
        print(f"{prefix}: {e}", file=sys.stderr)
        return 2
