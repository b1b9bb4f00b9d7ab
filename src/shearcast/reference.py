# SPDX-License-Identifier: BSD-3-Clause
"""A brute-force reference renderer in numpy: simple, slow, obviously correct.

The tests use it as an oracle for the native renderers (VolPack kept one for the same
reason). It shares nothing with the native code but the camera geometry
(:meth:`Camera.view_spec`) and the model, which it re-implements from the documents:

* rays from ``ViewSpec`` pixel centres (``docs/architecture.md``, "View"); samples on the
  lattice ``t = m * step`` mm measured from the eye plane (parallel) or the eye
  (perspective), inside the box between voxel centres (``[-0.5, 0.5]`` along an axis of
  one voxel, so a single slice is a slab one voxel thick) and the crop box / clip planes
  (``native/include/shearcast/raycast.hpp``);
* trilinear interpolation of the **original values** (not the quantized codes), classified
  with ``numpy.interp`` on the transfer function's control points (not the tables);
* opacity correction ``1 - (1 - alpha) ** (step / reference)``; gradient opacity multiplies
  the corrected alpha;
* gradients by ``numpy.gradient`` in index space (central differences, one-sided at the
  borders) mapped to patient space with the inverse transpose of the affine, interpolated
  trilinearly; two-sided Phong (``native/include/shearcast/shading.hpp``);
* modes as in ``raycast.hpp``: composite (front-to-back, early termination at
  ``max_ray_opacity``), mip/minip/average (the extremum or mean of the interpolated value,
  classified with the uncorrected function, unshaded), isosurface (first sample at or above
  the threshold, refined linearly from the previous one, coloured by the function at the
  threshold, shaded, alpha 1).

Every ray is marched with plain numpy over all pixels at once, one lattice step at a time.
Keep images small (64..128 pixels a side).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from shearcast._validate import finite
from shearcast.camera import Camera, ViewSpec, validate_size
from shearcast.errors import ParameterError
from shearcast.lighting import Lighting
from shearcast.transfer import TransferFunction
from shearcast.volume import Volume

if TYPE_CHECKING:
    from shearcast.render import Classification, FrameParams, PreparedVolume

__all__ = ["ReferenceBackend", "render_reference"]

_MODES = ("composite", "mip", "minip", "average", "isosurface")
_SLACK = 1e-6  # voxels: samples this close outside the box still count (as in the core)


def _trilinear(field: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Sample ``field`` (nz, ny, nx[, c]) at index positions ``idx`` (n, 3) = (i, j, k)."""
    shape = field.shape[:3]
    out_base: list[np.ndarray] = []
    out_frac: list[np.ndarray] = []
    # Axis a of idx is i, j, k; the array axes are k, j, i.
    for a, n in zip((0, 1, 2), (shape[2], shape[1], shape[0]), strict=True):
        x = np.clip(idx[:, a], 0.0, n - 1.0)
        b = np.minimum(np.floor(x).astype(np.int64), max(n - 2, 0))
        out_base.append(b)
        out_frac.append(x - b if n > 1 else np.zeros_like(x))
    bi, bj, bk = out_base
    fi, fj, fk = out_frac
    si = 1 if shape[2] > 1 else 0
    sj = 1 if shape[1] > 1 else 0
    sk = 1 if shape[0] > 1 else 0
    result = np.zeros((idx.shape[0], *field.shape[3:]))
    for dk, wk in ((0, 1.0 - fk), (sk, fk)):
        for dj, wj in ((0, 1.0 - fj), (sj, fj)):
            for di, wi in ((0, 1.0 - fi), (si, fi)):
                w = wk * wj * wi
                vals = field[bk + dk, bj + dj, bi + di]
                result += vals * (w if field.ndim == 3 else w[:, None])
    return result


def _gradient_field(values: np.ndarray, affine: np.ndarray) -> np.ndarray:
    """Patient-space gradient (nz, ny, nx, 3) = (gx, gy, gz) in value units per mm."""
    axes = [ax for ax in range(3) if values.shape[ax] > 1]
    d_index = np.zeros((*values.shape, 3))
    if axes:
        grads = np.gradient(values, axis=axes)
        if len(axes) == 1:
            grads = [grads]
        for ax, g in zip(axes, grads, strict=True):
            d_index[..., 2 - ax] = g  # array axis k, j, i -> component i, j, k
    inv_t = np.linalg.inv(affine[:3, :3]).T
    return np.asarray(d_index @ inv_t.T)


def _shade(
    rgb: np.ndarray, g: np.ndarray, lighting: Lighting, l_vec: np.ndarray, h_vec: np.ndarray
) -> np.ndarray:
    """Two-sided Phong of ``rgb`` (n, 3) with gradients ``g`` (n, 3)."""
    len2 = np.einsum("ij,ij->i", g, g)
    ok = len2 > 1e-12
    inv = np.where(ok, 1.0 / np.sqrt(np.where(ok, len2, 1.0)), 0.0)
    ndotl = np.abs(g @ l_vec) * inv
    ndoth = np.abs(g @ h_vec) * inv
    diffuse = np.where(ok, lighting.diffuse * ndotl, lighting.diffuse)
    spec = (
        np.where(ok, lighting.specular * ndoth**lighting.shininess, 0.0)
        if lighting.specular > 0
        else 0.0
    )
    k = lighting.ambient + diffuse
    return np.asarray(rgb * k[:, None] + np.asarray(spec)[..., None] * np.ones(3))


def render_reference(
    volume: Volume,
    transfer_function: TransferFunction,
    *,
    camera: Camera | None = None,
    size: Sequence[int] = (64, 64),
    mode: str = "composite",
    lighting: Lighting | None = None,
    shading: bool = True,
    step: float = 1.0,
    max_ray_opacity: float = 0.95,
    iso_value: float | None = None,
    crop: Sequence[float] | None = None,
    clip_plane: Any = None,
) -> np.ndarray:
    """Render like :func:`shearcast.render`, by brute force; premultiplied float64 RGBA.

    Parameters are those of :func:`shearcast.render` (no threads, background or speed
    options). The result is not composited over a background.

    Returns
    -------
    numpy.ndarray, float64, shape (height, width, 4)
    """
    cam = Camera() if camera is None else camera
    light = Lighting() if lighting is None else lighting
    if mode not in _MODES:
        raise ParameterError(f"mode must be one of {', '.join(_MODES)}; got {mode!r}")
    if mode == "isosurface" and iso_value is None:
        raise ParameterError("iso_value is required for mode='isosurface'")
    w, h = validate_size(size)
    view = cam.view_spec(volume, (w, h))
    values = np.asarray(volume.array, dtype=np.float64)
    if not np.all(np.isfinite(values)):
        raise ParameterError("the reference renderer needs finite values")
    ref = float(min(volume.spacing))
    step_mm = finite(step, "step") * ref
    tf = transfer_function
    planes = _world_planes(crop, clip_plane)
    to_light, to_viewer = light.directions(cam)
    h_vec = to_light + to_viewer
    h_vec = to_light if np.linalg.norm(h_vec) < 1e-12 else h_vec / np.linalg.norm(h_vec)
    need_gradients = (shading and mode in ("composite", "isosurface")) or (
        mode == "composite" and tf.gradient_opacity is not None
    )
    grad = _gradient_field(values, volume.affine) if need_gradients else None
    return _march(
        volume,
        values,
        grad,
        tf,
        view,
        mode,
        step_mm,
        ref,
        light,
        shading,
        to_light,
        h_vec,
        finite(max_ray_opacity, "max_ray_opacity"),
        None if iso_value is None else finite(iso_value, "iso_value"),
        planes,
    )


def _world_planes(crop: Sequence[float] | None, clip_plane: Any) -> np.ndarray:
    """Half-spaces ``n.x + d >= 0`` in LPS mm from a crop box and clip planes."""
    rows: list[list[float]] = []
    if crop is not None:
        box = [float(c) for c in crop]
        for axis in range(3):
            n = [0.0, 0.0, 0.0]
            n[axis] = 1.0
            rows.append([*n, -box[2 * axis]])
            n[axis] = -1.0
            rows.append([*n, box[2 * axis + 1]])
    if clip_plane is not None:
        arr = np.asarray(clip_plane, dtype=np.float64)
        rows.extend(arr.reshape(-1, 4).tolist())
    return np.asarray(rows, dtype=np.float64).reshape(-1, 4)


def _march(
    volume: Volume,
    values: np.ndarray,
    grad: np.ndarray | None,
    tf: TransferFunction,
    view: ViewSpec,
    mode: str,
    step_mm: float,
    ref: float,
    light: Lighting,
    shading: bool,
    to_light: np.ndarray,
    h_vec: np.ndarray,
    max_ray_opacity: float,
    iso_value: float | None,
    planes: np.ndarray,
) -> np.ndarray:
    h, w = view.height, view.width
    origins, dirs = view.pixel_rays()
    origins = origins.reshape(-1, 3)
    dirs = dirs.reshape(-1, 3)
    eye_to_index = np.linalg.inv(view.index_to_eye)
    eye_to_world = volume.affine @ eye_to_index
    n_rays = origins.shape[0]
    lower, upper = volume.render_box
    # Every sample lies within the box: the eye distance range of its corners.
    corners = volume.render_box_corners
    corners_eye = corners @ view.index_to_eye[:3, :3].T + view.index_to_eye[:3, 3]
    reach = float(np.max(np.linalg.norm(corners_eye, axis=1)))
    m_first = (
        0
        if view.projection == "perspective"
        else math.floor(float(corners_eye[:, 2].min()) / step_mm) - 1
    )
    m_last = math.ceil(reach / step_mm) + 1

    color = np.zeros((n_rays, 3))
    alpha = np.zeros(n_rays)
    active = np.ones(n_rays, dtype=bool)
    best = np.full(n_rays, -np.inf if mode == "mip" else np.inf)
    total = np.zeros(n_rays)
    count = np.zeros(n_rays, dtype=np.int64)
    prev_value = np.full(n_rays, np.nan)
    exponent = step_mm / ref

    for m in range(m_first, m_last + 1):
        live = np.flatnonzero(active)
        if live.size == 0:
            break
        t = m * step_mm
        eye = origins[live] + t * dirs[live]
        idx = eye @ eye_to_index[:3, :3].T + eye_to_index[:3, 3]
        inside = np.all((idx >= lower - _SLACK) & (idx <= upper + _SLACK), axis=1)
        if planes.size:
            world = eye @ eye_to_world[:3, :3].T + eye_to_world[:3, 3]
            inside &= np.all(world @ planes[:, :3].T + planes[:, 3] >= -1e-9, axis=1)
        if not inside.any():
            prev_value[live] = np.nan
            continue
        rays = live[inside]
        pos = idx[inside]
        v = _trilinear(values, pos)
        if mode == "composite":
            rgba = tf.evaluate(v)
            a = 1.0 - (1.0 - rgba[:, 3]) ** exponent
            g = _trilinear(grad, pos) if grad is not None else None
            if tf.gradient_opacity is not None and g is not None:
                a = a * tf.gradient_factor(np.linalg.norm(g, axis=1))
            rgb = rgba[:, :3]
            if shading and g is not None:
                rgb = _shade(rgb, g, light, to_light, h_vec)
            wgt = (1.0 - alpha[rays]) * np.where(a > 0.0, a, 0.0)
            color[rays] += wgt[:, None] * rgb
            alpha[rays] += wgt
            active[rays[alpha[rays] >= max_ray_opacity]] = False
        elif mode in ("mip", "minip"):
            best[rays] = np.maximum(best[rays], v) if mode == "mip" else np.minimum(best[rays], v)
        elif mode == "average":
            total[rays] += v
            count[rays] += 1
        else:  # isosurface
            assert iso_value is not None
            hit = v >= iso_value
            if hit.any():
                hrays = rays[hit]
                prev = prev_value[hrays]
                frac = np.where(
                    np.isfinite(prev) & (v[hit] > prev),
                    (iso_value - prev) / np.where(v[hit] > prev, v[hit] - prev, 1.0),
                    1.0,
                )
                back = np.where(np.isfinite(prev), 1.0 - np.clip(frac, 0.0, 1.0), 0.0)
                hit_eye = origins[hrays] + (t - back * step_mm)[:, None] * dirs[hrays]
                hit_idx = hit_eye @ eye_to_index[:3, :3].T + eye_to_index[:3, 3]
                rgb = np.repeat(tf.evaluate([iso_value])[:, :3], hrays.size, axis=0)
                if shading and grad is not None:
                    rgb = _shade(rgb, _trilinear(grad, hit_idx), light, to_light, h_vec)
                color[hrays] = rgb
                alpha[hrays] = 1.0
                active[hrays] = False
        prev_value[live] = np.nan
        prev_value[rays] = v

    if mode in ("mip", "minip", "average"):
        if mode == "average":
            seen = count > 0
            proj = np.where(seen, total / np.maximum(count, 1), 0.0)
        else:
            seen = np.isfinite(best)
            proj = np.where(seen, best, 0.0)
        rgba = tf.evaluate(proj)
        rgba[~seen] = 0.0
        color = rgba[:, :3] * rgba[:, 3:4]
        alpha = rgba[:, 3]
    out = np.concatenate([color, alpha[:, None]], axis=1)
    return out.reshape(h, w, 4)


class ReferenceBackend:
    """The reference renderer as a registry backend (not registered by default).

    ``shearcast.register_renderer("reference", ReferenceBackend)`` makes it available as
    ``algorithm="reference"``, e.g. to compare a plug-in against it.
    """

    name: ClassVar[str] = "reference"
    modes: ClassVar[tuple[str, ...]] = _MODES
    projections: ClassVar[tuple[str, ...]] = ("parallel", "perspective")

    def __init__(self, prepared: PreparedVolume) -> None:
        self._volume = prepared.volume
        self._tf: TransferFunction | None = None

    def set_transfer_function(self, classification: Classification) -> None:
        self._tf = classification.transfer_function

    def render(self, view: ViewSpec, params: FrameParams) -> np.ndarray:
        if self._tf is None:
            raise ParameterError("set_transfer_function must be called before render")
        values = np.asarray(self._volume.array, dtype=np.float64)
        tf = self._tf
        need = (params.shading and params.mode in ("composite", "isosurface")) or (
            params.mode == "composite" and tf.gradient_opacity is not None
        )
        grad = _gradient_field(values, self._volume.affine) if need else None
        to_light = np.asarray(params.to_light)
        h_vec = to_light + np.asarray(params.to_viewer)
        norm = np.linalg.norm(h_vec)
        h_vec = to_light if norm < 1e-12 else h_vec / norm
        # Index-space clip planes back to patient space.
        inv = np.linalg.inv(self._volume.affine)
        planes = params.clip_planes
        world = np.column_stack(
            [planes[:, :3] @ inv[:3, :3], planes[:, 3] + planes[:, :3] @ inv[:3, 3]]
        )
        image = _march(
            self._volume,
            values,
            grad,
            tf,
            view,
            params.mode,
            params.step_mm,
            float(min(self._volume.spacing)),
            params.lighting,
            params.shading,
            to_light,
            h_vec,
            params.max_ray_opacity,
            params.iso_value,
            world.reshape(-1, 4),
        )
        return image.astype(np.float32)

    @property
    def memory_bytes(self) -> int:
        return 0
