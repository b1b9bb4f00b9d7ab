# SPDX-License-Identifier: BSD-3-Clause
"""Transfer-function editor: histogram, opacity curve, colour bar, presets, window/level.

The canvas shows the volume's histogram on a log scale (computed natively with
``shearcast._native.histogram``) under the piecewise-linear opacity curve of the current
:class:`TransferFunction`. Drag a control point to move it, double-click to add
one, right-click a point to remove it. Below, the colour bar shows the colour stops: click a
stop to pick its colour, drag it sideways, double-click the bar to add one, right-click a stop
to remove it. Level and width move and stretch the whole function. Every change goes to the
:class:`~shearcast.viewer.model.ViewState` at once, so the 3D view re-renders while dragging
(at reduced resolution; ``drag_started``/``drag_finished`` bracket each drag).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PySide6.QtCore import QPointF, QRectF, QSize, Qt, Signal
from PySide6.QtGui import (
    QBrush,
    QColor,
    QLinearGradient,
    QMouseEvent,
    QPainter,
    QPainterPath,
    QPaintEvent,
    QPen,
)
from PySide6.QtWidgets import (
    QColorDialog,
    QComboBox,
    QDoubleSpinBox,
    QFileDialog,
    QHBoxLayout,
    QLabel,
    QMessageBox,
    QPushButton,
    QSizePolicy,
    QVBoxLayout,
    QWidget,
)

from shearcast import _native
from shearcast.transfer import TransferFunction
from shearcast.viewer.model import ViewState

__all__ = ["TFCanvas", "TFEditor", "volume_histogram"]

OpacityPoints = list[tuple[float, float]]
ColorPoints = list[tuple[float, tuple[float, float, float]]]

_PICK_RADIUS = 7.0
_BAR_HEIGHT = 18.0
_MARGIN = 8.0


def volume_histogram(array: np.ndarray, bins: int = 256) -> tuple[np.ndarray, float, float]:
    """``(counts, lo, hi)``: a ``bins``-bin histogram over the array's finite value range."""
    data = np.ascontiguousarray(array)
    lo, hi, _ = _native.value_range(data)
    lo, hi = float(lo), float(hi)
    if not hi > lo:
        hi = lo + 1.0
    counts = np.asarray(_native.histogram(data, lo, hi, bins), dtype=np.float64)
    return counts, lo, hi


def tf_points(tf: TransferFunction) -> tuple[OpacityPoints, ColorPoints]:
    """The opacity and colour control points of ``tf`` as plain lists."""
    opacity = [(float(v), float(a)) for v, a in tf.opacity]
    color = [(float(v), (float(c[0]), float(c[1]), float(c[2]))) for v, c in tf.color]
    return opacity, color


def with_points(
    tf: TransferFunction, opacity: OpacityPoints, color: ColorPoints
) -> TransferFunction:
    """``tf`` with new control points (its gradient opacity kept)."""
    return dataclasses.replace(tf, opacity=tuple(opacity), color=tuple(color))


class TFCanvas(QWidget):
    """The histogram, opacity curve and colour bar; see the module docstring."""

    drag_started = Signal()
    drag_finished = Signal()

    def __init__(self, state: ViewState, parent: QWidget | None = None):
        super().__init__(parent)
        self.state = state
        self._hist: np.ndarray | None = None
        self._range = (-1024.0, 3071.0)
        self._hist_range = self._range
        self._drag: tuple[str, int] | None = None  # ("opacity" | "color", index)
        self._press_pos = QPointF()
        self.setMinimumSize(240, 150)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.setMouseTracking(False)
        self.setToolTip(
            "Opacity curve over the histogram (log scale).\n"
            "Drag a point to move it · double-click to add · right-click to remove.\n"
            "Colour bar: click a stop to pick its colour · drag it · double-click to add · "
            "right-click to remove."
        )
        state.subscribe(self._on_state)
        self._on_state({"volume"})

    def sizeHint(self) -> QSize:
        return QSize(320, 180)

    def _on_state(self, changed: set[str]) -> None:
        if "volume" in changed:
            vol = self.state.volume
            if vol is None:
                self._hist = None
            else:
                counts, lo, hi = volume_histogram(vol.array)
                self._hist = counts
                self._hist_range = (lo, hi)
        if changed & {"volume", "preset"} and self._drag is None:
            self._fit_range()
        if changed & {"volume", "transfer_function"}:
            self.update()

    # -- geometry ----------------------------------------------------------------------

    def value_range(self) -> tuple[float, float]:
        """Values at the left and right edges."""
        return self._range

    def _fit_range(self) -> None:
        # The volume's range, widened to show every opacity point of the function.
        lo, hi = self._hist_range
        values = [v for v, _ in self.state.transfer_function.opacity]
        lo, hi = min(lo, min(values)), max(hi, max(values))
        pad = 0.02 * (hi - lo)
        self._range = (lo - pad, hi + pad) if hi > lo else (lo - 1.0, lo + 1.0)

    def _plot_rect(self) -> QRectF:
        return QRectF(
            _MARGIN,
            _MARGIN,
            self.width() - 2 * _MARGIN,
            self.height() - 2 * _MARGIN - _BAR_HEIGHT - 4,
        )

    def _bar_rect(self) -> QRectF:
        r = self._plot_rect()
        return QRectF(r.left(), r.bottom() + 4, r.width(), _BAR_HEIGHT)

    def value_to_x(self, v: float) -> float:
        lo, hi = self._range
        r = self._plot_rect()
        return r.left() + (v - lo) / (hi - lo) * r.width()

    def x_to_value(self, x: float) -> float:
        lo, hi = self._range
        r = self._plot_rect()
        return lo + (x - r.left()) / max(r.width(), 1.0) * (hi - lo)

    def alpha_to_y(self, a: float) -> float:
        r = self._plot_rect()
        return r.bottom() - a * r.height()

    def y_to_alpha(self, y: float) -> float:
        r = self._plot_rect()
        return min(1.0, max(0.0, (r.bottom() - y) / max(r.height(), 1.0)))

    def opacity_point_pos(self, index: int) -> QPointF:
        """Widget position of opacity control point ``index`` (for tests and picking)."""
        v, a = self.state.transfer_function.opacity[index]
        return QPointF(self.value_to_x(float(v)), self.alpha_to_y(float(a)))

    def color_stop_pos(self, index: int) -> QPointF:
        """Widget position of colour stop ``index`` on the colour bar."""
        v = float(self.state.transfer_function.color[index][0])
        return QPointF(self.value_to_x(v), self._bar_rect().center().y())

    # -- painting ----------------------------------------------------------------------

    def paintEvent(self, event: QPaintEvent) -> None:
        p = QPainter(self)
        p.setRenderHint(QPainter.RenderHint.Antialiasing, True)
        p.fillRect(self.rect(), QColor(30, 30, 34))
        r = self._plot_rect()
        p.fillRect(r, QColor(18, 18, 20))
        if self._hist is not None and self._hist.size:
            logc = np.log1p(self._hist)
            top = float(logc.max()) or 1.0
            x0, x1 = self.value_to_x(self._hist_range[0]), self.value_to_x(self._hist_range[1])
            bw = (x1 - x0) / len(logc)
            p.setPen(Qt.PenStyle.NoPen)
            p.setBrush(QColor(90, 90, 110))
            for b, c in enumerate(logc):
                h = c / top * r.height()
                if h > 0:
                    p.drawRect(QRectF(x0 + b * bw, r.bottom() - h, bw + 0.5, h))
        tf = self.state.transfer_function
        opacity, color = tf_points(tf)
        p.save()
        p.setClipRect(r.adjusted(-_PICK_RADIUS, -_PICK_RADIUS, _PICK_RADIUS, _PICK_RADIUS))
        path = QPainterPath()
        pts = [QPointF(self.value_to_x(v), self.alpha_to_y(a)) for v, a in opacity]
        path.moveTo(QPointF(r.left(), pts[0].y()))
        for q in pts:
            path.lineTo(q)
        path.lineTo(QPointF(r.right(), pts[-1].y()))
        p.setPen(QPen(QColor(240, 240, 240), 1.6))
        p.setBrush(Qt.BrushStyle.NoBrush)
        p.drawPath(path)
        for (v, _), q in zip(opacity, pts, strict=True):
            p.setBrush(QBrush(_qcolor(_color_at(color, v))))
            p.setPen(QPen(QColor(255, 255, 255), 1.2))
            p.drawEllipse(q, 4.5, 4.5)
        p.restore()
        # Colour bar: the colour ramp, with stops as small triangles.
        bar = self._bar_rect()
        grad = QLinearGradient(bar.left(), 0, bar.right(), 0)
        lo, hi = self._range
        for v, c in color:
            t = (v - lo) / (hi - lo)
            if 0.0 <= t <= 1.0:
                grad.setColorAt(t, _qcolor(c))
        grad.setColorAt(0.0, _qcolor(_color_at(color, lo)))
        grad.setColorAt(1.0, _qcolor(_color_at(color, hi)))
        p.fillRect(bar, QBrush(grad))
        p.setPen(QPen(QColor(255, 255, 255), 1.0))
        for v, c in color:
            x = self.value_to_x(v)
            if bar.left() - 1 <= x <= bar.right() + 1:
                tri = QPainterPath()
                tri.moveTo(x, bar.top() + 2)
                tri.lineTo(x - 5, bar.bottom())
                tri.lineTo(x + 5, bar.bottom())
                tri.closeSubpath()
                p.setBrush(QBrush(_qcolor(c)))
                p.drawPath(tri)
        p.setPen(QColor(180, 180, 180))
        p.drawText(
            r.adjusted(4, 2, -4, -2),
            int(Qt.AlignmentFlag.AlignTop | Qt.AlignmentFlag.AlignLeft),
            f"{lo:.0f}",
        )
        p.drawText(
            r.adjusted(4, 2, -4, -2),
            int(Qt.AlignmentFlag.AlignTop | Qt.AlignmentFlag.AlignRight),
            f"{hi:.0f}",
        )
        p.end()

    # -- picking -----------------------------------------------------------------------

    def _pick(self, pos: QPointF) -> tuple[str, int] | None:
        tf = self.state.transfer_function
        if self._bar_rect().adjusted(-2, -4, 2, 4).contains(pos):
            best = None
            for i in range(len(tf.color)):
                d = abs(self.color_stop_pos(i).x() - pos.x())
                if d <= _PICK_RADIUS and (best is None or d < best[0]):
                    best = (d, i)
            return ("color", best[1]) if best else None
        best = None
        for i in range(len(tf.opacity)):
            q = self.opacity_point_pos(i)
            d = math.hypot(q.x() - pos.x(), q.y() - pos.y())
            if d <= _PICK_RADIUS and (best is None or d < best[0]):
                best = (d, i)
        return ("opacity", best[1]) if best else None

    def _set(self, opacity: OpacityPoints, color: ColorPoints) -> None:
        self.state.update(
            transfer_function=with_points(self.state.transfer_function, opacity, color)
        )

    # -- mouse -------------------------------------------------------------------------

    def mousePressEvent(self, event: QMouseEvent) -> None:
        pos = event.position()
        hit = self._pick(pos)
        opacity, color = tf_points(self.state.transfer_function)
        if event.button() == Qt.MouseButton.RightButton and hit is not None:
            kind, i = hit
            if kind == "opacity" and len(opacity) > 2:
                del opacity[i]
            elif kind == "color" and len(color) > 1:
                del color[i]
            self._set(opacity, color)
        elif event.button() == Qt.MouseButton.LeftButton and hit is not None:
            self._drag = hit
            self._press_pos = pos
            self.drag_started.emit()
        event.accept()

    def mouseMoveEvent(self, event: QMouseEvent) -> None:
        if self._drag is None:
            return
        kind, i = self._drag
        opacity, color = tf_points(self.state.transfer_function)
        pos = event.position()
        v = self.x_to_value(pos.x())
        # A point stays between its neighbours, so the curve remains a function of value.
        pts: Sequence[tuple[float, object]] = opacity if kind == "opacity" else color
        eps = 1e-3 * (self._range[1] - self._range[0])
        lo = pts[i - 1][0] + eps if i > 0 else -math.inf
        hi = pts[i + 1][0] - eps if i + 1 < len(pts) else math.inf
        v = min(max(v, lo), hi)
        if kind == "opacity":
            opacity[i] = (v, self.y_to_alpha(pos.y()))
        else:
            color[i] = (v, color[i][1])
        self._set(opacity, color)
        event.accept()

    def mouseReleaseEvent(self, event: QMouseEvent) -> None:
        if self._drag is not None and event.button() == Qt.MouseButton.LeftButton:
            kind, i = self._drag
            self._drag = None
            self.drag_finished.emit()
            # A click without motion on a colour stop opens the colour dialog.
            moved = (event.position() - self._press_pos).manhattanLength() > 3
            if kind == "color" and not moved:
                self.edit_color(i)
        event.accept()

    def mouseDoubleClickEvent(self, event: QMouseEvent) -> None:
        if event.button() != Qt.MouseButton.LeftButton:
            return
        pos = event.position()
        opacity, color = tf_points(self.state.transfer_function)
        v = self.x_to_value(pos.x())
        if self._bar_rect().adjusted(-2, -4, 2, 4).contains(pos):
            if self._pick(pos) is None and all(abs(c[0] - v) > 1e-6 for c in color):
                color.append((v, _color_at(color, v)))
                color.sort(key=lambda vc: vc[0])
                self._set(opacity, color)
                self.edit_color([c[0] for c in color].index(v))
        elif (
            self._plot_rect().contains(pos)
            and self._pick(pos) is None
            and all(abs(o[0] - v) > 1e-6 for o in opacity)
        ):
            opacity.append((v, self.y_to_alpha(pos.y())))
            opacity.sort(key=lambda va: va[0])
            self._set(opacity, color)
        event.accept()

    def edit_color(self, index: int) -> None:
        """Pick the colour of stop ``index`` with the colour dialog."""
        opacity, color = tf_points(self.state.transfer_function)
        v, c = color[index]
        picked = QColorDialog.getColor(_qcolor(c), self, "Colour stop")
        if picked.isValid():
            color[index] = (v, (picked.redF(), picked.greenF(), picked.blueF()))
            self._set(opacity, color)


class TFEditor(QWidget):
    """The canvas with a presets menu, level/width controls and Save/Load buttons."""

    def __init__(self, state: ViewState, parent: QWidget | None = None):
        super().__init__(parent)
        self.state = state
        self._syncing = False
        self.canvas = TFCanvas(state, self)
        self.presets = QComboBox(self)
        self.presets.setToolTip("Transfer-function presets of the library")
        self.presets.addItem("(edited)", None)
        for name in TransferFunction.presets():
            self.presets.addItem(name, name)
        self.presets.activated.connect(self._on_preset)
        self.level = QDoubleSpinBox(self)
        self.width_box = QDoubleSpinBox(self)
        for box, tip in (
            (self.level, "Level: moves the whole opacity and colour curve"),
            (self.width_box, "Width: stretches the whole curve about its centre"),
        ):
            box.setRange(-1e6, 1e6)
            box.setDecimals(0)
            box.setSingleStep(10)
            box.setKeyboardTracking(False)
            box.setToolTip(tip)
            box.valueChanged.connect(self._on_window)
        self.width_box.setMinimum(1)
        save = QPushButton("Save…", self)
        save.setToolTip("Save the transfer function as JSON")
        save.clicked.connect(self.save_dialog)
        load = QPushButton("Load…", self)
        load.setToolTip("Load a transfer function from JSON")
        load.clicked.connect(self.load_dialog)

        top = QHBoxLayout()
        top.addWidget(QLabel("Preset", self))
        top.addWidget(self.presets, 1)
        top.addWidget(save)
        top.addWidget(load)
        wl = QHBoxLayout()
        wl.addWidget(QLabel("Level", self))
        wl.addWidget(self.level, 1)
        wl.addWidget(QLabel("Width", self))
        wl.addWidget(self.width_box, 1)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.addLayout(top)
        lay.addWidget(self.canvas, 1)
        lay.addLayout(wl)
        state.subscribe(self._on_state)
        self._on_state({"transfer_function", "preset"})

    def _on_state(self, changed: set[str]) -> None:
        if not changed & {"transfer_function", "preset"}:
            return
        self._syncing = True
        try:
            idx = self.presets.findData(self.state.preset) if self.state.preset else 0
            self.presets.setCurrentIndex(max(idx, 0))
            level, width = self.state.transfer_function.window
            self.level.setValue(level)
            self.width_box.setValue(width)
        finally:
            self._syncing = False

    def _on_preset(self, index: int) -> None:
        name = self.presets.itemData(index)
        if name:
            self.state.apply_preset(str(name))

    def _on_window(self, _value: float) -> None:
        if self._syncing:
            return
        tf = self.state.transfer_function.with_window(self.level.value(), self.width_box.value())
        self.state.update(transfer_function=tf)

    # -- files -------------------------------------------------------------------------

    def save(self, path: str | Path) -> None:
        """Write the transfer function to ``path`` as JSON."""
        self.state.transfer_function.save(path)

    def load(self, path: str | Path) -> None:
        """Read a transfer function from a JSON file."""
        self.state.update(transfer_function=TransferFunction.load(path))

    def save_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(
            self, "Save transfer function", "transfer_function.json", "JSON (*.json)"
        )
        if path:
            self.save(path)

    def load_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(
            self, "Load transfer function", "", "JSON (*.json);;All files (*)"
        )
        if not path:
            return
        try:
            self.load(path)
        except (OSError, ValueError, json.JSONDecodeError) as exc:
            QMessageBox.warning(self, "Load transfer function", f"Cannot load {path}:\n{exc}")


def _qcolor(c: tuple[float, float, float]) -> QColor:
    return QColor.fromRgbF(*(min(1.0, max(0.0, float(x))) for x in c))


def _color_at(color: ColorPoints, v: float) -> tuple[float, float, float]:
    """The colour ramp at value ``v`` (linear between stops, constant beyond the ends)."""
    if not color:
        return (1.0, 1.0, 1.0)
    vs = np.array([c[0] for c in color])
    rgb = np.array([c[1] for c in color])
    out = [float(np.interp(v, vs, rgb[:, ch])) for ch in range(3)]
    return (out[0], out[1], out[2])
