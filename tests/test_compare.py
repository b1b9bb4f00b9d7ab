# SPDX-License-Identifier: BSD-3-Clause
"""shearcast.compare: real timings, metrics against the reference, figure layout, errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import shearcast
from shearcast import ParameterError
from shearcast.compare import GAP, compare


@pytest.fixture(scope="module")
def sphere() -> shearcast.Volume:
    z, y, x = np.mgrid[0:32, 0:32, 0:32]
    r2 = (x - 15.5) ** 2 + (y - 15.5) ** 2 + (z - 15.5) ** 2
    a = np.where(r2 < 100, 200, 0) + np.where(r2 < 36, 300, 0)
    return shearcast.Volume.from_array(a.astype(np.int16), spacing=(1.0, 1.0, 1.0))


@pytest.fixture(scope="module")
def tf() -> shearcast.TransferFunction:
    return shearcast.TransferFunction(
        opacity=[(0, 0.0), (100, 0.0), (200, 0.15), (500, 0.6)],
        color=[(0, (1.0, 0.8, 0.6)), (500, (1.0, 1.0, 1.0))],
    )


def test_every_registered_algorithm_is_compared_with_measured_times(
    sphere: shearcast.Volume, tf: shearcast.TransferFunction
) -> None:
    cmp = compare(sphere, tf, size=(48, 40), frames=3, camera=shearcast.Camera(azimuth=20))
    names = [r.algorithm for r in cmp.results]
    assert names == list(shearcast.available_renderers())
    for r in cmp.results:
        assert len(r.frame_ms) == 3
        assert all(t > 0 for t in r.frame_ms)
        assert r.min_ms <= r.median_ms
        assert r.preprocess_ms > 0
        assert r.memory_bytes >= sphere.array.size * 2  # at least the quantized volume
        assert r.image.shape == (40, 48, 4) and r.image.dtype == np.uint8
        assert r.image[..., :3].max() > 0  # the sphere is visible
        assert 0 < r.ssim <= 1


def test_reference_against_itself_is_infinite_and_degraded_is_lower(
    sphere: shearcast.Volume, tf: shearcast.TransferFunction
) -> None:
    same = compare(sphere, tf, size=(48, 48), frames=1, algorithms=["ray-cast"], step=0.25)
    assert same.result("ray-cast").psnr == math.inf
    assert same.result("ray-cast").ssim == pytest.approx(1.0)
    coarse = compare(sphere, tf, size=(48, 48), frames=1, algorithms=["ray-cast"], step=3.0)
    medium = compare(sphere, tf, size=(48, 48), frames=1, algorithms=["ray-cast"], step=1.0)
    assert math.isfinite(coarse.result("ray-cast").psnr)
    assert coarse.result("ray-cast").psnr < medium.result("ray-cast").psnr
    np.testing.assert_array_equal(same.reference, medium.reference)


def test_figure_holds_one_panel_per_algorithm_with_its_image(
    sphere: shearcast.Volume, tf: shearcast.TransferFunction
) -> None:
    cmp = compare(sphere, tf, size=(40, 30), frames=1)
    fig = cmp.figure(diff_gain=8)
    boxes = cmp.panel_boxes()
    assert len(boxes) == len(cmp.results)
    assert fig.ndim == 3 and fig.shape[2] == 3
    assert fig.shape[1] == GAP + len(cmp.results) * (cmp.column_width() + GAP)
    for r, (x0, y0, x1, y1) in zip(cmp.results, boxes, strict=True):
        np.testing.assert_array_equal(fig[y0:y1, x0:x1], r.image[..., :3])
        diff = np.abs(r.image[..., :3].astype(int) - cmp.reference[..., :3].astype(int)) * 8
        below = fig[y1 + GAP : y1 + GAP + 30, x0:x1]
        np.testing.assert_array_equal(below, np.clip(diff, 0, 255).astype(np.uint8))
    # The caption row holds text (light pixels) under every column.
    caption = fig[GAP + 2 * (30 + GAP) :]
    for x0, _, x1, _ in boxes:
        assert (caption[:, max(0, x0 - 80) : x1 + 80] > 200).any()


def test_to_dict_is_json_with_the_numbers(
    sphere: shearcast.Volume, tf: shearcast.TransferFunction
) -> None:
    cmp = compare(sphere, tf, size=(32, 32), frames=2, algorithms=["ray-cast"], step=0.25)
    doc = json.loads(json.dumps(cmp.to_dict()))
    assert doc["schema"] == "shearcast.compare"
    (res,) = doc["results"]
    assert res["algorithm"] == "ray-cast"
    assert res["psnr_db"] is None  # infinite: identical to the reference
    assert len(res["frame_ms"]) == 2 and res["median_ms"] > 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"frames": 0}, "frames"),
        ({"frames": 2.5}, "frames"),
        ({"warmup": -1}, "warmup"),
        ({"reference_step": float("nan")}, "reference_step"),
        ({"algorithms": ["no-such-algorithm"]}, "available"),
        ({"algorithms": []}, "at least one"),
        ({"algorithms": ["ray-cast", "ray-cast"]}, "repeat"),
        ({"mode": "sideways"}, "mode"),
        ({"size": (0, 10)}, "size"),
    ],
)
def test_bad_options_fail_with_clear_errors(
    sphere: shearcast.Volume, tf: shearcast.TransferFunction, kwargs: dict[str, object], match: str
) -> None:
    with pytest.raises(ParameterError, match=match):
        compare(sphere, tf, **kwargs)  # type: ignore[arg-type]
