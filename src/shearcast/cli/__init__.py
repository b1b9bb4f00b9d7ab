# SPDX-License-Identifier: BSD-3-Clause
"""The ``shearcast`` command line: a thin layer over the public API.

Each subcommand lives in its own module ``shearcast.cli.<name>`` that defines
``register(subparsers) -> None`` (adding a parser whose ``func`` default is
``run(args) -> int``). Tests call :func:`main` with an argument list.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from collections.abc import Sequence
from typing import TextIO

from shearcast._version import __version__
from shearcast.errors import ShearcastError

__all__ = ["main"]

#: Subcommand modules, in the order ``--help`` lists them.
COMMANDS: tuple[str, ...] = ("info", "render", "turntable", "compare", "slices", "batch", "view")


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="shearcast",
        description="CPU volume rendering of CT and MR DICOM series (shear-warp and ray casting).",
        epilog="Run 'shearcast COMMAND --help' for the options and examples of each command.",
    )
    parser.add_argument("--version", action="version", version=f"shearcast {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        module = importlib.import_module(f"shearcast.cli.{name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the process exit code.

    Errors that shearcast raises on purpose are printed as one line on stderr with exit
    code 1; usage errors exit with code 2 (argparse's convention). Warnings (a corrected
    gantry tilt, a skipped broken slice, ...) are printed as one ``warning:`` line each,
    without Python source lines.
    """
    parser = build_parser()
    args = parser.parse_args(list(argv) if argv is not None else None)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    prefix = f"shearcast {args.command}"

    def show(
        message: Warning | str,
        category: type[Warning],
        filename: str,
        lineno: int,
        file: TextIO | None = None,
        line: str | None = None,
    ) -> None:
        print(f"{prefix}: warning: {message}", file=file or sys.stderr)

    try:
        with warnings.catch_warnings():
            warnings.showwarning = show
            return int(args.func(args))
    except ShearcastError as exc:
        print(f"{prefix}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{prefix}: interrupted", file=sys.stderr)
        return 130
