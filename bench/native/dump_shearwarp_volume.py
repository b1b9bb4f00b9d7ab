# SPDX-License-Identifier: BSD-3-Clause
"""Write the inputs of ``encode_driver``: a quantized volume of ``bench_volpack.py`` and the
transfer tables of its two ramps.

Usage::

    .venv-dev/bin/python bench/native/dump_shearwarp_volume.py OUT_DIR [128|256|512]

writes ``OUT_DIR/brain{N}.q`` (uint16, (z, y, x) C order), ``brain{N}.{opaque,translucent}.tf``
(float32 RGBA table rows), ``brain{N}.meta`` (nx ny nz value_scale, the 4x4 index-to-world
matrix, then per ramp: entries q_max reference_length) and ``brain{N}.views`` (the bench's
sweep for ``shearwarp_driver``: one line per view, 36 azimuths at elevation -15 at 256^2 and
512^2: size, pixel size, index_to_eye, light and view directions, Phong coefficients).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
import _common as common
import bench_volpack as bv


def main(out_dir: str, n: str = "512") -> None:
    side = int(n)
    shape = (side * 84 // 128, side, side)
    base = Path(out_dir) / f"brain{side}"
    base.parent.mkdir(parents=True, exist_ok=True)
    lines = []
    for ramp in ("opaque", "translucent"):
        ours = bv.Shearcast(common.brainsmall(shape), bv.RAMPS[ramp], ["shear-warp"])
        r = ours.renderers["shear-warp"]
        r.render(ours.sc.Camera(), size=(8, 8), lighting=ours.lighting)
        p, cls = r.prepared, r._classification
        assert cls is not None
        if not lines:
            q = np.ascontiguousarray(p.q, dtype=np.uint16)
            q.tofile(f"{base}.q")
            lines.append(f"{q.shape[2]} {q.shape[1]} {q.shape[0]} {p.value_scale!r}")
            lines.append(" ".join(repr(float(x)) for x in np.asarray(p.index_to_world).ravel()))
        rgba = np.ascontiguousarray(cls.tables.rgba, dtype=np.float32)
        rgba.tofile(f"{base}.{ramp}.tf")
        lines.append(f"{rgba.shape[0]} {cls.tables.q_max!r} {cls.reference_length!r}")
    Path(f"{base}.meta").write_text("\n".join(lines) + "\n")
    options = common.frame_options(ours.lighting, max_ray_opacity=bv.MAX_RAY_OPACITY)
    views = []
    for size in (256, 512):
        for az in common.FULL_AZIMUTHS:
            cam = ours.sc.Camera(azimuth=float(az), elevation=bv.ELEVATION)
            view, params = r._frame_inputs(cam, size, size, options)
            lg = params.lighting
            views.append(
                f"{size} {view.pixel_size!r} "
                + " ".join(repr(float(x)) for x in np.asarray(view.index_to_eye).ravel())
                + " "
                + " ".join(repr(float(x)) for x in (*params.to_light, *params.to_viewer))
                + f" {lg.ambient} {lg.diffuse} {lg.specular} {lg.shininess}"
            )
    Path(f"{base}.views").write_text("\n".join(views) + "\n")


if __name__ == "__main__":
    main(*sys.argv[1:])
