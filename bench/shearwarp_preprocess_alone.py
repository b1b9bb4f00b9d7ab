# SPDX-License-Identifier: BSD-3-Clause
"""shear-warp preprocessing of ``bench_volpack.py``'s volumes in a process doing only that.

Usage::

    .venv-dev/bin/python bench/shearwarp_preprocess_alone.py

The same renderers (``bench_volpack.Shearcast``: shear-warp, supersampled shear-warp and ray
cast sharing one prepared volume) and the same ``preprocess`` measurement as the bench, on
the same three volumes, but without VolPack's harness running beside it and without the
frame sweeps in between. Prints, per volume, the shear-warp's normals (quantization and
construction) and classification (all three encodings) in ms. Not a peer comparison: it
shows how much of the bench's figure is the process's memory state (first-touch page
faults, docs/benchmarks.md) rather than the work itself.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as common
import bench_volpack as bv


def main() -> None:
    algorithms = ["shear-warp", bv.SUPERSAMPLED, "ray-cast"]
    for shape in [(84, 128, 128), (168, 256, 256), (336, 512, 512)]:
        ours = bv.Shearcast(common.brainsmall(shape), bv.RAMPS["opaque"], algorithms)
        normals, classify, _ = ours.preprocess("shear-warp")
        name = "x".join(str(n) for n in shape[::-1])
        print(f"{name}: normals {normals:.0f} ms, classification {classify:.0f} ms", flush=True)
        del ours


if __name__ == "__main__":
    main()
