# SPDX-License-Identifier: BSD-3-Clause
"""Write the inputs of ``raycast_driver``: the quantized CT of ``bench_raycast.py``, its
transfer table and the bench's views, so the C++ core can be timed and profiled alone.

Usage::

    .venv-dev/bin/python bench/native/dump_raycast_views.py OUT_DIR [28|300]

writes ``OUT_DIR/ct28.{q,tf,meta}`` (the bundled 512x512x28 CT) or ``ct300.*`` (its
512x512x300 upsampling): the uint16 volume, the float32 RGBA table and a text file with the
grid, the affine, the table's range and one line per view (36 azimuths at 256^2 and 512^2:
size, pixel size, step, index_to_eye, light and view directions, Phong coefficients).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import _common as common
import bench_raycast as br

import shearcast


def main(out_dir: str, which: str = "28") -> None:
    a, sp = common.sample_ct() if which == "28" else common.resampled_ct((300, 512, 512))
    tf = shearcast.TransferFunction(opacity=br.OPACITY, color=br.COLOR)
    light = shearcast.Lighting(
        ambient=br.AMBIENT, diffuse=br.DIFFUSE, specular=br.SPECULAR, shininess=br.SHININESS
    )
    r = shearcast.Renderer(shearcast.Volume.from_array(a, spacing=sp), tf, algorithm="ray-cast")
    r.render(shearcast.Camera(), size=(8, 8), lighting=light)
    p, cls = r.prepared, r._classification
    assert cls is not None
    q = np.ascontiguousarray(p.q, dtype=np.uint16)
    base = Path(out_dir) / f"ct{which}"
    base.parent.mkdir(parents=True, exist_ok=True)
    q.tofile(f"{base}.q")
    rgba = np.ascontiguousarray(cls.tables.rgba, dtype=np.float32)
    rgba.tofile(f"{base}.tf")
    options = common.frame_options(light, step=br.STEP)
    with open(f"{base}.meta", "w") as f:
        f.write(f"{q.shape[2]} {q.shape[1]} {q.shape[0]} {p.value_scale!r}\n")
        f.write(" ".join(repr(float(x)) for x in np.asarray(p.index_to_world).ravel()) + "\n")
        f.write(f"{rgba.shape[0]} {cls.tables.q_max!r} {cls.reference_length!r}\n")
        for size in (256, 512):
            for az in range(0, 360, 10):
                view, params = r._frame_inputs(shearcast.Camera(azimuth=az), size, size, options)
                lt = (*params.to_light, *params.to_viewer)
                lg = params.lighting
                f.write(
                    f"{size} {view.pixel_size!r} {params.step_mm!r} "
                    + " ".join(repr(float(x)) for x in np.asarray(view.index_to_eye).ravel())
                    + " "
                    + " ".join(repr(float(x)) for x in lt)
                    + f" {lg.ambient} {lg.diffuse} {lg.specular} {lg.shininess}\n"
                )
    print(f"wrote {base}.q/.tf/.meta, volume {q.shape}")


if __name__ == "__main__":
    main(*sys.argv[1:])
