# SPDX-License-Identifier: BSD-3-Clause
"""``shearcast render``: one picture of a volume."""

from __future__ import annotations

import argparse
import time

from shearcast.cli._options import (
    add_scene_options,
    add_volume_options,
    check_image_output,
    scene_from_args,
)
from shearcast.cli._recipe import add_recipe_option, run_recipe_command

__all__ = ["register", "run"]

_EPILOG = """\
examples:
  shearcast render sample_data/ct_head_phantom_philips/dicom -o head.png --preset ct-bone
  shearcast render study/ -o mip.png --series 1.2.840... --mode mip --preset mip --view left
  shearcast render head.npy --spacing 2,0.5,0.5 -o head.jpg --azimuth 30 --perspective

The camera orbits the volume's centre: azimuth 0, elevation 0 is the anterior view (the
patient's left on the image's right, head up); see docs/camera.md.
"""


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``render`` subcommand."""
    parser = subparsers.add_parser(
        "render",
        help="render a volume to a PNG/JPEG/TIFF image",
        description="Render a volume with a transfer function from one camera position.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_volume_options(parser)
    parser.add_argument(
        "-o", "--output", required=True, metavar="FILE", help="image file (.png, .jpg, .tif)"
    )
    add_scene_options(parser)
    add_recipe_option(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Load, render, save; print what was rendered and how long it took."""
    if args.recipe:
        return run_recipe_command(args)
    from shearcast.image import save_image
    from shearcast.render import Renderer

    t0 = time.perf_counter()
    check_image_output(args.output)
    volume, tf, tf_label, camera, kwargs, load_ms = scene_from_args(args)
    renderer = Renderer(volume, tf, algorithm=args.algorithm)
    image = renderer.render(camera, **kwargs)
    bg = kwargs["background"]
    path = save_image(image, args.output, background=bg[:3])
    timing = renderer.last_timing
    assert timing is not None
    w, h = kwargs["size"]
    print(f"rendered {volume!r}")
    print(
        f"  {args.algorithm}, {args.mode}, {tf_label}, {w}x{h}, azimuth {camera.azimuth:g}, "
        f"elevation {camera.elevation:g}, roll {camera.roll:g}, zoom {camera.zoom:g}, "
        f"{camera.projection}{'' if kwargs['shading'] else ', unshaded'}"
    )
    print(
        f"  load {load_ms:.0f} ms, preprocessing {timing.preprocess_ms:.0f} ms, "
        f"frame {timing.frame_ms:.0f} ms, total {(time.perf_counter() - t0) * 1e3:.0f} ms"
    )
    print(f"wrote {path}")
    return 0
