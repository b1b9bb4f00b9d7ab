# SPDX-License-Identifier: BSD-3-Clause
"""The ``"shear-warp"`` backend: the native shear-warp renderer (``native/src/shear_warp.cpp``).

Lacroute & Levoy's shear-warp factorization (SIGGRAPH 1994): classified run-length encodings
per principal axis (built lazily on the first frame that needs an axis, rebuilt after a
transfer-function change), front-to-back compositing of sheared slices into an intermediate
image with early ray termination, then a 2D warp (with an area-sampling prefilter when the
intermediate image is larger than the output). Parallel and perspective projection; modes
``composite``, ``mip`` and ``minip``. Pre-classification with bilinear resampling within each
slice, so images differ slightly from the ray caster's post-classified trilinear ones; see
``docs/shear_warp.md``. ``render`` releases the GIL.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from shearcast import _native
from shearcast.errors import ParameterError

if TYPE_CHECKING:
    from shearcast.camera import ViewSpec
    from shearcast.render import Classification, FrameParams, PreparedVolume

__all__ = ["ShearWarpBackend"]


class ShearWarpBackend:
    """Backend wrapping ``shearcast._native.ShearWarp``.

    Attributes
    ----------
    supersample : float
        Intermediate-image pixels per voxel on both in-slice axes, in [0.25, 16]: 1 is the
        classic algorithm; larger values sharpen high-resolution output at proportional cost.
        0 (the default) chooses per view and per in-slice axis: enough pixels that one is no
        coarser than the output pixel along that axis nor than the volume's smallest spacing
        (so the 5 mm rows of thick-slice CT are resampled before compositing, not magnified by
        the warp), each factor at most 8. Cost: the intermediate image, the per-frame time
        and the frame's buffers grow by ``S_u * S_v`` (see ``factorization(view)``).
    prefilter : bool
        Area sampling in the warp when the intermediate image is larger than the output
        (default True; False is VolPack's plain bilinear warp).
    """

    name: ClassVar[str] = "shear-warp"
    modes: ClassVar[tuple[str, ...]] = ("composite", "mip", "minip")
    projections: ClassVar[tuple[str, ...]] = ("parallel", "perspective")

    def __init__(self, prepared: PreparedVolume) -> None:
        self._native: Any = _native.ShearWarp(
            prepared.q, np.ascontiguousarray(prepared.index_to_world), float(prepared.value_scale)
        )

    def set_transfer_function(self, classification: Classification) -> None:
        self._native.set_transfer(classification.native_table())

    def render(self, view: ViewSpec, params: FrameParams) -> np.ndarray:
        if params.mode not in self.modes:
            raise ParameterError(
                f"mode {params.mode!r} is not supported by the shear-warp renderer; "
                f"use one of {', '.join(self.modes)} (or algorithm='ray-cast')"
            )
        image: np.ndarray = self._native.render(view.to_native(), params.to_native())
        return image

    @property
    def supersample(self) -> float:
        return float(self._native.supersample)

    @supersample.setter
    def supersample(self, value: float) -> None:
        self._native.supersample = float(value)

    @property
    def prefilter(self) -> bool:
        return bool(self._native.prefilter)

    @prefilter.setter
    def prefilter(self, value: bool) -> None:
        self._native.prefilter = bool(value)

    @property
    def encoding_bytes(self) -> tuple[int, int, int]:
        """Bytes of the run-length encodings per principal axis (x, y, z); 0 where unbuilt."""
        x, y, z = self._native.encoding_bytes
        return int(x), int(y), int(z)

    @property
    def preprocessing_ms(self) -> float:
        """Milliseconds spent encoding since the last transfer-function change."""
        return float(self._native.encode_ms)

    @property
    def last_preprocess_ms(self) -> float:
        """Milliseconds of the last ``render`` spent building encodings lazily."""
        return float(self._native.last_encode_ms)

    @property
    def memory_bytes(self) -> int:
        return int(self._native.memory_bytes)
