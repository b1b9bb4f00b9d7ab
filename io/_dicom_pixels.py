# SPDX-License-Identifier: BSD-3-Clause
"""Pixel decoding: stored values of one frame, then the Modality LUT into the output.

Native (uncompressed) Pixel Data is read straight from the file offset found by the
header scan: no second header parse, and file reads release the GIL so a thread pool
overlaps them. Encapsulated (compressed) Pixel Data goes through pydicom and its
pylibjpeg / RLE plugins (PS3.5 A.4: RLE, JPEG baseline and lossless, JPEG-LS, JPEG 2000).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from shearcast.errors import DicomSeriesError, FormatError

from ._dicom_scan import NATIVE_SYNTAXES, FrameRecord

__all__ = ["PixelPlan", "decode_frames", "plan_pixels", "stored_range"]


def stored_range(rec: FrameRecord) -> tuple[int, int]:
    """Stored-value range allowed by BitsStored and PixelRepresentation (PS3.3 C.7.6.3.1)."""
    bits = max(1, min(rec.bits_stored, rec.bits_allocated, 32))
    if rec.pixel_representation == 1:
        return -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    return 0, (1 << bits) - 1


@dataclasses.dataclass(frozen=True)
class PixelPlan:
    """How a series' stored values become output values."""

    dtype: np.dtype[np.generic]  # output dtype: int16 when integral and in range, else float32
    integral: bool  # every slope/intercept integral
    declared_min: float  # rescaled range allowed by BitsStored
    declared_max: float
    invert: bool  # MONOCHROME1: display is inverted, so values are mirrored (PS3.3 C.7.6.3.1.2)
    check_range: bool  # integral, but the declared range does not fit int16: check actual values


def plan_pixels(records: Sequence[FrameRecord]) -> PixelPlan:
    """Choose the output dtype from the declared range and the rescale values.

    Rescale Slope/Intercept (0028,1053/1052), PS3.3 C.11.1.1.2: ``value = slope * stored
    + intercept``. Integral slope and intercept with a result range that fits int16 give
    int16; integral ones that may not fit are checked against the actual values after
    decoding; anything else is float32.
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
    dtype: np.dtype[np.generic] = np.dtype(np.int16 if integral and fits else np.float32)
    return PixelPlan(
        dtype=dtype,
        integral=integral,
        declared_min=dmin,
        declared_max=dmax,
        invert=invert,
        check_range=integral and not fits,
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


def _read_native(rec: FrameRecord, frames: Sequence[int]) -> list[np.ndarray]:
    """Read native frames by file offset. Raises FormatError when Pixel Data is short."""
    assert rec.pixel_offset is not None and rec.pixel_length is not None
    dtype = _native_dtype(rec)
    nbytes = rec.frame_bytes
    header = 8 if rec.transfer_syntax == "1.2.840.10008.1.2" else 12
    start = rec.pixel_offset + header
    expected = nbytes * rec.n_frames_in_file
    available = min(rec.pixel_length, rec.file_size - start)
    if available < expected:
        raise FormatError(
            f"{rec.path}: truncated Pixel Data: {available} bytes for {rec.n_frames_in_file} "
            f"frame(s) of {rec.rows}x{rec.columns} ({expected} bytes expected)"
        )
    out = []
    shape = (
        (rec.rows, rec.columns)
        if rec.samples_per_pixel == 1
        else (rec.rows, rec.columns, rec.samples_per_pixel)
    )
    with open(rec.path, "rb") as fp:
        for f in frames:
            fp.seek(start + f * nbytes)
            buf = fp.read(nbytes)
            if len(buf) != nbytes:
                raise FormatError(f"{rec.path}: truncated Pixel Data in frame {f + 1}")
            arr = np.frombuffer(buf, dtype=dtype).reshape(shape)
            out.append(_mask_bits(arr.astype(dtype.newbyteorder("="), copy=False), rec))
    return out


def _read_encapsulated(rec: FrameRecord, frames: Sequence[int]) -> list[np.ndarray]:
    """Decode through pydicom (compressed, deflated or unusual layouts)."""
    from pydicom import dcmread

    try:
        ds = dcmread(rec.path)
        if rec.n_frames_in_file == 1:
            arrays = [np.asarray(ds.pixel_array)]
        else:
            from pydicom.pixels.utils import pixel_array

            arrays = [np.asarray(pixel_array(ds, index=f)) for f in frames]
    except (
        ValueError,
        RuntimeError,
        OSError,
        EOFError,
        KeyError,
        TypeError,
        AttributeError,
        NotImplementedError,
    ) as exc:
        raise FormatError(
            f"{rec.path}: cannot decode Pixel Data ({rec.transfer_syntax}): "
            f"{type(exc).__name__}: {exc}"
        ) from None
    out = []
    for arr in arrays:
        if arr.ndim == 2 + (rec.samples_per_pixel > 1) + 1:  # (frames, ...) from a 1-frame read
            arr = arr[0]
        if arr.shape[:2] != (rec.rows, rec.columns):
            raise FormatError(
                f"{rec.path}: decoded frame has shape {arr.shape}, header says "
                f"{rec.rows}x{rec.columns}"
            )
        out.append(_mask_bits(arr.astype(arr.dtype.newbyteorder("="), copy=False), rec))
    return out


def decode_frames(rec: FrameRecord, frames: Sequence[int]) -> list[np.ndarray]:
    """Stored values of the given frames of one file (2D each; RGB reduced to luminance)."""
    arrays = _read_native(rec, frames) if rec.is_native else _read_encapsulated(rec, frames)
    if rec.samples_per_pixel > 1:
        # Colour images are not volumes; keep them usable as grey (ITU-R BT.601 luma).
        arrays = [
            (a[..., 0] * 0.299 + a[..., 1] * 0.587 + a[..., 2] * 0.114).astype(np.float32)
            for a in arrays
        ]
    return arrays


def modality_values(
    stored: np.ndarray, rec: FrameRecord, plan: PixelPlan, out: np.ndarray
) -> tuple[np.ndarray | None, float]:
    """Write ``slope * stored + intercept`` into ``out``; handle padding and MONOCHROME1.

    Returns ``(padding_mask, min_non_padding)``: the mask of PixelPaddingValue (0028,0120)
    pixels (PS3.3 C.7.5.1.1.2, with PixelPaddingRangeLimit when present; None when there
    are none) and the smallest other value, so that the caller can give padding the
    series' background value once every slice is known.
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
    if plan.dtype.kind == "f":
        np.multiply(stored, np.float64(rec.slope), out=out, casting="unsafe")
        out += np.float32(rec.intercept)
    elif rec.slope == 1.0 and rec.intercept == 0.0:
        out[...] = stored
    else:
        tmp = stored.astype(np.int32)
        if rec.slope != 1.0:
            tmp *= int(rec.slope)
        tmp += int(rec.intercept)
        out[...] = tmp
    if plan.invert:
        # MONOCHROME1: minimum is white. Mirror within the declared range so that larger
        # values are brighter like every other image.
        mirror = plan.declared_min + plan.declared_max
        if plan.dtype.kind == "f":
            np.subtract(np.float32(mirror), out, out=out)
        else:
            tmp = int(mirror) - out.astype(np.int32)
            out[...] = tmp
    if pad_mask is not None and pad_mask.any():
        keep = out[~pad_mask]
        return pad_mask, float(keep.min()) if keep.size else math.inf
    return None, float(out.min()) if out.size else math.inf
