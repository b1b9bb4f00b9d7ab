# SPDX-License-Identifier: BSD-3-Clause
"""shearcast: CPU volume rendering of CT and MR series with shear-warp and ray casting.

Typical use::

    import shearcast
    vol = shearcast.load("path/to/dicom/folder")
    rgba = shearcast.render(vol, shearcast.TransferFunction.preset("ct-bone"))

Importing shearcast never imports Qt; the viewer lives in :mod:`shearcast.viewer`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

from shearcast._version import __version__
from shearcast.camera import Camera
from shearcast.errors import (
    DicomSeriesError,
    FormatError,
    MemoryBudgetError,
    ParameterError,
    PathNotFoundError,
    RenderError,
    SeriesNotFoundError,
    ShearcastError,
    VolumeError,
)
from shearcast.image import load_image, save_image
from shearcast.lighting import Lighting
from shearcast.render import PreparedVolume, Renderer, RenderTiming, render
from shearcast.renderers import available_renderers, get_renderer, register_renderer
from shearcast.transfer import TransferFunction
from shearcast.volume import Volume

__all__ = [
    "Camera",
    "DicomSeriesError",
    "FormatError",
    "Lighting",
    "MemoryBudgetError",
    "ParameterError",
    "PathNotFoundError",
    "PreparedVolume",
    "RenderError",
    "RenderTiming",
    "Renderer",
    "SeriesNotFoundError",
    "ShearcastError",
    "TransferFunction",
    "Volume",
    "VolumeError",
    "__version__",
    "available_renderers",
    "get_renderer",
    "load",
    "load_image",
    "register_renderer",
    "render",
    "save_image",
]


def load(
    path: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    *,
    series: str | None = None,
    backend: str = "auto",
    **options: Any,
) -> Volume:
    """Load a volume from DICOM or another format; see :func:`shearcast.io.load`.

    The loaders (and pydicom/SimpleITK) are imported on first use.
    """
    from shearcast.io import load as _load

    return _load(path, series=series, backend=backend, **options)
