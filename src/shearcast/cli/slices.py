# SPDX-License-Identifier: BSD-3-Clause
"""``shearcast slices``: export reformatted axial/coronal/sagittal planes as images."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from shearcast.cli._options import parse_size
from shearcast.errors import ParameterError

__all__ = ["add_slice_options", "int_at_least", "register", "run", "slice_options"]

_EPILOG = """\
examples:
  shearcast slices sample_data/ct_head_phantom_philips/dicom -o out --preset brain
  shearcast slices study/ -o out --series 1.2.840... --plane all --every 4 --letters
  shearcast slices head.nii.gz -o out --plane coronal --raw16 --format tiff

Planes are sampled on a patient-aligned grid with square pixels (radiological conventions:
axial and coronal show the patient's right on the image's left; sagittal shows anterior on
the left; superior is up). Files are DIR/<plane>_<index>.<format>.
"""


def parse_window(text: str) -> tuple[float, float]:
    """``"CENTER,WIDTH"`` -> ``(center, width)``."""
    try:
        c, w = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected CENTER,WIDTH (e.g. 40,80), got {text!r}"
        ) from None
    return c, w


def int_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse ``type`` accepting integers ``>= minimum``."""

    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            n = minimum - 1
        if n < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}")
        return n

    return parse


def add_slice_options(parser: argparse.ArgumentParser, *, prefix: str = "") -> None:
    """Add the slice-export options (shared by ``slices`` and ``batch``).

    With ``prefix="slices-"`` the options become ``--slices-plane`` etc.
    """
    from shearcast.slices import FORMATS, PLANES, WINDOW_PRESETS

    dest = prefix.replace("-", "_")

    def add(target: argparse._ActionsContainer, name: str, **kwargs: Any) -> None:
        target.add_argument(f"--{prefix}{name}", dest=f"{dest}{name}", **kwargs)

    add(parser, "plane", choices=(*PLANES, "all"), default="axial",
        help="which planes to export (default: axial)")  # fmt: skip
    group = parser.add_mutually_exclusive_group()
    add(group, "window", type=parse_window, metavar="CENTER,WIDTH",
        help="display window in the volume's units (HU for CT)")  # fmt: skip
    add(group, "preset", choices=(*WINDOW_PRESETS, "auto"),
        help="named window; 'auto' (default) uses the file's own window, "
        "else the 1st..99th percentile")  # fmt: skip
    add(parser, "every", type=int_at_least(1), default=1, metavar="N",
        help="keep every N-th plane (default: 1)")  # fmt: skip
    add(parser, "format", choices=FORMATS, default="png", help="image format (default: png)")
    add(parser, "size", type=parse_size, metavar="WxH",
        help="output size; the volume is fitted in with its aspect ratio kept")  # fmt: skip
    add(parser, "letters", action="store_true",
        help="burn orientation letters (L R A P S I) into the edges")  # fmt: skip
    add(parser, "raw16", action="store_true",
        help="write 16-bit raw values (value + offset, offset 32768 when the volume has "
        "negative values) instead of windowed 8-bit grey")  # fmt: skip


def slice_options(args: argparse.Namespace, *, prefix: str = "") -> dict[str, Any]:
    """The keyword arguments of :func:`shearcast.slices.export_slices` from parsed options."""
    dest = prefix.replace("-", "_")
    options = {
        name: getattr(args, f"{dest}{name}")
        for name in ("window", "preset", "every", "format", "size", "letters", "raw16")
    }
    options["planes"] = getattr(args, f"{dest}plane")
    if options["raw16"] and options["format"] == "jpg":
        raise ParameterError("--raw16 needs --format png or tiff (JPEG holds 8 bits)")
    return options


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``slices`` subcommand."""
    parser = subparsers.add_parser(
        "slices",
        help="export axial/coronal/sagittal planes as PNG/JPEG/TIFF images",
        description="Export reformatted planes of a series as images, window/level applied.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("path", help="DICOM folder or file, or a volume file")
    parser.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--series", metavar="UID", help="SeriesInstanceUID when PATH holds several")
    add_slice_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Load the series and write its planes; print how many files were written."""
    import shearcast
    from shearcast.slices import export_slices

    options = slice_options(args)
    volume = shearcast.load(args.path, series=args.series)
    written = export_slices(volume, args.output, **options)
    print(f"wrote {len(written)} images to {args.output}")
    return 0
