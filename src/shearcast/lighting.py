# SPDX-License-Identifier: BSD-3-Clause
"""Phong lighting coefficients and the light's direction.

The shading model is the core's (``native/include/shearcast/shading.hpp``; Phong 1975,
Levoy 1988 §3), two-sided because medical volumes have no outward normals::

    c = rgb * (ambient + diffuse * |n.l|) + specular * |n.h| ** shininess

with ``n`` the unit gradient in patient space, ``l`` the unit vector towards the light and
``h`` the half vector between ``l`` and the vector towards the viewer. Where the gradient
vanishes a sample gets ``rgb * (ambient + diffuse)`` and no highlight.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from shearcast.errors import ParameterError

if TYPE_CHECKING:
    from shearcast.camera import Camera

__all__ = ["Lighting"]


@dataclasses.dataclass(frozen=True)
class Lighting:
    """Phong lighting for shaded rendering.

    Parameters
    ----------
    ambient, diffuse, specular : float, optional
        Coefficients, finite and >= 0 (0.2, 0.7, 0.3).
    shininess : float, optional
        Specular exponent, finite and >= 0 (20).
    light : "headlight" or (x, y, z), optional
        ``"headlight"`` (the default) puts the light at the camera, shining along the view
        direction. A vector is the direction *towards* the light in patient LPS
        coordinates, e.g. ``(0, 0, 1)`` for a light above the head.

    Raises
    ------
    ParameterError
        For negative or non-finite coefficients, a zero or non-finite light vector, or a
        light string other than ``"headlight"``.
    """

    ambient: float = 0.2
    diffuse: float = 0.7
    specular: float = 0.3
    shininess: float = 20.0
    light: str | tuple[float, float, float] = "headlight"

    def __post_init__(self) -> None:
        for name in ("ambient", "diffuse", "specular", "shininess"):
            value = getattr(self, name)
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise ParameterError(f"{name} must be a number, got {value!r}") from None
            if not math.isfinite(v) or v < 0.0:
                raise ParameterError(f"{name} must be finite and >= 0, got {v!r}")
            object.__setattr__(self, name, v)
        light = self.light
        if isinstance(light, str):
            if light != "headlight":
                raise ParameterError(
                    f"light must be 'headlight' or an (x, y, z) direction, got {light!r}"
                )
            return
        try:
            vec = tuple(float(c) for c in light)
        except (TypeError, ValueError):
            raise ParameterError(
                f"light must be 'headlight' or an (x, y, z) direction, got {light!r}"
            ) from None
        if len(vec) != 3 or not all(math.isfinite(c) for c in vec) or math.hypot(*vec) < 1e-12:
            raise ParameterError(
                f"light direction must be three finite numbers, not all zero; got {light!r}"
            )
        object.__setattr__(self, "light", (vec[0], vec[1], vec[2]))

    def directions(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        """Unit vectors ``(to_light, to_viewer)`` in LPS for ``camera``.

        The viewer direction is the reverse of the camera's view direction (exact for
        parallel projection; the usual distant-viewer approximation for perspective).
        """
        to_viewer = -camera.view_direction
        if isinstance(self.light, str):
            to_light = to_viewer.copy()
        else:
            v = np.asarray(self.light, dtype=np.float64)
            to_light = v / np.linalg.norm(v)
        return to_light, to_viewer

    def _direction_tuples(
        self, camera: Camera
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """:meth:`directions` as plain float tuples, without numpy (computed every frame)."""
        z = camera._rotation_rows[2]
        to_viewer = (-z[0], -z[1], -z[2])
        if isinstance(self.light, str):
            return to_viewer, to_viewer
        x, y, w = self.light
        n = math.sqrt(x * x + y * y + w * w)
        return (x / n, y / n, w / n), to_viewer

    def to_native(self, camera: Camera, *, enabled: bool = True) -> Any:
        """The ``shearcast._native.Lighting`` for ``camera``."""
        to_light, to_viewer = self.directions(camera)
        return self._native_for(bool(enabled), _triple(to_light), _triple(to_viewer))

    def _native_for(
        self,
        enabled: bool,
        to_light: tuple[float, float, float],
        to_viewer: tuple[float, float, float],
    ) -> Any:
        """The ``shearcast._native.Lighting`` with these coefficients and directions (LPS unit
        vectors), built in one call."""
        from shearcast import _native

        return _native.Lighting(
            enabled=enabled,
            ambient=self.ambient,
            diffuse=self.diffuse,
            specular=self.specular,
            shininess=self.shininess,
            to_light=to_light,
            to_viewer=to_viewer,
        )


def _triple(v: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))
