# SPDX-License-Identifier: BSD-3-Clause
"""What a small frame spends outside the native renderer: ``Renderer.render`` against the
backend's native call with the same inputs, on ``bench_volpack.py``'s renderer.

Usage::

    .venv-dev/bin/python bench/render_overhead.py [--algorithm shear-warp] [--size 256]
        [--repeat 6] [--warm]

Renders 36 azimuths at elevation -15 of the 128x128x84 brain (the bench's opaque ramp,
shading and ``max_ray_opacity``) ``--repeat`` times, each frame in three timed parts as
``Renderer.render`` does them -- the view and validated options (``_frame_inputs``), their
native objects (``to_native``), the native call -- and then the same views through
``Renderer.render`` itself. Every frame follows a full native frame, so the Python runs with
caches as cold as in the bench's loop. Prints the medians in microseconds.

``--warm`` then also times the Python alone, warm: the backend's native object is replaced by
one whose render call returns a preallocated image at once, and ``Renderer.render``, the
view and options (``_frame_inputs``) and the view's native object are each timed over 20 000
calls (``timeit``, cycling through the views).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common as common
import bench_volpack as bv


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algorithm", default="shear-warp", choices=["shear-warp", "ray-cast"])
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--repeat", type=int, default=6)
    p.add_argument("--warm", action="store_true", help="also time the Python alone, warm")
    args = p.parse_args()

    import importlib

    render_module = importlib.import_module("shearcast.render")  # the module, not the function

    ours = bv.Shearcast(common.brainsmall((84, 128, 128)), bv.RAMPS["opaque"], [args.algorithm])
    renderer = ours.renderers[args.algorithm]
    cams = [ours.sc.Camera(azimuth=a, elevation=-15) for a in range(0, 360, 10)]
    kw = dict(size=(args.size, args.size), lighting=ours.lighting,
              max_ray_opacity=bv.MAX_RAY_OPACITY)
    for c in cams:
        renderer.render(c, **kw)
    backend = renderer._ready_slot()[0].backend
    native_call = getattr(backend._native, "render_rgba8", None) or backend._native.render
    options = render_module._frame_options(
        dict(mode="composite", lighting=ours.lighting, shading=True, step=1.0,
             max_ray_opacity=bv.MAX_RAY_OPACITY, threads=None,
             background=(0.0, 0.0, 0.0, 1.0), iso_value=None, crop=None, clip_plane=None,
             empty_space_skipping=True))
    parts: dict[str, list[float]] = {"inputs": [], "to_native": [], "native": [], "render": []}
    for _ in range(args.repeat):
        for c in cams:
            t0 = time.perf_counter()
            view, params = renderer._frame_inputs(c, args.size, args.size, options)
            t1 = time.perf_counter()
            nv, np_ = view.to_native(), params.to_native()
            t2 = time.perf_counter()
            native_call(nv, np_)
            t3 = time.perf_counter()
            parts["inputs"].append(t1 - t0)
            parts["to_native"].append(t2 - t1)
            parts["native"].append(t3 - t2)
        for c in cams:
            t0 = time.perf_counter()
            renderer.render(c, **kw)
            parts["render"].append(time.perf_counter() - t0)
    med = {k: 1e6 * statistics.median(v) for k, v in parts.items()}
    print(f"{args.algorithm}, 128x128x84 -> {args.size}^2, {len(cams)} views x {args.repeat}")
    for k, v in med.items():
        print(f"  {k:10s} {v:8.1f} us")
    print(f"  Renderer.render beyond the native call: {med['render'] - med['native']:.1f} us "
          f"({100 * (med['render'] - med['native']) / med['render']:.0f}% of the frame)")
    if args.warm:
        warm(renderer, backend, cams, kw, options, args.size)


def warm(renderer: Any, backend: Any, cams: list[Any], kw: dict[str, Any],
         options: dict[str, Any], size: int) -> None:
    """The Python of a frame with caches warm: the native call replaced by a no-op."""
    import itertools
    import timeit

    import numpy as np

    image = np.zeros((size, size, 4), np.uint8)

    class NoOp:
        last_encode_ms = 0.0

        def render_rgba8(self, view: Any, params: Any) -> np.ndarray:
            return image

        def render(self, view: Any, params: Any) -> np.ndarray:
            return image

    real = backend._native
    backend._native = NoOp()
    try:
        n = 20000
        it = itertools.cycle(cams)

        def per_call(fn: Any) -> float:
            return 1e6 * timeit.timeit(fn, number=n) / n

        total = per_call(lambda: renderer.render(next(it), **kw))
        inputs = per_call(lambda: renderer._frame_inputs(next(it), size, size, options))
        frame = renderer._frame
        view = per_call(lambda: next(it)._view_spec(frame, size, size).to_native())
    finally:
        backend._native = real
    print(f"warm, native call a no-op ({n} calls each): Renderer.render {total:.1f} us, "
          f"_frame_inputs {inputs:.1f} us, the view and its native object {view:.1f} us")


if __name__ == "__main__":
    main()
