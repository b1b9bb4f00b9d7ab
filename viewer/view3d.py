# SPDX-License-Identifier: BSD-3-Clause
"""The 3D view: shows the worker's frames and turns mouse and keys into camera changes.

Left-drag orbits, the wheel zooms, right- or middle-drag pans, a double-click resets the
camera. Keys A, P, L, R, S, I look from the standard directions (anterior, posterior, the
patient's left and right, superior, inferior). While a drag is in progress the view asks
for reduced-resolution frames and scales them up; on release it asks for the full frame.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPoint, QPointF, QSize, Qt, Signal
from PySide6.QtGui import (
    QColor,
    QImage,
    QKeyEvent,
    QMouseEvent,
    QPainter,
    QPaintEvent,
    QPen,
    QResizeEvent,
    QWheelEvent,
)
from PySide6.QtWidgets import QSizePolicy, QWidget

from shearcast.viewer.model import RENDER_FIELDS, STANDARD_VIEWS, ViewState
from shearcast.viewer.rendering import RenderedFrame
from shearcast.viewer.worker import RenderRequest, RenderWorker

__all__ = ["View3D", "rgba_to_qimage"]


def rgba_to_qimage(image: np.ndarray) -> QImage:
    """Copy an ``(h, w, 4)`` uint8 straight-RGBA array into a QImage."""
    img = np.ascontiguousarray(image, dtype=np.uint8)
    h, w = img.shape[:2]
    return QImage(img.data, w, h, 4 * w, QImage.Format.Format_RGBA8888).copy()


class View3D(QWidget):
    """Widget showing the rendered volume; see the module docstring.

    Signals
    -------
    frame_shown(request, frame)
        A frame from the worker was put on screen.
    """

    frame_shown = Signal(object, object)

    def __init__(self, state: ViewState, worker: RenderWorker, parent: QWidget | None = None):
        super().__init__(parent)
        self.state = state
        self.worker = worker
        self._image: QImage | None = None
        self._frame: RenderedFrame | None = None
        self._drag_button: Qt.MouseButton | None = None
        self._last_pos = QPoint()
        self._interactions = 0  # drags in progress (here or in the TF editor)
        self._serial = 0
        self.show_crosshair = True
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.setMinimumSize(160, 160)
        self.setAttribute(Qt.WidgetAttribute.WA_OpaquePaintEvent)
        self.setToolTip(
            "Left-drag: rotate  ·  wheel: zoom  ·  right/middle-drag: pan  ·  double-click: reset\n"
            "Keys A P L R S I: anterior, posterior, left, right, superior, inferior view"
        )
        state.subscribe(self._on_state)
        worker.frame_ready.connect(self._on_frame)

    # -- frames ------------------------------------------------------------------------

    def sizeHint(self) -> QSize:
        return QSize(512, 512)

    @property
    def frame(self) -> RenderedFrame | None:
        """The frame on screen."""
        return self._frame

    @property
    def serial(self) -> int:
        """Serial number of the newest request."""
        return self._serial

    def view_size(self) -> tuple[int, int]:
        """Size of the picture in device pixels."""
        dpr = self.devicePixelRatioF()
        return (max(1, round(self.width() * dpr)), max(1, round(self.height() * dpr)))

    def request_frame(self, *, interactive: bool | None = None) -> None:
        """Ask the worker for a frame of the current state (reduced while interacting)."""
        settings = self.state.frame()
        if settings is None:
            return
        if interactive is None:
            interactive = self._interactions > 0
        self._serial += 1
        self.worker.request(
            RenderRequest(settings, self.view_size(), interactive=interactive, serial=self._serial)
        )

    def begin_interaction(self) -> None:
        """A drag started (here or in another widget): render reduced frames until it ends."""
        self._interactions += 1

    def end_interaction(self) -> None:
        """A drag ended: render the full frame."""
        self._interactions = max(0, self._interactions - 1)
        if self._interactions == 0:
            self.request_frame(interactive=False)

    @property
    def interacting(self) -> bool:
        return self._interactions > 0

    def _on_state(self, changed: set[str]) -> None:
        if "volume" in changed:
            self._image = None
            self._frame = None
        if changed & RENDER_FIELDS:
            self.request_frame()
        elif "cursor" in changed:
            self.update()

    def _on_frame(self, request: RenderRequest, frame: RenderedFrame) -> None:
        if frame.settings.volume is not self.state.volume:
            return  # a frame of a volume that has since been replaced
        self._frame = frame
        self._image = rgba_to_qimage(frame.image)
        self.update()
        self.frame_shown.emit(request, frame)

    def resizeEvent(self, event: QResizeEvent) -> None:
        super().resizeEvent(event)
        self.request_frame(interactive=False)

    def paintEvent(self, event: QPaintEvent) -> None:
        p = QPainter(self)
        p.fillRect(self.rect(), QColor(0, 0, 0))
        if self._image is not None:
            p.setRenderHint(QPainter.RenderHint.SmoothPixmapTransform, True)
            # Frames are rendered with the view's aspect ratio; fit them to the widget.
            iw, ih = self._image.width(), self._image.height()
            scale = min(self.width() / iw, self.height() / ih)
            w, h = iw * scale, ih * scale
            x, y = (self.width() - w) / 2, (self.height() - h) / 2
            from PySide6.QtCore import QRectF

            p.drawImage(QRectF(x, y, w, h), self._image)
            if self.show_crosshair and self._frame is not None:
                self._draw_cursor(p, x, y, scale * iw / self._frame.size[0])
        elif self.state.volume is None:
            p.setPen(QColor(160, 160, 160))
            p.drawText(
                self.rect(),
                Qt.AlignmentFlag.AlignCenter,
                "Open a DICOM folder or file (File ▸ Open, or drop it here)",
            )
        p.end()

    def _draw_cursor(self, p: QPainter, x0: float, y0: float, scale: float) -> None:
        """Mark the MPR cursor where it projects into the frame on screen."""
        assert self._frame is not None
        pos = project_point(self._frame, self.state.cursor_world())
        if pos is None:
            return
        cx, cy = x0 + pos[0] * scale, y0 + pos[1] * scale
        p.setRenderHint(QPainter.RenderHint.Antialiasing, True)
        p.setPen(QPen(QColor(255, 210, 0), 1.5))
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            p.drawLine(QPointF(cx + 4 * dx, cy + 4 * dy), QPointF(cx + 12 * dx, cy + 12 * dy))

    # -- mouse and keys ----------------------------------------------------------------

    def mousePressEvent(self, event: QMouseEvent) -> None:
        if self._drag_button is None and event.button() in (
            Qt.MouseButton.LeftButton,
            Qt.MouseButton.RightButton,
            Qt.MouseButton.MiddleButton,
        ):
            self._drag_button = event.button()
            self._last_pos = event.position().toPoint()
            self.begin_interaction()
        event.accept()

    def mouseMoveEvent(self, event: QMouseEvent) -> None:
        if self._drag_button is None:
            return
        pos = event.position().toPoint()
        d = pos - self._last_pos
        self._last_pos = pos
        if d.isNull():
            return
        if self._drag_button == Qt.MouseButton.LeftButton:
            self.state.orbit(d.x(), d.y())
        else:
            self.state.pan_by(d.x(), d.y(), (self.width(), self.height()))
        event.accept()

    def mouseReleaseEvent(self, event: QMouseEvent) -> None:
        if event.button() == self._drag_button:
            self._drag_button = None
            self.end_interaction()
        event.accept()

    def mouseDoubleClickEvent(self, event: QMouseEvent) -> None:
        if event.button() == Qt.MouseButton.LeftButton:
            self.state.reset_camera()
        event.accept()

    def wheelEvent(self, event: QWheelEvent) -> None:
        steps = event.angleDelta().y() / 120.0
        if steps:
            self.state.zoom_by(1.15**steps)
        event.accept()

    def keyPressEvent(self, event: QKeyEvent) -> None:
        if event.modifiers() & ~Qt.KeyboardModifier.KeypadModifier:
            super().keyPressEvent(event)
            return
        text = event.text().upper()
        for name, key in STANDARD_VIEWS.items():
            if text == key:
                self.state.standard_view(name)
                event.accept()
                return
        super().keyPressEvent(event)


def project_point(frame: RenderedFrame, world: np.ndarray) -> tuple[float, float] | None:
    """Pixel position of an LPS point in ``frame`` (``None`` if behind the eye)."""
    from shearcast.viewer.projection import world_to_pixel

    return world_to_pixel(frame.settings.camera, frame.settings.volume, frame.size, world)
