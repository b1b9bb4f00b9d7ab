# SPDX-License-Identifier: BSD-3-Clause
"""Where a shear-warp frame goes: callgrind instructions and pinned single-thread timings of
``bench_volpack.py``'s renderer (docs/shear_warp.md, "Where a pre-classified frame goes").

Usage::

    .venv-dev/bin/python bench/shearwarp_frame_profile.py [--shape 128] [--size 256]
        [--ramp opaque] [--views 12] [--threads 1] [--mode callgrind|time|frames]
        [--ab OTHER_SITE]

The renderer is the bench's (``bench_volpack.Shearcast``: ``brainsmall.den`` or its
trilinear upsampling, the opaque or translucent ramp, white, VolPack's shading, a headlight,
``max_ray_opacity`` 0.95); its encodings are built first (``backend._native.prepare``), then
``--views`` azimuths 0, 360 / views, ... at elevation -15 are rendered with ``Renderer.render``.

* ``--mode callgrind`` (the default) runs this script under ``valgrind --tool=callgrind``
  with collection only inside ``shearcast::ShearWarp::render*`` (the Python side is not
  counted) and prints the instructions per frame and the top functions (inclusive).
* ``--mode time`` renders the views ``--repeat`` times, with ``--threads 1`` pinned to one
  core (the last one, as ``taskset -c 1`` on two cores, through ``os.sched_setaffinity``),
  and prints the median and minimum ms/frame of ``Renderer.render``.
* ``--ab OTHER_SITE`` (with ``--mode time``): a second process imports shearcast from
  ``OTHER_SITE`` (a directory holding a ``shearcast`` package with its built ``_native``,
  e.g. a copy of the package before a change) and the two render the same views
  alternately, frame by frame, on the same core; prints both medians and the ratio.
* ``--mode frames`` only renders (what callgrind runs).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SHAPES = {128: (84, 128, 128), 256: (168, 256, 256), 512: (336, 512, 512)}


def build(shape_key: int, ramp: str):
    sys.path.insert(0, str(HERE))
    import _common as common
    import bench_volpack as bv

    ours = bv.Shearcast(common.brainsmall(SHAPES[shape_key]), bv.RAMPS[ramp], ["shear-warp"])
    renderer = ours.renderers["shear-warp"]
    renderer.backend._native.prepare("composite", 1)
    return ours, renderer


def frame(ours, renderer, azimuth: float, size: int, threads: int):
    import bench_volpack as bv

    cam = ours.sc.Camera(azimuth=azimuth, elevation=bv.ELEVATION)
    return renderer.render(
        cam,
        size=(size, size),
        lighting=ours.lighting,
        max_ray_opacity=bv.MAX_RAY_OPACITY,
        threads=threads,
    )


def azimuths(views: int) -> list[float]:
    return [360.0 * i / views for i in range(views)]


def run_frames(args: argparse.Namespace) -> None:
    ours, renderer = build(args.shape, args.ramp)
    for az in azimuths(args.views):
        frame(ours, renderer, az, args.size, args.threads)


def run_callgrind(args: argparse.Namespace) -> None:
    with tempfile.TemporaryDirectory(prefix="sw-callgrind-") as tmp:
        out = Path(args.out) if args.out else Path(tmp) / "callgrind.out"
        cmd = [
            "valgrind",
            "--tool=callgrind",
            f"--callgrind-out-file={out}",
            "--toggle-collect=shearcast::ShearWarp::render*",
            sys.executable,
            str(Path(__file__).resolve()),
            "--mode=frames",
            f"--shape={args.shape}",
            f"--size={args.size}",
            f"--ramp={args.ramp}",
            f"--views={args.views}",
            f"--threads={args.threads}",
        ]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        text = subprocess.run(
            ["callgrind_annotate", "--inclusive=yes", str(out)],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
    total = None
    for line in text.splitlines():
        m = re.match(r"\s*([\d,]+) \(100.0%\)\s+PROGRAM TOTALS", line)
        if m:
            total = int(m.group(1).replace(",", ""))
    name = "x".join(str(n) for n in SHAPES[args.shape][::-1])
    print(f"{name} -> {args.size}^2, {args.ramp}, {args.views} views, threads={args.threads}")
    if total is not None:
        print(f"instructions per frame: {total / args.views / 1e6:.3f} M (total {total:,})")
    rows = [ln for ln in text.splitlines() if re.match(r"\s*[\d,]+ \(\s*[\d.]+%\)\s+\S", ln)]
    for ln in rows[: args.top]:
        print(ln[:160])


def pin() -> None:
    if hasattr(os, "sched_setaffinity"):
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[-1]})


def serve(args: argparse.Namespace) -> None:
    """The A/B worker: read an azimuth per line, render it, answer with its ms."""
    if args.threads == 1:
        pin()
    ours, renderer = build(args.shape, args.ramp)
    frame(ours, renderer, 0.0, args.size, args.threads)  # warm
    print("ready", flush=True)
    for line in sys.stdin:
        az = float(line)
        t0 = time.perf_counter()
        frame(ours, renderer, az, args.size, args.threads)
        print(f"{1e3 * (time.perf_counter() - t0):.4f}", flush=True)


def run_time(args: argparse.Namespace) -> None:
    import numpy as np

    sites = [None] + ([args.ab] if args.ab else [])
    procs = []
    for site in sites:
        env = dict(os.environ)
        if site is not None:
            env["SHEARCAST_PROFILE_SITE"] = site
        cmd = [sys.executable, str(Path(__file__).resolve()), "--mode=serve"]
        cmd += [f"--shape={args.shape}", f"--size={args.size}", f"--ramp={args.ramp}"]
        cmd += [f"--threads={args.threads}"]
        p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
        assert p.stdout is not None
        if p.stdout.readline().strip() != "ready":
            raise RuntimeError("worker failed to start")
        procs.append(p)
    ms: list[list[float]] = [[] for _ in procs]
    views = azimuths(args.views)
    for r in range(args.repeat):
        for az in views:
            order = range(len(procs)) if r % 2 == 0 else reversed(range(len(procs)))
            for k in order:
                p = procs[k]
                assert p.stdin is not None and p.stdout is not None
                p.stdin.write(f"{az}\n")
                p.stdin.flush()
                ms[k].append(float(p.stdout.readline()))
    for p in procs:
        assert p.stdin is not None
        p.stdin.close()
        p.wait()
    name = "x".join(str(n) for n in SHAPES[args.shape][::-1])
    labels = ["this tree"] + ([args.ab] if args.ab else [])
    res = {}
    for label, m in zip(labels, ms, strict=True):
        med, lo = float(np.median(m)), float(np.min(m))
        res[label] = med
        print(f"{name} -> {args.size}^2 {args.ramp} threads={args.threads}: {label}: "
              f"median {med:.3f} ms, min {lo:.3f} ms ({len(m)} frames)")
    if args.ab:
        print(f"ratio this / other: {res['this tree'] / res[args.ab]:.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps(res))


def main(argv: list[str] | None = None) -> int:
    site = os.environ.get("SHEARCAST_PROFILE_SITE")
    if site:
        sys.path.insert(0, str(HERE))
        import _common as common

        common.use_site(site)
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--shape", type=int, default=128, choices=sorted(SHAPES))
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--ramp", default="opaque", choices=["opaque", "translucent"])
    p.add_argument("--views", type=int, default=12)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--top", type=int, default=25)
    p.add_argument("--ab", default=None)
    p.add_argument("--json", default=None)
    p.add_argument("--out", default=None, help="keep the callgrind output file here")
    p.add_argument("--mode", default="callgrind", choices=["callgrind", "time", "frames", "serve"])
    args = p.parse_args(argv)
    if args.mode == "frames":
        run_frames(args)
    elif args.mode == "serve":
        serve(args)
    elif args.mode == "time":
        run_time(args)
    else:
        run_callgrind(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
