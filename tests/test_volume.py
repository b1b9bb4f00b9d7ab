# SPDX-License-Identifier: BSD-3-Clause
"""The Volume model: construction, derived geometry and validation."""

from __future__ import annotations

import numpy as np
import pytest

from shearcast import Volume, VolumeError


def rotation_z(deg: float) -> np.ndarray:
    t = np.deg2rad(deg)
    return np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1.0]])


def test_from_array_builds_affine_from_spacing_origin_direction() -> None:
    arr = np.zeros((4, 5, 6), np.int16)
    d = rotation_z(30)
    v = Volume.from_array(arr, spacing=(3.0, 2.0, 0.5), origin=(10, -20, 30), direction=d)
    # Columns of the linear part are the i, j, k step vectors: dx along d[:,0], ...
    np.testing.assert_allclose(v.affine[:3, 0], 0.5 * d[:, 0])
    np.testing.assert_allclose(v.affine[:3, 1], 2.0 * d[:, 1])
    np.testing.assert_allclose(v.affine[:3, 2], 3.0 * d[:, 2])
    np.testing.assert_allclose(v.affine[:3, 3], (10, -20, 30))
    assert v.spacing == pytest.approx((3.0, 2.0, 0.5))
    assert v.origin == pytest.approx((10, -20, 30))
    np.testing.assert_allclose(v.direction, d, atol=1e-12)
    assert v.shape == (4, 5, 6)
    assert not v.is_sheared


def test_index_world_round_trip_and_corners() -> None:
    v = Volume.from_array(np.zeros((3, 4, 5), np.float32), spacing=(2, 1, 1), origin=(1, 2, 3))
    ijk = np.array([[4, 3, 2], [0, 0, 0]], float)
    xyz = v.index_to_world(ijk)
    np.testing.assert_allclose(xyz[0], (1 + 4, 2 + 3, 3 + 4))
    np.testing.assert_allclose(v.world_to_index(xyz), ijk, atol=1e-12)
    corners = v.corners
    assert corners.shape == (8, 3)
    np.testing.assert_allclose(corners.min(axis=0), (1, 2, 3))
    np.testing.assert_allclose(corners.max(axis=0), (5, 5, 7))
    np.testing.assert_allclose(v.center, (3, 3.5, 5))


def test_sheared_affine_is_valid_and_reported() -> None:
    affine = np.eye(4)
    affine[:3, 2] = (0.0, 0.8, 2.4)  # k step tilted in y: an uncorrected gantry tilt
    v = Volume(array=np.zeros((2, 2, 2), np.int16), affine=affine)
    assert v.is_sheared
    assert v.spacing[0] == pytest.approx(np.hypot(0.8, 2.4))


def test_array_is_read_only_view_and_callers_array_untouched() -> None:
    arr = np.ones((2, 2, 2), np.int16)
    v = Volume.from_array(arr)
    assert not v.array.flags.writeable
    assert arr.flags.writeable
    with pytest.raises(ValueError):
        v.array[0, 0, 0] = 3


def test_meta_is_immutable_and_with_array_keeps_geometry() -> None:
    v = Volume.from_array(np.zeros((2, 3, 4), np.int16), spacing=(5, 1, 1), meta={"a": 1})
    with pytest.raises(TypeError):
        v.meta["b"] = 2  # type: ignore[index]
    w = v.with_array(np.ones((2, 3, 4), np.float32), note="smoothed")
    np.testing.assert_array_equal(w.affine, v.affine)
    assert w.meta == {"a": 1, "note": "smoothed"}
    with pytest.raises(VolumeError, match="shape"):
        v.with_array(np.zeros((2, 3, 5)))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"array": np.zeros((2, 2))}, "3D"),
        ({"array": np.zeros((0, 2, 2))}, "empty"),
        ({"array": np.zeros((2, 2, 2), complex)}, "dtype"),
        ({"array": np.zeros((2, 2, 2), bool)}, "dtype"),
        ({"array": [[[1]]]}, "numpy"),
        ({"affine": np.eye(3)}, r"\(4, 4\)"),
        ({"affine": np.full((4, 4), np.nan)}, "finite"),
        ({"affine": np.diag([1.0, 1.0, 0.0, 1.0])}, "invertible"),
    ],
)
def test_invalid_volumes_raise_volume_error(kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = {"array": np.zeros((2, 2, 2), np.int16), "affine": np.eye(4)}
    args.update(kwargs)
    with pytest.raises(VolumeError, match=match):
        Volume(**args)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"spacing": (1.0, 0.0, 1.0)},
        {"spacing": (1.0, float("nan"), 1.0)},
        {"spacing": (1.0, 1.0)},
        {"origin": (0.0, float("inf"), 0.0)},
        {"direction": np.zeros((3, 3))},
    ],
)
def test_from_array_validates_geometry(kwargs: dict[str, object]) -> None:
    with pytest.raises(VolumeError):
        Volume.from_array(np.zeros((2, 2, 2)), **kwargs)  # type: ignore[arg-type]


def test_volume_error_is_a_value_error() -> None:
    with pytest.raises(ValueError):
        Volume.from_array(np.zeros((2, 2)))


def test_repr_names_shape_spacing_and_modality() -> None:
    v = Volume.from_array(np.zeros((2, 3, 4), np.int16), spacing=(5, 0.5, 0.5), modality="CT")
    text = repr(v)
    assert "(2, 3, 4)" in text and "'CT'" in text and "5" in text


def test_render_box_is_between_voxel_centres_and_one_voxel_thick_on_thin_axes() -> None:
    v = Volume.from_array(np.zeros((1, 4, 6), np.int16))
    lower, upper = v.render_box
    np.testing.assert_array_equal(lower, (0.0, 0.0, -0.5))  # (i, j, k)
    np.testing.assert_array_equal(upper, (5.0, 3.0, 0.5))
    corners = v.render_box_corners
    assert corners.shape == (8, 3)
    np.testing.assert_array_equal(corners.min(axis=0), lower)
    np.testing.assert_array_equal(corners.max(axis=0), upper)
