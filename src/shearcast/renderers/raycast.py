# SPDX-License-Identifier: BSD-3-Clause
"""The ``"ray-cast"`` backend: the native ray caster (``native/src/raycast.cpp``).

Trilinear sampling with post-classification, parallel and perspective projection, every
mode, early ray termination and empty-space skipping over min-max blocks. The native object
computes the gradients at construction and classifies the min-max blocks in
``set_transfer``; ``render`` releases the GIL.

``antialias = n`` (``renderer.backend.antialias``, default 1) casts ``n x n`` rays per pixel
on a regular grid inside it and averages them (a box filter over the pixel, in premultiplied
colour): the ray caster's counterpart of the shear-warp's area-sampling warp, for stills of
fine detail at a small size, at ``n^2`` times the cost of a frame.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from shearcast import _native
from shearcast.errors import ParameterError

if TYPE_CHECKING:
    from shearcast.camera import ViewSpec
    from shearcast.render import Classification, FrameParams, PreparedVolume

__all__ = ["RayCastBackend"]


class RayCastBackend:
    """Backend wrapping ``shearcast._native.RayCaster``."""

    name: ClassVar[str] = "ray-cast"
    modes: ClassVar[tuple[str, ...]] = ("composite", "mip", "minip", "average", "isosurface")
    projections: ClassVar[tuple[str, ...]] = ("parallel", "perspective")

    #: Largest ``antialias``: 64 rays per pixel.
    max_antialias: ClassVar[int] = 8

    def __init__(self, prepared: PreparedVolume) -> None:
        self._native: Any = _native.RayCaster(
            prepared.q, np.ascontiguousarray(prepared.index_to_world), float(prepared.value_scale)
        )
        self._antialias = 1

    @property
    def antialias(self) -> int:
        """Rays per pixel along each image axis (``n x n`` per pixel, box-filtered); 1 = one
        ray through each pixel centre."""
        return self._antialias

    @antialias.setter
    def antialias(self, value: int) -> None:
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, np.integer))
            or not 1 <= int(value) <= self.max_antialias
        ):
            raise ParameterError(
                f"antialias must be an integer in 1..{self.max_antialias}; got {value!r}"
            )
        self._antialias = int(value)

    def set_transfer_function(self, classification: Classification) -> None:
        self._native.set_transfer(classification.native_table())

    def render(self, view: ViewSpec, params: FrameParams) -> np.ndarray:
        n = self._antialias
        if n == 1:
            image: np.ndarray = self._native.render(view.to_native(), params.to_native())
            return image
        # The same view at n times the resolution: its pixel centres are the n x n grid
        # (k + 0.5) / n inside each pixel, for parallel (pixel size / n) and perspective
        # (focal length in pixels x n) projection alike.
        w, h = view.width * n, view.height * n
        if max(w, h) > 16384:
            raise ParameterError(
                f"antialias {n} at {view.width}x{view.height} needs {w}x{h} rays, more than "
                "16384 per side"
            )
        fine = dataclasses.replace(
            view, width=w, height=h, pixel_size=view.pixel_size / n, focal=view.focal * n
        )
        samples: np.ndarray = self._native.render(fine.to_native(), params.to_native())
        blocks = samples.reshape(view.height, n, view.width, n, 4)
        return np.asarray(blocks.mean(axis=(1, 3), dtype=np.float32), dtype=np.float32)

    def render_rgba8(self, view: ViewSpec, params: FrameParams) -> np.ndarray:
        """The frame composed over ``params.background``: straight ``uint8`` ``(h, w, 4)``.

        Byte for byte ``compose(render(view, params), params.background)``; with one ray per
        pixel the native caster composes each image tile as soon as its rays are done (no
        float image is handed back); :meth:`shearcast.Renderer.render` uses it.
        """
        if self._antialias == 1:
            image: np.ndarray = self._native.render_rgba8(view.to_native(), params.to_native())
            return image
        from shearcast.render import compose

        return compose(self.render(view, params), params.background)

    def render_rgba8_into(self, view: ViewSpec, params: FrameParams, out: np.ndarray) -> None:
        """:meth:`render_rgba8` written into ``out`` (uint8 ``(h, w, 4)``, C order, writeable)."""
        if self._antialias == 1:
            self._native.render_rgba8_into(view.to_native(), params.to_native(), out)
        else:
            np.copyto(out, self.render_rgba8(view, params))

    @property
    def memory_bytes(self) -> int:
        return int(self._native.memory_bytes)
