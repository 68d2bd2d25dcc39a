"""Command-line mistakes as one line and exit 2: the parser of ``mas-sync`` and the spawner."""

from __future__ import annotations

import argparse
import math
from typing import NoReturn

from ..core.codes import EXIT_USAGE


class OneLineParser(argparse.ArgumentParser):
    """
    An ``ArgumentParser`` whose errors are one line on stderr and exit status 2.

    argparse prints the whole usage before its error; with a dozen options that is a screen
    in which the one line that matters is the last.  Here the line names the command, the
    mistake and where the usage is.  Subparsers made by ``add_subparsers`` are of this class
    too.
    """

    def error(self, message: str) -> NoReturn:
        """Print ``PROG: error: MESSAGE (PROG --help)`` and exit with `EXIT_USAGE`."""
        self.exit(EXIT_USAGE, f'{self.prog}: error: {message} (see {self.prog} --help)\n')


def finite_float(text: str) -> float:
    """Argument type: a finite float (argparse's ``float`` takes nan, inf and 1e400)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'invalid number: {text!r}')
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f'{text!r} is not a finite number')
    return value
