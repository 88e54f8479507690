"""``python -m mobipulator.cli``: the same as the ``mobipulator`` command."""

import sys

from mobipulator.cli import run

sys.exit(run())
