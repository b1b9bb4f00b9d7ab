# SPDX-License-Identifier: BSD-3-Clause
"""The exception hierarchy and its native mirror."""

from __future__ import annotations

import numpy as np
import pytest

import shearcast
from shearcast import _native, errors


@pytest.mark.parametrize(
    ("cls", "builtin"),
    [
        (errors.ParameterError, ValueError),
        (errors.VolumeError, ValueError),
        (errors.DicomSeriesError, OSError),
        (errors.SeriesNotFoundError, LookupError),
        (errors.FormatError, OSError),
        (errors.PathNotFoundError, FileNotFoundError),
        (errors.MemoryBudgetError, MemoryError),
        (errors.RenderError, RuntimeError),
    ],
)
def test_every_leaf_derives_from_shearcast_error_and_its_builtin(
    cls: type[Exception], builtin: type[Exception]
) -> None:
    assert issubclass(cls, shearcast.ShearcastError)
    assert issubclass(cls, builtin)


def test_native_parameter_errors_arrive_typed_without_source_paths() -> None:
    with pytest.raises(errors.ParameterError, match="bins") as info:
        _native.histogram(np.zeros(4, np.float32), 0.0, 1.0, 0)
    assert ".cpp" not in str(info.value) and ".hpp" not in str(info.value)


def test_native_volume_errors_arrive_typed() -> None:
    with pytest.raises(errors.VolumeError, match="no finite value"):
        _native.value_range(np.full(5, np.nan, np.float32))
    with pytest.raises(errors.VolumeError, match="C-contiguous"):
        _native.value_range(np.zeros((4, 4), np.int16)[:, ::2])
    with pytest.raises(errors.VolumeError, match="dtype"):
        _native.value_range(np.zeros(4, np.complex64))
