# SPDX-License-Identifier: BSD-3-Clause
"""Batch throughput: series per minute with 1 and 2 local workers and with a Dask LocalCluster.

Makes a folder of copies of the bundled sample CT (512x512x28) and MR (256x256x35) in a
temporary directory -- each copy under a new SeriesInstanceUID, so every copy is its own
series -- and converts it with :func:`shearcast.batch.run_batch` three ways, each into a
fresh output folder: ``workers=1``, ``workers=2``, and a
``LocalCluster(n_workers=2, threads_per_worker=1, processes=True)`` (cluster start-up not
timed, worker start-up and the header scan are). Per series: ``info.json``, a recipe of two
256x256 views (anterior and left, the modality's default preset) and, with ``--slices``,
every 8th axial slice. Each configuration runs ``--repeats`` times; the best is reported.

    .venv-dev/bin/python bench/bench_batch.py [--copies 6] [--repeats 2] [--slices]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
SAMPLES = {
    "ct": REPO / "sample_data" / "ct_head_phantom_philips" / "dicom",
    "mr": REPO / "sample_data" / "mr_brain_t1_siemens_sag" / "dicom",
}


def make_study(root: Path, copies: int) -> int:
    """``copies`` copies of each sample series under new UIDs; return the series count."""
    import pydicom
    from pydicom.uid import generate_uid

    for name, src in SAMPLES.items():
        for c in range(copies):
            dst = root / f"{name}_{c:02d}"
            dst.mkdir(parents=True)
            uid = generate_uid()
            for f in sorted(src.iterdir()):
                ds = pydicom.dcmread(f)
                ds.SeriesInstanceUID = uid
                ds.SOPInstanceUID = generate_uid()
                ds.save_as(dst / f.name)
    return copies * len(SAMPLES)


def timed_run(study: Path, out: Path, **options: Any) -> float:
    from shearcast.batch import run_batch
    from shearcast.camera import Camera
    from shearcast.recipe import Recipe

    recipe = Recipe(size=(256, 256), cameras={"front": Camera(), "left": Camera.standard("left")})
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    result = run_batch(study, out, recipe=recipe, **options)
    seconds = time.perf_counter() - t0
    if result.failed or result.processed != len(result.series):
        errors = sorted({r.error for r in result.series if r.error})
        raise SystemExit(f"{result.failed} of {len(result.series)} series failed: {errors[:3]}")
    return seconds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--copies", type=int, default=6, help="copies of each sample (default 6)")
    parser.add_argument("--repeats", type=int, default=2, help="runs per configuration (best kept)")
    parser.add_argument("--slices", action="store_true", help="also export every 8th axial slice")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)

    from distributed import LocalCluster

    slices = {"planes": "axial", "every": 8} if args.slices else None
    results: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="shearcast-bench-batch-") as tmp:
        study = Path(tmp) / "study"
        n = make_study(study, args.copies)
        print(f"{n} series ({args.copies} copies of the sample CT and MR) in {study}")
        configs: list[tuple[str, dict[str, Any]]] = [
            ("local, 1 worker", {"workers": 1}),
            ("local, 2 workers", {"workers": 2}),
        ]
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster:  # fmt: skip
            configs.append(("Dask LocalCluster, 2 workers x 1 thread",
                            {"scheduler": cluster.scheduler_address}))  # fmt: skip
            for _ in range(args.repeats):  # interleaved, so load changes hit all alike
                for label, options in configs:
                    s = timed_run(study, Path(tmp) / "out", slices=slices, **options)
                    results[label] = min(results.get(label, float("inf")), s)
                    print(f"  {label}: {s:.2f} s")
    print(f"\nnproc {os.cpu_count()}, load average {os.getloadavg()[0]:.1f}")
    print("| configuration | best wall time s | series per minute |")
    print("|---|---|---|")
    for label, s in results.items():
        print(f"| {label} | {s:.2f} | {60.0 * n / s:.1f} |")
    if args.json:
        doc = {"series": n, "copies": args.copies, "slices": bool(slices), "seconds": results}
        Path(args.json).write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
