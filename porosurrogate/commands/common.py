"""Helpers shared by the subcommands: JSON output, atomic writes, common options."""

from __future__ import annotations

import json
import math
import os
import stat
import sys
import tempfile

import numpy as np


def atomic_write(path: str, write) -> None:
    """Call ``write(tmp_path)`` then rename onto ``path``: never leaves a partial file.  A path
    that is a device or a pipe (``--json /dev/null``, ``/dev/stdout``) is written in place:
    renaming onto it would replace the device with a regular file."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        mode = 0
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) or stat.S_ISFIFO(mode):
        write(path)
        return
    directory = os.path.dirname(os.path.abspath(path)) or "."
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=os.path.splitext(path)[1], dir=directory)
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; a result file is the user's usual mode
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def _jsonable(o, strict: bool):
    """``o`` with numpy arrays and scalars as Python lists and numbers; with ``strict`` every
    non-finite float (a failed point's NaN, an infinite relative error) as None: JSON has no NaN or
    Infinity, and strict parsers (jq, JavaScript's JSON.parse) refuse Python's extension."""
    if isinstance(o, dict):
        return {k: _jsonable(v, strict) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v, strict) for v in o]
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist(), strict)
    if isinstance(o, np.generic):
        return _jsonable(o.item(), strict)
    if strict and isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def write_json(path: str, data: dict, strict: bool = True) -> None:
    """Write ``data`` as JSON to ``path``, or to standard output for ``-``: strict JSON (NaN and
    infinities as null) for users' outputs; ``strict=False`` keeps Python's NaN / Infinity, for
    the package's own files that must read back equal (a run folder's campaign options)."""
    text = json.dumps(_jsonable(data, strict), indent=1, allow_nan=not strict)
    if path == "-":
        sys.stdout.write(text + "\n")
        return

    def w(tmp):
        with open(tmp, "w") as fh:
            fh.write(text + "\n")

    atomic_write(path, w)


def add_common_output(parser, plot: str | None = None):
    """--json, --quiet and, where ``plot`` says what the figure shows, --plot PATH."""
    parser.add_argument("--json", metavar="PATH", help="write the result as JSON (SI units); '-' for standard output")
    if plot:
        parser.add_argument("--plot", metavar="PATH", help=f"write a PNG figure: {plot}")
    parser.add_argument("--quiet", action="store_true", help="no progress bars or summary")


def add_param_option(parser):
    parser.add_argument(
        "--param", action="append", metavar="NAME=VALUE", default=[],
        help="override a material parameter by field name (shear_modulus, bulk_modulus, alpha, chi, "
             "porosity, viscosity, kappa), SI units; repeatable",
    )


def add_solver_option(parser):
    parser.add_argument("--solver", default="auto", choices=["auto", "pardiso", "mumps", "superlu"],
                        help="sparse direct solver (default: auto = PARDISO if installed, else SuperLU)")


def report(args, text: str) -> None:
    """Human summary on standard error unless --quiet or JSON goes to standard output."""
    if not args.quiet:
        print(text, file=sys.stderr if args.json == "-" else sys.stdout)
