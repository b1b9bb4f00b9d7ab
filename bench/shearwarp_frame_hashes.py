# SPDX-License-Identifier: BSD-3-Clause
"""Byte-identity check of shear-warp frames: SHA-256 hashes over many frames, to compare two
builds (docs/shear_warp.md: every frame-time change is checked with it).

Usage::

    .venv-dev/bin/python bench/shearwarp_frame_hashes.py [--site DIR] [--set bench|extra|all]

* ``bench``: ``bench_volpack.py``'s renderer (``brainsmall.den`` and its 256x256x168
  upsampling, the opaque and translucent ramps), 97^2, 256^2 and 512^2 at 16 azimuths and
  256^2 at 8 for the larger volume, elevations -15, 40 and -80, threads 1, 2 and 3: 1008
  frames through ``Renderer.render``.
* ``extra``: the small volume at 160^2 with ``supersample`` 1, 0 (automatic) and 2,
  parallel and perspective, composite, mip and minip, threads 1, 2 and 4, with and without a
  crop box, ``max_ray_opacity`` 0.95 and 1 (2592 frames, plus float frames of
  ``render_float``); then the bundled CT (post-classified, ``ct-bone``) at 128^2, composite
  and mip, parallel and perspective, threads 1 and 2.
* ``tf``: the small volume (anisotropic spacing, pre-classified) under a transfer function with
  a varying colour and one with gradient opacity, parallel and perspective, ``supersample`` 1,
  0 and 2, threads 1 and 3, plus float frames (648 frames).

``--site DIR`` imports shearcast from DIR (a directory holding a ``shearcast`` package with
its built ``_native``, e.g. a copy of the package before a change) instead of the editable
install. Run it for both builds and compare the printed hashes.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
SHAPES = {128: (84, 128, 128), 256: (168, 256, 256)}


def add(h: Any, img: Any) -> None:
    import numpy as np

    h.update(np.ascontiguousarray(np.asarray(img)).tobytes())


def bench_set() -> str:
    import _common as common
    import bench_volpack as bv

    h = hashlib.sha256()
    for shape in (128, 256):
        for ramp in ("opaque", "translucent"):
            ours = bv.Shearcast(common.brainsmall(SHAPES[shape]), bv.RAMPS[ramp], ["shear-warp"])
            r = ours.renderers["shear-warp"]
            for size in (97, 256, 512) if shape == 128 else (256,):
                for threads in (1, 2, 3):
                    for az in range(0, 360, 23 if shape == 128 else 45):
                        for el in (-15, 40, -80):
                            cam = ours.sc.Camera(azimuth=az, elevation=el)
                            add(h, r.render(cam, size=(size, size), lighting=ours.lighting,
                                            max_ray_opacity=bv.MAX_RAY_OPACITY, threads=threads))
    return h.hexdigest()


def extra_set() -> str:
    import _common as common
    import bench_volpack as bv

    import shearcast

    h = hashlib.sha256()
    sc = common.shearcast_api()
    for ramp in ("opaque", "translucent"):
        ours = bv.Shearcast(common.brainsmall(SHAPES[128]), bv.RAMPS[ramp], ["shear-warp"])
        r = ours.renderers["shear-warp"]
        for ss in (1.0, 0.0, 2.0):
            r.backend.supersample = ss
            for proj in ("parallel", "perspective"):
                for mode in ("composite", "mip", "minip"):
                    for threads in (1, 2, 4):
                        for az in range(0, 360, 67):
                            for el in (-15, 50):
                                for crop in (None, (10, 100, 5, 120, 8, 70)):
                                    kw: dict[str, Any] = {} if crop is None else {"crop": crop}
                                    cam = sc.Camera(azimuth=az, elevation=el, projection=proj)
                                    add(h, r.render(cam, size=(160, 160), mode=mode,
                                                    lighting=ours.lighting,
                                                    max_ray_opacity=0.95 if az % 2 else 1.0,
                                                    threads=threads, **kw))
                                    if threads == 1 and mode == "composite":
                                        add(h, r.render_float(cam, size=(97, 97),
                                                              lighting=ours.lighting,
                                                              threads=threads, **kw))
        r.backend.supersample = 1.0
    root = HERE.parent / "sample_data" / "ct_head_phantom_philips" / "dicom"
    ct = sc.Renderer(shearcast.load(str(root)), sc.TransferFunction.preset("ct-bone"),
                     algorithm="shear-warp")
    for az in (0, 45, 90, 200, 300):
        for el in (10, -40):
            for proj in ("parallel", "perspective"):
                for mode in ("composite", "mip"):
                    for threads in (1, 2):
                        cam = sc.Camera(azimuth=az, elevation=el, projection=proj)
                        add(h, ct.render(cam, size=(128, 128), mode=mode, threads=threads))
    if not ct.backend.post_classified:
        raise RuntimeError("the sample CT was expected to be post-classified")
    return h.hexdigest()


def tf_set() -> str:
    """Pre-classified frames under transfer functions the bench's white ramps do not exercise:
    a varying colour (compact records, per-value colour) and gradient opacity (8-byte records,
    the interpolated opacity table), parallel and perspective, three supersample settings."""
    import _common as common

    h = hashlib.sha256()
    sc = common.shearcast_api()
    vol = sc.Volume.from_array(common.brainsmall(SHAPES[128]), spacing=(1.2, 1.0, 0.9))
    opacity = [(0, 0), (30, 0), (60, 0.4), (255, 0.9)]
    tfs = {
        "colour": sc.TransferFunction(
            opacity=opacity,
            color=[(30, (1, 0.3, 0.2)), (120, (0.9, 0.9, 0.5)), (255, (0.3, 0.5, 1))],
        ),
        "gradient": sc.TransferFunction(
            opacity=opacity,
            color=[(30, (1, 0.3, 0.2)), (255, (0.3, 0.5, 1))],
            gradient_opacity=[(0, 0.0), (20, 1.0)],
        ),
    }
    for tf in tfs.values():
        r = sc.Renderer(vol, tf, algorithm="shear-warp")
        if r.backend.post_classified:
            raise RuntimeError("the tf set was expected to be pre-classified")
        for ss in (1.0, 0.0, 2.0):
            r.backend.supersample = ss
            for proj in ("parallel", "perspective"):
                for az in range(0, 360, 40):
                    for el in (-20, 50):
                        for threads in (1, 3):
                            cam = sc.Camera(azimuth=az, elevation=el, projection=proj)
                            add(h, r.render(cam, size=(90, 110), threads=threads))
                            if threads == 1:
                                add(h, r.render_float(cam, size=(64, 64)))
    return h.hexdigest()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--site", default=None)
    p.add_argument("--set", default="all", choices=["bench", "extra", "tf", "all"])
    args = p.parse_args(argv)
    sys.path.insert(0, str(HERE))
    import _common as common

    if args.site:
        common.use_site(args.site)
    import shearcast

    print(f"shearcast from {Path(shearcast.__file__).parent}")
    if args.set in ("bench", "all"):
        print(f"bench: {bench_set()}")
    if args.set in ("extra", "all"):
        print(f"extra: {extra_set()}")
    if args.set in ("tf", "all"):
        print(f"tf: {tf_set()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
