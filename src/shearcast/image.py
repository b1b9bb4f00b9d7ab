# SPDX-License-Identifier: BSD-3-Clause
"""Image files: numpy arrays in, numpy arrays out.

* :func:`save_image` / :func:`load_image`: PNG, JPEG and TIFF through Pillow.
* :class:`AnimationWriter` / :func:`save_animation`: turntables as an animated GIF (Pillow),
  an MP4 (H.264 through imageio-ffmpeg, which ships its own ffmpeg) or a folder of PNG
  frames.

Every file is written atomically (a temporary file beside the target, then a rename), so an
interrupted run never leaves half an image behind.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt

from shearcast._atomic import atomic_path
from shearcast.errors import FormatError, ParameterError

__all__ = [
    "ANIMATION_FORMATS",
    "IMAGE_FORMATS",
    "AnimationWriter",
    "load_image",
    "save_animation",
    "save_image",
]

#: File extensions :func:`save_image` writes, and the Pillow format of each.
IMAGE_FORMATS = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".tif": "TIFF", ".tiff": "TIFF"}
#: What :class:`AnimationWriter` writes: these extensions, or a folder (no extension).
ANIMATION_FORMATS = (".gif", ".mp4")


def _as_uint8(image: npt.ArrayLike) -> np.ndarray:
    """(h, w), (h, w, 3) or (h, w, 4) as uint8; floats are taken as 0..1."""
    a = np.asarray(image)
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (1, 3, 4)) or a.size == 0:
        raise ParameterError(f"image must have shape (h, w), (h, w, 3) or (h, w, 4), got {a.shape}")
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.dtype == np.uint8:
        return a
    if a.dtype.kind == "f":
        if not np.all(np.isfinite(a)):
            raise ParameterError("image must not contain NaN or infinity")
        return np.asarray(np.clip(a, 0.0, 1.0) * np.float64(255.0) + np.float64(0.5)).astype(
            np.uint8
        )
    if a.dtype.kind in "ub" or (a.dtype.kind == "i" and a.min() >= 0):
        if a.max() > 255:
            raise ParameterError(f"integer images must be in 0..255, got a maximum of {a.max()}")
        return a.astype(np.uint8)
    raise ParameterError(f"image dtype must be uint8 or float in 0..1, got {a.dtype}")


def flatten_alpha(
    image: npt.ArrayLike, background: Sequence[float] = (0.0, 0.0, 0.0)
) -> np.ndarray:
    """Composite straight RGBA ``uint8`` over an opaque RGB ``background`` (0..1) -> RGB."""
    a = _as_uint8(image)
    if a.ndim == 2 or a.shape[2] == 3:
        return a
    bg = np.asarray([float(c) for c in background][:3], dtype=np.float64) * 255.0
    if bg.shape != (3,) or not np.all((bg >= 0) & (bg <= 255)):
        raise ParameterError(f"background must be (r, g, b) in [0, 1], got {background!r}")
    alpha = a[..., 3:4].astype(np.float64) / 255.0
    rgb = a[..., :3].astype(np.float64) * alpha + bg * (1.0 - alpha)
    return np.asarray(np.rint(rgb)).astype(np.uint8)


def _image_format(path: Path) -> str:
    fmt = IMAGE_FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise ParameterError(
            f"cannot tell the image format of {str(path)!r}; use one of " + ", ".join(IMAGE_FORMATS)
        )
    return fmt


def save_image(
    image: npt.ArrayLike,
    path: str | os.PathLike[str],
    *,
    background: Sequence[float] = (0.0, 0.0, 0.0),
    quality: int = 95,
) -> Path:
    """Write an image; the format follows the extension (``.png``, ``.jpg``, ``.tif``).

    Parameters
    ----------
    image : array_like
        ``(h, w)`` grey, ``(h, w, 3)`` RGB or ``(h, w, 4)`` straight RGBA; ``uint8``, or
        floats in 0..1.
    path : path-like
        Target file; its folder must exist.
    background : (r, g, b), optional
        JPEG has no alpha: RGBA is composited over this colour (0..1; black by default).
        PNG and TIFF keep the alpha channel.
    quality : int, optional
        JPEG quality, 1..100.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    from PIL import Image

    p = Path(path)
    fmt = _image_format(p)
    a = _as_uint8(image)
    if not isinstance(quality, int) or not 1 <= quality <= 100:
        raise ParameterError(f"quality must be an integer in 1..100, got {quality!r}")
    if fmt == "JPEG":
        a = flatten_alpha(a, background)
    if not p.parent.is_dir():
        raise ParameterError(f"folder {str(p.parent)!r} does not exist")
    options: dict[str, Any] = {"quality": quality} if fmt == "JPEG" else {}
    with atomic_path(p) as tmp:
        Image.fromarray(np.ascontiguousarray(a)).save(tmp, format=fmt, **options)
    return p


def load_image(path: str | os.PathLike[str]) -> np.ndarray:
    """Read an image file as a ``uint8`` array: ``(h, w)`` grey, ``(h, w, 3)`` RGB or
    ``(h, w, 4)`` RGBA, as stored (other modes are converted to RGB or RGBA).

    Raises
    ------
    FormatError
        If the file is missing or not an image Pillow can read.
    """
    from PIL import Image, UnidentifiedImageError

    p = Path(path)
    try:
        with Image.open(p) as im:
            if im.mode in ("L", "RGB", "RGBA"):
                return np.asarray(im).copy()
            return np.asarray(im.convert("RGBA" if "A" in im.getbands() else "RGB"))
    except (OSError, UnidentifiedImageError) as exc:
        raise FormatError(f"cannot read image {str(p)!r}: {exc}") from None


def _animation_kind(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix in ANIMATION_FORMATS:
        return suffix[1:]
    if suffix == "" or path.is_dir():
        return "frames"
    raise ParameterError(
        f"turntable output must end in {', '.join(ANIMATION_FORMATS)} or be a folder, "
        f"got {str(path)!r}"
    )


class AnimationWriter:
    """Write frames one by one to a GIF, an MP4 or a folder of PNGs.

    Parameters
    ----------
    path : path-like
        ``name.gif``, ``name.mp4`` or a folder (created if missing; frames are
        ``frame_0000.png``, ...).
    fps : float, optional
        Frames per second (GIF: rounded to whole milliseconds per frame).
    background : (r, g, b), optional
        GIF and MP4 have no (useful) alpha: frames are composited over this colour.

    Use as a context manager; the file appears when the block ends without an error.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        fps: float = 12.0,
        background: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.path = Path(path)
        self.kind = _animation_kind(self.path)
        fps_value = float(fps)
        if not np.isfinite(fps_value) or not 0.1 <= fps_value <= 240.0:
            raise ParameterError(f"fps must be in 0.1..240, got {fps!r}")
        self.fps = fps_value
        self.background = tuple(float(c) for c in background)
        self.count = 0
        self._frames: list[np.ndarray] = []
        self._size: tuple[int, int] | None = None
        self._ffmpeg: Any = None
        self._atomic: Any = None
        self._tmp: Path | None = None
        if self.kind == "frames":
            self.path.mkdir(parents=True, exist_ok=True)
        elif not self.path.parent.is_dir():
            raise ParameterError(f"folder {str(self.path.parent)!r} does not exist")

    def __enter__(self) -> AnimationWriter:
        return self

    def append(self, frame: npt.ArrayLike) -> None:
        """Add one frame (any :func:`save_image` input; all frames the same size)."""
        a = _as_uint8(frame)
        size = (a.shape[1], a.shape[0])
        if self._size is None:
            self._size = size
        elif size != self._size:
            raise ParameterError(
                f"every frame must be {self._size[0]}x{self._size[1]}, got {size[0]}x{size[1]}"
            )
        if self.kind == "frames":
            save_image(a, self.path / f"frame_{self.count:04d}.png")
        elif self.kind == "gif":
            self._frames.append(flatten_alpha(a, self.background))
        else:
            self._write_mp4(flatten_alpha(a, self.background))
        self.count += 1

    def _write_mp4(self, rgb: np.ndarray) -> None:
        if rgb.ndim == 2:
            rgb = np.repeat(rgb[..., None], 3, axis=2)
        # H.264 with yuv420p needs even sides: pad with the edge row/column.
        h, w = rgb.shape[:2]
        rgb = np.pad(rgb, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        if self._ffmpeg is None:
            # imageio-ffmpeg has no type information: go through importlib (typed Any).
            imageio_ffmpeg = importlib.import_module("imageio_ffmpeg")
            self._atomic = atomic_path(self.path)
            self._tmp = self._atomic.__enter__()
            self._ffmpeg = imageio_ffmpeg.write_frames(
                str(self._tmp),
                (rgb.shape[1], rgb.shape[0]),
                fps=self.fps,
                codec="libx264",
                pix_fmt_in="rgb24",
                pix_fmt_out="yuv420p",
                quality=8,
                macro_block_size=1,
                ffmpeg_log_level="error",
            )
            self._ffmpeg.send(None)
        self._ffmpeg.send(np.ascontiguousarray(rgb).tobytes())

    def close(self, *, failed: bool = False) -> None:
        """Finish the file (or discard it when ``failed``)."""
        if self.kind == "gif" and not failed:
            if not self._frames:
                raise ParameterError("a GIF needs at least one frame")
            from PIL import Image

            images = [Image.fromarray(f) for f in self._frames]
            with atomic_path(self.path) as tmp:
                images[0].save(
                    tmp,
                    format="GIF",
                    save_all=True,
                    append_images=images[1:],
                    duration=max(10, round(1000.0 / self.fps)),
                    loop=0,
                )
            self._frames.clear()
        if self._ffmpeg is not None:
            self._ffmpeg.close()
            self._ffmpeg = None
            if failed:
                self._atomic.__exit__(RuntimeError, RuntimeError("failed"), None)
            else:
                self._atomic.__exit__(None, None, None)
        elif self.kind == "mp4" and not failed:
            raise ParameterError("an MP4 needs at least one frame")

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close(failed=exc_type is not None)


def save_animation(
    frames: Iterable[npt.ArrayLike],
    path: str | os.PathLike[str],
    *,
    fps: float = 12.0,
    background: Sequence[float] = (0.0, 0.0, 0.0),
) -> Path:
    """Write ``frames`` as a GIF, MP4 or folder of PNGs (see :class:`AnimationWriter`)."""
    with AnimationWriter(path, fps=fps, background=background) as writer:
        for frame in frames:
            writer.append(frame)
    return writer.path
