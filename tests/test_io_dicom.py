# SPDX-License-Identifier: BSD-3-Clause
"""Tests of shearcast.io.dicom: discovery, geometry, pixels, correction, bad input."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
import tracemalloc
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import dicom_factory as fac

from shearcast.errors import (
    DicomSeriesError,
    FormatError,
    MemoryBudgetError,
    ParameterError,
    SeriesNotFoundError,
    ShearcastError,
    VolumeError,
)
from shearcast.io.dicom import (
    ColourImageWarning,
    GeometryWarning,
    PartialSeriesWarning,
    SeriesSelectionWarning,
    build_volume,
    list_series,
    load_dicom,
    load_series,
    scan,
)

DATASETS = [
    "ct_head_phantom_philips",
    "ct_head_phantom_philips_tilt",
    "ct_head_ge_tilt",
    "mr_brain_t1_siemens_sag",
    "mr_brain_t1_siemens_xa30_enhanced",
    "transfer_syntaxes_siemens_mosaic",
    "enhanced_multiframe_mr",
]


def expected_affine(w: fac.Written, dz: float, dy: float, dx: float) -> np.ndarray:
    r = np.asarray(w.orientation[:3])
    c = np.asarray(w.orientation[3:])
    a = np.eye(4)
    a[:3, 0] = r * dx
    a[:3, 1] = c * dy
    a[:3, 2] = np.cross(r, c) * dz
    a[:3, 3] = w.positions[0]
    return a


# -- synthetic series: geometry and pixels --------------------------------------------------


def test_axial_series_exact(tmp_path: Path) -> None:
    w = fac.write_series(tmp_path, n=5, intercept=-1024, slope=1)
    vol = load_dicom(tmp_path)
    assert vol.shape == (5, 6, 7)
    assert vol.dtype == np.int16
    np.testing.assert_array_equal(vol.array, w.stored.astype(np.int32) - 1024)
    np.testing.assert_allclose(vol.affine, expected_affine(w, 2.5, 0.8, 0.6), atol=1e-9)
    assert vol.spacing == pytest.approx((2.5, 0.8, 0.6))
    assert vol.meta["series_uid"] == w.series_uid
    assert vol.meta["window_presets"] == [{"center": 40.0, "width": 400.0}]
    assert vol.meta["patient_position"] == "HFS"
    assert vol.meta["modality"] == "CT" and vol.modality == "CT"
    assert vol.meta["resampled"] is False


def test_shuffled_names_and_reversed_instance_numbers(tmp_path: Path) -> None:
    w = fac.write_series(tmp_path, n=6, shuffle_names=True, reverse_instance_numbers=True)
    vol = load_dicom(tmp_path)
    # Order comes from IPP along the normal only (SliceLocation and InstanceNumber lie).
    np.testing.assert_array_equal(vol.array, w.stored)
    assert vol.origin == pytest.approx(tuple(w.positions[0]))
    info = list_series(tmp_path)[0]
    assert [Path(f).name for f in info.files] == [p.name for p in w.files]


def test_reversed_positions_sorted_along_normal(tmp_path: Path) -> None:
    # Slices written from top to bottom: slice k at z = 30 - 2.5 k.
    w = fac.write_series(tmp_path, n=4, step=(0.0, 0.0, -2.5))
    vol = load_dicom(tmp_path)
    np.testing.assert_array_equal(vol.array, w.stored[::-1])
    assert vol.origin == pytest.approx(tuple(w.positions[-1]))
    assert vol.direction[:, 2] == pytest.approx([0.0, 0.0, 1.0])


def test_sagittal(tmp_path: Path) -> None:
    w = fac.write_series(tmp_path, n=4, orientation=fac.SAGITTAL, modality="MR")
    vol = load_dicom(tmp_path)
    info = list_series(tmp_path)[0]
    assert info.orientation_label == "sagittal"
    # normal = row x col = (0,1,0) x (0,0,-1) = (-1, 0, 0): slices go towards patient right.
    np.testing.assert_allclose(vol.direction, [[0, 0, -1], [1, 0, 0], [0, -1, 0]], atol=1e-12)
    np.testing.assert_allclose(vol.affine, expected_affine(w, 2.5, 0.8, 0.6), atol=1e-9)
    np.testing.assert_array_equal(vol.array, w.stored)


def test_oblique(tmp_path: Path) -> None:
    a = np.radians(40)
    iop = (1.0, 0.0, 0.0, 0.0, float(np.cos(a)), float(-np.sin(a)))
    w = fac.write_series(tmp_path, n=3, orientation=iop)
    info = list_series(tmp_path)[0]
    assert info.orientation_label == "oblique"
    assert info.tilt_deg == 0.0 and not info.needs_resampling
    vol = load_dicom(tmp_path)
    np.testing.assert_allclose(vol.affine, expected_affine(w, 2.5, 0.8, 0.6), atol=1e-9)
    assert not vol.is_sheared


def test_rescale_slope_half_gives_float32(tmp_path: Path) -> None:
    w = fac.write_series(tmp_path, slope=0.5, intercept=-10)
    vol = load_dicom(tmp_path)
    assert vol.dtype == np.float32
    np.testing.assert_array_equal(vol.array, w.stored * 0.5 - 10)


def test_signed_storage_and_bits_stored(tmp_path: Path) -> None:
    stored = fac.ramp(3, 4, 5, lo=-2000).astype(np.int16)
    w = fac.write_series(tmp_path, n=3, rows=4, cols=5, stored=stored, signed=True, bits_stored=16)
    vol = load_dicom(tmp_path)
    assert vol.dtype == np.int16
    np.testing.assert_array_equal(vol.array, w.stored)


def test_bits_stored_masks_high_bits(tmp_path: Path) -> None:
    stored = fac.ramp(3, 4, 5).astype(np.uint16) | np.uint16(0xF000)  # garbage above bit 12
    fac.write_series(tmp_path, n=3, rows=4, cols=5, stored=stored, bits_stored=12)
    vol = load_dicom(tmp_path)
    np.testing.assert_array_equal(vol.array, stored & 0x0FFF)


def test_monochrome1_inverted(tmp_path: Path) -> None:
    w = fac.write_series(tmp_path, photometric="MONOCHROME1", bits_stored=12, modality="MR")
    vol = load_dicom(tmp_path)
    np.testing.assert_array_equal(vol.array, 4095 - w.stored.astype(np.int32))
    assert vol.meta["monochrome1_inverted"] is True


def test_padding_value_replaced(tmp_path: Path) -> None:
    stored = fac.ramp(3, 4, 5, lo=100).astype(np.int16)
    stored[:, 0, :] = -1500
    fac.write_series(
        tmp_path, n=3, rows=4, cols=5, stored=stored, signed=True, bits_stored=16, padding=-1500
    )
    vol = load_dicom(tmp_path)
    expected = stored.copy()
    expected[:, 0, :] = stored[:, 1:, :].min()
    np.testing.assert_array_equal(vol.array, expected)
    assert vol.meta["padding"]["value"] == -1500
    assert vol.meta["padding"]["voxels"] == 15


def test_rle_compressed(tmp_path: Path) -> None:
    w = fac.write_series(tmp_path, n=3, rle=True)
    info = list_series(tmp_path)[0]
    assert info.transfer_syntaxes == ("1.2.840.10008.1.2.5",)
    vol = load_dicom(tmp_path)
    np.testing.assert_array_equal(vol.array, w.stored)


def test_integral_rescale_wider_than_int16_stays_int16_when_values_fit(tmp_path: Path) -> None:
    # 16-bit unsigned with intercept -1024: the header allows -1024..64511 (not int16),
    # the values are 0..3999 - 1024: int16, exact, decided per image.
    w = fac.write_series(tmp_path, bits_stored=16, slope=1, intercept=-1024)
    vol = load_dicom(tmp_path)
    assert vol.dtype == np.int16
    np.testing.assert_array_equal(vol.array, w.stored.astype(np.int32) - 1024)
    assert any(a.startswith("rescale to int16") for a in list_series(tmp_path)[0].planned_actions)


@pytest.mark.parametrize("tilted", [False, True], ids=["raw", "resampled"])
def test_values_beyond_int16_become_float32(tmp_path: Path, tilted: bool) -> None:
    stored = fac.ramp(4, 6, 7).astype(np.uint16)
    stored[2, 3, 3] = 60000  # 60000 - 1024 does not fit int16
    step = (0.0, 0.6, 2.5) if tilted else None
    w = fac.write_series(
        tmp_path, n=4, stored=stored, bits_stored=16, intercept=-1024, slope=1, step=step
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GeometryWarning)
        vol = load_dicom(tmp_path)
    assert vol.dtype == np.float32
    assert "rescaled to float32: values exceed the int16 range" in vol.meta["actions"]
    if not tilted:
        np.testing.assert_array_equal(vol.array, w.stored.astype(np.float32) - 1024)
    else:
        assert float(vol.array.max()) > 20000  # the bright voxel is spread by the shift
        assert vol.meta["resampled"] is True


def test_colour_reduced_to_luma_with_warning(tmp_path: Path) -> None:
    rgb = np.random.default_rng(3).integers(0, 256, (3, 6, 7, 3), dtype=np.uint8)
    fac.write_series(tmp_path, n=3, rgb=rgb, modality="OT")
    info = list_series(tmp_path)[0]
    assert any("luma" in a for a in info.planned_actions)
    with pytest.warns(ColourImageWarning, match="RGB colour images reduced"):
        vol = load_dicom(tmp_path)
    assert vol.dtype == np.float32
    luma = rgb[..., 0] * 0.299 + rgb[..., 1] * 0.587 + rgb[..., 2] * 0.114
    np.testing.assert_allclose(vol.array, luma, atol=1e-4)
    assert vol.meta["colour_to_luma"]["photometric"] == "RGB"
    assert "reduced RGB colour to luma (ITU-R BT.601)" in vol.meta["actions"]


def test_enhanced_multiframe_split_by_frame_type(tmp_path: Path) -> None:
    uid, stored, _ = fac.write_enhanced(
        tmp_path / "enh.dcm",
        n=4,
        frame_types=("M", "PHASE"),
        slopes=(1.0, 0.5),
        intercepts=(0.0, -100.0),
    )
    infos = list_series(tmp_path)
    assert [i.uid for i in infos] == [f"{uid}#1", f"{uid}#2"]
    assert {i.frames.frame_type for i in infos if i.frames} == {
        "ORIGINAL\\PRIMARY\\M\\M",
        "ORIGINAL\\PRIMARY\\M\\PHASE",
    }
    by_type = {i.frames.frame_type.split("\\")[-1]: i for i in infos if i.frames}
    mag = load_dicom(tmp_path, series=by_type["M"].uid)
    assert mag.dtype == np.int16
    np.testing.assert_array_equal(mag.array, stored[0])
    phase = load_dicom(tmp_path, series=by_type["PHASE"].uid)
    assert phase.dtype == np.float32
    np.testing.assert_array_equal(phase.array, stored[1] * 0.5 - 100)
    assert mag.spacing == pytest.approx((3.0, 1.5, 1.25))
    # The bare UID is ambiguous: the error says it was split and lists the parts.
    with pytest.raises(DicomSeriesError, match=r"split into 2 series.*#1.*#2"):
        load_dicom(tmp_path, series=uid)


def _count_full_reads(monkeypatch: pytest.MonkeyPatch) -> dict[str, int]:
    """Count dcmread calls that read pixel data (not header-only scans), per file."""
    import pydicom

    calls: dict[str, int] = {}
    real = pydicom.dcmread

    def counting(fp: Any, *args: Any, **kwargs: Any) -> Any:
        if not kwargs.get("stop_before_pixels"):
            calls[str(fp)] = calls.get(str(fp), 0) + 1
        return real(fp, *args, **kwargs)

    monkeypatch.setattr(pydicom, "dcmread", counting)
    return calls


@pytest.mark.parametrize("gaps", [None, [3.0, 3.0, 6.0, 3.0, 3.0]], ids=["regular", "missing"])
def test_compressed_enhanced_parsed_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, gaps: list[float] | None
) -> None:
    path = tmp_path / "enh.dcm"
    _, stored, _ = fac.write_enhanced(path, n=6, rows=8, cols=9, gaps=gaps, rle=True)
    calls = _count_full_reads(monkeypatch)
    if gaps is None:
        vol = load_dicom(tmp_path)
        np.testing.assert_array_equal(vol.array, stored[0])
    else:
        # Correction (one missing slice) reads each raw frame on demand: still one parse.
        with pytest.warns(GeometryWarning, match="1 missing slice"):
            vol = load_dicom(tmp_path)
        assert vol.shape == (7, 8, 9)
        np.testing.assert_array_equal(vol.array[[0, 1, 2, 4, 5, 6]], stored[0])
        mean = (stored[0, 2].astype(float) + stored[0, 3]) / 2
        np.testing.assert_array_equal(vol.array[3], np.rint(mean))
    assert calls == {str(path): 1}


def test_mixed_folder_counts_and_selection(tmp_path: Path) -> None:
    a = fac.write_series(tmp_path / "a", n=4, series_number=1)
    b = fac.write_series(tmp_path / "b", n=6, rows=3, cols=3, series_number=2, modality="MR")
    fac.write_sr(tmp_path / "report.dcm")
    (tmp_path / "notes.txt").write_text("not dicom\n")
    result = scan(tmp_path)
    assert [s.series_uid for s in result.series] == [a.series_uid, b.series_uid]
    assert (result.non_image, result.non_dicom, result.n_files) == (1, 1, 12)
    assert any("not an image" in n for n in result.notes)
    with pytest.warns(SeriesSelectionWarning, match="2 series found"):
        vol = load_dicom(tmp_path)
    assert vol.meta["series_uid"] == a.series_uid  # 4x6x7 voxels beat 6x3x3
    vol_b = load_dicom(tmp_path, series=b.series_uid)
    np.testing.assert_array_equal(vol_b.array, b.stored)
    # A list of files works too.
    vol_l = load_dicom([str(f) for f in b.files])
    np.testing.assert_array_equal(vol_l.array, b.stored)


def test_dicomdir(tmp_path: Path) -> None:
    w = fac.write_series(tmp_path / "src", n=3)
    dicomdir = fac.write_dicomdir(tmp_path / "media", w.files[::-1])
    vol = load_dicom(dicomdir)
    np.testing.assert_array_equal(vol.array, w.stored)
    # Found inside a folder, the DICOMDIR is followed once and not counted as skipped.
    result = scan(tmp_path / "media")
    assert result.dicomdir == 1 and result.skipped == 0 and result.series[0].n_images == 3


def test_different_sizes_split_and_uid_alone_says_so(tmp_path: Path) -> None:
    uid = "1.2.826.0.1.3680043.8.498.1"
    fac.write_series(tmp_path, n=3, rows=6, cols=7, series_uid=uid, name_prefix="a")
    fac.write_series(
        tmp_path, n=3, rows=8, cols=8, series_uid=uid, name_prefix="b", origin=(0.0, 0.0, 100.0)
    )
    infos = list_series(tmp_path)
    assert sorted(i.shape for i in infos) == [(3, 6, 7), (3, 8, 8)]
    assert all("size" in i.split_reason for i in infos)
    with pytest.raises(DicomSeriesError, match="split into 2 series"):
        load_dicom(tmp_path, series=uid)
    vol = load_dicom(tmp_path, series=infos[0].uid)
    assert vol.shape == infos[0].shape


def test_duplicate_positions_are_split(tmp_path: Path) -> None:
    uid = "1.2.826.0.1.3680043.8.498.2"
    w1 = fac.write_series(tmp_path, n=3, series_uid=uid, name_prefix="a")
    fac.write_series(tmp_path, n=3, series_uid=uid, name_prefix="b", stored=fac.ramp(3, 6, 7, lo=7))
    infos = list_series(tmp_path)
    assert len(infos) == 2 and all(i.n_images == 3 for i in infos)
    assert all(i.split_reason for i in infos)
    vols = [load_dicom(tmp_path, series=i.uid) for i in infos]
    assert any(np.array_equal(v.array, w1.stored) for v in vols)


# -- gantry tilt and irregular spacing -----------------------------------------------------


def test_tilt_resampled_and_raw_kept(tmp_path: Path) -> None:
    # IOP tilted by 20° about x; IPP steps straight along z (table motion): sheared stack.
    a = np.radians(20)
    iop = (1.0, 0.0, 0.0, 0.0, float(np.cos(a)), float(-np.sin(a)))
    n, rows, cols = 4, 10, 3
    stored = np.zeros((n, rows, cols), np.uint16)
    stored[:, 4, :] = 1000  # a bright row
    dy = 1.0
    w = fac.write_series(
        tmp_path,
        n=n,
        rows=rows,
        cols=cols,
        orientation=iop,
        stored=stored,
        pixel_spacing=(dy, 1.0),
        step=(0.0, 0.0, 3.0),
        modality="MR",
    )
    info = list_series(tmp_path)[0]
    assert info.tilt_deg == pytest.approx(-20.0, abs=1e-6)
    assert info.planned_actions and info.planned_actions[0].startswith("resample tilt -20.0")
    with pytest.warns(GeometryWarning, match="gantry tilt"):
        raw = load_dicom(tmp_path, resample="none")
    assert raw.is_sheared
    np.testing.assert_allclose(raw.affine[:3, 2], [0.0, 0.0, 3.0])
    np.testing.assert_array_equal(raw.array, stored)
    with pytest.warns(GeometryWarning):
        vol = load_dicom(tmp_path)
    assert not vol.is_sheared
    assert vol.meta["tilt_corrected"] is True and vol.meta["resampled"] is True
    # Along the normal the step is 3 cos 20°; in-plane each slice shifts by -3 sin 20° / dy.
    assert vol.spacing[0] == pytest.approx(3 * np.cos(a))
    shift = 3 * np.sin(a) / dy
    assert vol.shape == (n, rows + int(np.ceil((n - 1) * shift - 1e-6)), cols)
    # The bright row keeps its patient position: compare world coordinates.
    for k in range(n):
        want = raw.index_to_world([0, 4, k])
        ijk = vol.world_to_index(want)
        assert ijk[2] == pytest.approx(k, abs=1e-6)
        j = ijk[1]
        line = vol.array[k, :, 0].astype(float)
        # Linear interpolation of a one-row line keeps its centroid and its sum.
        assert float((np.arange(line.size) * line).sum() / line.sum()) == pytest.approx(j, abs=2e-3)
        assert line.sum() == pytest.approx(1000, abs=1)
    # build_volume reproduces load_dicom from a decoded stack.
    with pytest.warns(GeometryWarning):
        again = build_volume(raw.array, info)
    np.testing.assert_array_equal(again.array, vol.array)
    np.testing.assert_allclose(again.affine, vol.affine)
    assert w.positions.shape == (n, 3)


def test_missing_slice_filled(tmp_path: Path) -> None:
    n = 5
    stored = (np.arange(n)[:, None, None] * 100 + np.zeros((n, 3, 4))).astype(np.uint16)
    fac.write_series(tmp_path, n=n, rows=3, cols=4, stored=stored, gaps=[2.0, 2.0, 4.0, 2.0])
    info = list_series(tmp_path)[0]
    assert not info.slice_gaps.uniform and info.slice_gaps.missing_slices == 1
    assert info.corrected_shape == (6, 3, 4)
    with pytest.warns(GeometryWarning, match="1 missing slice"):
        vol = load_dicom(tmp_path)
    assert vol.spacing[0] == pytest.approx(2.0)
    # The missing slice is the mean of its neighbours.
    np.testing.assert_array_equal(vol.array[:, 0, 0], [0, 100, 200, 250, 300, 400])
    assert vol.meta["resampled"] is True and vol.meta["tilt_corrected"] is False


# -- bad input -------------------------------------------------------------------------------


def test_empty_folder(tmp_path: Path) -> None:
    with pytest.raises(DicomSeriesError, match="no DICOM image series"):
        load_dicom(tmp_path)


def test_missing_path(tmp_path: Path) -> None:
    with pytest.raises(DicomSeriesError, match="does not exist"):
        load_dicom(tmp_path / "nope")


def test_zero_byte_file(tmp_path: Path) -> None:
    f = tmp_path / "empty.dcm"
    f.write_bytes(b"")
    with pytest.raises(FormatError, match="empty file"):
        load_dicom(f)


def test_random_bytes(tmp_path: Path) -> None:
    f = tmp_path / "noise.dcm"
    f.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    with pytest.raises(FormatError, match="not a DICOM file"):
        load_dicom(f)
    with pytest.raises(DicomSeriesError, match="1 non-dicom"):
        load_dicom(tmp_path)


def test_truncated_pixel_data_single_file(tmp_path: Path) -> None:
    w = fac.write_series(tmp_path, n=1, rows=64, cols=64)
    fac.truncate_pixel_data(w.files[0], 0.8)
    with pytest.raises(FormatError, match="truncated Pixel Data"):
        load_dicom(tmp_path)


def test_one_broken_slice_loads_the_rest_loudly(tmp_path: Path) -> None:
    w = fac.write_series(tmp_path, n=5, rows=32, cols=32)
    fac.truncate_pixel_data(w.files[4], 0.8)  # the last slice: the rest stays regular
    with pytest.warns(PartialSeriesWarning, match="LEFT OUT"):
        vol = load_dicom(tmp_path)
    assert vol.shape == (4, 32, 32)
    np.testing.assert_array_equal(vol.array, w.stored[:4])
    assert vol.meta["skipped_images"] == [str(w.files[4])]


def _spy_decodes(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Record every image the loader decodes (FileDecoder.stored), by label."""
    import shearcast.io._dicom_pixels as px

    seen: list[str] = []
    real = px.FileDecoder.stored

    def spy(self: Any, rec: Any) -> np.ndarray:
        seen.append(rec.label)
        result: np.ndarray = real(self, rec)
        return result

    monkeypatch.setattr(px.FileDecoder, "stored", spy)
    return seen


@pytest.mark.parametrize("rle", [False, True], ids=["native", "rle"])
@pytest.mark.filterwarnings("ignore:End of file reached before delimiter:UserWarning")  # pydicom
def test_broken_middle_slice_interpolated(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, rle: bool
) -> None:
    # Native: the header scan already knows the Pixel Data is short; RLE: found decoding.
    stored = (np.arange(5)[:, None, None] * 100 + fac.ramp(1, 32, 32)).astype(np.uint16)
    w = fac.write_series(tmp_path, n=5, rows=32, cols=32, stored=stored, rle=rle)
    fac.truncate_pixel_data(w.files[2], 0.8 if not rle else 0.95)
    seen = _spy_decodes(monkeypatch)
    with pytest.warns(PartialSeriesWarning, match=r"1 of 5 images .* LEFT OUT.*interpolated"):
        vol = load_dicom(tmp_path)
    assert len(seen) == len(set(seen))  # one pass: nothing decoded twice
    assert (str(w.files[2]) in seen) is rle
    assert vol.shape == (5, 32, 32)
    keep = [0, 1, 3, 4]
    np.testing.assert_array_equal(vol.array[keep], w.stored[keep])
    np.testing.assert_array_equal(vol.array[2], (w.stored[1] + w.stored[3].astype(int)) // 2)
    assert vol.meta["skipped_images"] == [str(w.files[2])]
    assert vol.meta["interpolated_images"] == [str(w.files[2])]
    np.testing.assert_allclose(vol.affine, expected_affine(w, 2.5, 0.8, 0.6), atol=1e-9)
    # Keeping the raw stack would leave a hole: refused, with the way out in the message.
    with pytest.raises(DicomSeriesError, match=r"hole.*resample='auto'"):
        load_dicom(tmp_path, resample="none")


def test_broken_slice_in_tilted_stack(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    stored = (np.arange(6)[:, None, None] * 100 + np.zeros((6, 32, 32))).astype(np.uint16)
    w = fac.write_series(
        tmp_path, n=6, rows=32, cols=32, stored=stored, step=(0.0, 0.4, 2.5), modality="MR"
    )
    with pytest.warns(GeometryWarning):
        whole = load_dicom(tmp_path)
    fac.truncate_pixel_data(w.files[3], 0.8)
    seen = _spy_decodes(monkeypatch)
    with pytest.warns(GeometryWarning), pytest.warns(PartialSeriesWarning, match="LEFT OUT"):
        vol = load_dicom(tmp_path)
    assert len(seen) == len(set(seen)) == 5
    assert vol.shape == whole.shape and vol.meta["tilt_corrected"] is True
    np.testing.assert_allclose(vol.affine, whole.affine)
    # Slice 3 (value 300) is gone: the corrected slice there is interpolated 200..400.
    centre = vol.array[:, 16, 16]
    np.testing.assert_array_equal(centre[[0, 1, 2, 4, 5]], whole.array[[0, 1, 2, 4, 5], 16, 16])
    assert centre[3] == 300 and vol.meta["skipped_images"] == [str(w.files[3])]


def test_no_pixel_data(tmp_path: Path) -> None:
    fac.write_no_pixels(tmp_path / "x.dcm")
    with pytest.raises(FormatError, match="without Pixel Data"):
        load_dicom(tmp_path / "x.dcm")
    assert scan(tmp_path).no_pixel_data == 1


def test_absurd_dimensions_refused_before_allocating(tmp_path: Path) -> None:
    fac.write_absurd(tmp_path / "huge.dcm")
    t = time.perf_counter()
    with pytest.raises(MemoryBudgetError, match="memory_budget"):
        load_dicom(tmp_path)
    assert time.perf_counter() - t < 5


def test_memory_budget_option(tmp_path: Path) -> None:
    fac.write_series(tmp_path, n=4)
    with pytest.raises(MemoryBudgetError):
        load_dicom(tmp_path, memory_budget=100)
    assert load_dicom(tmp_path, memory_budget=4 * 6 * 7 * 2).shape == (4, 6, 7)
    with pytest.raises(ParameterError):
        load_dicom(tmp_path, memory_budget=-1)


def test_unknown_series(tmp_path: Path) -> None:
    w = fac.write_series(tmp_path, n=2)
    with pytest.raises(SeriesNotFoundError, match=w.series_uid):
        load_dicom(tmp_path, series="1.2.3.4")


def test_bad_options(tmp_path: Path) -> None:
    fac.write_series(tmp_path, n=2)
    with pytest.raises(ParameterError, match="'auto', 'none'"):
        load_dicom(tmp_path, resample="cubic")  # type: ignore[arg-type]
    info = list_series(tmp_path)[0]
    with pytest.raises(VolumeError):
        build_volume(np.zeros((1, 2, 3)), info)


def test_errors_are_shearcast_errors() -> None:
    assert issubclass(SeriesNotFoundError, DicomSeriesError)
    assert issubclass(FormatError, ShearcastError) and issubclass(FormatError, OSError)


# -- peak memory ----------------------------------------------------------------------------


def _peak_ratio(folder: Path) -> tuple[Any, float]:
    tracemalloc.start()  # numpy reports its buffers to tracemalloc
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", GeometryWarning)
            vol = load_dicom(folder)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return vol, peak / vol.array.nbytes


@pytest.mark.parametrize(
    ("n", "size", "step", "overflow"),
    [(128, 512, None, False), (64, 512, (0.0, 0.5, 2.5), False), (32, 256, None, True)],
    ids=["64MB-raw", "32MB-tilt", "promoted-to-float32"],
)
def test_peak_memory_signed_with_intercept(
    tmp_path: Path, n: int, size: int, step: tuple[float, float, float] | None, overflow: bool
) -> None:
    # Signed 16-bit with intercept -1024: the header range does not fit int16, the values
    # do (or, with ``overflow``, one image's do not: float32). The budget is ~1.5x
    # the final array; the loader decodes each image straight into it.
    plane = np.arange(size * size, dtype=np.int32).reshape(size, size) % 3000
    stored = np.empty((n, size, size), np.int16)
    for k in range(n):
        stored[k] = plane + k
    if overflow:
        stored[n // 2, 0, 0] = -32000  # -32000 - 1024 is below int16
    fac.write_series(
        tmp_path,
        n=n,
        rows=size,
        cols=size,
        stored=stored,
        signed=True,
        bits_stored=16,
        intercept=-1024,
        slope=1,
        step=step,
    )
    vol, ratio = _peak_ratio(tmp_path)
    assert vol.dtype == (np.float32 if overflow else np.int16)
    assert vol.meta["resampled"] is (step is not None)
    if step is None:
        assert vol.array.nbytes == (64 << 20 if not overflow else n * size * size * 4)
        np.testing.assert_array_equal(vol.array[::15], stored[::15].astype(np.int32) - 1024)
    assert ratio <= 1.6, f"peak {ratio:.2f}x the final array"


# -- real data ------------------------------------------------------------------------------


def _reference(shared: Path, name: str) -> dict[str, object]:
    data: dict[str, object] = json.loads(
        (shared / name / "reference" / "geometry.json").read_text()
    )
    return data


def test_sample_ct(sample_ct_dir: Path) -> None:
    vol = load_dicom(sample_ct_dir)
    assert vol.shape == (28, 512, 512) and vol.dtype == np.int16
    assert vol.spacing == pytest.approx((5.0, 0.451171875, 0.451171875))
    assert vol.origin == pytest.approx((-115.5, -1.85, 696.21))
    np.testing.assert_allclose(vol.direction, np.eye(3), atol=1e-9)
    assert (int(vol.array.min()), int(vol.array.max())) == (-1024, 782)
    assert vol.meta["description"] == "STD BRAIN 5MM"
    assert vol.meta["window_presets"][0] == {"center": 40.0, "width": 80.0}


def test_sample_mr(sample_mr_dir: Path) -> None:
    vol = load_dicom(sample_mr_dir)
    assert vol.shape == (35, 256, 256)
    assert vol.spacing == pytest.approx((4.8, 1.015625, 1.015625), abs=1e-5)
    # The normal (row x col) points to patient right (-x): the first slice is at x = +81.6.
    assert vol.origin == pytest.approx((81.6, -130.0, 130.0), abs=1e-4)
    assert (int(vol.array.min()), int(vol.array.max())) == (0, 1948)


def _sorted_sha(vol_array: np.ndarray) -> str:
    import hashlib

    return hashlib.sha256(np.ascontiguousarray(vol_array.astype(np.int64)).tobytes()).hexdigest()


@pytest.mark.parametrize("name", DATASETS)
def test_shared_dataset_geometry(shared_data: Path, name: str) -> None:
    ref = _reference(shared_data, name)
    infos = list_series(shared_data / name / "dicom")
    pyd = ref["pydicom"]
    assert isinstance(pyd, list)
    for entry in pyd:
        matching = [i for i in infos if i.number == entry["series_number"]]
        assert matching, f"series {entry['series_number']} not found"
        info = matching[0]
        r0 = info.records[0]
        # A mosaic is stored as one image (the reference describes it); loaded as tiles.
        assert (r0.stored_rows, r0.stored_columns) == (entry["rows"], entry["columns"])
        if r0.mosaic_tile is not None:
            assert info.shape == (35, 64, 64) and info.n_images == 35
            continue
        assert info.modality == entry["modality"]
        if "positions_along_normal_mm" in entry and info.n_images == entry["n_files"]:
            along = np.asarray(info.positions) @ info.geometry.normal
            np.testing.assert_allclose(
                np.sort(along), entry["positions_along_normal_mm"], atol=2e-4
            )
            assert info.positions[0] == pytest.approx(
                entry["first_ipp_sorted_along_normal"], abs=1e-5
            )
            gmin, gmax = entry["gaps_along_normal_mm_min_max"]
            if info.slice_gaps.min_gap is not None:
                assert (info.slice_gaps.min_gap, info.slice_gaps.max_gap) == pytest.approx(
                    (gmin, gmax), abs=2e-4
                )
            angle = entry.get("angle_between_ipp_step_and_normal_deg")
            if angle is not None and info.n_images > 1:
                assert abs(info.tilt_deg) == pytest.approx(angle, abs=0.05)
        if "unique_positions_along_normal_mm" in entry:
            for i in matching:
                along = np.sort(np.asarray(i.positions) @ i.geometry.normal)
                np.testing.assert_allclose(
                    along, entry["unique_positions_along_normal_mm"], atol=2e-4
                )
        if entry.get("stored_array_sha256_zyx_int64_sorted_along_normal") and info.n_images > 1:
            vol = (
                load_dicom(shared_data / name / "dicom", series=info.uid, resample="none")
                if not info.needs_resampling
                else None
            )
            if (
                vol is not None
                and tuple(info.rescale_values) == ((1.0, 0.0),)
                and info.padding_value is None
            ):
                assert (
                    _sorted_sha(vol.array)
                    == entry["stored_array_sha256_zyx_int64_sorted_along_normal"]
                )


def _mosaic_series(shared: Path) -> list[Any]:
    return list(scan(shared / "transfer_syntaxes_siemens_mosaic" / "dicom").series)


def test_transfer_syntaxes_decode_identically(shared_data: Path) -> None:
    series = _mosaic_series(shared_data)
    assert len(series) == 9  # one UID, same positions: split by SeriesNumber
    assert len({ts for s in series for ts in s.transfer_syntaxes}) == 7
    arrays = [load_series(s).array for s in series]
    for a in arrays[1:]:
        np.testing.assert_array_equal(a, arrays[0])
    assert arrays[0].shape == (35, 64, 64) and int(arrays[0].max()) == 2362


def _sitk_affine(image: Any) -> np.ndarray:
    a = np.eye(4)
    a[:3, :3] = np.asarray(image.GetDirection()).reshape(3, 3) * np.asarray(image.GetSpacing())
    a[:3, 3] = image.GetOrigin()
    return a


def test_mosaic_matches_dcm2niix(shared_data: Path) -> None:
    import SimpleITK as sitk

    folder = shared_data / "transfer_syntaxes_siemens_mosaic"
    info = next(s for s in _mosaic_series(shared_data) if s.number == 1)
    assert info.shape == (35, 64, 64) and not info.needs_resampling
    assert info.spacing == pytest.approx((3.6, 3.25, 3.25), abs=1e-6)
    assert any(a.startswith("un-mosaic") for a in info.planned_actions)
    vol = load_series(info)
    assert vol.meta["mosaic"] == {"images": 35, "tile": [64, 64], "mosaic": [384, 384]}
    # dcm2niix's NIfTI (RAS on disk; SimpleITK gives LPS): our index -> its index must be
    # a signed axis permutation, and the voxels at the same place must be equal.
    nii = sitk.ReadImage(str(folder / "reference" / "1.nii"))
    ours_to_nii = np.linalg.inv(_sitk_affine(nii)) @ vol.affine
    np.testing.assert_allclose(ours_to_nii, np.round(ours_to_nii), atol=2e-3)
    m = np.round(ours_to_nii).astype(int)
    ref = sitk.GetArrayFromImage(nii)  # (z, y, x) of the NIfTI grid
    k, j, i = np.indices(vol.shape).reshape(3, -1)
    nii_ijk = m[:3, :3] @ np.stack([i, j, k]) + m[:3, 3:4]
    np.testing.assert_array_equal(
        vol.array.reshape(-1), ref[nii_ijk[2], nii_ijk[1], nii_ijk[0]].reshape(-1)
    )
    geometry = _reference(shared_data, "transfer_syntaxes_siemens_mosaic")
    dcm = geometry["dcm2niix_outputs"][0]  # type: ignore[index]
    assert sorted(dcm["shape"]) == sorted(vol.shape)


def test_mosaic_without_csa_uses_0019_100a(shared_data: Path, tmp_path: Path) -> None:
    import pydicom

    src = shared_data / "transfer_syntaxes_siemens_mosaic" / "dicom" / "1.dcm"
    ds = pydicom.dcmread(src)
    del ds[0x00291010]  # CSA Image Header Info gone: NumberOfImagesInMosaic from (0019,100A)
    ds.save_as(tmp_path / "m.dcm")
    vol = load_dicom(tmp_path)
    np.testing.assert_array_equal(vol.array, load_dicom(src).array)


def test_csa_parser_is_robust() -> None:
    from shearcast.io._dicom_scan import parse_csa

    assert parse_csa(None) == {} and parse_csa(b"SV10") == {}
    assert parse_csa(b"SV10\4\3\2\1" + (10**6).to_bytes(4, "little") + bytes(100)) == {}
    name = b"NumberOfImagesInMosaic".ljust(64, b"\0")
    tag = name + (1).to_bytes(4, "little") + b"IS\0\0" + (6).to_bytes(4, "little")
    tag += (1).to_bytes(4, "little") + (77).to_bytes(4, "little")
    item = bytes(4) + (3).to_bytes(4, "little") + bytes(8)  # the 2nd int32: value length
    good = b"SV10\4\3\2\1" + (1).to_bytes(4, "little") + (77).to_bytes(4, "little")
    good += tag + item + b"35\0\0"
    assert parse_csa(good) == {"NumberOfImagesInMosaic": ["35"]}
    assert parse_csa(good[:-6]) == {}  # value cut off: nothing made up


def test_enhanced_philips_per_frame_rescale(shared_data: Path) -> None:
    infos = [
        i for i in list_series(shared_data / "enhanced_multiframe_mr" / "dicom") if i.number == 801
    ]
    assert len(infos) == 2 and all(i.shape == (32, 64, 64) for i in infos)
    types = {i.frames.frame_type.split("\\")[-1] for i in infos if i.frames}
    assert types == {"M", "FIELD_MAP"}
    for i in infos:
        vol = load_series(i)
        assert vol.dtype == np.float32 and vol.spacing == pytest.approx((4.0, 4.0, 4.0), abs=1e-6)
        _, intercept = i.rescale
        assert float(vol.array.min()) >= intercept - 1e-3


def test_siemens_xa10_time_points_split(shared_data: Path) -> None:
    infos = [
        i for i in list_series(shared_data / "enhanced_multiframe_mr" / "dicom") if i.number == 6
    ]
    assert len(infos) == 4 and all(i.shape == (6, 64, 64) for i in infos)
    vol = load_series(infos[0])
    assert vol.spacing == pytest.approx((2.4, 3.375, 3.375), abs=1e-5)
    assert vol.origin == pytest.approx((-109.79, -58.4773, -5.40356), abs=1e-4)


def test_xa30_enhanced_matches_reference(shared_data: Path) -> None:
    ref = _reference(shared_data, "mr_brain_t1_siemens_xa30_enhanced")
    sitk = ref["simpleitk_ImageSeriesReader"][0]  # type: ignore[index]
    vol = load_dicom(shared_data / "mr_brain_t1_siemens_xa30_enhanced" / "dicom")
    assert vol.shape == (96, 128, 128)
    # SimpleITK's origin is the first frame in file order (x = -100.4); ours is the first
    # along the normal (-x): the far end of the same stack.
    assert vol.index_to_world([0, 0, 95]) == pytest.approx(sitk["origin"][:3], abs=1e-3)
    assert (int(vol.array.min()), int(vol.array.max())) == (0, 2927)


def _load_like_dcm2niix(
    shared: Path, name: str, output: str, warning: str, tol: float
) -> tuple[Any, dict[str, Any]]:
    """Load ``name`` (expecting a GeometryWarning matching ``warning``) and check its shape
    and spacing against dcm2niix's output whose file name contains ``output``."""
    outputs: list[dict[str, Any]] = _reference(shared, name)["dcm2niix_outputs"]  # type: ignore[assignment]
    ref = next(o for o in outputs if output in o["file"])
    with pytest.warns(GeometryWarning, match=warning):
        vol = load_dicom(shared / name / "dicom")
    nx, ny, nz = ref["shape"]
    assert vol.shape == (nz, ny, nx)
    assert vol.spacing == pytest.approx(tuple(ref["pixdim"][::-1]), abs=tol)
    return vol, ref


def test_philips_tilt_matches_dcm2niix(shared_data: Path) -> None:
    vol, _ = _load_like_dcm2niix(
        shared_data, "ct_head_phantom_philips_tilt", "Tilt", "gantry tilt", 1e-5
    )
    assert vol.shape == (54, 600, 512)
    assert not vol.is_sheared and vol.meta["tilt_corrected"] is True
    assert int(vol.array.min()) == -1024


def test_ge_tilt_and_variable_spacing_match_dcm2niix(shared_data: Path) -> None:
    vol, eq = _load_like_dcm2niix(
        shared_data, "ct_head_ge_tilt", "Tilt_Eq", "non-uniform slice spacing", 1e-4
    )
    assert vol.shape == (56, 611, 512)
    assert vol.meta["padding"]["value"] == -1500
    assert int(vol.array.max()) == int(eq["stored_min_max"][1])  # 2002, as dcm2niix
    assert int(vol.array.min()) > -1500  # padding replaced by air, not kept at -1500
    # Raw stack: the sheared affine (k column = mean IPP step, along z).
    with pytest.warns(GeometryWarning):
        raw = load_dicom(shared_data / "ct_head_ge_tilt" / "dicom", resample=False)
    assert raw.shape == (28, 512, 512) and raw.is_sheared
    np.testing.assert_allclose(raw.affine[:3, 2], [0, 0, 5.62741], atol=1e-4)


def test_dcm2niix_raw_geometry(shared_data: Path, tmp_path: Path) -> None:
    exe = shutil.which("dcm2niix") or str(Path(sys.executable).parent / "dcm2niix")
    if not Path(exe).exists():
        pytest.skip("dcm2niix not installed")
    folder = shared_data / "mr_brain_t1_siemens_sag" / "dicom"
    subprocess.run(
        [exe, "-z", "n", "-b", "n", "-f", "out", "-o", str(tmp_path), str(folder)],
        check=True,
        capture_output=True,
        timeout=60,
    )
    import struct

    hdr = (tmp_path / "out.nii").read_bytes()[:348]
    dims = struct.unpack("<8h", hdr[40:56])
    srow = np.array(struct.unpack("<12f", hdr[280:328])).reshape(3, 4)
    vol = load_dicom(folder)
    # NIfTI is RAS with its own axis order: compare voxel-centre clouds' corners in LPS.
    nii_ijk = np.array(
        [
            [i, j, k, 1]
            for i in (0, dims[1] - 1)
            for j in (0, dims[2] - 1)
            for k in (0, dims[3] - 1)
        ],
        float,
    )
    ras = nii_ijk @ srow.T
    lps = ras * np.array([-1, -1, 1])
    ours = vol.corners
    for p in lps:
        assert np.min(np.linalg.norm(ours - p, axis=1)) < 1e-3
    assert sorted(dims[1:4]) == sorted(vol.shape)


def test_header_scan_reads_no_pixels(sample_ct_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import shearcast.io._dicom_pixels as px

    def boom(*args: object, **kwargs: object) -> None:
        raise AssertionError("pixel decoding during the header scan")

    monkeypatch.setattr(px, "decode_frames", boom)
    monkeypatch.setattr(px.FileDecoder, "stored", boom)
    assert list_series(sample_ct_dir)[0].n_images == 28


# -- images with invalid geometry ------------------------------------------------------------


@pytest.fixture(scope="module")
def mr_corrupt(sample_mr_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The sample MR with a NaN ImagePositionPatient in one file, garbage PixelSpacing in
    another (the reviewer's case), and the clean load to compare with."""
    folder = tmp_path_factory.mktemp("mr_corrupt")
    for f in sorted(sample_mr_dir.iterdir()):
        shutil.copy(f, folder / f.name)
    files = sorted(folder.iterdir())
    fac.corrupt_element(files[5], "ImagePositionPatient", b"nan\\0\\0")
    fac.corrupt_element(files[20], "PixelSpacing", b"garbage\\1")
    return {"folder": folder, "bad": [files[5], files[20]], "clean": load_dicom(sample_mr_dir)}


def test_corrupt_geometry_is_left_out_not_the_rest(mr_corrupt: dict[str, Any]) -> None:
    bad_ipp, bad_ps = (str(f) for f in mr_corrupt["bad"])
    (info,) = scan(mr_corrupt["folder"]).series  # one series, not two of one image each
    assert info.n_images == 33 and info.orientation_label == "sagittal"
    assert [(p.file, p.slice) for p in info.invalid_geometry] == [(bad_ipp, None), (bad_ps, None)]
    assert "ImagePositionPatient (0020,0032) 'nan\\0\\0'" in info.invalid_geometry[0].problem
    assert "PixelSpacing (0028,0030) 'garbage\\1'" in info.invalid_geometry[1].problem
    assert info.planned_actions[0].startswith("leave out 2 images with invalid geometry")
    assert bad_ipp in info.planned_actions[0] and bad_ps in info.planned_actions[0]
    assert bad_ipp not in info.files and len(info.to_dict()["invalid_geometry"]) == 2
    # Loading names both files; their two gaps are filled like missing slices.
    with pytest.warns(PartialSeriesWarning, match="2 images with invalid geometry LEFT OUT") as rec:
        with pytest.warns(GeometryWarning, match="2 missing"):
            vol = load_dicom(mr_corrupt["folder"])
    message = str(rec[0].message)
    assert bad_ipp in message and bad_ps in message
    clean = mr_corrupt["clean"]
    assert vol.shape == clean.shape == (35, 256, 256)
    np.testing.assert_allclose(vol.affine, clean.affine, atol=1e-4)
    assert vol.meta["actions"][0] == "left out 2 images with invalid geometry"
    assert [p["file"] for p in vol.meta["invalid_geometry"]] == [bad_ipp, bad_ps]
    names = [Path(f).name for f in clean.meta["source_files"]]
    holes = [names.index(Path(f).name) for f in (bad_ipp, bad_ps)]
    assert [Path(f).name for f in vol.meta["source_files"]] == [
        n for k, n in enumerate(names) if k not in holes
    ]
    kept = [k for k in range(35) if k not in holes]
    np.testing.assert_array_equal(vol.array[kept], clean.array[kept])
    for k in holes:  # interpolated between its neighbours
        mean = (clean.array[k - 1].astype(np.int32) + clean.array[k + 1]) / 2
        assert np.abs(vol.array[k] - mean).max() <= 0.5


def _series_with_bad_geometry(folder: Path, n: int, bad: dict[int, tuple[str, bytes]]) -> Any:
    w = fac.write_series(folder, n=n, rows=8, cols=8)
    for k, (keyword, raw) in bad.items():
        fac.corrupt_element(w.files[k], keyword, raw)
    return w


def test_too_few_images_with_geometry_is_an_error(tmp_path: Path) -> None:
    w = _series_with_bad_geometry(
        tmp_path,
        3,
        {0: ("ImagePositionPatient", b""), 2: ("ImageOrientationPatient", b"1\\0\\0\\1\\1\\0")},
    )
    (info,) = scan(tmp_path).series
    assert info.n_images == 1 and len(info.invalid_geometry) == 2
    assert "no ImagePositionPatient" in info.invalid_geometry[0].problem
    assert "not two orthogonal unit vectors" in info.invalid_geometry[1].problem
    assert any(a.startswith("refuse to load (DicomSeriesError)") for a in info.planned_actions)
    with pytest.raises(DicomSeriesError, match=r"2 images with invalid geometry.*fewer than the 2"):
        load_dicom(tmp_path)
    # The one good file alone is a single image, as it always was.
    assert load_dicom(w.files[1]).shape == (1, 8, 8)


def test_series_without_any_geometry_is_grouped_as_before(tmp_path: Path) -> None:
    # No image has geometry (e.g. secondary captures): nothing is "left out".
    w = _series_with_bad_geometry(tmp_path, 2, {k: ("ImagePositionPatient", b"") for k in (0, 1)})
    infos = scan(tmp_path).series
    assert sum(s.n_images for s in infos) == 2
    assert all(not s.invalid_geometry for s in infos)
    assert load_dicom(w.files[0]).shape == (1, 8, 8)


def test_stack_without_geometry_keeps_every_image() -> None:
    from shearcast.io._dicom_geometry import analyse_stack

    geom = analyse_stack(None, None, None, 4, 5, fallback_step=2.0, count=3)
    assert geom.n == 3 and geom.grid_shape == (3, 4, 5)
