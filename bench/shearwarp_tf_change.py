# SPDX-License-Identifier: BSD-3-Clause
"""Transfer-function change to frame, shear-warp, on the bundled sample CT.

Usage::

    .venv-dev/bin/python bench/shearwarp_tf_change.py [--repeats 20]

The bundled CT (512x512x28, 5 mm slices: the shear-warp's automatic choice there is
post-classification, so its encodings are cell runs) with the ``ct-bone`` and
``ct-soft-tissue`` presets alternating on one ``Renderer``: per change, the first 256^2 frame
(which builds the encodings of its principal axis lazily) and then ``prepare`` of the other two
axes, as a viewer's next frames along other axes would. Prints the mean and median ms of both
parts. Not a peer comparison (VolPack has no post-classification); it shows what editing the
transfer function over the histogram costs.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as common


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    sc = common.shearcast_api()
    a, sp = common.sample_ct()
    presets = [sc.TransferFunction.preset("ct-soft-tissue"), sc.TransferFunction.preset("ct-bone")]
    r = sc.Renderer(sc.Volume.from_array(a, spacing=sp), presets[1], algorithm="shear-warp")
    r.render(sc.Camera(), size=(256, 256))
    first, rest = [], []
    for i in range(args.repeats):
        r.transfer_function = presets[i % 2]
        t0 = time.perf_counter()
        r.render(sc.Camera(), size=(256, 256))
        t1 = time.perf_counter()
        r.backend._native.prepare("composite", 0)
        t2 = time.perf_counter()
        first.append((t1 - t0) * 1e3)
        rest.append((t2 - t1) * 1e3)
    post = "post" if r.backend.post_classified else "pre"
    print(f"sample CT {a.shape[2]}x{a.shape[1]}x{a.shape[0]}, shear-warp ({post}-classified), "
          f"{args.repeats} changes")
    for name, v in (("change to first frame", first), ("other two axes", rest)):
        print(f"  {name}: mean {statistics.fmean(v):.1f} ms, median {statistics.median(v):.1f} ms")


if __name__ == "__main__":
    main()
