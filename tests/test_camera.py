# SPDX-License-Identifier: BSD-3-Clause
"""Camera: the LPS orbit convention, zoom fit, pan, perspective, ViewSpec and validation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from shearcast import Camera, ParameterError, Volume, _native
from shearcast.camera import STANDARD_VIEWS, validate_size

VOL = Volume.from_array(
    np.zeros((20, 30, 40), np.int16), spacing=(2.0, 1.0, 0.5), origin=(5, -3, 7)
)


def test_anterior_axes_follow_the_documented_convention() -> None:
    rot = Camera().rotation
    np.testing.assert_allclose(rot[0], [1, 0, 0], atol=1e-12)  # image right = patient left
    np.testing.assert_allclose(rot[1], [0, 0, -1], atol=1e-12)  # image down = inferior
    np.testing.assert_allclose(rot[2], [0, 1, 0], atol=1e-12)  # looking posterior


@pytest.mark.parametrize(
    ("name", "direction", "right", "up"),
    [
        ("anterior", (0, 1, 0), (1, 0, 0), (0, 0, 1)),
        ("posterior", (0, -1, 0), (-1, 0, 0), (0, 0, 1)),
        ("left", (-1, 0, 0), (0, 1, 0), (0, 0, 1)),
        ("right", (1, 0, 0), (0, -1, 0), (0, 0, 1)),
        ("superior", (0, 0, -1), (1, 0, 0), (0, 1, 0)),
        ("inferior", (0, 0, 1), (1, 0, 0), (0, -1, 0)),
    ],
)
def test_standard_views(
    name: str, direction: tuple[int, ...], right: tuple[int, ...], up: tuple[int, ...]
) -> None:
    cam = Camera.standard(name)
    np.testing.assert_allclose(cam.view_direction, direction, atol=1e-12)
    np.testing.assert_allclose(cam.right, right, atol=1e-12)
    np.testing.assert_allclose(cam.up, up, atol=1e-12)
    assert set(STANDARD_VIEWS) == {"anterior", "posterior", "left", "right", "superior", "inferior"}


@pytest.mark.parametrize("az", [-170.0, -45.0, 0.0, 33.0, 90.0, 180.0])
@pytest.mark.parametrize("el", [-90.0, -30.0, 0.0, 60.0, 90.0])
@pytest.mark.parametrize("roll", [0.0, 25.0])
def test_rotation_is_proper_and_orthonormal(az: float, el: float, roll: float) -> None:
    rot = Camera(azimuth=az, elevation=el, roll=roll).rotation
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)


def test_roll_turns_the_picture_counter_clockwise() -> None:
    # The superior direction points up the image at roll 0 and to the image's left at roll 90.
    cam = Camera(roll=90.0)
    eye = cam.rotation @ np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(eye, [-1.0, 0.0, 0.0], atol=1e-12)


def test_orbit_wraps_azimuth_and_clamps_elevation() -> None:
    cam = Camera(azimuth=170.0, elevation=80.0).orbit(20.0, 30.0)
    assert cam.azimuth == pytest.approx(-170.0) and cam.elevation == 90.0
    assert Camera().orbit(-190.0).azimuth == pytest.approx(170.0)
    assert Camera(zoom=2.0).zoomed(1.5).zoom == 3.0
    assert Camera().panned(0.1, -0.2).pan == (0.1, -0.2)


def test_view_matrix_centres_the_volume_and_is_rigid() -> None:
    cam = Camera(azimuth=40.0, elevation=-20.0, roll=10.0)
    m = cam.view_matrix(VOL)
    centre = m @ np.append(VOL.center, 1.0)
    np.testing.assert_allclose(centre[:3], [0.0, 0.0, cam.distance(VOL)], atol=1e-9)
    np.testing.assert_allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-12)
    spec = cam.view_spec(VOL, (64, 48))
    np.testing.assert_allclose(spec.index_to_eye, m @ VOL.affine)
    np.testing.assert_allclose(
        cam.eye_position(VOL), VOL.center - cam.distance(VOL) * cam.view_direction
    )


def _project(
    cam: Camera, size: tuple[int, int], points: np.ndarray, volume: Volume = VOL
) -> np.ndarray:
    """Pixel coordinates (x, y), continuous, of LPS points under the camera's ViewSpec."""
    spec = cam.view_spec(volume, size)
    w, h = size
    world_to_eye = spec.index_to_eye @ np.linalg.inv(volume.affine)
    eye = points @ world_to_eye[:3, :3].T + world_to_eye[:3, 3]
    if spec.projection == "parallel":
        xy = eye[:, :2] / spec.pixel_size
    else:
        xy = eye[:, :2] / eye[:, 2:3] * spec.focal
    return xy + np.array([w / 2.0, h / 2.0])


def _random_cameras(seed: int, count: int, projection: str) -> list[Camera]:
    """``count`` cameras at random azimuths, elevations and rolls."""
    rng = np.random.default_rng(seed)
    return [
        Camera(
            azimuth=rng.uniform(-180, 180),
            elevation=rng.uniform(-90, 90),
            roll=rng.uniform(0, 360),
            projection=projection,  # type: ignore[arg-type]
        )
        for _ in range(count)
    ]


@pytest.mark.parametrize("projection", ["parallel", "perspective"])
def test_zoom_one_fits_the_bounding_sphere_for_any_rotation(projection: str) -> None:
    _, radius = Camera.bounding_sphere(VOL)
    assert radius == pytest.approx(np.max(np.linalg.norm(VOL.corners - VOL.center, axis=1)))
    for cam in _random_cameras(1, 20, projection):
        px = _project(cam, (80, 50), VOL.corners)
        assert px[:, 1].min() >= -1e-6 and px[:, 1].max() <= 50 + 1e-6
        assert px[:, 0].min() >= 15 - 1e-6 and px[:, 0].max() <= 65 + 1e-6


def _rendered_box_corners(volume: Volume) -> np.ndarray:
    """LPS corners of the box the renderers draw (an axis of one voxel is [-0.5, 0.5])."""
    nz, ny, nx = volume.shape
    ranges = [(0.0, n - 1.0) if n > 1 else (-0.5, 0.5) for n in (nx, ny, nz)]
    idx = [[i, j, k] for k in ranges[2] for j in ranges[1] for i in ranges[0]]
    return volume.index_to_world(np.array(idx, float))


THIN = [
    Volume.from_array(np.zeros((1, 1, 1), np.int16), spacing=(3.0, 1.0, 1.0)),
    Volume.from_array(np.zeros((1, 30, 40), np.int16), spacing=(2.0, 1.0, 0.5), origin=(5, -3, 7)),
    Volume.from_array(np.zeros((20, 1, 40), np.int16), spacing=(2.0, 4.0, 0.5)),
    Volume.from_array(np.zeros((20, 30, 1), np.int16), spacing=(0.5, 1.0, 6.0)),
]


def test_bounding_sphere_of_a_single_voxel_is_its_slab() -> None:
    # One voxel of spacing (3, 1, 1): a 1 x 1 x 3 mm box, half-diagonal sqrt(11) / 2 mm.
    centre, radius = Camera.bounding_sphere(THIN[0])
    assert radius == pytest.approx(0.5 * math.sqrt(3.0**2 + 1.0 + 1.0))
    np.testing.assert_allclose(centre, THIN[0].center, atol=1e-12)


@pytest.mark.parametrize("vol", THIN, ids=["voxel", "slice-k", "slice-j", "slice-i"])
def test_bounding_sphere_holds_the_rendered_box_of_thin_volumes(vol: Volume) -> None:
    corners = _rendered_box_corners(vol)
    centre, radius = Camera.bounding_sphere(vol)
    np.testing.assert_allclose(centre, corners.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(centre, vol.center, atol=1e-12)  # the slab is centred
    assert radius == pytest.approx(np.max(np.linalg.norm(corners - centre, axis=1)))
    # Zoom 1 fits the whole slab for every rotation.
    for projection in ("parallel", "perspective"):
        for cam in _random_cameras(2, 10, projection):
            px = _project(cam, (40, 40), corners, vol)
            assert px.min() >= -1e-6 and px.max() <= 40 + 1e-6


def test_bounding_sphere_of_thick_volumes_is_the_corner_sphere() -> None:
    # Between voxel centres, exactly as before the slab rule (same corners, same order).
    centre, radius = Camera.bounding_sphere(VOL)
    corners = VOL.corners
    assert radius == float(np.max(np.linalg.norm(corners - corners.mean(axis=0), axis=1)))
    np.testing.assert_array_equal(centre, corners.mean(axis=0))


def test_view_spec_to_native_carries_every_field() -> None:
    for cam in (Camera(azimuth=30.0, zoom=1.3), Camera(projection="perspective", fov=50.0)):
        spec = cam.view_spec(VOL, (64, 48))
        native = spec.to_native()
        assert native.projection == spec.projection
        np.testing.assert_array_equal(native.index_to_eye, spec.index_to_eye)
        assert (native.pixel_size, native.focal) == (spec.pixel_size, spec.focal)
        assert (native.width, native.height) == (64, 48)
        assert spec.to_native() is native  # read-only matrix: built once
        assert not spec.index_to_eye.flags.writeable


def test_view_spec_native_rows_follow_the_matrix() -> None:
    # The per-frame path hands the matrix to the core as 12 floats: a spec made from another
    # one with a different matrix must not reuse them.
    spec = Camera(azimuth=30.0).view_spec(VOL, (64, 48))
    other = np.eye(4)
    other[:3, 3] = (1.0, 2.0, 3.0)
    moved = dataclasses.replace(spec, index_to_eye=other)
    np.testing.assert_array_equal(moved.to_native().index_to_eye, other)
    rows = tuple(float(x) for x in spec.index_to_eye[:3].ravel())
    native = _native.ViewSpec.from_rows("parallel", rows, 1.0, 1.0, 8, 8)
    np.testing.assert_array_equal(native.index_to_eye, spec.index_to_eye)
    with pytest.raises(ParameterError, match="finite"):
        _native.ViewSpec.from_rows("parallel", (math.nan, *rows[1:]), 1.0, 1.0, 8, 8)
    with pytest.raises(ParameterError, match="projection"):
        _native.ViewSpec.from_rows("fisheye", rows, 1.0, 1.0, 8, 8)


def test_parallel_zoom_one_touches_the_shorter_side() -> None:
    _, radius = Camera.bounding_sphere(VOL)
    spec = Camera().view_spec(VOL, (100, 60))
    assert spec.pixel_size * 60 == pytest.approx(2 * radius)
    assert Camera(zoom=2.0).view_spec(VOL, (100, 60)).pixel_size == pytest.approx(
        spec.pixel_size / 2
    )


def test_perspective_focal_and_distance() -> None:
    cam = Camera(projection="perspective", fov=40.0, zoom=1.5)
    spec = cam.view_spec(VOL, (90, 120))
    assert spec.focal == pytest.approx(1.5 * 90 / (2 * math.tan(math.radians(20.0))))
    _, radius = Camera.bounding_sphere(VOL)
    assert cam.distance(VOL) == pytest.approx(radius / math.sin(math.radians(20.0)))


@pytest.mark.parametrize("projection", ["parallel", "perspective"])
def test_pan_moves_the_centre_by_fractions_of_the_shorter_side(projection: str) -> None:
    size = (120, 80)
    cam = Camera(pan=(0.25, -0.1), zoom=1.7, azimuth=20.0, projection=projection)  # type: ignore[arg-type]
    px = _project(cam, size, VOL.center[None, :])[0]
    np.testing.assert_allclose(px, [60 + 0.25 * 80, 40 - 0.1 * 80], atol=1e-9)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"azimuth": math.nan},
        {"elevation": 91.0},
        {"roll": math.inf},
        {"zoom": 0.0},
        {"zoom": -1.0},
        {"pan": (0.0,)},
        {"pan": (0.0, math.nan)},
        {"projection": "fisheye"},
        {"fov": 0.0},
        {"fov": 180.0},
    ],
)
def test_invalid_camera_raises(kwargs: dict[str, object]) -> None:
    with pytest.raises(ParameterError):
        Camera(**kwargs)  # type: ignore[arg-type]


def test_unknown_standard_view_lists_valid_ones() -> None:
    with pytest.raises(ParameterError, match="anterior, posterior"):
        Camera.standard("front")


@pytest.mark.parametrize(
    "size", [(0, 10), (10, -1), (20000, 10), (10.5, 10), (10,), "64x64", (16384, 16384)]
)
def test_invalid_sizes_raise(size: object) -> None:
    with pytest.raises(ParameterError):
        validate_size(size)


def test_pixel_rays_match_the_core_convention() -> None:
    spec = Camera().view_spec(VOL, (4, 2))
    origins, dirs = spec.pixel_rays()
    np.testing.assert_allclose(origins[0, 0], [-1.5 * spec.pixel_size, -0.5 * spec.pixel_size, 0])
    np.testing.assert_allclose(dirs[..., 2], 1.0)
    pspec = Camera(projection="perspective").view_spec(VOL, (4, 2))
    _, pd = pspec.pixel_rays()
    expected = np.array([-1.5, -0.5, pspec.focal])
    np.testing.assert_allclose(pd[0, 0], expected / np.linalg.norm(expected))
