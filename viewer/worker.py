# SPDX-License-Identifier: BSD-3-Clause
"""The render worker: a thread that renders only the newest requested frame.

The UI thread calls :meth:`RenderWorker.request` as often as it likes (every mouse move);
the request replaces any that is still waiting, so a slow frame never builds a backlog and
the worker always renders the newest state. Results come back as Qt signals, which Qt
delivers in the receiver's (UI) thread.

Interactive requests (``interactive=True``, sent while dragging) render at a reduced
resolution that adapts to keep the frame time near :attr:`RenderWorker.target_ms`; the full
frame follows on release. When the worker has been idle for a moment after a full frame, it
renders the same view with the *other* algorithm and reports that frame time
(:attr:`RenderWorker.comparison_ready`) so the status bar can compare the two.

Exports (:meth:`RenderWorker.export`) render at any size, are queued and never superseded.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import threading
import traceback
from collections.abc import Callable

from PySide6.QtCore import QThread, Signal

from shearcast.viewer.model import FrameSettings
from shearcast.viewer.rendering import (
    RenderedFrame,
    RendererCache,
    available_algorithms,
    supports,
)

__all__ = ["RenderRequest", "RenderWorker"]


@dataclasses.dataclass(frozen=True)
class RenderRequest:
    """One frame to render: the frozen state and the view size ``(w, h)``."""

    settings: FrameSettings
    size: tuple[int, int]
    interactive: bool = False
    serial: int = 0


@dataclasses.dataclass(frozen=True)
class _Export:
    settings: FrameSettings
    size: tuple[int, int]
    done: Callable[[RenderedFrame], None]


class RenderWorker(QThread):
    """Render thread; see the module docstring.

    Signals
    -------
    frame_ready(request, frame)
        A requested frame is done (``frame`` is a :class:`RenderedFrame`).
    comparison_ready(algorithm, milliseconds, serial)
        The other algorithm rendered the same view as frame ``serial`` in ``milliseconds``.
    failed(message)
        A render raised; the message is one line.
    """

    frame_ready = Signal(object, object)
    comparison_ready = Signal(str, float, int)
    export_ready = Signal(object, object)
    failed = Signal(str)

    #: Aimed frame time of interactive (dragging) frames, ms.
    target_ms = 40.0
    #: Seconds of idleness after a full frame before the comparison render starts.
    compare_delay = 0.25

    def __init__(self) -> None:
        super().__init__()
        self._cond = threading.Condition()
        self._pending: RenderRequest | None = None
        self._exports: collections.deque[_Export] = collections.deque()
        self._stop = False
        self._cache = RendererCache()
        self._compare_due: RenderRequest | None = None
        self.compare_enabled = True
        self._algorithms = available_algorithms()
        #: Fraction of the view size used for interactive frames, adapted per frame.
        self.interactive_scale = 0.5
        self._busy = False
        self.rendered_count = 0

    # -- UI thread API -----------------------------------------------------------------

    def request(self, request: RenderRequest) -> None:
        """Render ``request`` next, replacing any request still waiting."""
        with self._cond:
            self._pending = request
            self._cond.notify()

    def export(
        self, settings: FrameSettings, size: tuple[int, int], done: Callable[[RenderedFrame], None]
    ) -> None:
        """Render ``settings`` at ``size`` off screen; ``export_ready(frame, done)`` follows."""
        with self._cond:
            self._exports.append(_Export(settings, size, done))
            self._cond.notify()

    def is_idle(self) -> bool:
        """True when nothing is rendering or waiting (comparison renders excepted)."""
        with self._cond:
            return self._pending is None and not self._exports and not self._busy

    def stop(self) -> None:
        """Ask the thread to finish after the current frame and wait for it."""
        with self._cond:
            self._stop = True
            self._cond.notify()
        self.wait()

    def interactive_size(self, size: tuple[int, int]) -> tuple[int, int]:
        """The reduced size an interactive frame of a ``size`` view renders at."""
        s = self.interactive_scale
        return (max(16, round(size[0] * s)), max(16, round(size[1] * s)))

    # -- worker thread -----------------------------------------------------------------

    def run(self) -> None:
        while True:
            with self._cond:
                while not self._stop and self._pending is None and not self._exports:
                    if self._compare_due is not None:
                        if not self._cond.wait(self.compare_delay) and self._pending is None:
                            break
                    else:
                        self._cond.wait()
                if self._stop:
                    return
                export = self._exports.popleft() if self._exports else None
                req = None if export else self._pending
                if export is None:
                    self._pending = None
                compare = None
                if export is None and req is None:
                    compare, self._compare_due = self._compare_due, None
                self._busy = export is not None or req is not None
            try:
                if export is not None:
                    frame = self._cache.render(export.settings, export.size)
                    self.export_ready.emit(frame, export.done)
                elif req is not None:
                    self._render_request(req)
                elif compare is not None:
                    other = _other_algorithm(compare.settings.algorithm)
                    settings = dataclasses.replace(compare.settings, algorithm=other)
                    frame = self._cache.render(settings, compare.size)
                    self.comparison_ready.emit(other, frame.milliseconds, compare.serial)
            except Exception as exc:  # report, keep the thread alive
                msg = f"{type(exc).__name__}: {exc}".splitlines()[0]
                traceback.print_exc()
                self.failed.emit(msg)
            finally:
                with self._cond:
                    self._busy = False

    def _render_request(self, req: RenderRequest) -> None:
        size = self.interactive_size(req.size) if req.interactive else req.size
        frame = self._cache.render(req.settings, size)
        self.rendered_count += 1
        if req.interactive:
            # Adapt the resolution so the next drag frame lands near the target time.
            ratio = self.target_ms / max(frame.milliseconds, 1e-3)
            scale = self.interactive_scale * min(1.25, max(0.7, ratio**0.5))
            self.interactive_scale = min(1.0, max(0.15, scale))
            self._compare_due = None
        elif self.compare_enabled:
            other = _other_algorithm(req.settings.algorithm)
            if other in self._algorithms and supports(other, req.settings):
                self._compare_due = req
            else:
                self.comparison_ready.emit(other, math.nan, req.serial)
        self.frame_ready.emit(req, frame)


def _other_algorithm(algorithm: str) -> str:
    from shearcast.viewer.model import ALGORITHMS

    return next(a for a in ALGORITHMS if a != algorithm)
