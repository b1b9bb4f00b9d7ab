# SPDX-License-Identifier: BSD-3-Clause
"""shearcast.io.sitk: the SimpleITK DICOM backend gives the pydicom backend's Volume."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pydicom
import pytest
from pydicom.uid import generate_uid

sys.path.insert(0, str(Path(__file__).resolve().parent))

import dicom_factory as fac

import shearcast
from shearcast.errors import (
    DicomSeriesError,
    FormatError,
    MemoryBudgetError,
    ParameterError,
    SeriesNotFoundError,
)
from shearcast.io import list_series
from shearcast.io.dicom import GeometryWarning, PartialSeriesWarning
from shearcast.io.sitk import FILES_PER_TASK, load_dicom_sitk
from shearcast.volume import Volume

SHARED_SETS = [
    "ct_head_ge_tilt",
    "ct_head_phantom_philips",
    "ct_head_phantom_philips_tilt",
    "enhanced_multiframe_mr",
    "mr_brain_t1_siemens_sag",
    "mr_brain_t1_siemens_xa30_enhanced",
    "transfer_syntaxes_siemens_mosaic",
]


def _both(path: Path | list[Path], **options: object) -> tuple[Volume, Volume]:
    # Irregular stacks warn (GeometryWarning) in both backends; that is tested elsewhere.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = shearcast.load(path, backend="pydicom", **options)  # type: ignore[arg-type]
        got = shearcast.load(path, backend="sitk", **options)  # type: ignore[arg-type]
    return ref, got


def _assert_same(ref: Volume, got: Volume) -> None:
    assert got.shape == ref.shape and got.dtype == ref.dtype
    np.testing.assert_array_equal(got.affine, ref.affine)
    if ref.dtype.kind == "f":
        # GDCM rescales in double, pydicom in float32: a last-bit difference at most.
        np.testing.assert_allclose(got.array, ref.array, rtol=2e-7, atol=1e-6)
    else:
        np.testing.assert_array_equal(got.array, ref.array)
    assert got.modality == ref.modality
    assert got.meta["backend"] == "sitk"
    for key in ("series_uid", "resampled", "tilt_corrected", "fill_value", "invalid_geometry"):
        assert got.meta.get(key) == ref.meta.get(key), key
    if "padding" in ref.meta:
        assert got.meta["padding"]["replaced_with"] == ref.meta["padding"]["replaced_with"]


@pytest.mark.parametrize("resample", ["auto", "none"])
def test_sample_ct_and_mr_match_pydicom(
    sample_ct_dir: Path, sample_mr_dir: Path, resample: str
) -> None:
    for folder in (sample_ct_dir, sample_mr_dir):
        _assert_same(*_both(folder, resample=resample))


@pytest.mark.parametrize("name", SHARED_SETS)
def test_every_shared_series_matches_pydicom(shared_data: Path, name: str) -> None:
    folder = shared_data / name / "dicom"
    for info in list_series(folder):
        # "auto" and "none" differ only for stacks that need resampling.
        for resample in ("none", "auto") if info.needs_resampling else ("auto",):
            if any(f.endswith("IM_0027_fMAP.dcm") for f in info.files):
                # Philips field map: magnitude and Hz frames with different rescale in one
                # file; GDCM would rescale every frame with the first frame's pair.
                with pytest.raises(DicomSeriesError, match="backend='pydicom'"):
                    load_dicom_sitk(folder, series=info.uid, resample=resample)
                continue
            ref, got = _both(folder, series=info.uid, resample=resample)
            # Exact, also where a corrected stack is filled (the padding replacement value).
            _assert_same(ref, got)


def test_shared_tilt_series_is_corrected_not_sheared(shared_data: Path) -> None:
    _, got = _both(shared_data / "ct_head_phantom_philips_tilt" / "dicom")
    assert got.meta["tilt_corrected"] and not got.is_sheared
    assert got.shape == (54, 600, 512)


def _write_series(
    folder: Path, sources: list[Path], *, reverse_names: bool = False, **attrs: object
) -> Path:
    folder.mkdir()
    uid = generate_uid()
    for n, src in enumerate(sources):
        ds = pydicom.dcmread(src)
        ds.SeriesInstanceUID = uid
        ds.SOPInstanceUID = generate_uid()
        for key, value in attrs.items():
            setattr(ds, key, value)
        name = len(sources) - n if reverse_names else n
        ds.save_as(folder / f"im{name:03d}.dcm")
    return folder


@pytest.fixture(scope="module")
def mr_files(sample_mr_dir: Path) -> list[Path]:
    return sorted(sample_mr_dir.iterdir())[:6]


@pytest.mark.parametrize(
    "attrs",
    [
        {"RescaleSlope": 0.5, "RescaleIntercept": -10.25},  # float32 output
        {"RescaleSlope": 2, "RescaleIntercept": -100, "PhotometricInterpretation": "MONOCHROME1"},
        {"BitsStored": 16, "RescaleSlope": 1, "RescaleIntercept": -1024},  # range check path
    ],
    ids=["float-rescale", "monochrome1", "int-range-check"],
)
def test_pixel_conventions_match_pydicom(
    tmp_path: Path, mr_files: list[Path], attrs: dict[str, object]
) -> None:
    folder = _write_series(tmp_path / "s", mr_files, reverse_names=True, **attrs)
    ref, got = _both(folder)
    _assert_same(ref, got)
    if attrs.get("PhotometricInterpretation") == "MONOCHROME1":
        assert "inverted MONOCHROME1 (by GDCM)" in got.meta["actions"]


def test_more_files_than_one_reader_call(tmp_path: Path, sample_ct_dir: Path) -> None:
    files = sorted(sample_ct_dir.iterdir())
    assert len(files) > 2 * FILES_PER_TASK - 10  # several chunks, one of them partial
    for threads in (1, 2):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            got = shearcast.load(files, backend="sitk", threads=threads)
        assert got.shape[0] == len(files)
        _assert_same(shearcast.load(sample_ct_dir), got)


def test_errors(tmp_path: Path, sample_mr_dir: Path, mr_files: list[Path]) -> None:
    with pytest.raises(ParameterError, match="threads"):
        load_dicom_sitk(sample_mr_dir, threads=-1)
    with pytest.raises(MemoryBudgetError, match=r"35x256x256"):
        load_dicom_sitk(sample_mr_dir, memory_budget=1 << 20)
    with pytest.raises(SeriesNotFoundError):
        load_dicom_sitk(sample_mr_dir, series="1.2.3.4")
    with pytest.raises(ParameterError, match="resample"):
        load_dicom_sitk(sample_mr_dir, resample="sometimes")  # type: ignore[arg-type]


def test_truncated_slice_names_the_file(tmp_path: Path, mr_files: list[Path]) -> None:
    folder = _write_series(tmp_path / "t", mr_files)
    broken = sorted(folder.iterdir())[2]
    broken.write_bytes(broken.read_bytes()[:-40000])
    with pytest.raises(FormatError, match=rf"{broken.name}.*backend='pydicom'") as info:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            load_dicom_sitk(folder)
    assert ".cxx" not in str(info.value)


def test_images_with_invalid_geometry_left_out_as_in_pydicom(
    tmp_path: Path, sample_mr_dir: Path
) -> None:
    files = sorted(sample_mr_dir.iterdir())[:8]
    folder = _write_series(tmp_path / "g", files)
    fac.corrupt_element(sorted(folder.iterdir())[3], "ImagePositionPatient", b"nan\\0\\0")
    with pytest.warns(PartialSeriesWarning, match="1 image with invalid geometry LEFT OUT"):
        with pytest.warns(GeometryWarning):
            got = load_dicom_sitk(folder)
    ref, got = _both(folder)
    _assert_same(ref, got)
    assert got.shape == (8, 256, 256) and len(got.meta["invalid_geometry"]) == 1


def test_threads_must_be_an_integer(sample_mr_dir: Path) -> None:
    with pytest.raises(ParameterError, match="threads"):
        load_dicom_sitk(sample_mr_dir, threads=True)
