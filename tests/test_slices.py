# SPDX-License-Identifier: BSD-3-Clause
"""Tests for shearcast.slices and ``shearcast slices``: orientation, window/level, 16-bit."""

from __future__ import annotations

import math
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import shearcast
from shearcast import ParameterError, Volume
from shearcast.cli import main
from shearcast.slices import (
    RAW16_OFFSET,
    WINDOW_PRESETS,
    apply_window,
    burn_letters,
    export_slices,
    read_raw16,
    reslice,
    resolve_window,
    save_slice,
    slice_positions,
    to_raw16,
)

# -- synthetic phantoms with markers at known patient positions ---------------------------

# LPS marker positions (mm) and their values: patient left, anterior, superior of the centre.
MARKERS = {"left": ((40.0, 0.0, 0.0), 100), "anterior": ((0.0, -40.0, 0.0), 200),
           "superior": ((0.0, 0.0, 40.0), 300)}  # fmt: skip
RADIUS = 7.0


def _rotation(axis: int, degrees: float) -> np.ndarray:
    t = math.radians(degrees)
    c, s = math.cos(t), math.sin(t)
    a, b = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[a, a], r[a, b], r[b, a], r[b, b] = c, -s, s, c
    return r


def _phantom(
    direction: np.ndarray,
    spacing: tuple[float, float, float],
    half: float = 60.0,
    only: str | None = None,
) -> Volume:
    """A volume centred on the LPS origin holding the marker spheres (all, or ``only`` one).

    ``direction`` columns are the i, j, k axes (not necessarily orthogonal); the grid is made
    large enough to cover a cube of side ``2 * half`` mm around the origin.
    """
    linear = direction / np.linalg.norm(direction, axis=0) * np.asarray(spacing)[::-1]
    inv = np.linalg.inv(linear)
    cube = np.array(
        [[x, y, z] for x in (-half, half) for y in (-half, half) for z in (-half, half)]
    )
    ijk = cube @ inv.T
    lo, hi = np.floor(ijk.min(axis=0)), np.ceil(ijk.max(axis=0))
    n = (hi - lo + 1).astype(int)
    origin = linear @ lo
    k, j, i = np.meshgrid(*(np.arange(m) for m in n[::-1]), indexing="ij")
    idx = np.stack([i, j, k], axis=-1).astype(float) + lo
    world = idx @ linear.T
    array = np.zeros(tuple(n[::-1]), np.int16)
    for name, (position, value) in MARKERS.items():
        if only is not None and name != only:
            continue
        array[np.linalg.norm(world - np.asarray(position), axis=-1) <= RADIUS] = value
    return Volume.from_array(array, spacing=spacing, origin=origin, direction=direction)


GEOMETRIES = {
    "axial": (np.eye(3), (3.0, 1.0, 1.5)),
    # The sample MR's frame: i posterior, j inferior, k towards the patient's right.
    "sagittal-acquired": (np.array([[0, 0, -1], [1, 0, 0], [0, -1, 0]], float), (4.0, 1.5, 1.5)),
    "coronal-acquired": (np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float), (2.5, 1.5, 1.0)),
    "flipped": (np.diag([-1.0, -1.0, 1.0]), (2.0, 1.2, 1.2)),
    "oblique": (_rotation(2, 25) @ _rotation(0, 15), (2.0, 1.5, 1.5)),
    # Uncorrected gantry tilt: the k axis leans towards posterior, not orthogonal to j.
    "tilted": (
        np.array([[1, 0, 0], [0, 1, math.sin(0.35)], [0, 0, math.cos(0.35)]]),
        (2.5, 1.5, 1.5),
    ),
}


def _centroid(image: np.ndarray, value: float) -> tuple[float, float]:
    # Weighted by the interpolated values, so the partial-volume rim counts proportionally.
    weights = np.clip(image / value, 0.0, 1.0)
    rows, cols = np.nonzero(weights > 0)
    assert rows.size > 0, f"marker {value} not found in the image"
    w = weights[rows, cols]
    return float(np.average(rows, weights=w)), float(np.average(cols, weights=w))


@pytest.mark.parametrize("name", list(GEOMETRIES))
def test_markers_land_where_the_display_conventions_say(name: str) -> None:
    direction, spacing = GEOMETRIES[name]
    vols = {marker: _phantom(direction, spacing, only=marker) for marker in MARKERS}
    expected = {  # plane -> {marker: (row sign, col sign)} relative to the image centre
        "axial": {"left": (0, +1), "anterior": (-1, 0)},
        "coronal": {"left": (0, +1), "superior": (-1, 0)},
        "sagittal": {"anterior": (0, -1), "superior": (-1, 0)},
    }
    for plane, markers in expected.items():
        for marker, (row_sign, col_sign) in markers.items():
            image, geom = reslice(vols[marker], plane, position_mm=0.0, spacing=1.0)
            h, w = image.shape
            centre = np.asarray(geom.pixel_to_world((h - 1) / 2, (w - 1) / 2))
            position, value = MARKERS[marker]
            r, c = _centroid(image, value)
            # The marker's pixel maps back to its patient position (within a voxel) ...
            world = geom.pixel_to_world(r, c)
            assert np.allclose(world, position, atol=1.0), (plane, marker, world)
            # ... 40 mm from the centre in the conventional direction of the display.
            dr, dc = (np.asarray(position) - centre) @ np.array([geom.down, geom.right]).T
            assert dr * row_sign >= 0 and dc * col_sign >= 0
            assert r - (h - 1) / 2 == pytest.approx(dr, abs=1.0)
            assert c - (w - 1) / 2 == pytest.approx(dc, abs=1.0)
            if row_sign:
                assert (r - (h - 1) / 2) * row_sign == pytest.approx(40.0, abs=1.0)
            if col_sign:
                assert (c - (w - 1) / 2) * col_sign == pytest.approx(40.0, abs=1.0)


def test_labels_and_directions_per_plane() -> None:
    vol = Volume.from_array(np.zeros((4, 5, 6), np.int16))
    want = {
        "axial": ({"left": "R", "right": "L", "top": "A", "bottom": "P"}, (1, 0, 0), (0, 1, 0)),
        "coronal": ({"left": "R", "right": "L", "top": "S", "bottom": "I"}, (1, 0, 0), (0, 0, -1)),
        "sagittal": ({"left": "A", "right": "P", "top": "S", "bottom": "I"}, (0, 1, 0), (0, 0, -1)),
    }
    for plane, (labels, right, down) in want.items():
        _, geom = reslice(vol, plane)
        assert dict(geom.labels) == labels
        assert geom.right == right and geom.down == down
        assert geom.to_dict()["labels"] == labels


def test_axial_plane_of_an_axial_volume_is_the_stored_slice_exactly() -> None:
    rng = np.random.default_rng(3)
    array = rng.integers(-1024, 3000, size=(6, 20, 24)).astype(np.int16)
    vol = Volume.from_array(array, spacing=(5.0, 0.45, 0.45), origin=(-5.0, 2.0, 700.0))
    assert np.allclose(slice_positions(vol, "axial"), 700.0 + 5.0 * np.arange(6))
    for k in range(6):
        image, geom = reslice(vol, "axial", index=k)
        assert geom.index == k and geom.pixel_spacing == pytest.approx(0.45)
        np.testing.assert_array_equal(image, array[k])
    # Flipped in-plane axes: the display order stays anatomical.
    flipped = Volume.from_array(
        array, spacing=(5.0, 0.45, 0.45), direction=np.diag([-1.0, -1.0, 1.0])
    )
    image, _ = reslice(flipped, "axial", index=2)
    np.testing.assert_array_equal(image, array[2, ::-1, ::-1])


def test_aspect_ratio_of_anisotropic_data() -> None:
    # 10 slices of 5 mm, 0.5 mm pixels: the coronal plane is 45 mm tall and 19.5 mm wide.
    vol = Volume.from_array(np.zeros((10, 30, 40), np.int16), spacing=(5.0, 0.5, 0.5))
    image, geom = reslice(vol, "coronal")
    assert geom.pixel_spacing == 0.5
    assert image.shape == (91, 40)
    image, geom = reslice(vol, "sagittal", spacing=1.5)
    assert image.shape == (31, 10)
    # A fixed output size keeps the aspect ratio: the volume is fitted in and centred.
    image, geom = reslice(vol, "coronal", size=(64, 64))
    assert image.shape == (64, 64)
    assert geom.pixel_spacing == pytest.approx(45.0 / 63)


def test_linear_interpolation_between_slices() -> None:
    array = np.zeros((2, 3, 3), np.float32)
    array[1] = 10.0
    vol = Volume.from_array(array, spacing=(4.0, 1.0, 1.0))
    image, geom = reslice(vol, "axial", position_mm=1.0)
    assert geom.index is None
    np.testing.assert_allclose(image, 2.5)
    coronal, _ = reslice(vol, "coronal", spacing=1.0)
    np.testing.assert_allclose(coronal[:, 1], [10.0, 7.5, 5.0, 2.5, 0.0])


def test_outside_is_filled_and_bad_arguments_are_refused() -> None:
    vol = _phantom(*GEOMETRIES["oblique"], half=20.0)
    image, _ = reslice(vol, "axial", position_mm=0.0, fill=-7.0)
    assert image[0, 0] == -7.0  # a corner of the bounding box lies outside the rotated grid
    with pytest.raises(ParameterError, match="'axial', 'coronal', 'sagittal'"):
        reslice(vol, "transverse")
    with pytest.raises(ParameterError, match="at most one"):
        reslice(vol, index=0, position_mm=0.0)
    with pytest.raises(ParameterError, match=r"index must be in 0\.\."):
        reslice(vol, index=10_000)
    with pytest.raises(ParameterError, match="outside the volume's extent"):
        reslice(vol, position_mm=500.0)
    with pytest.raises(ParameterError, match="spacing"):
        reslice(vol, spacing=0.0)
    with pytest.raises(ParameterError, match="size"):
        reslice(vol, size=(0, 10))


# -- window / level -------------------------------------------------------------------------


def _dicom_linear(x: Fraction, c: Fraction, w: Fraction) -> int:
    # PS3.3 C.11.2.1.2.1 with ymin = 0, ymax = 255, in exact rational arithmetic.
    if x <= c - Fraction(1, 2) - (w - 1) / 2:
        return 0
    if x > c - Fraction(1, 2) + (w - 1) / 2:
        return 255
    return round(((x - (c - Fraction(1, 2))) / (w - 1) + Fraction(1, 2)) * 255)


@pytest.mark.parametrize(
    ("center", "width"), [(40, 80), (400, 1800), (-600, 1500), (40, 400), (0, 2), (10, 1)]
)
def test_window_arithmetic_matches_the_dicom_formula_exactly(center: int, width: int) -> None:
    values = np.arange(center - width, center + width + 1, max(1, width // 200))
    values = np.concatenate([values, [center - 0.5, center + 0.25, -3024, 3071]])
    got = apply_window(values, center, width)
    assert got.dtype == np.uint8
    want = [_dicom_linear(Fraction(v), Fraction(center), Fraction(width)) for v in values.tolist()]
    assert got.tolist() == want


def test_window_hand_values() -> None:
    got = apply_window(np.array([[-1000, 0, 0.5, 40, 79, 79.5, 1000]]), 40, 80)
    # 0 is the last value at black; 40 -> (0.5 / 79 + 0.5) * 255 = 129.11; 79 -> 255 * 79/79.
    assert got.tolist() == [[0, 0, 2, 129, 255, 255, 255]]
    with pytest.raises(ParameterError, match=">= 1"):
        apply_window(np.zeros(3), 40, 0.5)


def test_window_presets_and_auto() -> None:
    vol = Volume.from_array(np.arange(1000, dtype=np.int16).reshape(10, 10, 10))
    assert resolve_window(vol, preset="brain") == (40.0, 80.0)
    assert resolve_window(vol, preset="lung") == WINDOW_PRESETS["lung"] == (-600.0, 1500.0)
    assert resolve_window(vol, preset="soft-tissue") == (40.0, 400.0)
    assert resolve_window(vol, preset="bone") == (400.0, 1800.0)
    assert resolve_window(vol, window=(10, 20), preset="bone") == (10.0, 20.0)
    # No window in the file: the 1st..99th percentile.
    c, w = resolve_window(vol, preset="auto")
    assert c == pytest.approx(499.5) and w == pytest.approx(0.98 * 999)
    # The file's own window (multi-valued: the first pair wins).
    pairs = [{"center": 40.0, "width": 80.0}, {"center": 60.0, "width": 300.0}]
    assert resolve_window(vol.with_array(vol.array, window_presets=pairs)) == (40.0, 80.0)
    other = vol.with_array(vol.array, WindowCenter="50\\70", WindowWidth=[350, 400])
    assert resolve_window(other) == (50.0, 350.0)
    with pytest.raises(ParameterError, match="'brain', 'bone', 'lung', 'soft-tissue', 'auto'"):
        resolve_window(vol, preset="liver")


# -- 16-bit output and letters ------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["png", "tiff"])
def test_raw16_round_trip_is_exact(tmp_path: Path, fmt: str) -> None:
    rng = np.random.default_rng(0)
    hu = rng.integers(-3024, 3072, size=(33, 47)).astype(np.float32)
    stored = to_raw16(hu, offset=RAW16_OFFSET)
    assert stored.dtype == np.uint16 and int(stored.min()) >= 32768 - 3024
    path = save_slice(stored, tmp_path / f"ct.{fmt}", offset=RAW16_OFFSET)
    np.testing.assert_array_equal(read_raw16(path), hu)
    mr = rng.integers(0, 65536, size=(8, 9)).astype(np.float64)
    path = save_slice(to_raw16(mr, offset=0), tmp_path / f"mr.{fmt}")
    np.testing.assert_array_equal(read_raw16(path), mr)
    with pytest.raises(ParameterError, match="'png' or 'tiff'"):
        save_slice(stored, tmp_path / "x.jpg")


def test_export_raw16_gives_back_the_voxel_values(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    array = rng.integers(-1024, 2000, size=(3, 16, 12)).astype(np.int16)
    vol = Volume.from_array(array, spacing=(2.0, 0.8, 0.8))
    files = export_slices(vol, tmp_path, planes="axial", raw16=True, format="tiff")
    assert [f.name for f in files] == ["axial_0000.tiff", "axial_0001.tiff", "axial_0002.tiff"]
    for k, f in enumerate(files):
        np.testing.assert_array_equal(read_raw16(f), array[k])
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind


def test_letters_are_burned_at_the_edges() -> None:
    image = np.full((120, 160), 128, np.uint8)
    labels = {"left": "R", "right": "L", "top": "A", "bottom": "P"}
    out = burn_letters(image, labels, scale=2)
    assert out.shape == image.shape and image[0, 0] == 128
    ink = np.argwhere(out == 255)
    # Ink in four clusters: at the middle of each edge, nowhere else.
    near_edges = (ink[:, 0] < 20) | (ink[:, 0] > 100) | (ink[:, 1] < 20) | (ink[:, 1] > 140)
    assert near_edges.all()
    # The letter "L" on the right edge: a vertical bar and a foot, 5x7 cells of 2x2 pixels.
    glyph = out[60 - 7 : 60 + 7, 160 - 5 - 10 : 160 - 5] == 255
    assert glyph[:, :2].all() and glyph[-2:, :].all() and not glyph[:-2, 2:].any()
    rgb = burn_letters(np.zeros((50, 50, 3), np.uint8), {"top": "S"})
    assert (rgb == 255).any() and np.all(rgb[..., 0] == rgb[..., 2])
    with pytest.raises(ParameterError, match="L R A P S I"):
        burn_letters(image, {"top": "X"})


def test_export_every_size_and_letters(tmp_path: Path) -> None:
    vol = _phantom(*GEOMETRIES["axial"], half=20.0)
    files = export_slices(vol, tmp_path, planes="all", every=5, size=(64, 48), letters=True,
                          preset="brain", format="jpg")  # fmt: skip
    counts = {p: len(slice_positions(vol, p)) for p in ("axial", "coronal", "sagittal")}
    assert len(files) == sum(math.ceil(n / 5) for n in counts.values())
    with Image.open(files[0]) as im:
        assert im.size == (64, 48) and im.mode == "L"
    with pytest.raises(ParameterError, match="every"):
        export_slices(vol, tmp_path, every=0)
    with pytest.raises(ParameterError, match="plane"):
        export_slices(vol, tmp_path, planes=["axial", "oblique"])


# -- real data --------------------------------------------------------------------------------


def _dicom_frames(folder: Path) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(pixels with rescale, IOP, IPP) of every file, read with pydicom as the reference."""
    import pydicom

    out = []
    for f in sorted(folder.iterdir()):
        ds = pydicom.dcmread(f)
        pixels = ds.pixel_array * float(ds.get("RescaleSlope", 1)) + float(
            ds.get("RescaleIntercept", 0)
        )
        out.append(
            (
                pixels,
                np.array(ds.ImageOrientationPatient, float),
                np.array(ds.ImagePositionPatient, float),
            )
        )
    return out


def test_ct_axial_planes_are_the_stored_frames(sample_ct_dir: Path) -> None:
    vol = shearcast.load(sample_ct_dir)
    frames = _dicom_frames(sample_ct_dir)
    # IOP (1,0,0 / 0,1,0): stored rows run anterior -> posterior, columns right -> left, which
    # is the radiological axial display; every stored frame must come out unchanged.
    for pixels, iop, ipp in frames[::9]:
        assert np.allclose(iop, [1, 0, 0, 0, 1, 0])
        image, geom = reslice(vol, "axial", position_mm=ipp[2])
        np.testing.assert_array_equal(image, pixels)
        assert np.allclose(geom.origin, ipp)


def test_ct_head_top_is_at_the_top_and_table_at_the_bottom(sample_ct_dir: Path) -> None:
    vol = shearcast.load(sample_ct_dir)
    for plane in ("coronal", "sagittal"):
        image, geom = reslice(vol, plane)
        bone_rows = np.flatnonzero((image > 300).any(axis=1))
        h = image.shape[0]
        # The skull vault reaches the top of the 135 mm stack; its base spans the bottom.
        assert bone_rows[0] < 0.1 * h and bone_rows[-1] > 0.9 * h
        assert geom.labels["top"] == "S"
    axial, _ = reslice(vol, "axial")
    # The patient table (supine) lies behind the head: its curve is the posterior-most dense row.
    dense_rows = np.flatnonzero((axial > -300).any(axis=1))
    assert dense_rows[-1] > 0.8 * axial.shape[0]
    assert dense_rows[0] > 0.03 * axial.shape[0]


def test_mr_sagittal_planes_are_the_stored_frames(sample_mr_dir: Path) -> None:
    vol = shearcast.load(sample_mr_dir)
    frames = _dicom_frames(sample_mr_dir)
    # IOP (0,1,0 / 0,0,-1): columns run anterior -> posterior and rows superior -> inferior,
    # the radiological sagittal display (face on the left, vertex at the top).
    for pixels, iop, ipp in frames[::8]:
        assert np.allclose(iop, [0, 1, 0, 0, 0, -1])
        image, geom = reslice(vol, "sagittal", position_mm=ipp[0])
        np.testing.assert_array_equal(image, pixels)
        assert np.allclose(geom.origin, ipp)


def test_mr_head_top_and_face(sample_mr_dir: Path) -> None:
    vol = shearcast.load(sample_mr_dir)
    coronal, geom = reslice(vol, "coronal")
    assert geom.pixel_spacing == pytest.approx(1.015625)
    threshold = np.percentile(vol.array, 75)
    rows = np.flatnonzero((coronal > threshold).sum(axis=1) > 5)
    # Air above the vertex, the head below it down to the neck at the bottom edge.
    assert 0 < rows[0] < 0.25 * coronal.shape[0] and rows[-1] > 0.9 * coronal.shape[0]
    sagittal, _ = reslice(vol, "sagittal")
    upper = sagittal[: sagittal.shape[0] // 2] > threshold
    cols = np.flatnonzero(upper.sum(axis=0) > 5)
    # The head is not centred front to back: the forehead is nearer the (anterior) left edge.
    assert cols[0] < sagittal.shape[1] - 1 - cols[-1] + 40


# -- command line --------------------------------------------------------------------------------


def test_cli_slices_ct(
    tmp_path: Path, sample_ct_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main(["slices", str(sample_ct_dir), "-o", str(out), "--plane", "all", "--every", "12",
                 "--preset", "bone", "--size", "96x64", "--letters"]) == 0  # fmt: skip
    names = sorted(p.name for p in out.iterdir())
    assert (
        "axial_0000.png" in names and "coronal_0000.png" in names and "sagittal_0504.png" in names
    )
    with Image.open(out / "coronal_0000.png") as im:
        assert im.size == (96, 64)
    assert "wrote" in capsys.readouterr().out


def test_cli_slices_raw16_and_errors(
    tmp_path: Path, sample_mr_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "raw"
    assert main(["slices", str(sample_mr_dir), "-o", str(out), "--plane", "sagittal",
                 "--raw16", "--format", "tiff", "--every", "34"]) == 0  # fmt: skip
    vol = shearcast.load(sample_mr_dir)
    np.testing.assert_array_equal(
        read_raw16(out / "sagittal_0000.tiff"), reslice(vol, "sagittal", index=0)[0]
    )
    assert main(["slices", str(sample_mr_dir), "-o", str(out), "--raw16", "--format", "jpg"]) == 1
    assert "png or tiff" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["slices", str(sample_mr_dir), "-o", str(out), "--window", "40"])
    with pytest.raises(SystemExit):
        main(
            ["slices", str(sample_mr_dir), "-o", str(out), "--window", "40,80", "--preset", "bone"]
        )
