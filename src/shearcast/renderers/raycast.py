# SPDX-License-Identifier: BSD-3-Clause
"""The ``"ray-cast"`` backend: the native ray caster (``native/src/raycast.cpp``).

Trilinear sampling with post-classification, parallel and perspective projection, every
mode, early ray termination and empty-space skipping over min-max blocks. The native object
computes the gradients at construction and classifies the min-max blocks in
``set_transfer``; ``render`` releases the GIL.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from shearcast import _native

if TYPE_CHECKING:
    from shearcast.camera import ViewSpec
    from shearcast.render import Classification, FrameParams, PreparedVolume

__all__ = ["RayCastBackend"]


class RayCastBackend:
    """Backend wrapping ``shearcast._native.RayCaster``."""

    name: ClassVar[str] = "ray-cast"
    modes: ClassVar[tuple[str, ...]] = ("composite", "mip", "minip", "average", "isosurface")
    projections: ClassVar[tuple[str, ...]] = ("parallel", "perspective")

    def __init__(self, prepared: PreparedVolume) -> None:
        self._native: Any = _native.RayCaster(
            prepared.q, np.ascontiguousarray(prepared.index_to_world), float(prepared.value_scale)
        )

    def set_transfer_function(self, classification: Classification) -> None:
        self._native.set_transfer(classification.native_table())

    def render(self, view: ViewSpec, params: FrameParams) -> np.ndarray:
        image: np.ndarray = self._native.render(view.to_native(), params.to_native())
        return image

    @property
    def memory_bytes(self) -> int:
        return int(self._native.memory_bytes)
