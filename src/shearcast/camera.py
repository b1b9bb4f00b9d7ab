# SPDX-License-Identifier: BSD-3-Clause
"""The camera: where the volume is seen from, and how it is projected.

Convention (``docs/camera.md``, ``docs/architecture.md``): the camera orbits the volume's
centre. At azimuth 0, elevation 0 it looks from anterior to posterior (+y in DICOM LPS) with
the patient's head up and the patient's left on the image's right: the eye axes in LPS are
``x_eye = (1, 0, 0)`` (image right), ``y_eye = (0, 0, -1)`` (image down), ``z_eye = (0, 1, 0)``
(into the scene). Azimuth turns the camera about the patient's superior axis, positive
towards the patient's left (azimuth 90 views the left side); elevation raises it towards
superior (elevation 90 looks down on the head); roll turns the picture counter-clockwise on
the image by ``roll`` degrees. Zoom 1 fits the bounding sphere of the volume (all eight
corners of the box the renderers draw: the box spanned by the voxel centres, with an axis of
one voxel a slab one voxel thick) into the shorter image side, so no rotation crops it. Pan
moves the picture right and down by fractions of the shorter image side.

Eye space is millimetres: x to the image's right, y down the rows, z into the scene; the
volume's centre sits at eye ``(pan offset, distance)`` (see :meth:`Camera.view_matrix`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

from shearcast._validate import finite as _num
from shearcast.errors import ParameterError
from shearcast.volume import Volume

__all__ = ["MAX_IMAGE_SIDE", "PROJECTIONS", "STANDARD_VIEWS", "Camera", "ViewSpec", "validate_size"]

#: Valid ``Camera(projection=)`` values.
PROJECTIONS = ("parallel", "perspective")

#: Largest image side in pixels (the native core's limit).
MAX_IMAGE_SIDE = 16384
#: Largest image in pixels (a float RGBA frame of this size takes 1 GiB).
MAX_IMAGE_PIXELS = 1 << 26

#: ``Camera.standard(name)`` names and their (azimuth, elevation).
STANDARD_VIEWS: dict[str, tuple[float, float]] = {
    "anterior": (0.0, 0.0),
    "posterior": (180.0, 0.0),
    "left": (90.0, 0.0),
    "right": (-90.0, 0.0),
    "superior": (0.0, 90.0),
    "inferior": (0.0, -90.0),
}


def validate_size(size: Any) -> tuple[int, int]:
    """Check an image size ``(width, height)`` and return it as two ints.

    Raises
    ------
    ParameterError
        Unless both are integers in ``1..MAX_IMAGE_SIDE`` and the image has at most
        ``MAX_IMAGE_PIXELS`` pixels.
    """
    try:
        w, h = size
    except (TypeError, ValueError):
        raise ParameterError(f"size must be (width, height), got {size!r}") from None
    for v in (w, h):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise ParameterError(f"size must be two integers (width, height), got {size!r}")
    w, h = int(w), int(h)
    if not (1 <= w <= MAX_IMAGE_SIDE and 1 <= h <= MAX_IMAGE_SIDE):
        raise ParameterError(
            f"size must be within 1..{MAX_IMAGE_SIDE} pixels per side, got {w}x{h}"
        )
    if w * h > MAX_IMAGE_PIXELS:
        raise ParameterError(
            f"size {w}x{h} has {w * h} pixels; at most {MAX_IMAGE_PIXELS} are allowed"
        )
    return w, h


def _wrap_degrees(a: float) -> float:
    """Angle in (-180, 180]."""
    r = math.fmod(a, 360.0)
    if r <= -180.0:
        r += 360.0
    elif r > 180.0:
        r -= 360.0
    return r


@dataclasses.dataclass(frozen=True)
class ViewSpec:
    """A camera as the native core sees it (``native/include/shearcast/view.hpp``).

    Attributes
    ----------
    projection : {"parallel", "perspective"}
    index_to_eye : numpy.ndarray, float64 (4, 4)
        Voxel index ``(i, j, k, 1)`` -> eye space (mm).
    pixel_size : float
        Parallel projection: mm per pixel.
    focal : float
        Perspective projection: distance of the image plane from the eye, in pixels.
    width, height : int
        Image size in pixels.
    """

    projection: str
    index_to_eye: np.ndarray
    pixel_size: float
    focal: float
    width: int
    height: int

    def pixel_rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Ray origins and unit directions in eye space, each ``(height, width, 3)``.

        Parallel: origins on the eye plane z = 0, directions +z. Perspective: origins at the
        eye (the origin), directions through the pixel centres.
        """
        w, h = self.width, self.height
        px = np.arange(w, dtype=np.float64) + 0.5 - w / 2.0
        py = np.arange(h, dtype=np.float64) + 0.5 - h / 2.0
        gx, gy = np.meshgrid(px, py)
        origins = np.zeros((h, w, 3))
        if self.projection == "parallel":
            origins[..., 0] = gx * self.pixel_size
            origins[..., 1] = gy * self.pixel_size
            dirs = np.zeros((h, w, 3))
            dirs[..., 2] = 1.0
        else:
            dirs = np.stack([gx, gy, np.full_like(gx, self.focal)], axis=-1)
            dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
        return origins, dirs

    def to_native(self) -> Any:
        """The ``shearcast._native.ViewSpec`` with these fields.

        Built once per instance when ``index_to_eye`` is read-only (as :meth:`Camera.view_spec`
        makes it), so repeated frames of one view do not rebuild it; a writable matrix could
        change after the call, so then it is built every time.
        """
        cached = self.__dict__.get("_native")
        if cached is not None:
            return cached
        from shearcast import _native

        rows = self.__dict__.get("_rows")
        if rows is not None:
            # Made by Camera.view_spec: the read-only matrix's rows as floats, passed as such.
            v = _native.ViewSpec.from_rows(
                self.projection,
                rows,
                float(self.pixel_size),
                float(self.focal),
                int(self.width),
                int(self.height),
            )
            self.__dict__["_native"] = v
            return v
        v = _native.ViewSpec(
            projection=self.projection,
            index_to_eye=np.ascontiguousarray(self.index_to_eye, dtype=np.float64),
            pixel_size=float(self.pixel_size),
            focal=float(self.focal),
            width=int(self.width),
            height=int(self.height),
        )
        if isinstance(self.index_to_eye, np.ndarray) and not self.index_to_eye.flags.writeable:
            self.__dict__["_native"] = v  # frozen dataclass: bypass __setattr__
        return v


@dataclasses.dataclass(frozen=True)
class Camera:
    """An orbit camera around the volume's centre.

    Parameters
    ----------
    azimuth : float, optional
        Degrees about the patient's superior axis; 0 anterior, 90 the patient's left,
        180 posterior, -90 the patient's right.
    elevation : float, optional
        Degrees towards superior, in [-90, 90]; 90 looks down on the head.
    roll : float, optional
        Degrees; turns the picture counter-clockwise on the image.
    zoom : float, optional
        1 fits the volume's bounding sphere into the shorter image side; 2 shows it twice as
        large. Perspective zoom narrows the field of view (the eye does not move).
    pan : (float, float), optional
        Moves the picture right and down by these fractions of the shorter image side.
    projection : {"parallel", "perspective"}, optional
    fov : float, optional
        Perspective field of view across the shorter image side at zoom 1, degrees in
        (0, 170]. The eye sits where the bounding sphere exactly fills it.

    Raises
    ------
    ParameterError
        For non-finite numbers, zoom <= 0, elevation outside [-90, 90], a fov outside
        (0, 170] or an unknown projection.

    Examples
    --------
    >>> from shearcast import Camera
    >>> Camera.standard("left").view_direction.round(6).tolist()
    [-1.0, 0.0, 0.0]
    """

    azimuth: float = 0.0
    elevation: float = 0.0
    roll: float = 0.0
    zoom: float = 1.0
    pan: tuple[float, float] = (0.0, 0.0)
    projection: Literal["parallel", "perspective"] = "parallel"
    fov: float = 30.0

    def __post_init__(self) -> None:
        for name in ("azimuth", "elevation", "roll", "zoom", "fov"):
            object.__setattr__(self, name, _num(getattr(self, name), name))
        if not -90.0 <= self.elevation <= 90.0:
            raise ParameterError(f"elevation must be in [-90, 90] degrees, got {self.elevation!r}")
        if self.zoom <= 0.0:
            raise ParameterError(f"zoom must be positive, got {self.zoom!r}")
        if not 0.0 < self.fov <= 170.0:
            raise ParameterError(f"fov must be in (0, 170] degrees, got {self.fov!r}")
        try:
            px, py = self.pan
        except (TypeError, ValueError):
            raise ParameterError(f"pan must be two numbers, got {self.pan!r}") from None
        object.__setattr__(self, "pan", (_num(px, "pan"), _num(py, "pan")))
        if self.projection not in PROJECTIONS:
            raise ParameterError(
                f"projection must be one of {', '.join(PROJECTIONS)}; got {self.projection!r}"
            )

    # -- named views and moves -----------------------------------------------------------

    @classmethod
    def standard(cls, name: str, **options: Any) -> Camera:
        """A standard view: ``anterior``, ``posterior``, ``left``, ``right``, ``superior`` or
        ``inferior`` (the side of the patient the camera looks at). ``options`` are the
        other :class:`Camera` fields."""
        try:
            az, el = STANDARD_VIEWS[name]
        except (KeyError, TypeError):
            raise ParameterError(
                f"unknown standard view {name!r}; valid views are " + ", ".join(STANDARD_VIEWS)
            ) from None
        return cls(azimuth=az, elevation=el, **options)

    def orbit(self, d_azimuth: float = 0.0, d_elevation: float = 0.0) -> Camera:
        """The camera turned by ``d_azimuth`` degrees (wrapped to (-180, 180]) and raised by
        ``d_elevation`` degrees (clamped to [-90, 90])."""
        az = _wrap_degrees(self.azimuth + _num(d_azimuth, "d_azimuth"))
        el = min(90.0, max(-90.0, self.elevation + _num(d_elevation, "d_elevation")))
        return dataclasses.replace(self, azimuth=az, elevation=el)

    def zoomed(self, factor: float) -> Camera:
        """The camera with its zoom multiplied by ``factor`` (> 0)."""
        return dataclasses.replace(self, zoom=self.zoom * _num(factor, "factor"))

    def panned(self, dx: float, dy: float) -> Camera:
        """The camera with the picture moved by ``(dx, dy)`` more fractions of the shorter side."""
        return dataclasses.replace(
            self, pan=(self.pan[0] + _num(dx, "dx"), self.pan[1] + _num(dy, "dy"))
        )

    # -- geometry ------------------------------------------------------------------------

    @functools.cached_property
    def _rotation_rows(self) -> tuple[tuple[float, float, float], ...]:
        """:attr:`rotation` as three row tuples, computed once per camera (plain floats: a
        frame needs it several times and numpy's small-array calls cost more than the math)."""
        az, el, roll = (math.radians(a) for a in (self.azimuth, self.elevation, self.roll))
        ca, sa, ce, se = math.cos(az), math.sin(az), math.cos(el), math.sin(el)
        # Unit vector from the centre towards the camera, and the image's up (its derivative
        # with respect to elevation, so it stays defined looking straight down or up).
        to_eye = (sa * ce, -ca * ce, se)
        up = (-sa * se, ca * se, ce)
        z = (-to_eye[0], -to_eye[1], -to_eye[2])
        y = (-up[0], -up[1], -up[2])
        x = (y[1] * z[2] - y[2] * z[1], y[2] * z[0] - y[0] * z[2], y[0] * z[1] - y[1] * z[0])
        # Counter-clockwise roll of the picture as seen on the screen (rows run down):
        # rows (cr x + sr y, -sr x + cr y, z).
        cr, sr = math.cos(roll), math.sin(roll)
        r0 = (cr * x[0] + sr * y[0], cr * x[1] + sr * y[1], cr * x[2] + sr * y[2])
        r1 = (-sr * x[0] + cr * y[0], -sr * x[1] + cr * y[1], -sr * x[2] + cr * y[2])
        return (r0, r1, z)

    @property
    def rotation(self) -> np.ndarray:
        """3x3 matrix whose rows are the eye axes (image right, image down, into the scene)
        in LPS, roll included."""
        return np.array(self._rotation_rows)

    @property
    def view_direction(self) -> np.ndarray:
        """Unit vector in LPS along which the camera looks (into the scene)."""
        return np.array(self._rotation_rows[2])

    @property
    def up(self) -> np.ndarray:
        """Unit vector in LPS that points up the image."""
        return -np.array(self._rotation_rows[1])

    @property
    def right(self) -> np.ndarray:
        """Unit vector in LPS that points to the image's right."""
        return np.array(self._rotation_rows[0])

    @staticmethod
    def bounding_sphere(volume: Volume) -> tuple[np.ndarray, float]:
        """Centre (LPS) and radius (mm) of the sphere through the farthest corner of the box
        the renderers draw.

        That box (``docs/architecture.md``, "Volume box") lies between the voxel centres,
        ``[0, n - 1]`` in index space, except along an axis of one voxel, which is a slab
        ``[-0.5, 0.5]`` one voxel thick: a single slice of spacing ``(3, 1, 1)`` mm has
        radius ``0.5 * sqrt(3**2 + 1 + 1)`` mm, so zoom 1 shows all of it.
        """
        corners = volume.index_to_world(volume.render_box_corners)
        centre = corners.mean(axis=0)
        radius = float(np.max(np.linalg.norm(corners - centre, axis=1)))
        return np.asarray(centre), radius

    def distance(self, volume: Volume) -> float:
        """Eye-to-centre distance in mm: the bounding sphere fills ``fov`` exactly."""
        _, radius = self.bounding_sphere(volume)
        return radius / math.sin(math.radians(self.fov) / 2.0)

    def view_matrix(self, volume: Volume) -> np.ndarray:
        """The 4x4 world (LPS mm) -> eye (mm) matrix for this volume.

        The volume's centre maps to eye ``(sx, sy, D)`` with ``D`` = :meth:`distance` and
        ``(sx, sy)`` the pan offset: ``pan * 2 * R / zoom`` for parallel projection and
        ``pan * 2 * D * tan(fov / 2) / zoom`` for perspective, which both move the centre by
        ``pan`` times the shorter image side in pixels.
        """
        return self._view_matrix(VolumeFrame.of(volume))

    def _view_rows(self, frame: VolumeFrame) -> list[tuple[float, float, float, float]]:
        """The first three rows of :meth:`view_matrix` for ``frame`` (plain floats)."""
        centre, radius = frame.centre, frame.radius
        d = radius / math.sin(math.radians(self.fov) / 2.0)
        if self.projection == "parallel":
            half_extent = radius / self.zoom
        else:
            half_extent = d * math.tan(math.radians(self.fov) / 2.0) / self.zoom
        shift = (2.0 * half_extent * self.pan[0], 2.0 * half_extent * self.pan[1], d)
        return [
            (*r, shift[n] - (r[0] * centre[0] + r[1] * centre[1] + r[2] * centre[2]))
            for n, r in enumerate(self._rotation_rows)
        ]

    def _view_matrix(self, frame: VolumeFrame) -> np.ndarray:
        return np.array([*self._view_rows(frame), (0.0, 0.0, 0.0, 1.0)])

    def _index_to_eye_rows(self, frame: VolumeFrame) -> tuple[float, ...]:
        """The first three rows of ``view_matrix @ affine``, 12 floats in row order.

        Plain floats rather than numpy: computed every frame, where numpy's small-array calls
        (a matrix product and its dispatch) cost tens of microseconds with the caches a frame
        leaves behind, and the arithmetic a few hundred nanoseconds.
        """
        a0, a1, a2 = frame.rows
        out: list[float] = []
        for v0, v1, v2, t in self._view_rows(frame):
            out += (
                v0 * a0[0] + v1 * a1[0] + v2 * a2[0],
                v0 * a0[1] + v1 * a1[1] + v2 * a2[1],
                v0 * a0[2] + v1 * a1[2] + v2 * a2[2],
                v0 * a0[3] + v1 * a1[3] + v2 * a2[3] + t,
            )
        return tuple(out)

    def eye_position(self, volume: Volume) -> np.ndarray:
        """LPS position of the eye (the perspective centre of projection)."""
        inv = np.linalg.inv(self.view_matrix(volume))
        return np.asarray(inv[:3, 3])

    def view_spec(self, volume: Volume, size: Sequence[int]) -> ViewSpec:
        """What the native core needs for this camera, volume and image ``size`` (w, h).

        ``index_to_eye`` is :meth:`view_matrix` times the volume's affine; ``pixel_size``
        (parallel) is ``2 R / (zoom * min(w, h))`` and ``focal`` (perspective) is
        ``zoom * min(w, h) / (2 tan(fov / 2))`` pixels.
        """
        w, h = validate_size(size)
        return self._view_spec(VolumeFrame.of(volume), w, h)

    def _view_spec(self, frame: VolumeFrame, w: int, h: int) -> ViewSpec:
        """:meth:`view_spec` for a validated size and the volume's precomputed frame."""
        short = min(w, h)
        pixel_size = 2.0 * frame.radius / (self.zoom * short)
        focal = self.zoom * short / (2.0 * math.tan(math.radians(self.fov) / 2.0))
        rows = self._index_to_eye_rows(frame)
        index_to_eye = np.array((rows[0:4], rows[4:8], rows[8:12], (0.0, 0.0, 0.0, 1.0)))
        index_to_eye.flags.writeable = False
        spec = ViewSpec(
            projection=self.projection,
            index_to_eye=index_to_eye,
            pixel_size=pixel_size,
            focal=focal,
            width=w,
            height=h,
        )
        spec.__dict__["_rows"] = rows  # the same matrix for to_native (frozen: no __setattr__)
        return spec


@dataclasses.dataclass(frozen=True, eq=False)
class VolumeFrame:
    """What a camera needs of a volume: its affine and bounding sphere, computed once.

    :class:`~shearcast.Renderer` keeps one per volume, so a frame does not recompute the
    corners of the box; :meth:`Camera.view_spec` builds one per call.
    """

    affine: np.ndarray
    centre: tuple[float, float, float]
    radius: float
    #: The affine's first three rows as plain floats (the per-frame product's operand).
    rows: tuple[tuple[float, ...], ...]

    @classmethod
    def of(cls, volume: Volume) -> VolumeFrame:
        centre, radius = Camera.bounding_sphere(volume)
        affine = np.array(volume.affine, dtype=np.float64)
        affine.flags.writeable = False
        rows = tuple(tuple(float(x) for x in affine[r]) for r in range(3))
        return cls(affine, (float(centre[0]), float(centre[1]), float(centre[2])), radius, rows)
