# SPDX-License-Identifier: BSD-3-Clause
"""Series picker: one row per series found, with modality, description, image count and a
thumbnail (the middle image, windowed to its own range)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from PySide6.QtCore import QSize, Qt
from PySide6.QtGui import QIcon, QImage, QPixmap
from PySide6.QtWidgets import (
    QAbstractItemView,
    QDialog,
    QDialogButtonBox,
    QLabel,
    QTreeWidget,
    QTreeWidgetItem,
    QVBoxLayout,
    QWidget,
)

__all__ = ["SeriesDialog", "thumbnail_image"]

THUMB = 96


def thumbnail_image(image: np.ndarray | None) -> QImage:
    """A ``THUMB``-pixel greyscale QImage of a 2D array, stretched over its 1..99 % range."""
    if image is None or image.ndim != 2 or image.size == 0:
        blank = QImage(THUMB, THUMB, QImage.Format.Format_Grayscale8)
        blank.fill(40)
        return blank
    a = image.astype(np.float32)
    lo, hi = np.percentile(a, [1.0, 99.0])
    g = np.clip((a - lo) * (255.0 / max(float(hi - lo), 1e-6)), 0, 255).astype(np.uint8)
    g = np.ascontiguousarray(g)
    h, w = g.shape
    q = QImage(g.data, w, h, w, QImage.Format.Format_Grayscale8).copy()
    return q.scaled(
        THUMB,
        THUMB,
        Qt.AspectRatioMode.KeepAspectRatio,
        Qt.TransformationMode.SmoothTransformation,
    )


class SeriesDialog(QDialog):
    """Pick one of ``series`` (``SeriesInfo`` objects from :func:`shearcast.io.list_series`).

    ``thumbnails`` holds one 2D array (or ``None``) per series.
    """

    def __init__(
        self,
        series: Sequence[Any],
        thumbnails: Sequence[np.ndarray | None],
        parent: QWidget | None = None,
    ):
        super().__init__(parent)
        self.setWindowTitle("Choose a series")
        self.series = list(series)
        self.tree = QTreeWidget(self)
        self.tree.setColumnCount(5)
        self.tree.setHeaderLabels(["", "Modality", "Description", "Images", "Size"])
        self.tree.setIconSize(QSize(THUMB, THUMB))
        self.tree.setRootIsDecorated(False)
        self.tree.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        for info, thumb in zip(self.series, thumbnails, strict=True):
            shape = getattr(info, "shape", None)
            size = " x ".join(str(n) for n in reversed(shape)) if shape else ""
            item = QTreeWidgetItem(
                [
                    "",
                    str(getattr(info, "modality", "") or ""),
                    str(getattr(info, "description", "") or "(no description)"),
                    str(getattr(info, "n_images", "")),
                    size,
                ]
            )
            item.setIcon(0, QIcon(QPixmap.fromImage(thumbnail_image(thumb))))
            item.setToolTip(2, f"SeriesInstanceUID {info.uid}")
            item.setTextAlignment(3, Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
            self.tree.addTopLevelItem(item)
        for c in range(5):
            self.tree.resizeColumnToContents(c)
        self.tree.setColumnWidth(0, THUMB + 12)
        self.tree.itemDoubleClicked.connect(lambda *_: self.accept())
        first = self.tree.topLevelItem(0)
        if first is not None:
            self.tree.setCurrentItem(first)
        buttons = QDialogButtonBox(
            QDialogButtonBox.StandardButton.Open | QDialogButtonBox.StandardButton.Cancel, self
        )
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        lay = QVBoxLayout(self)
        lay.addWidget(QLabel(f"{len(self.series)} series found. Choose one to open:", self))
        lay.addWidget(self.tree, 1)
        lay.addWidget(buttons)
        self.resize(640, min(560, 160 + 110 * len(self.series)))

    def selected(self) -> Any | None:
        """The chosen ``SeriesInfo`` (``None`` if nothing is selected)."""
        item = self.tree.currentItem()
        if item is None:
            return None
        return self.series[self.tree.indexOfTopLevelItem(item)]
