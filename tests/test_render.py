# SPDX-License-Identifier: BSD-3-Clause
"""render / Renderer with the native ray caster: analytic phantoms, orientation, threads,
concurrency, preprocessing reuse and typed errors."""

from __future__ import annotations

import math
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import shearcast
from shearcast import (
    Camera,
    Lighting,
    ParameterError,
    PreparedVolume,
    Renderer,
    TransferFunction,
    Volume,
    VolumeError,
    _native,
    render,
)
from shearcast.render import compose

MODES = ("composite", "mip", "minip", "average", "isosurface")


# -- quantization ---------------------------------------------------------------------------


def test_integer_volume_is_quantized_exactly() -> None:
    arr = np.array([[[-1024, 0], [3071, 5]]], dtype=np.int16).repeat(2, axis=0)
    p = PreparedVolume.from_volume(Volume.from_array(arr))
    assert p.exact and p.value_scale == 1.0 and p.value_offset == -1024.0
    assert p.q.dtype == np.uint16 and p.q.flags.c_contiguous and not p.q.flags.writeable
    np.testing.assert_array_equal(p.to_values(p.q), arr)
    assert p.q_max == 4095.0


def test_integer_valued_floats_are_exact_and_wide_ranges_are_quantized() -> None:
    exact = PreparedVolume.from_volume(Volume.from_array(np.arange(8.0).reshape(2, 2, 2) * 100))
    assert exact.exact and exact.value_scale == 1.0
    arr = np.linspace(-1.0, 1.0, 1000).reshape(10, 10, 10)
    p = PreparedVolume.from_volume(Volume.from_array(arr))
    assert not p.exact and p.q_max == pytest.approx(65535.0)
    assert np.max(np.abs(p.to_values(p.q) - arr)) <= p.value_scale / 2 + 1e-12
    wide = np.array([0, 200000], dtype=np.int32).reshape(2, 1, 1)
    pw = PreparedVolume.from_volume(Volume.from_array(wide))
    assert not pw.exact and pw.to_values(pw.q)[1, 0, 0] == pytest.approx(200000.0)


@pytest.mark.parametrize("value", [7.0, 0.5, -1e-3])
def test_constant_volume_and_reference_length(value: float) -> None:
    vol = Volume.from_array(np.full((3, 4, 5), value, np.float32), spacing=(3.0, 0.7, 1.2))
    p = PreparedVolume.from_volume(vol)
    assert p.q_max == 1.0 and p.reference_length == 0.7 and int(p.q.max()) == 0
    assert p.to_values(np.zeros(1))[0] == pytest.approx(value)
    # A constant, non-integral volume renders (the uniform block is seen head-on).
    tf = TransferFunction(opacity=[(value - 1, 0.5), (value + 1, 0.5)])
    for algorithm in shearcast.available_renderers():
        image = shearcast.render(vol, tf, size=(16, 16), algorithm=algorithm)
        assert image[8, 8, 3] > 0, algorithm


def test_non_finite_voxels_raise_volume_error_with_the_count() -> None:
    arr = np.zeros((4, 4, 4), np.float32)
    arr[0, 0, :3] = np.nan
    arr[1, 1, 1] = np.inf
    with pytest.raises(VolumeError, match="4 non-finite voxels"):
        PreparedVolume.from_volume(Volume.from_array(arr))


def _reference_quantize(a: np.ndarray) -> tuple[np.ndarray, float, float, float, bool]:
    """The original numpy implementation of PreparedVolume.from_volume, kept as the oracle
    the native quantization must match byte for byte (non-finite values already excluded)."""
    levels = 65535
    is_float = a.dtype.kind == "f"
    vmin, vmax = float(a.min()), float(a.max())
    integral = not is_float or bool(np.all(np.mod(a, np.float64(1.0)) == 0))
    q = np.empty(a.shape, dtype=np.uint16)
    chunk = max(1, (1 << 22) // max(1, a.shape[1] * a.shape[2]))
    if vmax == vmin:
        scale, exact = 1.0, True
        q.fill(0)
    elif integral and vmax - vmin <= levels:
        scale, exact = 1.0, True
        work = np.int64 if a.dtype.itemsize >= 4 or a.dtype.kind == "f" else np.int32
        for k in range(0, a.shape[0], chunk):
            q[k : k + chunk] = a[k : k + chunk] - work(vmin)
    else:
        scale, exact = (vmax - vmin) / levels, False
        for k in range(0, a.shape[0], chunk):
            part = (a[k : k + chunk].astype(np.float64) - vmin) / scale
            q[k : k + chunk] = np.clip(np.rint(part), np.float64(0), np.float64(levels))
    return q, vmin, scale, max(1.0, (vmax - vmin) / scale), exact


def _quantization_cases() -> list[tuple[str, np.ndarray]]:
    rng = np.random.default_rng(11)
    shape = (5, 7, 9)
    cases: list[tuple[str, np.ndarray]] = []
    ints = [np.uint8, np.int8, np.uint16, np.int16, np.uint32, np.int32, np.int64, np.uint64]
    for dt in ints:
        info = np.iinfo(dt)
        name = np.dtype(dt).name
        full = rng.integers(info.min, info.max, size=shape, dtype=dt, endpoint=True)
        full.flat[:2] = (info.min, info.max)  # the extremes of the type
        cases.append((f"{name}-full-range", full))
        # (below 2^63: the numpy reference cannot take vmin beyond int64)
        span = min(65535, int(info.max) - int(info.min))
        top = min(int(info.max) - span, (1 << 63) - 1)
        lo = int(rng.integers(info.min, top, dtype=dt, endpoint=True))
        narrow = rng.integers(lo, lo + span, size=shape, dtype=dt, endpoint=True)
        cases.append((f"{name}-narrow", narrow))
        cases.append((f"{name}-constant", np.full(shape, info.max, dt)))
        cases.append((f"{name}-two-levels", rng.integers(0, 2, size=shape).astype(dt)))
    # int32 ranges just over and at the exact limit; int64/uint64 near 2^62, where vmin is
    # the minimum rounded to a double.
    cases.append(("int32-65536-levels", np.arange(315, dtype=np.int32).reshape(5, 7, 9) * 208))
    for span in (65535, 65536):
        pair = np.array([-70000, -70000 + span], np.int32).reshape(2, 1, 1)
        cases.append((f"int32-{span}-span", pair))
    big = (1 << 62) + 1 + rng.integers(0, 60000, size=shape)
    cases.append(("int64-near-2^62", big.astype(np.int64)))
    cases.append(("uint64-near-2^62", big.astype(np.uint64)))
    for dt in (np.float16, np.float32, np.float64):
        name = np.dtype(dt).name
        cases.append((f"{name}-normal", (rng.standard_normal(shape) * 300).astype(dt)))
        integral = rng.integers(-2000, 2000, size=shape).astype(dt)
        integral.flat[0] = -0.0
        cases.append((f"{name}-integral", integral))
        cases.append((f"{name}-constant", np.full(shape, 0.3, dt)))
        cases.append((f"{name}-half-levels", (rng.integers(0, 9, size=shape) / 2).astype(dt)))
    wide = rng.integers(-100000, 100000, size=shape).astype(np.float32)  # integral, > 65535
    cases.append(("float32-integral-wide", wide))
    extreme = rng.uniform(-1, 1, size=shape) * np.finfo(np.float64).max / 2
    cases.append(("float64-extreme", extreme))
    cases.append(("float32-tiny", (rng.standard_normal(shape) * 1e-30).astype(np.float32)))
    return cases


QUANTIZATION_CASES = _quantization_cases()


@pytest.mark.parametrize(
    "arr", [c[1] for c in QUANTIZATION_CASES], ids=[c[0] for c in QUANTIZATION_CASES]
)
def test_native_quantization_matches_the_numpy_reference(arr: np.ndarray) -> None:
    q_ref, offset, scale, q_max, exact = _reference_quantize(arr)
    p = PreparedVolume.from_volume(Volume.from_array(arr))
    assert p.q.dtype == np.uint16 and p.q.shape == arr.shape
    assert p.q.tobytes() == q_ref.tobytes()
    assert (p.value_offset, p.value_scale, p.q_max, p.exact) == (offset, scale, q_max, exact)


def test_quantization_of_other_layouts_and_byte_orders() -> None:
    rng = np.random.default_rng(12)
    base = (rng.standard_normal((6, 8, 10)) * 100).astype(np.float32)
    layouts = (base.transpose(2, 0, 1), base[:, ::2, ::-1], base.astype(">f4"), base.astype(">i2"))
    for arr in layouts:
        q_ref = _reference_quantize(arr)[0]
        np.testing.assert_array_equal(PreparedVolume.from_volume(Volume.from_array(arr)).q, q_ref)


def test_native_quantization_is_thread_count_independent() -> None:
    from shearcast import _native

    rng = np.random.default_rng(13)
    # Several chunks of 2^18 voxels, the last one partial.
    for arr in (
        (rng.standard_normal((9, 300, 301)) * 500).astype(np.float32),
        rng.integers(-1024, 3072, size=(9, 300, 301)).astype(np.int16),
    ):
        results = [_native.quantize(arr, threads=t) for t in (1, 2, 3, 8)]
        for r in results[1:]:
            assert r[0].tobytes() == results[0][0].tobytes() and r[1:] == results[0][1:]
        assert results[0][0].tobytes() == _reference_quantize(arr)[0].tobytes()


@pytest.mark.parametrize("dtype", [np.float64, np.uint64])
def test_integral_volumes_beyond_int64_are_exact(dtype: type) -> None:
    # The numpy implementation overflowed converting vmin to int64 here.
    arr = (np.float64(2.0**63) + np.array([0.0, 2048.0, 4096.0])).astype(dtype).reshape(3, 1, 1)
    p = PreparedVolume.from_volume(Volume.from_array(arr))
    assert p.exact and p.value_offset == 2.0**63 and p.q.ravel().tolist() == [0, 2048, 4096]


def test_a_value_range_wider_than_a_double_is_a_volume_error() -> None:
    arr = np.array([-1e308, 1e308], np.float64).reshape(2, 1, 1)
    with pytest.raises(VolumeError, match="value range"):
        PreparedVolume.from_volume(Volume.from_array(arr))


@pytest.mark.parametrize(("bad", "text"), [(1, "1 non-finite voxel"), (64, "64 non-finite voxels")])
def test_non_finite_count_message(bad: int, text: str) -> None:
    arr = np.zeros((4, 4, 4), np.float64)
    arr.flat[:bad] = -np.inf
    with pytest.raises(VolumeError, match=text + r" \(NaN or infinity\); replace them first"):
        PreparedVolume.from_volume(Volume.from_array(arr))


# -- analytic phantoms ------------------------------------------------------------------------


@pytest.mark.parametrize("a", [0.02, 0.1, 0.3])
@pytest.mark.parametrize("step", [0.25, 0.5, 1.0])
def test_uniform_slab_head_on_has_the_analytic_opacity(a: float, step: float) -> None:
    # 41 voxels of 0.5 mm along y (anterior-posterior): the ray inside is L = 20 mm long,
    # 40 reference lengths. Samples on the lattice cover L to within one step either way.
    arr = np.full((9, 41, 9), 100, np.int16)
    vol = Volume.from_array(arr, spacing=(0.5, 0.5, 0.5))
    tf = TransferFunction(opacity=[(0.0, a)])
    img = Renderer(vol, tf).render_float(
        Camera(zoom=3.0), size=(16, 16), shading=False, step=step, max_ray_opacity=1.0
    )
    alpha = img[8, 8, 3]
    n_ref = 40.0
    lo, hi = (1 - (1 - a) ** ((n_ref - step) / 1.0), 1 - (1 - a) ** ((n_ref + step) / 1.0))
    assert lo - 1e-5 <= alpha <= hi + 1e-5
    assert alpha == pytest.approx(1 - (1 - a) ** n_ref, abs=(hi - lo))
    # Colour is premultiplied white.
    np.testing.assert_allclose(img[8, 8, :3], alpha, rtol=1e-5)


def _axis_phantom(seed: int = 3) -> Volume:
    # Values repeat in pairs along y, so every maximum (minimum) along y is attained on a
    # whole voxel interval that some lattice sample hits whatever its phase.
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 1000, size=(15, 6, 17)).astype(np.int16)
    return Volume.from_array(np.repeat(base, 2, axis=1), spacing=(1.0, 1.0, 1.0))


@pytest.mark.parametrize(("mode", "reduce"), [("mip", np.max), ("minip", np.min)])
def test_axis_aligned_parallel_projection_equals_the_array_extremum(
    mode: str, reduce: object
) -> None:
    vol = _axis_phantom()
    nz, _, nx = vol.shape
    tf = TransferFunction(
        opacity=[(0.0, 0.0), (1000.0, 1.0)], color=[(0.0, (1, 0, 0)), (1000.0, (0, 1, 1))]
    )
    _, radius = Camera.bounding_sphere(vol)
    # One pixel per voxel: pixel (px, py) sits on voxel column (i = px, k = nz - 1 - py).
    cam = Camera(zoom=2 * radius / min(nx, nz))
    img = Renderer(vol, tf).render_float(cam, size=(nx, nz), mode=mode, step=0.5)
    ext = reduce(vol.array.astype(np.float64), axis=1)[::-1]  # type: ignore[operator]
    expected = tf.evaluate(ext)
    expected[..., :3] *= expected[..., 3:]
    np.testing.assert_allclose(img, expected, atol=2e-5)


def _smooth_phantom() -> Volume:
    z, y, x = np.mgrid[0:24, 0:32, 0:28].astype(np.float64)
    blob = 900 * np.exp(-((x - 14) ** 2 / 60 + (y - 16) ** 2 / 90 + (z - 12) ** 2 / 40))
    return Volume.from_array(blob.astype(np.int16), spacing=(1.5, 1.0, 1.0))


def test_changing_the_step_leaves_a_composite_image_unchanged() -> None:
    vol = _smooth_phantom()
    tf = TransferFunction(
        opacity=[(100.0, 0.0), (900.0, 0.25)], color=[(100, (1, 0.5, 0)), (900, (1, 1, 1))]
    )
    r = Renderer(vol, tf)
    cam = Camera(azimuth=25.0, elevation=15.0)
    fine = r.render_float(cam, size=(48, 48), step=0.125, max_ray_opacity=1.0)
    for step in (0.5, 1.0):
        coarse = r.render_float(cam, size=(48, 48), step=step, max_ray_opacity=1.0)
        diff = np.abs(coarse - fine)
        assert diff.mean() < 0.004, (step, diff.mean())
        assert diff.max() < 0.05, (step, diff.max())
    assert fine[..., 3].max() > 0.5  # the test sees a real picture


# -- orientation ------------------------------------------------------------------------------


LEFT, SUPERIOR, ANTERIOR = "left", "superior", "anterior"
_MARKERS = {
    LEFT: (slice(17, 23), slice(17, 23), slice(32, 38)),  # +x (i high)
    SUPERIOR: (slice(32, 38), slice(17, 23), slice(17, 23)),  # +z (k high)
    ANTERIOR: (slice(17, 23), slice(2, 8), slice(17, 23)),  # -y (j low)
}
MARKER_TF = TransferFunction(opacity=[(0.0, 0.0), (50.0, 1.0)])


def _orientation_phantom(*markers: str) -> Volume:
    """A 40^3 box (identity direction: i -> L, j -> P, k -> S) holding cubes of value 100 at
    the named sides: the patient's left (+x), superior (+z), anterior (-y)."""
    arr = np.zeros((40, 40, 40), np.int16)
    for m in markers or tuple(_MARKERS):
        arr[_MARKERS[m]] = 100
    return Volume.from_array(arr, spacing=(1.0, 1.0, 1.0))


def _centroid(img: np.ndarray) -> tuple[float, float] | None:
    """(x, y) centroid of the opaque pixels in [-1, 1] image-half units (+x right, +y down)."""
    mask = img[..., 3] > 0.5
    if not mask.any():
        return None
    ys, xs = np.nonzero(mask)
    h, w = mask.shape
    return (float(xs.mean() + 0.5) / w * 2 - 1, float(ys.mean() + 0.5) / h * 2 - 1)


def _marker(marker: str, camera: Camera, **options: object) -> tuple[float, float] | None:
    r = Renderer(_orientation_phantom(marker), MARKER_TF)
    return _centroid(r.render_float(camera, size=(64, 64), mode="mip", **options))


@pytest.mark.parametrize(
    ("view", "expect"),
    [
        # (marker, sign of x, sign of y); 0: near the centre line.
        ("anterior", [(LEFT, +1, 0), (SUPERIOR, 0, -1)]),
        ("posterior", [(LEFT, -1, 0), (SUPERIOR, 0, -1)]),
        ("left", [(ANTERIOR, -1, 0), (SUPERIOR, 0, -1)]),
        ("right", [(ANTERIOR, +1, 0), (SUPERIOR, 0, -1)]),
        ("superior", [(LEFT, +1, 0), (ANTERIOR, 0, +1)]),
        ("inferior", [(LEFT, +1, 0), (ANTERIOR, 0, -1)]),
    ],
)
@pytest.mark.parametrize("projection", ["parallel", "perspective"])
def test_orientation_markers(
    view: str, expect: list[tuple[str, int, int]], projection: str
) -> None:
    for marker, sx, sy in expect:
        c = _marker(marker, Camera.standard(view, projection=projection))
        assert c is not None, (view, marker)
        for got, sign in zip(c, (sx, sy), strict=True):
            if sign == 0:
                assert abs(got) < 0.1, (view, marker, c)
            else:
                assert got * sign > 0.3, (view, marker, c)


def test_roll_moves_the_superior_marker_to_the_left() -> None:
    c = _marker(SUPERIOR, Camera(roll=90))
    assert c is not None and c[0] < -0.3 and abs(c[1]) < 0.1


# -- determinism and concurrency --------------------------------------------------------


def test_images_are_identical_for_any_thread_count() -> None:
    vol = _smooth_phantom()
    tf = TransferFunction.preset("ct-bone").with_window(500, 800)
    r = Renderer(vol, tf)
    cam = Camera(azimuth=30, elevation=10, projection="perspective")
    images = [r.render_float(cam, size=(70, 50), threads=t) for t in (1, 2, 3, None)]
    for img in images[1:]:
        np.testing.assert_array_equal(img, images[0])


def test_two_renderers_render_concurrently_like_sequentially() -> None:
    vol_a, vol_b = _smooth_phantom(), _orientation_phantom()
    tf = TransferFunction(opacity=[(50.0, 0.0), (500.0, 0.4)])
    cams = [Camera(azimuth=a) for a in range(0, 360, 45)]
    ra, rb = Renderer(vol_a, tf), Renderer(vol_b, tf)
    sequential = {
        name: [r.render(c, size=(40, 40), threads=1) for c in cams]
        for name, r in (("a", ra), ("b", rb))
    }
    results: dict[str, list[np.ndarray]] = {}
    errors: list[BaseException] = []

    def work(name: str, r: Renderer) -> None:
        try:
            results[name] = [r.render(c, size=(40, 40), threads=1) for c in cams]
        except BaseException as exc:  # re-raised in the main thread
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(n, r)) for n, r in (("a", ra), ("b", rb))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    for name in ("a", "b"):
        for got, want in zip(results[name], sequential[name], strict=True):
            np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("threads", [2, 3, None])
def test_concurrent_multithreaded_renders_share_the_pool(threads: int | None) -> None:
    # Both renders hand tiles to one worker pool: neither waits for the other's workers, and
    # the pixels are those of a single-threaded render.
    vol = _smooth_phantom()
    tf = TransferFunction(opacity=[(50.0, 0.0), (500.0, 0.4)])
    cams = [Camera(azimuth=a, elevation=20) for a in range(0, 360, 60)]
    renderers = [Renderer(vol, tf), Renderer(vol, tf, algorithm="shear-warp")]
    want = [[r.render(c, size=(48, 40), threads=1) for c in cams] for r in renderers]
    got: list[list[np.ndarray]] = [[], []]
    errors: list[BaseException] = []

    def work(n: int) -> None:
        try:
            got[n] = [renderers[n].render(c, size=(48, 40), threads=threads) for c in cams]
        except BaseException as exc:  # re-raised in the main thread
            errors.append(exc)

    workers = [threading.Thread(target=work, args=(n,)) for n in (0, 1)]
    for t in workers:
        t.start()
    for t in workers:
        t.join(timeout=120)
    assert not any(t.is_alive() for t in workers), "a render did not finish"
    assert not errors
    for g, w in zip(got, want, strict=True):
        for a, b in zip(g, w, strict=True):
            np.testing.assert_array_equal(a, b)


def test_more_threads_than_the_system_can_create_do_not_abort() -> None:
    # Under an address-space limit 1024 threads cannot all be created (8 MiB stacks); the
    # render goes on with the workers it gets (it used to end in std::terminate, rc 134).
    import resource
    import subprocess
    import sys

    code = (
        "import numpy as np, shearcast\n"
        "vol = shearcast.Volume.from_array(np.full((24, 24, 24), 100, np.int16))\n"
        "tf = shearcast.TransferFunction(opacity=[(0.0, 0.05)])\n"
        "img = shearcast.render(vol, tf, size=(512, 512), threads=1024, algorithm='ray-cast')\n"
        "assert img[256, 256, 3] > 0\n"
    )

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (3_000_000 * 1024, 3_000_000 * 1024))

    done = subprocess.run(
        [sys.executable, "-c", code], cwd="/", preexec_fn=limit, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr


# -- the Renderer object --------------------------------------------------------------


def test_renderer_reuses_preprocessing_and_reclassifies_on_change() -> None:
    vol = _smooth_phantom()
    r = Renderer(vol, TransferFunction(opacity=[(100.0, 0.0), (900.0, 0.3)]))
    first = r.render(size=(32, 32))
    t = r.last_timing
    assert t is not None and t.algorithm == "ray-cast"
    assert t.frame_ms > 0 and t.total_ms >= t.frame_ms and t.preprocess_ms >= t.classify_ms > 0
    backend = r.backend
    assert r.memory_bytes > r.prepared.nbytes
    # The same function again: nothing is re-classified.
    classification = r._classification
    r.transfer_function = TransferFunction(opacity=[(100.0, 0.0), (900.0, 0.3)])
    r.render(size=(32, 32))
    assert r._classification is classification and r.backend is backend
    # A new function changes the picture, with the same backend.
    r.transfer_function = TransferFunction(opacity=[(100.0, 0.0), (900.0, 0.9)])
    second = r.render(size=(32, 32))
    assert r.backend is backend and r._classification is not classification
    assert not np.array_equal(first, second)
    assert r.render(size=(32, 32), threads=1).shape == (32, 32, 4)


def test_frame_params_to_native_carries_every_field() -> None:
    from shearcast.render import frame_params

    vol = _smooth_phantom()
    prepared = PreparedVolume.from_volume(vol)
    light = Lighting(ambient=0.1, diffuse=0.6, specular=0.25, shininess=7.0, light=(0, 0, 2))
    cam = Camera(azimuth=40.0)
    fp = frame_params(
        prepared,
        cam,
        mode="isosurface",
        lighting=light,
        shading=False,
        step=0.5,
        max_ray_opacity=0.8,
        threads=3,
        background=(0.1, 0.2, 0.3, 0.5),
        iso_value=450.0,
        crop=(-1e3, 10.0, -1e3, 1e3, -1e3, 1e3),
        clip_plane=(0.0, 1.0, 0.0, 2.0),
        empty_space_skipping=False,
    )
    n = fp.to_native()
    assert (n.mode, n.step, n.max_ray_opacity, n.threads) == ("isosurface", fp.step_mm, 0.8, 3)
    assert n.background == pytest.approx(fp.background) and not n.empty_space_skipping
    assert n.iso_value == pytest.approx(fp.iso_q)
    np.testing.assert_array_equal(n.clip_planes, fp.clip_planes)
    assert n.clip_planes.shape == (7, 4)  # six crop planes and the clip plane
    nl = n.lighting
    assert not nl.enabled
    assert (nl.ambient, nl.diffuse, nl.specular, nl.shininess) == pytest.approx(
        (0.1, 0.6, 0.25, 7.0)
    )
    assert nl.to_light == pytest.approx((0.0, 0.0, 1.0))
    assert nl.to_viewer == pytest.approx(tuple(-cam.view_direction))
    assert fp.to_native() is n  # built once per FrameParams


def test_frame_params_for_another_headlight_equal_a_fresh_build() -> None:
    """The per-frame copy under another camera's headlight (FrameParams._with_directions, the
    Renderer's cache path) is field for field, natively too, what frame_params builds."""
    import dataclasses

    from shearcast.render import frame_params

    prepared = PreparedVolume.from_volume(_smooth_phantom())
    options = dict(mode="composite", step=0.7, max_ray_opacity=0.9, threads=2,
                   background=(0.2, 0.1, 0.0, 1.0), clip_plane=(0.0, 1.0, 0.0, 2.0))
    base = frame_params(prepared, Camera(azimuth=10.0), **options)
    fresh = frame_params(prepared, Camera(azimuth=75.0, elevation=-20.0), **options)
    copy = base._with_directions(fresh.to_light, fresh.to_viewer)
    assert copy.to_light != base.to_light  # the headlight moved with the camera
    for field in dataclasses.fields(fresh):
        a, b = getattr(copy, field.name), getattr(fresh, field.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
        else:
            assert a == b, field.name
    nc, nf = copy.to_native(), fresh.to_native()
    assert nc is not base.to_native()  # its own native object, the base's unchanged
    assert base.to_native().lighting.to_light == pytest.approx(base.to_light)
    assert nc.lighting.to_light == pytest.approx(nf.lighting.to_light)
    assert nc.lighting.to_viewer == pytest.approx(nf.lighting.to_viewer)
    assert (nc.mode, nc.step, nc.max_ray_opacity, nc.threads, nc.background) == (
        nf.mode, nf.step, nf.max_ray_opacity, nf.threads, nf.background)
    np.testing.assert_array_equal(nc.clip_planes, nf.clip_planes)


@pytest.mark.parametrize("algorithm", ["ray-cast", "shear-warp"])
def test_a_camera_sweep_through_one_renderer_equals_fresh_renderers(algorithm: str) -> None:
    """Frames reusing the Renderer's cached options (only the headlight changes per camera)
    are byte for byte the frames of a renderer that sees each camera first."""
    vol = _smooth_phantom()
    tf = TransferFunction(opacity=[(100.0, 0.0), (900.0, 0.6)])
    light = Lighting(ambient=0.2, diffuse=0.6, specular=0.4, shininess=12.0)
    sweep = Renderer(vol, tf, algorithm=algorithm)
    for az in (0.0, 50.0, 130.0, 230.0):
        cam = Camera(azimuth=az, elevation=25.0)
        ours = sweep.render(cam, size=(40, 36), lighting=light)
        first = Renderer(vol, tf, algorithm=algorithm).render(cam, size=(40, 36), lighting=light)
        np.testing.assert_array_equal(ours, first, err_msg=f"{algorithm}, azimuth {az}")


def test_a_single_voxel_fits_the_image_at_zoom_one() -> None:
    # One voxel of spacing (3, 1, 1) is a 1 x 1 x 3 mm slab; seen from the front it is 3 mm
    # tall and must fit in the image (a sphere of radius 0.5 mm cropped it to its middle).
    vol = Volume.from_array(np.full((1, 1, 1), 100, np.int16), spacing=(3.0, 1.0, 1.0))
    tf = TransferFunction(opacity=[(0.0, 1.0)])
    for algorithm in shearcast.available_renderers():
        alpha = shearcast.render(
            vol, tf, size=(33, 33), algorithm=algorithm, shading=False, background=(0, 0, 0, 0)
        )[..., 3]
        rows = np.flatnonzero(alpha.max(axis=1) > 0)
        cols = np.flatnonzero(alpha.max(axis=0) > 0)
        assert rows.size and cols.size, algorithm
        # Nothing touches the image's edges: all of the slab is in view.
        assert rows[0] > 0 and rows[-1] < 32 and cols[0] > 0 and cols[-1] < 32, algorithm
        if algorithm == "ray-cast":
            # 3 mm of the sqrt(11) mm sphere diameter are rows; 1 mm are columns.
            assert rows.size == pytest.approx(33 * 3 / math.sqrt(11), abs=1)
            assert cols.size == pytest.approx(33 * 1 / math.sqrt(11), abs=1)


def test_render_function_matches_renderer_and_composes_over_background() -> None:
    vol = _smooth_phantom()
    tf = TransferFunction(opacity=[(100.0, 0.0), (900.0, 0.3)])
    cam = Camera(elevation=30)
    a = render(vol, tf, camera=cam, size=(40, 30), background=(1.0, 1.0, 1.0))
    assert a.shape == (30, 40, 4) and a.dtype == np.uint8
    b = Renderer(vol, tf).render(cam, size=(40, 30), background=(1.0, 1.0, 1.0, 1.0))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a[0, 0], [255, 255, 255, 255])  # empty corner: background
    clear = render(vol, tf, camera=cam, size=(40, 30), background=(0, 0, 0, 0))
    assert clear[0, 0, 3] == 0 and clear[15, 20, 3] > 0


def test_every_mode_renders_and_shading_changes_composite() -> None:
    vol = _smooth_phantom()
    # Opaque at 0 as well, so minip (the air around the blob) shows something.
    tf = TransferFunction(opacity=[(0.0, 0.3), (100.0, 0.0), (900.0, 0.5)])
    r = Renderer(vol, tf)
    for mode in MODES:
        img = r.render(size=(24, 24), mode=mode, iso_value=400.0, background=(0, 0, 0, 0))
        assert img[..., 3].max() > 0, mode
    lit = r.render(size=(24, 24), lighting=Lighting(ambient=0.1, diffuse=0.9, specular=0.0))
    flat = r.render(size=(24, 24), shading=False)
    assert not np.array_equal(lit, flat)


def test_crop_and_clip_plane_remove_half_the_volume() -> None:
    centre = Volume.from_array(np.zeros((40, 40, 40))).center
    # Keep only the patient's right half (x below the centre): the left marker disappears.
    crop = (-1e3, centre[0], -1e3, 1e3, -1e3, 1e3)
    plane = (-1.0, 0.0, 0.0, centre[0])
    assert _marker(LEFT, Camera()) is not None
    assert _marker(LEFT, Camera(), crop=crop) is None
    assert _marker(LEFT, Camera(), clip_plane=plane) is None
    assert _marker(SUPERIOR, Camera(), crop=crop) is not None
    r = Renderer(_orientation_phantom(), MARKER_TF)
    cropped = r.render_float(size=(48, 48), mode="mip", crop=crop)
    clipped = r.render_float(size=(48, 48), mode="mip", clip_plane=plane)
    np.testing.assert_allclose(cropped, clipped, atol=1e-6)


# -- typed errors ---------------------------------------------------------------------

SMALL = Volume.from_array(np.zeros((4, 4, 4), np.int16))
TF = TransferFunction(opacity=[(0.0, 0.5)])


# -- ray-caster antialiasing ------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["composite", "mip"])
def test_antialias_averages_rays_on_a_subpixel_grid(mode: str) -> None:
    # Independent of the implementation: 2 x 2 rays per pixel are the four renders with the
    # picture moved by a quarter pixel each way (Camera.pan, a fraction of the image side).
    vol = _smooth_phantom()
    tf = TransferFunction(opacity=[(100.0, 0.0), (900.0, 0.6)])
    r = Renderer(vol, tf, algorithm="ray-cast")
    size = 20
    cam = Camera(azimuth=30.0, elevation=20.0)
    point = r.render_float(cam, size=(size, size), mode=mode)
    quarter = 0.25 / size
    shifted = [
        r.render_float(cam.panned(dx, dy), size=(size, size), mode=mode)
        for dx in (-quarter, quarter)
        for dy in (-quarter, quarter)
    ]
    r.backend.antialias = 2  # type: ignore[attr-defined]
    aa = r.render_float(cam, size=(size, size), mode=mode)
    assert aa.shape == (size, size, 4) and aa.dtype == np.float32
    np.testing.assert_allclose(aa, np.mean(shifted, axis=0), atol=2e-4)
    assert np.abs(aa - point).max() > 1e-3  # it is not the point-sampled image


def test_antialias_gives_an_edge_its_coverage() -> None:
    # A uniform slab seen head-on whose side edge crosses pixels: 4 x 4 rays per pixel give
    # each edge pixel the fraction of it the slab covers (a multiple of 1/4 along x here).
    a = np.zeros((4, 9, 8), dtype=np.int16)
    a[:, :, :5] = 1000
    vol = Volume.from_array(a, spacing=(1.0, 1.0, 1.0))
    tf = TransferFunction(opacity=[(0.0, 0.0), (1.0, 1.0), (1000.0, 1.0)])
    r = Renderer(vol, tf, algorithm="ray-cast")
    cam = Camera(elevation=89.999)  # looking down the z axis
    one = r.render_float(cam, size=(24, 24), shading=False, max_ray_opacity=1.0)[..., 3]
    r.backend.antialias = 4  # type: ignore[attr-defined]
    aa = r.render_float(cam, size=(24, 24), shading=False, max_ray_opacity=1.0)[..., 3]
    assert set(np.unique(np.round(one, 3))) <= {0.0, 1.0}
    fractional = aa[(aa > 0.01) & (aa < 0.99)]
    assert fractional.size > 0
    assert np.isclose(aa.sum(), one.sum(), rtol=0.15)  # the same area, spread over the edge


def test_antialias_bad_values_and_size_limit() -> None:
    r = Renderer(_smooth_phantom(), TransferFunction.preset("mip"), algorithm="ray-cast")
    for bad in (0, 9, 1.5, True, "2"):
        with pytest.raises(ParameterError, match="antialias"):
            r.backend.antialias = bad  # type: ignore[attr-defined]
    r.backend.antialias = 8  # type: ignore[attr-defined]
    with pytest.raises(ParameterError, match="16384"):
        r.render(size=(4096, 8), mode="mip")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"size": (0, 10)},
        {"size": (100000, 100000)},
        {"size": (math.nan, 10)},
        {"mode": "xray"},
        {"mode": "isosurface"},
        {"step": math.nan},
        {"step": 0.0},
        {"step": -1.0},
        {"step": 1e6},
        {"max_ray_opacity": 0.0},
        {"max_ray_opacity": 1.5},
        {"threads": 0},
        {"threads": 2.5},
        {"background": (2.0, 0.0, 0.0)},
        {"background": (0.0, 0.0)},
        {"iso_value": math.nan, "mode": "isosurface"},
        {"crop": (0, 1, 0, 1, 0)},
        {"crop": (1, 0, 0, 1, 0, 1)},
        {"clip_plane": (0, 0, 0, 1)},
        {"clip_plane": (1, 0, math.nan, 1)},
        {"algorithm": "marching-ants"},
        {"camera": "anterior"},
        {"lighting": {"ambient": 1}},
    ],
)
def test_bad_parameters_raise_parameter_error(kwargs: dict[str, object]) -> None:
    with pytest.raises(ParameterError):
        render(SMALL, TF, **kwargs)  # type: ignore[arg-type]


def test_error_messages_list_valid_choices() -> None:
    with pytest.raises(ParameterError, match="composite, mip, minip, average, isosurface"):
        render(SMALL, TF, mode="xray")
    with pytest.raises(ParameterError, match="ray-cast"):
        Renderer(SMALL, TF, algorithm="nope")
    r = Renderer(SMALL, TF)
    with pytest.raises(ParameterError, match="ray-cast"):
        r.algorithm = "nope"
    assert r.algorithm == "ray-cast"
    with pytest.raises(ParameterError, match="transfer_function"):
        r.transfer_function = "ct-bone"  # type: ignore[assignment]
    with pytest.raises(ParameterError, match="unknown render option"):
        r.render_float(size=(8, 8), stepp=1.0)


def test_empty_transfer_function_and_nan_volume() -> None:
    with pytest.raises(ParameterError):
        TransferFunction(opacity=[])
    with pytest.raises(VolumeError):
        render(Volume.from_array(np.full((3, 3, 3), np.nan)), TF)
    with pytest.raises(shearcast.ShearcastError):
        Lighting(ambient=-1.0)


def test_import_shearcast_stays_light() -> None:
    import subprocess
    import sys

    code = (
        "import sys, shearcast; heavy = [m for m in sys.modules if m.split('.')[0] in "
        "('PySide6', 'pydicom', 'SimpleITK', 'PIL', 'imageio')]; print(heavy); assert not heavy"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd="/")


# -- backends that compose over the background themselves -------------------------------------


class _FusedBackend:
    """A flat premultiplied colour; ``render_rgba8`` composes it (or returns ``bad``)."""

    name = "fused"
    modes = ("composite",)
    projections = ("parallel",)
    bad: np.ndarray | None = None

    def __init__(self, prepared: PreparedVolume) -> None:
        self.calls: list[str] = []

    def set_transfer_function(self, classification: object) -> None:
        pass

    def render(self, view: object, params: object) -> np.ndarray:
        self.calls.append("render")
        rgba = np.array([0.2, 0.1, 0.05, 0.5], np.float32)
        return np.broadcast_to(rgba, (view.height, view.width, 4)).copy()  # type: ignore[attr-defined]

    def render_rgba8(self, view: object, params: object) -> np.ndarray:
        self.calls.append("render_rgba8")
        if self.bad is not None:
            return self.bad
        image = self.render(view, params)
        self.calls.pop()
        return compose(image, params.background)  # type: ignore[attr-defined]

    @property
    def memory_bytes(self) -> int:
        return 0


def test_renderer_uses_a_backends_render_rgba8_and_falls_back_without() -> None:
    from shearcast.errors import RenderError
    from shearcast.renderers import register_renderer, unregister_renderer

    register_renderer("fused-test", _FusedBackend, replace=True)  # type: ignore[arg-type]
    try:
        vol = _smooth_phantom()
        tf = TransferFunction(opacity=[(100.0, 0.0), (900.0, 0.3)])
        r = Renderer(vol, tf, algorithm="fused-test")
        bg = (0.1, 0.9, 0.3, 0.6)
        img = r.render(size=(9, 7), background=bg)
        backend = r.backend
        assert backend.calls == ["render_rgba8"]  # type: ignore[attr-defined]
        assert np.array_equal(img, compose(r.render_float(size=(9, 7)), bg))
        assert backend.calls == ["render_rgba8", "render"]  # type: ignore[attr-defined]
        t = r.last_timing
        assert t is not None and t.compose_ms == 0.0
        # A composed result must be uint8 of the frame's shape.
        backend.bad = np.zeros((7, 9, 4), np.float32)  # type: ignore[attr-defined]
        with pytest.raises(RenderError, match="uint8"):
            r.render(size=(9, 7))
        backend.bad = np.zeros((7, 8, 4), np.uint8)  # type: ignore[attr-defined]
        with pytest.raises(RenderError, match="shape"):
            r.render(size=(9, 7))
    finally:
        unregister_renderer("fused-test")
    # A backend without render_rgba8: render + compose, timed as compositing.
    register_renderer("float-test", _FloatOnlyBackend, replace=True)  # type: ignore[arg-type]
    try:
        r = Renderer(_smooth_phantom(), tf, algorithm="float-test")
        assert not hasattr(r.backend, "render_rgba8")
        img = r.render(size=(9, 7), background=bg)
        assert r.backend.calls == ["render"]  # type: ignore[attr-defined]
        t = r.last_timing
        assert t is not None and t.compose_ms > 0.0
        assert np.array_equal(img, compose(r.render_float(size=(9, 7)), bg))
    finally:
        unregister_renderer("float-test")


@pytest.mark.parametrize("algorithm", ["ray-cast", "shear-warp", "fused-test", "float-test"])
def test_render_into_out_writes_the_same_frame(algorithm: str) -> None:
    from shearcast.renderers import register_renderer, unregister_renderer

    register_renderer("fused-test", _FusedBackend, replace=True)  # type: ignore[arg-type]
    register_renderer("float-test", _FloatOnlyBackend, replace=True)  # type: ignore[arg-type]
    try:
        vol = _smooth_phantom()
        tf = TransferFunction(opacity=[(100.0, 0.0), (900.0, 0.3)])
        r = Renderer(vol, tf, algorithm=algorithm)
        bg = (0.1, 0.9, 0.3, 0.6)
        out = np.full((21, 37, 4), 7, np.uint8)
        for cam in (Camera(azimuth=30.0), Camera(azimuth=200.0, elevation=-40.0)):
            fresh = r.render(cam, size=(37, 21), background=bg)
            got = r.render(cam, size=(37, 21), background=bg, out=out)
            assert got is out
            assert np.array_equal(out, fresh)
        if algorithm in ("ray-cast", "shear-warp"):
            assert np.array_equal(
                render(vol, tf, algorithm=algorithm, size=(37, 21), out=out),
                render(vol, tf, algorithm=algorithm, size=(37, 21)),
            )
        bad = [
            np.zeros((21, 37, 4), np.float32),  # dtype
            np.zeros((37, 21, 4), np.uint8),  # shape (w, h swapped)
            np.zeros((21, 37, 8), np.uint8)[..., ::2],  # not C-contiguous
            [[0]],  # not an array
        ]
        ro = np.zeros((21, 37, 4), np.uint8)
        ro.flags.writeable = False
        bad.append(ro)
        for b in bad:
            with pytest.raises(ParameterError, match="out must"):
                r.render(size=(37, 21), out=b)  # type: ignore[arg-type]
    finally:
        unregister_renderer("fused-test")
        unregister_renderer("float-test")


def test_native_render_rgba8_into_checks_its_array() -> None:
    # The native entry point checks what it writes into, whoever calls it.
    r = Renderer(_smooth_phantom(), TransferFunction(opacity=[(100.0, 0.0), (900.0, 0.3)]))
    r.render(size=(8, 6))
    view = Camera().view_spec(r.volume, (8, 6)).to_native()
    params = _native.RenderParams()
    for b in (np.zeros((6, 8, 4), np.float32), np.zeros((8, 6, 4), np.uint8)):
        with pytest.raises(ParameterError, match="out must have"):
            r.backend._native.render_rgba8_into(view, params, b)  # type: ignore[attr-defined]
    ro = np.zeros((6, 8, 4), np.uint8)
    ro.flags.writeable = False
    with pytest.raises(ParameterError, match="writeable"):
        r.backend._native.render_rgba8_into(view, params, ro)  # type: ignore[attr-defined]


class _FloatOnlyBackend(_FusedBackend):
    """_FusedBackend without ``render_rgba8``."""

    render_rgba8 = property()  # type: ignore[assignment]  # hasattr() is False


@pytest.mark.parametrize("antialias", [1, 2])
@pytest.mark.parametrize(
    "background", [(0.0, 0.0, 0.0, 1.0), (0.1, 0.9, 0.3, 0.6), (1.0, 1.0, 1.0, 0.0)]
)
def test_ray_caster_rgba8_frames_are_the_composed_float_frames(
    antialias: int, background: tuple[float, ...]
) -> None:
    # The native caster composes each tile as it finishes it: the same bytes as composing its
    # float frame, for every mode, both projections, a crop box that empties the frame and
    # sizes that are not multiples of the 16-pixel tiles.
    vol = _smooth_phantom()
    rc = Renderer(vol, TransferFunction(opacity=[(100.0, 0.0), (900.0, 0.3)]))
    rc.backend.antialias = antialias  # type: ignore[attr-defined]
    for cam in (Camera(azimuth=30.0), Camera(elevation=50.0, projection="perspective")):
        for mode in ("composite", "mip", "average", "isosurface"):
            kw: dict[str, Any] = {"mode": mode}
            if mode == "isosurface":
                kw["iso_value"] = 500.0
            for size in ((37, 21), (16, 16)):
                img = rc.render(cam, size=size, background=background, threads=3, **kw)
                ref = compose(rc.render_float(cam, size=size, threads=1, **kw), background)
                np.testing.assert_array_equal(img, ref, err_msg=f"{cam} {mode} {size}")
    empty = rc.render(size=(20, 18), background=background, crop=(0, 1, 0, 1, 0, 1e-9))
    ref = compose(np.zeros((18, 20, 4), np.float32), background)
    assert np.array_equal(empty, ref)


def _compose_reference(image: np.ndarray, background: tuple[float, ...]) -> np.ndarray:
    """compose.hpp's formula in float32, the general (un-premultiplying) form for every pixel."""
    f32 = np.float32

    def clamp01(v: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(np.nan_to_num(v, nan=0.0, posinf=np.inf), f32(0)), f32(1))

    ba = f32(background[3])
    bg = [f32(background[c]) * ba for c in range(3)]
    a = clamp01(image[..., 3])
    t = f32(1) - a
    alpha = a + t * ba
    with np.errstate(divide="ignore"):
        inv = np.where(
            alpha >= 1,
            f32(1),
            np.where(alpha > 0, f32(1) / np.where(alpha > 0, alpha, f32(1)), f32(0)),
        )
    out = np.empty(image.shape, np.uint8)
    for c in range(3):
        with np.errstate(invalid="ignore"):  # inf * 0 is NaN, which clamps to 0
            v = (image[..., c] + t * bg[c]) * inv.astype(np.float32)
        out[..., c] = (clamp01(v) * f32(255) + f32(0.5)).astype(np.int32)
    out[..., 3] = (clamp01(alpha) * f32(255) + f32(0.5)).astype(np.int32)
    return out


@pytest.mark.parametrize(
    "background",
    [(0.0, 0.0, 0.0, 1.0), (0.3, 0.8, 1.0, 1.0), (0.0, 0.0, 0.0, 0.0), (0.2, 0.5, 0.9, 0.4)],
)
def test_compose_is_the_float32_formula(background: tuple[float, ...]) -> None:
    # Every alpha near 0, 1/2 and 1 (where an opaque background's A' = a + (1 - a) must be
    # exactly 1), random colours, out-of-range and non-finite values, an odd pixel count.
    rng = np.random.default_rng(5)
    a = np.concatenate(
        [
            np.float32(0.5) + np.arange(-300, 300, dtype=np.float32) * np.float32(2**-24),
            np.float32(1) - np.arange(0, 300, dtype=np.float32) * np.float32(2**-24),
            np.arange(0, 300, dtype=np.float32) * np.float32(2**-20),
            rng.random(20_000, dtype=np.float32),
            np.array([-0.5, 1.5, np.nan, np.inf, -np.inf, -0.0], np.float32),
        ]
    )
    img = np.empty((1, a.size, 4), np.float32)
    img[0, :, 3] = a
    img[0, :, :3] = rng.random((a.size, 3), dtype=np.float32) * np.clip(a, 0, 1)[:, None]
    img[0, -8:, :3] = np.array([np.nan, np.inf, -1.0], np.float32)
    img = img[:, : img.shape[1] - (img.shape[1] % 4 == 0), :]  # not a multiple of 4
    assert np.array_equal(compose(img, background), _compose_reference(img, background))


def test_skipping_gives_the_image_of_no_skipping_on_the_sample_ct(sample_ct_dir: Path) -> None:
    # Parallel composite and isosurface frames start and end each ray at the interval of the
    # visible blocks it can meet (an object-order pass); that must never drop a visible
    # sample: views from several sides, steps, crop boxes and clip planes that cut through the
    # head (rays starting inside visible blocks), perspective, thread counts.
    vol = shearcast.load(sample_ct_dir)
    tf = TransferFunction(
        opacity=[(-1024, 0), (-100, 0), (40, 0.02), (150, 0.02), (300, 0.25), (700, 0.8)],
        color=[(-1024, (0, 0, 0)), (150, (0.9, 0.65, 0.5)), (700, (1, 1, 1))],
    )
    r = Renderer(vol, tf, algorithm="ray-cast")
    centre = np.asarray(vol.affine)[:3, :3] @ (np.array(vol.array.shape[::-1]) / 2.0)
    centre += np.asarray(vol.affine)[:3, 3]
    cuts: list[dict[str, object]] = [
        {},
        {"crop": (centre[0] - 1e4, centre[0] + 9.3, -1e4, 1e4, -1e4, centre[2] + 2.0)},
        {"clip_plane": (0.3, -0.8, 0.5, -float(np.dot((0.3, -0.8, 0.5), centre)) + 3.1)},
    ]
    misses = 0
    for i, (az, el, proj) in enumerate(
        (
            (0, 0, "parallel"),
            (35, 15, "parallel"),
            (120, -50, "parallel"),
            (260, 80, "parallel"),
            (75, 20, "perspective"),
        )
    ):
        cam = Camera(azimuth=az, elevation=el, projection=proj)
        for mode in ("composite", "isosurface"):
            for cut in cuts:
                kw = dict(mode=mode, step=(1.0, 0.6, 2.2)[i % 3], threads=1 + i % 3, **cut)
                if mode == "isosurface":
                    kw["iso_value"] = 300.0
                skip = r.render_float(cam, size=(61, 64), **kw)
                full = r.render_float(cam, size=(61, 64), empty_space_skipping=False, **kw)
                np.testing.assert_array_equal(skip, full)
                assert skip[..., 3].max() > 0.5
                misses += int((skip[..., 3] == 0).sum())
    assert misses > 1000  # rays that meet no visible block
