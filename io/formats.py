# SPDX-License-Identifier: BSD-3-Clause
"""Volume files other than DICOM: NIfTI, NRRD and MetaImage (through SimpleITK), VolPack
``.den`` and numpy ``.npy``; readers and writers.

Every reader returns a :class:`~shearcast.volume.Volume` with the array indexed
``(z, y, x)`` and the affine in DICOM LPS millimetres (``docs/conventions.md``). SimpleITK
(like ITK) stores images ``(x, y, z)`` and already works in LPS, converting NIfTI's RAS on
read and write; this module is the one place that translates between the two orders.

Each reader checks the header before it allocates the voxels: a header that declares more
than the memory budget raises :class:`~shearcast.errors.MemoryBudgetError`, a file shorter
than its header promises raises :class:`~shearcast.errors.FormatError` naming both sizes.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from shearcast.errors import (
    FormatError,
    MemoryBudgetError,
    ParameterError,
    PathNotFoundError,
    VolumeError,
)
from shearcast.volume import Volume

__all__ = [
    "DEN_HEADER_SIZE",
    "SAVE_SUFFIXES",
    "SITK_SUFFIXES",
    "PathNotFoundError",
    "check_memory_budget",
    "check_threads",
    "default_memory_budget",
    "file_format",
    "import_sitk",
    "read_den",
    "read_npy",
    "read_sitk_image",
    "require_exists",
    "save_volume",
    "sitk_image_from_volume",
    "volume_from_sitk_image",
]

#: File name endings read through SimpleITK (NIfTI-1/2, NRRD, MetaImage).
SITK_SUFFIXES = (".nii", ".nii.gz", ".nrrd", ".nhdr", ".mha", ".mhd")
#: File name endings :func:`save_volume` writes.
SAVE_SUFFIXES = (".nii", ".nii.gz", ".nrrd", ".mha", ".npy", ".den")

#: VolPack ``.den`` header: 29 int16 (version, then min/max/len triples of the original,
#: extracted and map boxes, then the warp count) and one int32 voxel count.
DEN_HEADER_SIZE = 62
_DEN_VERSION = 1
_DEN_VERSION_SWAPPED = 0x0100
_DEN_MAX_LEN = 32767  # the lengths are int16

_PathLike = str | os.PathLike[str]


# -- shared helpers ----------------------------------------------------------------------


def require_exists(path: _PathLike) -> Path:
    """Return ``path`` as a :class:`~pathlib.Path`, or raise :class:`PathNotFoundError`."""
    p = Path(path)
    if not p.exists():
        raise PathNotFoundError(p)
    return p


def file_format(path: _PathLike) -> str | None:
    """Name the non-DICOM reader for ``path`` from its file name.

    Parameters
    ----------
    path : str or os.PathLike
        A file name; only its ending is looked at (case-insensitive).

    Returns
    -------
    str or None
        ``"sitk"`` (NIfTI, NRRD, MetaImage), ``"den"``, ``"npy"``, or ``None`` when the
        ending is none of these (DICOM files often have no extension at all).
    """
    name = os.fspath(path).lower()
    if name.endswith(SITK_SUFFIXES):
        return "sitk"
    if name.endswith(".den"):
        return "den"
    if name.endswith(".npy"):
        return "npy"
    return None


def default_memory_budget() -> int:
    """The budget used when ``memory_budget=None``, the same for every reader:
    :data:`shearcast.io.dicom.DEFAULT_MEMORY_BUDGET` (8 GiB)."""
    from .dicom import DEFAULT_MEMORY_BUDGET

    return DEFAULT_MEMORY_BUDGET


def check_memory_budget(nbytes: int, memory_budget: int | None, what: str) -> None:
    """Refuse, before allocating, an array of ``nbytes`` bytes above the memory budget.

    Parameters
    ----------
    nbytes : int
        Size of the array about to be allocated.
    memory_budget : int or None
        Largest allowed allocation in bytes; ``None`` means :func:`default_memory_budget`.
    what : str
        What is being loaded, for the message (e.g. the file name and its dimensions).

    Raises
    ------
    ParameterError
        If ``memory_budget`` is not a positive integer.
    MemoryBudgetError
        If ``nbytes`` exceeds the budget.
    """
    budget = default_memory_budget() if memory_budget is None else memory_budget
    if isinstance(budget, bool) or not isinstance(budget, int | np.integer) or budget <= 0:
        raise ParameterError(
            f"memory_budget must be a positive number of bytes, got {memory_budget!r}"
        )
    if nbytes > budget:
        raise MemoryBudgetError(
            f"{what} needs {nbytes} bytes ({nbytes / 2**20:.1f} MiB), more than the memory budget "
            f"of {int(budget)} bytes ({budget / 2**20:.1f} MiB); pass memory_budget= to allow it"
        )


def check_threads(threads: int | None) -> int:
    """The worker count for ``threads=``: ``None`` or 0 mean the CPU count.

    Raises
    ------
    ParameterError
        If ``threads`` is not a non-negative integer (bools are refused).
    """
    if threads is None:
        return os.cpu_count() or 1
    if isinstance(threads, bool) or not isinstance(threads, int | np.integer) or threads < 0:
        raise ParameterError(f"threads must be a non-negative integer or None, got {threads!r}")
    return int(threads) or (os.cpu_count() or 1)


def _file_size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError as exc:
        raise FormatError(f"cannot read {str(path)!r}: {exc.strerror or exc}") from None


def _resolve_spacing(spacing: Sequence[float] | None) -> tuple[float, float, float]:
    if spacing is None:
        return (1.0, 1.0, 1.0)
    message = f"spacing must be three positive numbers (dz, dy, dx) in mm, got {spacing!r}"
    try:
        sp = tuple(float(s) for s in spacing)
    except (TypeError, ValueError):
        raise ParameterError(message) from None
    if len(sp) != 3 or not all(np.isfinite(sp)) or min(sp) <= 0:
        raise ParameterError(message)
    return (sp[0], sp[1], sp[2])


def _native(array: np.ndarray) -> np.ndarray:
    # The native core takes native-endian, C-contiguous arrays; convert once here.
    if not array.dtype.isnative:
        array = array.astype(array.dtype.newbyteorder("="))
    return np.ascontiguousarray(array)


# -- SimpleITK: NIfTI, NRRD, MetaImage ---------------------------------------------------

# Bytes per pixel of SimpleITK's scalar pixel types, by the name of their sitk constant.
_SITK_SCALAR_BYTES = {
    "sitkUInt8": 1, "sitkInt8": 1, "sitkUInt16": 2, "sitkInt16": 2, "sitkUInt32": 4,
    "sitkInt32": 4, "sitkUInt64": 8, "sitkInt64": 8, "sitkFloat32": 4, "sitkFloat64": 8,
}  # fmt: skip


def _sitk_scalar_bytes(sitk: Any, pixel_id: int) -> int | None:
    for name, size in _SITK_SCALAR_BYTES.items():
        if getattr(sitk, name) == pixel_id:
            return size
    return None


def import_sitk() -> Any:
    """Import SimpleITK on first use; typed ``Any`` because SimpleITK ships no annotations."""
    import SimpleITK

    return SimpleITK


def volume_from_sitk_image(
    image: Any, *, modality: str = "OT", meta: Mapping[str, Any] | None = None
) -> Volume:
    """Convert a 3D scalar ``SimpleITK.Image`` into a :class:`Volume`.

    SimpleITK indexes ``(x, y, z)``; ``GetArrayFromImage`` already returns ``(z, y, x)``.
    Its direction matrix (row-major, columns = the i, j, k unit vectors) and origin are in
    LPS, as are ours, so only the spacing order is reversed. A 4D image with a single volume
    along its fourth axis is squeezed to 3D.

    Raises
    ------
    FormatError
        If the image is not a 3D scalar image (2D, several volumes, vector pixels).
    """
    sitk = import_sitk()
    if image.GetNumberOfComponentsPerPixel() != 1:
        raise FormatError(
            f"image has {image.GetNumberOfComponentsPerPixel()} components per voxel; "
            "shearcast loads scalar volumes"
        )
    dim = image.GetDimension()
    size = image.GetSize()
    if dim == 4 and size[3] == 1:
        image = sitk.Extract(image, (*size[:3], 0), (0, 0, 0, 0))
    elif dim != 3:
        raise FormatError(f"image has {dim} dimensions of size {size}; shearcast loads 3D volumes")
    array = sitk.GetArrayFromImage(image)
    sx, sy, sz = image.GetSpacing()
    direction = np.array(image.GetDirection(), dtype=np.float64).reshape(3, 3)
    return Volume.from_array(
        _native(array), spacing=(sz, sy, sx), origin=image.GetOrigin(), direction=direction,
        modality=modality, meta=meta,
    )  # fmt: skip


def sitk_image_from_volume(volume: Volume) -> Any:
    """Convert a :class:`Volume` into a ``SimpleITK.Image`` with the same geometry.

    The direction keeps any shear of the affine (NRRD and MetaImage store it; NIfTI does
    not, see :func:`save_volume`).
    """
    sitk = import_sitk()
    image = sitk.GetImageFromArray(np.ascontiguousarray(volume.array))
    dz, dy, dx = volume.spacing
    image.SetSpacing((dx, dy, dz))
    image.SetOrigin(volume.origin)
    image.SetDirection(tuple(float(v) for v in volume.direction.ravel()))
    return image


def read_sitk_image(
    path: _PathLike, *, memory_budget: int | None = None, threads: int | None = None
) -> Volume:
    """Read a NIfTI (``.nii``, ``.nii.gz``), NRRD (``.nrrd``, ``.nhdr``) or MetaImage
    (``.mha``, ``.mhd``) file through SimpleITK.

    Parameters
    ----------
    path : str or os.PathLike
        The file (for detached headers, the header: ``.nhdr`` or ``.mhd``).
    memory_budget : int, optional
        Largest voxel array to allocate, in bytes (default 8 GiB).
    threads : int, optional
        Threads SimpleITK may use (its default when ``None``).

    Returns
    -------
    Volume
        Array ``(z, y, x)`` in the file's pixel type; NIfTI ``scl_slope``/``scl_inter`` are
        applied by SimpleITK (the result is then floating point).

    Raises
    ------
    FormatError
        If SimpleITK cannot read the file, or it is not one 3D scalar volume.
    MemoryBudgetError
        If the header declares a volume larger than ``memory_budget``.
    """
    sitk = import_sitk()
    p = Path(path)
    reader = sitk.ImageFileReader()
    reader.SetFileName(str(p))
    if threads is not None:
        reader.SetNumberOfThreads(check_threads(threads))
    try:
        # The header alone: size and pixel type, so the budget is checked before reading.
        reader.ReadImageInformation()
    except RuntimeError as exc:
        raise FormatError(f"SimpleITK cannot read {str(p)!r}: {_sitk_message(exc)}") from None
    size = reader.GetSize()
    components = reader.GetNumberOfComponents()
    itemsize = _sitk_scalar_bytes(sitk, reader.GetPixelID())
    if itemsize is None or components != 1:
        raise FormatError(
            f"{str(p)!r} has pixel type {reader.GetPixelIDValue()!r} with {components} "
            "component(s); shearcast loads scalar integer or float volumes"
        )
    # ITK itself reports the voxels of a rescaled integer NIfTI as float32 or float64.
    check_memory_budget(int(np.prod(size, dtype=np.int64)) * itemsize, memory_budget,
                        f"{p.name} ({'x'.join(map(str, size))} voxels)")  # fmt: skip
    # ITK fills a truncated NIfTI with zeros without a word: check its size first.
    name = p.name.lower()
    nifti = _check_nifti(p) if name.endswith((".nii", ".nii.gz")) else None
    try:
        image = reader.Execute()
    except RuntimeError as exc:
        raise FormatError(f"SimpleITK cannot read {str(p)!r}: {_sitk_message(exc)}") from None
    fmt = "nifti" if nifti else "nrrd" if name.endswith((".nrrd", ".nhdr")) else "metaimage"
    meta: dict[str, Any] = {"source": str(p), "format": fmt}
    try:
        volume = volume_from_sitk_image(image, meta=meta)
    except FormatError as exc:
        raise FormatError(f"{str(p)!r}: {exc}") from None
    if nifti is None:
        return volume
    array, affine = volume.array, volume.affine
    if nifti["scl_slope"] not in (0.0, 1.0) or nifti["scl_inter"] != 0:
        array = _integral_rescale(array, nifti)
        meta["rescale"] = {"slope": nifti["scl_slope"], "intercept": nifti["scl_inter"]}
    sform = _sheared_sform_lps(nifti["sform_ras"])
    if sform is not None:
        # ITK takes the qform when the sform is not orthogonal (dcm2niix writes the shear of
        # an uncorrected gantry tilt into the sform only); the NIfTI standard ranks the sform
        # first, and Volume carries shear, so keep it.
        affine = sform
        meta["nifti_transform"] = "sform (sheared; SimpleITK reported the qform)"
    return Volume(array=array, affine=affine, meta=meta)  # no copy: a view of the array


def _sheared_sform_lps(sform_ras: np.ndarray | None) -> np.ndarray | None:
    """The sform in LPS when it is valid and sheared, else None."""
    if sform_ras is None or not np.all(np.isfinite(sform_ras)):
        return None
    lps: np.ndarray = np.diag([-1.0, -1.0, 1.0, 1.0]) @ sform_ras  # RAS -> LPS: negate x, y
    linear = lps[:3, :3]
    norms = np.linalg.norm(linear, axis=0)
    if np.any(norms == 0) or abs(np.linalg.det(linear)) < 1e-12 * float(np.prod(norms)):
        return None
    unit = linear / norms
    if np.max(np.abs(unit.T @ unit - np.eye(3))) <= 1e-4:
        return None  # orthogonal: ITK used it as it is
    return lps


# NIfTI datatype codes of integer types (NIfTI-1 header, nifti1.h).
_NIFTI_INTEGER_TYPES = (2, 4, 8, 256, 512, 768, 1024, 1280)


def _nifti_header(header: bytes, path: Path) -> dict[str, Any]:
    """The fields of a single-file NIfTI header that the reader checks.

    NIfTI-1 (348 bytes): ``datatype`` int16 at byte 70, ``dim`` int16[8] at 40, ``bitpix``
    int16 at 72, ``vox_offset`` float32 at 108, ``scl_slope``/``scl_inter`` float32 at 112,
    ``sform_code`` int16 at 254, ``srow_x/y/z`` float32[4] each at 280. NIfTI-2 (540 bytes):
    ``datatype`` at 12, ``bitpix`` at 14, ``dim`` int64[8] at 16, ``vox_offset`` int64 at
    168, ``scl_slope``/``scl_inter`` float64 at 176, ``sform_code`` int32 at 348, ``srow``
    float64 at 400. Either byte order (``sizeof_hdr`` tells). ``expected_size`` is
    ``vox_offset`` plus the voxel bytes; ``sform_ras`` the 4x4 sform (RAS) when
    ``sform_code > 0``.
    """
    for order in "<>":
        if len(header) >= 348 and struct.unpack(order + "i", header[:4])[0] == 348:
            datatype, bitpix = struct.unpack(order + "2h", header[70:74])
            dims = struct.unpack(order + "8h", header[40:56])
            offset = max(352, int(struct.unpack(order + "f", header[108:112])[0]))
            slope, inter = struct.unpack(order + "2f", header[112:120])
            sform_code = struct.unpack(order + "h", header[254:256])[0]
            srow = struct.unpack(order + "12f", header[280:328])
            break
        if len(header) >= 540 and struct.unpack(order + "i", header[:4])[0] == 540:
            datatype, bitpix = struct.unpack(order + "2h", header[12:16])
            dims = struct.unpack(order + "8q", header[16:80])
            offset = max(544, struct.unpack(order + "q", header[168:176])[0])
            slope, inter = struct.unpack(order + "2d", header[176:192])
            sform_code = struct.unpack(order + "i", header[348:352])[0]
            srow = struct.unpack(order + "12d", header[400:496])
            break
    else:
        raise FormatError(f"{str(path)!r} is not a NIfTI-1 or NIfTI-2 file (bad sizeof_hdr)")
    ndim = dims[0]
    if not 1 <= ndim <= 7 or min(dims[1 : ndim + 1]) < 1 or bitpix < 1:
        raise FormatError(f"{str(path)!r} has an invalid NIfTI header: dim {dims}, bitpix {bitpix}")
    voxels = int(np.prod(dims[1 : ndim + 1], dtype=np.int64))
    sform = None
    if sform_code > 0:
        sform = np.eye(4)
        sform[:3] = np.reshape(srow, (3, 4))
    return {
        "datatype": datatype, "scl_slope": float(slope), "scl_inter": float(inter),
        "expected_size": int(offset) + voxels * bitpix // 8, "sform_ras": sform,
    }  # fmt: skip


def _check_nifti(path: Path) -> dict[str, Any]:
    """Parse a NIfTI header and make sure the file holds all the voxels it declares."""
    import gzip
    import zlib

    gz = path.name.lower().endswith(".gz")
    try:
        with gzip.open(path, "rb") if gz else path.open("rb") as f:
            raw = f.read(540)
    except (OSError, EOFError, zlib.error) as exc:
        raise FormatError(f"{str(path)!r} is not a readable NIfTI file: {exc}") from None
    header = _nifti_header(raw, path)
    expected = header["expected_size"]
    if not gz:
        actual = _file_size(path)
    else:
        # The gzip trailer's ISIZE is the data size mod 2^32 (RFC 1952 section 2.3.1); when it
        # disagrees (truncated file, or several gzip members) count the bytes to be sure.
        with path.open("rb") as f:
            f.seek(-4, os.SEEK_END)
            isize = struct.unpack("<I", f.read(4))[0]
        if isize == expected % 2**32:
            return header
        actual = 0
        try:
            with gzip.open(path, "rb") as f:
                while chunk := f.read(1 << 24):
                    actual += len(chunk)
        except (OSError, EOFError, zlib.error):
            pass  # truncated inside the stream: "actual" is what could be decompressed
    if actual < expected:
        raise FormatError(
            f"{str(path)!r} is truncated: its NIfTI header declares {expected} bytes"
            f"{' uncompressed' if gz else ''}, the file has {actual}"
        )
    return header


def _integral_rescale(array: np.ndarray, header: Mapping[str, Any]) -> np.ndarray:
    """Give back integers where ITK made floats of integer data with an integer rescale.

    ITK applies ``scl_slope``/``scl_inter`` and returns float32 (dcm2niix stores CT as
    int16 with ``scl_inter = -1024``); shearcast keeps integral results as integers, like
    its DICOM loader: int16 when the values fit, else int32 (exact below 2**24 in float32).
    """
    slope, inter = header["scl_slope"], header["scl_inter"]
    if (
        array.dtype.kind != "f"
        or header["datatype"] not in _NIFTI_INTEGER_TYPES
        or slope == 0
        or not float(slope).is_integer()
        or not float(inter).is_integer()
    ):
        return array
    lo, hi = float(array.min()), float(array.max())
    if -(2**15) <= lo and hi < 2**15:
        return array.astype(np.int16)
    if -(2**24) <= lo and hi <= 2**24:
        return array.astype(np.int32)
    return array


def _sitk_message(exc: RuntimeError) -> str:
    # SimpleITK's messages open with a C++ source path and line; keep only the description.
    text = str(exc).strip()
    for marker in ("itk::ERROR:", "Description:"):
        if marker in text:
            text = text.rsplit(marker, 1)[1]
    return " ".join(text.split()) or type(exc).__name__


# -- VolPack .den ------------------------------------------------------------------------


def read_den(
    path: _PathLike, *, spacing: Sequence[float] | None = None, memory_budget: int | None = None
) -> Volume:
    """Read a VolPack / Stanford ``.den`` density file.

    The format (VolPack ``examples/denfile.c``): a 62-byte header of 29 int16 -- the
    version (1; 0x0100 when written on a machine of the other byte order), the min, max
    and len triples of the original, extracted and map boxes, the warp count -- and one
    int32 voxel count equal to the product of the map lengths, followed by that many 8-bit
    voxels with x varying fastest. The file stores no spacing or orientation.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.den`` file.
    spacing : sequence of 3 floats, optional
        ``(dz, dy, dx)`` in mm; 1 mm isotropic by default.
    memory_budget : int, optional
        Largest voxel array to allocate, in bytes (default 8 GiB).

    Returns
    -------
    Volume
        ``uint8`` array of shape ``(map_len_z, map_len_y, map_len_x)``, identity direction,
        origin 0; ``meta["den_header"]`` holds the header fields.

    Raises
    ------
    FormatError
        If the file is not a ``.den`` file, its header is inconsistent or it is truncated.
    MemoryBudgetError
        If the header declares a volume larger than ``memory_budget``.
    """
    p = Path(path)
    sp = _resolve_spacing(spacing)
    size = _file_size(p)
    with p.open("rb") as f:
        raw = f.read(DEN_HEADER_SIZE)
        if len(raw) < DEN_HEADER_SIZE:
            raise FormatError(
                f"{str(p)!r} is truncated: a .den header is {DEN_HEADER_SIZE} bytes, "
                f"the file has {size}"
            )
        header = _parse_den_header(raw, p)
        nx, ny, nz = header["map_len"]
        count = nx * ny * nz
        check_memory_budget(count, memory_budget, f"{p.name} ({nx}x{ny}x{nz} voxels)")
        if size < DEN_HEADER_SIZE + count:
            raise FormatError(
                f"{str(p)!r} is truncated: its header declares {nx}x{ny}x{nz} voxels, "
                f"expected {DEN_HEADER_SIZE + count} bytes, the file has {size}"
            )
        data = np.fromfile(f, dtype=np.uint8, count=count)
    if data.size != count:  # the file shrank while being read
        raise FormatError(f"{str(p)!r} is truncated: read {data.size} of {count} voxels")
    meta = {"source": str(p), "format": "den", "den_header": header}
    if size > DEN_HEADER_SIZE + count:
        meta["trailing_bytes"] = size - DEN_HEADER_SIZE - count
    return Volume.from_array(data.reshape(nz, ny, nx), spacing=sp, meta=meta)


def _parse_den_header(raw: bytes, path: Path) -> dict[str, Any]:
    (version,) = struct.unpack("<h", raw[:2])
    if version == _DEN_VERSION:
        order = "<"
    elif version == _DEN_VERSION_SWAPPED:
        order = ">"
    else:
        raise FormatError(
            f"{str(path)!r} is not a VolPack .den file: version field {version} "
            f"(expected {_DEN_VERSION} in either byte order)"
        )
    v = struct.unpack(order + "29hi", raw)
    header: dict[str, Any] = {"version": v[0], "byte_order": "little" if order == "<" else "big"}
    for n, name in enumerate(("orig_min", "orig_max", "orig_len", "extr_min", "extr_max",
                              "extr_len", "map_min", "map_max", "map_len")):  # fmt: skip
        header[name] = tuple(v[1 + 3 * n : 4 + 3 * n])
    header["map_warps"], header["map_length"] = v[28], v[29]
    nx, ny, nz = header["map_len"]
    if min(nx, ny, nz) <= 0:
        raise FormatError(f"{str(path)!r} has invalid .den dimensions {nx}x{ny}x{nz}")
    if header["map_length"] != nx * ny * nz:
        raise FormatError(
            f"{str(path)!r} has an inconsistent .den header: voxel count {header['map_length']} "
            f"is not {nx}*{ny}*{nz} = {nx * ny * nz}"
        )
    return header


def _write_den(volume: Volume, path: Path) -> None:
    array = volume.array
    if array.dtype != np.uint8:
        raise VolumeError(
            f"a VolPack .den file stores 8-bit voxels; the volume is {array.dtype} "
            "(rescale it to uint8 first, e.g. with numpy)"
        )
    nz, ny, nx = volume.shape
    if max(nx, ny, nz) > _DEN_MAX_LEN:
        raise VolumeError(
            f"a .den file holds at most {_DEN_MAX_LEN} voxels per axis, got {volume.shape}"
        )
    lens = (nx, ny, nz)
    maxs = (nx - 1, ny - 1, nz - 1)
    # The header write_den() in denfile.c produces: all three boxes equal, no warps.
    header = struct.pack("<29hi", _DEN_VERSION, *(0, 0, 0), *maxs, *lens, *(0, 0, 0), *maxs,
                         *lens, *(0, 0, 0), *maxs, *lens, 0, nx * ny * nz)  # fmt: skip
    with path.open("wb") as f:
        f.write(header)
        f.write(np.ascontiguousarray(array).tobytes())


# -- numpy .npy --------------------------------------------------------------------------


def read_npy(
    path: _PathLike, *, spacing: Sequence[float] | None, memory_budget: int | None = None
) -> Volume:
    """Read a 3D array saved with :func:`numpy.save`; the geometry comes from ``spacing``.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.npy`` file (format version 1 or 2; no pickled objects).
    spacing : sequence of 3 floats
        ``(dz, dy, dx)`` in mm of the array's axes ``(z, y, x)``; required, since ``.npy``
        stores no geometry. Origin 0, identity direction.
    memory_budget : int, optional
        Largest voxel array to allocate, in bytes (default 8 GiB).

    Returns
    -------
    Volume
        Native-endian, C-contiguous copy of the stored array.

    Raises
    ------
    ParameterError
        If ``spacing`` is missing or invalid.
    FormatError
        If the file is not a 3D integer or float ``.npy`` array, or it is truncated.
    MemoryBudgetError
        If the header declares an array larger than ``memory_budget``.
    """
    p = Path(path)
    if spacing is None:
        raise ParameterError(
            f"{p.name}: a .npy file stores no voxel spacing; pass spacing=(dz, dy, dx) in mm"
        )
    sp = _resolve_spacing(spacing)
    size = _file_size(p)
    with p.open("rb") as f:
        try:
            # The header alone (numpy's own parser), so nothing is allocated before checks.
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
            else:
                raise ValueError(f"unsupported .npy format version {version}")
        except ValueError as exc:
            raise FormatError(f"{str(p)!r} is not a readable .npy file: {exc}") from None
        if len(shape) != 3:
            raise FormatError(f"{str(p)!r} holds an array of shape {shape}; a volume is 3D")
        if dtype.kind not in "iuf" or dtype.itemsize > 8:
            raise FormatError(f"{str(p)!r} holds dtype {dtype}; a volume is integer or float")
        nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        what = f"{p.name} ({'x'.join(map(str, shape))} {dtype})"
        check_memory_budget(nbytes, memory_budget, what)
        offset = f.tell()
        if size < offset + nbytes:
            raise FormatError(
                f"{str(p)!r} is truncated: its header declares shape {shape} {dtype}, "
                f"expected {offset + nbytes} bytes, the file has {size}"
            )
        data = np.fromfile(f, dtype=dtype, count=int(np.prod(shape, dtype=np.int64)))
    array = data.reshape(shape, order="F" if fortran else "C")
    return Volume.from_array(_native(array), spacing=sp, meta={"source": str(p), "format": "npy"})


# -- writing -----------------------------------------------------------------------------


def save_volume(volume: Volume, path: _PathLike) -> Path:
    """Write a volume to NIfTI, NRRD, MetaImage, ``.npy`` or VolPack ``.den``.

    Parameters
    ----------
    volume : Volume
        The volume to write.
    path : str or os.PathLike
        Output file; its ending picks the format: ``.nii``/``.nii.gz`` (NIfTI-1, RAS on
        disk; SimpleITK converts), ``.nrrd``, ``.mha`` (geometry kept exactly, shear
        included), ``.npy`` (the array only: reload it with ``spacing=``), ``.den`` (uint8
        only, array only).

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    ParameterError
        If the ending is not one of :data:`SAVE_SUFFIXES`.
    VolumeError
        If the format cannot hold the volume: a sheared affine in NIfTI (ITK would silently
        make it orthogonal), a non-uint8 array in ``.den``.
    FormatError
        If the file cannot be written.
    """
    p = Path(path)
    name = p.name.lower()
    if not name.endswith(SAVE_SUFFIXES):
        raise ParameterError(
            f"cannot save {p.name!r}: the file name must end in one of {', '.join(SAVE_SUFFIXES)}"
        )
    if name.endswith(".npy"):
        np.save(p, np.ascontiguousarray(volume.array), allow_pickle=False)
        return p
    if name.endswith(".den"):
        _write_den(volume, p)
        return p
    if name.endswith((".nii", ".nii.gz")) and volume.is_sheared:
        raise VolumeError(
            "NIfTI cannot store this sheared (gantry-tilted) affine through SimpleITK, which "
            "would make it orthogonal; save as .nrrd or .mha, or load with resampling"
        )
    sitk = import_sitk()
    try:
        sitk.WriteImage(sitk_image_from_volume(volume), str(p), useCompression=name.endswith(".gz"))
    except RuntimeError as exc:
        raise FormatError(f"SimpleITK cannot write {str(p)!r}: {_sitk_message(exc)}") from None
    return p
