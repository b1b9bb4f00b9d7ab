# SPDX-License-Identifier: BSD-3-Clause
"""The viewer's state, free of Qt: what is shown and how (napari's model/view split).

:class:`ViewState` holds the volume, camera, transfer function, algorithm, compositing mode,
lighting, the MPR window/level and cursor. Widgets change it through :meth:`ViewState.update`
(or the small camera helpers) and observe it with :meth:`ViewState.subscribe`; observers get
the set of field names that changed. Nothing here imports Qt, so the state and its camera
arithmetic are tested without a display (``tests/test_viewer_model.py``).

:meth:`ViewState.frame` snapshots everything a render needs into a frozen
:class:`FrameSettings`, which the render worker thread receives; the worker never reads the
mutable state.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

from shearcast.camera import Camera
from shearcast.errors import ParameterError
from shearcast.lighting import Lighting
from shearcast.transfer import TransferFunction
from shearcast.volume import Volume

__all__ = [
    "ALGORITHMS",
    "CT_WINDOWS",
    "MODES",
    "RENDER_FIELDS",
    "STANDARD_VIEWS",
    "FrameSettings",
    "ViewState",
    "default_preset",
    "patient_axes",
]

#: Renderers the viewer switches between, with their menu labels.
ALGORITHMS: dict[str, str] = {"shear-warp": "Shear-warp", "ray-cast": "Ray casting"}

#: Compositing modes, with their menu labels.
MODES: dict[str, str] = {
    "composite": "Composite",
    "mip": "Maximum intensity (MIP)",
    "minip": "Minimum intensity (MinIP)",
    "average": "Average (radiograph)",
    "isosurface": "Isosurface",
}

#: Standard views (the names :meth:`Camera.standard` accepts) and their keys.
STANDARD_VIEWS: dict[str, str] = {
    "anterior": "A",
    "posterior": "P",
    "left": "L",
    "right": "R",
    "superior": "S",
    "inferior": "I",
}

#: CT window presets for the MPR views: name -> (level, width) in HU.
CT_WINDOWS: dict[str, tuple[float, float]] = {
    "brain": (40.0, 80.0),
    "soft tissue": (50.0, 400.0),
    "bone": (500.0, 2000.0),
    "lung": (-600.0, 1500.0),
}

#: Degrees of orbit per pixel of mouse motion.
ORBIT_DEGREES_PER_PIXEL = 0.4

Observer = Callable[[set[str]], None]


def default_preset(modality: str) -> str:
    """Name of the transfer-function preset the viewer opens a modality with."""
    return TransferFunction.default_preset(modality)


def patient_axes(volume: Volume) -> tuple[int, int, int]:
    """Array axis (0 = z/k, 1 = y/j, 2 = x/i) closest to each patient axis L, P, S.

    The MPR views slice the array along these axes, so an axial acquisition shows axial
    slices and a sagittal MR shows its native slices in the sagittal view.
    """
    d = np.abs(volume.direction)  # rows: L, P, S; columns: i, j, k
    order: list[int] = [-1, -1, -1]
    free = [0, 1, 2]
    # Assign greedily by the strongest alignment so every patient axis gets its own column.
    for _ in range(3):
        best = max(((r, c) for r in range(3) if order[r] < 0 for c in free), key=lambda rc: d[rc])
        order[best[0]] = best[1]
        free.remove(best[1])
    # Column c (i, j, k) is array axis 2 - c (arrays are z, y, x).
    return (2 - order[0], 2 - order[1], 2 - order[2])


@dataclasses.dataclass(frozen=True)
class FrameSettings:
    """Everything one render needs, frozen so the worker thread can keep it safely."""

    volume: Volume
    transfer_function: TransferFunction
    camera: Camera
    algorithm: str
    mode: str
    lighting: Lighting
    shading: bool
    iso_value: float

    def render_kwargs(self) -> dict[str, Any]:
        """Per-frame keyword arguments of :meth:`shearcast.Renderer.render`."""
        kw: dict[str, Any] = {
            "mode": self.mode,
            "lighting": self.lighting,
            "shading": self.shading,
        }
        if self.mode == "isosurface":
            kw["iso_value"] = self.iso_value
        return kw


class ViewState:
    """The mutable state of one viewer window, with plain-Python observers.

    Fields (read them as attributes, change them with :meth:`update`):

    ``volume``, ``transfer_function``, ``preset`` (name of the preset the function came from,
    or ``None`` once edited), ``camera``, ``algorithm``, ``mode``, ``iso_value``,
    ``lighting``, ``shading``, ``window`` (MPR ``(level, width)``), ``cursor`` (MPR position
    as voxel indices ``(k, j, i)``).
    """

    _FIELDS = (
        "volume",
        "transfer_function",
        "preset",
        "camera",
        "algorithm",
        "mode",
        "iso_value",
        "lighting",
        "shading",
        "window",
        "cursor",
    )

    def __init__(self) -> None:
        self.volume: Volume | None = None
        self.preset: str | None = "ct-bone"
        self.transfer_function: TransferFunction = TransferFunction.preset("ct-bone")
        self.camera: Camera = Camera()
        self.algorithm: str = "shear-warp" if "shear-warp" in _available() else "ray-cast"
        self.mode: str = "composite"
        self.iso_value: float = 300.0
        self.lighting: Lighting = Lighting()
        self.shading: bool = True
        self.window: tuple[float, float] = CT_WINDOWS["bone"]
        self.cursor: tuple[int, int, int] = (0, 0, 0)
        self._observers: list[Observer] = []

    # -- observers ---------------------------------------------------------------------

    def subscribe(self, observer: Observer) -> Callable[[], None]:
        """Call ``observer(changed_fields)`` after every change; return an unsubscriber."""
        self._observers.append(observer)

        def unsubscribe() -> None:
            if observer in self._observers:
                self._observers.remove(observer)

        return unsubscribe

    def update(self, **changes: Any) -> set[str]:
        """Set fields, validate them, and notify observers of those that really changed."""
        for name in changes:
            if name not in self._FIELDS:
                raise ParameterError(
                    f"unknown view state field {name!r}; valid: {', '.join(self._FIELDS)}"
                )
        if "algorithm" in changes and changes["algorithm"] not in ALGORITHMS:
            raise ParameterError(
                f"algorithm must be one of {', '.join(map(repr, ALGORITHMS))}; "
                f"got {changes['algorithm']!r}"
            )
        if "mode" in changes and changes["mode"] not in MODES:
            raise ParameterError(
                f"mode must be one of {', '.join(map(repr, MODES))}; got {changes['mode']!r}"
            )
        if "transfer_function" in changes and "preset" not in changes:
            changes["preset"] = None
        changed = set()
        for name, value in changes.items():
            if not _same(getattr(self, name), value):
                setattr(self, name, value)
                changed.add(name)
        if changed:
            for observer in list(self._observers):
                observer(changed)
        return changed

    # -- volume ------------------------------------------------------------------------

    def set_volume(self, volume: Volume) -> None:
        """Show a new volume: default preset for its modality, reset camera, centre cursor."""
        preset = default_preset(volume.modality)
        tf = TransferFunction.preset(preset, volume=volume)
        lo, hi = (float(volume.array.min()), float(volume.array.max()))
        window = (
            CT_WINDOWS["bone"]
            if volume.modality.upper() == "CT"
            else (
                (lo + hi) / 2.0,
                max(hi - lo, 1.0),
            )
        )
        iso = 300.0 if volume.modality.upper() == "CT" else lo + 0.3 * (hi - lo)
        nz, ny, nx = volume.shape
        self.update(
            volume=volume,
            transfer_function=tf,
            preset=preset,
            camera=Camera(),
            window=window,
            iso_value=iso,
            cursor=(nz // 2, ny // 2, nx // 2),
        )

    def apply_preset(self, name: str) -> None:
        """Use a library transfer-function preset (relative presets fitted to the volume)."""
        tf = TransferFunction.preset(name, volume=self.volume)
        self.update(transfer_function=tf, preset=name)

    # -- camera ------------------------------------------------------------------------

    def orbit(self, dx: float, dy: float) -> None:
        """Orbit by a mouse motion of ``(dx, dy)`` pixels (right: azimuth, up: elevation).

        Dragging right turns the volume right under the cursor, i.e. the camera moves to the
        volume's left (negative azimuth); dragging up tilts the top away from the viewer
        (the camera rises: positive elevation). Elevation stays within [-90, 90].
        """
        k = ORBIT_DEGREES_PER_PIXEL
        self.update(camera=self.camera.orbit(-dx * k, dy * k))

    def zoom_by(self, factor: float) -> None:
        """Multiply the zoom by ``factor`` (clamped to 0.1 .. 50)."""
        cam = self.camera
        zoom = min(50.0, max(0.1, cam.zoom * factor))
        self.update(camera=dataclasses.replace(cam, zoom=zoom))

    def pan_by(self, dx: float, dy: float, view_size: tuple[int, int]) -> None:
        """Pan by a mouse motion of ``(dx, dy)`` pixels in a view of ``view_size`` (w, h).

        The picture follows the cursor; :attr:`Camera.pan` is in units of the
        shorter image side, so the motion is divided by it.
        """
        side = float(max(1, min(view_size)))
        self.update(camera=self.camera.panned(dx / side, dy / side))

    def reset_camera(self) -> None:
        """Back to the anterior view at zoom 1, keeping the projection."""
        self.update(camera=Camera(projection=self.camera.projection, fov=self.camera.fov))

    def standard_view(self, name: str) -> None:
        """Look from a standard direction (``anterior``, ``left``, ...); keep zoom, projection."""
        if name not in STANDARD_VIEWS:
            raise ParameterError(
                f"view must be one of {', '.join(map(repr, STANDARD_VIEWS))}; got {name!r}"
            )
        std = Camera.standard(name)
        cam = self.camera
        self.update(
            camera=dataclasses.replace(std, zoom=cam.zoom, projection=cam.projection, fov=cam.fov)
        )

    def set_projection(self, projection: str) -> None:
        """``"parallel"`` or ``"perspective"``."""
        if projection not in ("parallel", "perspective"):
            raise ParameterError(
                f"projection must be 'parallel' or 'perspective'; got {projection!r}"
            )
        proj: Literal["parallel", "perspective"] = (
            "perspective" if projection == "perspective" else "parallel"
        )
        self.update(camera=dataclasses.replace(self.camera, projection=proj))

    # -- MPR ---------------------------------------------------------------------------

    def set_cursor_axis(self, axis: int, index: int) -> None:
        """Move the MPR cursor along array axis ``axis`` (0 = k, 1 = j, 2 = i)."""
        if self.volume is None:
            return
        cur = list(self.cursor)
        cur[axis] = int(min(max(index, 0), self.volume.shape[axis] - 1))
        self.update(cursor=(cur[0], cur[1], cur[2]))

    def cursor_world(self) -> np.ndarray:
        """The MPR cursor in patient LPS mm."""
        if self.volume is None:
            return np.zeros(3)
        k, j, i = self.cursor
        return self.volume.index_to_world((i, j, k))

    # -- snapshots ---------------------------------------------------------------------

    def frame(self, *, algorithm: str | None = None) -> FrameSettings | None:
        """Freeze what a render needs (``None`` with no volume); optionally another algorithm."""
        if self.volume is None:
            return None
        return FrameSettings(
            volume=self.volume,
            transfer_function=self.transfer_function,
            camera=self.camera,
            algorithm=algorithm or self.algorithm,
            mode=self.mode,
            lighting=self.lighting,
            shading=self.shading,
            iso_value=self.iso_value,
        )

    def other_algorithm(self) -> str:
        """The algorithm that is not active (for the frame-time comparison)."""
        return next(a for a in ALGORITHMS if a != self.algorithm)


#: State fields whose change needs a new 3D frame: those a :class:`FrameSettings` holds.
RENDER_FIELDS = frozenset(f.name for f in dataclasses.fields(FrameSettings))


def _available() -> tuple[str, ...]:
    from shearcast.renderers import available_renderers

    return tuple(available_renderers())


def _same(a: Any, b: Any) -> bool:
    if a is b:
        return True
    if isinstance(a, Volume) or isinstance(b, Volume):
        return False
    try:
        return bool(a == b)
    except Exception:  # arrays or objects without a scalar equality
        return False
