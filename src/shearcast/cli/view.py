# SPDX-License-Identifier: BSD-3-Clause
"""``shearcast view [PATH]``: the desktop viewer (needs the ``viewer`` extra, PySide6)."""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path
from typing import Any

from shearcast.errors import ParameterError, ShearcastError

__all__ = ["register", "run"]

_EXAMPLES = """\
examples:
  shearcast view
  shearcast view sample_data/ct_head_phantom_philips/dicom
  shearcast view /data/study --series 1.2.840.113619.2.55.3#2
  shearcast view sample_data/ct_head_phantom_philips/dicom --screenshot window.png --size 1280x860
"""


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must be WxH, e.g. 1280x860; got {text!r}") from None
    if not (200 <= w <= 8192 and 200 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"size must be within 200..8192 per side; got {text!r}")
    return (w, h)


def register(subparsers: Any) -> None:
    """Add the ``view`` subcommand."""
    parser = subparsers.add_parser(
        "view",
        help="open the desktop viewer (PySide6)",
        description=(
            "Open the desktop viewer, optionally on PATH (a DICOM folder, file or DICOMDIR, "
            "or a NIfTI/NRRD/MHA/.den/.npy volume). With --screenshot it renders the first "
            "full frame, saves a picture of the whole window and exits (off screen when "
            "there is no display)."
        ),
        epilog=_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("path", metavar="PATH", nargs="?", help="folder, file or DICOMDIR to open")
    parser.add_argument(
        "--series", metavar="UID", help="the series to open when PATH holds several"
    )
    parser.add_argument(
        "--screenshot", metavar="FILE", help="save a picture of the window and exit"
    )
    parser.add_argument(
        "--size", metavar="WxH", type=_size, help="window size in pixels, e.g. 1280x860"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Start the viewer; see :func:`shearcast.viewer.app.run`."""
    if importlib.util.find_spec("PySide6") is None:
        raise ShearcastError("the viewer needs PySide6: install shearcast[viewer]")
    if args.series is not None and args.path is None:
        raise ParameterError("--series needs a PATH")
    if args.path is not None and not Path(args.path).exists():
        raise ShearcastError(f"path {args.path!r} does not exist")
    from shearcast.viewer.app import run as run_viewer

    return run_viewer(args.path, series=args.series, screenshot=args.screenshot, size=args.size)
