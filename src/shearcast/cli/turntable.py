# SPDX-License-Identifier: BSD-3-Clause
"""``shearcast turntable``: a full turn about the patient's superior axis as GIF/MP4/frames."""

from __future__ import annotations

import argparse
import time

from shearcast.cli._options import (
    Progress,
    add_scene_options,
    add_volume_options,
    scene_from_args,
)

__all__ = ["register", "run"]

_EPILOG = """\
examples:
  shearcast turntable sample_data/ct_head_phantom_philips/dicom -o spin.gif --preset ct-bone
  shearcast turntable study/ -o spin.mp4 --frames 72 --fps 24 --size 640x640 --elevation 15
  shearcast turntable head.nii.gz -o frames/ --mode mip --preset mip

Frame n is rendered at azimuth start + 360 * n / frames (the anterior view first).
"""


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``turntable`` subcommand."""
    parser = subparsers.add_parser(
        "turntable",
        help="render a turn around the volume as an animated GIF, an MP4 or PNG frames",
        description="Render views all around the volume and write them as an animation.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_volume_options(parser)
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="OUT",
        help="spin.gif, spin.mp4 or a folder for PNG frames",
    )
    parser.add_argument("--frames", type=int, default=36, help="number of views (default 36)")
    parser.add_argument("--fps", type=float, default=12.0, help="frames per second (default 12)")
    parser.add_argument(
        "--start", type=float, default=0.0, metavar="DEG", help="azimuth of the first frame"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_scene_options(parser, default_size="384x384", azimuth=False)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Load once, render every view with one Renderer, stream the frames to the writer."""
    from shearcast.errors import ParameterError
    from shearcast.image import AnimationWriter
    from shearcast.render import Renderer

    if not 1 <= args.frames <= 3600:
        raise ParameterError(f"--frames must be in 1..3600, got {args.frames}")
    t0 = time.perf_counter()
    writer = AnimationWriter(args.output, fps=args.fps, background=args.background[:3])
    args.azimuth = args.start
    volume, tf, tf_label, camera, kwargs, _ = scene_from_args(args)
    renderer = Renderer(volume, tf, algorithm=args.algorithm)
    frame_ms: list[float] = []
    progress = None if args.quiet else Progress(args.frames, "turntable")
    with writer:
        for n in range(args.frames):
            image = renderer.render(camera.orbit(360.0 * n / args.frames), **kwargs)
            timing = renderer.last_timing
            assert timing is not None
            frame_ms.append(timing.frame_ms)
            writer.append(image)
            if progress is not None:
                progress.update()
    if progress is not None:
        progress.close()
    w, h = kwargs["size"]
    frame_ms.sort()
    print(f"rendered {volume!r}")
    print(
        f"  {args.frames} views, {args.algorithm}, {args.mode}, {tf_label}, {w}x{h}, "
        f"{camera.projection}"
    )
    print(
        f"  median frame {frame_ms[len(frame_ms) // 2]:.0f} ms, "
        f"total {(time.perf_counter() - t0):.1f} s"
    )
    print(f"wrote {writer.path} ({writer.kind})")
    return 0
