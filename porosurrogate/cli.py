"""The ``porosurrogate`` command: argparse subcommands, one module each in ``commands/``.

Each command module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``.  A ``ParameterError`` becomes a one-line message on
standard error and exit status 2; a solver failure (``ConvergenceError``, which
names the step that diverged) is printed on standard error with exit status 1; a closed
standard output (``porosurrogate query ... | head``) ends the command quietly, status 141.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from .fom.newton import ConvergenceError
from .params import ParameterError

COMMANDS = ["query", "map", "train_gp", "validate", "relax", "relax_sweep", "bearing", "sweep", "generate", "dataset",
            "train_rom", "rom"]
BROKEN_PIPE = 141  # 128 + SIGPIPE: the status a shell reports for a tool stopped by a closed pipe


def _modules():
    for name in COMMANDS:  # an import error in a command module is the user's to see, never skipped
        yield importlib.import_module(f".commands.{name}", __package__)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit status 2 (argparse's convention)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="porosurrogate", description=__doc__.splitlines()[0])
    from . import __version__

    parser.add_argument("--version", action="version", version=f"porosurrogate {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for mod in _modules():
        p = sub.add_parser(mod.NAME, help=mod.HELP.replace("%", "%%"), description=mod.HELP)  # help is %-formatted
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except ParameterError as exc:
        print(f"porosurrogate {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ConvergenceError as exc:
        print(f"porosurrogate {args.command}: solver failed: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # the reader of standard output went away (``... | head``): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # the exit's flush would raise again
        return BROKEN_PIPE


if __name__ == "__main__":
    sys.exit(main())
