# SPDX-License-Identifier: BSD-3-Clause
"""Slice geometry of a DICOM stack and its correction onto a regular grid.

Frames (PS3.3 C.7.6.2.1.1): ``R`` and ``C`` are the row and column direction cosines of
ImageOrientationPatient, ``N = R x C`` the slice normal; a pixel ``(i, j)`` of slice ``s``
sits at ``P_s + i * dx * R + j * dy * C`` with ``P_s`` its ImagePositionPatient,
``dx = PixelSpacing[1]`` (between columns) and ``dy = PixelSpacing[0]`` (between rows).

* **Order and spacing** come from ``s_n = P_s . N`` only (never InstanceNumber,
  SliceLocation or SliceThickness).
* **Gantry tilt**: when ``P_s - P_0`` has a component in the image plane the stack is
  sheared. Its in-plane offset in pixels is ``a_s = (P_s - P_0) . R / dx`` and
  ``b_s = (P_s - P_0) . C / dy``. The raw stack's affine then has the mean step as its
  ``k`` column (valid, but not orthogonal).
* **Correction** (the way dcm2niix does it, ``nii_saveNII3Dtilt`` then ``nii_saveNII3Deq``):
  the output grid stays in the acquisition plane (axes ``R, C, N``), widened so every
  slice fits: ``nx' = nx + ceil(max a - min a)``, likewise ``ny'``. Each output slice at
  normal position ``s`` is linearly interpolated between the two raw slices around it, each
  sampled at its in-plane offset (bilinear; a pure shift along ``C`` for a tilt about the
  row axis). Non-uniform spacing is resampled at the smallest gap, at most ``2 n`` slices.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

__all__ = ["StackGeometry", "analyse_stack", "resample_slices", "shift_plane"]

#: Gaps that differ from the median by more than this fraction make the spacing non-uniform.
UNIFORM_REL_TOL = 0.01
#: ... or by more than this many mm (for very thin slices).
UNIFORM_ABS_TOL = 0.01
#: A stack whose slices drift by more than this many pixels in their plane is sheared.
SHEAR_TOL_PX = 0.1


@dataclasses.dataclass(frozen=True)
class StackGeometry:
    """Geometry of one sorted stack: raw (as acquired) and corrected grid."""

    order: tuple[int, ...]  # index into the input records, sorted along the normal
    positions: np.ndarray  # (n, 3) IPP of the sorted slices
    along_normal: np.ndarray  # (n,) s_n of the sorted slices
    row: np.ndarray
    col: np.ndarray
    normal: np.ndarray
    dx: float
    dy: float
    rows: int
    columns: int
    gaps: np.ndarray  # (n-1,)
    uniform: bool
    n_missing: int
    tilt_deg: float  # signed angle between the mean IPP step and N, about R
    sheared: bool
    offsets: np.ndarray  # (n, 2) in-plane offsets (a_s, b_s) in pixels
    slice_step: float  # spacing used for a single slice or the raw mean gap
    raw_affine: np.ndarray
    grid_shape: tuple[int, int, int]  # corrected (nz, ny, nx)
    grid_affine: np.ndarray
    grid_positions: np.ndarray  # (nz',) normal positions of the corrected slices

    @property
    def n(self) -> int:
        return len(self.order)

    @property
    def needs_resampling(self) -> bool:
        """True when the raw stack is not a regular orthogonal grid."""
        return self.sheared or not self.uniform


def _unit(v: npt.ArrayLike) -> np.ndarray:
    a = np.asarray(v, float)
    norm = float(np.linalg.norm(a))
    return a / norm if norm > 0 else a


def analyse_stack(
    positions: Sequence[Sequence[float]] | None,
    orientation: Sequence[float] | None,
    pixel_spacing: Sequence[float] | None,
    rows: int,
    columns: int,
    *,
    fallback_step: float | None = None,
    count: int | None = None,
) -> StackGeometry:
    """Sort a stack along its normal and work out its raw and corrected grids.

    Parameters
    ----------
    positions : (n, 3) array_like or None
        ImagePositionPatient (0020,0032) of each slice, in input order. None (or
        missing orientation) means no patient geometry: an identity grid is used.
    orientation : sequence of 6 floats or None
        ImageOrientationPatient (0020,0037), PS3.3 C.7.6.2.1.1.
    pixel_spacing : (row spacing, column spacing) or None
        PixelSpacing (0028,0030); 1 mm when absent.
    rows, columns : int
        Slice size.
    fallback_step : float, optional
        Slice step for a single slice (SpacingBetweenSlices or SliceThickness); 1 mm
        when not given.
    count : int, optional
        Number of slices when ``positions`` is None (default 1): every slice is kept,
        stacked in input order at ``fallback_step`` on the identity grid, so that no
        image is ever dropped for lack of geometry.
    """
    if positions is not None:
        n_in = len(positions)
    else:
        n_in = max(1, count or 1)
    if orientation is None or positions is None:
        row, col = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
        pos = np.zeros((n_in, 3))
        pos[:, 2] = np.arange(n_in) * (fallback_step or 1.0)
    else:
        row, col = _unit(orientation[:3]), _unit(orientation[3:6])
        pos = np.asarray(positions, float).reshape(n_in, 3)
    normal = _unit(np.cross(row, col))
    dy, dx = (float(pixel_spacing[0]), float(pixel_spacing[1])) if pixel_spacing else (1.0, 1.0)
    s_all = pos @ normal
    order = tuple(int(i) for i in np.argsort(s_all, kind="stable"))
    pos = pos[list(order)]
    s = s_all[list(order)]
    gaps = np.diff(s)
    n = len(order)
    if n > 1:
        median = float(np.median(gaps))
        tol = max(UNIFORM_ABS_TOL, UNIFORM_REL_TOL * median)
        uniform = bool(np.all(np.abs(gaps - median) <= tol))
        # A gap that is (close to) a multiple of the usual one hides missing slices.
        n_missing = 0
        if not uniform and median > 0:
            for g in gaps:
                k = round(g / median)
                if k >= 2 and abs(g - k * median) <= max(tol, 0.1 * median):
                    n_missing += k - 1
        step_vec = (pos[-1] - pos[0]) / (n - 1)
        slice_step = float((s[-1] - s[0]) / (n - 1))
    else:
        uniform, n_missing = True, 0
        slice_step = float(fallback_step or 1.0)
        step_vec = normal * slice_step
    d = pos - pos[0]
    offsets = np.stack([d @ row / dx, d @ col / dy], axis=1)
    sheared = bool(n > 1 and np.max(np.abs(offsets)) > SHEAR_TOL_PX)
    tilt = (
        math.degrees(math.atan2(float(step_vec @ col), float(step_vec @ normal))) if n > 1 else 0.0
    )
    if not sheared:
        tilt = 0.0 if abs(tilt) < 1e-3 else tilt

    raw = np.eye(4)
    raw[:3, 0] = row * dx
    raw[:3, 1] = col * dy
    raw[:3, 2] = step_vec
    raw[:3, 3] = pos[0]

    # Corrected grid in the acquisition plane: widen to hold every shifted slice.
    amin, amax = float(offsets[:, 0].min()), float(offsets[:, 0].max())
    bmin, bmax = float(offsets[:, 1].min()), float(offsets[:, 1].max())
    if sheared:
        nx2 = columns + math.ceil(amax - amin - 1e-6)
        ny2 = rows + math.ceil(bmax - bmin - 1e-6)
    else:
        amin = bmin = 0.0
        nx2, ny2 = columns, rows
    if n > 1 and not uniform:
        # dcm2niix's rule (nii_saveNII3Deq): the smallest gap, but at most 2 n slices.
        span = float(s[-1] - s[0])
        positive = gaps[gaps > 0]
        step = float(positive.min()) if positive.size else slice_step
        nz2 = round(span / step) + 1
        if nz2 > 2 * n:
            nz2 = 2 * n
        step = span / (nz2 - 1)
        grid_s = s[0] + step * np.arange(nz2)
    else:
        nz2, step = n, slice_step
        grid_s = s.copy() if n > 1 else s
    grid = np.eye(4)
    grid[:3, 0] = row * dx
    grid[:3, 1] = col * dy
    grid[:3, 2] = normal * step
    grid[:3, 3] = pos[0] + amin * dx * row + bmin * dy * col
    return StackGeometry(
        order=order,
        positions=pos,
        along_normal=s,
        row=row,
        col=col,
        normal=normal,
        dx=dx,
        dy=dy,
        rows=rows,
        columns=columns,
        gaps=gaps,
        uniform=uniform,
        n_missing=n_missing,
        tilt_deg=float(tilt),
        sheared=sheared,
        offsets=offsets - np.array([amin, bmin]),
        slice_step=slice_step,
        raw_affine=raw,
        grid_shape=(nz2, ny2, nx2),
        grid_affine=grid,
        grid_positions=np.asarray(grid_s, float),
    )


def shift_plane(
    src: np.ndarray,
    di: float,
    dj: float,
    out: np.ndarray,
    fill: float,
    scratch: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """``out[J, I] = src(J - dj, I - di)`` with bilinear interpolation; outside is ``fill``.

    ``(di, dj)`` is where the source slice's pixel ``(0, 0)`` lands in the output grid,
    in output pixels. Works on float64 ``out``; the four shifted copies are accumulated
    with their weights, so the cost is four passes over the slice. ``scratch``: two
    float64 planes of ``out``'s shape (products and weight sums), so that repeated calls
    allocate nothing plane-sized.
    """
    ny, nx = src.shape
    oy, ox = out.shape
    prod, weight_total = scratch if scratch is not None else (np.empty_like(out),) * 2
    out.fill(0.0)
    weight_total.fill(0.0)
    i0, fi = math.floor(di), di - math.floor(di)
    j0, fj = math.floor(dj), dj - math.floor(dj)
    # Output pixel J takes src[J - j0 - 1] * fj + src[J - j0] * (1 - fj) (likewise in i).
    for sj, wj in ((0, 1.0 - fj), (1, fj)):
        if wj <= 1e-12:
            continue
        for si, wi in ((0, 1.0 - fi), (1, fi)):
            w = wj * wi
            if w <= 1e-12:
                continue
            # Destination window for src placed at offset (j0 + sj, i0 + si).
            y0, x0 = j0 + sj, i0 + si
            ya, yb = max(0, y0), min(oy, y0 + ny)
            xa, xb = max(0, x0), min(ox, x0 + nx)
            if ya >= yb or xa >= xb:
                continue
            block = src[ya - y0 : yb - y0, xa - x0 : xb - x0]
            window = prod[ya:yb, xa:xb]
            np.multiply(block, w, out=window)
            out[ya:yb, xa:xb] += window
            weight_total[ya:yb, xa:xb] += w
    if fill != 0.0:
        # Pixels (partly) outside the source blend with the fill value.
        np.subtract(1.0, weight_total, out=weight_total)
        weight_total *= fill
        out += weight_total


def _bracket(s: np.ndarray, st: float) -> tuple[int, int, float]:
    """Raw slices ``a <= b`` around normal position ``st`` and the weight of ``b``."""
    if len(s) == 1:
        return 0, 0, 0.0
    b = int(np.searchsorted(s, st, side="left"))
    b = min(max(b, 1), len(s) - 1)
    a = b - 1
    span = s[b] - s[a]
    w = float((st - s[a]) / span) if span > 0 else 0.0
    return a, b, min(max(w, 0.0), 1.0)


def resample_slices(
    geom: StackGeometry,
    get_slice: Callable[[int], np.ndarray | None],
    out: np.ndarray,
    *,
    fill: float,
    prefetch: Callable[[Sequence[int]], None] | None = None,
) -> list[int]:
    """Fill ``out`` (shape ``geom.grid_shape``) from the raw sorted slices.

    ``get_slice(q)`` returns raw sorted slice ``q`` (2D, modality values), or None when
    it could not be decoded: such a slice is treated as missing, i.e. the output slices
    around it are interpolated between the nearest decoded neighbours (or take the
    nearest one at the ends of the stack). Work goes one output slice at a time, so only
    a few raw slices and five float64 planes are alive; ``prefetch(qs)`` (optional) is
    told which raw slices come next so that they can be decoded ahead on a thread pool.

    Returns the raw slices that were missing (sorted).
    """
    nz2, ny2, nx2 = geom.grid_shape
    s = geom.along_normal
    n = len(s)
    plane_a = np.empty((ny2, nx2), np.float64)
    plane_b = np.empty((ny2, nx2), np.float64)
    scratch = (np.empty((ny2, nx2), np.float64), np.empty((ny2, nx2), np.float64))
    info = np.iinfo(out.dtype) if out.dtype.kind in "iu" else None
    bad: set[int] = set()

    def good(q: int, direction: int) -> tuple[int, np.ndarray] | None:
        # The nearest decodable raw slice from q on, walking in ``direction``.
        while 0 <= q < n:
            if q not in bad:
                plane = get_slice(q)
                if plane is not None:
                    return q, plane
                bad.add(q)
            q += direction
        return None

    # Which raw slices each output slice needs, computed up front for prefetching.
    plan = [_bracket(s, float(geom.grid_positions[t])) for t in range(nz2)]
    chunk = 4
    for t0 in range(0, nz2, chunk):
        if prefetch is not None:
            need = sorted({q for a, b, _ in plan[t0 : t0 + 2 * chunk] for q in (a, b)})
            prefetch(need)
        for t in range(t0, min(nz2, t0 + chunk)):
            a, b, w = plan[t]
            lower = good(a, -1)
            upper = good(b, +1) if b != a else lower
            # Beyond the last decoded slice on one side: take the nearest one.
            lower = lower or upper
            upper = upper or lower
            if lower is None or upper is None:
                raise ValueError("no raw slice could be decoded")
            (qa, src_a), (qb, src_b) = lower, upper
            if qb != qa:
                st = float(geom.grid_positions[t])
                w = min(max(float((st - s[qa]) / (s[qb] - s[qa])), 0.0), 1.0)
            # Linear interpolation along the normal between raw slices qa and qb, each
            # shifted in its plane by its tilt offset.
            oa, ob = geom.offsets[qa], geom.offsets[qb]
            shift_plane(src_a, float(oa[0]), float(oa[1]), plane_a, fill, scratch)
            if w > 1e-9 and qb != qa:
                shift_plane(src_b, float(ob[0]), float(ob[1]), plane_b, fill, scratch)
                plane_a *= 1.0 - w
                plane_b *= w
                plane_a += plane_b
            if info is not None:
                # Integer output is rounded and clamped to its range.
                np.rint(plane_a, out=plane_a)
                np.clip(plane_a, info.min, info.max, out=plane_a)
            out[t] = plane_a
    return sorted(bad)
