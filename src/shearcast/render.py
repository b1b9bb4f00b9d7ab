# SPDX-License-Identifier: BSD-3-Clause
"""Rendering: :func:`render` for one picture, :class:`Renderer` for many.

The pipeline (``docs/architecture.md``, "Native render core"):

1. :class:`PreparedVolume` quantizes the volume once to ``uint16`` with
   ``value = value_offset + value_scale * q`` (exact for integer data spanning at most 65536
   levels).
2. :class:`Classification` samples the :class:`~shearcast.TransferFunction` into tables over
   ``q`` (alpha per reference length = the volume's smallest spacing).
3. A backend from :mod:`shearcast.renderers` (``"ray-cast"``, ``"shear-warp"``, plug-ins)
   renders premultiplied float RGBA for a :class:`~shearcast.camera.ViewSpec` and
   :class:`FrameParams`; :func:`compose` puts it over the background as straight ``uint8``
   (a backend with the optional ``render_rgba8``, the shear-warp, does both at once).

Every option is validated here, with :class:`~shearcast.errors.ParameterError` naming it, so
the native code receives clean input.
"""

from __future__ import annotations

import dataclasses
import math
import os
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from shearcast import _native
from shearcast._validate import finite as _number
from shearcast.camera import Camera, ViewSpec, VolumeFrame, validate_size
from shearcast.errors import ParameterError, RenderError, VolumeError
from shearcast.lighting import Lighting
from shearcast.renderers import RendererBackend, get_renderer
from shearcast.transfer import TransferFunction, TransferTables
from shearcast.volume import Volume

__all__ = [
    "MODES",
    "Classification",
    "FrameParams",
    "PreparedVolume",
    "RenderTiming",
    "Renderer",
    "compose",
    "render",
]

#: Valid ``mode=`` values.
MODES = ("composite", "mip", "minip", "average", "isosurface")

#: Valid range of ``step`` (sample distance in reference lengths).
MIN_STEP, MAX_STEP = 0.01, 100.0


def _native_scalars(a: np.ndarray) -> np.ndarray:
    """``a`` as :func:`shearcast._native.quantize` takes it: C-contiguous, native byte order,
    float16 widened to float32. Every conversion is exact (float32 holds every float16), and
    arrays that need none are passed as they are."""
    dtype = np.dtype(np.float32) if a.dtype == np.float16 else a.dtype.newbyteorder("=")
    return np.ascontiguousarray(a, dtype=dtype)


# -- the prepared volume -------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class PreparedVolume:
    """A volume quantized for the native core, built once per :class:`Renderer`.

    Attributes
    ----------
    volume : Volume
        The original volume (its float values are what the reference renderer uses).
    q : numpy.ndarray, uint16 (nz, ny, nx)
        Read-only, C-contiguous codes: ``value = value_offset + value_scale * q``.
    index_to_world : numpy.ndarray, float64 (4, 4)
        The volume's affine.
    value_offset, value_scale : float
        The quantization.
    q_max : float
        Top of the transfer tables' range: the largest code (at least 1).
    reference_length : float
        The volume's smallest spacing, mm: the length transfer-function alpha refers to.
    exact : bool
        True when the codes represent every value exactly (integer-valued data spanning at
        most 65536 levels).
    prepare_ms : float
        Time the quantization took.
    """

    volume: Volume
    q: np.ndarray
    index_to_world: np.ndarray
    value_offset: float
    value_scale: float
    q_max: float
    reference_length: float
    exact: bool
    prepare_ms: float = 0.0

    @classmethod
    def from_volume(cls, volume: Volume) -> PreparedVolume:
        """Quantize ``volume`` (natively, on every core: ``shearcast/quantize.hpp``).

        Raises
        ------
        VolumeError
            If the volume holds NaN or infinite values (the message gives how many).
        """
        if not isinstance(volume, Volume):
            raise VolumeError(f"volume must be a shearcast.Volume, got {type(volume).__name__}")
        t0 = time.perf_counter()
        q, vmin, scale, q_max, exact = _native.quantize(_native_scalars(volume.array))
        q.flags.writeable = False
        affine = np.array(volume.affine, dtype=np.float64)
        affine.flags.writeable = False
        return cls(
            volume=volume,
            q=q,
            index_to_world=affine,
            value_offset=vmin,
            value_scale=scale,
            q_max=q_max,
            reference_length=float(min(volume.spacing)),
            exact=exact,
            prepare_ms=(time.perf_counter() - t0) * 1e3,
        )

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(nz, ny, nx)``."""
        return self.volume.shape

    @property
    def nbytes(self) -> int:
        """Bytes of the quantized array."""
        return int(self.q.nbytes)

    def to_q(self, values: Any) -> np.ndarray:
        """Values -> (fractional) codes."""
        return (np.asarray(values, dtype=np.float64) - self.value_offset) / self.value_scale

    def to_values(self, q: Any) -> np.ndarray:
        """Codes -> values."""
        return self.value_offset + self.value_scale * np.asarray(q, dtype=np.float64)

    def __repr__(self) -> str:
        return (
            f"PreparedVolume(shape={self.shape}, value_offset={self.value_offset:g}, "
            f"value_scale={self.value_scale:g}, q_max={self.q_max:g}, exact={self.exact}, "
            f"reference_length={self.reference_length:g} mm)"
        )


# -- classification ------------------------------------------------------------------------


class Classification:
    """A transfer function sampled for one prepared volume.

    What :meth:`RendererBackend.set_transfer_function` receives: the function itself (for
    backends that classify on their own), its :class:`~shearcast.transfer.TransferTables`
    and, through :meth:`native_table`, the ``shearcast._native.TransferTable``.
    """

    def __init__(self, transfer_function: TransferFunction, prepared: PreparedVolume) -> None:
        if not isinstance(transfer_function, TransferFunction):
            raise ParameterError(
                "transfer_function must be a shearcast.TransferFunction, got "
                f"{type(transfer_function).__name__}"
            )
        t0 = time.perf_counter()
        self.transfer_function = transfer_function
        self.reference_length = prepared.reference_length
        self.tables: TransferTables = transfer_function.tables(
            prepared.value_offset, prepared.value_scale, prepared.q_max
        )
        self._native: Any = None
        self._lock = threading.Lock()
        self.build_ms = (time.perf_counter() - t0) * 1e3

    def native_table(self) -> Any:
        """The ``shearcast._native.TransferTable`` (built on first use, then shared)."""
        with self._lock:
            if self._native is None:
                t = self.tables
                table = _native.TransferTable(t.rgba, t.q_max, self.reference_length)
                if t.gradient_factors is not None:
                    table.set_gradient_opacity(t.gradient_factors, t.gradient_max)
                self._native = table
            return self._native


# -- per-frame parameters ------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class FrameParams:
    """Validated per-frame options, what :meth:`RendererBackend.render` receives.

    Attributes
    ----------
    mode : str
        One of :data:`MODES`.
    step : float
        Sample distance in reference lengths ("voxels"); ``step_mm`` in millimetres.
    step_mm : float
    max_ray_opacity : float
        Early ray termination threshold in (0, 1].
    lighting : Lighting
    shading : bool
    to_light, to_viewer : tuple of 3 floats
        Unit vectors in LPS, resolved for the camera.
    background : tuple of 4 floats
        Straight RGBA in [0, 1].
    iso_value : float or None
        Isosurface threshold in value units; ``iso_q`` the same in codes.
    iso_q : float
    clip_planes : numpy.ndarray, float64 (n, 4)
        Index-space planes ``(a, b, c, d)``; points with ``a i + b j + c k + d < 0`` are
        removed. The crop box and the clipping planes of :func:`render`, both given in
        patient space, end up here.
    threads : int
        Worker threads; 0 uses every core.
    empty_space_skipping : bool
    """

    mode: str
    step: float
    step_mm: float
    max_ray_opacity: float
    lighting: Lighting
    shading: bool
    to_light: tuple[float, float, float]
    to_viewer: tuple[float, float, float]
    background: tuple[float, float, float, float]
    iso_value: float | None
    iso_q: float
    clip_planes: np.ndarray
    threads: int
    empty_space_skipping: bool

    def to_native(self) -> Any:
        """The ``shearcast._native.RenderParams`` with these fields.

        Built once per instance when ``clip_planes`` is read-only (as :func:`frame_params`
        makes it), so repeated frames with the same options do not rebuild it.
        """
        cached = self.__dict__.get("_native")
        if cached is not None:
            return cached
        # One constructor call per object (an attribute set costs about as much as a call).
        p = _native.RenderParams(
            mode=self.mode,
            step=self.step_mm,
            max_ray_opacity=self.max_ray_opacity,
            lighting=self.lighting._native_for(self.shading, self.to_light, self.to_viewer),
            background=self.background,
            iso_value=self.iso_q,
            clip_planes=np.ascontiguousarray(self.clip_planes, dtype=np.float64),
            empty_space_skipping=self.empty_space_skipping,
            threads=self.threads,
        )
        if isinstance(self.clip_planes, np.ndarray) and not self.clip_planes.flags.writeable:
            self.__dict__["_native"] = p  # frozen dataclass: bypass __setattr__
        return p

    def _with_directions(
        self, to_light: tuple[float, float, float], to_viewer: tuple[float, float, float]
    ) -> FrameParams:
        """``dataclasses.replace(self, to_light=..., to_viewer=...)``, made every frame under a
        headlight, for less: the fields are copied as they are (all validated already) and
        the native object, when this one has it, is its copy with the new directions."""
        new = object.__new__(FrameParams)
        fields = new.__dict__
        fields.update(self.__dict__)
        fields["to_light"] = to_light
        fields["to_viewer"] = to_viewer
        self.to_native()  # built once for the options, kept when it may be (see to_native)
        native = self.__dict__.get("_native")
        if native is None:
            fields.pop("_native", None)
        else:
            fields["_native"] = native.with_directions(to_light, to_viewer)
        return new


def _world_planes_to_index(planes: np.ndarray, affine: np.ndarray) -> np.ndarray:
    """Planes ``n.x + d >= 0`` in LPS mm -> the same planes over voxel indices."""
    linear, offset = affine[:3, :3], affine[:3, 3]
    normals = planes[:, :3] @ linear  # (L^T n) for each plane, as rows
    d = planes[:, 3] + planes[:, :3] @ offset
    return np.ascontiguousarray(np.column_stack([normals, d]), dtype=np.float64)


def _clip_planes(crop: Any, clip_plane: Any, affine: np.ndarray) -> np.ndarray:
    rows: list[list[float]] = []
    if crop is not None:
        try:
            box = [_number(c, "crop") for c in crop]
        except TypeError:
            raise ParameterError(
                f"crop must be (x0, x1, y0, y1, z0, z1) in LPS mm, got {crop!r}"
            ) from None
        if len(box) != 6:
            raise ParameterError(f"crop must be (x0, x1, y0, y1, z0, z1) in LPS mm, got {crop!r}")
        for axis in range(3):
            lo, hi = box[2 * axis], box[2 * axis + 1]
            if not lo < hi:
                raise ParameterError(f"crop must have lower < upper on each axis, got {crop!r}")
            n = [0.0, 0.0, 0.0]
            n[axis] = 1.0
            rows.append([*n, -lo])  # x >= lo
            n[axis] = -1.0
            rows.append([*n, hi])  # x <= hi
    if clip_plane is not None:
        arr = np.asarray(clip_plane, dtype=object)
        planes = [clip_plane] if arr.ndim == 1 else list(clip_plane)
        for plane in planes:
            try:
                vals = [_number(c, "clip_plane") for c in plane]
            except TypeError:
                raise ParameterError(
                    f"clip_plane must be (nx, ny, nz, d) or a list of them, got {clip_plane!r}"
                ) from None
            if len(vals) != 4 or math.hypot(*vals[:3]) == 0.0:
                raise ParameterError(
                    f"clip_plane must be (nx, ny, nz, d) with a non-zero normal, got {plane!r}"
                )
            rows.append(vals)
    if not rows:
        return np.zeros((0, 4), dtype=np.float64)
    return _world_planes_to_index(np.asarray(rows, dtype=np.float64), affine)


def frame_params(
    prepared: PreparedVolume,
    camera: Camera,
    *,
    mode: str = "composite",
    lighting: Lighting | None = None,
    shading: bool = True,
    step: float = 1.0,
    max_ray_opacity: float = 0.95,
    threads: int | None = None,
    background: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
    iso_value: float | None = None,
    crop: Sequence[float] | None = None,
    clip_plane: Any = None,
    empty_space_skipping: bool = True,
) -> FrameParams:
    """Validate the per-frame keywords of :func:`render` into :class:`FrameParams`."""
    if not isinstance(mode, str) or mode not in MODES:
        raise ParameterError(f"mode must be one of {', '.join(MODES)}; got {mode!r}")
    if not isinstance(camera, Camera):
        raise ParameterError(f"camera must be a shearcast.Camera, got {type(camera).__name__}")
    light = Lighting() if lighting is None else lighting
    if not isinstance(light, Lighting):
        raise ParameterError(f"lighting must be a shearcast.Lighting, got {type(light).__name__}")
    s = _number(step, "step")
    if not MIN_STEP <= s <= MAX_STEP:
        raise ParameterError(f"step must be in [{MIN_STEP}, {MAX_STEP}] voxels, got {s!r}")
    mro = _number(max_ray_opacity, "max_ray_opacity")
    if not 0.0 < mro <= 1.0:
        raise ParameterError(f"max_ray_opacity must be in (0, 1], got {mro!r}")
    if threads is None:
        nthreads = 0
    elif (
        isinstance(threads, bool)
        or not isinstance(threads, (int, np.integer))
        or not 1 <= threads <= 1024
    ):
        raise ParameterError(
            f"threads must be None (all cores) or an integer in 1..1024, got {threads!r}"
        )
    else:
        nthreads = int(threads)
    try:
        bg = [_number(c, "background") for c in background]
    except TypeError:
        raise ParameterError(
            f"background must be (r, g, b) or (r, g, b, a), got {background!r}"
        ) from None
    if len(bg) == 3:
        bg.append(1.0)
    if len(bg) != 4 or not all(0.0 <= c <= 1.0 for c in bg):
        raise ParameterError(f"background must be 3 or 4 numbers in [0, 1], got {background!r}")
    if mode == "isosurface" and iso_value is None:
        raise ParameterError("iso_value is required for mode='isosurface'")
    iso: float | None = None if iso_value is None else _number(iso_value, "iso_value")
    iso_q = 0.0 if iso is None else float(prepared.to_q(iso))
    to_light, to_viewer = light._direction_tuples(camera)
    planes = _clip_planes(crop, clip_plane, prepared.index_to_world)
    planes.flags.writeable = False
    return FrameParams(
        mode=mode,
        step=s,
        step_mm=s * prepared.reference_length,
        max_ray_opacity=mro,
        lighting=light,
        shading=bool(shading),
        to_light=to_light,
        to_viewer=to_viewer,
        background=(bg[0], bg[1], bg[2], bg[3]),
        iso_value=iso,
        iso_q=iso_q,
        clip_planes=planes,
        threads=nthreads,
        empty_space_skipping=bool(empty_space_skipping),
    )


def compose(
    premultiplied: np.ndarray, background: Sequence[float] = (0.0, 0.0, 0.0, 1.0)
) -> np.ndarray:
    """Composite a premultiplied float RGBA image over a straight RGBA background.

    Returns straight (non-premultiplied) ``uint8`` RGBA, as PNG expects
    (``native/include/shearcast/compose.hpp``).
    """
    img = np.ascontiguousarray(premultiplied, dtype=np.float32)
    if img.ndim != 3 or img.shape[2] != 4:
        raise ParameterError(f"premultiplied must have shape (h, w, 4), got {img.shape}")
    bg = [float(c) for c in background]
    if len(bg) == 3:
        bg.append(1.0)
    out: np.ndarray = _native.compose_rgba8(img, tuple(bg))
    return out


# -- timing and the renderer object ---------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RenderTiming:
    """Where the time of the last :meth:`Renderer.render` call went, in milliseconds.

    Attributes
    ----------
    algorithm : str
    preprocess_ms : float
        View-independent work the current state cost: quantization + building this
        algorithm's backend + classifying the current transfer function (measured when each
        was done, which may have been an earlier call).
    classify_ms : float
        The part of ``preprocess_ms`` spent on the current transfer function (tables,
        the backend's ``set_transfer_function`` and its lazy preprocessing so far).
    frame_ms : float
        The backend's render call alone, less the lazy preprocessing it reported
        (``last_preprocess_ms``, e.g. the shear-warp's per-axis encodings). For a backend
        that composes over the background itself (``render_rgba8``, the shear-warp's fused
        warp) it includes that compositing.
    compose_ms : float
        Compositing over the background and conversion to 8 bits by :func:`compose`: 0 for
        ``render_float``, and 0 when the backend composed the frame itself (its cost is then
        in ``frame_ms``).
    total_ms : float
        Wall time of the call, including any preprocessing it had to do.
    """

    algorithm: str
    preprocess_ms: float
    classify_ms: float
    frame_ms: float
    compose_ms: float
    total_ms: float


@dataclasses.dataclass
class _Slot:
    backend: RendererBackend
    build_ms: float
    classification: Classification | None = None
    classify_ms: float = 0.0
    lazy_ms: float = 0.0  # the backend's lazy preprocessing for this classification


class Renderer:
    """A volume ready for repeated frames, keeping all view-independent preprocessing.

    Parameters
    ----------
    volume : Volume or PreparedVolume
        The volume (quantized once here), or an already prepared one to share.
    transfer_function : TransferFunction
    algorithm : str, optional
        A name from :func:`shearcast.renderers.available_renderers`; ``"ray-cast"`` by default.

    Notes
    -----
    Assigning :attr:`transfer_function` re-classifies lazily (at the next frame) and only
    when the function really changed; assigning :attr:`algorithm` builds that backend on
    first use and keeps earlier ones, so switching back is free. One renderer serialises
    its own calls with a lock; different renderers render concurrently from different
    threads (the native code releases the GIL).

    Examples
    --------
    >>> import numpy as np
    >>> import shearcast
    >>> vol = shearcast.Volume.from_array(np.zeros((8, 8, 8), np.int16))
    >>> r = shearcast.Renderer(vol, shearcast.TransferFunction(opacity=[(0, 0.5)]))
    >>> r.render(shearcast.Camera(), size=(16, 16)).shape
    (16, 16, 4)
    """

    def __init__(
        self,
        volume: Volume | PreparedVolume,
        transfer_function: TransferFunction,
        *,
        algorithm: str = "ray-cast",
    ) -> None:
        self._lock = threading.RLock()
        self._prepared = (
            volume if isinstance(volume, PreparedVolume) else PreparedVolume.from_volume(volume)
        )
        self._slots: dict[str, _Slot] = {}
        self._tf = _check_tf(transfer_function)
        self._algorithm = _check_algorithm(algorithm)
        self._classification: Classification | None = None
        self.last_timing: RenderTiming | None = None
        # Per-frame work that repeats (see _frame_inputs): the volume's frame for the camera,
        # the last view and the validated options of recent option sets.
        self._frame = VolumeFrame.of(self._prepared.volume)
        self._last_view: tuple[tuple[Camera, int, int], ViewSpec] | None = None
        self._params_cache: dict[tuple[Any, ...], FrameParams] = {}

    # -- state -----------------------------------------------------------------------------

    @property
    def prepared(self) -> PreparedVolume:
        """The quantized volume."""
        return self._prepared

    @property
    def volume(self) -> Volume:
        """The volume being rendered."""
        return self._prepared.volume

    @property
    def transfer_function(self) -> TransferFunction:
        """The transfer function; assign a new one to re-classify."""
        return self._tf

    @transfer_function.setter
    def transfer_function(self, tf: TransferFunction) -> None:
        tf = _check_tf(tf)
        with self._lock:
            if tf != self._tf:
                self._tf = tf
                self._classification = None

    @property
    def algorithm(self) -> str:
        """The rendering algorithm's name; assign another one to switch."""
        return self._algorithm

    @algorithm.setter
    def algorithm(self, name: str) -> None:
        name = _check_algorithm(name)
        with self._lock:
            self._algorithm = name

    @property
    def backend(self) -> RendererBackend:
        """The active backend (built and classified on first access)."""
        with self._lock:
            return self._ready_slot()[0].backend

    @property
    def memory_bytes(self) -> int:
        """Bytes of the quantized volume plus the active backend's structures."""
        with self._lock:
            slot = self._slots.get(self._algorithm)
            extra = int(slot.backend.memory_bytes) if slot is not None else 0
            return self._prepared.nbytes + extra

    def _ready_slot(self) -> tuple[_Slot, bool]:
        """The active backend, built and classified for the current transfer function."""
        did_work = False
        slot = self._slots.get(self._algorithm)
        if slot is None:
            cls = get_renderer(self._algorithm)
            t0 = time.perf_counter()
            backend = cls(self._prepared)
            slot = _Slot(backend=backend, build_ms=(time.perf_counter() - t0) * 1e3)
            self._slots[self._algorithm] = slot
            did_work = True
        if self._classification is None:
            self._classification = Classification(self._tf, self._prepared)
        if slot.classification is not self._classification:
            t0 = time.perf_counter()
            slot.backend.set_transfer_function(self._classification)
            slot.classification = self._classification
            slot.classify_ms = self._classification.build_ms + (time.perf_counter() - t0) * 1e3
            slot.lazy_ms = 0.0
            did_work = True
        return slot, did_work

    # -- frames ----------------------------------------------------------------------------

    def render_float(
        self,
        camera: Camera | None = None,
        *,
        size: Sequence[int] = (512, 512),
        **options: Any,
    ) -> np.ndarray:
        """Render one frame as float32 ``(h, w, 4)`` premultiplied RGBA (no background).

        Takes the keywords of :meth:`render` except that ``background`` is ignored.
        """
        return self._render(camera, size, options, compose_result=False)

    def render(
        self,
        camera: Camera | None = None,
        *,
        size: Sequence[int] = (512, 512),
        mode: str = "composite",
        lighting: Lighting | None = None,
        shading: bool = True,
        step: float = 1.0,
        max_ray_opacity: float = 0.95,
        threads: int | None = None,
        background: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
        iso_value: float | None = None,
        crop: Sequence[float] | None = None,
        clip_plane: Any = None,
        empty_space_skipping: bool = True,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Render one frame as straight ``uint8`` RGBA ``(h, w, 4)``.

        The keywords are those of :func:`shearcast.render`. Every call returns a new array
        that later frames never modify (the view, validated options and native parameter
        objects of repeated frames are reused; the pixels are not), unless ``out`` is given:
        a writeable C-contiguous ``uint8`` array of shape ``(h, w, 4)``, which the frame
        overwrites and which is returned (as numpy's ``out=``). Reusing one array for a
        stream of frames (a viewer, a turntable written frame by frame) spares each frame
        the first touch of fresh memory; the array must not be read or written by another
        thread while the call runs.
        """
        options = _frame_options(locals())
        return self._render(camera, size, options, compose_result=True, out=out)

    def _render(
        self,
        camera: Camera | None,
        size: Sequence[int],
        options: dict[str, Any],
        *,
        compose_result: bool,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        t_start = time.perf_counter()
        if options.get("threads") != 1:
            # Sleeping pool threads take tens of microseconds to wake on a VM: wake them now,
            # so that happens during the Python below rather than inside the native call.
            _native.prewake_pool()
        cam = Camera() if camera is None else camera
        if not isinstance(cam, Camera):
            raise ParameterError(f"camera must be a shearcast.Camera, got {type(cam).__name__}")
        if not _FRAME_KEYWORDS.issuperset(options):
            unknown = sorted(set(options) - _FRAME_KEYWORDS)
            raise ParameterError(
                f"unknown render option(s) {', '.join(unknown)}; valid options are "
                + ", ".join(sorted(_FRAME_KEYWORDS))
            )
        w, h = validate_size(size)
        if out is not None:
            _check_out(out, w, h)
        view, params = self._frame_inputs(cam, w, h, options)
        with self._lock:
            slot, _ = self._ready_slot()
            backend = slot.backend
            if cam.projection not in backend.projections:
                raise ParameterError(
                    f"algorithm {self._algorithm!r} supports projection "
                    f"{', '.join(backend.projections)}; got {cam.projection!r}"
                )
            if params.mode not in backend.modes:
                raise ParameterError(
                    f"algorithm {self._algorithm!r} supports modes {', '.join(backend.modes)}; "
                    f"got {params.mode!r}"
                )
            # A backend that composes over the background itself (the optional
            # render_rgba8, e.g. the shear-warp's fused warp) does so when uint8 is wanted.
            fused: Callable[[ViewSpec, FrameParams], np.ndarray] | None = (
                getattr(backend, "render_rgba8", None) if compose_result else None
            )
            # One that can write into a given array (render_rgba8_into) does so for `out`.
            into = getattr(backend, "render_rgba8_into", None) if out is not None else None
            composed = fused is not None or into is not None  # over the background, as uint8
            t0 = time.perf_counter()
            if into is not None:
                into(view, params, out)
                image = out
            elif fused is not None:
                image = fused(view, params)
            else:
                image = backend.render(view, params)
            frame_ms = (time.perf_counter() - t0) * 1e3
            # Lazy preprocessing inside the render call is preprocessing, not frame time.
            lazy_ms = min(frame_ms, float(getattr(backend, "last_preprocess_ms", 0.0)))
            frame_ms -= lazy_ms
            slot.lazy_ms += lazy_ms
            image = np.asarray(image)
            if image.shape != (h, w, 4) or (composed and image.dtype != np.uint8):
                raise RenderError(
                    f"algorithm {self._algorithm!r} returned an image of shape {image.shape} "
                    f"and dtype {image.dtype}, expected {(h, w, 4)}"
                    + (" uint8" if composed else "")
                )
            t1 = time.perf_counter()
            if composed:
                result = image
            elif compose_result:
                result = compose(image, params.background)
            else:
                result = image.astype(np.float32, copy=False)
            if out is not None and result is not out:
                np.copyto(out, result)  # a backend that cannot write into `out` itself
                result = out
            composed_here = not composed and compose_result
            compose_ms = (time.perf_counter() - t1) * 1e3 if composed_here else 0.0
            self.last_timing = RenderTiming(
                algorithm=self._algorithm,
                preprocess_ms=self._prepared.prepare_ms
                + slot.build_ms
                + slot.classify_ms
                + slot.lazy_ms,
                classify_ms=slot.classify_ms + slot.lazy_ms,
                frame_ms=frame_ms,
                compose_ms=compose_ms,
                total_ms=(time.perf_counter() - t_start) * 1e3,
            )
        return result

    def _frame_inputs(
        self, cam: Camera, w: int, h: int, options: dict[str, Any]
    ) -> tuple[ViewSpec, FrameParams]:
        """The view and validated options of a frame, reusing those of earlier frames.

        A repeated camera and size reuse the last :class:`ViewSpec` (and with it its native
        object); a repeated option set reuses its validated :class:`FrameParams`, with only
        the camera-dependent light directions replaced. Options are matched by value *and*
        type (``threads=True`` is not ``threads=1``), and unhashable ones (lists, arrays) are
        validated every time, so every check still runs for every new input.
        """
        with self._lock:
            last = self._last_view
            if last is not None and last[0] == (cam, w, h):
                view = last[1]
            else:
                view = cam._view_spec(self._frame, w, h)
                self._last_view = ((cam, w, h), view)
            key = _options_key(options)
            base = self._params_cache.get(key) if key is not None else None
        if base is None:
            base = frame_params(self._prepared, cam, **options)
            if key is not None:
                with self._lock:
                    if len(self._params_cache) >= 8:
                        self._params_cache.clear()
                    self._params_cache[key] = base
        to_light, to_viewer = base.lighting._direction_tuples(cam)
        if (to_light, to_viewer) == (base.to_light, base.to_viewer):
            return view, base
        return view, base._with_directions(to_light, to_viewer)

    def __repr__(self) -> str:
        return f"Renderer(algorithm={self._algorithm!r}, volume={self.volume!r})"


def _type_key(v: Any) -> Any:
    """``v``'s type, and its elements' for a tuple: part of an options cache key."""
    t = type(v)
    if t is tuple:
        return (tuple, tuple(map(_type_key, v)))
    return t


def _check_out(out: Any, w: int, h: int) -> None:
    """ParameterError unless ``out`` can take a ``(h, w, 4)`` uint8 frame in place."""
    if not isinstance(out, np.ndarray):
        raise ParameterError(f"out must be a numpy array, got {type(out).__name__}")
    if out.dtype != np.uint8 or out.shape != (h, w, 4):
        raise ParameterError(
            f"out must be a uint8 array of shape {(h, w, 4)}, got {out.dtype} {out.shape}"
        )
    if not out.flags.c_contiguous or not out.flags.writeable:
        raise ParameterError("out must be C-contiguous and writeable")


def _options_key(options: dict[str, Any]) -> tuple[Any, ...] | None:
    """A cache key for a set of frame options (their names, types and values), or None when
    one is unhashable. Built every frame, so without a generator per option."""
    values = tuple(options.values())
    key = (tuple(options), tuple(map(_type_key, values)), values)
    try:
        hash(key)
    except TypeError:
        return None
    return key


_FRAME_KEYWORDS = frozenset(
    {
        "mode",
        "lighting",
        "shading",
        "step",
        "max_ray_opacity",
        "threads",
        "background",
        "iso_value",
        "crop",
        "clip_plane",
        "empty_space_skipping",
    }
)


_FRAME_KEYWORD_ORDER = tuple(sorted(_FRAME_KEYWORDS))


def _frame_options(scope: dict[str, Any]) -> dict[str, Any]:
    """The per-frame keywords among a signature's ``locals()`` (one list: _FRAME_KEYWORDS)."""
    return {name: scope[name] for name in _FRAME_KEYWORD_ORDER}


def _check_tf(tf: Any) -> TransferFunction:
    if not isinstance(tf, TransferFunction):
        raise ParameterError(
            f"transfer_function must be a shearcast.TransferFunction, got {type(tf).__name__}"
        )
    return tf


def _check_algorithm(name: Any) -> str:
    get_renderer(name)  # raises ParameterError listing the valid names
    return str(name)


def render(
    volume: Volume,
    transfer_function: TransferFunction,
    *,
    camera: Camera | None = None,
    size: Sequence[int] = (512, 512),
    algorithm: str = "ray-cast",
    mode: str = "composite",
    lighting: Lighting | None = None,
    shading: bool = True,
    step: float = 1.0,
    max_ray_opacity: float = 0.95,
    threads: int | None = None,
    background: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
    iso_value: float | None = None,
    crop: Sequence[float] | None = None,
    clip_plane: Any = None,
    empty_space_skipping: bool = True,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Render a volume to an RGBA image.

    Parameters
    ----------
    volume : Volume
    transfer_function : TransferFunction
    camera : Camera, optional
        The anterior view at zoom 1 by default.
    size : (int, int), optional
        ``(width, height)`` in pixels, each 1..16384.
    algorithm : str, optional
        ``"ray-cast"`` (default), ``"shear-warp"`` or a plug-in name.
    mode : {"composite", "mip", "minip", "average", "isosurface"}, optional
        Front-to-back compositing; maximum, minimum or mean value along the ray classified
        by the transfer function; or the first crossing of ``iso_value``, shaded.
    lighting : Lighting, optional
        Phong coefficients and light; :class:`Lighting()` by default.
    shading : bool, optional
        False uses the transfer function's colour unlit.
    step : float, optional
        Sample distance in voxels (reference lengths: the smallest spacing), 0.01..100; 1
        by default, 0.5 for finer quality. Opacity is corrected for it.
    max_ray_opacity : float, optional
        Early ray termination: a ray stops once its opacity reaches this (0.95).
    threads : int, optional
        Worker threads; ``None`` uses every core. Images are identical for any count.
    background : (r, g, b[, a]), optional
        Straight colour in [0, 1] the image is composited over (opaque black).
    iso_value : float, optional
        Threshold in value units for ``mode="isosurface"`` (required there).
    crop : (x0, x1, y0, y1, z0, z1), optional
        Keep only the box between these LPS coordinates in mm.
    clip_plane : (nx, ny, nz, d) or a list of them, optional
        Keep only the side where ``nx x + ny y + nz z + d >= 0`` (LPS mm).
    empty_space_skipping : bool, optional
        Skip regions the transfer function makes transparent (speed only).
    out : numpy.ndarray, optional
        A writeable C-contiguous uint8 ``(height, width, 4)`` array to write the frame into
        (and return) instead of a new one.

    Returns
    -------
    numpy.ndarray, uint8, shape (height, width, 4)
        Straight RGBA (``out`` when given).

    Raises
    ------
    ParameterError
        For any invalid option (the message names it and, for choices, lists the valid ones).
    VolumeError
        For a volume with NaN or infinite values.
    """
    renderer = Renderer(volume, transfer_function, algorithm=algorithm)
    return renderer.render(camera, size=size, out=out, **_frame_options(locals()))


def default_threads() -> int:
    """Number of worker threads ``threads=None`` means (the usable cores)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on every platform
        return os.cpu_count() or 1
