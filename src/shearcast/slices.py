# SPDX-License-Identifier: BSD-3-Clause
"""Reformatted planes in patient space, window/level, orientation letters and slice export.

:func:`reslice` samples a volume on a grid aligned with the patient (DICOM LPS,
PS3.3 C.7.6.2.1.1), not with the voxel array, so that every plane comes out in the same
radiological display orientation with square pixels, whatever the acquisition: axial, sagittal
or oblique stacks, anisotropic voxels and the sheared grid of an uncorrected gantry tilt.
Each output pixel centre is mapped to continuous voxel indices with
:meth:`~shearcast.volume.Volume.world_to_index` and the volume is sampled there with
trilinear interpolation; pixels outside the volume get ``fill``.

Display conventions (radiological, as on a film viewed from the patient's feet / front):

============  ======================  ===============  ==========  =========================
plane         image left / right      top / bottom     normal      stack order (index 0 ->)
============  ======================  ===============  ==========  =========================
``axial``     patient right / left    anterior /       LPS z       inferior -> superior
                                      posterior
``coronal``   patient right / left    superior /       LPS y       anterior -> posterior
                                      inferior
``sagittal``  anterior / posterior    superior /       LPS x       right -> left
                                      inferior
============  ======================  ===============  ==========  =========================

In LPS terms: the image's column axis runs along +x (axial, coronal) or +y (sagittal), the
row axis along +y (axial) or -z (coronal, sagittal).

Raw 16-bit output (:func:`to_raw16`, :func:`save_slice` with a ``uint16`` image) stores
``pixel = round(value) + offset`` with ``offset = 32768`` when the volume has negative values
(CT in Hounsfield units: -1024 HU is stored as 31744) and ``offset = 0`` otherwise (MR). The
offset is written into the file (PNG text chunk ``shearcast.offset``, TIFF ImageDescription
``shearcast.offset=N``) and :func:`read_raw16` subtracts it again.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from shearcast._atomic import atomic_path
from shearcast.errors import FormatError, ParameterError
from shearcast.volume import Volume

__all__ = [
    "FORMATS",
    "PLANES",
    "RAW16_OFFSET",
    "WINDOW_PRESETS",
    "SliceGeometry",
    "apply_window",
    "burn_letters",
    "export_slices",
    "parse_planes",
    "read_raw16",
    "reslice",
    "resolve_window",
    "save_slice",
    "slice_positions",
    "to_raw16",
]

#: The planes :func:`reslice` understands.
PLANES: tuple[str, ...] = ("axial", "coronal", "sagittal")
#: Output image formats of :func:`save_slice` (``"jpg"`` cannot hold 16-bit values).
FORMATS: tuple[str, ...] = ("png", "jpg", "tiff")
#: Window presets ``name -> (center, width)`` in the volume's units (HU for CT), plus
#: ``"auto"`` (see :func:`resolve_window`).
WINDOW_PRESETS: Mapping[str, tuple[float, float]] = {
    "brain": (40.0, 80.0),
    "bone": (400.0, 1800.0),
    "lung": (-600.0, 1500.0),
    "soft-tissue": (40.0, 400.0),
}
_PRESET_NAMES = (*WINDOW_PRESETS, "auto")
#: Offset added to raw values with negative numbers before storing them as uint16.
RAW16_OFFSET = 32768
_PNG_OFFSET_KEY = "shearcast.offset"

# Per plane: (normal LPS axis, column LPS axis, column sign, row LPS axis, row sign) and the
# letters at the (left, right, top, bottom) edges. LPS letters: +x L, +y P, +z S.
_PLANE_AXES: Mapping[str, tuple[int, int, int, int, int]] = {
    "axial": (2, 0, +1, 1, +1),
    "coronal": (1, 0, +1, 2, -1),
    "sagittal": (0, 1, +1, 2, -1),
}
_AXIS_LETTERS = (("R", "L"), ("A", "P"), ("I", "S"))  # (negative, positive) end per LPS axis

# Snap interpolation coordinates this close to an integer onto it, so that a plane through
# voxel centres reproduces the stored values exactly despite rounding in the affine inverse.
_SNAP = 1e-6
# Tolerance (in voxels) for a sample just outside the grid of voxel centres to count as inside.
_INSIDE_TOL = 1e-3


def _check_choice(name: str, value: str, choices: Sequence[str]) -> str:
    if value not in choices:
        valid = ", ".join(map(repr, choices))
        raise ParameterError(f"{name} must be one of {valid}; got {value!r}")
    return value


@dataclasses.dataclass(frozen=True)
class SliceGeometry:
    """Where a resliced image lies in patient space.

    Attributes
    ----------
    plane : str
        ``"axial"``, ``"coronal"`` or ``"sagittal"``.
    position_mm : float
        LPS coordinate along the plane's normal (z, y or x) in mm.
    index : int or None
        Position in the stack of :func:`slice_positions`, when the plane is one of them.
    shape : tuple of int
        Image ``(rows, columns)``.
    pixel_spacing : float
        Size of the square pixels in mm.
    origin : tuple of 3 floats
        LPS position of the centre of pixel ``[0, 0]`` (top left).
    right : tuple of 3 floats
        LPS unit vector along increasing column index.
    down : tuple of 3 floats
        LPS unit vector along increasing row index.
    labels : mapping
        Patient direction letter at each image edge: keys ``"left"``, ``"right"``,
        ``"top"``, ``"bottom"``; values among ``L R A P S I``.
    """

    plane: str
    position_mm: float
    index: int | None
    shape: tuple[int, int]
    pixel_spacing: float
    origin: tuple[float, float, float]
    right: tuple[float, float, float]
    down: tuple[float, float, float]
    labels: Mapping[str, str]

    def pixel_to_world(self, rows: npt.ArrayLike, cols: npt.ArrayLike) -> np.ndarray:
        """LPS positions ``(..., 3)`` in mm of pixel centres ``(rows, cols)``."""
        r = np.asarray(rows, dtype=np.float64)[..., None]
        c = np.asarray(cols, dtype=np.float64)[..., None]
        s = self.pixel_spacing
        o, rt, dn = (np.asarray(v) for v in (self.origin, self.right, self.down))
        return np.asarray(o + c * s * rt + r * s * dn)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary of the geometry."""
        d = dataclasses.asdict(self)
        d["labels"] = dict(self.labels)
        for key in ("shape", "origin", "right", "down"):
            d[key] = list(d[key])
        return d


# -- sampling grid ---------------------------------------------------------------------


def _bounds(volume: Volume) -> tuple[np.ndarray, np.ndarray]:
    corners = volume.corners
    return corners.min(axis=0), corners.max(axis=0)


def slice_positions(volume: Volume, plane: str = "axial") -> np.ndarray:
    """LPS positions (mm, along the plane's normal) of the stack of planes through a volume.

    One plane per voxel layer: the step is the extent, along the normal, of one step of the
    voxel axis most aligned with it (the slice spacing for an axial CT and an axial plane),
    and the stack is centred in the volume's bounding box, so for a volume aligned with the
    patient axes every plane passes through voxel centres. Ordered by increasing LPS
    coordinate (see the module's table).

    Parameters
    ----------
    volume : Volume
    plane : {"axial", "coronal", "sagittal"}

    Returns
    -------
    numpy.ndarray
        float64 ``(n,)``.
    """
    _check_choice("plane", plane, PLANES)
    normal = _PLANE_AXES[plane][0]
    lo, hi = _bounds(volume)
    # The voxel axis (column of the affine) with the largest component along the normal.
    components = np.abs(volume.affine[normal, :3])
    step = float(components.max())
    extent = float(hi[normal] - lo[normal])
    n = math.floor(extent / step + 1e-6) + 1
    centre = 0.5 * float(lo[normal] + hi[normal])
    return np.asarray(centre + (np.arange(n) - 0.5 * (n - 1)) * step)


def _plane_grid(
    volume: Volume, plane: str, *, spacing: float | None, size: tuple[int, int] | None
) -> tuple[float, tuple[int, int], np.ndarray, np.ndarray, np.ndarray]:
    """Pixel size, (rows, cols), LPS origin of pixel [0, 0] (normal coord 0), right, down."""
    _normal, col_axis, col_sign, row_axis, row_sign = _PLANE_AXES[plane]
    lo, hi = _bounds(volume)
    extent_c = float(hi[col_axis] - lo[col_axis])
    extent_r = float(hi[row_axis] - lo[row_axis])
    if spacing is not None:
        pixel = float(spacing)
    elif size is not None:
        # Fit the bounding box of the voxel centres into the requested image.
        pixel = max(extent_c / max(size[0] - 1, 1), extent_r / max(size[1] - 1, 1))
    else:
        pixel = 0.0
    if not pixel > 0.0:
        pixel = min(volume.spacing)
    if size is not None:
        w, h = size
    else:
        w = math.floor(extent_c / pixel + 1e-6) + 1
        h = math.floor(extent_r / pixel + 1e-6) + 1
    right = np.zeros(3)
    right[col_axis] = col_sign
    down = np.zeros(3)
    down[row_axis] = row_sign
    # Centre the pixel grid on the bounding box so both edges are treated alike.
    centre = 0.5 * (lo + hi)
    origin = centre - 0.5 * (w - 1) * pixel * right - 0.5 * (h - 1) * pixel * down
    return pixel, (h, w), origin, right, down


def _trilinear(array: np.ndarray, ijk: np.ndarray, fill: float) -> np.ndarray:
    """Sample ``array[k, j, i]`` at continuous ``ijk (..., 3)``; ``fill`` outside."""
    out = np.full(ijk.shape[:-1], fill, dtype=np.float32)
    nz, ny, nx = array.shape
    sizes = (nx, ny, nz)
    inside = np.ones(ijk.shape[:-1], dtype=bool)
    for axis, n in enumerate(sizes):
        c = ijk[..., axis]
        inside &= (c >= -_INSIDE_TOL) & (c <= n - 1 + _INSIDE_TOL)
    if not inside.any():
        return out
    pts = ijk[inside]
    lows: list[np.ndarray] = []
    highs: list[np.ndarray] = []
    fracs: list[np.ndarray] = []
    for axis, n in enumerate(sizes):
        c = np.clip(pts[:, axis], 0.0, n - 1.0)
        nearest = np.rint(c)
        c = np.where(np.abs(c - nearest) < _SNAP, nearest, c)
        c0 = np.minimum(np.floor(c).astype(np.intp), max(n - 2, 0))
        lows.append(c0)
        highs.append(np.minimum(c0 + 1, n - 1))
        fracs.append(c - c0)
    (i0, j0, k0), (i1, j1, k1), (fi, fj, fk) = lows, highs, fracs
    a = array
    # Interpolate along i, then j, then k (Levoy-style separable trilinear reconstruction).
    c00 = a[k0, j0, i0] * (1 - fi) + a[k0, j0, i1] * fi
    c01 = a[k0, j1, i0] * (1 - fi) + a[k0, j1, i1] * fi
    c10 = a[k1, j0, i0] * (1 - fi) + a[k1, j0, i1] * fi
    c11 = a[k1, j1, i0] * (1 - fi) + a[k1, j1, i1] * fi
    c0 = c00 * (1 - fj) + c01 * fj
    c1 = c10 * (1 - fj) + c11 * fj
    out[inside] = c0 * (1 - fk) + c1 * fk
    return out


def reslice(
    volume: Volume,
    plane: str = "axial",
    *,
    index: int | None = None,
    position_mm: float | None = None,
    spacing: float | None = None,
    size: tuple[int, int] | None = None,
    fill: float | None = None,
) -> tuple[np.ndarray, SliceGeometry]:
    """Sample one axial, coronal or sagittal plane of a volume in patient space.

    Parameters
    ----------
    volume : Volume
        Any geometry: oblique, anisotropic, sheared (gantry tilt).
    plane : {"axial", "coronal", "sagittal"}
        Plane orientation; display conventions in the module docstring.
    index : int, optional
        Which plane of :func:`slice_positions` (0 = most inferior / anterior / right).
    position_mm : float, optional
        LPS coordinate of the plane along its normal (z for axial, y for coronal, x for
        sagittal). Give at most one of ``index`` and ``position_mm``; with neither, the
        middle plane of the stack.
    spacing : float, optional
        Pixel size in mm (square pixels). Default: the volume's smallest voxel spacing, or
        with ``size`` whatever fits the volume into the image.
    size : (width, height), optional
        Output size in pixels; the volume is centred in it with its aspect ratio kept.
    fill : float, optional
        Value of pixels outside the volume; default the volume's minimum.

    Returns
    -------
    image : numpy.ndarray
        float32 ``(rows, cols)`` in the volume's units, top row first.
    geometry : SliceGeometry

    Raises
    ------
    ParameterError
        For an unknown plane, both ``index`` and ``position_mm``, an index outside the stack,
        a position outside the volume, or a non-positive spacing or size.

    Examples
    --------
    >>> import numpy as np
    >>> from shearcast import Volume
    >>> from shearcast.slices import reslice
    >>> vol = Volume.from_array(np.zeros((4, 6, 8), np.int16), spacing=(3.0, 1.0, 1.0))
    >>> image, geom = reslice(vol, "coronal", index=2)
    >>> image.shape, geom.labels["top"]
    ((10, 8), 'S')
    """
    _check_choice("plane", plane, PLANES)
    if index is not None and position_mm is not None:
        raise ParameterError("give at most one of index and position_mm")
    if spacing is not None and not (math.isfinite(spacing) and spacing > 0):
        raise ParameterError(f"spacing must be a finite positive number of mm; got {spacing!r}")
    if size is not None:
        size = _check_size(size)
    positions = slice_positions(volume, plane)
    normal = _PLANE_AXES[plane][0]
    if position_mm is None:
        if index is None:
            index = len(positions) // 2
        if not 0 <= index < len(positions):
            raise ParameterError(
                f"index must be in 0..{len(positions) - 1} for the {plane} planes of this volume; "
                f"got {index}"
            )
        position = float(positions[index])
    else:
        position = float(position_mm)
        lo, hi = _bounds(volume)
        tol = 1e-6 * max(1.0, float(hi[normal] - lo[normal]))
        if not lo[normal] - tol <= position <= hi[normal] + tol:
            axis = "xyz"[normal]
            raise ParameterError(
                f"position_mm={position_mm!r} lies outside the volume's extent along LPS {axis}: "
                f"{lo[normal]:.3f} .. {hi[normal]:.3f} mm"
            )
        matches = np.flatnonzero(np.abs(positions - position) < 1e-6)
        index = int(matches[0]) if matches.size else None

    pixel, (h, w), origin, right, down = _plane_grid(volume, plane, spacing=spacing, size=size)
    origin = origin.copy()
    origin[normal] = position
    # Voxel indices are affine in (row, col): ijk = ijk(origin) + col * di/dcol + row * di/drow.
    ijk0 = volume.world_to_index(origin)
    inv = np.linalg.inv(volume.affine)[:3, :3]
    d_col = inv @ (right * pixel)
    d_row = inv @ (down * pixel)
    rows = np.arange(h, dtype=np.float64)[:, None, None]
    cols = np.arange(w, dtype=np.float64)[None, :, None]
    ijk = ijk0 + cols * d_col + rows * d_row
    fill_value = float(volume.array.min()) if fill is None else float(fill)
    image = _trilinear(volume.array, ijk, fill_value)

    (neg_c, pos_c) = _AXIS_LETTERS[_PLANE_AXES[plane][1]]
    (neg_r, pos_r) = _AXIS_LETTERS[_PLANE_AXES[plane][3]]
    col_sign, row_sign = _PLANE_AXES[plane][2], _PLANE_AXES[plane][4]
    labels = {
        "left": neg_c if col_sign > 0 else pos_c,
        "right": pos_c if col_sign > 0 else neg_c,
        "top": neg_r if row_sign > 0 else pos_r,
        "bottom": pos_r if row_sign > 0 else neg_r,
    }
    geometry = SliceGeometry(
        plane=plane,
        position_mm=position,
        index=index,
        shape=(h, w),
        pixel_spacing=pixel,
        origin=_tuple3(origin),
        right=_tuple3(right),
        down=_tuple3(down),
        labels=labels,
    )
    return image, geometry


def _tuple3(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _check_size(size: Sequence[int]) -> tuple[int, int]:
    try:
        w, h = (int(s) for s in size)
    except (TypeError, ValueError):
        raise ParameterError(f"size must be (width, height) in pixels; got {size!r}") from None
    if w <= 0 or h <= 0 or (w, h) != tuple(size):
        raise ParameterError(f"size must be two positive integers (width, height); got {size!r}")
    return (w, h)


# -- window / level --------------------------------------------------------------------


def apply_window(image: npt.ArrayLike, center: float, width: float) -> np.ndarray:
    """Map values to 8-bit grey levels with a linear window (DICOM PS3.3 C.11.2.1.2.1).

    With ``c = center`` and ``w = width``: values ``<= c - 0.5 - (w - 1) / 2`` give 0,
    values ``> c - 0.5 + (w - 1) / 2`` give 255, and in between
    ``y = ((x - (c - 0.5)) / (w - 1) + 0.5) * 255``, rounded to the nearest integer (halves to
    even). NaN maps to 0.

    Parameters
    ----------
    image : array_like
        Values in the volume's units (HU for CT).
    center, width : float
        Window Center (0028,1050) and Window Width (0028,1051); ``width >= 1``.

    Returns
    -------
    numpy.ndarray
        uint8, same shape.
    """
    c = float(center)
    w = float(width)
    if not (math.isfinite(c) and math.isfinite(w)):
        raise ParameterError(f"window center and width must be finite; got {center!r}, {width!r}")
    if w < 1.0:
        raise ParameterError(f"window width must be >= 1 (DICOM PS3.3 C.11.2.1.2.1); got {width!r}")
    x = np.asarray(image, dtype=np.float64)
    lo = c - 0.5 - (w - 1.0) / 2.0
    hi = c - 0.5 + (w - 1.0) / 2.0
    with np.errstate(invalid="ignore", divide="ignore"):
        # w == 1 collapses the ramp to a step; the branches below cover every value then.
        y = ((x - (c - 0.5)) / (w - 1.0) + 0.5) * 255.0 if w > 1.0 else np.zeros_like(x)
    y = np.where(x <= lo, 0.0, np.where(x > hi, 255.0, y))
    y = np.nan_to_num(y, nan=0.0)
    return np.asarray(np.clip(np.rint(y), 0, 255).astype(np.uint8))


def _first_number(value: Any) -> float | None:
    # WindowCenter/Width are multi-valued (VM 1-n); the first pair is the default.
    if isinstance(value, str):
        value = value.replace("\\", " ").split()
    if isinstance(value, Sequence | np.ndarray) and not isinstance(value, str):
        if len(value) == 0:
            return None
        value = value[0]
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


# Other spellings a Volume built elsewhere may carry.
_META_WINDOW_KEYS = (("window_center", "window_width"), ("WindowCenter", "WindowWidth"))


def resolve_window(
    volume: Volume,
    *,
    window: tuple[float, float] | None = None,
    preset: str | None = None,
) -> tuple[float, float]:
    """The ``(center, width)`` to display a volume with.

    Parameters
    ----------
    volume : Volume
    window : (center, width), optional
        Explicit values; win over ``preset``.
    preset : {"brain", "bone", "lung", "soft-tissue", "auto"}, optional
        A named window (:data:`WINDOW_PRESETS`) or ``"auto"`` (the default): the file's own
        Window Center/Width (0028,1050/1051) as the loader kept them in
        ``volume.meta["window_presets"]`` (the first pair when multi-valued), else the
        1st..99th percentile of the voxel values.
    """
    if window is not None:
        center, width = (float(v) for v in window)
        if not width >= 1.0:
            raise ParameterError(f"window width must be >= 1; got {width!r}")
        return center, width
    preset = "auto" if preset is None else preset
    _check_choice("preset", preset, _PRESET_NAMES)
    if preset != "auto":
        return WINDOW_PRESETS[preset]
    # shearcast.io keeps Window Center/Width pairs as meta["window_presets"].
    for pair in volume.meta.get("window_presets") or ():
        if isinstance(pair, Mapping):
            c, w = _first_number(pair.get("center")), _first_number(pair.get("width"))
            if c is not None and w is not None and w >= 1.0:
                return c, w
    for c_key, w_key in _META_WINDOW_KEYS:
        c = _first_number(volume.meta.get(c_key))
        w = _first_number(volume.meta.get(w_key))
        if c is not None and w is not None and w >= 1.0:
            return c, w
    lo, hi = (float(v) for v in np.percentile(volume.array, [1.0, 99.0]))
    return 0.5 * (lo + hi), max(hi - lo, 1.0)


# -- orientation letters ----------------------------------------------------------------

# A 5x7 bitmap font for the six patient direction letters (one string per row, '#' = ink).
_GLYPHS: Mapping[str, tuple[str, ...]] = {
    "L": ("#....", "#....", "#....", "#....", "#....", "#....", "#####"),
    "R": ("####.", "#...#", "#...#", "####.", "#.#..", "#..#.", "#...#"),
    "A": (".###.", "#...#", "#...#", "#####", "#...#", "#...#", "#...#"),
    "P": ("####.", "#...#", "#...#", "####.", "#....", "#....", "#...."),
    "S": (".####", "#....", "#....", ".###.", "....#", "....#", "####."),
    "I": ("#####", "..#..", "..#..", "..#..", "..#..", "..#..", "#####"),
}


def _glyph(letter: str, scale: int) -> np.ndarray:
    rows = _GLYPHS[letter]
    bitmap = np.array([[ch == "#" for ch in row] for row in rows], dtype=bool)
    return np.kron(bitmap, np.ones((scale, scale), dtype=bool)).astype(bool)


def burn_letters(
    image: npt.ArrayLike, labels: Mapping[str, str], *, scale: int | None = None
) -> np.ndarray:
    """Draw patient direction letters at the middle of each image edge.

    White letters with a one-pixel black outline, from a built-in 5x7 bitmap font (no font
    file needed).

    Parameters
    ----------
    image : array_like
        uint8 ``(h, w)`` grey or ``(h, w, 3 | 4)`` colour.
    labels : mapping
        Letters for ``"left"``, ``"right"``, ``"top"``, ``"bottom"`` (e.g.
        :attr:`SliceGeometry.labels`); each among ``L R A P S I``. Missing keys are skipped.
    scale : int, optional
        Font magnification; default ``max(1, min(h, w) // 100)``.

    Returns
    -------
    numpy.ndarray
        A new uint8 image of the same shape.
    """
    out = np.array(image, dtype=np.uint8, copy=True)
    if out.ndim not in (2, 3):
        raise ParameterError(f"image must be (h, w) or (h, w, channels); got shape {out.shape}")
    h, w = out.shape[:2]
    s = max(1, min(h, w) // 100) if scale is None else int(scale)
    if s < 1:
        raise ParameterError(f"scale must be >= 1; got {scale!r}")
    gh, gw = 7 * s, 5 * s
    margin = 2 * s + 1
    anchors = {
        "left": (h // 2 - gh // 2, margin),
        "right": (h // 2 - gh // 2, w - margin - gw),
        "top": (margin, w // 2 - gw // 2),
        "bottom": (h - margin - gh, w // 2 - gw // 2),
    }
    white = 255
    for edge, letter in labels.items():
        if edge not in anchors:
            raise ParameterError(f"label edges must be among {', '.join(anchors)}; got {edge!r}")
        if letter not in _GLYPHS:
            raise ParameterError(f"letters must be among {' '.join(_GLYPHS)}; got {letter!r}")
        ink = _glyph(letter, s)
        # Outline: the ink dilated by one pixel in the 8-neighbourhood.
        padded = np.pad(ink, 1)
        outline = np.zeros_like(padded)
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                outline |= np.roll(np.roll(padded, dy, axis=0), dx, axis=1)
        top, left = anchors[edge]
        for mask, value in ((outline, 0), (np.pad(ink, 1), white)):
            y0, x0 = top - 1, left - 1
            ys, xs = np.nonzero(mask)
            ys, xs = ys + y0, xs + x0
            ok = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
            out[ys[ok], xs[ok]] = value
    return out


# -- 16-bit raw values and files --------------------------------------------------------


def to_raw16(image: npt.ArrayLike, *, offset: int) -> np.ndarray:
    """Store values as uint16: ``round(value) + offset``, clipped to 0..65535."""
    x = np.asarray(image, dtype=np.float64)
    return np.asarray(np.clip(np.rint(x) + offset, 0, 65535).astype(np.uint16))


def raw16_offset(volume: Volume) -> int:
    """The offset :func:`export_slices` uses: 32768 with negative values, else 0."""
    return RAW16_OFFSET if float(volume.array.min()) < 0 else 0


def save_slice(
    image: npt.ArrayLike,
    path: str | os.PathLike[str],
    *,
    format: str | None = None,
    offset: int = 0,
) -> Path:
    """Write a slice image atomically (temporary file, then ``os.replace``).

    Parameters
    ----------
    image : array_like
        uint8 ``(h, w)`` or ``(h, w, 3 | 4)``, or uint16 ``(h, w)`` raw values (PNG/TIFF).
    path : path
        Target file.
    format : {"png", "jpg", "tiff"}, optional
        Default: from the file name's extension.
    offset : int
        For uint16 images: the offset recorded in the file (see :func:`read_raw16`).
    """
    from PIL import Image, PngImagePlugin

    target = Path(path)
    suffix = target.suffix.lower()
    fmt = format or {".jpeg": "jpg", ".tif": "tiff"}.get(suffix, suffix[1:])
    _check_choice("format", fmt, FORMATS)
    arr = np.ascontiguousarray(image)
    options: dict[str, Any] = {}
    if arr.dtype == np.uint16:
        if fmt == "jpg":
            raise ParameterError("16-bit raw output needs format 'png' or 'tiff', not 'jpg'")
        if arr.ndim != 2:
            raise ParameterError(f"a 16-bit image must be (h, w); got shape {arr.shape}")
        if fmt == "png":
            info = PngImagePlugin.PngInfo()
            info.add_text(_PNG_OFFSET_KEY, str(int(offset)))
            options["pnginfo"] = info
        else:
            options["description"] = f"{_PNG_OFFSET_KEY}={int(offset)}"
    elif arr.dtype != np.uint8:
        raise ParameterError(f"image must be uint8 or uint16; got {arr.dtype}")
    if fmt == "jpg":
        options["quality"] = 95
    pil_format = {"png": "PNG", "jpg": "JPEG", "tiff": "TIFF"}[fmt]
    with atomic_path(target) as tmp:
        Image.fromarray(arr).save(tmp, format=pil_format, **options)
    return target


def read_raw16(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a 16-bit PNG/TIFF written by :func:`save_slice`; return the values (float64).

    The stored offset is subtracted (0 for files without one).
    """
    from PIL import Image

    with Image.open(path) as im:
        if im.mode not in ("I;16", "I;16B", "I"):
            raise FormatError(f"{os.fspath(path)!r} is not a 16-bit grey image (mode {im.mode})")
        text = getattr(im, "text", {}) or {}
        stored = text.get(_PNG_OFFSET_KEY)
        if stored is None and hasattr(im, "tag_v2"):
            desc = str(im.tag_v2.get(270, ""))
            if desc.startswith(_PNG_OFFSET_KEY + "="):
                stored = desc.split("=", 1)[1]
        values = np.asarray(im, dtype=np.float64)
    return np.asarray(values - float(stored or 0))


# -- export -----------------------------------------------------------------------------


def parse_planes(planes: str | Iterable[str]) -> tuple[str, ...]:
    """``"all"`` -> every plane; a name or names -> validated tuple."""
    names = (planes,) if isinstance(planes, str) else tuple(planes)
    if names == ("all",):
        return PLANES
    for name in names:
        _check_choice("plane", name, (*PLANES, "all"))
    return tuple(dict.fromkeys(PLANES if "all" in names else names))


def export_slices(
    volume: Volume,
    out_dir: str | os.PathLike[str],
    *,
    planes: str | Iterable[str] = "axial",
    window: tuple[float, float] | None = None,
    preset: str | None = None,
    every: int = 1,
    format: str = "png",
    size: tuple[int, int] | None = None,
    letters: bool = False,
    raw16: bool = False,
) -> list[Path]:
    """Write every ``every``-th plane of each orientation as an image file.

    Files are ``out_dir/<plane>_<index:04d>.<format>`` (index in :func:`slice_positions`),
    each written atomically.

    Parameters
    ----------
    volume : Volume
    out_dir : path
        Created if missing.
    planes : str or iterable of str
        ``"axial"``, ``"coronal"``, ``"sagittal"``, several of them, or ``"all"``.
    window, preset
        Display window, see :func:`resolve_window` (``"auto"`` by default). Ignored with
        ``raw16``.
    every : int
        Keep planes 0, every, 2 * every, ...
    format : {"png", "jpg", "tiff"}
    size : (width, height), optional
        Output size (aspect ratio kept, volume centred); default one pixel per smallest
        voxel spacing.
    letters : bool
        Burn in orientation letters (8-bit output only).
    raw16 : bool
        Write uint16 raw values (``value + offset``, see the module docstring) instead of
        windowed 8-bit grey; needs ``png`` or ``tiff``.

    Returns
    -------
    list of Path
        The files written, plane by plane.
    """
    plane_names = parse_planes(planes)
    _check_choice("format", format, FORMATS)
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ParameterError(f"every must be a positive integer; got {every!r}")
    if raw16 and format == "jpg":
        raise ParameterError("raw16 output needs format 'png' or 'tiff', not 'jpg'")
    if raw16 and letters:
        raise ParameterError("letters cannot be burned into raw16 output (it holds values)")
    center, width = resolve_window(volume, window=window, preset=preset)
    offset = raw16_offset(volume) if raw16 else 0
    fill = float(volume.array.min())
    out = Path(out_dir)
    written: list[Path] = []
    for plane in plane_names:
        n = len(slice_positions(volume, plane))
        for index in range(0, n, every):
            image, geometry = reslice(volume, plane, index=index, size=size, fill=fill)
            pixels: np.ndarray
            if raw16:
                pixels = to_raw16(image, offset=offset)
            else:
                pixels = apply_window(image, center, width)
                if letters:
                    pixels = burn_letters(pixels, geometry.labels)
            path = out / f"{plane}_{index:04d}.{format}"
            written.append(save_slice(pixels, path, format=format, offset=offset))
    return written
