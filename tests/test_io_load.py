# SPDX-License-Identifier: BSD-3-Clause
"""shearcast.io.load: dispatch by path, option validation, and formats against DICOM."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import shearcast
from shearcast.errors import FormatError, ParameterError, ShearcastError
from shearcast.io import BACKENDS, PathNotFoundError, load, save_volume
from shearcast.volume import Volume


def _volume() -> Volume:
    array = np.arange(4 * 5 * 6, dtype=np.int16).reshape(4, 5, 6)
    return Volume.from_array(array, spacing=(3.0, 0.8, 0.6), origin=(10.0, -20.0, 30.0))


@pytest.mark.parametrize("suffix", [".nii.gz", ".nrrd", ".mha"])
def test_load_dispatches_sitk_formats(tmp_path: Path, suffix: str) -> None:
    vol = _volume()
    loaded = shearcast.load(save_volume(vol, tmp_path / f"v{suffix}"))
    np.testing.assert_array_equal(loaded.array, vol.array)
    np.testing.assert_allclose(loaded.affine, vol.affine, atol=1e-5)
    # backend="sitk" is accepted for the formats SimpleITK reads.
    assert load(tmp_path / f"v{suffix}", backend="sitk").shape == vol.shape


def test_load_npy_needs_spacing(tmp_path: Path) -> None:
    path = save_volume(_volume(), tmp_path / "v.npy")
    with pytest.raises(ParameterError, match=r"spacing=\(dz, dy, dx\)"):
        load(path)
    vol = load(str(path), spacing=(3.0, 0.8, 0.6))
    assert vol.spacing == (3.0, 0.8, 0.6)
    np.testing.assert_array_equal(vol.array, _volume().array)


def test_load_den(tmp_path: Path) -> None:
    vol = Volume.from_array(np.arange(60, dtype=np.uint8).reshape(3, 4, 5))
    path = save_volume(vol, tmp_path / "v.den")
    np.testing.assert_array_equal(load(path).array, vol.array)
    assert load(path, spacing=(2, 1, 1)).spacing == (2.0, 1.0, 1.0)


def test_bad_backend_lists_choices(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match=r"'auto', 'pydicom', 'sitk'; got 'gdcm'"):
        load(tmp_path, backend="gdcm")
    assert BACKENDS == ("auto", "pydicom", "sitk")


def test_backend_must_fit_the_format(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match=r"'pydicom' cannot read NIfTI.*'auto', 'sitk'"):
        load(save_volume(_volume(), tmp_path / "v.nii.gz"), backend="pydicom")
    with pytest.raises(ParameterError, match=r"cannot read \.npy files; use one of 'auto'"):
        load(save_volume(_volume(), tmp_path / "v.npy"), backend="sitk", spacing=(1, 1, 1))


def test_options_that_do_not_apply_are_refused(tmp_path: Path) -> None:
    nii = save_volume(_volume(), tmp_path / "v.nii.gz")
    with pytest.raises(ParameterError, match=r"spacing= is only for \.npy and \.den"):
        load(nii, spacing=(1, 1, 1))
    with pytest.raises(ParameterError, match="series= selects a DICOM series"):
        load(nii, series="1.2.3")


def test_missing_path_is_file_not_found(tmp_path: Path) -> None:
    missing = tmp_path / "nothing-here.nii.gz"
    with pytest.raises(PathNotFoundError) as info:
        shearcast.load(missing)
    err = info.value
    assert isinstance(err, FileNotFoundError) and isinstance(err, ShearcastError)
    assert isinstance(err, FormatError)
    assert err.filename == str(missing) and err.errno == 2
    with pytest.raises(FileNotFoundError):
        load([tmp_path / "a.dcm"])


def test_unrecognised_file_and_bad_path_types(tmp_path: Path) -> None:
    png = tmp_path / "picture.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 64)
    with pytest.raises(FormatError, match=r"picture\.png.*not a recognised volume file"):
        load(png)
    with pytest.raises(ParameterError, match="empty list"):
        load([])
    with pytest.raises(ParameterError, match="not bytes"):
        load(b"/tmp")  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="sequence of paths"):
        load(42)  # type: ignore[arg-type]


def test_memory_budget_reaches_the_readers(tmp_path: Path) -> None:
    path = save_volume(_volume(), tmp_path / "v.mha")
    with pytest.raises(shearcast.MemoryBudgetError):
        load(path, memory_budget=100)
    with pytest.raises(shearcast.MemoryBudgetError):
        load(save_volume(_volume(), tmp_path / "v.npy"), spacing=(1, 1, 1), memory_budget=100)


def _dcm2niix() -> str | None:
    beside = Path(sys.executable).with_name("dcm2niix")
    return str(beside) if beside.is_file() else shutil.which("dcm2niix")


def _reindex_onto(moving: Volume, fixed: Volume) -> np.ndarray:
    """Return ``moving.array`` re-indexed onto ``fixed``'s grid, asserting that the two grids
    coincide up to axis flips and permutations (same voxel centres in LPS)."""
    m = np.linalg.inv(fixed.affine) @ moving.affine  # moving (i, j, k) -> fixed (i, j, k)
    np.testing.assert_allclose(m, np.round(m), atol=2e-3)
    m = np.round(m).astype(int)
    array = moving.array
    target = [0, 0, 0]  # fixed index axis of each moving index axis
    for c in range(3):
        (r,) = np.flatnonzero(m[:3, c])
        target[c] = int(r)
        n = moving.shape[2 - c]  # index axis c is array axis 2 - c
        assert m[r, c] in (1, -1) and m[r, 3] == (n - 1 if m[r, c] < 0 else 0)
        if m[r, c] < 0:
            array = np.flip(array, axis=2 - c)
    # Array axis a of the result is fixed index axis 2 - a, fed by moving index axis c.
    out = array.transpose([2 - target.index(2 - a) for a in range(3)])
    assert out.shape == fixed.shape
    return out


@pytest.fixture(scope="module")
def dcm2niix_ct(tmp_path_factory: pytest.TempPathFactory, sample_ct_dir: Path) -> Volume:
    """The sample CT converted by dcm2niix (RAS-oriented NIfTI, rows flipped: "LAS")."""
    exe = _dcm2niix()
    if exe is None:
        pytest.skip("dcm2niix (PyPI) is not installed")
    out = tmp_path_factory.mktemp("dcm2niix")
    subprocess.run([exe, "-z", "y", "-b", "n", "-f", "ct", "-o", str(out), str(sample_ct_dir)],
                   check=True, capture_output=True)  # fmt: skip
    return load(out / "ct.nii.gz")


def test_dcm2niix_nifti_matches_reference_geometry(
    dcm2niix_ct: Volume, sample_ct_dir: Path
) -> None:
    # The DICOM grid from the reference numbers (pydicom-derived, reference/geometry.json).
    reference = sample_ct_dir.parent / "reference" / "geometry.json"
    ref = json.loads(reference.read_text())["pydicom"][0]
    iop = np.array(ref["image_orientation_patient"])
    row_mm, col_mm = ref["pixel_spacing_row_col_mm"]
    positions = ref["positions_along_normal_mm"]
    direction = np.column_stack([iop[:3], iop[3:], ref["slice_normal_row_x_col"]])
    grid = Volume.from_array(
        np.zeros((len(positions), ref["rows"], ref["columns"]), np.int16),
        spacing=(positions[1] - positions[0], row_mm, col_mm),
        origin=ref["first_ipp_sorted_along_normal"],
        direction=direction,
    )
    intercept = int(ref["rescale_intercept_values"][0])
    stored = _reindex_onto(dcm2niix_ct, grid).astype(np.int64) - intercept
    digest = hashlib.sha256(np.ascontiguousarray(stored).tobytes()).hexdigest()
    assert digest == ref["stored_array_sha256_zyx_int64_sorted_along_normal"]


def test_dcm2niix_nifti_matches_dicom_load(dcm2niix_ct: Volume, sample_ct_dir: Path) -> None:
    # SimpleITK turns the RAS NIfTI into LPS; the voxels land on the DICOM load's grid.
    nifti = dcm2niix_ct
    dicom = load(sample_ct_dir)
    assert nifti.dtype == np.int16
    np.testing.assert_allclose(sorted(nifti.spacing), sorted(dicom.spacing), rtol=1e-6)
    np.testing.assert_allclose(nifti.corners.min(axis=0), dicom.corners.min(axis=0), atol=1e-3)
    np.testing.assert_allclose(nifti.corners.max(axis=0), dicom.corners.max(axis=0), atol=1e-3)
    np.testing.assert_array_equal(_reindex_onto(nifti, dicom), dicom.array)


def test_load_dicom_folder_file_and_list(sample_ct_dir: Path) -> None:
    files = sorted(sample_ct_dir.iterdir(), reverse=True)
    folder = load(sample_ct_dir)
    listed = load(files)
    assert folder.shape == listed.shape == (28, 512, 512)
    np.testing.assert_array_equal(folder.array, listed.array)
    single = load(files[0])  # no extension, DICM magic
    assert single.shape == (1, 512, 512)
    with pytest.raises(ParameterError, match="spacing= is only for"):
        load(sample_ct_dir, spacing=(1, 1, 1))


def test_reexports_scan_and_list_series(sample_mr_dir: Path) -> None:
    from shearcast.io import ScanResult, SeriesInfo, list_series, scan

    result = scan(sample_mr_dir)
    assert isinstance(result, ScanResult)
    (info,) = list_series(sample_mr_dir)
    assert isinstance(info, SeriesInfo) and info.shape == (35, 256, 256)
