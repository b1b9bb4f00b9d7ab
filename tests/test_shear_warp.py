# SPDX-License-Identifier: BSD-3-Clause
"""The shear-warp renderer against independent references: the ray caster over a sweep of
view directions (all three principal axes, the 45-degree boundaries between them and views
from behind), no jump at principal-axis switches, the analytic transmittance of oblique slabs,
the run-length encoding's exact round trip, thread determinism and typed errors."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

import shearcast
from shearcast import Camera, ParameterError, Renderer, TransferFunction, Volume
from shearcast.render import compose

OUT = Path(__file__).resolve().parents[1] / "build" / "test-output" / "shear_warp"


def _phantom() -> Volume:
    """A soft ellipsoid with a denser bar and a small cube, non-cubic, anisotropic spacing."""
    nz, ny, nx = 44, 52, 60
    z, y, x = np.mgrid[0:nz, 0:ny, 0:nx].astype(np.float64)
    r = np.sqrt(((x - 29.5) / 26) ** 2 + ((y - 25.5) / 22) ** 2 + ((z - 21.5) / 19) ** 2)
    q = np.clip(1.0 - r, 0.0, None) * 900.0
    q += 500.0 * ((np.abs(x - 38) < 3) & (np.abs(y - 25) < 12) & (r < 0.9))
    q += 700.0 * ((np.abs(x - 18) < 4) & (np.abs(y - 16) < 4) & (np.abs(z - 30) < 4))
    return Volume.from_array(q.astype(np.int16), spacing=(1.2, 1.0, 0.9))


def _tilted(volume: Volume) -> Volume:
    """The same data with an uncorrected gantry tilt (a shear of z into y) and a direction."""
    aff = np.array(volume.affine)
    aff[1, 2] = 0.35 * aff[2, 2]
    c, s = math.cos(0.3), math.sin(0.3)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    aff[:3, :3] = rot @ aff[:3, :3]
    return Volume(volume.array, aff)


TF = TransferFunction(
    opacity=[(150.0, 0.0), (500.0, 0.25), (1400.0, 0.6)],
    color=[(150.0, (0.9, 0.5, 0.3)), (800.0, (1.0, 0.9, 0.8)), (1400.0, (0.6, 0.7, 1.0))],
)
MIP_TF = TransferFunction(
    opacity=[(100.0, 0.0), (1400.0, 1.0)],
    color=[(100.0, (1.0, 1.0, 1.0)), (1400.0, (1.0, 1.0, 1.0))],
)
SIZE = (80, 80)


def _index_direction_view(volume: Volume, d_index: np.ndarray) -> tuple[float, float]:
    """Camera (azimuth, elevation) whose view direction is index-space direction d_index."""
    d = np.asarray(volume.affine)[:3, :3] @ d_index
    d = d / np.linalg.norm(d)
    # Camera view direction: (sin az cos el, cos az cos el, -sin el) in LPS (azimuth 0 looks
    # along +y, elevation raises the camera towards superior so it looks down).
    el = -math.degrees(math.asin(max(-1.0, min(1.0, d[2]))))
    az = math.degrees(math.atan2(d[0], d[1]))
    return az, el


def _sweep(volume: Volume) -> list[tuple[float, float]]:
    """>= 50 views: along each index axis both ways, on the 45-degree boundaries between
    principal axes (in index space), the triple corners, and a spiral of directions."""
    views: list[tuple[float, float]] = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            d = np.zeros(3)
            d[axis] = sign
            views.append(_index_direction_view(volume, d))
    for a, b in ((0, 1), (0, 2), (1, 2)):
        for sa in (1.0, -1.0):
            for sb in (1.0, -1.0):
                d = np.zeros(3)
                d[a], d[b] = sa, sb
                views.append(_index_direction_view(volume, d))
    for sx in (1.0, -1.0):
        for sy in (1.0, -1.0):
            views.append(_index_direction_view(volume, np.array([sx, sy, 1.0])))
    n = 30
    for k in range(n):
        el = math.degrees(math.asin(1.0 - 2.0 * (k + 0.5) / n))
        views.append(((k * 137.508) % 360.0 - 180.0, el))
    return [(az, max(-90.0, min(90.0, el))) for az, el in views]


def _camera(az: float, el: float, projection: str) -> Camera:
    return Camera(azimuth=az, elevation=el, projection=projection, fov=30.0)


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return 99.0 if mse == 0.0 else 10.0 * math.log10(1.0 / mse)


def _dump(name: str, a: np.ndarray, b: np.ndarray) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    np.save(OUT / f"{name}_shear_warp.npy", a)
    np.save(OUT / f"{name}_ray_cast.npy", b)
    np.save(OUT / f"{name}_diff.npy", a - b)


@pytest.fixture(scope="module")
def phantom() -> Volume:
    return _phantom()


@pytest.mark.parametrize("projection", ["parallel", "perspective"])
@pytest.mark.parametrize("mode", ["composite", "mip"])
@pytest.mark.parametrize("tilted", [False, True])
def test_agrees_with_ray_caster(phantom: Volume, mode: str, projection: str, tilted: bool) -> None:
    volume = _tilted(phantom) if tilted else phantom
    tf = TF if mode == "composite" else MIP_TF
    views = _sweep(volume)
    if tilted:
        views = views[::4]
    else:
        assert len(views) >= 50
    sw = Renderer(volume, tf, algorithm="shear-warp")
    rc = Renderer(volume, tf, algorithm="ray-cast")
    axes = set()
    worst = (99.0, (0.0, 0.0))
    for az, el in views:
        cam = _camera(az, el, projection)
        a = sw.render_float(cam, size=SIZE, mode=mode, step=0.25)
        b = rc.render_float(cam, size=SIZE, mode=mode, step=0.25)
        view = cam.view_spec(volume, SIZE).to_native()
        axes.add(sw.backend._native.factorization(view)["axis"])  # type: ignore[attr-defined]
        p = _psnr(a, b)
        if p < worst[0]:
            worst = (p, (az, el))
            worst_images = (a, b)
    print(
        f"\n{mode} {projection} tilted={tilted}: worst PSNR {worst[0]:.1f} dB at "
        f"azimuth {worst[1][0]:.1f}, elevation {worst[1][1]:.1f} over {len(views)} views"
    )
    if not tilted:
        assert axes == {0, 1, 2}
    if worst[0] < 30.0:
        _dump(f"{mode}_{projection}_{tilted}", *worst_images)
    assert worst[0] >= 30.0


def test_no_jump_at_principal_axis_switch(phantom: Volume) -> None:
    sw = Renderer(phantom, TF, algorithm="shear-warp")
    az_b, el_b = _index_direction_view(phantom, np.array([1.0, 1.0, 0.0]))

    def image(az: float) -> tuple[np.ndarray, int]:
        cam = _camera(az, el_b, "parallel")
        view = cam.view_spec(phantom, SIZE).to_native()
        axis = sw.backend._native.factorization(view)["axis"]  # type: ignore[attr-defined]
        return sw.render_float(cam, size=SIZE), axis

    (left, axis_l), (right, axis_r) = image(az_b - 0.5), image(az_b + 0.5)
    assert axis_l != axis_r  # the pair straddles the switch
    across = float(np.sqrt(np.mean((left - right) ** 2)))
    within = []
    for az in (az_b - 20.0, az_b - 10.0, az_b + 10.0, az_b + 20.0):
        (x, ax), (y, ay) = image(az - 0.5), image(az + 0.5)
        assert ax == ay
        within.append(float(np.sqrt(np.mean((x - y) ** 2))))
    print(f"\nRMS difference 1 degree apart: across the switch {across:.4f}, elsewhere {within}")
    assert across <= 1.5 * max(within) + 1e-3


@pytest.mark.parametrize("tilt_deg", [0.0, 20.0, 40.0])
def test_oblique_slab_transmittance(tilt_deg: float) -> None:
    # A slab of 6 voxel layers along z, 2 mm apart (reference length = 0.8 mm, the smallest
    # spacing), alpha 0.1 per reference length: seen at angle t from its normal every slice is
    # one sample, 2 / cos t mm apart, so the alpha is 1 - 0.9^(6 * 2 / (0.8 cos t)).
    q = np.zeros((20, 40, 40), np.int16)
    q[7:13] = 100
    vol = Volume.from_array(q, spacing=(2.0, 0.8, 0.8))
    tf = TransferFunction(opacity=[(0.0, 0.0), (100.0, 0.1)], color=[(0.0, (1.0, 1.0, 1.0))])
    sw = Renderer(vol, tf, algorithm="shear-warp")
    # Elevation -90 + t looks down the z axis tilted by t towards +y.
    cam = Camera(elevation=-90.0 + tilt_deg)
    img = sw.render_float(cam, size=(33, 33), shading=False, max_ray_opacity=1.0)
    alpha = float(img[16, 16, 3])
    expected = 1.0 - 0.9 ** (6 * 2.0 / (0.8 * math.cos(math.radians(tilt_deg))))
    print(f"\ntilt {tilt_deg}: alpha {alpha:.5f}, analytic {expected:.5f}")
    assert alpha == pytest.approx(expected, abs=3e-3)


SLAB_TF = TransferFunction(opacity=[(0.0, 0.0), (100.0, 0.1)], color=[(0.0, (1.0, 1.0, 1.0))])


def _face_slab(n: int) -> Volume:
    """A uniform slab filling the whole volume: n slices 2 mm apart (n = 1: one slice, a slab
    one voxel thick), 0.8 mm in-plane, alpha 0.1 per reference length (0.8 mm)."""
    return Volume.from_array(np.full((n, 48, 48), 100, np.int16), spacing=(2.0, 0.8, 0.8))


def _slab_alpha(
    volume: Volume, cam: Camera, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Analytic alpha per pixel of a uniform volume (1 - 0.9^(path / 0.8 mm) through the box
    between voxel centres, [-0.5, 0.5] along a one-voxel axis) and the mask of pixels whose
    ray enters and leaves through the two z faces at least 2 voxels inside the side faces
    (the warp blends neighbouring intermediate pixels)."""
    view = cam.view_spec(volume, size).to_native()
    eye_to_index = np.linalg.inv(np.asarray(view.index_to_eye))
    n = np.array(volume.shape[::-1], dtype=np.float64)
    lo = np.where(n > 1, 0.0, -0.5)
    hi = np.where(n > 1, n - 1.0, 0.5)
    w, h = size
    py, px = np.mgrid[0:h, 0:w].astype(np.float64)
    if view.projection == "parallel":
        ex, ey = (px + 0.5 - w / 2) * view.pixel_size, (py + 0.5 - h / 2) * view.pixel_size
        o = np.stack([ex, ey, np.zeros_like(ex), np.ones_like(ex)], -1) @ eye_to_index.T
        d = np.broadcast_to(eye_to_index[:, 2], o.shape)
    else:
        o = np.broadcast_to(eye_to_index[:, 3], (h, w, 4))
        dv = np.stack(
            [px + 0.5 - w / 2, py + 0.5 - h / 2, np.full_like(px, view.focal), np.zeros_like(px)],
            -1,
        )
        d = dv @ eye_to_index.T
    o, d = o[..., :3], d[..., :3]
    t0 = (lo[2] - o[..., 2]) / d[..., 2]
    t1 = (hi[2] - o[..., 2]) / d[..., 2]
    ta, tb = np.minimum(t0, t1), np.maximum(t0, t1)
    inside = np.ones(ta.shape, bool)
    for t in (ta, tb):
        p = o + t[..., None] * d
        inside &= np.all((p[..., :2] >= lo[:2] + 2.0) & (p[..., :2] <= hi[:2] - 2.0), axis=-1)
    mm = np.linalg.norm((tb - ta)[..., None] * d @ np.asarray(volume.affine)[:3, :3].T, axis=-1)
    return 1.0 - 0.9 ** (mm / 0.8), inside


@pytest.mark.parametrize("n", [6, 1])
@pytest.mark.parametrize("algorithm", ["shear-warp", "ray-cast"])
@pytest.mark.parametrize("tilt_deg", [0.0, 20.0])
def test_slab_touching_the_faces(n: int, algorithm: str, tilt_deg: float) -> None:
    # The volume is the box between voxel centres: 6 slices 2 mm apart are a 10 mm slab (not
    # 12: the first and last slice weigh half); one slice is a slab one voxel (2 mm) thick.
    # (Up to a 21.8 degree tilt the slices stay the principal axis of the 2 x 0.8 mm grid.)
    vol = _face_slab(n)
    r = Renderer(vol, SLAB_TF, algorithm=algorithm)
    cam = Camera(elevation=-90.0 + tilt_deg)
    opts = {"step": 0.05} if algorithm == "ray-cast" else {}
    img = r.render_float(cam, size=(33, 33), shading=False, max_ray_opacity=1.0, **opts)
    alpha = float(img[16, 16, 3])
    expected = 1.0 - 0.9 ** (max(n - 1, 1) * 2.0 / (0.8 * math.cos(math.radians(tilt_deg))))
    print(f"\n{algorithm} n={n} tilt {tilt_deg}: alpha {alpha:.5f}, analytic {expected:.5f}")
    assert alpha == pytest.approx(expected, abs=2e-3)


@pytest.mark.parametrize("n", [6, 1])
@pytest.mark.parametrize("fov", [60.0, 90.0])
@pytest.mark.parametrize("elevation", [-90.0, -80.0])
def test_perspective_opacity_correction_per_ray(n: int, fov: float, elevation: float) -> None:
    # Off-centre perspective rays cross the slices obliquely: each ray's opacity correction
    # must use its own sample distance, so every pixel whose ray crosses both faces has the
    # analytic alpha, as the ray caster's.
    vol = _face_slab(n)
    cam = Camera(elevation=elevation, projection="perspective", fov=fov)
    size = (48, 48)
    expected, mask = _slab_alpha(vol, cam, size)
    assert mask.sum() > 200
    for algorithm in ("shear-warp", "ray-cast"):
        r = Renderer(vol, SLAB_TF, algorithm=algorithm)
        opts = {"step": 0.05} if algorithm == "ray-cast" else {}
        img = r.render_float(cam, size=size, shading=False, max_ray_opacity=1.0, **opts)
        err = np.abs(img[..., 3] - expected)[mask]
        print(
            f"\n{algorithm} n={n} fov {fov} elevation {elevation}: max |alpha - analytic| "
            f"{err.max():.4f} over {mask.sum()} pixels (alpha {expected[mask].min():.3f}.."
            f"{expected[mask].max():.3f})"
        )
        assert err.max() < 4e-3


def test_rle_round_trip(phantom: Volume) -> None:
    sw = Renderer(phantom, TF, algorithm="shear-warp")
    native = sw.backend._native  # type: ignore[attr-defined]
    dense = native.classified()
    assert 0 < np.count_nonzero(dense["alpha"]) < dense["alpha"].size
    for axis in range(3):
        decoded = native.decode(axis)
        for key in ("alpha", "normal", "rgb", "gmag"):
            np.testing.assert_array_equal(decoded[key], dense[key])
    assert all(b > 0 for b in native.encoding_bytes)
    assert native.memory_bytes > sum(native.encoding_bytes)


@pytest.mark.parametrize("mode", ["composite", "mip", "minip"])
@pytest.mark.parametrize("projection", ["parallel", "perspective"])
def test_thread_determinism(phantom: Volume, mode: str, projection: str) -> None:
    sw = Renderer(phantom, TF, algorithm="shear-warp")
    cam = _camera(33.0, 21.0, projection)
    ref = sw.render_float(cam, size=(64, 48), mode=mode, threads=1)
    for threads in (2, 3, 7):
        img = sw.render_float(cam, size=(64, 48), mode=mode, threads=threads)
        assert np.array_equal(img, ref)


def test_transfer_function_change_rebuilds_encodings(phantom: Volume) -> None:
    sw = Renderer(phantom, TF, algorithm="shear-warp")
    a = sw.render_float(Camera(azimuth=10.0), size=SIZE)
    sw.transfer_function = MIP_TF
    b = sw.render_float(Camera(azimuth=10.0), size=SIZE)
    assert not np.array_equal(a, b)
    assert np.array_equal(
        b,
        Renderer(phantom, MIP_TF, algorithm="shear-warp").render_float(
            Camera(azimuth=10.0), size=SIZE
        ),
    )


def test_clip_plane_and_crop_are_honoured(phantom: Volume) -> None:
    sw = Renderer(phantom, TF, algorithm="shear-warp")
    rc = Renderer(phantom, TF, algorithm="ray-cast")
    full = sw.render_float(Camera(azimuth=30.0), size=SIZE)
    centre = np.asarray(phantom.affine)[:3, :3] @ (np.array(phantom.shape[::-1]) - 1) / 2
    centre = centre + np.asarray(phantom.affine)[:3, 3]
    # Keep x >= centre x (LPS, plane (nx, ny, nz, d): n . p + d >= 0 is kept) and crop z.
    z_hi = centre[2] + 8.0
    clip = {"clip_plane": (1.0, 0.0, 0.0, -centre[0]), "crop": (-1e3, 1e3, -1e3, 1e3, -1e3, z_hi)}
    a = sw.render_float(Camera(azimuth=30.0), size=SIZE, **clip)
    b = rc.render_float(Camera(azimuth=30.0), size=SIZE, step=0.25, **clip)
    assert not np.array_equal(a, full)
    assert _psnr(a, b) >= 28.0


def test_typed_errors(phantom: Volume) -> None:
    sw = Renderer(phantom, TF, algorithm="shear-warp")
    with pytest.raises(ParameterError, match="average"):
        sw.render_float(Camera(), size=SIZE, mode="average")
    with pytest.raises(ParameterError, match="isosurface"):
        sw.render_float(Camera(), size=SIZE, mode="isosurface", iso_value=500.0)
    backend = sw.backend
    with pytest.raises(ParameterError, match="supersample"):
        backend.supersample = -2.0  # type: ignore[attr-defined]
    with pytest.raises(ParameterError, match="supersample"):
        backend.supersample = float("nan")  # type: ignore[attr-defined]
    native = backend._native  # type: ignore[attr-defined]
    with pytest.raises(ParameterError, match="axis"):
        native.decode(3)
    with pytest.raises(shearcast.VolumeError):
        shearcast._native.ShearWarp(np.zeros((4, 4, 4), np.float32), np.eye(4), 1.0)
    with pytest.raises(ParameterError):
        shearcast._native.ShearWarp(np.zeros((4, 4, 4), np.uint16), np.eye(4), 0.0)


def test_supersample_and_prefilter(phantom: Volume) -> None:
    sw = Renderer(phantom, TF, algorithm="shear-warp")
    rc = Renderer(phantom, TF, algorithm="ray-cast")
    cam = Camera(azimuth=25.0, elevation=10.0)
    big = (200, 200)
    ref = rc.render_float(cam, size=big, step=0.25)
    plain = sw.render_float(cam, size=big)
    sw.backend.supersample = 0.0  # type: ignore[attr-defined]  # automatic
    fine = sw.render_float(cam, size=big)
    print(
        f"\n200^2 from a 60-voxel volume: PSNR {_psnr(plain, ref):.1f} dB at supersample 1, "
        f"{_psnr(fine, ref):.1f} dB automatic"
    )
    assert _psnr(fine, ref) >= _psnr(plain, ref)
    # A small output from a large intermediate image: the prefilter averages the footprint.
    sw.backend.supersample = 4.0  # type: ignore[attr-defined]
    small = sw.render_float(cam, size=(24, 24))
    sw.backend.prefilter = False  # type: ignore[attr-defined]
    aliased = sw.render_float(cam, size=(24, 24))
    ref_small = rc.render_float(cam, size=(96, 96), step=0.25).reshape(24, 4, 24, 4, 4).mean((1, 3))
    good, bad = _psnr(small, ref_small), _psnr(aliased, ref_small)
    print(f"24^2: PSNR prefiltered {good:.1f}, plain {bad:.1f}")
    assert good > bad


def test_registered() -> None:
    assert "shear-warp" in shearcast.available_renderers()
    img = shearcast.render(_phantom(), TF, size=(32, 32), algorithm="shear-warp")
    assert img.shape == (32, 32, 4) and img.dtype == np.uint8


def test_lazy_encodings_count_as_preprocessing(phantom: Volume) -> None:
    # The first frame along a new principal axis builds its encoding: Renderer reports that
    # time as preprocessing (classification), not as frame time; a repeated frame adds none.
    r = Renderer(phantom, TF, algorithm="shear-warp")
    r.render(Camera(), size=(32, 32))
    first = r.last_timing
    assert first is not None and r.backend.last_preprocess_ms > 0.0  # type: ignore[attr-defined]
    r.render(Camera(azimuth=90), size=(32, 32))
    second = r.last_timing
    assert second is not None and second.classify_ms > first.classify_ms
    assert second.preprocess_ms - first.preprocess_ms == pytest.approx(
        second.classify_ms - first.classify_ms
    )
    r.render(Camera(azimuth=90), size=(32, 32))
    third = r.last_timing
    assert third is not None and third.preprocess_ms == second.preprocess_ms
    assert r.backend.last_preprocess_ms == 0.0  # type: ignore[attr-defined]


# -- the bundled sample series ------------------------------------------------------------

SAMPLES = Path(__file__).resolve().parents[1] / "sample_data"


def _sample(name: str, factor: int) -> Volume:
    """A bundled DICOM series, averaged over factor x factor in-plane for test speed."""
    vol = shearcast.load(SAMPLES / name / "dicom")
    a = np.asarray(vol.array)
    nz, ny, nx = a.shape
    a = a[:, : ny // factor * factor, : nx // factor * factor]
    a = a.reshape(nz, ny // factor, factor, nx // factor, factor).mean(axis=(2, 4))
    aff = np.array(vol.affine, dtype=np.float64)
    aff[:3, 0] *= factor
    aff[:3, 1] *= factor
    aff[:3, 3] += (factor - 1) / 2 * (aff[:3, 0] + aff[:3, 1]) / factor
    return Volume(a.astype(np.int16), aff)


def _sample_worst(
    vol: Volume,
    preset: str,
    mode: str,
    projection: str,
    *,
    supersample: float = 1.0,
    antialias: int = 1,
) -> tuple[float, tuple]:
    tf = TransferFunction.preset(preset if mode == "composite" else "mip", volume=vol)
    sw = Renderer(vol, tf, algorithm="shear-warp")
    sw.backend.supersample = supersample  # type: ignore[attr-defined]
    rc = Renderer(sw.prepared, tf, algorithm="ray-cast")
    rc.backend.antialias = antialias  # type: ignore[attr-defined]
    worst: tuple[float, tuple] = (99.0, ())
    for az in range(0, 360, 45):
        for el in (-60.0, 0.0, 30.0, 89.0):
            cam = _camera(float(az), el, projection)
            a = np.clip(sw.render_float(cam, size=(96, 96), mode=mode), 0.0, 1.0)
            b = np.clip(rc.render_float(cam, size=(96, 96), mode=mode, step=0.25), 0.0, 1.0)
            p = _psnr(a, b)
            if p < worst[0]:
                worst = (p, (az, el))
                _dump(f"sample_{preset}_{mode}_{projection}", a, b)
    print(f"\n{preset} {mode} {projection}: worst view {worst[1]} at {worst[0]:.1f} dB")
    return worst


@pytest.mark.parametrize("projection", ["parallel", "perspective"])
@pytest.mark.parametrize("mode", ["composite", "mip"])
def test_sample_mr_agrees_with_ray_caster(mode: str, projection: str) -> None:
    vol = _sample("mr_brain_t1_siemens_sag", 2)
    assert _sample_worst(vol, "mr-default", mode, projection)[0] >= 30.0


@pytest.mark.parametrize("projection", ["parallel", "perspective"])
@pytest.mark.parametrize("mode", ["composite", "mip"])
def test_sample_ct_agrees_with_ray_caster(mode: str, projection: str) -> None:
    # The 5 mm CT at 96^2: an output pixel covers about 2 voxels of the 1.8 mm grid, and the
    # bone edges are sharp, so the comparison needs both renderers at a comparable sample
    # density over each pixel: the shear-warp's warp area-samples each pixel's footprint
    # (here over an intermediate image of 2 x 2 pixels per voxel, supersample=2), and the ray
    # caster takes 4 x 4 rays per pixel (antialias=4). A point-sampled ray caster differs
    # from its own antialiased image by 27-32 dB on these views (docs/shear_warp.md).
    vol = _sample("ct_head_phantom_philips", 4)
    worst = _sample_worst(vol, "ct-bone", mode, projection, supersample=2.0, antialias=4)
    assert worst[0] >= 30.0


def test_sample_ct_front_view_has_no_edge_band() -> None:
    # The 5 mm CT from the front (what 'shearcast compare' shows by default): the warp used
    # to fade the first and last slice rows into a band one slice wide outside the volume.
    vol = _sample("ct_head_phantom_philips", 2)
    tf = TransferFunction.preset("ct-bone", volume=vol)
    sw = Renderer(vol, tf, algorithm="shear-warp")
    rc = Renderer(sw.prepared, tf, algorithm="ray-cast")
    a = np.clip(sw.render_float(Camera(), size=(128, 128)), 0.0, 1.0)
    b = np.clip(rc.render_float(Camera(), size=(128, 128), step=0.25), 0.0, 1.0)
    rows_sw = np.flatnonzero(a[..., 3].max(axis=1) > 0.01)
    rows_rc = np.flatnonzero(b[..., 3].max(axis=1) > 0.01)
    assert abs(int(rows_sw[0]) - int(rows_rc[0])) <= 1
    assert abs(int(rows_sw[-1]) - int(rows_rc[-1])) <= 1


# -- classification: pre, post (Sweeney & Mueller 2002), auto -------------------------------


def test_post_classification_agrees_better_on_ct() -> None:
    vol = _sample("ct_head_phantom_philips", 4)
    tf = TransferFunction.preset("ct-bone", volume=vol)
    sw = Renderer(vol, tf, algorithm="shear-warp")
    sw.backend.supersample = 0.0  # type: ignore[attr-defined]  # automatic: the quality setting
    rc = Renderer(sw.prepared, tf, algorithm="ray-cast")
    for az, el in ((270.0, 0.0), (0.0, 89.0), (45.0, 30.0)):
        cam = _camera(az, el, "parallel")
        ref = np.clip(rc.render_float(cam, size=(96, 96), step=0.25), 0.0, 1.0)
        psnr = {}
        for cls in ("pre", "post"):
            sw.backend.classification = cls  # type: ignore[attr-defined]
            psnr[cls] = _psnr(np.clip(sw.render_float(cam, size=(96, 96)), 0.0, 1.0), ref)
        print(f"\nCT ({az}, {el}): pre {psnr['pre']:.1f} dB, post {psnr['post']:.1f} dB")
        assert psnr["post"] >= psnr["pre"] + 3.0


def test_auto_classification_rule(phantom: Volume) -> None:
    # Post when the largest spacing is >= 2.5x the smallest: the 5 mm CT (1.8 mm in-plane
    # after averaging, 2.78x) is post-classified, the 1.2/0.9 mm phantom is not.
    ct = Renderer(_sample("ct_head_phantom_philips", 4), TF, algorithm="shear-warp").backend
    ph = Renderer(phantom, TF, algorithm="shear-warp").backend
    assert ct.classification == "auto" and ct.slice_samples == "auto"  # type: ignore[attr-defined]
    assert ct.post_classified and not ph.post_classified  # type: ignore[attr-defined]
    ph.classification = "post"  # type: ignore[attr-defined]
    assert ph.post_classified  # type: ignore[attr-defined]
    ct.classification = "pre"  # type: ignore[attr-defined]
    assert not ct.post_classified  # type: ignore[attr-defined]
    # Automatic planes per slice distance: no further apart than the smallest spacing, 2..4.
    ct.classification = "post"  # type: ignore[attr-defined]
    vol = _sample("ct_head_phantom_philips", 4)
    along_z = ct._native.factorization(Camera(elevation=89.9).view_spec(vol, SIZE).to_native())  # type: ignore[attr-defined]
    side = ct._native.factorization(Camera(azimuth=90.0).view_spec(vol, SIZE).to_native())  # type: ignore[attr-defined]
    assert (along_z["axis"], along_z["classification"], along_z["slice_samples"]) == (2, "post", 3)
    assert (side["axis"], side["slice_samples"]) == (0, 2)


@pytest.mark.parametrize("n", [6, 1])
@pytest.mark.parametrize("samples", [1, 3])
def test_post_classified_slab(n: int, samples: int) -> None:
    # The interpolated sample planes carry the same opacity as the slices they replace.
    r = Renderer(_face_slab(n), SLAB_TF, algorithm="shear-warp")
    r.backend.classification = "post"  # type: ignore[attr-defined]
    r.backend.slice_samples = samples  # type: ignore[attr-defined]
    img = r.render_float(Camera(elevation=-70.0), size=(33, 33), shading=False, max_ray_opacity=1.0)
    expected = 1.0 - 0.9 ** (max(n - 1, 1) * 2.0 / (0.8 * math.cos(math.radians(20.0))))
    assert float(img[16, 16, 3]) == pytest.approx(expected, abs=2e-3)


@pytest.mark.parametrize("mode", ["composite", "mip", "minip"])
@pytest.mark.parametrize("projection", ["parallel", "perspective"])
def test_post_thread_determinism(phantom: Volume, mode: str, projection: str) -> None:
    sw = Renderer(phantom, TF, algorithm="shear-warp")
    sw.backend.classification = "post"  # type: ignore[attr-defined]
    cam = _camera(33.0, 21.0, projection)
    ref = sw.render_float(cam, size=(64, 48), mode=mode, threads=1)
    assert mode == "minip" or ref[..., 3].max() > 0.1  # minip: the TF hides the minimum
    for threads in (2, 3, 7):
        assert np.array_equal(sw.render_float(cam, size=(64, 48), mode=mode, threads=threads), ref)
    # Switching back to pre-classification renders what a fresh pre renderer renders.
    sw.backend.classification = "pre"  # type: ignore[attr-defined]
    fresh = Renderer(phantom, TF, algorithm="shear-warp")
    assert np.array_equal(
        sw.render_float(cam, size=(64, 48), mode=mode),
        fresh.render_float(cam, size=(64, 48), mode=mode),
    )


def test_classification_option_errors(phantom: Volume) -> None:
    backend = Renderer(phantom, TF, algorithm="shear-warp").backend
    for bad in ("none", "Post", 1):
        with pytest.raises(ParameterError, match="auto, pre, post"):
            backend.classification = bad  # type: ignore[attr-defined]
    for bad_n in (0, 5, -1, 2.5, "two", True):
        with pytest.raises(ParameterError, match="1, 2, 3, 4, 'auto'"):
            backend.slice_samples = bad_n  # type: ignore[attr-defined]
    native = backend._native  # type: ignore[attr-defined]
    with pytest.raises(ParameterError, match="pre, post, auto"):
        native.classification = "bogus"
    with pytest.raises(ParameterError, match="slice_samples"):
        native.slice_samples = 9
    backend.slice_samples = 3  # type: ignore[attr-defined]
    assert backend.slice_samples == 3  # type: ignore[attr-defined]


#: TF's opacity with one colour for every value: the renderer folds the colour into its
#: per-frame shading table (a voxel is then its opacity times one table entry).
UNIFORM_TF = TransferFunction(
    opacity=[(150.0, 0.0), (500.0, 0.25), (1400.0, 0.6)],
    color=[(150.0, (0.8, 0.7, 0.6)), (1400.0, (0.8, 0.7, 0.6))],
)


@pytest.mark.parametrize("projection", ["parallel", "perspective"])
def test_uniform_colour_agrees_with_general_path(phantom: Volume, projection: str) -> None:
    # Blue raised by 2/255 around value 1000 makes the colour non-uniform (the general
    # per-voxel colour path) while red and green stay those of UNIFORM_TF: there the two
    # paths differ only by float rounding.
    general = TransferFunction(
        opacity=[(150.0, 0.0), (500.0, 0.25), (1400.0, 0.6)],
        color=[
            (150.0, (0.8, 0.7, 0.6)),
            (1000.0, (0.8, 0.7, 0.6 + 2 / 255)),
            (1400.0, (0.8, 0.7, 0.6)),
        ],
    )
    cam = _camera(33.0, 21.0, projection)
    a = Renderer(phantom, UNIFORM_TF, algorithm="shear-warp").render_float(cam, size=SIZE)
    b = Renderer(phantom, general, algorithm="shear-warp").render_float(cam, size=SIZE)
    assert a[..., 3].max() > 0.3
    np.testing.assert_allclose(a[..., [0, 1, 3]], b[..., [0, 1, 3]], rtol=0, atol=1e-5)
    assert 0 < np.abs(a[..., 2] - b[..., 2]).max() < 0.01
    # Another uniform colour on the same renderer (same lighting, so the shading table is
    # kept and only the colour table is rebuilt) renders what a fresh renderer renders.
    green = TransferFunction(
        opacity=[(150.0, 0.0), (500.0, 0.25), (1400.0, 0.6)],
        color=[(150.0, (0.2, 0.9, 0.3)), (1400.0, (0.2, 0.9, 0.3))],
    )
    r = Renderer(phantom, UNIFORM_TF, algorithm="shear-warp")
    r.render_float(cam, size=SIZE)
    r.transfer_function = green
    again = r.render_float(cam, size=SIZE)
    fresh = Renderer(phantom, green, algorithm="shear-warp").render_float(cam, size=SIZE)
    assert np.array_equal(again, fresh)
    # Uniform-colour frames build only the shaded colours, the others only the (k, spec)
    # table: switching between the two kinds under the same lighting renders what fresh
    # renderers render (the general frame must not read a table left unbuilt, the uniform
    # frame after it may build its colours from that frame's table).
    for tf in (general, green, general, UNIFORM_TF):
        r.transfer_function = tf
        again = r.render_float(cam, size=SIZE)
        fresh = Renderer(phantom, tf, algorithm="shear-warp").render_float(cam, size=SIZE)
        assert np.array_equal(again, fresh)
    # Each worker keeps its own copy of the tables: after a frame on fewer threads only some
    # copies are current, so the next frame's workers differ (one rebuilds only its colours
    # from its kept table, another fills its whole copy); all must give the same bytes.
    for before, after in ((1, 3), (3, 1), (2, 4)):
        r = Renderer(phantom, UNIFORM_TF, algorithm="shear-warp")
        r.render_float(cam, size=SIZE, threads=before)
        r.transfer_function = green
        again = r.render_float(cam, size=SIZE, threads=after)
        fresh = Renderer(phantom, green, algorithm="shear-warp")
        assert np.array_equal(again, fresh.render_float(cam, size=SIZE, threads=1))
    # And against the ray caster over the sweep, as test_agrees_with_ray_caster does.
    sw = Renderer(phantom, UNIFORM_TF, algorithm="shear-warp")
    rc = Renderer(phantom, UNIFORM_TF, algorithm="ray-cast")
    worst = 99.0
    for az, el in _sweep(phantom)[::3]:
        cam = _camera(az, el, projection)
        a = sw.render_float(cam, size=SIZE, step=0.25)
        worst = min(worst, _psnr(a, rc.render_float(cam, size=SIZE, step=0.25)))
    assert worst >= 30.0


# -- the warp fused with the final compositing ----------------------------------------------

BACKGROUNDS = [
    (0.0, 0.0, 0.0, 1.0),  # opaque black (the default)
    (1.0, 1.0, 1.0, 1.0),  # opaque white
    (0.0, 0.0, 0.0, 0.0),  # transparent: the colour is un-premultiplied
    (0.2, 0.5, 0.9, 0.4),  # coloured, translucent
]


@pytest.mark.parametrize("projection", ["parallel", "perspective"])
@pytest.mark.parametrize("mode", ["composite", "mip", "minip"])
@pytest.mark.parametrize("supersample", [1.0, 0.0, 4.0])
def test_fused_rgba8_equals_compose_of_float(
    phantom: Volume, mode: str, projection: str, supersample: float
) -> None:
    # Renderer.render (the backend's render_rgba8: the warp composes each row) is byte for
    # byte compose(render_float) over every background; supersample 4 at small sizes
    # minifies (pyramid levels and several taps per pixel), 0 is automatic.
    sw = Renderer(phantom, MIP_TF if mode != "composite" else TF, algorithm="shear-warp")
    sw.backend.supersample = supersample  # type: ignore[attr-defined]
    for az, el in [(33.0, 21.0), (101.0, -40.0)]:
        cam = _camera(az, el, projection)
        for size in [(61, 47), (13, 90), (80, 80)]:
            ref = sw.render_float(cam, size=size, mode=mode)
            if mode != "minip":
                assert ref[..., 3].max() > 0.1
            for bg in BACKGROUNDS:
                fused = sw.render(cam, size=size, mode=mode, background=bg)
                assert fused.dtype == np.uint8 and fused.shape == (size[1], size[0], 4)
                expected = compose(ref, bg)
                if not np.array_equal(fused, expected):
                    _dump(f"fused_{mode}_{projection}", fused * 1.0, expected * 1.0)
                assert np.array_equal(fused, expected), (az, el, size, bg)
                t = sw.last_timing
                assert t is not None and t.compose_ms == 0.0 and t.frame_ms > 0.0


def test_fused_rgba8_post_classified_and_unprefiltered(phantom: Volume) -> None:
    sw = Renderer(phantom, TF, algorithm="shear-warp")
    sw.backend.classification = "post"  # type: ignore[attr-defined]
    sw.backend.supersample = 4.0  # type: ignore[attr-defined]
    sw.backend.prefilter = False  # type: ignore[attr-defined]
    for projection in ("parallel", "perspective"):
        cam = _camera(57.0, 12.0, projection)
        ref = sw.render_float(cam, size=(37, 29))
        for bg in BACKGROUNDS:
            assert np.array_equal(sw.render(cam, size=(37, 29), background=bg), compose(ref, bg))


@pytest.mark.parametrize("projection", ["parallel", "perspective"])
def test_fused_rgba8_empty_view_is_the_background(phantom: Volume, projection: str) -> None:
    # The volume panned out of the frame: the warp reaches no pixel.
    sw = Renderer(phantom, TF, algorithm="shear-warp")
    cam = Camera(azimuth=20.0, elevation=10.0, projection=projection, pan=(3.0, 2.0))
    ref = sw.render_float(cam, size=(45, 31))
    assert not ref.any()
    for bg in BACKGROUNDS:
        fused = sw.render(cam, size=(45, 31), background=bg)
        assert np.array_equal(fused, compose(ref, bg))
        assert np.array_equal(fused, np.broadcast_to(fused[0, 0], fused.shape))


@pytest.mark.parametrize("mode", ["composite", "mip"])
@pytest.mark.parametrize("projection", ["parallel", "perspective"])
def test_fused_rgba8_thread_determinism(phantom: Volume, mode: str, projection: str) -> None:
    sw = Renderer(phantom, TF, algorithm="shear-warp")
    cam = _camera(33.0, 21.0, projection)
    bg = (0.2, 0.5, 0.9, 0.4)
    ref = sw.render(cam, size=(67, 45), mode=mode, background=bg, threads=1)
    for threads in (2, 3, 7):
        img = sw.render(cam, size=(67, 45), mode=mode, background=bg, threads=threads)
        assert np.array_equal(img, ref)


@pytest.mark.parametrize("size", [(67, 45), (160, 150)])
def test_table_and_bands_region_thread_determinism(phantom: Volume, size: tuple[int, int]) -> None:
    # Composite frames build the shading tables and composite the bands in one parallel region
    # (each worker fills its own copy of the tables before its first band): any thread count gives
    # the bytes and floats of one thread, for a uniform and a varying colour (two tables),
    # parallel and perspective views, warps with one tap and with several.
    white = TransferFunction(
        opacity=TF.opacity, color=[(0.0, (1.0, 1.0, 1.0)), (2000.0, (1.0, 1.0, 1.0))]
    )
    for tf in (TF, white):
        sw = Renderer(phantom, tf, algorithm="shear-warp")
        for az, el, projection in [(33.0, 21.0, "parallel"), (160.0, -70.0, "parallel"),
                                   (250.0, 80.0, "parallel"), (300.0, -15.0, "perspective")]:
            cam = _camera(az, el, projection)
            other = _camera(az + 90.0, el, projection)
            for wh in (size, (size[0] // 3, size[1] // 3)):
                ref8 = _table_rebuilding_frame(sw, cam, other, wh, 1, floats=False)
                reff = _table_rebuilding_frame(sw, cam, other, wh, 1, floats=True)
                for threads in (2, 3, 4):
                    got8 = _table_rebuilding_frame(sw, cam, other, wh, threads, floats=False)
                    assert np.array_equal(got8, ref8)
                    gotf = _table_rebuilding_frame(sw, cam, other, wh, threads, floats=True)
                    assert np.array_equal(gotf, reff)


def _table_rebuilding_frame(
    sw: Renderer, cam: Camera, other: Camera, size: tuple[int, int], threads: int, *, floats: bool
) -> np.ndarray:
    """A frame of `cam` right after one of `other`: the headlight has moved, so the frame
    rebuilds the shading table inside its compositing region with `threads` workers."""
    sw.render(other, size=(8, 8), threads=threads)
    if floats:
        return sw.render_float(cam, size=size, threads=threads)
    return sw.render(cam, size=size, threads=threads)


def test_native_render_rgba8_matches_compose_rgba8(phantom: Volume) -> None:
    # The backend and the binding directly: the same bytes as compose_rgba8 of the floats.
    sw = Renderer(phantom, TF, algorithm="shear-warp")
    bg = (0.3, 0.1, 0.7, 0.8)
    cam = Camera(azimuth=70.0, elevation=-30.0)
    view, params = sw._frame_inputs(cam, 50, 42, {"background": bg})
    f = sw.backend.render(view, params)
    b = sw.backend.render_rgba8(view, params)  # type: ignore[attr-defined]
    assert b.dtype == np.uint8 and b.shape == (42, 50, 4)
    assert np.array_equal(b, shearcast._native.compose_rgba8(f, bg))
    with pytest.raises(ParameterError, match="shear-warp"):
        sw.backend.render_rgba8(view, dataclasses.replace(params, mode="average"))  # type: ignore[attr-defined]
