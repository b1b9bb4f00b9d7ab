# SPDX-License-Identifier: BSD-3-Clause
"""The shear-warp's 2D warp against an independent, unoptimised numpy reference.

The native warp (``native/src/warp.cpp``) has fast paths: an interval of interior taps found
per row, per-row-pair extents of the non-zero columns so that taps over empty pixels are
skipped, a pyramid of 2x box levels for strong minification and, in the 8-bit variant, only
the reachable span of each row composed (the rest is the background word). Each of them may
skip work only where the result is zero; a cut that is a little too eager changes a handful of
pixels at the volume's outline (it happened once: 18 pixels of one view, found by hashing
frames build against build, not by a test). Here every output pixel is computed the slow way,
tap by tap, from the documented rules (``native/include/shearcast/warp.hpp``): the same float32
operations in the same order, so the two must agree to the last bit, and the test allows
1e-6 only so that it does not depend on that.

The intermediate images are synthetic but shaped like real ones: content with ragged row
ends, single pixels at a row's ends, empty rows and columns, mostly empty surroundings. The
homographies are the real ones of ``ShearWarp.factorization`` over a sweep of parallel and
perspective views, plus plain affine maps from strong magnification to the pyramid's minification.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import shearcast
from shearcast import Camera, ParameterError, Renderer, TransferFunction, Volume, _native
from shearcast.render import compose

F32 = np.float32
GRID_EDGE = F32(1e-3)  # kGridEdge: taps this far outside the sample grid still count
PYRAMID_FOOTPRINT = 3.0  # kPyramidFootprint
MAX_TAPS = 8
TOLERANCE = 1e-6


# -- the reference ----------------------------------------------------------------------


def _apply(g: np.ndarray, px: float, py: float) -> tuple[float, float] | None:
    h = g[2, 0] * px + g[2, 1] * py + g[2, 2]
    if not h > 0.0:
        return None
    x = (g[0, 0] * px + g[0, 1] * py + g[0, 2]) / h
    return x, (g[1, 0] * px + g[1, 1] * py + g[1, 2]) / h


def _footprint(g: np.ndarray, width: int, height: int) -> tuple[float, float]:
    """Largest length of one output pixel's step along x and along y, in source pixels, over
    the image's corners and centre."""
    lx = ly = 0.0
    for px, py in ((0, 0), (width - 1.0, 0), (0, height - 1.0), (width - 1.0, height - 1.0),
                   (0.5 * width, 0.5 * height)):
        p0, p1, p2 = _apply(g, px, py), _apply(g, px + 1.0, py), _apply(g, px, py + 1.0)
        if p0 is None or p1 is None or p2 is None:
            continue
        lx = max(lx, math.hypot(p1[0] - p0[0], p1[1] - p0[1]))
        ly = max(ly, math.hypot(p2[0] - p0[0], p2[1] - p0[1]))
    return lx, ly


def _taps(length: float) -> int:
    return min(MAX_TAPS, max(1, math.ceil(length - 1e-6)))


def _is_affine(g: np.ndarray) -> bool:
    return bool(g[2, 0] == 0.0 and g[2, 1] == 0.0 and g[2, 2] == 1.0)


def _downsample2(src: np.ndarray) -> np.ndarray:
    """One 2x box level: the mean of each 2x2 block, pixels beyond the image counting zero."""
    h, w = src.shape[:2]
    padded = np.zeros((h + h % 2, w + w % 2, 4), F32)
    padded[:h, :w] = src
    r0, r1 = padded[0::2], padded[1::2]
    k1 = np.full((r0.shape[0], 1, 1), F32(0.25))
    if h % 2:
        k1[-1] = F32(0.0)
    return F32(0.25) * (r0[:, 0::2] + r0[:, 1::2]) + k1 * (r1[:, 0::2] + r1[:, 1::2])


def _halved(g: np.ndarray) -> np.ndarray:
    """The map to the next level's coordinates X' = (X - 1/2) / 2."""
    h = g.copy()
    h[0] = 0.5 * g[0] - 0.25 * g[2]
    h[1] = 0.5 * g[1] - 0.25 * g[2]
    return h


def _bilinear(src: np.ndarray, x: np.ndarray, y: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """acc plus the bilinear tap at (x, y) (float32 arrays), zero off the sample grid."""
    h, w = src.shape[:2]
    on_grid = (x >= -GRID_EDGE) & (y >= -GRID_EDGE) & (x <= F32(w - 1) + GRID_EDGE) & (
        y <= F32(h - 1) + GRID_EDGE)
    x = np.where(on_grid, x, F32(0.0))
    y = np.where(on_grid, y, F32(0.0))
    x0 = (x + F32(1.0)).astype(np.int64) - 1
    y0 = (y + F32(1.0)).astype(np.int64) - 1
    fx = x - x0.astype(F32)
    fy = y - y0.astype(F32)
    one = F32(1.0)
    wts = [(one - fx) * (one - fy), fx * (one - fy), (one - fx) * fy, fx * fy]
    corners = []
    for c in range(4):
        xx, yy = x0 + (c & 1), y0 + (c >> 1)
        inside = (xx >= 0) & (yy >= 0) & (xx < w) & (yy < h)
        pix = src[np.clip(yy, 0, h - 1), np.clip(xx, 0, w - 1)]
        corners.append((inside, wts[c][..., None] * pix))
    interior = corners[0][0] & corners[1][0] & corners[2][0] & corners[3][0]
    # All four neighbours: acc + (((w0 p0 + w1 p1) + w2 p2) + w3 p3). At the outline: each
    # existing corner added to acc in turn.
    whole = acc + (((corners[0][1] + corners[1][1]) + corners[2][1]) + corners[3][1])
    edge = acc.copy()
    for inside, term in corners:
        edge = np.where(inside[..., None], edge + term, edge)
    out = np.where(interior[..., None], whole, edge)
    return np.where(on_grid[..., None], out, acc)


def reference_warp(src: np.ndarray, g: np.ndarray, size: tuple[int, int], *,
                   prefilter: bool = True) -> np.ndarray:
    """Warp premultiplied float32 ``src`` (h, w, 4) to ``size`` = (width, height): output pixel
    centre (px, py) maps through the homography ``g`` to the source's sample grid."""
    width, height = size
    level, lg = src, np.array(g, np.float64)
    tx = ty = 1
    if prefilter:
        lx, ly = _footprint(lg, width, height)
        while (_is_affine(g) and lx >= PYRAMID_FOOTPRINT and ly >= PYRAMID_FOOTPRINT
               and level.shape[0] >= 2 and level.shape[1] >= 2):
            level, lg = _downsample2(level), _halved(lg)
            lx, ly = _footprint(lg, width, height)
        tx, ty = _taps(lx), _taps(ly)
    px = np.arange(width, dtype=np.float64)[None, :]
    py = np.arange(height, dtype=np.float64)[:, None]
    acc = np.zeros((height, width, 4), F32)
    for sy in range(ty):
        oy = py + (sy + 0.5) / ty - 0.5
        for sx in range(tx):
            ox = (sx + 0.5) / tx - 0.5
            x0 = lg[0, 0] * ox + lg[0, 1] * oy + lg[0, 2]
            y0 = lg[1, 0] * ox + lg[1, 1] * oy + lg[1, 2]
            if _is_affine(lg):
                x, y = x0 + px * lg[0, 0], y0 + px * lg[1, 0]
                ahead = np.ones((height, width), bool)
            else:
                hh = (lg[2, 0] * ox + lg[2, 1] * oy + lg[2, 2]) + px * lg[2, 0]
                ahead = hh > 0.0
                inv = 1.0 / np.where(ahead, hh, 1.0)
                x, y = (x0 + px * lg[0, 0]) * inv, (y0 + px * lg[1, 0]) * inv
            x32 = np.where(ahead, x, -1e9).astype(F32)
            y32 = np.where(ahead, y, -1e9).astype(F32)
            acc = _bilinear(level, x32, y32, acc)
    if tx * ty > 1:
        acc = acc * (F32(1.0) / F32(tx * ty))
    return acc


# -- synthetic intermediate images ------------------------------------------------------------


def _intermediate(width: int, height: int, seed: int) -> np.ndarray:
    """Premultiplied RGBA content shaped like an intermediate image: a blob whose rows end
    raggedly, lone pixels at some rows' ends, empty rows, zero around it."""
    rng = np.random.default_rng(seed)
    img = np.zeros((height, width, 4), F32)
    cy, cx = 0.5 * (height - 1), 0.5 * (width - 1)
    ry, rx = 0.42 * height, 0.40 * width
    for y in range(height):
        t = (y - cy) / ry
        if abs(t) >= 1.0 or rng.random() < 0.06:
            continue  # outside the blob, or an empty row inside it
        half = rx * math.sqrt(1.0 - t * t)
        lo = round(cx - half + int(rng.integers(-3, 4)))
        hi = round(cx + half + int(rng.integers(-3, 4)))
        lo, hi = max(lo, 0), min(hi, width - 1)
        if lo > hi:
            continue
        n = hi - lo + 1
        alpha = rng.uniform(0.05, 1.0, n).astype(F32)
        img[y, lo:hi + 1, 3] = alpha
        img[y, lo:hi + 1, :3] = alpha[:, None] * rng.uniform(0.0, 1.0, (n, 3)).astype(F32)
        if rng.random() < 0.3:  # a lone pixel beyond the row's end (a thin surface's tip)
            far = min(width - 1, hi + int(rng.integers(2, 9)))
            img[y, far] = (0.5, 0.4, 0.3, 0.9)
    # A few pixels on the image's border rows and columns, where the checked taps run.
    img[0, width // 3] = (0.2, 0.2, 0.2, 0.3)
    img[height - 1, (2 * width) // 3] = (0.1, 0.3, 0.2, 0.6)
    img[height // 2, 0] = (0.3, 0.1, 0.1, 0.4)
    img[height // 3, width - 1] = (0.05, 0.05, 0.05, 1.0)
    return img


def _volume() -> Volume:
    """A small anisotropic box, for the factorizations' homographies (its content is unused)."""
    q = np.zeros((34, 41, 47), np.int16)
    q[5:-5, 6:-6, 7:-7] = 800
    return Volume.from_array(q, spacing=(2.0, 0.9, 0.7))


TF = TransferFunction(opacity=[(100.0, 0.0), (900.0, 0.5)])


def _view_cases() -> list[tuple[str, Camera, tuple[int, int]]]:
    cases = []
    for az in range(0, 360, 45):
        for el in (-80, -15, 40):
            for size in ((97, 97), (256, 256), (48, 80)):
                cases.append((f"az{az}-el{el}-{size[0]}x{size[1]}",
                              Camera(azimuth=az, elevation=el), size))
    for az in (0, 30, 90, 200):
        cases.append((f"persp-az{az}", Camera(azimuth=az, elevation=20, projection="perspective",
                                              zoom=1.3), (128, 112)))
    cases.append(("zoomed-in", Camera(azimuth=33, elevation=12, zoom=4.0), (200, 160)))
    return cases


VIEW_CASES = _view_cases()


@pytest.fixture(scope="module")
def shear_warp() -> tuple[Volume, object]:
    vol = _volume()
    return vol, Renderer(vol, TF, algorithm="shear-warp").backend._native  # type: ignore[attr-defined]


def _assert_matches(ours: np.ndarray, ref: np.ndarray, what: str) -> None:
    assert ours.shape == ref.shape
    err = np.abs(ours.astype(np.float64) - ref)
    worst = np.unravel_index(int(np.argmax(err)), err.shape)
    assert float(err.max()) <= TOLERANCE, (
        f"{what}: {int((err.max(axis=-1) > TOLERANCE).sum())} pixels differ, worst "
        f"{float(err.max()):.3g} at {worst[:2]}: ours {ours[worst[:2]]}, "
        f"reference {ref[worst[:2]]}")


@pytest.mark.parametrize(("name", "camera", "size"), VIEW_CASES, ids=[c[0] for c in VIEW_CASES])
def test_warp_matches_reference_on_real_factorizations(
    shear_warp: tuple[Volume, object], name: str, camera: Camera, size: tuple[int, int]
) -> None:
    vol, native = shear_warp
    for supersample in (1.0, 0.0):
        native.supersample = supersample  # type: ignore[attr-defined]
        f = native.factorization(camera.view_spec(vol, size).to_native())  # type: ignore[attr-defined]
        iw, ih = f["intermediate_size"]
        g = np.asarray(f["warp"])
        assert _is_affine(g) == (camera.projection == "parallel")
        src = _intermediate(iw, ih, seed=len(name) + iw)
        for prefilter in (True, False):
            ref = reference_warp(src, g, size, prefilter=prefilter)
            ours = _native.warp_image(src, g, size, prefilter, 2)
            _assert_matches(ours, ref, f"{name}, S={supersample}, prefilter={prefilter}")
            # The 8-bit warp composes as it goes and writes the background word where its
            # rows' spans end: byte for byte the composite of the reference.
            for bg in ((0.0, 0.0, 0.0, 1.0), (0.2, 0.5, 0.9, 0.0)):
                ours8 = _native.warp_image_rgba8(src, g, size, bg, prefilter, 2)
                np.testing.assert_array_equal(ours8, compose(ref.astype(F32), bg),
                                              err_msg=f"{name}, S={supersample}, rgba8 over {bg}")


def _affine(scale: float, angle_deg: float, src_size: tuple[int, int],
            dst_size: tuple[int, int]) -> np.ndarray:
    """Output pixel -> source: rotate by `angle` and scale by `scale` source pixels per output
    pixel about the two images' centres."""
    a = math.radians(angle_deg)
    lin = scale * np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    c_dst = 0.5 * (np.array(dst_size, np.float64) - 1)
    c_src = 0.5 * (np.array(src_size, np.float64) - 1)
    g = np.eye(3)
    g[:2, :2] = lin
    g[:2, 2] = c_src - lin @ c_dst
    return g


AFFINE_CASES = [
    (s, a) for s in (0.37, 1.0, 1.6, 2.5, 3.2, 7.0) for a in (0.0, 17.0, 90.0, 135.0, 301.0)
]


@pytest.mark.parametrize(("scale", "angle"), AFFINE_CASES)
def test_warp_matches_reference_from_magnification_to_pyramid(scale: float, angle: float) -> None:
    src_size, dst_size = (181, 143), (96, 77)
    src = _intermediate(*src_size, seed=int(10 * scale + angle))
    g = _affine(scale, angle, src_size, dst_size)
    ref = reference_warp(src, g, dst_size)
    ours = _native.warp_image(src, g, dst_size, True, 1)
    _assert_matches(ours, ref, f"scale {scale}, angle {angle}")
    bg = (1.0, 1.0, 1.0, 1.0)
    np.testing.assert_array_equal(_native.warp_image_rgba8(src, g, dst_size, bg, True, 3),
                                  compose(ref, bg))


def test_reference_warp_is_sensitive_to_the_edge_pixels() -> None:
    """The comparison can fail: moving a lone pixel at a row's end changes the warped image
    (so a warp that skipped such pixels would be caught), and the reference is not zero."""
    src = _intermediate(120, 90, seed=3)
    g = _affine(1.3, 25.0, (120, 90), (100, 100))
    ref = reference_warp(src, g, (100, 100))
    assert float(ref[..., 3].max()) > 0.5
    rows = np.nonzero(src[..., 3].any(axis=1))[0]
    y = int(rows[len(rows) // 2])
    last = int(np.nonzero(src[y, :, 3])[0][-1])
    moved = src.copy()
    moved[y, last] = 0.0
    assert np.abs(reference_warp(moved, g, (100, 100)) - ref).max() > 1e-3


def test_warp_is_thread_count_independent() -> None:
    src = _intermediate(301, 257, seed=11)
    for g, size in ((_affine(0.8, 33.0, (301, 257), (350, 330)), (350, 330)),
                    (_affine(4.1, 61.0, (301, 257), (70, 66)), (70, 66))):
        one = _native.warp_image(src, g, size, True, 1)
        for threads in (2, 3, 0):
            np.testing.assert_array_equal(_native.warp_image(src, g, size, True, threads), one)


def test_warp_rejects_bad_input() -> None:
    src = np.zeros((8, 9, 4), F32)
    g = np.eye(3)
    with pytest.raises(ParameterError, match="finite"):
        _native.warp_image(src, np.full((3, 3), np.nan), (4, 4))
    with pytest.raises(ParameterError, match=r"1\.\.16384"):
        _native.warp_image(src, g, (0, 4))
    with pytest.raises(ParameterError, match=r"1\.\.16384"):
        _native.warp_image(src, g, (4, 100_000))
    with pytest.raises(ParameterError, match="threads"):
        _native.warp_image(src, g, (4, 4), True, -1)
    with pytest.raises(shearcast.ShearcastError):
        _native.warp_image(np.zeros((8, 9, 3), F32), g, (4, 4))
    with pytest.raises(shearcast.ShearcastError):
        _native.warp_image(src.astype(np.float64), g, (4, 4))
    with pytest.raises(ParameterError, match="empty"):
        _native.warp_image(np.zeros((0, 9, 4), F32), g, (4, 4))
    with pytest.raises(ParameterError):
        _native.warp_image_rgba8(src, g, (4, 4), (2.0, 0.0, 0.0, 1.0))
