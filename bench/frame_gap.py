# SPDX-License-Identifier: BSD-3-Clause
"""Frames that follow an idle gap: what waking the worker pool costs a small frame.

Usage::

    .venv-dev/bin/python bench/frame_gap.py [--gap-ms 1.5] [--size 256] [--repeat 6]
    SHEARCAST_SITE=/tmp/other-site .venv-dev/bin/python bench/frame_gap.py   # another build

Renders ``bench_volpack.py``'s shear-warp frame (``brainsmall.den``, the opaque ramp, its
shading, 36 azimuths at elevation -15) ``--repeat`` times with ``--gap-ms`` of sleep before
each frame, so the pool's threads (which spin 100 us after a call, then sleep) are asleep
when the frame starts, as in a viewer between events or in the benches between another
program's frames; prints the median ``Renderer.render`` time (docs/benchmarks.md, session 7:
the pool's prewake). Alternate runs of two builds to compare them.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as common  # honours SHEARCAST_SITE
import bench_volpack as bv


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gap-ms", type=float, default=1.5)
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--repeat", type=int, default=6)
    args = p.parse_args()
    ours = bv.Shearcast(common.brainsmall((84, 128, 128)), bv.RAMPS["opaque"], ["shear-warp"])
    r = ours.renderers["shear-warp"]
    kw = dict(
        size=(args.size, args.size),
        lighting=ours.lighting,
        max_ray_opacity=bv.MAX_RAY_OPACITY,
        threads=None,
    )
    r.render(ours.sc.Camera(), **kw)
    ts = []
    for _ in range(args.repeat):
        for a in common.FULL_AZIMUTHS:
            time.sleep(args.gap_ms / 1e3)
            t0 = time.perf_counter()
            r.render(ours.sc.Camera(azimuth=a, elevation=bv.ELEVATION), **kw)
            ts.append(time.perf_counter() - t0)
    import shearcast

    print(
        f"{Path(shearcast.__file__).parent}: 128x128x84 -> {args.size}^2 after "
        f"{args.gap_ms} ms idle: median {1e3 * statistics.median(ts):.3f} ms "
        f"({len(ts)} frames)"
    )


if __name__ == "__main__":
    main()
