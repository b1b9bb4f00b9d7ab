# SPDX-License-Identifier: BSD-3-Clause
"""The volume model: a 3D array plus its place in patient space.

Conventions (see ``docs/conventions.md``):

* ``array`` is indexed ``[k, j, i]`` = ``(z, y, x)``: ``i`` is the column (fastest varying),
  ``j`` the row and ``k`` the slice.
* ``affine`` is a 4x4 matrix mapping the homogeneous voxel index ``(i, j, k, 1)`` to patient
  coordinates in millimetres, in the DICOM patient coordinate system (LPS: +x towards the
  patient's left, +y posterior, +z superior; DICOM PS3.3 C.7.6.2.1.1).
* ``spacing`` is ``(dz, dy, dx)`` in mm, in the same order as the array axes. It is the
  length of the affine's ``k``, ``j`` and ``i`` columns.
* ``direction`` is 3x3; its columns are the unit vectors of ``i``, ``j`` and ``k`` in LPS. For
  an uncorrected gantry-tilted stack the ``k`` column is not orthogonal to the others.
* ``origin`` is the LPS position of the centre of voxel ``(0, 0, 0)``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt

from shearcast.errors import VolumeError

__all__ = ["Volume"]

_SUPPORTED_KINDS = ("i", "u", "f")


def _freeze_meta(meta: Mapping[str, Any] | None) -> Mapping[str, Any]:
    return MappingProxyType(dict(meta or {}))


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class Volume:
    """A scalar volume with its geometry in patient space.

    Parameters
    ----------
    array : numpy.ndarray
        3D array indexed ``(z, y, x)``. Integer or floating point; CT in Hounsfield units.
        The volume keeps a read-only view of it.
    affine : array_like, shape (4, 4)
        Maps homogeneous voxel indices ``(i, j, k, 1)`` to patient LPS millimetres.
    modality : str, optional
        DICOM Modality (0008,0060), e.g. ``"CT"`` or ``"MR"``; ``"OT"`` when unknown.
    meta : mapping, optional
        Free-form provenance: series UID, description, window presets, what the loader did.

    Raises
    ------
    VolumeError
        If the array is not 3D and numeric, is empty, or the affine is not a finite,
        invertible affine transform.

    Examples
    --------
    >>> import numpy as np
    >>> from shearcast import Volume
    >>> v = Volume.from_array(np.zeros((10, 20, 30), np.int16), spacing=(2.0, 0.5, 0.5))
    >>> v.shape, v.spacing
    ((10, 20, 30), (2.0, 0.5, 0.5))
    """

    array: np.ndarray
    affine: np.ndarray
    modality: str = "OT"
    meta: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        array = self.array
        if not isinstance(array, np.ndarray):
            raise VolumeError(f"array must be a numpy.ndarray, got {type(array).__name__}")
        if array.ndim != 3:
            raise VolumeError(f"array must be 3D (z, y, x), got shape {array.shape}")
        if array.size == 0:
            raise VolumeError(f"array must not be empty, got shape {array.shape}")
        if array.dtype.kind not in _SUPPORTED_KINDS or array.dtype.itemsize > 8:
            raise VolumeError(f"array dtype must be an integer or float type, got {array.dtype}")
        view = array.view()
        view.flags.writeable = False
        try:
            affine = np.array(self.affine, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise VolumeError(f"affine must be a 4x4 numeric matrix: {exc}") from None
        if affine.shape != (4, 4):
            raise VolumeError(f"affine must have shape (4, 4), got {affine.shape}")
        if not np.all(np.isfinite(affine)):
            raise VolumeError("affine must be finite, got NaN or infinity")
        if not np.allclose(affine[3], (0.0, 0.0, 0.0, 1.0)):
            raise VolumeError(f"affine's last row must be (0, 0, 0, 1), got {affine[3].tolist()}")
        linear = affine[:3, :3]
        scale = float(np.max(np.abs(linear)))
        if scale == 0.0 or abs(np.linalg.det(linear)) <= 1e-12 * scale**3:
            raise VolumeError("affine must be invertible (voxel spacing must be non-zero)")
        affine.flags.writeable = False
        object.__setattr__(self, "array", view)
        object.__setattr__(self, "affine", affine)
        object.__setattr__(self, "modality", str(self.modality or "OT"))
        object.__setattr__(self, "meta", _freeze_meta(self.meta))

    # -- construction ------------------------------------------------------------------

    @classmethod
    def from_array(
        cls,
        array: npt.ArrayLike,
        *,
        spacing: Sequence[float] = (1.0, 1.0, 1.0),
        origin: Sequence[float] = (0.0, 0.0, 0.0),
        direction: npt.ArrayLike | None = None,
        modality: str = "OT",
        meta: Mapping[str, Any] | None = None,
    ) -> Volume:
        """Build a volume from an array and its spacing, origin and direction.

        Parameters
        ----------
        array : array_like
            3D array indexed ``(z, y, x)``.
        spacing : sequence of 3 floats, optional
            ``(dz, dy, dx)`` in millimetres; each must be finite and positive.
        origin : sequence of 3 floats, optional
            LPS position ``(x, y, z)`` in mm of the centre of voxel ``(0, 0, 0)``.
        direction : array_like, shape (3, 3), optional
            Columns are the unit vectors of the ``i``, ``j`` and ``k`` axes in LPS.
            Identity (axial, i -> patient left, j -> posterior, k -> superior) by default.
        modality, meta
            As for :class:`Volume`.

        Returns
        -------
        Volume
        """
        arr = np.asarray(array)
        sp: npt.NDArray[np.float64] = np.asarray(spacing, dtype=np.float64)
        if sp.shape != (3,) or not np.all(np.isfinite(sp)) or float(sp.min()) <= 0.0:
            raise VolumeError(
                f"spacing must be three finite positive numbers (dz, dy, dx), got {spacing!r}"
            )
        org = np.asarray(origin, dtype=np.float64)
        if org.shape != (3,) or not np.all(np.isfinite(org)):
            raise VolumeError(f"origin must be three finite numbers (x, y, z), got {origin!r}")
        if direction is None:
            dirm = np.eye(3)
        else:
            dirm = np.asarray(direction, dtype=np.float64)
            if dirm.shape != (3, 3) or not np.all(np.isfinite(dirm)):
                raise VolumeError(f"direction must be a finite 3x3 matrix, got {direction!r}")
            norms = np.linalg.norm(dirm, axis=0)
            if np.any(norms < 1e-9):
                raise VolumeError("direction columns must be non-zero vectors")
            dirm = dirm / norms
        affine = np.eye(4)
        # Column c of the linear part is direction[:, c] * spacing of that axis; spacing is
        # (dz, dy, dx) while columns are (i, j, k) = (x, y, z), hence the reversal.
        affine[:3, :3] = dirm * sp[::-1]
        affine[:3, 3] = org
        return cls(array=arr, affine=affine, modality=modality, meta=meta or {})

    def with_array(self, array: npt.ArrayLike, **meta_updates: Any) -> Volume:
        """Return a volume with the same geometry and a new array of the same shape."""
        arr = np.asarray(array)
        if arr.shape != self.shape:
            raise VolumeError(f"new array shape {arr.shape} differs from the volume's {self.shape}")
        meta = dict(self.meta)
        meta.update(meta_updates)
        return Volume(array=arr, affine=self.affine, modality=self.modality, meta=meta)

    # -- geometry ----------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int, int]:
        """Array shape ``(nz, ny, nx)``."""
        nz, ny, nx = self.array.shape
        return (int(nz), int(ny), int(nx))

    @property
    def dtype(self) -> np.dtype[Any]:
        """The array's dtype."""
        return self.array.dtype

    @property
    def spacing(self) -> tuple[float, float, float]:
        """Voxel spacing ``(dz, dy, dx)`` in mm: the lengths of the affine's k, j, i columns."""
        norms = np.linalg.norm(self.affine[:3, :3], axis=0)
        return (float(norms[2]), float(norms[1]), float(norms[0]))

    @property
    def origin(self) -> tuple[float, float, float]:
        """LPS position ``(x, y, z)`` in mm of the centre of voxel ``(0, 0, 0)``."""
        o = self.affine[:3, 3]
        return (float(o[0]), float(o[1]), float(o[2]))

    @property
    def direction(self) -> np.ndarray:
        """3x3 matrix whose columns are the unit vectors of ``i``, ``j``, ``k`` in LPS."""
        linear = self.affine[:3, :3]
        return np.asarray(linear / np.linalg.norm(linear, axis=0))

    @property
    def is_sheared(self) -> bool:
        """True when the voxel axes are not orthogonal (e.g. an uncorrected gantry tilt)."""
        d = self.direction
        gram = d.T @ d
        return bool(np.max(np.abs(gram - np.eye(3))) > 1e-4)

    def index_to_world(self, ijk: npt.ArrayLike) -> np.ndarray:
        """Map voxel indices ``(..., 3)`` ordered ``(i, j, k)`` to LPS mm ``(..., 3)``."""
        p = np.asarray(ijk, dtype=np.float64)
        return np.asarray(p @ self.affine[:3, :3].T + self.affine[:3, 3])

    def world_to_index(self, xyz: npt.ArrayLike) -> np.ndarray:
        """Map LPS mm ``(..., 3)`` to continuous voxel indices ``(i, j, k)``."""
        p = np.asarray(xyz, dtype=np.float64)
        inv = np.linalg.inv(self.affine)
        return np.asarray(p @ inv[:3, :3].T + inv[:3, 3])

    @property
    def corners(self) -> np.ndarray:
        """The 8 LPS corners ``(8, 3)`` of the box spanned by the voxel centres."""
        nz, ny, nx = self.shape
        idx = np.array(
            [[i, j, k] for k in (0, nz - 1) for j in (0, ny - 1) for i in (0, nx - 1)], float
        )
        return self.index_to_world(idx)

    @property
    def render_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Lowest and highest voxel index ``(i, j, k)`` of the box the renderers draw.

        The box between voxel centres, ``[0, n - 1]`` per axis; an axis of one voxel would
        have no thickness, so there it is a slab ``[-0.5, 0.5]`` one voxel thick
        (``docs/architecture.md``, "Volume box").
        """
        n = np.array(self.shape[::-1], dtype=np.float64)  # (nx, ny, nz): axes i, j, k
        return np.where(n > 1, 0.0, -0.5), np.where(n > 1, n - 1.0, 0.5)

    @property
    def render_box_corners(self) -> np.ndarray:
        """The 8 corners ``(8, 3)`` of :attr:`render_box` in voxel index ``(i, j, k)``."""
        lower, upper = self.render_box
        unit = np.array([[i, j, k] for k in (0, 1) for j in (0, 1) for i in (0, 1)], float)
        return np.asarray(lower + unit * (upper - lower))

    @property
    def center(self) -> np.ndarray:
        """LPS position of the volume's centre (mean of the corners)."""
        return np.asarray(self.corners.mean(axis=0))

    @property
    def nbytes(self) -> int:
        """Size of the array in bytes."""
        return int(self.array.nbytes)

    def __repr__(self) -> str:
        dz, dy, dx = self.spacing
        desc = self.meta.get("description") or ""
        origin = ", ".join(f"{v:.4g}" for v in self.origin)
        return (
            f"Volume(shape={self.shape}, dtype={self.dtype}, modality={self.modality!r}, "
            f"spacing=({dz:.4g}, {dy:.4g}, {dx:.4g}) mm, origin=({origin})"
            + (f", description={desc!r}" if desc else "")
            + ")"
        )
