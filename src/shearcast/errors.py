# SPDX-License-Identifier: BSD-3-Clause
"""The exception hierarchy of shearcast.

Every error that shearcast raises on purpose derives from :class:`ShearcastError`. Each leaf
also derives from the builtin exception it refines, so ``except ValueError`` keeps working
for callers that do not know shearcast. The native core mirrors these types one to one
(``native/include/shearcast/error.hpp``) and the bindings translate each of them.
"""

from __future__ import annotations

import errno
import os

__all__ = [
    "DicomSeriesError",
    "FormatError",
    "MemoryBudgetError",
    "ParameterError",
    "PathNotFoundError",
    "RenderError",
    "SeriesNotFoundError",
    "ShearcastError",
    "VolumeError",
]


class ShearcastError(Exception):
    """Base class of every error raised by shearcast."""


class ParameterError(ShearcastError, ValueError):
    """An option has a value outside its domain (NaN, negative size, unknown choice, ...)."""


class VolumeError(ShearcastError, ValueError):
    """A volume array or its geometry (affine, spacing, direction) is unusable."""


class DicomSeriesError(ShearcastError, OSError):
    """A DICOM file or series cannot be read or does not form a volume."""


class SeriesNotFoundError(DicomSeriesError, LookupError):
    """No series matches the requested SeriesInstanceUID (or selector)."""


class FormatError(ShearcastError, OSError):
    """A file is not in a format shearcast can read, or is corrupt or truncated."""


class PathNotFoundError(FormatError, FileNotFoundError):
    """The path handed to a loader does not exist.

    A :class:`FormatError` that is also a :class:`FileNotFoundError` with ``errno``
    ``ENOENT`` and ``filename`` set.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        super().__init__(errno.ENOENT, "no such file or folder", os.fspath(path))


class MemoryBudgetError(ShearcastError, MemoryError):
    """An operation would allocate more than the configured memory budget.

    Raised *before* allocating, e.g. for a header that declares absurd dimensions.
    """


class RenderError(ShearcastError, RuntimeError):
    """The renderer failed for a reason other than a bad parameter."""
