# SPDX-License-Identifier: BSD-3-Clause
"""Write small synthetic DICOM series with pydicom, for the loader tests.

Every writer returns what it wrote (stored arrays, positions), so a test can assert
pixels and geometry exactly.
"""

from __future__ import annotations

import dataclasses
import random
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from pydicom import dcmread
from pydicom.datadict import dictionary_VR, tag_for_keyword
from pydicom.dataelem import RawDataElement
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.sequence import Sequence as DicomSequence
from pydicom.tag import Tag
from pydicom.uid import (
    CTImageStorage,
    EnhancedMRImageStorage,
    ExplicitVRLittleEndian,
    MRImageStorage,
    RLELossless,
    generate_uid,
)

BASIC_TEXT_SR = "1.2.840.10008.5.1.4.1.1.88.11"
AXIAL = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
SAGITTAL = (0.0, 1.0, 0.0, 0.0, 0.0, -1.0)


@dataclasses.dataclass
class Written:
    """What a writer put on disk."""

    folder: Path
    files: list[Path]
    series_uid: str
    stored: np.ndarray  # (n, rows, cols) stored values in geometric order
    positions: np.ndarray  # (n, 3) IPP in geometric order
    orientation: tuple[float, ...]


def _meta(sop_class: str, sop_uid: str, ts: str = ExplicitVRLittleEndian) -> FileMetaDataset:
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = sop_class
    meta.MediaStorageSOPInstanceUID = sop_uid
    meta.TransferSyntaxUID = ts
    meta.ImplementationClassUID = generate_uid()
    return meta


def _save(ds: Dataset, path: Path) -> None:
    ds.save_as(path, enforce_file_format=True)


def ramp(n: int, rows: int, cols: int, *, lo: int = 0, step: int = 1) -> np.ndarray:
    """A pattern where every voxel differs: value = lo + step * flat index (mod 4000)."""
    return (lo + step * (np.arange(n * rows * cols) % 4000)).reshape(n, rows, cols)


def write_series(
    folder: Path,
    *,
    n: int = 5,
    rows: int = 6,
    cols: int = 7,
    orientation: Sequence[float] = AXIAL,
    pixel_spacing: tuple[float, float] = (0.8, 0.6),
    origin: Sequence[float] = (-10.0, -20.0, 30.0),
    step: Sequence[float] | None = None,
    gaps: Sequence[float] | None = None,
    stored: np.ndarray | None = None,
    modality: str = "CT",
    slope: float | None = None,
    intercept: float | None = None,
    signed: bool = False,
    bits_stored: int = 12,
    photometric: str = "MONOCHROME2",
    padding: int | None = None,
    rle: bool = False,
    series_uid: str | None = None,
    series_number: int = 1,
    description: str = "synthetic",
    image_type: Sequence[str] = ("ORIGINAL", "PRIMARY", "AXIAL"),
    shuffle_names: bool = False,
    reverse_instance_numbers: bool = False,
    name_prefix: str = "img",
    window: tuple[float, float] | None = (40.0, 400.0),
    seed: int = 0,
    rgb: np.ndarray | None = None,
) -> Written:
    """Write a single-frame series; slice ``k`` sits at ``origin + k * step``.

    ``step`` defaults to 2.5 mm along the normal; ``gaps`` (n-1 values along the normal)
    overrides it for irregular stacks. ``rgb`` (n, rows, cols, 3) uint8 writes an 8-bit
    RGB series instead (``stored`` then holds those values).
    """
    folder.mkdir(parents=True, exist_ok=True)
    iop = np.asarray(orientation, float)
    normal = np.cross(iop[:3], iop[3:])
    if gaps is not None:
        offs = np.concatenate([[0.0], np.cumsum(gaps)])
        positions = np.asarray(origin, float) + offs[:, None] * normal
    else:
        stepv = normal * 2.5 if step is None else np.asarray(step, float)
        positions = np.asarray(origin, float) + np.arange(n)[:, None] * stepv
    if rgb is not None:
        stored = np.asarray(rgb, np.uint8)
    elif stored is None:
        stored = ramp(n, rows, cols)
    dtype = np.uint8 if rgb is not None else np.int16 if signed else np.uint16
    stored = np.asarray(stored).astype(dtype, copy=False)
    uid = series_uid or generate_uid()
    study = generate_uid()
    frame_ref = generate_uid()
    order = list(range(n))
    names = [f"{name_prefix}{k:03d}.dcm" for k in order]
    if shuffle_names:
        random.Random(seed).shuffle(names)
    files = []
    for k in order:
        sop = generate_uid()
        sop_class = CTImageStorage if modality == "CT" else MRImageStorage
        ds = Dataset()
        ds.file_meta = _meta(sop_class, sop)
        ds.SOPClassUID = sop_class
        ds.SOPInstanceUID = sop
        ds.StudyInstanceUID = study
        ds.SeriesInstanceUID = uid
        ds.FrameOfReferenceUID = frame_ref
        ds.Modality = modality
        ds.SeriesNumber = series_number
        ds.SeriesDescription = description
        ds.ImageType = list(image_type)
        ds.PatientName = "SYNTHETIC"
        ds.PatientID = "0"
        ds.StudyDate = "20240101"
        ds.StudyTime = "120000"
        ds.StudyID = "1"
        ds.AccessionNumber = ""
        ds.PatientPosition = "HFS"
        ds.InstanceNumber = (n - k) if reverse_instance_numbers else (k + 1)
        ds.ImagePositionPatient = [float(v) for v in positions[k]]
        ds.ImageOrientationPatient = [float(v) for v in iop]
        ds.PixelSpacing = list(pixel_spacing)
        ds.SliceThickness = 99.0  # deliberately wrong: spacing must come from IPP
        ds.SliceLocation = float(-k * 1000)  # deliberately misleading
        ds.Rows = rows
        ds.Columns = cols
        ds.SamplesPerPixel = 1
        ds.PhotometricInterpretation = photometric
        ds.BitsAllocated = 16
        ds.BitsStored = bits_stored
        ds.HighBit = bits_stored - 1
        ds.PixelRepresentation = 1 if signed else 0
        if rgb is not None:
            ds.SamplesPerPixel = 3
            ds.PhotometricInterpretation = "RGB"
            ds.PlanarConfiguration = 0
            ds.BitsAllocated, ds.BitsStored, ds.HighBit = 8, 8, 7
        if slope is not None:
            ds.RescaleSlope = slope
        if intercept is not None:
            ds.RescaleIntercept = intercept
        if padding is not None:
            ds.PixelPaddingValue = padding
        if window is not None:
            ds.WindowCenter = window[0]
            ds.WindowWidth = window[1]
        ds.PixelData = np.ascontiguousarray(stored[k]).tobytes()
        if rle:
            ds.compress(RLELossless, encoding_plugin="pydicom")
        path = folder / names[k]
        _save(ds, path)
        files.append(path)
    return Written(folder, files, uid, stored, positions, tuple(float(v) for v in iop))


def write_enhanced(
    path: Path,
    *,
    n: int = 4,
    rows: int = 5,
    cols: int = 6,
    frame_types: Sequence[str] = ("M",),
    slopes: Sequence[float] = (1.0,),
    intercepts: Sequence[float] = (0.0,),
    spacing: float = 3.0,
    origin: Sequence[float] = (0.0, 0.0, 0.0),
    shuffle_frames: bool = True,
    gaps: Sequence[float] | None = None,
    rle: bool = False,
) -> tuple[str, np.ndarray, list[int]]:
    """One Enhanced MR object: ``n`` positions x ``len(frame_types)`` frame types.

    Geometry only in the functional groups (PS3.3 C.7.6.16); per-frame rescale through
    PixelValueTransformationSequence. Positions are ``spacing`` apart along z, or
    ``gaps`` (n-1 values) apart; ``rle`` compresses the frames (RLE Lossless). Returns
    (SeriesInstanceUID, stored (t, n, rows, cols) by type and position, the frame order
    written).
    """
    offsets = np.concatenate([[0.0], np.cumsum(gaps)]) if gaps else np.arange(n) * spacing
    n_types = len(frame_types)
    stored = ramp(n_types * n, rows, cols, lo=10).reshape(n_types, n, rows, cols).astype(np.uint16)
    frames = [(t, k) for t in range(n_types) for k in range(n)]
    if shuffle_frames:
        random.Random(1).shuffle(frames)
    ds = _new_object(path, EnhancedMRImageStorage, "MR")
    ds.StudyInstanceUID = generate_uid()
    uid = ds.SeriesInstanceUID
    ds.SeriesNumber = 7
    ds.SeriesDescription = "enhanced"
    ds.ImageType = ["ORIGINAL", "PRIMARY", "M", "MIXED"]
    ds.PatientName = "SYNTHETIC"
    ds.PatientID = "0"
    ds.Rows, ds.Columns = rows, cols
    ds.NumberOfFrames = len(frames)
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 12, 11, 0
    shared = Dataset()
    po = Dataset()
    po.ImageOrientationPatient = list(AXIAL)
    shared.PlaneOrientationSequence = DicomSequence([po])
    pm = Dataset()
    pm.PixelSpacing = [1.5, 1.25]
    pm.SliceThickness = 99.0
    shared.PixelMeasuresSequence = DicomSequence([pm])
    ds.SharedFunctionalGroupsSequence = DicomSequence([shared])
    per = []
    for t, k in frames:
        item = Dataset()
        fc = Dataset()
        fc.StackID = "1"
        fc.InStackPositionNumber = k + 1
        item.FrameContentSequence = DicomSequence([fc])
        pp = Dataset()
        pp.ImagePositionPatient = [
            float(origin[0]),
            float(origin[1]),
            float(origin[2]) + float(offsets[k]),
        ]
        item.PlanePositionSequence = DicomSequence([pp])
        ft = Dataset()
        ft.FrameType = ["ORIGINAL", "PRIMARY", "M", frame_types[t]]
        item.MRImageFrameTypeSequence = DicomSequence([ft])
        pv = Dataset()
        pv.RescaleSlope = slopes[t % len(slopes)]
        pv.RescaleIntercept = intercepts[t % len(intercepts)]
        pv.RescaleType = "US"
        item.PixelValueTransformationSequence = DicomSequence([pv])
        per.append(item)
    ds.PerFrameFunctionalGroupsSequence = DicomSequence(per)
    ds.PixelData = np.stack([stored[t, k] for t, k in frames]).tobytes()
    if rle:
        ds.compress(RLELossless, encoding_plugin="pydicom")
    _save(ds, path)
    return uid, stored, [t * n + k for t, k in frames]


def write_dicomdir(folder: Path, files: Sequence[Path]) -> Path:
    """A minimal DICOMDIR (PS3.10 7.2, PS3.3 F.5) in ``folder`` referencing ``files``.

    The files are copied below ``folder/DATA`` under 8-character names, as on media.
    """
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "DATA").mkdir(exist_ok=True)
    sop = generate_uid()
    ds = Dataset()
    ds.file_meta = _meta("1.2.840.10008.1.3.10", sop)
    ds.FileSetID = "TEST"
    ds.OffsetOfTheFirstDirectoryRecordOfTheRootDirectoryEntity = 0
    ds.OffsetOfTheLastDirectoryRecordOfTheRootDirectoryEntity = 0
    ds.FileSetConsistencyFlag = 0
    records = []
    for i, f in enumerate(files):
        name = f"IM{i:06d}"
        (folder / "DATA" / name).write_bytes(Path(f).read_bytes())
        rec = Dataset()
        rec.OffsetOfTheNextDirectoryRecord = 0
        rec.RecordInUseFlag = 0xFFFF
        rec.OffsetOfReferencedLowerLevelDirectoryEntity = 0
        rec.DirectoryRecordType = "IMAGE"
        rec.ReferencedFileID = ["DATA", name]
        records.append(rec)
    ds.DirectoryRecordSequence = DicomSequence(records)
    path = folder / "DICOMDIR"
    ds.save_as(path, enforce_file_format=True)
    return path


def _new_object(path: Path, sop_class: str, modality: str) -> Dataset:
    """A bare object of ``sop_class`` in a new series (the caller adds and saves)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    sop = generate_uid()
    ds = Dataset()
    ds.file_meta = _meta(sop_class, sop)
    ds.SOPClassUID = sop_class
    ds.SOPInstanceUID = sop
    ds.SeriesInstanceUID = generate_uid()
    ds.Modality = modality
    return ds


def write_sr(path: Path) -> None:
    """A Basic Text SR document (no pixels)."""
    ds = _new_object(path, BASIC_TEXT_SR, "SR")
    ds.ValueType = "CONTAINER"
    _save(ds, path)


def write_no_pixels(path: Path) -> None:
    """An image header (CT) without Pixel Data."""
    ds = _new_object(path, CTImageStorage, "CT")
    ds.Rows, ds.Columns = 4, 4
    ds.BitsAllocated, ds.BitsStored, ds.PixelRepresentation = 16, 16, 0
    ds.ImagePositionPatient = [0.0, 0.0, 0.0]
    ds.ImageOrientationPatient = list(AXIAL)
    _save(ds, path)


def write_absurd(path: Path) -> None:
    """A header declaring 65535 x 65535 x 5000 frames (40 TiB), with a tiny Pixel Data."""
    ds = _new_object(path, CTImageStorage, "CT")
    ds.Rows, ds.Columns = 65535, 65535
    ds.NumberOfFrames = 5000
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    ds.ImagePositionPatient = [0.0, 0.0, 0.0]
    ds.ImageOrientationPatient = list(AXIAL)
    ds.PixelData = b"\0" * 64
    _save(ds, path)


def truncate_pixel_data(path: Path, keep_fraction: float = 0.5) -> None:
    """Cut the end off a file, inside its Pixel Data."""
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep_fraction)])


def corrupt_element(path: Path, keyword: str, raw: bytes) -> None:
    """Write ``raw`` as the value of ``keyword`` (e.g. ``b"garbage\\1"`` for a DS), bypassing
    pydicom's value checks, as a broken writer would."""
    ds = dcmread(path)
    tag = tag_for_keyword(keyword)
    assert tag is not None, keyword
    value = raw + b" " * (len(raw) % 2)  # DICOM values have even length
    ds[tag] = RawDataElement(Tag(tag), dictionary_VR(tag), len(value), value, 0, False, True)
    ds.save_as(path)
