# SPDX-License-Identifier: BSD-3-Clause
"""DICOM through SimpleITK: shearcast's own series scan and geometry, SimpleITK's decoders.

``load(path, backend="sitk")`` lands here. SimpleITK's ``ImageSeriesReader`` gets slice
geometry wrong on real CT (it keeps one mean z spacing and drops a gantry tilt's shear, see
``../shared/docs/peers.md``), so it is used for pixels only:

1. :func:`shearcast.io.dicom.scan` reads the headers, groups the series and sorts the
   slices along the ImageOrientationPatient normal (PS3.3 C.7.6.2.1.1).
2. SimpleITK (GDCM) decodes the files in that order into one preallocated array, a chunk of
   files per task on a thread pool. GDCM applies Rescale Slope/Intercept (PS3.3 C.11.1.1.2).
3. The pixel conventions of the pydicom backend are applied on top: PixelPaddingValue
   (PS3.3 C.7.5.1.1.2) replaced by the series' smallest other value and the same output
   dtype (int16 when integral and in range, else float32). GDCM mirrors MONOCHROME1
   itself, the same way.
4. :func:`shearcast.io.dicom.build_volume` builds the affine and corrects tilt and spacing,
   so both backends return the same :class:`~shearcast.volume.Volume` for the same series.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Any

import numpy as np

from shearcast.errors import DicomSeriesError, FormatError, ParameterError
from shearcast.volume import Volume

from ._dicom_pixels import PixelPlan, plan_pixels
from ._dicom_scan import FrameRecord
from .dicom import (
    DEFAULT_MEMORY_BUDGET,
    ResampleChoice,
    ScanResult,
    SeriesInfo,
    build_volume,
    scan,
    select_series,
)
from .formats import check_memory_budget, import_sitk

__all__ = ["FILES_PER_TASK", "load_dicom_sitk"]

#: Single-frame files handed to one ``ImageSeriesReader`` call: large enough that the
#: reader's per-call setup is amortised, small enough that its temporary stays small.
FILES_PER_TASK = 16


def load_dicom_sitk(
    path_or_files: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
    *,
    series: str | None = None,
    resample: ResampleChoice = "auto",
    memory_budget: int | None = None,
    threads: int | None = None,
) -> Volume:
    """Load one DICOM series, decoding the pixels with SimpleITK.

    Parameters
    ----------
    path_or_files : path or iterable of paths
        Folder (recursive), file, DICOMDIR or list of files, as for
        :func:`shearcast.io.dicom.load_dicom`.
    series : str, optional
        :attr:`~shearcast.io.dicom.SeriesInfo.uid` to load; by default the only (or largest)
        series, see :func:`shearcast.io.dicom.select_series`.
    resample : {"auto", "none"} or bool, optional
        Gantry tilt and spacing correction, as for :func:`shearcast.io.dicom.load_dicom`.
    memory_budget : int, optional
        Largest output array in bytes (default
        :data:`shearcast.io.dicom.DEFAULT_MEMORY_BUDGET`), checked before decoding.
    threads : int, optional
        Threads for the header scan and the decoding (default: CPU count).

    Returns
    -------
    Volume
        The same array (values and dtype) and affine as the pydicom backend;
        ``meta["backend"]`` is ``"sitk"``.

    Raises
    ------
    DicomSeriesError
        If SimpleITK cannot decode the series correctly (it applies one Rescale
        Slope/Intercept to every frame of an enhanced object whose frames carry several),
        or the files do not form a series.
    FormatError
        If SimpleITK cannot decode a file, or decodes a size the header does not declare.
    MemoryBudgetError
        If the output would exceed ``memory_budget``.
    ParameterError
        For a bad ``threads`` (``resample`` and ``memory_budget`` are checked as by
        :func:`shearcast.io.dicom.load_dicom`).
    """
    bad_threads = isinstance(threads, bool) or not isinstance(threads, int) or threads < 0
    if threads is not None and bad_threads:
        raise ParameterError(f"threads must be a non-negative integer or None, got {threads!r}")
    n_threads = threads or os.cpu_count() or 1
    result = scan(path_or_files, threads=n_threads)
    info = select_series(result, series)
    _require_one_rescale_per_file(info, result)
    plan = plan_pixels(info.records)
    dtype = np.dtype(np.float32) if plan.check_range else plan.dtype
    budget = DEFAULT_MEMORY_BUDGET if memory_budget is None else memory_budget
    shape = "x".join(map(str, info.shape))
    what = f"series {info.uid} ({shape})"
    check_memory_budget(math.prod(info.shape) * dtype.itemsize, budget, what)
    stack = np.empty(info.shape, dtype)
    _read_stack(info, stack, n_threads)
    actions = _apply_pixel_conventions(info, plan, stack)
    if plan.check_range:
        stack = _narrow_integral(stack)
    # build_volume() appends its own resampling actions to this list.
    meta = {"backend": "sitk", "source_path": result.source, "actions": actions}
    return build_volume(stack, info, resample=resample, memory_budget=memory_budget, meta=meta)


def _require_one_rescale_per_file(info: SeriesInfo, result: ScanResult) -> None:
    # GDCM applies the first frame's Rescale Slope/Intercept to every frame of a file
    # (PS3.3 C.7.6.16.2.9 allows one pair per frame): refuse rather than return wrong values.
    files = {r.path for r in info.records if r.frame is not None}
    if not files:
        return
    pairs: dict[str, set[tuple[float, float]]] = {p: set() for p in files}
    for s in result.series:
        for r in s.records:
            if r.path in pairs:
                pairs[r.path].add((r.slope, r.intercept))
    mixed = sorted(p for p, v in pairs.items() if len(v) > 1)
    if mixed:
        raise DicomSeriesError(
            f"SimpleITK applies one Rescale Slope/Intercept to all frames of {mixed[0]!r}, whose "
            f"frames use {len(pairs[mixed[0]])} different pairs; load series {info.uid} with "
            "backend='pydicom'"
        )


@contextmanager
def _quiet_itk(sitk: Any) -> Iterator[None]:
    # ITK prints geometry warnings ("Non uniform sampling ...") about the slice positions;
    # the geometry here is shearcast's own, so they would only mislead.
    previous = sitk.ProcessObject.GetGlobalWarningDisplay()
    sitk.ProcessObject.SetGlobalWarningDisplay(False)
    try:
        yield
    finally:
        sitk.ProcessObject.SetGlobalWarningDisplay(previous)


def _tasks(records: Sequence[FrameRecord]) -> list[tuple[int, list[FrameRecord]]]:
    """Split the sorted records into (first slot, records) runs that one reader call serves:
    up to :data:`FILES_PER_TASK` single-frame files, or the frames of one multi-frame file
    that follow each other in the sorted order."""
    tasks: list[tuple[int, list[FrameRecord]]] = []
    for k, rec in enumerate(records):
        if tasks:
            run = tasks[-1][1]
            last = run[-1]
            single = rec.frame is None and last.frame is None and len(run) < FILES_PER_TASK
            if single or (rec.frame is not None and rec.path == last.path):
                run.append(rec)
                continue
        tasks.append((k, [rec]))
    return tasks


def _read_stack(info: SeriesInfo, out: np.ndarray, threads: int) -> None:
    sitk = import_sitk()
    rows, columns = info.shape[1:]

    def read(task: tuple[int, list[FrameRecord]]) -> None:
        start, run = task
        if run[0].frame is None:
            reader = sitk.ImageSeriesReader()
            reader.SetFileNames([r.path for r in run])
            frames = [0] * len(run)
            what = run[0].path if len(run) == 1 else f"{run[0].path} .. {run[-1].path}"
        else:
            reader = sitk.ImageFileReader()
            reader.SetFileName(run[0].path)
            frames = [r.frame or 0 for r in run]
            what = run[0].path
        reader.SetNumberOfThreads(1)  # the pool already runs one task per thread
        try:
            image = reader.Execute()
        except RuntimeError as exc:
            if len(run) > 1 and run[0].frame is None:
                for k, rec in enumerate(run):  # name the file that fails
                    read((start + k, [rec]))
            raise FormatError(
                f"SimpleITK cannot decode {what}: {_first_line(exc)} (backend='pydicom' "
                "loads the rest of a series without undecodable images)"
            ) from None
        if image.GetNumberOfComponentsPerPixel() != 1:
            raise FormatError(f"{what}: colour pixels; load it with backend='pydicom'")
        pixels = sitk.GetArrayViewFromImage(image)
        n = pixels.size // (rows * columns)
        fits = n == len(run) if run[0].frame is None else n > max(frames)
        if pixels.size != n * rows * columns or not fits:
            raise FormatError(
                f"SimpleITK decoded {what} to {image.GetSize()} voxels; the header declares "
                f"{len(run)} image(s) of {columns}x{rows}"
            )
        planes = pixels.reshape(n, rows, columns)
        # One run is consecutive slots; single-frame runs take planes 0..n-1 in order.
        picks = range(len(run)) if run[0].frame is None else frames
        for slot, plane in enumerate(picks):
            out[start + slot] = planes[plane]

    tasks = _tasks(info.records)
    with _quiet_itk(sitk):
        if threads <= 1 or len(tasks) == 1:
            for task in tasks:
                read(task)
        else:
            with ThreadPoolExecutor(max_workers=threads) as pool:
                list(pool.map(read, tasks))


def _first_line(exc: BaseException) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    useful = [ln for ln in lines if not ln.startswith(("Exception thrown", "/"))]
    return (useful or lines or [type(exc).__name__])[-1]


def _apply_pixel_conventions(info: SeriesInfo, plan: PixelPlan, stack: np.ndarray) -> list[str]:
    """Padding and MONOCHROME1 as the pydicom backend handles them.

    GDCM has already applied Rescale Slope/Intercept, so the padding range is mapped into
    modality values first (exact: integer data with an integral rescale stays integral).
    """
    actions: list[str] = []
    records = info.records
    r0 = records[0]
    masks: list[tuple[int, np.ndarray]] = []
    if r0.padding_value is not None:
        hi = r0.padding_limit if r0.padding_limit is not None else r0.padding_value
        for k, rec in enumerate(records):
            a, b = (rec.slope * v + rec.intercept for v in (r0.padding_value, hi))
            lo_v, hi_v = min(a, b), max(a, b)
            plane = stack[k]
            mask = (plane >= lo_v) & (plane <= hi_v) if lo_v != hi_v else plane == lo_v
            if mask.any():
                masks.append((k, mask))
    if plan.invert:
        # GDCM already mirrors MONOCHROME1 within BitsStored before rescaling, which gives
        # the pydicom backend's slope * (min + max - stored) + intercept.
        actions.append("inverted MONOCHROME1 (by GDCM)")
    if masks:
        keep_min = math.inf
        masked = {k: m for k, m in masks}
        for k in range(stack.shape[0]):
            plane = stack[k][~masked[k]] if k in masked else stack[k]
            if plane.size:
                keep_min = min(keep_min, float(plane.min()))
        value = keep_min if math.isfinite(keep_min) else (-1024.0 if info.modality == "CT" else 0.0)
        n = 0
        for k, mask in masks:
            stack[k][mask] = value
            n += int(mask.sum())
        actions.append(f"replaced {n} padding voxels ({r0.padding_value}) with {value:g}")
    return actions


def _narrow_integral(stack: np.ndarray) -> np.ndarray:
    # Integral values whose declared range did not fit int16: int16 if the actual ones do.
    lo, hi = float(stack.min()), float(stack.max())
    if -32768 <= lo and hi <= 32767:
        return stack.astype(np.int16)
    return stack
