# SPDX-License-Identifier: BSD-3-Clause
"""shearcast.io: loaders for DICOM series and other volume formats.

:func:`load` is the one entry point (``shearcast.load`` forwards to it). It looks at what
the path is and hands it to one reader:

==========================================  ==============================================
path                                        reader
==========================================  ==============================================
folder, ``DICOMDIR``, list of files,        DICOM: pydicom (``backend="auto"`` or
DICOM file (``DICM`` magic, ``.dcm``,       ``"pydicom"``, :mod:`shearcast.io.dicom`) or
no extension)                               SimpleITK (``backend="sitk"``,
                                            :mod:`shearcast.io.sitk`)
``.nii``, ``.nii.gz``, ``.nrrd``,           SimpleITK (:func:`.formats.read_sitk_image`)
``.nhdr``, ``.mha``, ``.mhd``
``.den``                                    VolPack reader (:func:`.formats.read_den`)
``.npy``                                    numpy, with ``spacing=`` (:func:`.formats.read_npy`)
==========================================  ==============================================

pydicom and SimpleITK are imported on first use, not by ``import shearcast.io``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from shearcast.errors import FormatError, ParameterError
from shearcast.volume import Volume

from .dicom import ResampleChoice, ScanResult, SeriesInfo, list_series, scan
from .formats import (
    PathNotFoundError,
    file_format,
    read_den,
    read_npy,
    read_sitk_image,
    require_exists,
    save_volume,
)

__all__ = [
    "BACKENDS",
    "PathNotFoundError",
    "ScanResult",
    "SeriesInfo",
    "list_series",
    "load",
    "save_volume",
    "scan",
]

#: The values of ``load(..., backend=)``.
BACKENDS = ("auto", "pydicom", "sitk")

# Readers that may serve each kind of path, by the backend names that select them.
_FORMAT_BACKENDS = {"dicom": BACKENDS, "sitk": ("auto", "sitk"), "den": ("auto",), "npy": ("auto",)}
_FORMAT_NAMES = {"sitk": "NIfTI/NRRD/MetaImage", "den": "VolPack .den", "npy": ".npy"}
_DICOM_SUFFIXES = ("", ".dcm", ".dicom", ".dic", ".ima")

_PathArg = str | os.PathLike[str] | Sequence[str | os.PathLike[str]]


def load(
    path: _PathArg,
    *,
    series: str | None = None,
    backend: str = "auto",
    resample: ResampleChoice = "auto",
    spacing: Sequence[float] | None = None,
    memory_budget: int | None = None,
    threads: int | None = None,
) -> Volume:
    """Load a volume from a DICOM series or a volume file.

    Parameters
    ----------
    path : str, os.PathLike or sequence of them
        A folder (searched recursively for DICOM), a ``DICOMDIR``, one DICOM file, a list of
        DICOM files, or a ``.nii``/``.nii.gz``/``.nrrd``/``.nhdr``/``.mha``/``.mhd``/
        ``.den``/``.npy`` file.
    series : str, optional
        DICOM only: the SeriesInstanceUID (or a selector accepted by
        :func:`shearcast.io.list_series`) of the series to load when the path holds several.
    backend : {"auto", "pydicom", "sitk"}
        DICOM reader: ``"auto"`` and ``"pydicom"`` use :mod:`shearcast.io.dicom`, ``"sitk"``
        reads the pixels with SimpleITK (geometry still from shearcast's own header scan, so
        both give the same volume). For other formats only ``"auto"`` (and ``"sitk"`` for
        the SimpleITK formats) is accepted.
    resample : {"auto", "none"} or bool
        DICOM only: ``"auto"`` resamples gantry-tilted or irregularly spaced stacks onto a
        regular grid in the acquisition plane, ``"none"`` keeps the raw stack; both warn.
        See :func:`shearcast.io.dicom.load_dicom`.
    spacing : sequence of 3 floats, optional
        ``(dz, dy, dx)`` in mm for formats that store none: required for ``.npy``, optional
        for ``.den`` (1 mm by default). Refused for formats that carry their own geometry.
    memory_budget : int, optional
        Largest voxel array the loader may allocate, in bytes; headers declaring more raise
        :class:`~shearcast.errors.MemoryBudgetError` before anything is allocated. Default:
        :data:`shearcast.io.dicom.DEFAULT_MEMORY_BUDGET` (8 GiB).
    threads : int, optional
        Decoding threads (DICOM and SimpleITK); ``None`` lets the reader choose.

    Returns
    -------
    Volume
        Array ``(z, y, x)``, affine to LPS mm; ``meta["source"]`` names what was read.

    Raises
    ------
    PathNotFoundError
        If ``path`` (or one of the listed files) does not exist; a ``FileNotFoundError``.
    ParameterError
        For an unknown ``backend`` (the message lists the choices), a backend that cannot
        read this format, ``.npy`` without ``spacing``, or ``spacing`` for a format that
        stores it.
    FormatError
        If the file is not in a readable format, is corrupt or truncated.
    DicomSeriesError
        If DICOM files do not form a loadable series (see :mod:`shearcast.io.dicom`).
    MemoryBudgetError
        If the volume would exceed ``memory_budget``.

    Examples
    --------
    >>> import shearcast
    >>> vol = shearcast.load("sample_data/ct_head_phantom_philips/dicom")  # doctest: +SKIP
    >>> vol = shearcast.load("head.npy", spacing=(2.0, 0.5, 0.5))  # doctest: +SKIP
    """
    if backend not in BACKENDS:
        choices = ", ".join(map(repr, BACKENDS))
        raise ParameterError(f"backend must be one of {choices}; got {backend!r}")
    kind, target = _classify(path)
    if backend not in _FORMAT_BACKENDS[kind]:
        choices = ", ".join(map(repr, _FORMAT_BACKENDS[kind]))
        raise ParameterError(
            f"backend={backend!r} cannot read {_FORMAT_NAMES[kind]} files; use one of {choices}"
        )
    if kind != "dicom" and series is not None:
        raise ParameterError(
            f"series= selects a DICOM series; {_FORMAT_NAMES[kind]} files hold one volume"
        )
    if spacing is not None and kind not in ("npy", "den"):
        raise ParameterError(
            f"spacing= is only for .npy and .den files, which store none; got {spacing!r} "
            f"for a {'DICOM' if kind == 'dicom' else _FORMAT_NAMES[kind]} input that stores its own"
        )
    if kind == "sitk":
        assert isinstance(target, Path)
        return read_sitk_image(target, memory_budget=memory_budget, threads=threads)
    if kind == "den":
        assert isinstance(target, Path)
        return read_den(target, spacing=spacing, memory_budget=memory_budget)
    if kind == "npy":
        assert isinstance(target, Path)
        return read_npy(target, spacing=spacing, memory_budget=memory_budget)
    return _load_dicom(target, series=series, backend=backend, resample=resample,
                       memory_budget=memory_budget, threads=threads)  # fmt: skip


def _classify(path: _PathArg) -> tuple[str, Path | list[Path]]:
    """Say which reader serves ``path``: ``"dicom"``, ``"sitk"``, ``"den"`` or ``"npy"``."""
    if isinstance(path, str | os.PathLike):
        p = require_exists(path)
        if p.is_dir() or p.name.upper() == "DICOMDIR":
            return "dicom", p
        kind = file_format(p)
        if kind is not None:
            return kind, p
        suffix = p.suffix.lower()
        # UID-named files ("1.3.12.2.1107.5.2.43") end in digits, not in an extension.
        if _has_dicom_magic(p) or suffix in _DICOM_SUFFIXES or suffix[1:].isdigit():
            return "dicom", p
        raise FormatError(
            f"{str(p)!r} is not a recognised volume file: expected DICOM or a name ending in "
            ".nii, .nii.gz, .nrrd, .nhdr, .mha, .mhd, .den or .npy"
        )
    if isinstance(path, bytes):
        raise ParameterError("path must be a str or os.PathLike, not bytes")
    try:
        files = [require_exists(f) for f in path]
    except TypeError:
        raise ParameterError(
            f"path must be a path or a sequence of paths, got {type(path).__name__}"
        ) from None
    if not files:
        raise ParameterError("path is an empty list of files")
    return "dicom", files


def _has_dicom_magic(path: Path) -> bool:
    # DICOM PS3.10 section 7.1: a 128-byte preamble, then "DICM".
    try:
        with path.open("rb") as f:
            f.seek(128)
            return bool(f.read(4) == b"DICM")
    except OSError:
        return False


def _load_dicom(
    target: Path | list[Path],
    *,
    series: str | None,
    backend: str,
    resample: ResampleChoice,
    memory_budget: int | None,
    threads: int | None,
) -> Volume:
    if backend == "sitk":
        from .sitk import load_dicom_sitk

        return load_dicom_sitk(target, series=series, resample=resample,
                               memory_budget=memory_budget, threads=threads)  # fmt: skip
    from .dicom import load_dicom

    return load_dicom(target, series=series, resample=resample,
                      memory_budget=memory_budget, threads=threads)  # fmt: skip
