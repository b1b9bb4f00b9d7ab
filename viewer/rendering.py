# SPDX-License-Identifier: BSD-3-Clause
"""Qt-free rendering adapter: one :class:`Renderer` per volume, kept across frames.

The render worker thread owns a :class:`RendererCache`. The renderer holds the volume's
view-independent preprocessing and one backend per algorithm it has used, so switching
between the active algorithm and the one the status bar compares it with is free after the
first frame of each; assigning the transfer function re-classifies only when it changed.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from shearcast.render import Renderer
from shearcast.viewer.model import FrameSettings
from shearcast.volume import Volume

__all__ = [
    "RenderedFrame",
    "RendererCache",
    "available_algorithms",
    "supported_modes",
    "supports",
]


def available_algorithms() -> tuple[str, ...]:
    """The viewer's algorithms that the renderer registry can build right now."""
    from shearcast.renderers import available_renderers
    from shearcast.viewer.model import ALGORITHMS

    have = set(available_renderers())
    return tuple(a for a in ALGORITHMS if a in have)


def supported_modes(algorithm: str) -> tuple[str, ...]:
    """The compositing modes the registry's ``algorithm`` renders."""
    from shearcast.renderers import get_renderer

    return tuple(get_renderer(algorithm).modes)


def supports(algorithm: str, settings: FrameSettings) -> bool:
    """True when ``algorithm`` can render ``settings`` (its mode and projection)."""
    from shearcast.renderers import get_renderer

    cls = get_renderer(algorithm)
    return settings.mode in cls.modes and settings.camera.projection in cls.projections


@dataclasses.dataclass(frozen=True)
class RenderedFrame:
    """An image and how it was made."""

    image: np.ndarray  # (h, w, 4) uint8 straight RGBA
    settings: FrameSettings
    size: tuple[int, int]  # (w, h) rendered
    milliseconds: float  # the algorithm's frame time (RenderTiming.frame_ms)
    total_ms: float  # wall time of the call, including any preprocessing it needed


class RendererCache:
    """The renderer of the current volume; used by one thread at a time."""

    def __init__(self) -> None:
        self._volume: Volume | None = None
        self._renderer: Renderer | None = None

    def renderer(self, settings: FrameSettings) -> Renderer:
        """The renderer for ``settings``, set to its algorithm and transfer function."""
        if settings.volume is not self._volume or self._renderer is None:
            self._renderer = Renderer(
                settings.volume, settings.transfer_function, algorithm=settings.algorithm
            )
            self._volume = settings.volume
        r = self._renderer
        r.algorithm = settings.algorithm
        r.transfer_function = settings.transfer_function
        return r

    def render(self, settings: FrameSettings, size: tuple[int, int]) -> RenderedFrame:
        """Render ``settings`` at ``size`` = (w, h)."""
        r = self.renderer(settings)
        image = r.render(settings.camera, size=size, **settings.render_kwargs())
        timing = r.last_timing
        assert timing is not None
        return RenderedFrame(
            image=image,
            settings=settings,
            size=size,
            milliseconds=timing.frame_ms + timing.compose_ms,
            total_ms=timing.total_ms,
        )

    def clear(self) -> None:
        """Drop the renderer (and its preprocessing)."""
        self._renderer = None
        self._volume = None
