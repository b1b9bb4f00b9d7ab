# SPDX-License-Identifier: BSD-3-Clause
# Type stub of the compiled module shearcast._native (native/bindings/*.cpp), so that mypy
# --strict checks the Python callers. Keep it in step with the bindings; names are the C++
# names (docs/architecture.md, "Python <-> native interface").
from typing import Any

import numpy as np

# stats.cpp
def value_range(volume: np.ndarray, threads: int = 0) -> tuple[float, float, int]: ...
def histogram(
    volume: np.ndarray, lo: float, hi: float, bins: int, threads: int = 0
) -> np.ndarray: ...
def minmax_blocks(
    volume: np.ndarray, block: int = 8, threads: int = 0
) -> tuple[np.ndarray, np.ndarray]: ...

# quantize.cpp
def quantize(
    volume: np.ndarray, threads: int = 0
) -> tuple[np.ndarray, float, float, float, bool]: ...

# core.cpp: every class also takes all its fields at once, keyword-only.
class TransferTable:
    def __init__(self, rgba: np.ndarray, q_max: float, reference_length: float) -> None: ...
    def set_gradient_opacity(self, factors: np.ndarray, max_magnitude: float) -> None: ...
    def corrected(self, step_mm: float) -> TransferTable: ...
    def any_visible(self, lo: int, hi: int) -> bool: ...
    @property
    def entries(self) -> int: ...
    @property
    def q_max(self) -> float: ...
    @property
    def reference_length(self) -> float: ...
    @property
    def has_gradient_opacity(self) -> bool: ...
    @property
    def rgba(self) -> np.ndarray: ...

class Lighting:
    enabled: bool
    ambient: float
    diffuse: float
    specular: float
    shininess: float
    to_light: tuple[float, float, float]
    to_viewer: tuple[float, float, float]
    def __init__(
        self,
        *,
        enabled: bool = True,
        ambient: float = 0.2,
        diffuse: float = 0.7,
        specular: float = 0.3,
        shininess: float = 20.0,
        to_light: tuple[float, float, float] = (0.0, 0.0, -1.0),
        to_viewer: tuple[float, float, float] = (0.0, 0.0, -1.0),
    ) -> None: ...
    def validate(self) -> None: ...

class ViewSpec:
    projection: str
    pixel_size: float
    focal: float
    width: int
    height: int
    index_to_eye: np.ndarray
    def __init__(
        self,
        *,
        projection: str = "parallel",
        index_to_eye: np.ndarray | None = None,
        pixel_size: float = 1.0,
        focal: float = 1.0,
        width: int = 0,
        height: int = 0,
    ) -> None: ...
    @staticmethod
    def from_rows(
        projection: str,
        rows: tuple[float, ...],
        pixel_size: float,
        focal: float,
        width: int,
        height: int,
    ) -> ViewSpec: ...
    def validate(self) -> None: ...

class RenderParams:
    mode: str
    step: float
    max_ray_opacity: float
    lighting: Lighting
    background: tuple[float, float, float, float]
    iso_value: float
    crop: tuple[float, float, float, float, float, float]
    clip_planes: np.ndarray
    empty_space_skipping: bool
    threads: int
    def __init__(
        self,
        *,
        mode: str = "composite",
        step: float = 1.0,
        max_ray_opacity: float = 0.95,
        lighting: Lighting = ...,
        background: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
        iso_value: float = 0.0,
        crop: tuple[float, float, float, float, float, float] = ...,
        clip_planes: np.ndarray | None = None,
        empty_space_skipping: bool = True,
        threads: int = 0,
    ) -> None: ...
    def with_directions(
        self, to_light: tuple[float, float, float], to_viewer: tuple[float, float, float]
    ) -> RenderParams: ...
    def validate(self) -> None: ...

def prewake_pool() -> None: ...
def compose_rgba8(premultiplied: np.ndarray, background: tuple[float, ...]) -> np.ndarray: ...

# raycast.cpp / shear_warp.cpp: every renderer has this interface (docs/architecture.md).
class RayCaster:
    def __init__(
        self, q: np.ndarray, index_to_world: np.ndarray, value_scale: float, threads: int = 0
    ) -> None: ...
    def set_transfer(self, table: TransferTable) -> None: ...
    def render(self, view: ViewSpec, params: RenderParams) -> np.ndarray: ...
    def render_rgba8(self, view: ViewSpec, params: RenderParams) -> np.ndarray: ...
    def render_rgba8_into(self, view: ViewSpec, params: RenderParams, out: np.ndarray) -> None: ...
    def render_pixel(
        self, view: ViewSpec, params: RenderParams, x: int, y: int
    ) -> tuple[float, float, float, float]: ...
    def prepare_gradients(self, threads: int = 0) -> None: ...
    @property
    def memory_bytes(self) -> int: ...
    @property
    def gradient_bytes(self) -> int: ...

class ShearWarp:
    supersample: float
    classification: str
    slice_samples: int
    prefilter: bool
    def __init__(
        self, q: np.ndarray, index_to_world: np.ndarray, value_scale: float, threads: int = 0
    ) -> None: ...
    def set_transfer(self, table: TransferTable) -> None: ...
    def prepare(self, mode: str = "composite", threads: int = 0) -> None: ...
    def render(self, view: ViewSpec, params: RenderParams) -> np.ndarray: ...
    def render_rgba8(self, view: ViewSpec, params: RenderParams) -> np.ndarray: ...
    def render_rgba8_into(self, view: ViewSpec, params: RenderParams, out: np.ndarray) -> None: ...
    @property
    def post_classified(self) -> bool: ...
    @property
    def anisotropy(self) -> float: ...
    @property
    def memory_bytes(self) -> int: ...
    @property
    def encoding_bytes(self) -> tuple[int, int, int]: ...
    @property
    def gradient_ms(self) -> float: ...
    @property
    def encode_ms(self) -> float: ...
    @property
    def last_encode_ms(self) -> float: ...
    def decode(self, axis: int) -> dict[str, np.ndarray]: ...
    def classified(self) -> dict[str, np.ndarray]: ...
    def decode_values(self, axis: int, mode: str = "mip", fill: int = 0) -> np.ndarray: ...
    def value_mask(self, mode: str = "mip") -> np.ndarray: ...
    def factorization(self, view: ViewSpec) -> dict[str, Any]: ...

# shear_warp.cpp: the warp alone (tests/test_warp.py holds it against a numpy reference).
def warp_image(
    src: np.ndarray,
    out_to_src: np.ndarray,
    size: tuple[int, int],
    prefilter: bool = True,
    threads: int = 1,
) -> np.ndarray: ...
def warp_image_rgba8(
    src: np.ndarray,
    out_to_src: np.ndarray,
    size: tuple[int, int],
    background: tuple[float, ...],
    prefilter: bool = True,
    threads: int = 1,
) -> np.ndarray: ...
