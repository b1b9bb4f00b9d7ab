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
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Any

import numpy as np

from shearcast.errors import DicomSeriesError, FormatError
from shearcast.volume import Volume

from ._dicom_pixels import PixelPlan, mosaic_tile, plan_pixels
from ._dicom_scan import FrameRecord
from .dicom import (
    PathsArg,
    ResampleChoice,
    ScanResult,
    SeriesInfo,
    build_volume,
    check_load_options,
    fill_value,
    scan,
    select_series,
)
from .formats import check_memory_budget, import_sitk

__all__ = ["FILES_PER_TASK", "load_dicom_sitk"]

#: Single-frame files handed to one ``ImageSeriesReader`` call: large enough that the
#: reader's per-call setup is amortised, small enough that its temporary stays small.
FILES_PER_TASK = 16


def load_dicom_sitk(
    path_or_files: PathsArg,
    *,
    series: str | None = None,
    resample: ResampleChoice = "auto",
    memory_budget: int | None = None,
    threads: int | None = None,
) -> Volume:
    """Load one DICOM series, decoding the pixels with SimpleITK.

    Parameters are those of :func:`shearcast.io.dicom.load_dicom` (``threads`` serves the
    header scan and the decoding); ``memory_budget`` is checked before decoding.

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
        For a bad option, before anything is read (as by
        :func:`shearcast.io.dicom.load_dicom`).
    """
    _, n_threads = check_load_options(resample, memory_budget, threads)
    result = scan(path_or_files)  # one header thread: see _dicom_scan.scan_files
    info = select_series(result, series)
    _require_one_rescale_per_file(info, result)
    plan = plan_pixels(info.records)
    dtype = np.dtype(np.float32) if plan.check_range else plan.dtype
    shape = "x".join(map(str, info.shape))
    what = f"series {info.uid} ({shape})"
    check_memory_budget(math.prod(info.shape) * dtype.itemsize, memory_budget, what)
    stack = np.empty(info.shape, dtype)
    _read_stack(info, stack, n_threads)
    meta: dict[str, Any] = {"backend": "sitk", "source_path": result.source, "actions": []}
    pad_value = _apply_pixel_conventions(info, plan, stack, meta)
    if plan.check_range:
        stack = _narrow_integral(stack)
    # build_volume() appends its own actions to meta["actions"]; voxels outside a corrected
    # stack get the padding replacement, as in the pydicom path.
    return build_volume(
        stack, info, resample=resample, memory_budget=memory_budget, meta=meta, fill=pad_value
    )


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


def _is_single(rec: FrameRecord) -> bool:
    """One image per file: neither a frame of a multi-frame object nor a mosaic tile."""
    return rec.frame is None and rec.mosaic_tile is None


def _tasks(records: Sequence[FrameRecord]) -> list[tuple[int, list[FrameRecord]]]:
    """Split the sorted records into (first slot, records) runs that one reader call serves:
    up to :data:`FILES_PER_TASK` single-frame files, or the frames (or mosaic tiles) of one
    file that follow each other in the sorted order."""
    tasks: list[tuple[int, list[FrameRecord]]] = []
    for k, rec in enumerate(records):
        if tasks:
            run = tasks[-1][1]
            last = run[-1]
            single = _is_single(rec) and _is_single(last) and len(run) < FILES_PER_TASK
            if single or (not _is_single(rec) and rec.path == last.path):
                run.append(rec)
                continue
        tasks.append((k, [rec]))
    return tasks


def _read_stack(info: SeriesInfo, out: np.ndarray, threads: int) -> None:
    sitk = import_sitk()

    def read(task: tuple[int, list[FrameRecord]]) -> None:
        start, run = task
        r0 = run[0]
        if _is_single(r0):
            reader = sitk.ImageSeriesReader()
            reader.SetFileNames([r.path for r in run])
            what = r0.path if len(run) == 1 else f"{r0.path} .. {run[-1].path}"
        else:
            reader = sitk.ImageFileReader()
            reader.SetFileName(r0.path)
            what = r0.path
        reader.SetNumberOfThreads(1)  # the pool already runs one task per thread
        try:
            image = reader.Execute()
        except RuntimeError as exc:
            if len(run) > 1 and _is_single(r0):
                for k, rec in enumerate(run):  # name the file that fails
                    read((start + k, [rec]))
            raise FormatError(
                f"SimpleITK cannot decode {what}: {_first_line(exc)} (backend='pydicom' "
                "loads the rest of a series without undecodable images)"
            ) from None
        if image.GetNumberOfComponentsPerPixel() != 1:
            raise FormatError(f"{what}: colour pixels; load it with backend='pydicom'")
        pixels = sitk.GetArrayViewFromImage(image)
        # Stored planes: a mosaic is one plane of the whole mosaic, cut into tiles below.
        p_rows, p_cols = r0.stored_rows, r0.stored_columns
        n = pixels.size // (p_rows * p_cols)
        if r0.mosaic_tile is not None:
            fits = n == 1
        elif r0.frame is None:
            fits = n == len(run)
        else:
            fits = n > max(r.frame or 0 for r in run)
        if pixels.size != n * p_rows * p_cols or not fits:
            raise FormatError(
                f"SimpleITK decoded {what} to {image.GetSize()} voxels; the header declares "
                f"{len(run) if _is_single(r0) else r0.n_frames_in_file} image(s) of "
                f"{p_cols}x{p_rows}"
            )
        planes = pixels.reshape(n, p_rows, p_cols)
        # One run is consecutive slots; single-frame runs take planes 0..n-1 in order.
        for slot, rec in enumerate(run):
            if rec.mosaic_tile is not None:
                # The pydicom path's row-by-row tile indexing (FileDecoder.stored).
                out[start + slot] = mosaic_tile(planes[0], rec)
            else:
                out[start + slot] = planes[slot if rec.frame is None else rec.frame]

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


def _apply_pixel_conventions(
    info: SeriesInfo, plan: PixelPlan, stack: np.ndarray, meta: dict[str, Any]
) -> float | None:
    """Padding and MONOCHROME1 as the pydicom backend handles them; the padding value.

    GDCM has already applied Rescale Slope/Intercept, so the padding range is mapped into
    modality values first (exact: integer data with an integral rescale stays integral).
    Returns the value padding was replaced with (None without padding); ``meta`` gets
    ``padding`` and the actions, as from :func:`shearcast.io.dicom.load_dicom`.
    """
    actions: list[str] = meta["actions"]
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
        value = keep_min if math.isfinite(keep_min) else fill_value(info.modality, stack.dtype)
        n = 0
        for k, mask in masks:
            stack[k][mask] = value
            n += int(mask.sum())
        meta["padding"] = {"value": r0.padding_value, "replaced_with": value, "voxels": n}
        actions.append(f"replaced {n} padding voxels ({r0.padding_value}) with {value:g}")
        return value
    return None


def _narrow_integral(stack: np.ndarray) -> np.ndarray:
    # Integral values whose declared range did not fit int16: int16 if the actual ones do.
    lo, hi = float(stack.min()), float(stack.max())
    if -32768 <= lo and hi <= 32767:
        return stack.astype(np.int16)
    return stack
