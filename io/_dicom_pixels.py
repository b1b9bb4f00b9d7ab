# SPDX-License-Identifier: BSD-3-Clause
"""Pixel decoding: stored values of one image, then the Modality LUT into the output.

Native (uncompressed) Pixel Data is read straight from the file offset found by the
header scan: no second header parse, and file reads release the GIL so a thread pool
overlaps them. Encapsulated (compressed) Pixel Data goes through pydicom and its
pylibjpeg / RLE plugins (PS3.5 A.4: RLE, JPEG baseline and lossless, JPEG-LS, JPEG 2000);
each file is parsed once and its frames are decoded one at a time
(``pydicom.pixels.pixel_array(ds, index=...)``), so a multi-frame object is never held
decoded as a whole. A Siemens mosaic is decoded once and cut into its tiles.

Memory contract: every function here works on one image plane at a time and writes into
a plane of the caller's preallocated output, so the peak is the output plus a few planes.

Internal API: the names in ``__all__`` are shared by the two DICOM backends
(:mod:`shearcast.io.dicom` and :mod:`shearcast.io.sitk`, which takes :func:`plan_pixels`,
:class:`PixelPlan` and :func:`mosaic_tile` so that it decides dtypes and cuts mosaics
exactly as the pydicom path does). They may change with the loaders; nothing outside
``shearcast.io`` should import them.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from shearcast.errors import DicomSeriesError, FormatError

from ._dicom_scan import NATIVE_SYNTAXES, FrameRecord

if TYPE_CHECKING:
    from pydicom.dataset import Dataset

__all__ = [
    "FileDecoder",
    "PixelPlan",
    "RangeOverflow",
    "decode_frames",
    "modality_values",
    "mosaic_tile",
    "native_truncation",
    "plan_pixels",
    "stored_range",
]

#: ITU-R BT.601 luma weights for reducing RGB to one value per pixel.
LUMA_WEIGHTS = (0.299, 0.587, 0.114)


def stored_range(rec: FrameRecord) -> tuple[int, int]:
    """Stored-value range allowed by BitsStored and PixelRepresentation (PS3.3 C.7.6.3.1)."""
    bits = max(1, min(rec.bits_stored, rec.bits_allocated, 32))
    if rec.pixel_representation == 1:
        return -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    return 0, (1 << bits) - 1


@dataclasses.dataclass(frozen=True)
class PixelPlan:
    """How a series' stored values become output values (decided from the headers)."""

    dtype: np.dtype[np.generic]  # output: int16 for an integral rescale, else float32
    integral: bool  # every slope/intercept integral
    declared_min: float  # rescaled range allowed by BitsStored
    declared_max: float
    invert: bool  # MONOCHROME1: display is inverted, so values are mirrored (PS3.3 C.7.6.3.1.2)
    # Integral, but the declared range does not fit int16: the output is int16 as long as
    # every image's actual values fit; one that does not raises RangeOverflow and the
    # loader switches the whole series to float32.
    check_range: bool
    colour: bool = False  # SamplesPerPixel > 1: reduced to luma (float32)


class RangeOverflow(Exception):
    """An image's rescaled values do not fit the planned int16 output."""


def plan_pixels(records: Sequence[FrameRecord]) -> PixelPlan:
    """Choose the output dtype from the header alone (before anything is decoded).

    Rescale Slope/Intercept (0028,1053/1052), PS3.3 C.11.1.1.2: ``value = slope * stored
    + intercept``. The range of ``value`` over every stored value BitsStored and
    PixelRepresentation allow (and every distinct slope/intercept pair) is computed:

    * integral slope and intercept, range inside int16: int16;
    * integral, range wider than int16 (e.g. 16-bit signed CT with intercept -1024):
      int16 with ``check_range``: each image is checked as it is decoded;
    * anything else (non-integral rescale, colour): float32.
    """
    lo, hi = stored_range(records[0])
    los, his = [], []
    integral = True
    for slope, intercept in {(r.slope, r.intercept) for r in records}:
        a, b = slope * lo + intercept, slope * hi + intercept
        los.append(min(a, b))
        his.append(max(a, b))
        integral = integral and float(slope).is_integer() and float(intercept).is_integer()
    dmin, dmax = min(los), max(his)
    fits = -32768 <= dmin and dmax <= 32767
    invert = records[0].photometric.upper() == "MONOCHROME1"
    colour = records[0].samples_per_pixel > 1
    integer_out = integral and not colour
    dtype: np.dtype[np.generic] = np.dtype(np.int16 if integer_out else np.float32)
    return PixelPlan(
        dtype=dtype,
        integral=integral,
        declared_min=dmin,
        declared_max=dmax,
        invert=invert and not colour,
        check_range=integer_out and not fits,
        colour=colour,
    )


def _native_dtype(rec: FrameRecord) -> np.dtype[np.generic]:
    order = NATIVE_SYNTAXES.get(rec.transfer_syntax) or "<"
    kind = "i" if rec.pixel_representation == 1 else "u"
    if rec.bits_allocated not in (8, 16, 32):
        raise FormatError(
            f"{rec.path}: BitsAllocated {rec.bits_allocated} is not supported (8, 16 or 32)"
        )
    return np.dtype(f"{order}{kind}{rec.bits_allocated // 8}")


def _mask_bits(arr: np.ndarray, rec: FrameRecord) -> np.ndarray:
    """Keep the BitsStored low bits; sign-extend signed data (PS3.5 8.1.1)."""
    bits = rec.bits_stored
    alloc = arr.dtype.itemsize * 8
    if bits >= alloc or bits <= 0:
        return arr
    if rec.pixel_representation == 1:
        shift = alloc - bits
        return np.asarray((arr << shift) >> shift)
    return np.asarray(arr & np.array((1 << bits) - 1, dtype=arr.dtype))


def _native_layout(rec: FrameRecord) -> tuple[int, int]:
    """(offset of frame 0's first byte, bytes available for frames) of native Pixel Data."""
    assert rec.pixel_offset is not None and rec.pixel_length is not None
    header = 8 if rec.transfer_syntax == "1.2.840.10008.1.2" else 12
    start = rec.pixel_offset + header
    return start, min(rec.pixel_length, rec.file_size - start)


def _reads_native(rec: FrameRecord) -> bool:
    # Colour goes through pydicom: it knows PlanarConfiguration and YBR (PS3.3 C.7.6.3.1.3).
    return rec.is_native and rec.samples_per_pixel == 1


def native_truncation(rec: FrameRecord) -> str | None:
    """Why a native image's frame is missing from its file (from the header only), or None."""
    if not _reads_native(rec):
        return None
    _, available = _native_layout(rec)
    frame = rec.frame or 0
    if available >= (frame + 1) * rec.frame_bytes:
        return None
    expected = rec.frame_bytes * rec.n_frames_in_file
    where = f" (frame {frame + 1} lies beyond it)" if rec.n_frames_in_file > 1 else ""
    return (
        f"{rec.path}: truncated Pixel Data: {max(available, 0)} bytes for "
        f"{rec.n_frames_in_file} frame(s) of {rec.stored_rows}x{rec.stored_columns} "
        f"({expected} bytes expected){where}"
    )


def _read_native(rec: FrameRecord) -> np.ndarray:
    """Read one native frame by file offset. Raises FormatError when it is not all there."""
    why = native_truncation(rec)
    if why:
        raise FormatError(why)
    dtype = _native_dtype(rec)
    start, _ = _native_layout(rec)
    nbytes = rec.frame_bytes
    with open(rec.path, "rb") as fp:
        fp.seek(start + (rec.frame or 0) * nbytes)
        buf = fp.read(nbytes)
    if len(buf) != nbytes:
        raise FormatError(f"{rec.path}: truncated Pixel Data in frame {(rec.frame or 0) + 1}")
    arr = np.frombuffer(buf, dtype=dtype).reshape(rec.stored_rows, rec.stored_columns)
    return _mask_bits(arr.astype(dtype.newbyteorder("="), copy=False), rec)


_DECODE_ERRORS = (
    ValueError,
    RuntimeError,
    OSError,
    EOFError,
    KeyError,
    TypeError,
    AttributeError,
    NotImplementedError,
    IndexError,
)


class FileDecoder:
    """Stored values of the images of one file, each stored frame decoded once.

    An encapsulated file is parsed once (``dcmread``) and kept until every image of it
    that the caller announced has been handed out; a Siemens mosaic's frame is decoded
    once and cut into tiles. Thread-safe: frames of one file may be decoded in parallel.
    """

    def __init__(self, records: Sequence[FrameRecord]) -> None:
        self.path = records[0].path
        self._pending = len(records)
        self._lock = threading.RLock()  # the mosaic decode holds it while parsing the file
        self._ds: Dataset | None = None
        self._mosaic: np.ndarray | None = None

    def _dataset(self) -> Dataset:
        from pydicom import dcmread

        with self._lock:
            if self._ds is None:
                self._ds = dcmread(self.path)
            return self._ds

    def _decode_encapsulated(self, rec: FrameRecord) -> np.ndarray:
        from pydicom.pixels.utils import pixel_array

        ds = self._dataset()
        if rec.n_frames_in_file > 1:
            arr = np.asarray(pixel_array(ds, index=rec.frame or 0))
        else:
            arr = np.asarray(pixel_array(ds))
        if arr.ndim == 2 + (rec.samples_per_pixel > 1) + 1:  # (frames, ...) from a 1-frame read
            arr = arr[0]
        if arr.shape[:2] != (rec.stored_rows, rec.stored_columns):
            raise FormatError(
                f"{rec.path}: decoded frame has shape {arr.shape}, header says "
                f"{rec.stored_rows}x{rec.stored_columns}"
            )
        return _mask_bits(arr.astype(arr.dtype.newbyteorder("="), copy=False), rec)

    def _frame(self, rec: FrameRecord) -> np.ndarray:
        try:
            arr = _read_native(rec) if _reads_native(rec) else self._decode_encapsulated(rec)
        except FormatError:
            raise
        except _DECODE_ERRORS as exc:
            raise FormatError(
                f"{rec.path}: cannot decode Pixel Data ({rec.transfer_syntax}): "
                f"{type(exc).__name__}: {exc}"
            ) from None
        if rec.samples_per_pixel > 1:
            # ITU-R BT.601 luma; the loader warns and records it (docs/loading.md).
            wr, wg, wb = LUMA_WEIGHTS
            luma = arr[..., 0] * np.float32(wr)
            luma += arr[..., 1] * np.float32(wg)
            luma += arr[..., 2] * np.float32(wb)
            return luma
        return arr

    def stored(self, rec: FrameRecord) -> np.ndarray:
        """Stored values of one image (2D, ``rec.rows x rec.columns``).

        Raises
        ------
        FormatError
            The image cannot be read or decoded.
        """
        try:
            if rec.mosaic_tile is None:
                return self._frame(rec)
            with self._lock:
                # One decode of the mosaic frame serves all of its tiles.
                if self._mosaic is None:
                    self._mosaic = self._frame(rec)
                mosaic = self._mosaic
            return mosaic_tile(mosaic, rec)
        finally:
            self._release()

    def _release(self) -> None:
        # Drop the parsed file once its last announced image is out.
        with self._lock:
            self._pending -= 1
            if self._pending <= 0:
                self._ds = None
                self._mosaic = None


def mosaic_tile(mosaic: np.ndarray, rec: FrameRecord) -> np.ndarray:
    """Tile ``rec.mosaic_tile`` of a decoded Siemens mosaic (a view, ``rows x columns``).

    Tiles fill the mosaic row by row (dcm2niix, nibabel "dicom_mosaic"). Both DICOM
    backends cut tiles with this function, so they agree voxel for voxel.

    Raises
    ------
    FormatError
        The tile lies (partly) outside ``mosaic``.
    """
    assert rec.mosaic_tile is not None
    per_row = rec.stored_columns // rec.columns
    r0 = (rec.mosaic_tile // per_row) * rec.rows
    c0 = (rec.mosaic_tile % per_row) * rec.columns
    tile = mosaic[r0 : r0 + rec.rows, c0 : c0 + rec.columns]
    if tile.shape != (rec.rows, rec.columns):
        raise FormatError(f"{rec.label}: tile lies outside the {mosaic.shape} mosaic")
    return tile


def decode_frames(rec: FrameRecord, frames: Sequence[int]) -> list[np.ndarray]:
    """Stored values of the given frames of ``rec``'s file (2D each; RGB reduced to luma)."""
    recs = [dataclasses.replace(rec, frame=f if rec.frame is not None else None) for f in frames]
    decoder = FileDecoder(recs)
    return [decoder.stored(r) for r in recs]


def _wrap16(value: int) -> np.int16:
    """``value`` modulo 2**16 as int16 (two's complement)."""
    return np.int16(((value + 32768) % 65536) - 32768)


def modality_values(
    stored: np.ndarray, rec: FrameRecord, plan: PixelPlan, out: np.ndarray
) -> tuple[np.ndarray | None, float]:
    """Write ``slope * stored + intercept`` into ``out``; handle padding and MONOCHROME1.

    Integer output is computed in place in int16 after checking, from the image's actual
    stored range, that every result fits: int16 arithmetic wraps modulo 2**16, so the
    wrapped intermediate results give the exact final values and no int32 or float copy
    of the plane is made. Returns ``(padding_mask, min_non_padding)``: the mask of
    PixelPaddingValue (0028,0120) pixels (PS3.3 C.7.5.1.1.2, with PixelPaddingRangeLimit
    when present; None when there are none) and the smallest other value, so that the
    caller can give padding the series' background value once every image is known.

    Raises
    ------
    RangeOverflow
        Integer output, and this image's values do not fit int16.
    DicomSeriesError
        The decoded image does not have the series' size.
    """
    if stored.shape != out.shape:
        raise DicomSeriesError(
            f"{rec.label}: slice is {stored.shape[0]}x{stored.shape[1]}, the series is "
            f"{out.shape[0]}x{out.shape[1]}"
        )
    pad_mask = None
    if rec.padding_value is not None:
        lo_pad = rec.padding_value
        hi_pad = rec.padding_limit if rec.padding_limit is not None else lo_pad
        lo_pad, hi_pad = min(lo_pad, hi_pad), max(lo_pad, hi_pad)
        pad_mask = (stored >= lo_pad) & (stored <= hi_pad) if lo_pad != hi_pad else stored == lo_pad
    mirror = plan.declared_min + plan.declared_max
    if out.dtype.kind in "iu":
        slope, intercept = int(rec.slope), int(rec.intercept)
        smin, smax = int(stored.min()), int(stored.max())
        a, b = sorted((slope * smin + intercept, slope * smax + intercept))
        if plan.invert:
            a, b = int(mirror) - b, int(mirror) - a
        info = np.iinfo(out.dtype)
        if a < info.min or b > info.max:
            raise RangeOverflow(f"{rec.label}: values {a}..{b} do not fit {out.dtype}")
        np.copyto(out, stored, casting="unsafe")
        if slope != 1:
            np.multiply(out, _wrap16(slope), out=out)
        if intercept:
            np.add(out, _wrap16(intercept), out=out)
        if plan.invert:
            # MONOCHROME1: minimum is white. Mirror within the declared range so that
            # larger values are brighter like every other image.
            np.subtract(_wrap16(int(mirror)), out, out=out)
    else:
        np.multiply(stored, np.float64(rec.slope), out=out, casting="unsafe")
        if rec.intercept:
            out += out.dtype.type(rec.intercept)
        if plan.invert:
            np.subtract(out.dtype.type(mirror), out, out=out)
    if pad_mask is not None and pad_mask.any():
        if pad_mask.all():
            return pad_mask, math.inf
        big: Any = np.iinfo(out.dtype).max if out.dtype.kind in "iu" else np.inf
        return pad_mask, float(np.min(out, where=~pad_mask, initial=big))
    return None, float(out.min()) if out.size else math.inf
