# SPDX-License-Identifier: BSD-3-Clause
"""``shearcast compare``: every algorithm on the same view, side by side, with their costs."""

from __future__ import annotations

import argparse
import json
import math

from shearcast.cli._options import (
    add_scene_options,
    add_volume_options,
    check_image_output,
    scene_from_args,
)

__all__ = ["register", "run"]

_EPILOG = """\
examples:
  shearcast compare sample_data/ct_head_phantom_philips/dicom -o cmp.png --preset ct-bone
  shearcast compare head/ -o cmp.png --frames 20 --size 512x512 --azimuth 30 --json
  shearcast compare head/ -o cmp.png --algorithms shear-warp,ray-cast --mode mip --preset mip

Every registered algorithm (shear-warp, ray casting and any plug-in) renders the same view
with the same transfer function, lighting and size. The figure shows the renderings, their
differences to the quality reference (the ray caster at --reference-step, amplified by
--diff-gain) and a caption per algorithm; the same numbers are printed, with PSNR and SSIM
against the reference.
"""


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``compare`` subcommand."""
    parser = subparsers.add_parser(
        "compare",
        help="render one view with every algorithm and compare speed and quality",
        description="Render the same view with every registered algorithm, side by side.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_volume_options(parser)
    parser.add_argument(
        "-o", "--output", required=True, metavar="FILE", help="figure (.png, .jpg, .tif)"
    )
    add_scene_options(parser, default_size="256x256", algorithm=False)
    group = parser.add_argument_group("comparison")
    group.add_argument(
        "--algorithms",
        metavar="A,B,...",
        type=lambda s: [v.strip() for v in s.split(",") if v.strip()],
        help="algorithms to compare (default: every registered one)",
    )
    group.add_argument(
        "--frames", type=int, default=5, metavar="N", help="timed frames per algorithm (5)"
    )
    group.add_argument(
        "--warmup", type=int, default=1, metavar="N", help="untimed frames first (1)"
    )
    group.add_argument(
        "--reference-step",
        type=float,
        default=0.25,
        metavar="VOXELS",
        help="the quality reference's ray-casting step (0.25)",
    )
    group.add_argument(
        "--diff-gain", type=float, default=4.0, metavar="K", help="difference amplification (4)"
    )
    group.add_argument("--json", action="store_true", help="print the numbers as one JSON document")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Load, compare, write the figure and print the numbers."""
    from shearcast.compare import compare
    from shearcast.errors import ParameterError
    from shearcast.image import save_image

    check_image_output(args.output)
    if not (math.isfinite(args.diff_gain) and args.diff_gain > 0):
        raise ParameterError(f"--diff-gain must be finite and positive, got {args.diff_gain!r}")
    volume, tf, tf_label, camera, kwargs, _ = scene_from_args(args)
    size = kwargs.pop("size")
    result = compare(
        volume,
        tf,
        camera=camera,
        size=size,
        algorithms=args.algorithms,
        frames=args.frames,
        warmup=args.warmup,
        reference_step=args.reference_step,
        **kwargs,
    )
    path = save_image(result.figure(diff_gain=args.diff_gain), args.output)
    if args.json:
        doc = result.to_dict()
        doc["volume"] = repr(volume)
        doc["transfer_function"] = tf_label
        doc["output"] = str(path)
        print(json.dumps(doc, indent=2))
        return 0
    w, h = size
    print(f"compared {volume!r}")
    print(f"  {args.mode}, {tf_label}, {w}x{h}, {args.frames} frames after {args.warmup} warm-up")
    print(f"  quality reference: ray-cast at step {args.reference_step:g}")
    header = f"  {'algorithm':<14} {'median ms':>10} {'min ms':>8} {'preproc ms':>10} "
    print(header + f"{'memory MiB':>10} {'PSNR dB':>8} {'SSIM':>7}")
    for r in result.results:
        p = "inf" if math.isinf(r.psnr) else f"{r.psnr:.2f}"
        print(
            f"  {r.algorithm:<14} {r.median_ms:>10.2f} {r.min_ms:>8.2f} {r.preprocess_ms:>10.1f} "
            f"{r.memory_bytes / 2**20:>10.1f} {p:>8} {r.ssim:>7.4f}"
        )
    print(f"wrote {path}")
    return 0
