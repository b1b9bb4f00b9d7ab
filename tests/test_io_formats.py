# SPDX-License-Identifier: BSD-3-Clause
"""shearcast.io.formats: NIfTI/NRRD/MetaImage through SimpleITK, VolPack .den, .npy."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
import SimpleITK as sitk

from shearcast.errors import FormatError, MemoryBudgetError, ParameterError, VolumeError
from shearcast.io import formats
from shearcast.volume import Volume

BRAINSMALL = Path("/usr/share/doc/libvolpack1-dev/examples/brainsmall.den")


def _oblique_direction(degrees: float = 20.0) -> np.ndarray:
    # A rotation about LPS z then x: no axis is aligned with the patient axes.
    a, b = np.deg2rad(degrees), np.deg2rad(degrees / 2)
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    return rx @ rz


def _volume(dtype: type = np.int16, *, direction: np.ndarray | None = None) -> Volume:
    rng = np.random.default_rng(7)
    array = rng.integers(-1000, 2000, size=(5, 7, 9)).astype(dtype)
    return Volume.from_array(
        array, spacing=(2.5, 0.7, 0.45), origin=(-120.5, 30.25, 700.0), direction=direction
    )


def _assert_same(loaded: Volume, expected: Volume, *, geometry_tol: float = 1e-6) -> None:
    assert loaded.shape == expected.shape
    assert loaded.dtype == expected.dtype
    np.testing.assert_array_equal(loaded.array, expected.array)
    np.testing.assert_allclose(loaded.spacing, expected.spacing, rtol=geometry_tol)
    np.testing.assert_allclose(loaded.origin, expected.origin, atol=1e-4)
    np.testing.assert_allclose(loaded.direction, expected.direction, atol=geometry_tol)
    np.testing.assert_allclose(loaded.affine, expected.affine, atol=1e-4)


# -- SimpleITK formats ------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".nii.gz", ".nii", ".nrrd", ".mha"])
@pytest.mark.parametrize("dtype", [np.int16, np.float32, np.uint8])
def test_sitk_round_trip_oblique_anisotropic(tmp_path: Path, suffix: str, dtype: type) -> None:
    vol = _volume(dtype, direction=_oblique_direction())
    path = formats.save_volume(vol, tmp_path / f"v{suffix}")
    loaded = formats.read_sitk_image(path)
    # NIfTI stores spacing and the orientation quaternion as float32.
    _assert_same(loaded, vol, geometry_tol=1e-6 if suffix in (".nrrd", ".mha") else 2e-6)
    assert loaded.meta["source"] == str(path)


@pytest.mark.parametrize("suffix", [".nrrd", ".mha"])
def test_sheared_affine_survives_nrrd_and_mha(tmp_path: Path, suffix: str) -> None:
    # An uncorrected gantry tilt: k steps along LPS z while the slice plane is tilted 18.5 deg.
    t = np.deg2rad(18.5)
    direction = np.array([[1, 0, 0], [0, np.cos(t), 0], [0, -np.sin(t), 1.0]])
    vol = _volume(direction=direction)
    assert vol.is_sheared
    loaded = formats.read_sitk_image(formats.save_volume(vol, tmp_path / f"v{suffix}"))
    assert loaded.is_sheared
    _assert_same(loaded, vol)


def test_sheared_affine_refused_for_nifti(tmp_path: Path) -> None:
    direction = np.array([[1, 0, 0], [0, 1, 0], [0, 0.3, 1.0]])
    with pytest.raises(VolumeError, match=r"sheared.*\.nrrd or \.mha"):
        formats.save_volume(_volume(direction=direction), tmp_path / "v.nii.gz")
    assert not (tmp_path / "v.nii.gz").exists()


def test_sitk_reads_4d_image_with_one_volume(tmp_path: Path) -> None:
    array = np.arange(2 * 3 * 4, dtype=np.int16).reshape(1, 2, 3, 4)
    image = sitk.JoinSeries([sitk.GetImageFromArray(array[0])])
    image.SetSpacing((0.5, 0.6, 2.0, 1.0))
    sitk.WriteImage(image, str(tmp_path / "t.nii"))
    loaded = formats.read_sitk_image(tmp_path / "t.nii")
    np.testing.assert_array_equal(loaded.array, array[0])
    np.testing.assert_allclose(loaded.spacing, (2.0, 0.6, 0.5), rtol=1e-6)


def test_sitk_refuses_time_series_vectors_and_2d(tmp_path: Path) -> None:
    frame = sitk.GetImageFromArray(np.zeros((2, 3, 4), np.int16))
    sitk.WriteImage(sitk.JoinSeries([frame, frame]), str(tmp_path / "t.nii"))
    with pytest.raises(FormatError, match="4 dimensions"):
        formats.read_sitk_image(tmp_path / "t.nii")
    vec = sitk.GetImageFromArray(np.zeros((2, 3, 4, 3), np.uint8), isVector=True)
    sitk.WriteImage(vec, str(tmp_path / "rgb.mha"))
    with pytest.raises(FormatError, match="3 component"):
        formats.read_sitk_image(tmp_path / "rgb.mha")
    sitk.WriteImage(sitk.GetImageFromArray(np.zeros((3, 4), np.int16)), str(tmp_path / "flat.nrrd"))
    with pytest.raises(FormatError, match="2 dimensions"):
        formats.read_sitk_image(tmp_path / "flat.nrrd")


def test_sitk_absurd_header_refused_before_reading(tmp_path: Path) -> None:
    # A MetaImage header declaring 20000^3 int16 (16 TB) with no data at all.
    header = tmp_path / "huge.mhd"
    header.write_text(
        "ObjectType = Image\nNDims = 3\nDimSize = 20000 20000 20000\n"
        "ElementType = MET_SHORT\nElementDataFile = huge.raw\n"
    )
    (tmp_path / "huge.raw").write_bytes(b"\0" * 16)
    with pytest.raises(MemoryBudgetError, match=r"huge\.mhd"):
        formats.read_sitk_image(header)
    small = formats.save_volume(_volume(), tmp_path / "v.mha")  # 630 bytes of voxels
    with pytest.raises(MemoryBudgetError, match="budget of 600 bytes"):
        formats.read_sitk_image(small, memory_budget=600)


def test_sitk_garbage_and_truncated_files(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.nii"
    garbage.write_bytes(np.random.default_rng(1).bytes(4000))
    with pytest.raises(FormatError, match=r"SimpleITK cannot read .*garbage\.nii"):
        formats.read_sitk_image(garbage)


@pytest.mark.parametrize("suffix", [".nii", ".nii.gz", ".mha", ".nrrd"])
def test_sitk_truncated_files_raise(tmp_path: Path, suffix: str) -> None:
    # ITK silently zero-fills a truncated NIfTI; the reader must not.
    vol = Volume.from_array(np.random.default_rng(2).integers(0, 99, (20, 30, 40)).astype(np.int16))
    whole = formats.save_volume(vol, tmp_path / f"whole{suffix}").read_bytes()
    cut = tmp_path / f"cut{suffix}"
    cut.write_bytes(whole[: len(whole) * 2 // 3])
    with pytest.raises(FormatError, match=r"cut\."):
        formats.read_sitk_image(cut)


def test_nifti_truncation_message_has_sizes(tmp_path: Path) -> None:
    whole = formats.save_volume(_volume(), tmp_path / "whole.nii").read_bytes()
    (tmp_path / "cut.nii").write_bytes(whole[:-30])
    expected = rf"cut\.nii.*declares {len(whole)} bytes, the file has {len(whole) - 30}"
    with pytest.raises(FormatError, match=expected):
        formats.read_sitk_image(tmp_path / "cut.nii")


def test_multi_member_gzip_nifti_is_not_mistaken_for_truncated(tmp_path: Path) -> None:
    import gzip

    vol = _volume()
    raw = formats.save_volume(vol, tmp_path / "one.nii").read_bytes()
    half = len(raw) // 2
    (tmp_path / "two.nii.gz").write_bytes(gzip.compress(raw[:half]) + gzip.compress(raw[half:]))
    np.testing.assert_array_equal(formats.read_sitk_image(tmp_path / "two.nii.gz").array, vol.array)


def test_sitk_error_messages_carry_no_cpp_paths(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.mha"
    garbage.write_bytes(b"not a meta image")
    with pytest.raises(FormatError) as info:
        formats.read_sitk_image(garbage)
    assert ".cxx" not in str(info.value) and ".h:" not in str(info.value)


# -- VolPack .den ------------------------------------------------------------------------


def _den_bytes(array: np.ndarray, *, order: str = "<", count: int | None = None) -> bytes:
    # Written independently of the reader: the header of denfile.c's write_den().
    nz, ny, nx = array.shape
    lens, maxs = (nx, ny, nz), (nx - 1, ny - 1, nz - 1)
    boxes = [0, 0, 0, *maxs, *lens] * 3
    n = nx * ny * nz if count is None else count
    return struct.pack(order + "29hi", 1, *boxes, 0, n) + array.astype(np.uint8).tobytes()


@pytest.mark.skipif(not BRAINSMALL.is_file(), reason="VolPack example brainsmall.den not installed")
def test_den_reads_volpack_brainsmall() -> None:
    vol = formats.read_den(BRAINSMALL)
    header = vol.meta["den_header"]
    assert header["version"] == 1 and header["byte_order"] == "little"
    assert header["map_len"] == (128, 128, 84)
    assert header["orig_len"] == (256, 256, 109)
    assert header["map_length"] == 128 * 128 * 84
    assert header["map_warps"] == 3
    assert vol.shape == (84, 128, 128) and vol.dtype == np.uint8
    assert vol.spacing == (1.0, 1.0, 1.0)
    # x varies fastest: the raw bytes after the header are the C-order (z, y, x) array.
    raw = np.fromfile(BRAINSMALL, dtype=np.uint8, offset=formats.DEN_HEADER_SIZE)
    np.testing.assert_array_equal(vol.array.ravel(), raw)
    assert 0 < vol.array.mean() < 255


@pytest.mark.parametrize("order", ["<", ">"])
def test_den_reads_file_written_by_test_either_byte_order(tmp_path: Path, order: str) -> None:
    array = np.arange(3 * 4 * 5, dtype=np.uint8).reshape(3, 4, 5)
    path = tmp_path / "t.den"
    path.write_bytes(_den_bytes(array, order=order))
    vol = formats.read_den(path, spacing=(2.0, 1.5, 1.0))
    np.testing.assert_array_equal(vol.array, array)
    assert vol.spacing == (2.0, 1.5, 1.0)
    assert vol.meta["den_header"]["map_len"] == (5, 4, 3)


def test_den_round_trip_through_writer(tmp_path: Path) -> None:
    vol = Volume.from_array(np.random.default_rng(3).integers(0, 256, (4, 6, 8)).astype(np.uint8))
    path = formats.save_volume(vol, tmp_path / "w.den")
    assert path.read_bytes() == _den_bytes(vol.array)  # byte-identical to write_den()
    np.testing.assert_array_equal(formats.read_den(path).array, vol.array)


def test_den_writer_refuses_non_uint8(tmp_path: Path) -> None:
    with pytest.raises(VolumeError, match="8-bit"):
        formats.save_volume(_volume(np.int16), tmp_path / "w.den")


def test_den_truncated_data_names_file_and_sizes(tmp_path: Path) -> None:
    array = np.zeros((3, 4, 5), np.uint8)
    path = tmp_path / "short.den"
    path.write_bytes(_den_bytes(array)[:-7])
    with pytest.raises(FormatError, match=r"short\.den.*expected 122 bytes, the file has 115"):
        formats.read_den(path)


def test_den_truncated_header_garbage_and_inconsistent(tmp_path: Path) -> None:
    path = tmp_path / "bad.den"
    path.write_bytes(b"\x01\x00\x00")
    with pytest.raises(FormatError, match="62 bytes, the file has 3"):
        formats.read_den(path)
    path.write_bytes(np.random.default_rng(0).bytes(500))
    with pytest.raises(FormatError, match=r"not a VolPack \.den file"):
        formats.read_den(path)
    path.write_bytes(_den_bytes(np.zeros((3, 4, 5), np.uint8), count=61))
    with pytest.raises(FormatError, match="inconsistent"):
        formats.read_den(path)
    path.write_bytes(b"")
    with pytest.raises(FormatError, match="truncated"):
        formats.read_den(path)


def test_den_absurd_dimensions_refused_before_allocating(tmp_path: Path) -> None:
    path = tmp_path / "huge.den"
    n = 32767
    boxes = [0, 0, 0, n - 1, n - 1, n - 1, n, n, n] * 3
    path.write_bytes(struct.pack("<29hi", 1, *boxes, 0, (n**3) & 0x7FFFFFFF))
    # The int32 count cannot hold 32767^3: such a header is inconsistent before it is absurd.
    with pytest.raises(FormatError, match="inconsistent"):
        formats.read_den(path)
    # 1200^3 fits the int32 count and exceeds a 1 GB budget: refused, nothing allocated.
    m = 1200
    boxes = [0, 0, 0, m - 1, m - 1, m - 1, m, m, m] * 3
    path.write_bytes(struct.pack("<29hi", 1, *boxes, 0, m**3))
    with pytest.raises(MemoryBudgetError, match=r"huge\.den \(1200x1200x1200 voxels\)"):
        formats.read_den(path, memory_budget=1 << 30)


def test_den_bad_spacing() -> None:
    with pytest.raises(ParameterError, match="spacing"):
        formats.read_den(BRAINSMALL, spacing=(1.0, -1.0, 1.0))


# -- numpy .npy --------------------------------------------------------------------------


def test_npy_round_trip(tmp_path: Path) -> None:
    vol = Volume.from_array(np.arange(60, dtype=np.int16).reshape(3, 4, 5), spacing=(3.0, 0.8, 0.6))
    path = formats.save_volume(vol, tmp_path / "v.npy")
    _assert_same(formats.read_npy(path, spacing=(3.0, 0.8, 0.6)), vol)


def test_npy_big_endian_and_fortran_order_become_native_c_arrays(tmp_path: Path) -> None:
    array = np.arange(60, dtype=">f4").reshape(3, 4, 5)
    np.save(tmp_path / "be.npy", np.asfortranarray(array))
    vol = formats.read_npy(tmp_path / "be.npy", spacing=(1, 1, 1))
    assert vol.dtype == np.float32 and vol.dtype.isnative
    assert vol.array.flags.c_contiguous
    np.testing.assert_array_equal(vol.array, array)


def test_npy_requires_spacing(tmp_path: Path) -> None:
    np.save(tmp_path / "v.npy", np.zeros((2, 2, 2), np.int16))
    with pytest.raises(ParameterError, match=r"pass spacing=\(dz, dy, dx\)"):
        formats.read_npy(tmp_path / "v.npy", spacing=None)


def test_npy_refuses_wrong_shape_dtype_and_garbage(tmp_path: Path) -> None:
    np.save(tmp_path / "flat.npy", np.zeros((4, 4), np.int16))
    with pytest.raises(FormatError, match=r"shape \(4, 4\)"):
        formats.read_npy(tmp_path / "flat.npy", spacing=(1, 1, 1))
    np.save(tmp_path / "c.npy", np.zeros((2, 2, 2), np.complex64))
    with pytest.raises(FormatError, match="complex64"):
        formats.read_npy(tmp_path / "c.npy", spacing=(1, 1, 1))
    (tmp_path / "g.npy").write_bytes(b"\x93NUMPX garbage")
    with pytest.raises(FormatError, match=r"not a readable \.npy"):
        formats.read_npy(tmp_path / "g.npy", spacing=(1, 1, 1))


def test_npy_truncated_and_absurd_headers(tmp_path: Path) -> None:
    np.save(tmp_path / "v.npy", np.zeros((4, 5, 6), np.int16))
    data = (tmp_path / "v.npy").read_bytes()
    (tmp_path / "cut.npy").write_bytes(data[:-10])
    expected = rf"cut\.npy.*expected {len(data)} bytes, the file has {len(data) - 10}"
    with pytest.raises(FormatError, match=expected):
        formats.read_npy(tmp_path / "cut.npy", spacing=(1, 1, 1))
    with (tmp_path / "huge.npy").open("wb") as f:
        header = {"descr": "<i2", "fortran_order": False, "shape": (100000, 100000, 100000)}
        np.lib.format.write_array_header_1_0(f, header)
    with pytest.raises(MemoryBudgetError, match=r"huge\.npy \(100000x100000x100000 int16\)"):
        formats.read_npy(tmp_path / "huge.npy", spacing=(1, 1, 1))


# -- helpers -----------------------------------------------------------------------------


def test_save_volume_unknown_suffix(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match=r"\.nii, \.nii\.gz, \.nrrd, \.mha, \.npy, \.den"):
        formats.save_volume(_volume(), tmp_path / "v.png")


@pytest.mark.parametrize("budget", [0, -5, 1.5, True, "1GB"])
def test_memory_budget_must_be_positive_int(budget: object) -> None:
    with pytest.raises(ParameterError, match="memory_budget"):
        formats.check_memory_budget(10, budget, "x")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("name", "kind"),
    [("a.nii", "sitk"), ("A.NII.GZ", "sitk"), ("b.nrrd", "sitk"), ("b.nhdr", "sitk"),
     ("c.mha", "sitk"), ("c.mhd", "sitk"), ("d.den", "den"), ("e.npy", "npy"),
     ("I10", None), ("x.dcm", None), ("y.png", None)],
)  # fmt: skip
def test_file_format(name: str, kind: str | None) -> None:
    assert formats.file_format(name) == kind


def _nifti_with_rescale(path: Path, array: np.ndarray, slope: float, inter: float) -> Path:
    formats.save_volume(Volume.from_array(array), path)
    data = bytearray(path.read_bytes())
    data[112:120] = struct.pack("<2f", slope, inter)  # scl_slope, scl_inter (NIfTI-1)
    path.write_bytes(bytes(data))
    return path


@pytest.mark.parametrize(
    ("slope", "inter", "dtype"),
    [(1.0, -1024.0, np.int16), (2.0, 40000.0, np.int32), (0.5, 0.0, np.float32)],
)
def test_nifti_integer_rescale_stays_integer(
    tmp_path: Path, slope: float, inter: float, dtype: type
) -> None:
    # dcm2niix stores CT as int16 + scl_inter; ITK hands back float32, shearcast integers.
    stored = np.arange(-50, 70, dtype=np.int16).reshape(2, 6, 10)
    vol = formats.read_sitk_image(_nifti_with_rescale(tmp_path / "r.nii", stored, slope, inter))
    assert vol.dtype == dtype
    np.testing.assert_array_equal(vol.array, stored * slope + inter)
    assert vol.meta["rescale"] == {"slope": slope, "intercept": inter}


def test_nifti_sheared_sform_is_kept(tmp_path: Path) -> None:
    # dcm2niix puts an uncorrected tilt's shear into the sform only; ITK would report the
    # orthogonal qform, the reader keeps the sform (the NIfTI standard ranks it first).
    path = formats.save_volume(_volume(), tmp_path / "tilt.nii")
    sform_ras = np.array([[-0.45, 0, 0, 120.5], [0, 0.7, 0, -30.25], [0, 0.25, 2.5, 700.0]])
    data = bytearray(path.read_bytes())
    data[254:256] = struct.pack("<h", 1)  # sform_code: scanner anatomical
    data[280:328] = struct.pack("<12f", *sform_ras.ravel())
    path.write_bytes(bytes(data))
    vol = formats.read_sitk_image(path)
    expected = np.vstack([np.diag([-1.0, -1.0, 1.0]) @ sform_ras, [0, 0, 0, 1]])
    np.testing.assert_allclose(vol.affine, expected, atol=1e-5)
    assert vol.is_sheared and vol.meta["nifti_transform"].startswith("sform")
    np.testing.assert_array_equal(vol.array, _volume().array)
