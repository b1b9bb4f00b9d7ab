# SPDX-License-Identifier: BSD-3-Clause
"""What the ray caster's gradient records cost in image quality (docs/benchmarks.md, "Session 6").

Usage::

    .venv-dev/bin/python bench/raycast_gradient_quality.py encodings
    .venv-dev/bin/python bench/raycast_gradient_quality.py reference
    .venv-dev/bin/python bench/raycast_gradient_quality.py save FILE.npz
    .venv-dev/bin/python bench/raycast_gradient_quality.py psnr A.npz B.npz

* ``encodings``: candidate per-voxel gradient encodings emulated in the numpy reference
  renderer (``shearcast.reference``): its float gradients are replaced by encoded and decoded
  ones (octahedral directions on an n x n grid, lengths in steps of 1/s octave over the given
  number of levels, or unit normals), then the CT and MR of ``tests/test_reference.py`` are
  rendered from two views; prints the mean and 99th-percentile error against the unencoded
  reference (worst channel), the quantities that test bounds.
* ``reference``: the native ray caster against the reference on the shaded composite and
  isosurface cases of ``tests/test_reference.py`` (which asserts mean <= 0.002, p99 <= 0.02).
* ``save`` / ``psnr``: the ray caster's 8-bit images of ``bench_raycast.py``'s renderer (the
  sample CT and its 512x512x300 upsampling; azimuths 0, 30, 90, 150, 240; 256^2 and 512^2)
  saved by one build, compared with another's: PSNR, largest difference, share of pixels that
  differ and that differ by more than 2 levels. To compare with an earlier commit, install it
  beside the dev build (``git archive REV | tar -x -C /tmp/rev && .venv-dev/bin/pip install
  --no-deps --no-build-isolation --target /tmp/rev-site /tmp/rev``) and run ``save`` with
  ``SHEARCAST_SITE=/tmp/rev-site``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT / "tests"))

import _common  # noqa: E402, F401  (honours SHEARCAST_SITE before shearcast is imported)
import numpy as np  # noqa: E402  (after the path set-up above)

AZIMUTHS = (0, 30, 90, 150, 240)
SIZES = (256, 512)


def _volumes() -> list[tuple[str, Any, Any]]:
    from test_reference import _downsample

    import shearcast
    from shearcast import TransferFunction

    ct = _downsample(shearcast.load(ROOT / "sample_data" / "ct_head_phantom_philips"), (1, 4, 4))
    mr = _downsample(shearcast.load(ROOT / "sample_data" / "mr_brain_t1_siemens_sag"), (1, 2, 2))
    return [
        ("CT", ct, TransferFunction.preset("ct-bone")),
        ("MR", mr, TransferFunction.preset("mr-default", volume=mr)),
    ]


def _errors(actual: np.ndarray, expected: np.ndarray) -> tuple[float, float]:
    d = np.abs(np.asarray(actual, np.float64) - expected).reshape(-1, 4)
    return float(d.mean(0).max()), float(np.percentile(d, 99, axis=0).max())


def _octahedral(g: np.ndarray, side: int) -> np.ndarray:
    """Unit directions of g on the side x side octahedral grid (cell centres); 0 for g = 0."""
    l1 = np.abs(g).sum(-1, keepdims=True)
    ok = l1[..., 0] > 0
    p = g / np.where(l1 > 0, l1, 1)
    px, py, pz = p[..., 0], p[..., 1], p[..., 2]
    fx = np.where(pz < 0, (1 - np.abs(py)) * np.sign(px), px)
    fy = np.where(pz < 0, (1 - np.abs(px)) * np.sign(py), py)
    ix = np.clip(np.floor((fx + 1) * side / 2), 0, side - 1)
    iy = np.clip(np.floor((fy + 1) * side / 2), 0, side - 1)
    dx, dy = (ix + 0.5) * 2 / side - 1, (iy + 0.5) * 2 / side - 1
    dz = 1 - np.abs(dx) - np.abs(dy)
    ddx = np.where(dz < 0, (1 - np.abs(dy)) * np.sign(dx), dx)
    ddy = np.where(dz < 0, (1 - np.abs(dx)) * np.sign(dy), dy)
    v = np.stack([ddx, ddy, dz], -1)
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(ok[..., None], v, 0.0)


def _encoding(
    exact: Callable[[np.ndarray, np.ndarray], np.ndarray],
    side: int,
    per_octave: int | None,
    levels: int = 64,
) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The reference's gradient field, encoded: per_octave None keeps exact lengths, 0 gives
    unit normals, else lengths rounded to 1/per_octave octave, `levels` steps below the
    largest (smaller ones clamped to the lowest)."""

    def field(values: np.ndarray, affine: np.ndarray) -> np.ndarray:
        g = exact(values, affine)
        m = np.linalg.norm(g, axis=-1)
        d = _octahedral(g, side)
        if per_octave is None:
            return d * m[..., None]
        if per_octave == 0:
            return d
        with np.errstate(divide="ignore"):
            k = np.round(per_octave * np.log2(np.where(m > 0, m / m.max(), 1e-30)))
        k = np.clip(k, -(levels - 1), 0)
        return d * np.where(m > 0, 2.0 ** (k / per_octave), 0.0)[..., None]

    return field


def encodings() -> None:
    from shearcast import Camera
    from shearcast import reference as ref

    exact = ref._gradient_field
    candidates = {
        "255^2 directions, exact lengths": _encoding(exact, 255, None),
        "255^2 unit normals": _encoding(exact, 255, 0),
        "64^2 directions, half-octave lengths": _encoding(exact, 64, 2, 16),
        "128^2 directions, eighth-octave lengths": _encoding(exact, 128, 8),
    }
    cams = [Camera(), Camera(azimuth=35.0, elevation=20.0, roll=10.0)]
    worst = {name: (0.0, 0.0) for name in candidates}
    try:
        for _, vol, tf in _volumes():
            for cam in cams:
                ref._gradient_field = exact
                expected = ref.render_reference(vol, tf, camera=cam, size=(72, 64))
                for name, field in candidates.items():
                    ref._gradient_field = field
                    got = ref.render_reference(vol, tf, camera=cam, size=(72, 64))
                    m, p = _errors(got, expected)
                    worst[name] = (max(worst[name][0], m), max(worst[name][1], p))
    finally:
        ref._gradient_field = exact
    print("encoding | worst mean | worst p99 (CT and MR, two views, against the reference)")
    for name, (m, p) in worst.items():
        print(f"{name} | {m:.5f} | {p:.4f}")


def reference() -> None:
    from test_reference import CAMERAS, _cases

    from shearcast import Renderer
    from shearcast.reference import render_reference

    print("volume camera mode options | mean | p99 (native ray caster against the reference)")
    for label, vol, tf in _volumes():
        for cam, mode, kw in _cases(label):
            if mode not in ("composite", "isosurface") or kw.get("shading") is False:
                continue
            camera, size = CAMERAS[cam], (72, 64)
            expected = render_reference(vol, tf, camera=camera, size=size, mode=mode, **kw)
            got = Renderer(vol, tf).render_float(camera, size=size, mode=mode, **kw)
            m, p = _errors(got, expected)
            print(f"{label} {cam} {mode} {sorted(kw)} | {m:.5f} | {p:.4f}")


def save(path: str) -> None:
    import _common as common
    import bench_raycast as br

    import shearcast

    images = []
    for arr, spacing in (common.sample_ct(), common.resampled_ct((300, 512, 512))):
        r = br.ShearcastRayCast(arr, spacing)
        for az in AZIMUTHS:
            for size in SIZES:
                r.render(az, br.ELEVATION, size)
                images.append(np.asarray(r.last)[..., :3].copy())
    np.savez_compressed(path, *images)
    print(f"saved {len(images)} images from {shearcast.__file__}")


def psnr(a: str, b: str) -> None:
    fa, fb = np.load(a), np.load(b)
    volumes = ("CT 512x512x28", "CT 512x512x300")
    labels = [(v, az, s) for v in volumes for az in AZIMUTHS for s in SIZES]
    print("volume azimuth size | PSNR dB | largest difference | pixels differing | by > 2 levels")
    for n, (vol, az, size) in enumerate(labels):
        x = fa[f"arr_{n}"].astype(np.float64)
        y = fb[f"arr_{n}"].astype(np.float64)
        mse = float(((x - y) ** 2).mean())
        d = np.abs(x - y).max(-1)
        db = 10 * np.log10(255.0**2 / mse) if mse > 0 else float("inf")
        print(
            f"{vol} {az} {size}^2 | {db:.1f} | {d.max():.0f} | {(d > 0).mean():.3f} | "
            f"{(d > 2).mean():.4f}"
        )


def main(argv: list[str]) -> None:
    if argv[:1] == ["encodings"]:
        encodings()
    elif argv[:1] == ["reference"]:
        reference()
    elif argv[:1] == ["save"] and len(argv) == 2:
        save(argv[1])
    elif argv[:1] == ["psnr"] and len(argv) == 3:
        psnr(argv[1], argv[2])
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main(sys.argv[1:])
