# SPDX-License-Identifier: BSD-3-Clause
"""DICOM series discovery and loading with pydicom.

Three steps, each usable on its own:

* :func:`scan` reads the headers (never the pixel data) of a folder, a file, a DICOMDIR or
  a list of files and groups the images into series (:class:`SeriesInfo`), counting what
  it skipped (:class:`ScanResult`). :func:`list_series` returns just the series.
* :func:`load_dicom` decodes one series on a thread pool straight into a preallocated
  array, applies the Modality LUT (PS3.3 C.11.1) and returns a :class:`shearcast.Volume`.
* :func:`build_volume` turns an already decoded stack plus its :class:`SeriesInfo` into a
  Volume with the same geometry handling (gantry tilt and slice-spacing correction); the
  SimpleITK backend uses it.

See ``docs/loading.md`` for the rules (grouping, sorting, correction) and the JSON schema
of :meth:`SeriesInfo.to_dict` / :meth:`ScanResult.to_dict`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import threading
import warnings
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, Literal

import numpy as np

from shearcast.errors import (
    DicomSeriesError,
    FormatError,
    ParameterError,
    SeriesNotFoundError,
    ShearcastError,
    VolumeError,
)
from shearcast.volume import Volume

from ._dicom_geometry import StackGeometry, analyse_stack, resample_slices
from ._dicom_pixels import (
    LUMA_WEIGHTS,
    FileDecoder,
    PixelPlan,
    RangeOverflow,
    modality_values,
    native_truncation,
    plan_pixels,
)
from ._dicom_scan import FrameRecord, ScanCounts, expand_inputs, group_records, scan_files
from .formats import check_memory_budget, check_threads

__all__ = [
    "DEFAULT_MEMORY_BUDGET",
    "MIN_STACK_IMAGES",
    "ColourImageWarning",
    "FrameInfo",
    "GeometryWarning",
    "ImageProblem",
    "PartialSeriesWarning",
    "PathsArg",
    "ResampleChoice",
    "ScanResult",
    "SeriesInfo",
    "SeriesSelectionWarning",
    "SpacingReport",
    "build_volume",
    "check_load_options",
    "fill_value",
    "list_series",
    "load_dicom",
    "load_series",
    "scan",
    "select_series",
    "value_report",
]

#: Default ``memory_budget`` of :func:`load_dicom`: 8 GiB for the output array.
DEFAULT_MEMORY_BUDGET = 8 << 30
#: Planes within this angle (degrees) of a patient axis get that plane's name.
ORIENTATION_LABEL_TOL_DEG = 20.0
#: Fewest images a stack may keep once images with invalid geometry are left out of it:
#: below this the series is refused (DicomSeriesError) rather than loaded as a 2D remnant.
MIN_STACK_IMAGES = 2

ResampleChoice = Literal["auto", "none"] | bool
#: What the loaders accept as input: a folder, a file, a DICOMDIR or a list of files.
PathsArg = str | os.PathLike[str] | Iterable[str | os.PathLike[str]]
_RESAMPLE_CHOICES = ("auto", "none", True, False)


class GeometryWarning(UserWarning):
    """A series is not a regular grid (gantry tilt, non-uniform spacing, missing slices)."""


class SeriesSelectionWarning(UserWarning):
    """Several series were found and one was chosen for the caller."""


class PartialSeriesWarning(UserWarning):
    """Some images of a series were left out (undecodable, truncated, invalid geometry)."""


class ColourImageWarning(UserWarning):
    """Colour images were reduced to one value per pixel (luma) to make a scalar volume."""


# -- reports --------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SpacingReport:
    """Slice gaps measured along the normal of ImageOrientationPatient.

    Attributes
    ----------
    min_gap, max_gap, mean_gap : float or None
        Gaps between consecutive sorted slices in mm (None for a single slice).
    uniform : bool
        Whether every gap is within 1 % (or 0.01 mm) of the median.
    missing_slices : int
        Slices missing from gaps that are a multiple of the usual one.
    """

    min_gap: float | None
    max_gap: float | None
    mean_gap: float | None
    uniform: bool
    missing_slices: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (``docs/loading.md``)."""
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class FrameInfo:
    """Where the images of an enhanced (multi-frame) series come from (PS3.3 C.7.6.16).

    Attributes
    ----------
    n_files : int
        Multi-frame files contributing frames.
    frames_in_files : int
        NumberOfFrames (0028,0008) summed over those files.
    frame_type : str
        FrameType (0008,9007) of the frames in this series, backslash-separated.
    """

    n_files: int
    frames_in_files: int
    frame_type: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class ImageProblem:
    """An image of a series that the loader leaves out, found from the headers alone.

    Attributes
    ----------
    image : str
        The image: its file, plus ``[frame n]`` or ``[mosaic tile n]`` (FrameRecord.label).
    file : str
        Its file.
    slice : int or None
        1-based position in the sorted stack (None for an image left out of the stack).
    problem : str
        What is wrong, naming the DICOM attribute.
    """

    image: str
    file: str
    slice: int | None
    problem: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (``docs/loading.md``)."""
        return dataclasses.asdict(self)


def _orientation_label(normal: np.ndarray) -> str:
    axis = int(np.argmax(np.abs(normal)))
    angle = math.degrees(math.acos(min(1.0, float(abs(normal[axis])))))
    if angle > ORIENTATION_LABEL_TOL_DEG:
        return "oblique"
    return ("sagittal", "coronal", "axial")[axis]


@dataclasses.dataclass(frozen=True)
class SeriesInfo:
    """One series found by the header scan: identity, geometry report and planned actions.

    Attributes
    ----------
    uid : str
        Selector of this series: the SeriesInstanceUID (0020,000E), with ``#n`` appended
        when images of one UID had to be split into several series.
    series_uid : str
        The SeriesInstanceUID itself.
    modality, description : str
        Modality (0008,0060) and SeriesDescription (0008,103E).
    number : int or None
        SeriesNumber (0020,0011).
    n_images : int
        Images (frames) in the series.
    shape : (nz, ny, nx)
        Raw stack shape: images x Rows x Columns.
    spacing : (dz, dy, dx)
        Raw spacing in mm: mean gap along the normal, PixelSpacing row and column spacing.
    files : tuple of str
        Source files in geometric order (each once).
    positions : tuple of (x, y, z)
        ImagePositionPatient of each image, sorted along the normal.
    orientation : tuple of 6 floats or None
        ImageOrientationPatient (0020,0037).
    slice_gaps : SpacingReport
        Gap statistics and missing slices.
    tilt_deg : float
        Angle between the slice step (IPP) and the slice normal, signed about the row
        direction; 0 for an orthogonal stack. ``gantry_tilt_tag`` is GantryDetectorTilt
        (0018,1120) as stored (vendor sign conventions differ).
    orientation_label : str
        ``axial``, ``coronal``, ``sagittal`` or ``oblique`` (normal more than 20 degrees
        from every patient axis).
    rescale : (slope, intercept)
        Rescale Slope/Intercept of the first image; ``rescale_values`` lists every
        distinct pair (per frame for enhanced objects).
    transfer_syntaxes : tuple of str
        Transfer Syntax UIDs (0002,0010) met in the series.
    photometric : str
        PhotometricInterpretation (0028,0004).
    bits : (allocated, stored, pixel_representation)
        BitsAllocated, BitsStored and PixelRepresentation (0 unsigned, 1 signed).
    frames : FrameInfo or None
        Set for images from multi-frame objects.
    planned_actions : tuple of str
        What :func:`load_dicom` with ``resample="auto"`` will do about each problem.
    corrected_shape, corrected_spacing
        Shape ``(nz, ny, nx)`` and spacing ``(dz, dy, dx)`` after that correction.
    split_reason : str
        Why this series was split from others of the same UID (empty if it was not).
    invalid_geometry : tuple of ImageProblem
        Images of this series left out of the stack because their ImagePositionPatient,
        ImageOrientationPatient or PixelSpacing is missing or invalid (not counted in
        ``n_images``, ``files`` or ``shape``). With fewer than :data:`MIN_STACK_IMAGES`
        images left, loading raises :class:`~shearcast.errors.DicomSeriesError`.
    truncated : tuple of ImageProblem
        Images of the stack whose native Pixel Data is cut short (known from the header
        scan: file size and the Pixel Data offset and length); loading skips them.
    """

    uid: str
    series_uid: str
    modality: str
    description: str
    number: int | None
    n_images: int
    shape: tuple[int, int, int]
    spacing: tuple[float, float, float]
    files: tuple[str, ...]
    positions: tuple[tuple[float, float, float], ...]
    orientation: tuple[float, ...] | None
    slice_gaps: SpacingReport
    tilt_deg: float
    gantry_tilt_tag: float | None
    orientation_label: str
    rescale: tuple[float, float]
    rescale_values: tuple[tuple[float, float], ...]
    transfer_syntaxes: tuple[str, ...]
    photometric: str
    bits: tuple[int, int, int]
    frames: FrameInfo | None
    planned_actions: tuple[str, ...]
    corrected_shape: tuple[int, int, int]
    corrected_spacing: tuple[float, float, float]
    split_reason: str
    patient_position: str
    window_presets: tuple[tuple[float, float], ...]
    padding_value: int | None
    records: tuple[FrameRecord, ...] = dataclasses.field(repr=False, compare=False)
    geometry: StackGeometry = dataclasses.field(repr=False, compare=False)
    invalid_geometry: tuple[ImageProblem, ...] = ()
    truncated: tuple[ImageProblem, ...] = ()

    @property
    def needs_resampling(self) -> bool:
        """True when the raw stack is sheared or irregularly spaced."""
        return self.geometry.needs_resampling

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary; the schema is in ``docs/loading.md``."""
        return {
            "uid": self.uid,
            "series_uid": self.series_uid,
            "modality": self.modality,
            "description": self.description,
            "number": self.number,
            "n_images": self.n_images,
            "shape": list(self.shape),
            "spacing": list(self.spacing),
            "orientation": list(self.orientation) if self.orientation else None,
            "orientation_label": self.orientation_label,
            "first_position": list(self.positions[0]) if self.positions else None,
            "last_position": list(self.positions[-1]) if self.positions else None,
            "slice_gaps": self.slice_gaps.to_dict(),
            "tilt_deg": self.tilt_deg,
            "gantry_tilt_tag": self.gantry_tilt_tag,
            "rescale": {"slope": self.rescale[0], "intercept": self.rescale[1]},
            "rescale_values": [list(p) for p in self.rescale_values],
            "transfer_syntaxes": list(self.transfer_syntaxes),
            "photometric": self.photometric,
            "bits": {
                "allocated": self.bits[0],
                "stored": self.bits[1],
                "signed": bool(self.bits[2]),
            },
            "frames": self.frames.to_dict() if self.frames else None,
            "patient_position": self.patient_position,
            "window_presets": [{"center": c, "width": w} for c, w in self.window_presets],
            "padding_value": self.padding_value,
            "split_reason": self.split_reason,
            "planned_actions": list(self.planned_actions),
            "corrected_shape": list(self.corrected_shape),
            "corrected_spacing": list(self.corrected_spacing),
            "n_files": len(self.files),
            "invalid_geometry": [p.to_dict() for p in self.invalid_geometry],
            "truncated_images": [p.to_dict() for p in self.truncated],
        }


@dataclasses.dataclass(frozen=True)
class ScanResult:
    """Every series found under the inputs and what was skipped.

    Attributes
    ----------
    source : str or tuple of str
        The folder/file given, or the list of files.
    series : tuple of SeriesInfo
        Image series, ordered by SeriesNumber then UID.
    n_files : int
        Files examined (DICOMDIR indexes not included).
    non_dicom, non_image, no_pixel_data, unreadable, dicomdir : int
        Files skipped: not DICOM (incl. empty files), DICOM objects that are not images
        (SR, presentation states, ...), image headers without Pixel Data, unreadable
        headers; DICOMDIR indexes that were followed.
    notes : tuple of str
        One line per skipped file (the first 20).
    """

    source: str | tuple[str, ...]
    series: tuple[SeriesInfo, ...]
    n_files: int
    non_dicom: int
    non_image: int
    no_pixel_data: int
    unreadable: int
    dicomdir: int
    notes: tuple[str, ...]

    @property
    def skipped(self) -> int:
        """Files that contributed no image."""
        return self.non_dicom + self.non_image + self.no_pixel_data + self.unreadable

    def summary(self) -> str:
        """One line: what was found and skipped."""
        parts = [f"{len(self.series)} series in {self.n_files} files"]
        for name in ("non_dicom", "non_image", "no_pixel_data", "unreadable"):
            n = getattr(self, name)
            if n:
                parts.append(f"{n} {name.replace('_', '-')}")
        return ", ".join(parts)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary; the schema is in ``docs/loading.md``."""
        return {
            "source": self.source if isinstance(self.source, str) else list(self.source),
            "n_files": self.n_files,
            "skipped": {
                "non_dicom": self.non_dicom,
                "non_image": self.non_image,
                "no_pixel_data": self.no_pixel_data,
                "unreadable": self.unreadable,
            },
            "dicomdir": self.dicomdir,
            "notes": list(self.notes),
            "series": [s.to_dict() for s in self.series],
        }


# -- building the report ------------------------------------------------------------------


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def _listing_of(problems: Sequence[ImageProblem], most: int = 5) -> str:
    """``image (problem); ...`` for the first ``most`` problems."""
    text = "; ".join(f"{p.image} ({p.problem})" for p in problems[:most])
    return text + (f"; ... and {len(problems) - most} more" if len(problems) > most else "")


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def _left_out_actions(
    geom: StackGeometry, invalid: Sequence[ImageProblem], truncated: Sequence[ImageProblem]
) -> list[str]:
    """What load will do about images it knows from the headers it cannot use."""
    actions = []
    if invalid:
        names = ", ".join(p.image for p in invalid[:5])
        more = f" and {len(invalid) - 5} more" if len(invalid) > 5 else ""
        actions.append(
            f"leave out {_plural(len(invalid), 'image')} with invalid geometry ({names}{more})"
        )
        if geom.n < MIN_STACK_IMAGES:
            actions.append(
                f"refuse to load (DicomSeriesError): {_plural(geom.n, 'image')} with valid "
                f"geometry left, a stack needs {MIN_STACK_IMAGES}"
            )
    if truncated:
        files = ", ".join(dict.fromkeys(p.file for p in truncated))
        what = (
            f"skip {_plural(len(truncated), 'truncated image')} "
            f"({'files' if ', ' in files else 'file'} {files})"
        )
        bad = {p.slice - 1 for p in truncated if p.slice is not None}
        good = [k for k in range(geom.n) if k not in bad]
        if not good:
            actions.append(f"refuse to load (FormatError): every image is truncated ({files})")
        elif geom.needs_resampling:
            actions.append(f"{what}, resample from the other {len(good)}")
        else:
            holes = [k + 1 for k in sorted(bad) if good[0] < k < good[-1]]
            parts = [what]
            if holes:
                parts.append(
                    f"interpolate slice{'s' if len(holes) > 1 else ''} "
                    f"{', '.join(map(str, holes))} of {geom.n} from the neighbours "
                    "(resample='none' refuses: DicomSeriesError)"
                )
            if len(holes) < len(bad):
                parts.append(f"shorten the stack to {good[-1] - good[0] + 1} slices")
            actions.append(", ".join(parts))
    return actions


def _planned_actions(
    geom: StackGeometry, records: Sequence[FrameRecord], plan: PixelPlan
) -> list[str]:
    actions = []
    nz, ny, nx = geom.grid_shape
    if geom.sheared:
        actions.append(
            f"resample tilt {geom.tilt_deg:+.1f}° (shift each slice in its plane; "
            f"{geom.rows}x{geom.columns} -> {ny}x{nx} pixels)"
        )
    if not geom.uniform:
        what = f"{geom.n_missing} missing slice(s)" if geom.n_missing else "non-uniform spacing"
        actions.append(
            f"fill {what}: resample {geom.n} slices with gaps {_fmt(float(geom.gaps.min()))}-"
            f"{_fmt(float(geom.gaps.max()))} mm onto {nz} slices of "
            f"{_fmt(float(np.linalg.norm(geom.grid_affine[:3, 2])))} mm (linear along the normal)"
        )
    r0 = records[0]
    if r0.padding_value is not None:
        actions.append(
            f"replace PixelPaddingValue {r0.padding_value} with the smallest non-padding value"
        )
    if plan.invert:
        actions.append("invert MONOCHROME1 so that larger values are brighter")
    if plan.colour:
        actions.append(f"reduce {r0.photometric} colour to luma (ITU-R BT.601; ColourImageWarning)")
    elif plan.dtype.kind == "f":
        actions.append("rescale to float32 (non-integral slope/intercept)")
    elif plan.check_range:
        actions.append(
            f"rescale to int16, checked per image (the declared range "
            f"{_fmt(plan.declared_min)}..{_fmt(plan.declared_max)} exceeds int16; float32 "
            "if the values do)"
        )
    if r0.mosaic_tile is not None and r0.mosaic_size is not None:
        actions.append(
            f"un-mosaic Siemens mosaic: {r0.mosaic_images} tiles of {r0.rows}x{r0.columns} "
            f"from each {r0.mosaic_size[0]}x{r0.mosaic_size[1]} image"
        )
    return actions


def _make_series_info(
    uid: str,
    records: Sequence[FrameRecord],
    split_reason: str,
    rejected: Sequence[FrameRecord] = (),
) -> SeriesInfo:
    r0 = records[0]
    has_geometry = r0.orientation is not None and all(r.position is not None for r in records)
    geom = analyse_stack(
        [r.position or (0.0, 0.0, 0.0) for r in records] if has_geometry else None,
        r0.orientation if has_geometry else None,
        r0.pixel_spacing,
        r0.rows,
        r0.columns,
        fallback_step=r0.spacing_between_slices or r0.slice_thickness,
        count=len(records),
    )
    ordered = tuple(records[i] for i in geom.order)
    plan = plan_pixels(ordered)
    invalid = tuple(
        ImageProblem(r.label, r.path, None, r.geometry_issue or "invalid geometry")
        for r in rejected
    )
    truncated = tuple(
        ImageProblem(r.label, r.path, k + 1, why)
        for k, r in enumerate(ordered)
        if (why := native_truncation(r))
    )
    gaps = geom.gaps
    spacing_report = SpacingReport(
        min_gap=float(gaps.min()) if gaps.size else None,
        max_gap=float(gaps.max()) if gaps.size else None,
        mean_gap=float(gaps.mean()) if gaps.size else None,
        uniform=geom.uniform,
        missing_slices=geom.n_missing,
    )
    multi = [r for r in ordered if r.frame is not None]
    frames = None
    if multi:
        files_mf = {r.path: r.n_frames_in_file for r in multi}
        frames = FrameInfo(
            n_files=len(files_mf),
            frames_in_files=sum(files_mf.values()),
            frame_type="\\".join(r0.image_type),
        )
    grid_sp = np.linalg.norm(geom.grid_affine[:3, :3], axis=0)
    # WindowCenter/Width may be multi-valued (PS3.3 C.11.2.1.2): pairs in order.
    windows = tuple(zip(r0.window_centers, r0.window_widths, strict=False))
    return SeriesInfo(
        uid=uid,
        series_uid=r0.series_uid,
        modality=r0.modality,
        description=r0.description,
        number=r0.series_number,
        n_images=len(ordered),
        shape=(len(ordered), r0.rows, r0.columns),
        spacing=(abs(geom.slice_step), geom.dy, geom.dx),
        files=tuple(dict.fromkeys(r.path for r in ordered)),
        positions=tuple((float(p[0]), float(p[1]), float(p[2])) for p in geom.positions),
        orientation=r0.orientation,
        slice_gaps=spacing_report,
        tilt_deg=round(geom.tilt_deg, 4),
        gantry_tilt_tag=r0.gantry_tilt,
        orientation_label=_orientation_label(geom.normal) if has_geometry else "unknown",
        rescale=(r0.slope, r0.intercept),
        rescale_values=tuple(dict.fromkeys((r.slope, r.intercept) for r in ordered)),
        transfer_syntaxes=tuple(sorted({r.transfer_syntax for r in ordered})),
        photometric=r0.photometric,
        bits=(r0.bits_allocated, r0.bits_stored, r0.pixel_representation),
        frames=frames,
        planned_actions=tuple(
            _left_out_actions(geom, invalid, truncated) + _planned_actions(geom, ordered, plan)
        ),
        corrected_shape=geom.grid_shape,
        corrected_spacing=(float(grid_sp[2]), float(grid_sp[1]), float(grid_sp[0])),
        split_reason=split_reason,
        patient_position=r0.patient_position,
        window_presets=windows,
        padding_value=r0.padding_value,
        records=ordered,
        geometry=geom,
        invalid_geometry=invalid,
        truncated=truncated,
    )


def scan(
    path_or_files: PathsArg,
    *,
    recursive: bool = True,
    threads: int | None = None,
) -> ScanResult:
    """Find every DICOM image series under a folder, a file, a DICOMDIR or a file list.

    Only headers are read (``dcmread(stop_before_pixels=True)``), on a thread pool.
    Grouping: SeriesInstanceUID, then orientation, size, pixel spacing and ImageType /
    FrameType; images sharing a position are split apart (``docs/loading.md``).

    Parameters
    ----------
    path_or_files : path or iterable of paths
        A folder (searched recursively unless ``recursive=False``), one file (a DICOMDIR
        stands for the files it references, PS3.10 7.2), or a list of files.
    recursive : bool, optional
        Search sub-folders of a folder.
    threads : int, optional
        Worker threads for the header scan (default 1, at most 8): the parsing holds the
        GIL, so more threads only help on slow (network) storage.

    Returns
    -------
    ScanResult

    Raises
    ------
    DicomSeriesError
        If the path does not exist.
    """
    files = expand_inputs(path_or_files, recursive=recursive)
    records, counts = scan_files(files, threads=threads)
    series = tuple(_make_series_info(*group) for group in group_records(records))
    source: str | tuple[str, ...]
    if isinstance(path_or_files, (str, os.PathLike)):
        source = str(path_or_files)
    else:
        source = tuple(files)
    return _scan_result(source, series, counts)


def _scan_result(
    source: str | tuple[str, ...], series: tuple[SeriesInfo, ...], counts: ScanCounts
) -> ScanResult:
    return ScanResult(
        source=source,
        series=series,
        n_files=counts.n_files,
        non_dicom=counts.non_dicom,
        non_image=counts.non_image,
        no_pixel_data=counts.no_pixel_data,
        unreadable=counts.unreadable,
        dicomdir=counts.dicomdir,
        notes=tuple(counts.notes),
    )


def list_series(path: PathsArg, *, recursive: bool = True) -> list[SeriesInfo]:
    """The image series under ``path`` (header scan only); see :func:`scan`."""
    return list(scan(path, recursive=recursive).series)


def _no_series_error(result: ScanResult) -> ShearcastError:
    if isinstance(result.source, str) and os.path.isfile(result.source) and result.notes:
        return FormatError(result.notes[0])
    detail = f" ({result.summary()}; e.g. {result.notes[0]})" if result.notes else ""
    if result.n_files == 0:
        detail = " (the folder holds no files)"
    return DicomSeriesError(f"no DICOM image series found in {result.source!r}{detail}")


def _describe(info: SeriesInfo) -> str:
    desc = f" {info.description!r}" if info.description else ""
    size = f"{info.shape[1]}x{info.shape[2]}"
    return f"{info.uid} ({info.modality}{desc}, {info.n_images} images {size})"


def _listing(infos: Sequence[SeriesInfo], *, reasons: bool = False, most: int = 10) -> str:
    """Up to ``most`` series described on one line (error messages stay readable)."""
    parts = [
        _describe(s) + (f" [{s.split_reason}]" if reasons and s.split_reason else "")
        for s in infos[:most]
    ]
    if len(infos) > most:
        parts.append(f"... and {len(infos) - most} more")
    return "; ".join(parts)


def select_series(result: ScanResult, series: str | None = None) -> SeriesInfo:
    """Pick one series of a scan.

    Parameters
    ----------
    result : ScanResult
    series : str, optional
        A :attr:`SeriesInfo.uid` (``"1.2.3"`` or ``"1.2.3#2"``). ``None`` takes the only
        series, or, when there are several, the largest one (most voxels) with a
        :class:`SeriesSelectionWarning` that lists the others.

    Raises
    ------
    DicomSeriesError
        No series at all, or a bare SeriesInstanceUID whose images were split into several
        series (the message lists them and why they were split).
    SeriesNotFoundError
        ``series`` matches no series; the message lists the available UIDs.
    """
    if not result.series:
        raise _no_series_error(result)
    if series is None:
        if len(result.series) == 1:
            return result.series[0]
        best = max(
            result.series,
            key=lambda s: (s.shape[0] * s.shape[1] * s.shape[2], -result.series.index(s)),
        )
        others = _listing([s for s in result.series if s is not best])
        warnings.warn(
            f"{len(result.series)} series found; loading the largest, {_describe(best)}. "
            f"Pass series= to choose another: {others}",
            SeriesSelectionWarning,
            stacklevel=3,
        )
        return best
    if not isinstance(series, str):
        raise ParameterError(f"series must be a SeriesInstanceUID string, got {series!r}")
    for s in result.series:
        if s.uid == series:
            return s
    parts = [s for s in result.series if s.series_uid == series]
    if parts:
        listing = _listing(parts, reasons=True)
        raise DicomSeriesError(
            f"series {series} was split into {len(parts)} series because its images differ "
            f"({listing}); pass one of these UIDs"
        )
    available = _listing(list(result.series))
    raise SeriesNotFoundError(f"series {series!r} not found; available: {available}")


# -- loading --------------------------------------------------------------------------------


def _check_resample(resample: Any) -> bool | None:
    """``True``: correct when needed; ``False``: keep the raw stack."""
    if isinstance(resample, bool):
        return resample
    if resample in ("auto", "none"):
        return bool(resample == "auto")
    raise ParameterError(
        f"resample must be one of {', '.join(repr(c) for c in _RESAMPLE_CHOICES)}, got {resample!r}"
    )


def check_load_options(resample: Any, memory_budget: Any, threads: Any) -> tuple[bool, int]:
    """Validate the options both DICOM backends take: ``(correct, worker threads)``.

    Internal API shared with :mod:`shearcast.io.sitk`.

    Raises
    ------
    ParameterError
        Naming the bad option and the valid choices.
    """
    correct = bool(_check_resample(resample))
    check_memory_budget(0, memory_budget, "")  # validates memory_budget only
    return correct, check_threads(threads)


def _check_budget(shape: Sequence[int], itemsize: int, budget: int | None, what: str) -> None:
    need = math.prod(int(v) for v in shape) * itemsize
    check_memory_budget(need, budget, f"{what} ({'x'.join(str(v) for v in shape)} array)")


def fill_value(modality: str, dtype: np.dtype[Any]) -> float:
    """Default value for voxels no slice covers after tilt correction: air for CT, else 0.

    Clamped to ``dtype``'s range for integer output. A series with PixelPaddingValue
    uses the padding replacement value instead (both backends).
    """
    value = -1024.0 if modality == "CT" else 0.0
    if dtype.kind in "iu":
        info = np.iinfo(dtype)
        value = float(min(max(value, info.min), info.max))
    return value


def _base_meta(info: SeriesInfo, source: Any) -> dict[str, Any]:
    return {
        "series_uid": info.series_uid,
        "series": info.uid,
        "series_number": info.number,
        "description": info.description,
        "modality": info.modality,
        "patient_position": info.patient_position,
        "window_presets": [{"center": c, "width": w} for c, w in info.window_presets],
        "source_path": source,
        "source_files": list(info.files),
        "transfer_syntaxes": list(info.transfer_syntaxes),
        "rescale": (
            {"slope": info.rescale[0], "intercept": info.rescale[1]}
            if len(info.rescale_values) == 1
            else {"per_frame": [list(p) for p in info.rescale_values]}
        ),
        "tilt_deg": info.tilt_deg,
        "slice_gaps_mm": [info.slice_gaps.min_gap, info.slice_gaps.max_gap],
        "missing_slices": info.slice_gaps.missing_slices,
        "tilt_corrected": False,
        "resampled": False,
        "monochrome1_inverted": info.photometric.upper() == "MONOCHROME1",
        "actions": [],
    }


def _geometry_warning(info: SeriesInfo, correct: bool) -> None:
    g = info.geometry
    if not g.needs_resampling:
        return
    problems = []
    if g.sheared:
        problems.append(f"gantry tilt {info.tilt_deg:+.2f}° (sheared stack)")
    if not g.uniform:
        problems.append(
            f"non-uniform slice spacing {info.slice_gaps.min_gap:.4g}-"
            f"{info.slice_gaps.max_gap:.4g} mm"
            + (f", {g.n_missing} missing slice(s)" if g.n_missing else "")
        )
    if correct:
        todo = (
            f"resampled onto a regular {'x'.join(map(str, g.grid_shape))} grid in the "
            "acquisition plane (see Volume.meta['actions'])"
        )
    else:
        todo = "kept the raw stack (resample='none'): the affine carries the mean slice step"
    warnings.warn(
        f"series {info.uid}: {'; '.join(problems)}; {todo}", GeometryWarning, stacklevel=3
    )


def _leave_out_invalid_geometry(info: SeriesInfo, meta: dict[str, Any], stacklevel: int) -> None:
    """Refuse a stack left too small by images with invalid geometry, else warn loudly.

    Those images were set aside by the header scan (``info.invalid_geometry``); they are
    never in the stack. Both backends call this before building the volume.
    """
    problems = info.invalid_geometry
    if not problems:
        return
    listing = _listing_of(problems)
    if info.n_images < MIN_STACK_IMAGES:
        raise DicomSeriesError(
            f"series {info.uid}: {_plural(len(problems), 'image')} with invalid geometry "
            f"({listing}) leave {_plural(info.n_images, 'image')} with valid geometry, fewer "
            f"than the {MIN_STACK_IMAGES} a stack needs; fix the headers, or pass one file "
            "alone to load it as a single image"
        )
    warnings.warn(
        f"series {info.uid}: {_plural(len(problems), 'image')} with invalid geometry "
        f"LEFT OUT of the stack ({listing}); the volume is built from the other "
        f"{info.n_images}",
        PartialSeriesWarning,
        stacklevel=stacklevel + 1,
    )
    meta["invalid_geometry"] = [p.to_dict() for p in problems]
    meta["actions"].insert(0, f"left out {_plural(len(problems), 'image')} with invalid geometry")


def _warn_colour(info: SeriesInfo, meta: dict[str, Any], actions: list[str]) -> None:
    # Colour is not a scalar volume: keep it usable, but never silently (docs/loading.md).
    weights = ", ".join(f"{w:g}" for w in LUMA_WEIGHTS)
    warnings.warn(
        f"series {info.uid}: {info.photometric} colour images reduced to one value per pixel "
        f"(luma, ITU-R BT.601 weights {weights}); the volume is float32 grey",
        ColourImageWarning,
        stacklevel=4,
    )
    meta["colour_to_luma"] = {"photometric": info.photometric, "weights": list(LUMA_WEIGHTS)}
    actions.append(f"reduced {info.photometric} colour to luma (ITU-R BT.601)")


@dataclasses.dataclass
class _Pass:
    """What one decoding pass found, keyed by slot (index into the records decoded)."""

    failed: dict[int, Exception] = dataclasses.field(default_factory=dict)
    overflow: list[int] = dataclasses.field(default_factory=list)
    masks: list[tuple[int, np.ndarray]] = dataclasses.field(default_factory=list)
    vmin: float = math.inf

    def merge(self, other: _Pass) -> None:
        self.failed.update(other.failed)
        self.overflow.extend(other.overflow)
        self.masks.extend(other.masks)
        self.vmin = min(self.vmin, other.vmin)


def _decode_into(
    records: Sequence[FrameRecord],
    plan: PixelPlan,
    out: np.ndarray | None,
    pool: ThreadPoolExecutor,
    slots: Iterable[int],
) -> _Pass:
    """Decode ``records[k]`` into ``out[k]`` for every k in ``slots``; one task per file.

    Each file is parsed and each stored frame decoded once (a mosaic is cut into its
    tiles). Nothing is retried: images that fail are recorded, and so are images whose
    values overflow an int16 plan. With ``out=None`` the values go to a per-task scratch
    plane and only the findings are kept (the padding pre-pass).
    """
    by_file: dict[str, list[int]] = {}
    for k in slots:
        by_file.setdefault(records[k].path, []).append(k)

    def task(file_slots: list[int]) -> _Pass:
        found = _Pass()
        decoder = FileDecoder([records[k] for k in file_slots])
        scratch = None
        for k in file_slots:
            rec = records[k]
            if out is not None:
                target = out[k]
            else:
                if scratch is None:
                    scratch = np.empty((rec.rows, rec.columns), plan.dtype)
                target = scratch
            try:
                mask, vmin = modality_values(decoder.stored(rec), rec, plan, target)
            except RangeOverflow:
                found.overflow.append(k)
                continue
            except (ShearcastError, OSError, ValueError) as exc:
                found.failed[k] = exc
                continue
            found.vmin = min(found.vmin, vmin)
            if mask is not None and out is not None:
                found.masks.append((k, np.packbits(mask, axis=None)))
        return found

    result = _Pass()
    for found in pool.map(task, by_file.values()):
        result.merge(found)
    return result


def _apply_padding(out: np.ndarray, masks: list[tuple[int, np.ndarray]], value: float) -> int:
    n = 0
    plane = out.shape[1] * out.shape[2]
    for k, packed in masks:
        mask = np.unpackbits(packed, count=plane).astype(bool).reshape(out.shape[1:])
        out[k][mask] = value
        n += int(mask.sum())
    return n


def _float_plan(plan: PixelPlan) -> PixelPlan:
    return dataclasses.replace(plan, dtype=np.dtype(np.float32), check_range=False)


class _SliceSource:
    """Raw sorted slices decoded on demand (with read-ahead on the pool) for resampling.

    Each slice is decoded once, in the plan's dtype, with padding already replaced; a
    slice that cannot be decoded is recorded in ``failed`` and handed out as None, which
    the resampler treats as a missing slice. RangeOverflow propagates.
    """

    def __init__(
        self,
        records: Sequence[FrameRecord],
        plan: PixelPlan,
        pool: ThreadPoolExecutor,
        pad_value: float | None,
    ) -> None:
        self.records = records
        self.plan = plan
        self.pool = pool
        self.pad_value = pad_value
        self.cache: dict[int, Future[np.ndarray | None]] = {}
        self.failed: dict[int, Exception] = {}
        self.lock = threading.Lock()
        by_file: dict[str, list[FrameRecord]] = {}
        for rec in records:
            by_file.setdefault(rec.path, []).append(rec)
        self.decoders = {path: FileDecoder(recs) for path, recs in by_file.items()}

    def _decode(self, q: int) -> np.ndarray | None:
        rec = self.records[q]
        out = np.empty((rec.rows, rec.columns), self.plan.dtype)
        try:
            stored = self.decoders[rec.path].stored(rec)
            mask, _ = modality_values(stored, rec, self.plan, out)
        except RangeOverflow:
            raise
        except (ShearcastError, OSError, ValueError) as exc:
            with self.lock:
                self.failed[q] = exc
            return None
        if mask is not None and self.pad_value is not None:
            out[mask] = self.pad_value
        return out

    def prefetch(self, qs: Sequence[int]) -> None:
        with self.lock:
            for q in list(self.cache):
                # Sorted access: slices behind are done (two kept for a failed neighbour).
                if q < min(qs) - 2:
                    del self.cache[q]
            for q in qs:
                if q not in self.cache:
                    self.cache[q] = self.pool.submit(self._decode, q)

    def __call__(self, q: int) -> np.ndarray | None:
        with self.lock:
            fut = self.cache.get(q)
            if fut is None:
                fut = self.cache[q] = self.pool.submit(self._decode, q)
        return fut.result()


def _partial_info(info: SeriesInfo, failed: Iterable[FrameRecord]) -> SeriesInfo:
    """``info`` without the images that failed (geometry, shape and reports redone)."""
    gone = set(failed)
    return _make_series_info(
        info.uid, [r for r in info.records if r not in gone], info.split_reason
    )


def _all_failed(info: SeriesInfo, first: Exception) -> ShearcastError:
    if isinstance(first, ShearcastError):
        return first
    return FormatError(f"series {info.uid}: no image could be decoded: {first}")


def _report_failures(
    info: SeriesInfo,
    failed: Mapping[FrameRecord, Exception],
    interpolated: Sequence[FrameRecord],
    meta: dict[str, Any],
    actions: list[str],
) -> None:
    """One loud PartialSeriesWarning and the meta entries for images left out."""
    labels = [r.label for r in info.records if r in failed]
    first = next(iter(failed.values()))
    how = (
        f"; {len(interpolated)} inside the stack were interpolated from their neighbours"
        if interpolated
        else ""
    )
    warnings.warn(
        f"series {info.uid}: {len(failed)} of {info.n_images} images could not be decoded "
        f"and were LEFT OUT ({first}){how}; the volume is built from the other "
        f"{info.n_images - len(failed)}",
        PartialSeriesWarning,
        stacklevel=4,
    )
    meta["skipped_images"] = labels
    meta["interpolated_images"] = [r.label for r in interpolated]
    actions.insert(0, f"left out {len(failed)} undecodable image(s)")
    if interpolated:
        actions.insert(1, f"interpolated {len(interpolated)} left-out image(s) along the normal")


def _fill_holes(
    out: np.ndarray, along: np.ndarray, holes: Sequence[int], good: Sequence[int]
) -> None:
    """Replace ``out[k]`` for each hole by linear interpolation between decoded neighbours.

    The same rule as :func:`resample_slices` for a missing slice (weights from the
    positions along the normal; integer output rounded), done in place.
    """
    ok = np.asarray(good)
    for k in holes:
        b = int(ok[np.searchsorted(ok, k)])
        a = int(ok[np.searchsorted(ok, k) - 1])
        w = float((along[k] - along[a]) / (along[b] - along[a]))
        plane = out[a].astype(np.float64)
        plane *= 1.0 - w
        plane += w * out[b]
        if out.dtype.kind in "iu":
            np.rint(plane, out=plane)
        out[k] = plane


def _load_raw(
    info: SeriesInfo,
    plan: PixelPlan,
    pre_failed: dict[FrameRecord, Exception],
    pool: ThreadPoolExecutor,
    *,
    correct: bool,
    meta: dict[str, Any],
) -> tuple[np.ndarray, np.ndarray, dict[FrameRecord, Exception], list[FrameRecord]]:
    """Decode the raw stack in one pass: (array, affine, failed images, interpolated ones)."""
    recs = info.records
    n = info.n_images
    skip = {k for k, r in enumerate(recs) if r in pre_failed}
    out = np.empty(info.shape, plan.dtype)
    found = _decode_into(recs, plan, out, pool, (k for k in range(n) if k not in skip))
    if found.overflow:
        # An image's values do not fit int16: the series becomes float32. The decoded
        # int16 planes are exact, so they are converted plane by plane (peak: int16 +
        # float32 = 1.5x the float32 result) and only the overflowing ones decoded again.
        wide = np.empty(info.shape, np.float32)
        for k in range(n):
            if k not in found.overflow and k not in found.failed and k not in skip:
                wide[k] = out[k]
        del out
        out = wide
        plan = _float_plan(plan)
        redo = found.overflow
        found.overflow = []
        found.merge(_decode_into(recs, plan, out, pool, redo))
        meta["actions"].append("rescaled to float32: values exceed the int16 range")
    if found.masks:
        pad_value = (
            found.vmin if math.isfinite(found.vmin) else fill_value(info.modality, out.dtype)
        )
        n_pad = _apply_padding(out, found.masks, pad_value)
        meta["padding"] = {"value": info.padding_value, "replaced_with": pad_value, "voxels": n_pad}
        meta["actions"].append(
            f"replaced {n_pad} padding voxels ({info.padding_value}) with {pad_value:g}"
        )
    failed = {**pre_failed, **{recs[k]: exc for k, exc in found.failed.items()}}
    bad = skip | set(found.failed)
    good = [k for k in range(n) if k not in bad]
    if not good:
        raise _all_failed(info, next(iter(failed.values())))
    holes = [k for k in sorted(bad) if good[0] < k < good[-1]]
    if holes and not correct:
        names = ", ".join(recs[k].label for k in holes[:3])
        raise DicomSeriesError(
            f"series {info.uid}: {len(holes)} image(s) inside the stack could not be decoded "
            f"({names}{', ...' if len(holes) > 3 else ''}); with resample='none' the stack "
            "would have a hole. Load with resample='auto' to interpolate them from their "
            "neighbours"
        )
    _fill_holes(out, info.geometry.along_normal, holes, good)
    if (good[0], good[-1]) == (0, n - 1):
        return out, info.geometry.raw_affine, failed, [recs[k] for k in holes]
    # Undecodable end slices shorten the stack (a view: no copy of the rest).
    kept = _make_series_info(info.uid, recs[good[0] : good[-1] + 1], info.split_reason)
    return out[good[0] : good[-1] + 1], kept.geometry.raw_affine, failed, [recs[k] for k in holes]


def _padding_prepass(
    info: SeriesInfo, plan: PixelPlan, pool: ThreadPoolExecutor
) -> tuple[float, dict[int, Exception], bool]:
    """Smallest non-padding value of the series, the images that fail, and overflow.

    Padding must be replaced before interpolation, by a value only known once every
    image is seen: decodes each image once (into a scratch plane) and keeps none.
    """
    found = _decode_into(info.records, plan, None, pool, range(info.n_images))
    vmin = found.vmin if math.isfinite(found.vmin) else fill_value(info.modality, plan.dtype)
    return vmin, found.failed, bool(found.overflow)


def _load_resampled(
    info: SeriesInfo,
    plan: PixelPlan,
    pre_failed: dict[FrameRecord, Exception],
    pool: ThreadPoolExecutor,
    *,
    memory_budget: int | None,
    meta: dict[str, Any],
) -> tuple[np.ndarray, SeriesInfo, dict[FrameRecord, Exception]]:
    """Correct tilt/spacing while decoding: (array, series it was built from, failed)."""
    failed = dict(pre_failed)
    work = _partial_info(info, failed) if failed else info
    pad_value: float | None = None
    if work.padding_value is not None:
        pad_value, bad, overflow = _padding_prepass(work, plan, pool)
        if overflow:
            plan = _float_plan(plan)
        if bad:
            failed.update({work.records[k]: exc for k, exc in bad.items()})
            if len(failed) == info.n_images:
                raise _all_failed(info, next(iter(failed.values())))
            work = _partial_info(info, failed)
    geom = work.geometry
    _check_budget(
        geom.grid_shape,
        4 if plan.check_range else plan.dtype.itemsize,
        memory_budget,
        f"series {info.uid}",
    )
    while True:
        source = _SliceSource(work.records, plan, pool, pad_value)
        out = np.empty(geom.grid_shape, plan.dtype)
        fill = pad_value if pad_value is not None else fill_value(info.modality, out.dtype)
        try:
            missing = resample_slices(geom, source, out, fill=fill, prefetch=source.prefetch)
        except RangeOverflow:
            # Values beyond int16: start again in float32 (the int16 grid is dropped first).
            del out
            plan = _float_plan(plan)
            meta["actions"].append("rescaled to float32: values exceed the int16 range")
            continue
        except ValueError:
            if not source.failed:
                raise
            raise _all_failed(info, next(iter(source.failed.values()))) from None
        break
    failed.update({work.records[q]: source.failed[q] for q in missing if q in source.failed})
    if pad_value is not None:
        meta["padding"] = {"value": info.padding_value, "replaced_with": pad_value}
        meta["actions"].append(f"replaced padding ({info.padding_value}) with {pad_value:g}")
    meta["fill_value"] = fill
    return out, work, failed


def _load_series(
    info: SeriesInfo,
    *,
    correct: bool,
    memory_budget: int | None,
    threads: int,
    source: Any,
) -> Volume:
    meta = _base_meta(info, source)
    _leave_out_invalid_geometry(info, meta, stacklevel=3)
    plan = plan_pixels(info.records)
    geom = info.geometry
    resample = correct and geom.needs_resampling
    nz, ny, nx = geom.grid_shape if resample else info.shape
    # check_range may end in float32: budget for it.
    itemsize = 4 if plan.check_range else plan.dtype.itemsize
    _check_budget((nz, ny, nx), itemsize, memory_budget, f"series {info.uid}")
    _geometry_warning(info, correct)
    # Native Pixel Data cut short is known from the header scan: never decoded.
    pre_failed: dict[FrameRecord, Exception] = {
        info.records[p.slice - 1]: FormatError(p.problem)
        for p in info.truncated
        if p.slice is not None
    }
    if len(pre_failed) == info.n_images:
        raise next(iter(pre_failed.values()))
    actions: list[str] = meta["actions"]
    interpolated: list[FrameRecord] = []
    with ThreadPoolExecutor(max_workers=threads) as pool:
        if resample:
            out, work, failed = _load_resampled(
                info, plan, pre_failed, pool, memory_budget=memory_budget, meta=meta
            )
            affine = work.geometry.grid_affine
            meta["resampled"] = True
            meta["tilt_corrected"] = work.geometry.sheared
            meta["raw_shape"] = list(info.shape)
            meta["raw_affine"] = geom.raw_affine.tolist()
            actions.extend(a for a in work.planned_actions if a.startswith(("resample", "fill")))
        else:
            out, affine, failed, interpolated = _load_raw(
                info, plan, pre_failed, pool, correct=correct, meta=meta
            )
    if failed:
        _report_failures(info, failed, interpolated, meta, actions)
    if plan.invert:
        actions.append("inverted MONOCHROME1")
    if plan.colour:
        _warn_colour(info, meta, actions)
    r0 = info.records[0]
    if r0.mosaic_tile is not None and r0.mosaic_size is not None:
        meta["mosaic"] = {
            "images": r0.mosaic_images,
            "tile": [r0.rows, r0.columns],
            "mosaic": list(r0.mosaic_size),
        }
        actions.append(
            f"un-mosaiced Siemens mosaic {r0.mosaic_size[0]}x{r0.mosaic_size[1]} into "
            f"{r0.mosaic_images} slices of {r0.rows}x{r0.columns}"
        )
    if not resample and geom.needs_resampling:
        actions.append("kept the raw stack (resample='none'); affine k column = mean slice step")
    return Volume(array=out, affine=affine, modality=info.modality, meta=meta)


def load_dicom(
    path_or_files: PathsArg,
    *,
    series: str | None = None,
    resample: ResampleChoice = "auto",
    memory_budget: int | None = None,
    threads: int | None = None,
) -> Volume:
    """Load one DICOM series as a :class:`~shearcast.Volume`.

    Parameters
    ----------
    path_or_files : path or iterable of paths
        Folder (recursive), file, DICOMDIR or list of files; see :func:`scan`.
    series : str, optional
        :attr:`SeriesInfo.uid` to load. By default the only series, or the largest one
        with a :class:`SeriesSelectionWarning` (see :func:`select_series`).
    resample : {"auto", "none"} or bool, optional
        ``"auto"`` (or True): a sheared (gantry tilt) or irregularly spaced stack is
        resampled onto a regular grid in the acquisition plane, linearly along the normal
        (``docs/loading.md``). ``"none"`` (or False) keeps the raw stack; its affine's
        ``k`` column is then the mean slice step (sheared for a tilt). Both warn with
        :class:`GeometryWarning` when the stack is irregular.
    memory_budget : int, optional
        Largest output array in bytes (default :data:`DEFAULT_MEMORY_BUDGET`, 8 GiB),
        checked against the header before anything is allocated.
    threads : int, optional
        Decoder threads (default: CPU count).

    Returns
    -------
    Volume
        ``array`` in modality units (Rescale Slope/Intercept applied, PS3.3 C.11.1.1.2):
        int16 when slope and intercept are integral and the values fit, else float32.
        ``meta`` holds series_uid, description, patient_position, modality, window
        presets, source paths and ``actions`` (what the loader did).

    Raises
    ------
    DicomSeriesError, SeriesNotFoundError, FormatError, MemoryBudgetError, ParameterError
    """
    correct, n_threads = check_load_options(resample, memory_budget, threads)
    result = scan(path_or_files)  # one header thread: see scan_files
    info = select_series(result, series)
    return _load_series(
        info, correct=correct, memory_budget=memory_budget, threads=n_threads, source=result.source
    )


def load_series(
    info: SeriesInfo,
    *,
    resample: ResampleChoice = "auto",
    memory_budget: int | None = None,
    threads: int | None = None,
) -> Volume:
    """Load a series already found by :func:`scan` (no second header scan).

    Parameters and result as for :func:`load_dicom`.
    """
    correct, n_threads = check_load_options(resample, memory_budget, threads)
    return _load_series(
        info,
        correct=correct,
        memory_budget=memory_budget,
        threads=n_threads,
        source=list(info.files),
    )


def build_volume(
    stack_zyx: np.ndarray,
    info: SeriesInfo,
    *,
    resample: ResampleChoice = "auto",
    memory_budget: int | None = None,
    meta: Mapping[str, Any] | None = None,
    fill: float | None = None,
) -> Volume:
    """Give an already decoded stack the geometry handling of :func:`load_dicom`.

    Parameters
    ----------
    stack_zyx : numpy.ndarray, shape ``info.shape``
        Modality values (rescale already applied), slices in the order of
        ``info.records`` / ``info.files`` (geometric order along the normal): e.g. read
        by SimpleITK from ``info.files``.
    info : SeriesInfo
        The series as found by :func:`scan`.
    resample, memory_budget
        As for :func:`load_dicom`.
    meta : mapping, optional
        Extra entries for ``Volume.meta`` (e.g. ``{"backend": "sitk"}``).
    fill : float, optional
        Value of the voxels no slice covers after tilt correction. Default: air (-1024 for
        CT, else 0); a stack whose PixelPaddingValue was replaced should pass the
        replacement value, as :func:`load_dicom` uses it.

    Returns
    -------
    Volume

    Raises
    ------
    DicomSeriesError
        Images with invalid geometry left fewer than :data:`MIN_STACK_IMAGES` in the
        stack (otherwise a :class:`PartialSeriesWarning` names them).
    """
    correct = bool(_check_resample(resample))
    stack = np.asarray(stack_zyx)
    if stack.shape != info.shape:
        raise VolumeError(f"stack_zyx has shape {stack.shape}, series {info.uid} is {info.shape}")
    geom = info.geometry
    out_meta = _base_meta(info, list(info.files))
    out_meta.update(meta or {})
    _leave_out_invalid_geometry(info, out_meta, stacklevel=2)
    _geometry_warning(info, correct)
    if not (correct and geom.needs_resampling):
        if geom.needs_resampling:
            out_meta["actions"].append("kept the raw stack (resample='none')")
        return Volume(array=stack, affine=geom.raw_affine, modality=info.modality, meta=out_meta)
    dtype = (
        stack.dtype
        if stack.dtype.kind in "iu" and stack.dtype.itemsize <= 2
        else np.dtype(np.float32)
    )
    _check_budget(geom.grid_shape, dtype.itemsize, memory_budget, f"series {info.uid}")
    out = np.empty(geom.grid_shape, dtype)
    if fill is None:
        fill = fill_value(info.modality, dtype)
    resample_slices(geom, lambda q: np.asarray(stack[q], np.float64), out, fill=fill)
    out_meta.update(
        resampled=True,
        tilt_corrected=geom.sheared,
        raw_shape=list(info.shape),
        raw_affine=geom.raw_affine.tolist(),
        fill_value=fill,
    )
    out_meta["actions"].extend(
        a for a in info.planned_actions if a.startswith(("resample", "fill"))
    )
    return Volume(array=out, affine=geom.grid_affine, modality=info.modality, meta=out_meta)


def value_report(volume: Volume) -> dict[str, Any]:
    """The ``value_range`` entry of the ``shearcast info --json`` document for a loaded volume.

    Measured on ``volume`` as given (no second load): min and max of the finite values,
    the count of non-finite ones, dtype, the loaded grid and the loader's actions. The
    ``info`` command and :mod:`shearcast.batch` both use it (schema: ``docs/loading.md``).

    Raises
    ------
    VolumeError
        Every value is NaN or infinite (there is no range).
    """
    from shearcast import _native

    lo, hi, bad = _native.value_range(np.ascontiguousarray(volume.array))
    return {
        "min": float(lo),
        "max": float(hi),
        "non_finite": int(bad),
        "dtype": str(volume.dtype),
        "loaded_shape": list(volume.shape),
        "loaded_spacing": [round(v, 6) for v in volume.spacing],
        "loaded_origin": [round(v, 6) for v in volume.origin],
        "loaded_direction": [[round(float(v), 6) for v in row] for row in volume.direction],
        "actions": list(volume.meta.get("actions", [])),
    }
