# SPDX-License-Identifier: BSD-3-Clause
"""DICOM header scan and series discovery (no pixel data is read here).

The scan turns every input file into one :class:`FrameRecord` per image frame: a
single-frame image gives one record, an enhanced multi-frame object (PS3.3 C.7.6.16,
Multi-frame Functional Groups) gives one record per frame with its geometry and rescale
taken from the Per-frame and Shared Functional Groups Sequences. Records are then grouped
into series:

1. by SeriesInstanceUID (0020,000E);
2. split further when ImageOrientationPatient (0020,0037), Rows/Columns (0028,0010/0011),
   PixelSpacing (0028,0030) or ImageType (0008,0008) / FrameType (0008,9007) differ;
3. when two images of a group lie at the same position along the slice normal, split by
   the first attribute that separates them (temporal position, echo, acquisition, series
   number, stack, file) and, failing that, by repetition index. Duplicates are never
   stacked into one fake volume.

Internal API: the names in ``__all__`` are shared by the two DICOM backends
(:mod:`shearcast.io.dicom` and :mod:`shearcast.io.sitk`, which reads :class:`FrameRecord`
to know which file, frame or mosaic tile fills each slice). They may change with the
loaders; nothing outside ``shearcast.io`` should import them.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np

from shearcast.errors import DicomSeriesError, FormatError

if TYPE_CHECKING:
    from pydicom.dataset import Dataset

__all__ = [
    "FrameRecord",
    "ScanCounts",
    "SeriesGroup",
    "expand_inputs",
    "group_records",
    "scan_files",
]

#: Media Storage Directory Storage (PS3.4 Annex F): a DICOMDIR file.
DICOMDIR_SOP_CLASS = "1.2.840.10008.1.3.10"
#: (7FE0,0010) Pixel Data as it appears on disk in little and big endian byte order.
_PIXEL_TAG_LE = b"\xe0\x7f\x10\x00"
_PIXEL_TAG_BE = b"\x7f\xe0\x00\x10"
#: Transfer syntaxes whose Pixel Data is stored native (uncompressed), PS3.5 A.1-A.3.
NATIVE_SYNTAXES = {
    "1.2.840.10008.1.2": "<",
    "1.2.840.10008.1.2.1": "<",
    "1.2.840.10008.1.2.1.99": "",  # deflated: the file offset is meaningless, decode via pydicom
    "1.2.840.10008.1.2.2": ">",
}
#: Two images closer than this along the slice normal (mm) are at the same position.
DUPLICATE_TOL_MM = 1e-3
#: Direction cosines that differ by less than this are the same orientation.
ORIENTATION_TOL = 1e-3
#: IOP cosines whose length differs from 1, or whose dot product from 0, by more than this
#: are not a valid orientation (headers commonly round them to 6 digits or fewer).
ORTHONORMAL_TOL = 1e-2


@dataclasses.dataclass(frozen=True)
class FrameRecord:
    """One image frame found by the header scan: where it is and how to decode it."""

    path: str
    frame: int | None  # 0-based frame index of a multi-frame object; None for single-frame
    n_frames_in_file: int
    series_uid: str
    sop_instance_uid: str
    sop_class_uid: str
    modality: str
    description: str
    series_number: int | None
    instance_number: int | None
    acquisition_number: int | None
    echo_number: float | None
    temporal_position: float | None
    stack_id: str | None
    image_type: tuple[str, ...]
    rows: int
    columns: int
    orientation: tuple[float, ...] | None  # IOP, 6 direction cosines
    position: tuple[float, float, float] | None  # IPP (x, y, z) LPS mm
    pixel_spacing: tuple[float, float] | None  # (row spacing, column spacing) mm
    slice_thickness: float | None
    spacing_between_slices: float | None
    gantry_tilt: float | None
    slope: float
    intercept: float
    transfer_syntax: str
    photometric: str
    samples_per_pixel: int
    bits_allocated: int
    bits_stored: int
    pixel_representation: int
    padding_value: int | None
    padding_limit: int | None
    window_centers: tuple[float, ...]
    window_widths: tuple[float, ...]
    patient_position: str
    mosaic_images: int | None  # Siemens (0019,100A) NumberOfImagesInMosaic
    pixel_offset: int | None  # file offset of the (7FE0,0010) element header, native only
    pixel_length: int | None  # declared value length of Pixel Data (None: encapsulated)
    file_size: int
    # Siemens mosaic: this record is tile ``mosaic_tile`` (0-based, row by row) of a stored
    # image of ``mosaic_size`` (Rows, Columns); ``rows`` x ``columns`` is then the tile.
    mosaic_tile: int | None = None
    mosaic_size: tuple[int, int] | None = None
    # What is wrong with IOP / IPP / PixelSpacing (the bad values are None above); such an
    # image is left out of a stack whose other images have valid geometry.
    geometry_issue: str | None = None

    @property
    def is_native(self) -> bool:
        """True when the pixels can be read straight from the file (uncompressed)."""
        return bool(NATIVE_SYNTAXES.get(self.transfer_syntax)) and self.pixel_length is not None

    @property
    def stored_rows(self) -> int:
        """Rows of the stored frame (the whole mosaic for a mosaic tile)."""
        return self.mosaic_size[0] if self.mosaic_size else self.rows

    @property
    def stored_columns(self) -> int:
        """Columns of the stored frame (the whole mosaic for a mosaic tile)."""
        return self.mosaic_size[1] if self.mosaic_size else self.columns

    @property
    def frame_bytes(self) -> int:
        """Bytes of one stored frame."""
        pixels = self.stored_rows * self.stored_columns * self.samples_per_pixel
        return pixels * max(self.bits_allocated, 8) // 8

    @property
    def label(self) -> str:
        """File name plus frame or mosaic tile number, for messages."""
        if self.mosaic_tile is not None:
            return f"{self.path} [mosaic tile {self.mosaic_tile + 1}]"
        return self.path if self.frame is None else f"{self.path} [frame {self.frame + 1}]"


@dataclasses.dataclass
class ScanCounts:
    """What the scan skipped and why (counts plus a few example paths)."""

    n_files: int = 0
    non_dicom: int = 0
    non_image: int = 0
    no_pixel_data: int = 0
    unreadable: int = 0
    dicomdir: int = 0
    notes: list[str] = dataclasses.field(default_factory=list)

    def add_note(self, text: str) -> None:
        # Keep the report short: a handful of examples is enough to find the culprits.
        if len(self.notes) < 20:
            self.notes.append(text)


# -- header parsing -------------------------------------------------------------------------


def _number(value: Any, kind: Callable[[Any], Any]) -> Any:
    """``kind(value)``, or None when the element is absent, empty or not a number."""
    try:
        if value is None or value == "":
            return None
        return kind(value)
    except (TypeError, ValueError):
        return None


def _float(value: Any) -> float | None:
    result: float | None = _number(value, float)
    return result


def _int(value: Any) -> int | None:
    result: int | None = _number(value, int)
    return result


def _floats(value: Any) -> tuple[float, ...]:
    """A multi-valued DS/FD element as a tuple of floats (empty when absent or bad)."""
    if value is None or value == "":
        return ()
    try:
        if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
            return (float(value),)
        return tuple(float(v) for v in value)
    except (TypeError, ValueError):
        return ()


def _vector(value: Any, n: int) -> tuple[float, ...] | None:
    v = _floats(value)
    if len(v) != n or not all(np.isfinite(v)):
        return None
    return v


def _vector3(value: Any) -> tuple[float, float, float] | None:
    v = _vector(value, 3)
    return (v[0], v[1], v[2]) if v else None


def _vector2(value: Any) -> tuple[float, float] | None:
    v = _vector(value, 2)
    return (v[0], v[1]) if v else None


def _shown(value: Any) -> str:
    """An element value as it would read in the file (backslash-separated), kept short."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        text = str(value)
    else:
        text = "\\".join(str(v) for v in value)
    return text if len(text) <= 40 else text[:37] + "..."


def _plane_geometry(iop: Any, ipp: Any, spacing: Any) -> dict[str, Any]:
    """Checked Image Plane attributes (PS3.3 C.7.6.2): record fields plus what is wrong.

    ImageOrientationPatient (0020,0037) must be two unit, orthogonal direction cosines
    (C.7.6.2.1.1), ImagePositionPatient (0020,0032) three finite numbers and PixelSpacing
    (0028,0030) two positive ones. A bad value is dropped (None) and described in
    ``geometry_issue``; whether the image is then left out of its stack is decided when
    the series is grouped (:func:`group_records`).
    """
    issues = []
    orientation = _vector(iop, 6)
    if orientation is None:
        issues.append(
            "no ImageOrientationPatient (0020,0037)"
            if iop is None or iop == ""
            else f"ImageOrientationPatient (0020,0037) '{_shown(iop)}' is not 6 finite numbers"
        )
    else:
        r, c = np.asarray(orientation[:3]), np.asarray(orientation[3:])
        norms = (float(np.linalg.norm(r)), float(np.linalg.norm(c)))
        dot = float(r @ c) / max(norms[0] * norms[1], 1e-12)
        if max(abs(norms[0] - 1.0), abs(norms[1] - 1.0), abs(dot)) > ORTHONORMAL_TOL:
            issues.append(
                f"ImageOrientationPatient (0020,0037) '{_shown(iop)}' is not two orthogonal "
                f"unit vectors (lengths {norms[0]:.3g}, {norms[1]:.3g}, cosine {dot:.3g})"
            )
            orientation = None
    position = _vector3(ipp)
    if position is None:
        issues.append(
            "no ImagePositionPatient (0020,0032)"
            if ipp is None or ipp == ""
            else f"ImagePositionPatient (0020,0032) '{_shown(ipp)}' is not 3 finite numbers"
        )
    pixel_spacing = _vector2(spacing)
    if pixel_spacing is None or min(pixel_spacing) <= 0:
        issues.append(
            "no PixelSpacing (0028,0030)"
            if spacing is None or spacing == ""
            else f"PixelSpacing (0028,0030) '{_shown(spacing)}' is not 2 positive numbers"
        )
        pixel_spacing = None
    return {
        "orientation": orientation,
        "position": position,
        "pixel_spacing": pixel_spacing,
        "geometry_issue": "; ".join(issues) or None,
    }


def _first(seq_owner: Any, keyword: str) -> Any:
    """First item of a sequence attribute, or None."""
    seq = getattr(seq_owner, keyword, None) if seq_owner is not None else None
    if seq is None or len(seq) == 0:
        return None
    return seq[0]


def _group_attr(groups: Sequence[Any], sequence: str, keyword: str) -> Any:
    """Look ``sequence[0].keyword`` up in per-frame then shared functional groups."""
    for group in groups:
        item = _first(group, sequence)
        if item is not None and keyword in item:
            return item.get(keyword)
    return None


def _pixel_element(fp: Any, ts: str) -> tuple[int | None, int | None, bool]:
    """Inspect the element the reader stopped at: (offset, value length, is pixel data).

    ``dcmread(stop_before_pixels=True)`` leaves the file at the start of (7FE0,0010)
    when it exists (PS3.5 7.1: data elements are in ascending tag order, Pixel Data last
    but for trailing padding).
    """
    offset = fp.tell()
    head = fp.read(12)
    if head[:4] not in (_PIXEL_TAG_LE, _PIXEL_TAG_BE):
        return None, None, False
    big = head[:4] == _PIXEL_TAG_BE
    order: Literal["big", "little"] = "big" if big else "little"
    if ts == "1.2.840.10008.1.2":  # implicit VR: tag, 4-byte length (PS3.5 7.1.3)
        length = int.from_bytes(head[4:8], "little")
    elif head[4:6] in (b"OB", b"OW", b"OF", b"OD", b"UN", b"OV"):  # explicit, long form
        length = int.from_bytes(head[8:12], order)
    else:  # explicit VR with a 2-byte length: not valid for Pixel Data, but be lenient
        length = int.from_bytes(head[6:8], order)
    if length == 0xFFFFFFFF:
        return offset, None, True  # encapsulated (compressed) Pixel Data, PS3.5 A.4
    return offset, length, True


#: Largest tag and item counts a Siemens CSA header may declare before it is taken as junk.
_CSA_MAX_TAGS = 1000
_CSA_MAX_ITEMS = 1000


def _private_element(ds: Dataset, group: int, creator: str, offset: int) -> Any:
    """Value of private element ``offset`` of ``creator``'s block in ``group`` (PS3.5 7.8.1)."""
    for block in range(0x10, 0x100):
        owner = ds.get((group, block))
        if owner is None:
            continue
        if str(owner.value).strip() == creator:
            elem = ds.get((group, (block << 8) | offset))
            return elem.value if elem is not None else None
    return None


def parse_csa(data: Any) -> dict[str, list[str]]:
    """Siemens CSA header (``SV10``, "CSA2"): element name -> its non-empty values.

    Layout (as nibabel's ``csareader`` and dcm2niix read it): ``SV10``, 4 bytes,
    ``n_tags`` (uint32 LE), 4 bytes; then per tag a 64-byte NUL-terminated name, VM
    (int32), VR (4 bytes), SyngoDT, ``n_items`` and one more int32; per item four int32
    (the second is the value length) and the value, padded to a multiple of 4 bytes. The
    older "CSA1" layout has no ``SV10`` and starts at ``n_tags``. Anything inconsistent
    (counts out of range, lengths past the end) ends the parse and returns what was read:
    a damaged private header must never stop an image from loading.
    """
    if not isinstance(data, (bytes, bytearray)) or len(data) < 16:
        return {}
    buf = bytes(data)
    pos = 8 if buf[:4] == b"SV10" else 0
    n_tags = int.from_bytes(buf[pos : pos + 4], "little")
    pos += 8
    out: dict[str, list[str]] = {}
    if not 0 < n_tags <= _CSA_MAX_TAGS:
        return out
    for _ in range(n_tags):
        if pos + 84 > len(buf):
            break
        name = buf[pos : pos + 64].split(b"\0", 1)[0].decode("latin-1")
        n_items = int.from_bytes(buf[pos + 76 : pos + 80], "little", signed=True)
        pos += 84
        if not 0 <= n_items <= _CSA_MAX_ITEMS:
            break
        values: list[str] = []
        for _ in range(n_items):
            if pos + 16 > len(buf):
                return out
            length = int.from_bytes(buf[pos + 4 : pos + 8], "little", signed=True)
            pos += 16
            if length < 0 or pos + length > len(buf):
                return out
            if length:
                text = buf[pos : pos + length].split(b"\0", 1)[0].decode("latin-1").strip()
                if text:
                    values.append(text)
            pos += length + (-length % 4)
        out[name] = values
    return out


def _mosaic_records(ds: Dataset, base: dict[str, Any]) -> list[FrameRecord] | None:
    """The tiles of a Siemens mosaic as slice records, or None when it is not one.

    NumberOfImagesInMosaic comes from the CSA Image Header Info (0029,xx10 of "SIEMENS CSA
    HEADER"), else from (0019,xx0A) of "SIEMENS MR HEADER". dcm2niix's rule: the mosaic
    is ``ceil(sqrt(n))`` tiles on a side, so a tile is ``Rows / ceil(sqrt(n))`` square
    (nibabel "dicom_mosaic" and dcm2niix ``nii_dicom.c``). ImagePositionPatient is that of
    the mosaic's top-left pixel as if the mosaic were one slice; the first tile's position
    is ``IPP + R dx (Columns - tile columns) / 2 + C dy (Rows - tile rows) / 2``. Tiles
    follow each other along CSA SliceNormalVector (its sign; the axis is R x C) at
    SpacingBetweenSlices (else SliceThickness).
    """
    csa = parse_csa(_private_element(ds, 0x0029, "SIEMENS CSA HEADER", 0x10))
    n = _int(next(iter(csa.get("NumberOfImagesInMosaic", [])), None))
    if not n:
        n = _int(_private_element(ds, 0x0019, "SIEMENS MR HEADER", 0x0A))
    if not n:
        elem = ds.get((0x0019, 0x100A))  # no private creator: the usual slot
        n = _int(elem.value) if elem is not None else None
    rows, cols = base["rows"], base["columns"]
    if not n or n < 1 or rows <= 0 or cols <= 0:
        return None
    per_side = math.ceil(math.sqrt(n))
    t_rows, t_cols = rows // per_side, cols // per_side
    if t_rows * per_side != rows or t_cols * per_side != cols:
        return None  # not a square grid of whole tiles: leave the image as it is
    iop, ipp = base["orientation"], base["position"]
    positions: list[tuple[float, float, float] | None] = [None] * n
    if iop is not None and ipp is not None:
        r, c = np.asarray(iop[:3]), np.asarray(iop[3:6])
        normal = np.cross(r, c)
        normal /= np.linalg.norm(normal) or 1.0
        snv = _vector(csa.get("SliceNormalVector"), 3)
        if snv is not None and float(np.dot(snv, normal)) < 0:
            normal = -normal
        dy, dx = base["pixel_spacing"] or (1.0, 1.0)
        first = np.asarray(ipp) + r * dx * (cols - t_cols) / 2.0 + c * dy * (rows - t_rows) / 2.0
        step = base["spacing_between_slices"] or base["slice_thickness"] or 1.0
        positions = [
            (float(p[0]), float(p[1]), float(p[2]))
            for p in (first + normal * step * k for k in range(n))
        ]
    return [
        FrameRecord(
            frame=None,
            **{
                **base,
                "rows": t_rows,
                "columns": t_cols,
                "position": positions[k],
                "mosaic_images": n,
                "mosaic_tile": k,
                "mosaic_size": (rows, cols),
            },
        )
        for k in range(n)
    ]


def _records_from_dataset(
    ds: Dataset, path: str, ts: str, offset: int | None, length: int | None, size: int
) -> list[FrameRecord]:
    """Build the frame records of one image object."""
    n_frames = _int(ds.get("NumberOfFrames")) or 1
    shared = _first(ds, "SharedFunctionalGroupsSequence")
    per_frame = getattr(ds, "PerFrameFunctionalGroupsSequence", None)
    image_type = tuple(str(v) for v in (ds.get("ImageType") or ()))
    window_c = _floats(ds.get("WindowCenter"))
    window_w = _floats(ds.get("WindowWidth"))
    common: dict[str, Any] = {
        "path": path,
        "n_frames_in_file": n_frames,
        "series_uid": str(ds.get("SeriesInstanceUID", "") or "")
        or f"(no SeriesInstanceUID) {path}",
        "sop_instance_uid": str(ds.get("SOPInstanceUID", "") or ""),
        "sop_class_uid": str(ds.get("SOPClassUID", "") or ""),
        "modality": str(ds.get("Modality", "") or "OT"),
        "description": str(ds.get("SeriesDescription", "") or ""),
        "series_number": _int(ds.get("SeriesNumber")),
        "instance_number": _int(ds.get("InstanceNumber")),
        "acquisition_number": _int(ds.get("AcquisitionNumber")),
        "rows": int(ds.get("Rows") or 0),
        "columns": int(ds.get("Columns") or 0),
        "slice_thickness": _float(ds.get("SliceThickness")),
        "spacing_between_slices": _float(ds.get("SpacingBetweenSlices")),
        "gantry_tilt": _float(ds.get("GantryDetectorTilt")),
        "transfer_syntax": ts,
        "photometric": str(ds.get("PhotometricInterpretation", "MONOCHROME2") or "MONOCHROME2"),
        "samples_per_pixel": int(ds.get("SamplesPerPixel") or 1),
        "bits_allocated": int(ds.get("BitsAllocated") or 16),
        "bits_stored": int(ds.get("BitsStored") or ds.get("BitsAllocated") or 16),
        "pixel_representation": int(ds.get("PixelRepresentation") or 0),
        "padding_value": _int(ds.get("PixelPaddingValue")),
        "padding_limit": _int(ds.get("PixelPaddingRangeLimit")),
        "patient_position": str(ds.get("PatientPosition", "") or ""),
        "mosaic_images": None,
        "pixel_offset": offset,
        "pixel_length": length,
        "file_size": size,
    }
    if per_frame is None or len(per_frame) == 0:
        # Single-frame (or legacy multi-frame without functional groups): top-level tags,
        # PS3.3 C.7.6.2 Image Plane Module and C.11.1 Modality LUT Module.
        base = {
            **common,
            "echo_number": _float(ds.get("EchoNumbers")),
            "temporal_position": _float(ds.get("TemporalPositionIdentifier")),
            "stack_id": None,
            "image_type": image_type,
            **_plane_geometry(
                ds.get("ImageOrientationPatient"),
                ds.get("ImagePositionPatient"),
                ds.get("PixelSpacing"),
            ),
            "slope": _float(ds.get("RescaleSlope")) or 1.0,
            "intercept": _float(ds.get("RescaleIntercept")) or 0.0,
            "window_centers": window_c,
            "window_widths": window_w,
        }
        if n_frames == 1:
            if "MOSAIC" in image_type:
                tiles = _mosaic_records(ds, base)
                if tiles:
                    return tiles
            return [FrameRecord(frame=None, **base)]
        # A multi-frame object without functional groups: IPP is given once, for frame 1;
        # frames follow along the normal at SpacingBetweenSlices (else SliceThickness).
        step = base["spacing_between_slices"] or base["slice_thickness"] or 1.0
        out = []
        for i in range(n_frames):
            pos = base["position"]
            iop = base["orientation"]
            if pos is not None and iop is not None:
                normal = np.cross(iop[:3], iop[3:6])
                pos = tuple(float(v) for v in np.add(pos, normal * step * i))
            out.append(FrameRecord(frame=i, **{**base, "position": pos}))
        return out
    records = []
    for i in range(n_frames):
        # PS3.3 C.7.6.16.2: per-frame groups override the shared ones.
        item = per_frame[i] if i < len(per_frame) else per_frame[-1]
        groups = [item, shared] if shared is not None else [item]
        frame_type = _group_attr(groups, "MRImageFrameTypeSequence", "FrameType")
        if frame_type is None:
            frame_type = _group_attr(groups, "CTImageFrameTypeSequence", "FrameType")
        if frame_type is None:
            frame_type = ds.get("ImageType") or ()
        fc = _first(item, "FrameContentSequence")
        wc = _group_attr(groups, "FrameVOILUTSequence", "WindowCenter")
        ww = _group_attr(groups, "FrameVOILUTSequence", "WindowWidth")
        echo = _group_attr(groups, "MREchoSequence", "EffectiveEchoTime")
        records.append(
            FrameRecord(
                frame=i,
                **common,
                echo_number=_float(echo),
                temporal_position=_float(fc.get("TemporalPositionIndex")) if fc else None,
                stack_id=str(fc.get("StackID")) if fc is not None and "StackID" in fc else None,
                image_type=tuple(str(v) for v in frame_type),
                **_plane_geometry(
                    _group_attr(groups, "PlaneOrientationSequence", "ImageOrientationPatient"),
                    _group_attr(groups, "PlanePositionSequence", "ImagePositionPatient"),
                    _group_attr(groups, "PixelMeasuresSequence", "PixelSpacing"),
                ),
                slope=_float(
                    _group_attr(groups, "PixelValueTransformationSequence", "RescaleSlope")
                )
                or _float(ds.get("RescaleSlope"))
                or 1.0,
                intercept=_float(
                    _group_attr(groups, "PixelValueTransformationSequence", "RescaleIntercept")
                )
                or _float(ds.get("RescaleIntercept"))
                or 0.0,
                window_centers=_floats(wc) or window_c,
                window_widths=_floats(ww) or window_w,
            )
        )
        if records[-1].slice_thickness is None:
            thick = _float(_group_attr(groups, "PixelMeasuresSequence", "SliceThickness"))
            sbs = _float(_group_attr(groups, "PixelMeasuresSequence", "SpacingBetweenSlices"))
            records[-1] = dataclasses.replace(
                records[-1], slice_thickness=thick, spacing_between_slices=sbs
            )
    return records


def _is_non_image_class(sop_class: str) -> bool:
    """SOP classes that never hold a displayable image (PS3.4 B.5 Standard SOP Classes)."""
    prefixes = (
        "1.2.840.10008.5.1.4.1.1.88.",  # structured reports, KOS
        "1.2.840.10008.5.1.4.1.1.11.",  # presentation states
        "1.2.840.10008.5.1.4.1.1.481.",  # RT plans, structures, doses (not images here)
        "1.2.840.10008.5.1.4.1.1.9.",  # waveforms
        "1.2.840.10008.5.1.4.1.1.104.",  # encapsulated PDF/CDA
        "1.2.840.10008.5.1.4.1.1.66",  # raw data, spatial registration, segmentation
        "1.2.840.10008.5.1.4.1.1.67",  # real world value mapping
    )
    return sop_class.startswith(prefixes)


#: What :func:`read_header` found: a kind, the records or DICOMDIR references, a note.
HeaderResult = tuple[str, list[Any], str]


def read_header(path: str) -> HeaderResult:
    """Read one file's header without its pixel data.

    Returns ``(kind, payload, note)``: kind ``"image"`` with the frame records,
    ``"dicomdir"`` with the referenced paths, or one of ``"non_dicom"``, ``"non_image"``,
    ``"no_pixel_data"``, ``"unreadable"`` with a note saying why.
    """
    from pydicom import dcmread
    from pydicom.errors import InvalidDicomError

    try:
        size = os.path.getsize(path)
    except OSError as exc:
        return "unreadable", [], f"{path}: cannot be read ({exc.strerror or exc})"
    if size == 0:
        return "non_dicom", [], f"{path}: empty file (0 bytes)"
    try:
        with open(path, "rb") as fp:
            ds = dcmread(fp, stop_before_pixels=True)
            ts = str(getattr(getattr(ds, "file_meta", None), "TransferSyntaxUID", "") or "")
            if not ts:
                ts = "1.2.840.10008.1.2"
            offset, length, has_pixels = _pixel_element(fp, ts)
    except InvalidDicomError:
        return (
            "non_dicom",
            [],
            f"{path}: not a DICOM file (no 'DICM' prefix at byte 128, PS3.10 7.1)",
        )
    except (OSError, ValueError, EOFError, KeyError, TypeError, AttributeError, IndexError) as exc:
        return "unreadable", [], f"{path}: unreadable DICOM header ({type(exc).__name__}: {exc})"
    media_class = str(getattr(getattr(ds, "file_meta", None), "MediaStorageSOPClassUID", "") or "")
    if media_class == DICOMDIR_SOP_CLASS or "DirectoryRecordSequence" in ds:
        base = Path(path).parent
        refs: list[Any] = []
        for rec in ds.get("DirectoryRecordSequence") or ():
            ref = rec.get("ReferencedFileID")
            if ref:
                parts = ref.split("\\") if isinstance(ref, str) else [str(p) for p in ref]
                refs.append(str(base.joinpath(*parts)))
        return "dicomdir", refs, f"{path}: DICOMDIR with {len(refs)} referenced files"
    sop_class = str(ds.get("SOPClassUID", "") or "")
    if _is_non_image_class(sop_class) or "Rows" not in ds or "Columns" not in ds:
        name = getattr(ds.get("SOPClassUID"), "name", sop_class) if sop_class else "no SOP class"
        return "non_image", [], f"{path}: not an image ({name})"
    if not has_pixels:
        return "no_pixel_data", [], f"{path}: image header without Pixel Data (7FE0,0010)"
    try:
        return "image", _records_from_dataset(ds, path, ts, offset, length, size), ""
    except (ValueError, TypeError, AttributeError, KeyError, IndexError) as exc:
        return "unreadable", [], f"{path}: malformed image header ({type(exc).__name__}: {exc})"


def expand_inputs(
    path_or_files: str | os.PathLike[str] | Iterable[Any], *, recursive: bool
) -> list[str]:
    """The list of candidate files for a folder, a file or a list of files."""
    if isinstance(path_or_files, (str, os.PathLike)):
        p = Path(path_or_files)
        if p.is_dir():
            walker = p.rglob("*") if recursive else p.glob("*")
            files = sorted(str(f) for f in walker if f.is_file() and not f.name.startswith("."))
            return files
        if p.is_file():
            return [str(p)]
        raise DicomSeriesError(f"path {str(p)!r} does not exist")
    files = [str(Path(f)) for f in path_or_files]
    missing = [f for f in files if not Path(f).is_file()]
    if missing:
        raise DicomSeriesError(
            f"{len(missing)} of the given files do not exist, e.g. {missing[0]!r}"
        )
    return files


def scan_files(
    files: Sequence[str], *, threads: int | None = None
) -> tuple[list[FrameRecord], ScanCounts]:
    """Read every file's header on a thread pool; follow DICOMDIR references once.

    A DICOMDIR (PS3.10 7.2) given as the only input stands for the files it references;
    one found inside a folder is counted and its references are scanned too (once).
    """
    counts = ScanCounts()
    records: list[FrameRecord] = []
    seen: set[str] = set()
    pending = list(dict.fromkeys(files))
    # Header parsing is pure Python and holds the GIL: on local storage one thread is fastest
    # (100 CT headers: 0.14 s with one thread, 0.21 s with two on 2 cores). More threads only
    # help where each read waits on slow storage (a network share): pass threads= for that.
    workers = max(1, min(threads or 1, 8))
    with ThreadPoolExecutor(max_workers=workers) as pool:
        while pending:
            batch = [f for f in dict.fromkeys(pending) if os.path.realpath(f) not in seen]
            seen.update(os.path.realpath(f) for f in batch)
            pending = []
            headers = pool.map(read_header, batch)
            for path, (kind, payload, note) in zip(batch, headers, strict=True):
                if kind == "dicomdir":
                    counts.dicomdir += 1
                    pending.extend(p for p in payload if os.path.realpath(p) not in seen)
                    continue
                counts.n_files += 1
                if kind == "image":
                    records.extend(payload)
                    continue
                setattr(counts, kind, getattr(counts, kind) + 1)
                counts.add_note(note or f"{path}: skipped")
    return records, counts


# -- grouping -----------------------------------------------------------------------------


def _normal(iop: Sequence[float]) -> np.ndarray:
    r = np.asarray(iop[:3], float)
    c = np.asarray(iop[3:6], float)
    n = np.cross(r, c)
    norm = float(np.linalg.norm(n))
    return n / norm if norm > 0 else np.array([0.0, 0.0, 1.0])


def _same_orientation(a: tuple[float, ...] | None, b: tuple[float, ...] | None) -> bool:
    if a is None or b is None:
        return a is b
    return bool(np.max(np.abs(np.subtract(a, b))) <= ORIENTATION_TOL)


def _positions_along_normal(group: Sequence[FrameRecord]) -> np.ndarray:
    iop = group[0].orientation
    if iop is None:
        return np.arange(len(group), dtype=float)
    n = _normal(iop)
    return np.array([np.dot(r.position, n) if r.position is not None else np.nan for r in group])


def _has_duplicates(group: Sequence[FrameRecord]) -> bool:
    if len(group) < 2:
        return False
    if group[0].orientation is None or any(r.position is None for r in group):
        # Without geometry nothing can be stacked: more than one image is ambiguous.
        return True
    s = np.sort(_positions_along_normal(group))
    return bool(np.any(np.diff(s) < DUPLICATE_TOL_MM))


#: Attributes tried, in order, to separate images that share a position.
_DUPLICATE_KEYS: tuple[tuple[str, Callable[[FrameRecord], Any]], ...] = (
    ("image type", lambda r: "\\".join(r.image_type)),
    ("temporal position", lambda r: r.temporal_position),
    ("echo", lambda r: r.echo_number),
    ("stack", lambda r: r.stack_id),
    ("acquisition number", lambda r: r.acquisition_number),
    ("series number", lambda r: r.series_number),
    (
        "file",
        lambda r: (
            (r.sop_instance_uid or r.path)
            if r.frame is not None or r.mosaic_tile is not None
            else None
        ),
    ),
)


def _sort_key(value: Any) -> tuple[int, Any]:
    # None sorts first, numbers numerically, everything else as text.
    if value is None:
        return (0, 0)
    if isinstance(value, (int, float)):
        return (1, value)
    return (2, str(value))


def _split(group: list[FrameRecord], key: Callable[[FrameRecord], Any]) -> list[list[FrameRecord]]:
    parts: dict[Any, list[FrameRecord]] = {}
    for r in group:
        parts.setdefault(key(r), []).append(r)
    return [parts[k] for k in sorted(parts, key=_sort_key)]


def _split_duplicates(group: list[FrameRecord]) -> list[tuple[list[FrameRecord], str]]:
    """Split a group whose images share positions; each part gets a reason string."""
    if not _has_duplicates(group):
        return [(group, "")]
    for name, key in _DUPLICATE_KEYS:
        values = {key(r) for r in group}
        if len(values) < 2:
            continue
        parts = _split(group, key)
        if not any(_has_duplicates(p) for p in parts):
            return [(p, f"{name} {key(p[0])}") for p in parts]
    # Fall back to repetition: the n-th image at each position goes to part n.
    pos = _positions_along_normal(group)
    order = sorted(
        range(len(group)),
        key=lambda i: (
            round(float(pos[i]) / DUPLICATE_TOL_MM) if np.isfinite(pos[i]) else 0,
            group[i].instance_number or 0,
            group[i].path,
            group[i].frame or 0,
        ),
    )
    parts_map: dict[int, list[FrameRecord]] = {}
    last = None
    rep = 0
    for i in order:
        p = round(float(pos[i]) / DUPLICATE_TOL_MM) if np.isfinite(pos[i]) else None
        rep = rep + 1 if p == last else 0
        last = p
        parts_map.setdefault(rep, []).append(group[i])
    return [(parts_map[k], f"repetition {k + 1}") for k in sorted(parts_map)]


def _type_label(r: FrameRecord) -> str:
    return "\\".join(_type_key(r))


def _type_key(r: FrameRecord) -> tuple[str, ...]:
    """The part of ImageType / FrameType that always separates series.

    FrameType (0008,9007) of enhanced objects has four defined values (PS3.3 C.8.16.1;
    value 4 tells e.g. magnitude from phase or a field map). Classic ImageType (0008,0008)
    has values 1-3 defined (C.7.6.1.1.2); later values are implementation specific (GE
    adds "ADD" to some slices of one stack), so they only separate images that would
    otherwise share a position.
    """
    return r.image_type[:4] if r.n_frames_in_file > 1 else r.image_type[:3]


class SeriesGroup(NamedTuple):
    """One series found by :func:`group_records`."""

    uid: str  # SeriesInstanceUID, with "#n" when one UID gives several series
    records: list[FrameRecord]  # the images of the stack
    split_reason: str  # what separated it from the other series of its UID ("" if none)
    rejected: list[FrameRecord]  # images of this series left out for invalid geometry


def _would_join(m: FrameRecord, r: FrameRecord) -> bool:
    """Whether image ``r`` belongs with ``m``: size, type, orientation, pixel spacing."""
    return (
        m.rows == r.rows
        and m.columns == r.columns
        and _type_key(m) == _type_key(r)
        and _same_orientation(m.orientation, r.orientation)
        and _same_orientation(m.pixel_spacing, r.pixel_spacing)
    )


def _may_belong(m: FrameRecord, r: FrameRecord) -> bool:
    """Like :func:`_would_join` for an image whose bad geometry values are None."""
    return (
        m.rows == r.rows
        and m.columns == r.columns
        and _type_key(m) == _type_key(r)
        and (r.orientation is None or _same_orientation(m.orientation, r.orientation))
        and (r.pixel_spacing is None or _same_orientation(m.pixel_spacing, r.pixel_spacing))
    )


def group_records(records: Sequence[FrameRecord]) -> list[SeriesGroup]:
    """Group frame records into series (:class:`SeriesGroup`).

    ``uid`` is the SeriesInstanceUID, with ``#n`` appended when one UID gives several
    series; ``split_reason`` says what separated them (empty when not split).

    An image whose IOP, IPP or PixelSpacing is missing or invalid
    (:attr:`FrameRecord.geometry_issue`) cannot be placed in a stack. When other images of
    its UID have valid geometry it is left out of the stack it would belong to (same
    size, type and the geometry it has) and listed in that series' ``rejected``, instead of
    starting a series of its own or breaking the stack's geometry; one that matches no
    stack is grouped as usual. A UID where no image has valid geometry is grouped as before
    (e.g. secondary captures without patient geometry).
    """
    by_uid: dict[str, list[FrameRecord]] = {}
    for r in records:
        by_uid.setdefault(r.series_uid, []).append(r)
    out: list[SeriesGroup] = []
    for uid in sorted(by_uid, key=lambda u: (_sort_key(by_uid[u][0].series_number), u)):
        members_in = by_uid[uid]
        bad = [r for r in members_in if r.geometry_issue is not None]
        if len(bad) == len(members_in):
            bad = []
        placed = [r for r in members_in if r.geometry_issue is None] if bad else members_in
        groups: list[tuple[list[FrameRecord], list[str]]] = []
        for r in placed:
            for members, _ in groups:
                if _would_join(members[0], r):
                    members.append(r)
                    break
            else:
                groups.append(([r], []))
        rejected: dict[int, list[FrameRecord]] = {}
        for r in bad:
            home = next((i for i, (m, _) in enumerate(groups) if _may_belong(m[0], r)), None)
            if home is None:
                groups.append(([r], []))  # matches no stack: a series of its own, as before
            else:
                rejected.setdefault(home, []).append(r)
        # Say what separates the groups of one UID (first differing attribute).
        for members, reasons in groups:
            m = members[0]
            for other, _ in groups:
                o = other[0]
                if o is m:
                    continue
                if (o.rows, o.columns) != (m.rows, m.columns):
                    reasons.append(f"size {m.rows}x{m.columns}")
                elif _type_key(o) != _type_key(m):
                    reasons.append(f"image type {_type_label(m)}")
                elif not _same_orientation(o.orientation, m.orientation):
                    reasons.append(
                        "orientation " + ", ".join(f"{v:.4g}" for v in m.orientation or ())
                    )
                else:
                    reasons.append("pixel spacing")
        parts: list[tuple[list[FrameRecord], str, list[FrameRecord]]] = []
        for g, (members, reasons) in enumerate(groups):
            reason = "; ".join(dict.fromkeys(reasons))
            # A stack split by duplicates (time points, echoes): which part a rejected
            # image came from is unknown, so every part lists it.
            for sub, why in _split_duplicates(members):
                parts.append((sub, "; ".join(x for x in (reason, why) if x), rejected.get(g, [])))
        if len(parts) == 1:
            out.append(SeriesGroup(uid, parts[0][0], "", parts[0][2]))
        else:
            for i, (sub, why, rej) in enumerate(parts, start=1):
                out.append(SeriesGroup(f"{uid}#{i}", sub, why, rej))
    return out


def check_single_file(path: str, counts: ScanCounts) -> None:
    """Raise a precise :class:`FormatError` when a single input file gave no image."""
    if counts.notes:
        raise FormatError(counts.notes[0])
    raise FormatError(f"{path}: no DICOM image found")
