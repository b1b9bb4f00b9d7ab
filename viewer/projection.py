# SPDX-License-Identifier: BSD-3-Clause
"""Where a patient-space point lands in a rendered frame (Qt-free).

Uses the camera's own view (:meth:`shearcast.camera.Camera.view_spec`), with the pixel
conventions of ``docs/architecture.md`` ("View"): pixel ``(px, py)`` has its centre at eye
coordinates ``((px + 0.5 - w/2) * pixel_size, (py + 0.5 - h/2) * pixel_size)`` for parallel
projection and on the ray through ``(px + 0.5 - w/2, py + 0.5 - h/2, focal)`` for
perspective.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from shearcast.camera import Camera
from shearcast.volume import Volume

__all__ = ["world_to_pixel"]


def world_to_pixel(
    camera: Camera, volume: Volume, size: tuple[int, int], world: npt.ArrayLike
) -> tuple[float, float] | None:
    """Continuous pixel ``(x, y)`` of LPS point ``world`` (``None`` if behind the eye)."""
    w, h = size
    view = camera.view_spec(volume, (w, h))
    eye = camera.view_matrix(volume) @ np.append(np.asarray(world, dtype=np.float64), 1.0)
    x, y, z = (float(eye[0]), float(eye[1]), float(eye[2]))
    if view.projection == "parallel":
        return (x / view.pixel_size + w / 2.0, y / view.pixel_size + h / 2.0)
    if z <= 1e-9:
        return None
    return (x / z * view.focal + w / 2.0, y / z * view.focal + h / 2.0)
