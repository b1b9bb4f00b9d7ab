# SPDX-License-Identifier: BSD-3-Clause
"""Compare rendering algorithms on the same view: their images, costs and quality.

:func:`compare` renders one view with every registered algorithm (shear-warp, ray casting
and any plug-in), times each over several frames after a warm-up, and scores each image
against a *quality reference*: the ray caster at a fine step (0.25 voxels by default), which
converges to the exact volume rendering integral as the step shrinks. The result holds the
numbers and the images; :meth:`Comparison.figure` lays them out side by side with an
amplified difference image and a caption row (the picture ``shearcast compare`` writes).
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from shearcast.camera import Camera
from shearcast.errors import ParameterError
from shearcast.metrics import psnr, ssim
from shearcast.render import PreparedVolume, Renderer
from shearcast.renderers import available_renderers
from shearcast.transfer import TransferFunction
from shearcast.volume import Volume

__all__ = ["AlgorithmResult", "Comparison", "compare"]

#: The algorithm and step of the quality reference.
REFERENCE_ALGORITHM = "ray-cast"

#: Pixels between panels and the height of the caption row in :meth:`Comparison.figure`.
GAP = 4
CAPTION_HEIGHT = 92
#: Narrowest column, so the caption lines fit under small renderings.
MIN_COLUMN_WIDTH = 200


@dataclasses.dataclass(frozen=True)
class AlgorithmResult:
    """One algorithm's rendering of the compared view.

    Attributes
    ----------
    algorithm : str
    image : numpy.ndarray
        ``(h, w, 4)`` uint8 straight RGBA, composited over the background.
    frame_ms : tuple of float
        Wall time of each timed :meth:`Renderer.render` call (render, composite, convert to
        8 bits), after the warm-up.
    preprocess_ms : float
        View-independent preprocessing: quantization, the backend's own structures and the
        classification of the transfer function.
    memory_bytes : int
        Memory of the quantized volume plus the algorithm's acceleration structures.
    psnr : float
        PSNR in dB of the RGB channels against the quality reference (``inf`` if equal).
    ssim : float
        Mean SSIM of the RGB channels against the quality reference.
    """

    algorithm: str
    image: np.ndarray
    frame_ms: tuple[float, ...]
    preprocess_ms: float
    memory_bytes: int
    psnr: float
    ssim: float

    @property
    def median_ms(self) -> float:
        """Median of :attr:`frame_ms`."""
        return float(statistics.median(self.frame_ms))

    @property
    def min_ms(self) -> float:
        """Fastest of :attr:`frame_ms`."""
        return float(min(self.frame_ms))

    def to_dict(self) -> dict[str, Any]:
        """The numbers (not the image) as JSON-ready values; infinite PSNR becomes None."""
        return {
            "algorithm": self.algorithm,
            "median_ms": round(self.median_ms, 3),
            "min_ms": round(self.min_ms, 3),
            "frame_ms": [round(t, 3) for t in self.frame_ms],
            "preprocess_ms": round(self.preprocess_ms, 3),
            "memory_bytes": self.memory_bytes,
            "psnr_db": None if math.isinf(self.psnr) else round(self.psnr, 3),
            "ssim": round(self.ssim, 5),
        }


@dataclasses.dataclass(frozen=True)
class Comparison:
    """The outcome of :func:`compare`.

    Attributes
    ----------
    results : tuple of AlgorithmResult
        One per algorithm, in the order they were rendered.
    reference : numpy.ndarray
        The quality reference image, uint8 RGBA.
    reference_step : float
        The ray caster's step (voxels) for the reference.
    size : (int, int)
        ``(width, height)`` of every image.
    frames : int
        Timed frames per algorithm.
    options : dict
        The per-frame render options every algorithm was given.
    """

    results: tuple[AlgorithmResult, ...]
    reference: np.ndarray
    reference_step: float
    size: tuple[int, int]
    frames: int
    options: dict[str, Any]

    def result(self, algorithm: str) -> AlgorithmResult:
        """The result of one algorithm; ParameterError listing the compared ones otherwise."""
        for r in self.results:
            if r.algorithm == algorithm:
                return r
        names = ", ".join(r.algorithm for r in self.results)
        raise ParameterError(f"algorithm {algorithm!r} was not compared; compared: {names}")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (the document ``shearcast compare --json`` prints)."""
        w, h = self.size
        return {
            "schema": "shearcast.compare",
            "version": 1,
            "size": [w, h],
            "frames": self.frames,
            "reference": {"algorithm": REFERENCE_ALGORITHM, "step": self.reference_step},
            "options": {k: _jsonable(v) for k, v in self.options.items()},
            "results": [r.to_dict() for r in self.results],
        }

    def column_width(self) -> int:
        """Width of one column of :meth:`figure` (the image width, or wider for captions)."""
        return max(self.size[0], MIN_COLUMN_WIDTH)

    def panel_boxes(self) -> list[tuple[int, int, int, int]]:
        """``(x0, y0, x1, y1)`` of each algorithm's rendering in :meth:`figure`."""
        w, h = self.size
        cw = self.column_width()
        boxes = []
        for n in range(len(self.results)):
            x0 = GAP + n * (cw + GAP) + (cw - w) // 2
            boxes.append((x0, GAP, x0 + w, GAP + h))
        return boxes

    def figure(self, *, diff_gain: float = 4.0, caption_height: int = CAPTION_HEIGHT) -> np.ndarray:
        """Side-by-side figure: renderings, amplified differences, caption row.

        Row 1 holds each algorithm's image; row 2 the absolute RGB difference to the
        quality reference multiplied by ``diff_gain``; row 3 a caption per column
        (algorithm, median ms/frame, preprocessing ms, memory, PSNR and SSIM).

        Returns
        -------
        numpy.ndarray
            uint8 RGB image.
        """
        if not (math.isfinite(diff_gain) and diff_gain > 0):
            raise ParameterError(f"diff_gain must be finite and positive, got {diff_gain!r}")
        from PIL import Image, ImageDraw, ImageFont

        h = self.size[1]
        n = len(self.results)
        width = GAP + n * (self.column_width() + GAP)
        height = GAP + 2 * (h + GAP) + caption_height
        canvas = np.full((height, width, 3), 32, np.uint8)
        ref = self.reference[..., :3].astype(np.int16)
        for res, box in zip(self.results, self.panel_boxes(), strict=True):
            x0, y0, x1, y1 = box
            canvas[y0:y1, x0:x1] = res.image[..., :3]
            diff = np.abs(res.image[..., :3].astype(np.int16) - ref).astype(np.float64)
            amplified = diff * float(diff_gain)
            amplified[amplified > 255.0] = 255.0
            canvas[y1 + GAP : y1 + GAP + h, x0:x1] = amplified.astype(np.uint8)
        img = Image.fromarray(canvas)
        draw = ImageDraw.Draw(img)
        font = ImageFont.load_default()
        top = GAP + 2 * (h + GAP)
        for n_col, res in enumerate(self.results):
            x0 = GAP + n_col * (self.column_width() + GAP)
            lines = [
                res.algorithm,
                f"{res.median_ms:.1f} ms/frame (median of {len(res.frame_ms)})",
                f"preprocess {res.preprocess_ms:.0f} ms",
                f"memory {res.memory_bytes / 2**20:.1f} MiB",
                "PSNR inf (reference)" if math.isinf(res.psnr) else f"PSNR {res.psnr:.1f} dB",
                f"SSIM {res.ssim:.4f}",
            ]
            for k, line in enumerate(lines):
                draw.text((x0, top + 2 + 12 * k), line, fill=(235, 235, 235), font=font)
        draw.text(
            (GAP, height - 13),
            f"row 2: |diff| x{diff_gain:g} vs ray-cast step {self.reference_step:g}",
            fill=(170, 170, 170),
            font=font,
        )
        return np.asarray(img)


def _jsonable(v: Any) -> Any:
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return repr(v)


def compare(
    volume: Volume | PreparedVolume,
    transfer_function: TransferFunction,
    *,
    camera: Camera | None = None,
    size: Sequence[int] = (256, 256),
    algorithms: Sequence[str] | None = None,
    frames: int = 5,
    warmup: int = 1,
    reference_step: float = 0.25,
    **render_options: Any,
) -> Comparison:
    """Render one view with several algorithms and measure their cost and quality.

    Parameters
    ----------
    volume : Volume or PreparedVolume
        Quantized once and shared by every algorithm.
    transfer_function : TransferFunction
    camera : Camera, optional
        The view (the anterior view by default).
    size : (int, int), optional
        ``(width, height)`` of every rendering.
    algorithms : sequence of str, optional
        Names from :func:`shearcast.available_renderers`; all of them by default.
    frames : int, optional
        Timed frames per algorithm (1..1000); the median is reported.
    warmup : int, optional
        Untimed frames first (0..100), so lazy preprocessing is not counted as a frame.
    reference_step : float, optional
        The ray caster's step in voxels for the quality reference (0.01..4).
    **render_options
        Per-frame keywords of :meth:`shearcast.Renderer.render` (mode, lighting, shading,
        step, max_ray_opacity, threads, background, ...), given to every algorithm.

    Returns
    -------
    Comparison

    Raises
    ------
    ParameterError
        For a bad count, an unknown algorithm (listing the available ones) or any bad
        render option.
    """
    if isinstance(frames, bool) or not isinstance(frames, int) or not 1 <= frames <= 1000:
        raise ParameterError(f"frames must be an integer in 1..1000, got {frames!r}")
    if isinstance(warmup, bool) or not isinstance(warmup, int) or not 0 <= warmup <= 100:
        raise ParameterError(f"warmup must be an integer in 0..100, got {warmup!r}")
    if not (isinstance(reference_step, (int, float)) and 0.01 <= reference_step <= 4):
        raise ParameterError(f"reference_step must be in 0.01..4 voxels, got {reference_step!r}")
    available = available_renderers()
    names = list(available if algorithms is None else algorithms)
    if not names:
        raise ParameterError("algorithms must name at least one algorithm")
    for name in names:
        if name not in available:
            raise ParameterError(f"unknown algorithm {name!r}; available: {', '.join(available)}")
    if len(set(names)) != len(names):
        raise ParameterError(f"algorithms must not repeat, got {names}")
    cam = Camera() if camera is None else camera
    prepared = volume if isinstance(volume, PreparedVolume) else PreparedVolume.from_volume(volume)

    # The quality reference: the ray caster at a fine step, everything else equal.
    ref_options = dict(render_options)
    ref_options["step"] = float(reference_step)
    reference = Renderer(prepared, transfer_function, algorithm=REFERENCE_ALGORITHM).render(
        cam, size=size, **ref_options
    )

    results = []
    for name in names:
        renderer = Renderer(prepared, transfer_function, algorithm=name)
        image = None
        for _ in range(warmup):
            image = renderer.render(cam, size=size, **render_options)
        times = []
        for _ in range(frames):
            t0 = time.perf_counter()
            image = renderer.render(cam, size=size, **render_options)
            times.append((time.perf_counter() - t0) * 1e3)
        assert image is not None and renderer.last_timing is not None
        results.append(
            AlgorithmResult(
                algorithm=name,
                image=image,
                frame_ms=tuple(times),
                preprocess_ms=float(renderer.last_timing.preprocess_ms),
                memory_bytes=int(renderer.memory_bytes),
                psnr=psnr(image[..., :3], reference[..., :3]),
                ssim=ssim(image[..., :3], reference[..., :3]),
            )
        )
    w, h = (int(size[0]), int(size[1]))
    return Comparison(
        results=tuple(results),
        reference=reference,
        reference_step=float(reference_step),
        size=(w, h),
        frames=frames,
        options=dict(render_options),
    )
