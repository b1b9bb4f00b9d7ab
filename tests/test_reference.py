# SPDX-License-Identifier: BSD-3-Clause
"""The brute-force reference renderer: checked against analytic results on its own, then
used as the oracle for the native ray caster on the sample CT and MR (downsampled)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import shearcast
from shearcast import Camera, Lighting, Renderer, TransferFunction, Volume
from shearcast.reference import ReferenceBackend, render_reference

# Tolerances of native against reference, per channel of premultiplied RGBA in 0..1. The
# native side samples quantized codes through 4096-entry tables in float32; the reference
# interpolates the original values in float64 and classifies with numpy.interp.
MEAN_TOL = 2e-3
P99_TOL = 2e-2


def _dump(name: str, actual: np.ndarray, expected: np.ndarray) -> Path:
    """Write actual/expected/diff PNGs for a failed comparison; return the folder."""
    from PIL import Image

    out = Path(os.environ.get("SHEARCAST_TEST_OUT", "/tmp/shearcast-test-failures")) / name
    out.mkdir(parents=True, exist_ok=True)

    def png(img: np.ndarray, path: Path) -> None:
        Image.fromarray((np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8), "RGBA").save(path)

    png(actual, out / "actual.png")
    png(expected, out / "expected.png")
    diff = np.abs(actual - expected)
    diff[..., 3] = 1.0
    diff[..., :3] = np.clip(diff[..., :3] * 10, 0, 1)  # amplified x10
    png(diff, out / "diff.png")
    return out


def assert_images_agree(name: str, actual: np.ndarray, expected: np.ndarray) -> None:
    diff = np.abs(actual.astype(np.float64) - expected)
    mean = diff.reshape(-1, 4).mean(axis=0)
    p99 = np.percentile(diff.reshape(-1, 4), 99, axis=0)
    if np.any(mean > MEAN_TOL) or np.any(p99 > P99_TOL):
        where = _dump(name, actual, expected)
        pytest.fail(
            f"{name}: mean {mean.round(5)} p99 {p99.round(5)} per channel; images in {where}"
        )


def _downsample(vol: Volume, factors: tuple[int, int, int]) -> Volume:
    fz, fy, fx = factors
    nz, ny, nx = (s // f * f for s, f in zip(vol.shape, factors, strict=True))
    a = vol.array[:nz, :ny, :nx].astype(np.float64)
    a = a.reshape(nz // fz, fz, ny // fy, fy, nx // fx, fx).mean(axis=(1, 3, 5))
    # Block means, rounded back to integers; the first block centre is the new origin.
    affine = vol.affine.copy()
    affine[:3, :3] = vol.affine[:3, :3] * np.array([fx, fy, fz])
    affine[:3, 3] = vol.index_to_world([(fx - 1) / 2, (fy - 1) / 2, (fz - 1) / 2])
    return Volume(np.rint(a).astype(np.int16), affine, modality=vol.modality)


@pytest.fixture(scope="module")
def ct(sample_ct_dir: Path) -> Volume:
    return _downsample(shearcast.load(sample_ct_dir), (1, 4, 4))


@pytest.fixture(scope="module")
def mr(sample_mr_dir: Path) -> Volume:
    return _downsample(shearcast.load(sample_mr_dir), (1, 2, 2))


# -- the reference on its own -------------------------------------------------------------


def test_reference_slab_matches_the_analytic_opacity() -> None:
    vol = Volume.from_array(np.full((5, 41, 5), 1, np.int16), spacing=(0.5, 0.5, 0.5))
    tf = TransferFunction(opacity=[(0.0, 0.1)])
    img = render_reference(
        vol, tf, camera=Camera(zoom=3), size=(8, 8), step=0.25, shading=False, max_ray_opacity=1.0
    )
    # 20 mm = 40 reference lengths, sampled every 0.125 mm: 160 or 161 samples.
    assert img[4, 4, 3] == pytest.approx(1 - 0.9**40, abs=1 - 0.9**40.25 - (1 - 0.9**40))


@pytest.mark.parametrize(
    ("shape", "camera"),
    [
        ((1, 16, 16), Camera(elevation=90)),
        ((16, 1, 16), Camera()),
        ((16, 16, 1), Camera(azimuth=90)),
    ],
)
@pytest.mark.parametrize("step", [1.0, 0.5, 0.37])
def test_one_voxel_slab_head_on_has_one_reference_length(
    shape: tuple[int, int, int], camera: Camera, step: float
) -> None:
    # A single slice is a slab one voxel (one reference length) thick (raycast.hpp): head-on,
    # alpha = 1 - (1 - a)^1, the sample lattice covering it to within one step either way.
    vol = Volume.from_array(np.full(shape, 7, np.int16))
    a = 0.5
    tf = TransferFunction(opacity=[(0.0, a)])
    ref = render_reference(
        vol, tf, camera=camera, size=(16, 16), step=step, shading=False, max_ray_opacity=1.0
    )
    native = Renderer(vol, tf, algorithm="ray-cast").render_float(
        camera, size=(16, 16), step=step, shading=False, max_ray_opacity=1.0
    )
    lo, hi = 1 - (1 - a) ** (1 - step), 1 - (1 - a) ** (1 + step)
    for img in (ref, native):
        assert lo - 1e-6 <= img[8, 8, 3] <= hi + 1e-6
    # Both sample the same lattice: the same number of samples, the same alpha.
    assert native[8, 8, 3] == pytest.approx(ref[8, 8, 3], abs=1e-5)


def test_reference_axis_mip_equals_the_array_maximum() -> None:
    rng = np.random.default_rng(5)
    arr = np.repeat(rng.integers(0, 500, size=(7, 4, 9)), 2, axis=1).astype(np.int16)
    vol = Volume.from_array(arr)
    tf = TransferFunction(opacity=[(0.0, 0.0), (500.0, 1.0)])
    _, radius = Camera.bounding_sphere(vol)
    img = render_reference(
        vol, tf, camera=Camera(zoom=2 * radius / 7), size=(9, 7), mode="mip", step=0.5
    )
    np.testing.assert_allclose(img[..., 3], arr.max(axis=1)[::-1] / 500.0, atol=1e-12)


def test_reference_rejects_what_render_rejects() -> None:
    vol = Volume.from_array(np.zeros((3, 3, 3)))
    tf = TransferFunction(opacity=[(0.0, 0.5)])
    with pytest.raises(shearcast.ParameterError):
        render_reference(vol, tf, mode="xray")
    with pytest.raises(shearcast.ParameterError):
        render_reference(vol, tf, mode="isosurface")
    with pytest.raises(shearcast.ParameterError):
        render_reference(vol, tf, size=(0, 4))


# -- the native ray caster against the reference ---------------------------------------------

CAMERAS = {
    "anterior": Camera(),
    "oblique": Camera(azimuth=35.0, elevation=20.0, roll=10.0),
    "posterior-perspective": Camera(
        azimuth=160.0, elevation=-15.0, projection="perspective", zoom=1.2
    ),
    "superior": Camera.standard("superior"),
}


def _cases(modality: str) -> list[tuple[str, str, dict[str, object]]]:
    if modality == "CT":
        iso = 300.0
        extra: dict[str, object] = {"crop": (-60.0, 200.0, -200.0, 200.0, -1e4, 1e4)}
    else:
        iso = 350.0
        extra = {"clip_plane": (0.3, -1.0, 0.2, 10.0)}
    out = []
    for cam in CAMERAS:
        for mode in ("composite", "mip", "minip", "average", "isosurface"):
            out.append((cam, mode, {"iso_value": iso} if mode == "isosurface" else {}))
    out.append(("oblique", "composite", {**extra, "lighting": Lighting(specular=0.6, shininess=8)}))
    out.append(("oblique", "composite", {"shading": False, "step": 0.5}))
    return out


def _compare(
    vol: Volume, tf: TransferFunction, label: str, cam: str, mode: str, kw: dict[str, object]
) -> None:
    size = (72, 64)
    expected = render_reference(vol, tf, camera=CAMERAS[cam], size=size, mode=mode, **kw)  # type: ignore[arg-type]
    actual = Renderer(vol, tf).render_float(CAMERAS[cam], size=size, mode=mode, **kw)
    assert expected[..., 3].max() > 0.05, "the comparison must see something"
    assert_images_agree(f"{label}-{cam}-{mode}", actual, expected)


@pytest.mark.parametrize(("cam", "mode", "kw"), _cases("CT"))
def test_ray_caster_agrees_with_reference_on_ct(
    ct: Volume, cam: str, mode: str, kw: dict[str, object]
) -> None:
    tf = TransferFunction.preset("ct-bone")
    if mode in ("minip", "average"):
        tf = TransferFunction(
            opacity=[(-1000.0, 0.2), (200.0, 1.0)], color=[(-1000, (0, 0, 1)), (200, (1, 1, 0))]
        )
    _compare(ct, tf, "ct", cam, mode, kw)


@pytest.mark.parametrize(("cam", "mode", "kw"), _cases("MR"))
def test_ray_caster_agrees_with_reference_on_mr(
    mr: Volume, cam: str, mode: str, kw: dict[str, object]
) -> None:
    tf = TransferFunction.preset("mr-default", volume=mr)
    if mode in ("minip", "average"):
        tf = TransferFunction(
            opacity=[(0.0, 0.1), (600.0, 1.0)], color=[(0, (0, 0.5, 1)), (600, (1, 1, 1))]
        )
    _compare(mr, tf, "mr", cam, mode, kw)


def test_gradient_opacity_agrees(ct: Volume) -> None:
    tf = TransferFunction(
        opacity=[(-500.0, 0.0), (300.0, 0.4)], gradient_opacity=[(0.0, 0.0), (200.0, 1.0)]
    )
    _compare(ct, tf, "ct-gradient", "oblique", "composite", {})


def test_reference_backend_through_the_renderer(ct: Volume) -> None:
    shearcast.register_renderer("reference-test", ReferenceBackend, replace=True)
    try:
        tf = TransferFunction.preset("ct-bone")
        r = Renderer(ct, tf, algorithm="reference-test")
        via_backend = r.render_float(
            CAMERAS["oblique"], size=(32, 32), crop=(-60, 200, -200, 200, -1e4, 1e4)
        )
        direct = render_reference(
            ct, tf, camera=CAMERAS["oblique"], size=(32, 32), crop=(-60, 200, -200, 200, -1e4, 1e4)
        )
        np.testing.assert_allclose(via_backend, direct, atol=1e-6)
        r.algorithm = "ray-cast"
        native = r.render_float(
            CAMERAS["oblique"], size=(32, 32), crop=(-60, 200, -200, 200, -1e4, 1e4)
        )
        assert_images_agree("ct-backend-switch", native, direct)
    finally:
        from shearcast.renderers import unregister_renderer

        unregister_renderer("reference-test")
