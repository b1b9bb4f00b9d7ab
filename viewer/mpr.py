# SPDX-License-Identifier: BSD-3-Clause
"""MPR: axial, coronal and sagittal slice views of the volume, linked by one cursor.

Each view slices the array along the axis closest to its patient axis (see
:func:`~shearcast.viewer.model.patient_axes`) and orients the picture the radiological way:
axial with anterior up and the patient's left on the image's right (the 3D anterior view's
convention), coronal and sagittal with superior up, sagittal with anterior on the left.
Pixels are drawn with their true aspect ratio. Clicking or dragging in a view moves the
cursor (``ViewState.cursor``); the other views follow and the 3D view marks the point.
The slider picks the slice; the window presets are the usual CT ones.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from PySide6.QtCore import QPointF, QRectF, QSize, Qt
from PySide6.QtGui import QColor, QImage, QMouseEvent, QPainter, QPaintEvent, QPen, QWheelEvent
from PySide6.QtWidgets import (
    QComboBox,
    QGridLayout,
    QHBoxLayout,
    QLabel,
    QSizePolicy,
    QSlider,
    QVBoxLayout,
    QWidget,
)

from shearcast.viewer.model import CT_WINDOWS, ViewState, patient_axes
from shearcast.volume import Volume

__all__ = ["PLANES", "MPRPanel", "PlaneAxes", "SliceView", "plane_axes", "plane_image"]

PLANES = ("axial", "coronal", "sagittal")
_COLORS = {
    "axial": QColor(80, 160, 255),
    "coronal": QColor(80, 220, 120),
    "sagittal": QColor(255, 120, 80),
}


@dataclasses.dataclass(frozen=True)
class PlaneAxes:
    """Which array axes a plane's slices, rows and columns run along, and their flips."""

    slice_axis: int
    row_axis: int
    row_flip: bool
    col_axis: int
    col_flip: bool


def plane_axes(volume: Volume, plane: str) -> PlaneAxes:
    """The array axes of ``plane`` (``"axial"``, ``"coronal"`` or ``"sagittal"``)."""
    a_l, a_p, a_s = patient_axes(volume)
    d = volume.direction  # rows L, P, S; columns i, j, k (= array axes 2, 1, 0)

    def sign(axis: int, patient: int) -> bool:
        return bool(d[patient, 2 - axis] < 0)

    if plane == "axial":  # rows: posterior down; columns: patient left to the right
        return PlaneAxes(a_s, a_p, sign(a_p, 1), a_l, sign(a_l, 0))
    if plane == "coronal":  # rows: inferior down; columns: patient left to the right
        return PlaneAxes(a_p, a_s, not sign(a_s, 2), a_l, sign(a_l, 0))
    if plane == "sagittal":  # rows: inferior down; columns: posterior to the right
        return PlaneAxes(a_l, a_s, not sign(a_s, 2), a_p, sign(a_p, 1))
    raise ValueError(f"plane must be one of {', '.join(map(repr, PLANES))}; got {plane!r}")


def plane_image(volume: Volume, axes: PlaneAxes, index: int) -> np.ndarray:
    """The 2D slice ``index`` along ``axes.slice_axis``, oriented rows x columns."""
    img = np.take(volume.array, index, axis=axes.slice_axis)
    # The two remaining axes keep their order; put the row axis first.
    remaining = [a for a in range(3) if a != axes.slice_axis]
    if remaining.index(axes.row_axis) == 1:
        img = img.T
    if axes.row_flip:
        img = img[::-1, :]
    if axes.col_flip:
        img = img[:, ::-1]
    return np.asarray(img)


def window_to_gray(image: np.ndarray, level: float, width: float) -> np.ndarray:
    """Map values to 0..255 with a linear window (DICOM PS3.3 C.11.2.1.2, simplified)."""
    lo = level - width / 2.0
    g = (image.astype(np.float32) - lo) * (255.0 / max(width, 1e-6))
    return np.ascontiguousarray(np.clip(g, 0, 255).astype(np.uint8))


class SliceView(QWidget):
    """One MPR plane; see the module docstring."""

    def __init__(self, state: ViewState, plane: str, parent: QWidget | None = None):
        super().__init__(parent)
        self.state = state
        self.plane = plane
        self.axes: PlaneAxes | None = None
        self._image: QImage | None = None
        self._target = QRectF()
        self.setMinimumSize(120, 120)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.setToolTip(
            f"{plane.capitalize()} slice: click or drag to move the cursor, wheel to page"
        )
        state.subscribe(self._on_state)
        self._on_state({"volume"})

    def sizeHint(self) -> QSize:
        return QSize(220, 220)

    def _on_state(self, changed: set[str]) -> None:
        if "volume" in changed:
            vol = self.state.volume
            self.axes = plane_axes(vol, self.plane) if vol is not None else None
        if changed & {"volume", "cursor", "window"}:
            self._refresh()

    def slice_index(self) -> int:
        return self.state.cursor[self.axes.slice_axis] if self.axes else 0

    def _refresh(self) -> None:
        vol = self.state.volume
        if vol is None or self.axes is None:
            self._image = None
        else:
            level, width = self.state.window
            gray = window_to_gray(plane_image(vol, self.axes, self.slice_index()), level, width)
            h, w = gray.shape
            self._image = QImage(gray.data, w, h, w, QImage.Format.Format_Grayscale8).copy()
        self.update()

    def _pixel_mm(self) -> tuple[float, float]:
        assert self.state.volume is not None and self.axes is not None
        sp = self.state.volume.spacing
        return sp[self.axes.row_axis], sp[self.axes.col_axis]

    def _layout(self) -> QRectF:
        """Where the image goes: fitted to the widget with the pixels' true aspect."""
        if self._image is None:
            return QRectF()
        rmm, cmm = self._pixel_mm()
        w_mm, h_mm = self._image.width() * cmm, self._image.height() * rmm
        s = min(self.width() / w_mm, self.height() / h_mm)
        w, h = w_mm * s, h_mm * s
        return QRectF((self.width() - w) / 2, (self.height() - h) / 2, w, h)

    def _cursor_rc(self) -> tuple[float, float]:
        """The cursor's (row, column) in the oriented image."""
        assert self.axes is not None and self.state.volume is not None
        shape = self.state.volume.shape
        r = self.state.cursor[self.axes.row_axis]
        c = self.state.cursor[self.axes.col_axis]
        if self.axes.row_flip:
            r = shape[self.axes.row_axis] - 1 - r
        if self.axes.col_flip:
            c = shape[self.axes.col_axis] - 1 - c
        return float(r), float(c)

    def paintEvent(self, event: QPaintEvent) -> None:
        p = QPainter(self)
        p.fillRect(self.rect(), QColor(0, 0, 0))
        if self._image is not None:
            self._target = self._layout()
            p.drawImage(self._target, self._image)
            r, c = self._cursor_rc()
            t = self._target
            x = t.left() + (c + 0.5) / self._image.width() * t.width()
            y = t.top() + (r + 0.5) / self._image.height() * t.height()
            p.setPen(QPen(QColor(255, 210, 0, 170), 1.0))
            p.drawLine(QPointF(t.left(), y), QPointF(t.right(), y))
            p.drawLine(QPointF(x, t.top()), QPointF(x, t.bottom()))
            p.setPen(_COLORS[self.plane])
            assert self.state.volume is not None and self.axes is not None
            n = self.state.volume.shape[self.axes.slice_axis]
            p.drawText(
                self.rect().adjusted(4, 2, -4, -2),
                int(Qt.AlignmentFlag.AlignTop | Qt.AlignmentFlag.AlignLeft),
                f"{self.plane.capitalize()}  {self.slice_index() + 1}/{n}",
            )
        p.end()

    def _move_cursor(self, pos: QPointF) -> None:
        if self._image is None or self.axes is None or self.state.volume is None:
            return
        t = self._layout()
        if t.width() <= 0 or t.height() <= 0:
            return
        shape = self.state.volume.shape
        c = int((pos.x() - t.left()) / t.width() * self._image.width())
        r = int((pos.y() - t.top()) / t.height() * self._image.height())
        r = min(max(r, 0), self._image.height() - 1)
        c = min(max(c, 0), self._image.width() - 1)
        if self.axes.row_flip:
            r = shape[self.axes.row_axis] - 1 - r
        if self.axes.col_flip:
            c = shape[self.axes.col_axis] - 1 - c
        cur = list(self.state.cursor)
        cur[self.axes.row_axis] = r
        cur[self.axes.col_axis] = c
        self.state.update(cursor=(cur[0], cur[1], cur[2]))

    def mousePressEvent(self, event: QMouseEvent) -> None:
        if event.button() == Qt.MouseButton.LeftButton:
            self._move_cursor(event.position())

    def mouseMoveEvent(self, event: QMouseEvent) -> None:
        if event.buttons() & Qt.MouseButton.LeftButton:
            self._move_cursor(event.position())

    def wheelEvent(self, event: QWheelEvent) -> None:
        if self.axes is not None:
            step = 1 if event.angleDelta().y() > 0 else -1
            self.state.set_cursor_axis(self.axes.slice_axis, self.slice_index() + step)
        event.accept()


class MPRPanel(QWidget):
    """The three slice views with their sliders and the window presets."""

    def __init__(self, state: ViewState, parent: QWidget | None = None):
        super().__init__(parent)
        self.state = state
        self.views: dict[str, SliceView] = {}
        self.sliders: dict[str, QSlider] = {}
        grid = QGridLayout()
        grid.setContentsMargins(0, 0, 0, 0)
        for col, plane in enumerate(PLANES):
            view = SliceView(state, plane, self)
            slider = QSlider(Qt.Orientation.Horizontal, self)
            slider.setToolTip(f"{plane.capitalize()} slice")
            slider.valueChanged.connect(lambda v, pl=plane: self._on_slider(pl, v))
            box = QVBoxLayout()
            box.addWidget(view, 1)
            box.addWidget(slider)
            grid.addLayout(box, 0, col)
            self.views[plane] = view
            self.sliders[plane] = slider
        self.window_box = QComboBox(self)
        self.window_box.setToolTip("Window/level of the slice views (CT presets, in HU)")
        for name, (level, width) in CT_WINDOWS.items():
            self.window_box.addItem(f"{name.capitalize()}  (L {level:.0f}, W {width:.0f})", name)
        self.window_box.addItem("Full range", "full")
        self.window_box.activated.connect(self._on_window)
        top = QHBoxLayout()
        top.addWidget(QLabel("Window", self))
        top.addWidget(self.window_box)
        top.addStretch(1)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.addLayout(top)
        lay.addLayout(grid, 1)
        state.subscribe(self._on_state)
        self._on_state({"volume"})

    def set_window_preset(self, name: str) -> None:
        """Apply a CT window (``brain``, ``bone``, ``lung``, ``soft tissue``) or ``full``."""
        vol = self.state.volume
        if name == "full":
            if vol is None:
                return
            lo, hi = float(vol.array.min()), float(vol.array.max())
            self.state.update(window=((lo + hi) / 2, max(hi - lo, 1.0)))
        else:
            self.state.update(window=CT_WINDOWS[name])
        self.window_box.setCurrentIndex(self.window_box.findData(name))

    def _on_window(self, index: int) -> None:
        self.set_window_preset(str(self.window_box.itemData(index)))

    def _on_slider(self, plane: str, value: int) -> None:
        axes = self.views[plane].axes
        if axes is not None:
            self.state.set_cursor_axis(axes.slice_axis, value)

    def _on_state(self, changed: set[str]) -> None:
        vol = self.state.volume
        if "volume" in changed and vol is not None:
            is_ct = vol.modality.upper() == "CT"
            self.window_box.setCurrentIndex(self.window_box.findData("bone" if is_ct else "full"))
        if changed & {"volume", "cursor"} and vol is not None:
            for plane, slider in self.sliders.items():
                axes = self.views[plane].axes
                if axes is None:
                    continue
                slider.blockSignals(True)
                slider.setRange(0, vol.shape[axes.slice_axis] - 1)
                slider.setValue(self.state.cursor[axes.slice_axis])
                slider.blockSignals(False)
