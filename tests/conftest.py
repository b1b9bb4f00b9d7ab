# SPDX-License-Identifier: BSD-3-Clause
"""Shared fixtures: paths to the bundled sample data and to ../shared/data when present."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SAMPLE_DATA = REPO / "sample_data"
SAMPLE_CT = SAMPLE_DATA / "ct_head_phantom_philips" / "dicom"
SAMPLE_MR = SAMPLE_DATA / "mr_brain_t1_siemens_sag" / "dicom"
# CI lays a copy of shared/ beside the checkout; developers have it at the same place.
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def sample_ct_dir() -> Path:
    """Folder of the bundled sample CT series (28 axial slices)."""
    return SAMPLE_CT


@pytest.fixture(scope="session")
def sample_mr_dir() -> Path:
    """Folder of the bundled sample MR series (35 sagittal slices)."""
    return SAMPLE_MR


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """../shared/data, or skip the test when it is not beside the checkout."""
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not available beside this checkout")
    return SHARED_DATA
