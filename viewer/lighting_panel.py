# SPDX-License-Identifier: BSD-3-Clause
"""Lighting panel: shading on/off and the Phong coefficients of :class:`shearcast.Lighting`."""

from __future__ import annotations

import dataclasses
from typing import Any

from PySide6.QtWidgets import QCheckBox, QDoubleSpinBox, QFormLayout, QWidget

from shearcast.viewer.model import ViewState

__all__ = ["LightingPanel"]

#: (field, label, maximum, step, tooltip)
_COEFFICIENTS = (
    ("ambient", "Ambient", 1.0, 0.05, "Ambient coefficient ka: light everywhere"),
    ("diffuse", "Diffuse", 1.0, 0.05, "Diffuse coefficient kd: Lambertian light |n·l|"),
    ("specular", "Specular", 1.0, 0.05, "Specular coefficient ks: highlights |n·h|^p"),
    ("shininess", "Shininess", 200.0, 1.0, "Specular exponent p: larger is a smaller highlight"),
)


class LightingPanel(QWidget):
    """Edits ``state.shading`` and ``state.lighting``; follows external changes."""

    def __init__(self, state: ViewState, parent: QWidget | None = None):
        super().__init__(parent)
        self.state = state
        form = QFormLayout(self)
        self.shading = QCheckBox("Shading (Phong, headlight)", self)
        self.shading.setToolTip("Shade by the gradient; off shows the transfer function's colour")
        self.shading.toggled.connect(lambda on: self.state.update(shading=bool(on)))
        form.addRow(self.shading)
        self.boxes: dict[str, QDoubleSpinBox] = {}
        for name, label, maximum, step, tip in _COEFFICIENTS:
            box = QDoubleSpinBox(self)
            box.setRange(0.0, maximum)
            box.setSingleStep(step)
            box.setDecimals(2 if maximum <= 1.0 else 0)
            box.setToolTip(tip)
            box.valueChanged.connect(lambda v, n=name: self._set(n, v))
            form.addRow(label, box)
            self.boxes[name] = box
        state.subscribe(self._on_state)
        self._sync()

    def _set(self, name: str, value: float) -> None:
        changes: dict[str, Any] = {name: float(value)}
        lighting = dataclasses.replace(self.state.lighting, **changes)
        self.state.update(lighting=lighting)

    def _on_state(self, changed: set[str]) -> None:
        if changed & {"lighting", "shading"}:
            self._sync()

    def _sync(self) -> None:
        self.shading.blockSignals(True)
        self.shading.setChecked(self.state.shading)
        self.shading.blockSignals(False)
        for name, box in self.boxes.items():
            box.blockSignals(True)
            box.setValue(float(getattr(self.state.lighting, name)))
            box.setEnabled(self.state.shading)
            box.blockSignals(False)
