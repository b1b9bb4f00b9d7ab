# SPDX-License-Identifier: BSD-3-Clause
"""Loading a 512x512x300 CT series: shearcast against SimpleITK and a plain pydicom loop.

Usage::

    .venv-dev/bin/python bench/bench_load.py [--quick] [--slices N] [--repeats N] [--json out.json]

The series is made in a temporary folder from the bundled CT
(``sample_data/ct_head_phantom_philips/dicom``, 28 real 512x512 slices, 12-bit unsigned
with RescaleIntercept -1024): slice ``n`` of ``N`` carries the pixels of the real slice
nearest to it, a new SOPInstanceUID, InstanceNumber ``n + 1`` and ImagePositionPatient
stepping 135 mm / (N - 1) along z (0.45 mm at N = 300, nearly isotropic); the file names are
random UIDs, so nothing can be sorted by name.

Contenders, all producing a ``(z, y, x)`` int16 HU array of the whole series, measured in
the same run, interleaved repeat by repeat (``_common.interleaved_sweep``), page cache warm:

* ``shearcast.load(folder)``: the pydicom backend (header scan, then native Pixel Data read
  by offset on a thread pool into one preallocated array);
* ``shearcast.load(folder, backend="sitk")``: the same scan, pixels decoded by SimpleITK;
* SimpleITK alone: ``ImageSeriesReader.GetGDCMSeriesFileNames`` (its own sort) plus
  ``ImageSeriesReader.Execute`` and a zero-copy ``GetArrayViewFromImage``;
* a plain pydicom loop: ``dcmread`` every file, sort by ImagePositionPatient along the
  normal, ``np.stack`` the ``pixel_array`` s and apply the rescale.

Printed: median and min seconds of each, their ratio to SimpleITK (target for shearcast:
<= 1), and the peak memory of each, measured in a fresh subprocess as the growth of the
resident set's high-water mark (``VmHWM``, reset through ``/proc/self/clear_refs``) over the
size of the final array (target for shearcast: <= ~1.5).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
SOURCE = HERE.parent / "sample_data" / "ct_head_phantom_philips" / "dicom"
#: z extent of the synthetic series in mm (the 28 real slices span 135 mm).
EXTENT_MM = 135.0

CONTENDERS = ("shearcast", "shearcast-sitk", "simpleitk", "pydicom-loop")


# -- the contenders -------------------------------------------------------------------------


def load_with(name: str, folder: Path) -> tuple[Any, Any]:
    """Load the series in ``folder`` with one contender.

    Returns its (z, y, x) array and the object that owns the array's memory.
    """
    import numpy as np

    if name == "shearcast":
        import shearcast

        volume = shearcast.load(folder)
        return volume.array, volume
    if name == "shearcast-sitk":
        import shearcast

        volume = shearcast.load(folder, backend="sitk")
        return volume.array, volume
    if name == "simpleitk":
        import SimpleITK as sitk

        names = sitk.ImageSeriesReader.GetGDCMSeriesFileNames(str(folder))
        reader = sitk.ImageSeriesReader()
        reader.SetFileNames(names)
        image = reader.Execute()
        # A view into the image's buffer: valid only while the image lives.
        return sitk.GetArrayViewFromImage(image), image
    if name == "pydicom-loop":
        import pydicom

        datasets = [pydicom.dcmread(p) for p in folder.iterdir()]
        iop = np.asarray(datasets[0].ImageOrientationPatient, float)
        normal = np.cross(iop[:3], iop[3:])
        datasets.sort(key=lambda ds: float(np.asarray(ds.ImagePositionPatient, float) @ normal))
        stored = np.stack([ds.pixel_array for ds in datasets]).astype(np.int16)
        slope, intercept = int(datasets[0].RescaleSlope), int(datasets[0].RescaleIntercept)
        array = stored * np.int16(slope) + np.int16(intercept)
        return array, array
    raise ValueError(f"unknown contender {name!r}; choose from {', '.join(CONTENDERS)}")


# -- making the series ----------------------------------------------------------------------


def make_series(folder: Path, n_slices: int) -> None:
    """Write ``n_slices`` 512x512 CT slices made from the bundled 28 into ``folder``."""
    import pydicom
    from pydicom.uid import generate_uid

    sources = [pydicom.dcmread(p) for p in SOURCE.iterdir()]
    sources.sort(key=lambda ds: float(ds.ImagePositionPatient[2]))
    series_uid = generate_uid()
    x0, y0, z0 = (float(v) for v in sources[0].ImagePositionPatient)
    # Rounded once, so that every position is exact in a DS string and the steps are equal.
    step = round(EXTENT_MM / (n_slices - 1), 4)
    names = [generate_uid() for _ in range(n_slices)]
    random.Random(0).shuffle(names)
    for n in range(n_slices):
        # The real slice nearest to this position supplies the pixels.
        ds = sources[min(len(sources) - 1, round(n * step / 5.0))]
        ds.SeriesInstanceUID = series_uid
        ds.SOPInstanceUID = generate_uid()
        ds.file_meta.MediaStorageSOPInstanceUID = ds.SOPInstanceUID
        ds.InstanceNumber = n + 1
        ds.ImagePositionPatient = [x0, y0, round(z0 + n * step, 4)]
        ds.SliceLocation = round(z0 + n * step, 4)
        ds.SliceThickness = round(step, 4)
        ds.SpacingBetweenSlices = round(step, 4)
        ds.save_as(folder / names[n], enforce_file_format=True)


# -- peak memory (in a subprocess) ----------------------------------------------------------


def _status_kb(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise OSError(f"no {field} in /proc/self/status")


def measure_peak(name: str, folder: Path) -> dict[str, float]:
    """In this process: import everything, reset the RSS high-water mark, load once."""
    import warnings

    import numpy as np  # noqa: F401  (imported before the baseline is taken)
    import pydicom  # noqa: F401
    import SimpleITK  # noqa: F401

    import shearcast  # noqa: F401

    warnings.simplefilter("ignore")
    Path("/proc/self/clear_refs").write_text("5")  # reset VmHWM to the current RSS
    base = _status_kb("VmRSS")
    array, _owner = load_with(name, folder)
    peak = _status_kb("VmHWM")
    return {"peak_bytes": (peak - base) * 1024.0, "array_bytes": float(array.nbytes)}


def peak_in_subprocess(name: str, folder: Path) -> dict[str, float] | None:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--peak-of", name, str(folder)]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        print(f"  peak memory of {name}: failed ({done.stderr.strip().splitlines()[-1:]})")
        return None
    result: dict[str, float] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


# -- the bench ------------------------------------------------------------------------------


def _missing_dependency() -> str | None:
    for module in ("numpy", "pydicom", "SimpleITK", "shearcast", "shearcast.io.dicom"):
        try:
            __import__(module)
        except ImportError as exc:
            return f"{module} is not importable ({exc})"
    if not SOURCE.is_dir():
        return f"the bundled CT {SOURCE} is missing"
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="100 slices, 3 repeats")
    parser.add_argument("--slices", type=int, default=None, help="slices to make (default 300)")
    parser.add_argument("--repeats", type=int, default=None, help="timed loads each (default 7)")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    parser.add_argument("--keep", metavar="DIR", help="write the series into DIR and keep it")
    parser.add_argument("--peak-of", nargs=2, metavar=("CONTENDER", "DIR"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.peak_of:  # the subprocess of peak_in_subprocess()
        print(json.dumps(measure_peak(args.peak_of[0], Path(args.peak_of[1]))))
        return 0
    missing = _missing_dependency()
    if missing:
        print(f"SKIP: {missing}; run `tools/dev-build` and use .venv-dev/bin/python")
        return 0
    sys.path.insert(0, str(HERE))
    import _common as common
    import numpy as np

    n_slices = args.slices or (100 if args.quick else 300)
    repeats = args.repeats or (3 if args.quick else 7)
    if n_slices < 2 or repeats < 1:
        parser.error("--slices must be >= 2 and --repeats >= 1")
    info = common.machine()
    common.print_machine(info)
    tmp = None
    if args.keep:
        folder = Path(args.keep)
        folder.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.mkdtemp(prefix="shearcast-bench-load-")
        folder = Path(tmp)
    try:
        t0 = time.perf_counter()
        make_series(folder, n_slices)
        source = SOURCE.relative_to(HERE.parent)
        print(
            f"series: {n_slices} slices of 512x512 int16 made from {source} in "
            f"{time.perf_counter() - t0:.1f} s ({folder}); threads: {os.cpu_count()}"
        )
        import warnings

        warnings.simplefilter("ignore")  # SimpleITK's series reader is not what is tested here
        # Same result for all, checked once (also the warm-up of the page cache).
        reference, _ = load_with("pydicom-loop", folder)
        for name in CONTENDERS:
            array, owner = load_with(name, folder)
            if array.shape != reference.shape or not np.array_equal(array, reference):
                print(f"WARNING: {name} does not give the pydicom loop's array")
            del array, owner
        del reference

        def frame(name: str) -> Callable[[int], float | None]:
            def run(_view: int) -> None:
                load_with(name, folder)

            return run

        frames = {name: frame(name) for name in CONTENDERS}
        samples = common.interleaved_sweep(frames, repeats, warmup=1)
        base = samples["simpleitk"].median
        rows = [[name, s.median / 1e3, s.min / 1e3, s.median / base] for name, s in samples.items()]
        print(f"\ntime to load, {repeats} repeats, interleaved (s):")
        common.print_table(["contender", "median s", "min s", "/ SimpleITK"], rows)

        peaks = {name: peak_in_subprocess(name, folder) for name in CONTENDERS}
        print("\npeak memory (RSS high-water mark growth during one load, fresh process):")
        common.print_table(
            ["contender", "peak MB", "array MB", "peak / array"],
            [[name, p["peak_bytes"] / 1e6, p["array_bytes"] / 1e6,
              p["peak_bytes"] / p["array_bytes"]] for name, p in peaks.items() if p],
        )  # fmt: skip
        common.write_json(args.json, {
            "machine": info, "slices": n_slices, "repeats": repeats,
            "times": samples, "peaks": peaks,
        })  # fmt: skip
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
