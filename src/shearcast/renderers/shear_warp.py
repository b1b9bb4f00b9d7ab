# SPDX-License-Identifier: BSD-3-Clause
"""The ``"shear-warp"`` backend: the native shear-warp renderer (``native/src/shear_warp.cpp``).

Lacroute & Levoy's shear-warp factorization (SIGGRAPH 1994): classified run-length encodings
per principal axis (built lazily on the first frame that needs an axis, rebuilt after a
transfer-function change), front-to-back compositing of sheared slices into an intermediate
image with early ray termination, then a 2D warp (with an area-sampling prefilter when the
intermediate image is larger than the output). Parallel and perspective projection; modes
``composite``, ``mip`` and ``minip``. Pre-classification with bilinear resampling within each
slice, or post-classification with interpolated sample planes between slices (Sweeney &
Mueller 2002; automatic for thick-slice data); see ``docs/shear_warp.md``. ``render`` and
``render_rgba8`` (the frame composed to ``uint8`` inside the warp) release the GIL.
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
        Intermediate-image pixels per voxel on both in-slice axes, in [0.25, 16]: 1 (the
        default) is the classic algorithm; larger values sharpen high-resolution output at
        proportional cost. 0 chooses per view and per in-slice axis: enough pixels that one is no
        coarser than the output pixel along that axis nor than the volume's smallest spacing
        (so the 5 mm rows of thick-slice CT are resampled before compositing, not magnified by
        the warp), each factor at most 8. Cost: the intermediate image, the per-frame time
        and the frame's buffers grow by ``S_u * S_v`` (see ``factorization(view)``).
    prefilter : bool
        Area sampling in the warp when the intermediate image is larger than the output
        (default True; False is VolPack's plain bilinear warp).
    classification : {"auto", "pre", "post"}
        ``"pre"``: Lacroute's pre-classified voxels, one sample per slice (fastest).
        ``"post"``: Sweeney & Mueller's "Shear-Warp Deluxe" (VisSym 2002): sample planes
        between the slices, values and gradients interpolated trilinearly along the sheared
        ray, classified and shaded per sample, as the ray caster does. ``"auto"`` (the
        default) is ``"post"`` when the volume's largest spacing is at least 2.5 times its
        smallest (thick-slice CT and MR, where one sample per slice under-samples a sharp
        ramp along the ray) and ``"pre"`` otherwise; :attr:`post_classified` tells which.
    slice_samples : int or "auto"
        Sample planes per slice distance under post-classification, 1..4; ``"auto"`` (the
        default) chooses per view from the data (see ``docs/shear_warp.md``).

    Set them on the renderer's active backend, e.g.
    ``renderer.backend.classification = "post"`` (``Renderer(..., algorithm="shear-warp")``).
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
        self._check_mode(params)
        image: np.ndarray = self._native.render(view.to_native(), params.to_native())
        return image

    def render_rgba8(self, view: ViewSpec, params: FrameParams) -> np.ndarray:
        """The frame composed over ``params.background``: straight ``uint8`` ``(h, w, 4)``.

        Byte for byte ``compose(render(view, params), params.background)``, with the
        compositing fused into the warp (each output row is composed as it is resampled, so
        no float image is written); :meth:`shearcast.Renderer.render` uses it.
        """
        self._check_mode(params)
        image: np.ndarray = self._native.render_rgba8(view.to_native(), params.to_native())
        return image

    def render_rgba8_into(self, view: ViewSpec, params: FrameParams, out: np.ndarray) -> None:
        """:meth:`render_rgba8` written into ``out`` (uint8 ``(h, w, 4)``, C order, writeable)."""
        self._check_mode(params)
        self._native.render_rgba8_into(view.to_native(), params.to_native(), out)

    def _check_mode(self, params: FrameParams) -> None:
        if params.mode not in self.modes:
            raise ParameterError(
                f"mode {params.mode!r} is not supported by the shear-warp renderer; "
                f"use one of {', '.join(self.modes)} (or algorithm='ray-cast')"
            )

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

    classifications: ClassVar[tuple[str, ...]] = ("auto", "pre", "post")

    @property
    def classification(self) -> str:
        return str(self._native.classification)

    @classification.setter
    def classification(self, value: str) -> None:
        if not isinstance(value, str) or value not in self.classifications:
            raise ParameterError(
                f"classification must be one of {', '.join(self.classifications)}; got {value!r}"
            )
        self._native.classification = value

    @property
    def slice_samples(self) -> int | str:
        n = int(self._native.slice_samples)
        return "auto" if n == 0 else n

    @slice_samples.setter
    def slice_samples(self, value: int | str) -> None:
        if value == "auto":
            self._native.slice_samples = 0
            return
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, np.integer))
            or not (1 <= int(value) <= 4)
        ):
            raise ParameterError(f"slice_samples must be one of 1, 2, 3, 4, 'auto'; got {value!r}")
        self._native.slice_samples = int(value)

    @property
    def post_classified(self) -> bool:
        """Whether frames are post-classified now (``classification`` with "auto" resolved)."""
        return bool(self._native.post_classified)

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
