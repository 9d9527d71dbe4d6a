"""``python -m data_tools.symmetry ...`` (see :func:`data_tools.symmetry.cli.main`)."""
import sys

from .cli import main

sys.exit(main())
