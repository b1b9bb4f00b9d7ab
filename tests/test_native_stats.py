# SPDX-License-Identifier: BSD-3-Clause
"""Native volume statistics against numpy."""

from __future__ import annotations

import numpy as np
import pytest

from shearcast import ParameterError, _native


@pytest.mark.parametrize(
    "dtype", [np.uint8, np.int8, np.int16, np.uint16, np.int32, np.float32, np.float64]
)
def test_value_range_matches_numpy(dtype: type) -> None:
    rng = np.random.default_rng(1)
    a = rng.integers(-100, 100, size=3_000_001).astype(dtype)
    lo, hi, bad = _native.value_range(a, threads=2)
    assert (lo, hi, bad) == (float(a.min()), float(a.max()), 0)


def test_value_range_skips_non_finite() -> None:
    a = np.array([np.nan, 3.0, -np.inf, -2.0, np.inf], np.float32)
    assert _native.value_range(a) == (-2.0, 3.0, 3)


def test_histogram_matches_numpy_and_is_thread_independent() -> None:
    rng = np.random.default_rng(2)
    a = rng.normal(0, 300, size=2_500_000).astype(np.float32)
    h1 = _native.histogram(a, -1000.0, 1000.0, 64, threads=1)
    h2 = _native.histogram(a, -1000.0, 1000.0, 64, threads=2)
    np.testing.assert_array_equal(h1, h2)
    clipped = np.clip(a, -1000, 1000)
    expected, _ = np.histogram(clipped, bins=64, range=(-1000, 1000))
    # Identical except for float rounding exactly at bin edges.
    assert np.abs(h1.astype(np.int64) - expected).sum() <= 4
    assert h1.sum() == a.size


def test_histogram_rejects_bad_arguments() -> None:
    a = np.zeros(10, np.int16)
    with pytest.raises(ParameterError):
        _native.histogram(a, 1.0, 0.0, 10)
    with pytest.raises(ParameterError):
        _native.histogram(a, 0.0, float("nan"), 10)


@pytest.mark.parametrize("block", [1, 4, 8, 7])
def test_minmax_blocks_are_dilated_block_extrema(block: int) -> None:
    rng = np.random.default_rng(3)
    a = rng.integers(0, 4000, size=(13, 17, 19)).astype(np.uint16)
    mn, mx = _native.minmax_blocks(a, block)
    bz, by, bx = (-(-n // block) for n in a.shape)
    assert mn.shape == mx.shape == (bz, by, bx)
    for kb in range(bz):
        for jb in range(by):
            for ib in range(bx):
                sl = tuple(
                    slice(max(0, b * block - 1), min(n, (b + 1) * block + 1))
                    for b, n in zip((kb, jb, ib), a.shape, strict=True)
                )
                assert mn[kb, jb, ib] == a[sl].min()
                assert mx[kb, jb, ib] == a[sl].max()
