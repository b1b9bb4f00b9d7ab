# SPDX-License-Identifier: BSD-3-Clause
"""PSNR and SSIM against their definitions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shearcast import ParameterError
from shearcast.metrics import psnr, ssim


def test_psnr_of_identical_images_is_infinite() -> None:
    a = np.random.default_rng(0).integers(0, 256, (16, 16, 3), dtype=np.uint8)
    assert psnr(a, a) == math.inf


def test_psnr_matches_the_formula_for_uint8_and_float() -> None:
    a = np.zeros((10, 10), np.uint8)
    b = a.copy()
    b[0, :] = 10  # MSE = 100 * 10 / 100 = 10
    assert psnr(a, b) == pytest.approx(10 * math.log10(255**2 / 10.0))
    af, bf = a / 255.0, b / 255.0
    assert psnr(af, bf) == pytest.approx(psnr(a, b))


def test_psnr_decreases_with_more_noise() -> None:
    rng = np.random.default_rng(1)
    a = rng.random((32, 32))
    small = np.clip(a + rng.normal(0, 0.01, a.shape), 0, 1)
    large = np.clip(a + rng.normal(0, 0.1, a.shape), 0, 1)
    assert psnr(a, small) > psnr(a, large) + 10


def test_ssim_is_one_for_identical_and_lower_for_distorted() -> None:
    rng = np.random.default_rng(2)
    yy, xx = np.mgrid[0:48, 0:48]
    a = (0.5 + 0.4 * np.sin(xx / 4.0) * np.cos(yy / 5.0)).astype(np.float64)
    assert ssim(a, a) == pytest.approx(1.0)
    noisy = np.clip(a + rng.normal(0, 0.2, a.shape), 0, 1)
    assert ssim(a, noisy) < 0.8
    # A constant offset changes luminance only a little, structure not at all.
    assert ssim(a, np.clip(a + 0.02, 0, 1)) > 0.98


def test_metrics_reject_mismatched_shapes_and_bad_range() -> None:
    with pytest.raises(ParameterError, match="same shape"):
        psnr(np.zeros((4, 4)), np.zeros((4, 5)))
    with pytest.raises(ParameterError, match="data_range"):
        ssim(np.zeros((4, 4)), np.zeros((4, 4)), data_range=float("nan"))
