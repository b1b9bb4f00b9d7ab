# SPDX-License-Identifier: BSD-3-Clause
"""Command-line options shared by ``render``, ``turntable`` (and ``batch``, ``compare``,
``view``): the volume to load, the transfer function, the camera and the render keywords.

Each ``add_*`` function adds a group of options to a parser; the matching function turns the
parsed namespace into public-API objects, so every command spells them the same way.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any, NamedTuple, TextIO

from shearcast.camera import Camera
from shearcast.errors import ParameterError
from shearcast.lighting import Lighting
from shearcast.render import MODES
from shearcast.renderers import available_renderers
from shearcast.transfer import TransferFunction
from shearcast.volume import Volume

__all__ = [
    "Progress",
    "Scene",
    "add_render_options",
    "add_scene_options",
    "add_transfer_options",
    "add_view_options",
    "add_volume_options",
    "camera_from_args",
    "check_image_output",
    "load_volume",
    "parse_size",
    "parse_triple",
    "render_kwargs",
    "scene_from_args",
    "transfer_function_from_args",
]


def parse_size(text: str) -> tuple[int, int]:
    """``"WxH"`` -> ``(width, height)``."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH (e.g. 512x512), got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"width and height must be positive, got {text!r}")
    return w, h


def parse_triple(text: str) -> tuple[float, float, float]:
    """``"A,B,C"`` -> three floats."""
    try:
        a, b, c = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected three numbers A,B,C, got {text!r}") from None
    return a, b, c


def check_image_output(path: str) -> None:
    """Raise ParameterError unless ``path`` ends in an image suffix :func:`save_image` writes."""
    from shearcast.image import IMAGE_FORMATS

    if not any(str(path).lower().endswith(s) for s in IMAGE_FORMATS):
        raise ParameterError(
            f"--output must end in one of {', '.join(IMAGE_FORMATS)}, got {path!r}"
        )


# -- the volume -------------------------------------------------------------------------------


def add_volume_options(parser: argparse.ArgumentParser) -> None:
    """``PATH``, ``--series UID``, ``--spacing DZ,DY,DX`` (for .npy and .den)."""
    parser.add_argument(
        "path", metavar="PATH", help="DICOM folder, file or DICOMDIR; NIfTI, NRRD, MHA, .den, .npy"
    )
    parser.add_argument(
        "--series", metavar="UID", help="SeriesInstanceUID to load (see 'shearcast info')"
    )
    parser.add_argument(
        "--spacing",
        type=parse_triple,
        metavar="DZ,DY,DX",
        help="voxel spacing in mm for .npy and .den files, which store none",
    )


def load_volume(args: argparse.Namespace) -> Volume:
    """Load ``args.path`` with :func:`shearcast.load`."""
    import shearcast

    options: dict[str, Any] = {}
    if getattr(args, "spacing", None) is not None:
        options["spacing"] = args.spacing
    return shearcast.load(args.path, series=getattr(args, "series", None), **options)


# -- the transfer function --------------------------------------------------------------------


def add_transfer_options(parser: argparse.ArgumentParser) -> None:
    """``--preset NAME`` or ``--tf FILE.json``; ``--window CENTER,WIDTH``."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--preset",
        choices=TransferFunction.presets(),
        metavar="NAME",
        help="transfer function preset: "
        + ", ".join(TransferFunction.presets())
        + " (default: by modality, ct-bone for CT, mr-default for MR)",
    )
    group.add_argument(
        "--tf", metavar="FILE.json", help="transfer function JSON (docs/transfer_functions.md)"
    )
    parser.add_argument(
        "--window",
        metavar="CENTER,WIDTH",
        type=lambda s: tuple(float(v) for v in s.split(",")),
        help="move and stretch the transfer function to this window (value units)",
    )


def transfer_function_from_args(
    args: argparse.Namespace, volume: Volume
) -> tuple[TransferFunction, str]:
    """The transfer function the options ask for, and a short description of it."""
    if getattr(args, "tf", None):
        tf = TransferFunction.load(args.tf)
        label = str(args.tf)
    else:
        name = getattr(args, "preset", None) or TransferFunction.default_preset(volume.modality)
        tf = TransferFunction.preset(name, volume=volume)
        label = f"preset {name}"
    window = getattr(args, "window", None)
    if window is not None:
        if len(window) != 2:
            raise ParameterError(f"--window must be CENTER,WIDTH, got {window!r}")
        tf = tf.with_window(*window)
        label += f" at window {window[0]:g}/{window[1]:g}"
    return tf, label


# -- the camera -------------------------------------------------------------------------------


def add_view_options(parser: argparse.ArgumentParser, *, azimuth: bool = True) -> None:
    """``--view``, ``--azimuth``, ``--elevation``, ``--roll``, ``--zoom``, ``--pan``,
    ``--perspective``, ``--fov``."""
    group = parser.add_argument_group("view (docs/camera.md)")
    if azimuth:
        group.add_argument(
            "--view",
            choices=("anterior", "posterior", "left", "right", "superior", "inferior"),
            help="a standard view (the side of the patient seen); --azimuth/--elevation add to it",
        )
        group.add_argument(
            "--azimuth",
            type=float,
            default=0.0,
            metavar="DEG",
            help="degrees about the superior axis; 90 views the patient's left",
        )
    group.add_argument(
        "--elevation", type=float, default=0.0, metavar="DEG", help="degrees towards superior"
    )
    group.add_argument(
        "--roll", type=float, default=0.0, metavar="DEG", help="counter-clockwise image roll"
    )
    group.add_argument("--zoom", type=float, default=1.0, help="1 fits the whole volume (default)")
    group.add_argument(
        "--pan",
        type=lambda s: tuple(float(v) for v in s.split(",")),
        metavar="DX,DY",
        default=(0.0, 0.0),
        help="move the picture by fractions of the shorter side",
    )
    group.add_argument("--perspective", action="store_true", help="perspective projection")
    group.add_argument(
        "--fov", type=float, default=30.0, metavar="DEG", help="perspective field of view"
    )


def camera_from_args(args: argparse.Namespace) -> Camera:
    """The :class:`Camera` of the view options.

    ``--azimuth`` and ``--elevation`` add to the angles of ``--view``; the result is checked
    like any :class:`Camera` (an elevation outside [-90, 90] is an error, never clamped), and
    errors name the option. Call it before loading, so bad options fail fast.
    """
    az, el = 0.0, 0.0
    if getattr(args, "view", None):
        base = Camera.standard(args.view)
        az, el = base.azimuth, base.elevation
    values = {
        "--azimuth": getattr(args, "azimuth", 0.0),
        "--elevation": args.elevation,
        "--roll": args.roll,
        "--zoom": args.zoom,
        "--fov": args.fov,
    }
    for option, value in values.items():
        if not math.isfinite(value):
            raise ParameterError(f"{option} must be a finite number, got {value!r}")
    pan = tuple(args.pan)
    if len(pan) != 2 or not all(math.isfinite(v) for v in pan):
        raise ParameterError(f"--pan must be two finite numbers DX,DY, got {args.pan!r}")
    elevation = el + args.elevation
    if not -90.0 <= elevation <= 90.0:
        via = f" (--view {args.view} is at {el:g})" if getattr(args, "view", None) else ""
        raise ParameterError(
            f"--elevation must give an elevation in [-90, 90] degrees{via}, got {elevation:g}"
        )
    try:
        return Camera(
            azimuth=az + values["--azimuth"],
            elevation=elevation,
            roll=args.roll,
            zoom=args.zoom,
            pan=(pan[0], pan[1]),
            projection="perspective" if args.perspective else "parallel",
            fov=args.fov,
        )
    except ParameterError as exc:
        raise ParameterError(f"view options: {exc}") from None


# -- render keywords --------------------------------------------------------------------------


def add_render_options(
    parser: argparse.ArgumentParser, *, default_size: str = "512x512", algorithm: bool = True
) -> None:
    """``--algorithm`` (unless ``algorithm=False``), ``--mode``, ``--size``, ``--step``,
    ``--iso-value``, ``--no-shading``, lighting coefficients, ``--background``, ``--threads``."""
    group = parser.add_argument_group("rendering")
    if algorithm:
        group.add_argument(
            "--algorithm",
            default="ray-cast",
            metavar="NAME",
            help="rendering algorithm: " + ", ".join(available_renderers()),
        )
    group.add_argument(
        "--mode", choices=MODES, default="composite", help="compositing mode (default composite)"
    )
    group.add_argument(
        "--size",
        type=parse_size,
        default=parse_size(default_size),
        metavar="WxH",
        help=f"image size in pixels (default {default_size})",
    )
    group.add_argument(
        "--step",
        type=float,
        default=1.0,
        metavar="VOXELS",
        help="sample distance in voxels of the smallest spacing (default 1)",
    )
    group.add_argument(
        "--iso-value", type=float, metavar="VALUE", help="threshold for --mode isosurface"
    )
    group.add_argument("--no-shading", action="store_true", help="unlit transfer-function colours")
    group.add_argument("--ambient", type=float, default=0.2)
    group.add_argument("--diffuse", type=float, default=0.7)
    group.add_argument("--specular", type=float, default=0.3)
    group.add_argument("--shininess", type=float, default=20.0)
    group.add_argument(
        "--background",
        type=lambda s: tuple(float(v) for v in s.split(",")),
        default=(0.0, 0.0, 0.0, 1.0),
        metavar="R,G,B[,A]",
        help="0..1 (default opaque black)",
    )
    group.add_argument(
        "--threads", type=int, metavar="N", help="worker threads (default: all cores)"
    )


def render_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """Keywords for :meth:`Renderer.render` (everything but the camera)."""
    return {
        "size": args.size,
        "mode": args.mode,
        "step": args.step,
        "iso_value": args.iso_value,
        "shading": not args.no_shading,
        "lighting": Lighting(
            ambient=args.ambient,
            diffuse=args.diffuse,
            specular=args.specular,
            shininess=args.shininess,
        ),
        "background": args.background,
        "threads": args.threads,
    }


# -- everything a rendering command needs ------------------------------------------------------


def add_scene_options(
    parser: argparse.ArgumentParser,
    *,
    default_size: str = "512x512",
    algorithm: bool = True,
    azimuth: bool = True,
) -> None:
    """The transfer-function, view and rendering options of ``render``-like commands."""
    add_transfer_options(parser)
    add_view_options(parser, azimuth=azimuth)
    add_render_options(parser, default_size=default_size, algorithm=algorithm)


class Scene(NamedTuple):
    """What :func:`scene_from_args` built: the loaded volume and how to render it."""

    volume: Volume
    transfer_function: TransferFunction
    transfer_label: str
    camera: Camera
    render_kwargs: dict[str, Any]
    load_ms: float


def scene_from_args(args: argparse.Namespace) -> Scene:
    """Check the view options (before loading, so bad ones fail fast), load the volume and
    build its transfer function and render keywords."""
    camera = camera_from_args(args)
    t0 = time.perf_counter()
    volume = load_volume(args)
    load_ms = (time.perf_counter() - t0) * 1e3
    tf, label = transfer_function_from_args(args, volume)
    return Scene(volume, tf, label, camera, render_kwargs(args), load_ms)


class Progress:
    """A one-line progress bar on a terminal stream: ``label [#####.....] 12/36 3.1 s``.

    Redraws in place on a terminal; elsewhere (a log file, a test) prints only the last state.
    """

    def __init__(
        self, total: int, label: str = "", *, stream: TextIO | None = None, width: int = 30
    ) -> None:
        self.total = max(1, int(total))
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.done = 0
        self.start = time.perf_counter()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def line(self) -> str:
        filled = round(self.width * self.done / self.total)
        elapsed = time.perf_counter() - self.start
        eta = elapsed / self.done * (self.total - self.done) if self.done else 0.0
        return (
            f"{self.label} [{'#' * filled}{'.' * (self.width - filled)}] {self.done}/{self.total} "
            f"{elapsed:.1f} s"
            + (f", {eta:.1f} s left" if self.done < self.total and self.done else "")
        )

    def update(self, n: int = 1) -> None:
        self.done = min(self.total, self.done + n)
        if self._tty:
            self.stream.write("\r" + self.line())
            self.stream.flush()

    def close(self) -> None:
        self.stream.write(("\r" if self._tty else "") + self.line() + "\n")
        self.stream.flush()
