# SPDX-License-Identifier: BSD-3-Clause
"""The viewer's main window: menus, toolbar, docks, status bar, drag and drop, export."""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable
from pathlib import Path

from PySide6.QtCore import QSettings, Qt, QUrl, Signal
from PySide6.QtGui import (
    QAction,
    QActionGroup,
    QCloseEvent,
    QDragEnterEvent,
    QDropEvent,
    QKeySequence,
)
from PySide6.QtWidgets import (
    QComboBox,
    QDialog,
    QDialogButtonBox,
    QDockWidget,
    QDoubleSpinBox,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QMainWindow,
    QMenu,
    QMessageBox,
    QSpinBox,
    QToolButton,
    QVBoxLayout,
    QWidget,
)

from shearcast._version import __version__
from shearcast.errors import ShearcastError
from shearcast.recipe import Recipe
from shearcast.viewer.lighting_panel import LightingPanel
from shearcast.viewer.loading import Loader
from shearcast.viewer.model import ALGORITHMS, MODES, STANDARD_VIEWS, ViewState
from shearcast.viewer.mpr import MPRPanel
from shearcast.viewer.recipes import apply_recipe, recipe_from_state
from shearcast.viewer.rendering import RenderedFrame, available_algorithms, supported_modes
from shearcast.viewer.tf_editor import TFEditor
from shearcast.viewer.view3d import View3D, rgba_to_qimage
from shearcast.viewer.worker import RenderRequest, RenderWorker
from shearcast.volume import Volume

__all__ = ["MainWindow"]

_MAX_RECENT = 8


class ExportDialog(QDialog):
    """Ask for the size of an exported screenshot (the view's size by default)."""

    def __init__(self, view_size: tuple[int, int], parent: QWidget | None = None):
        super().__init__(parent)
        self.setWindowTitle("Export screenshot")
        self.w = QSpinBox(self)
        self.h = QSpinBox(self)
        for box, v in ((self.w, view_size[0]), (self.h, view_size[1])):
            box.setRange(16, 8192)
            box.setValue(v)
            box.setSuffix(" px")
        form = QFormLayout(self)
        form.addRow(QLabel(f"The 3D view is {view_size[0]} x {view_size[1]} pixels.", self))
        form.addRow("Width", self.w)
        form.addRow("Height", self.h)
        buttons = QDialogButtonBox(
            QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel, self
        )
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        form.addRow(buttons)

    def size_wh(self) -> tuple[int, int]:
        return (self.w.value(), self.h.value())


class MainWindow(QMainWindow):
    """The shearcast viewer window.

    Signals
    -------
    volume_loaded(volume)
        A volume was opened and shown.
    exported(path)
        A screenshot was written.
    """

    volume_loaded = Signal(object)
    load_failed = Signal(str)
    exported = Signal(str)

    #: Show load errors in a message box (off for ``shearcast view --screenshot``).
    error_dialogs = True

    def __init__(self, *, settings: QSettings | None = None, parent: QWidget | None = None):
        super().__init__(parent)
        self.settings = settings or QSettings("shearcast", "viewer")
        self.state = ViewState()
        self.worker = RenderWorker()
        self.worker.start()
        self.available = available_algorithms()
        if self.state.algorithm not in self.available and self.available:
            self.state.update(algorithm=self.available[0])
        self.loader = Loader(self)
        self.loader.loaded.connect(self._on_loaded)
        self.loader.failed.connect(self._on_load_failed)
        self.loader.cancelled.connect(
            lambda: self.statusBar().showMessage("Opening cancelled", 4000)
        )
        self.problems: list[str] = []
        self.path: str | None = None
        #: SeriesInfo.uid of the DICOM series shown ("" for a volume file).
        self.series_uid = ""

        # Central area: a banner for load reports above the 3D view.
        self.view3d = View3D(self.state, self.worker, self)
        self.banner = QLabel(self)
        self.banner.setWordWrap(True)
        self.banner.setStyleSheet(
            "QLabel { background: #5a4a12; color: #fff4c2; padding: 6px; border-radius: 3px; }"
        )
        self.banner.hide()
        self.banner_close = QToolButton(self)
        self.banner_close.setText("✕")
        self.banner_close.setToolTip("Hide the load report")
        self.banner_close.clicked.connect(self._hide_banner)
        self.banner_close.hide()
        bar = QHBoxLayout()
        bar.addWidget(self.banner, 1)
        bar.addWidget(self.banner_close, 0, Qt.AlignmentFlag.AlignTop)
        central = QWidget(self)
        lay = QVBoxLayout(central)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(2)
        lay.addLayout(bar)
        lay.addWidget(self.view3d, 1)
        self.setCentralWidget(central)

        # Docks: transfer function and lighting on the right, slices below.
        self.tf_editor = TFEditor(self.state, self)
        self.tf_editor.canvas.drag_started.connect(self.view3d.begin_interaction)
        self.tf_editor.canvas.drag_finished.connect(self.view3d.end_interaction)
        self.lighting = LightingPanel(self.state, self)
        self.mpr = MPRPanel(self.state, self)
        self.tf_dock = self._dock(
            "Transfer function", self.tf_editor, Qt.DockWidgetArea.RightDockWidgetArea
        )
        self.light_dock = self._dock(
            "Lighting", self.lighting, Qt.DockWidgetArea.RightDockWidgetArea
        )
        self.mpr_dock = self._dock("Slices", self.mpr, Qt.DockWidgetArea.BottomDockWidgetArea)

        self._build_toolbar()
        self._build_menus()
        self.frame_label = QLabel("No volume", self)
        self.compare_label = QLabel("", self)
        self.frame_label.setToolTip("Frame time of the active algorithm (last frame)")
        self.compare_label.setToolTip(
            "Frame time of the other algorithm on the same view, rendered when the viewer is idle"
        )
        self.statusBar().addPermanentWidget(self.frame_label)
        self.statusBar().addPermanentWidget(self.compare_label)
        self.last_frame: RenderedFrame | None = None
        self.compare_ms: dict[str, float] = {}
        self.view3d.frame_shown.connect(self._on_frame)
        self.worker.comparison_ready.connect(self._on_comparison)
        self.worker.failed.connect(self._on_render_failed)
        self.worker.export_ready.connect(self._on_export_ready)
        self.state.subscribe(self._on_state)
        self.setAcceptDrops(True)
        self.resize(1280, 860)
        self._update_title()
        self._sync_controls()
        self._enable_volume_actions()

    # -- construction ------------------------------------------------------------------

    def _dock(self, title: str, widget: QWidget, area: Qt.DockWidgetArea) -> QDockWidget:
        dock = QDockWidget(title, self)
        dock.setObjectName(title)
        dock.setWidget(widget)
        self.addDockWidget(area, dock)
        return dock

    def _build_toolbar(self) -> None:
        tb = self.addToolBar("Render")
        tb.setObjectName("render toolbar")
        self.algorithm_box = QComboBox(self)
        self.algorithm_box.setToolTip("Rendering algorithm (Ctrl+1 shear-warp, Ctrl+2 ray casting)")
        for name, label in ALGORITHMS.items():
            self.algorithm_box.addItem(label, name)
            if name not in self.available:
                item = self.algorithm_box.model().item(self.algorithm_box.count() - 1)  # type: ignore[attr-defined]
                item.setEnabled(False)
                item.setToolTip(f"{label} is not available in this build")
        self.algorithm_box.activated.connect(
            lambda i: self.set_algorithm(str(self.algorithm_box.itemData(i)))
        )
        self.mode_box = QComboBox(self)
        self.mode_box.setToolTip("Compositing mode")
        for name, label in MODES.items():
            self.mode_box.addItem(label, name)
        self.mode_box.activated.connect(lambda i: self.set_mode(str(self.mode_box.itemData(i))))
        self.iso_box = QDoubleSpinBox(self)
        self.iso_box.setRange(-1e6, 1e6)
        self.iso_box.setDecimals(0)
        self.iso_box.setSingleStep(25)
        self.iso_box.setKeyboardTracking(False)
        self.iso_box.setToolTip("Isosurface threshold (value units, HU for CT)")
        self.iso_box.valueChanged.connect(lambda v: self.state.update(iso_value=float(v)))
        tb.addWidget(QLabel(" Algorithm ", self))
        tb.addWidget(self.algorithm_box)
        tb.addWidget(QLabel("  Mode ", self))
        tb.addWidget(self.mode_box)
        tb.addWidget(QLabel("  Threshold ", self))
        tb.addWidget(self.iso_box)
        tb.addSeparator()

    def _build_menus(self) -> None:
        mb = self.menuBar()
        file = mb.addMenu("&File")
        self._action(
            file,
            "Open &Folder…",
            self.open_folder_dialog,
            QKeySequence.StandardKey.Open,
            "Open a folder of DICOM files (searched recursively)",
        )
        self._action(
            file,
            "Open &File…",
            self.open_file_dialog,
            "Ctrl+Shift+O",
            "Open a DICOM file or a NIfTI/NRRD/MHA/.den/.npy volume",
        )
        self._action(
            file,
            "Open &DICOMDIR…",
            self.open_dicomdir_dialog,
            None,
            "Open the series listed in a DICOMDIR",
        )
        self.recent_menu = file.addMenu("Open &Recent")
        self._fill_recent()
        file.addSeparator()
        self.export_action = self._action(
            file,
            "&Export Screenshot…",
            self.export_dialog,
            "Ctrl+E",
            "Render the 3D view off screen at its size or a larger one and save it",
        )
        file.addSeparator()
        self.save_recipe_action = self._action(
            file,
            "Save View as &Recipe…",
            self.save_recipe_dialog,
            "Ctrl+Shift+S",
            "Save the series, transfer function, algorithm, mode, lighting, camera and view "
            "size as a render recipe (shearcast render --recipe FILE)",
        )
        self.open_recipe_action = self._action(
            file,
            "Open Re&cipe…",
            self.open_recipe_dialog,
            "Ctrl+Shift+R",
            "Apply a render recipe's camera, transfer function, algorithm, mode and lighting "
            "to the current volume",
        )
        file.addSeparator()
        self._action(
            file,
            "Save Transfer Function…",
            self.tf_editor.save_dialog,
            "Ctrl+S",
            "Save the transfer function as JSON",
        )
        self._action(
            file,
            "Load Transfer Function…",
            self.tf_editor.load_dialog,
            "Ctrl+L",
            "Load a transfer function from JSON",
        )
        file.addSeparator()
        self._action(file, "&Quit", self.close, QKeySequence.StandardKey.Quit, "Quit the viewer")

        view = mb.addMenu("&View")
        labels = {
            "anterior": "&Anterior",
            "posterior": "&Posterior",
            "left": "&Left",
            "right": "&Right",
            "superior": "&Superior",
            "inferior": "&Inferior",
        }
        for name, key in STANDARD_VIEWS.items():
            self._action(
                view,
                labels[name],
                functools.partial(self.state.standard_view, name),
                key,
                f"Look at the patient's {name} side",
            )
        self._action(
            view,
            "Reset &Camera",
            self.state.reset_camera,
            "Home",
            "Anterior view at zoom 1 (also: double-click the view)",
        )
        view.addSeparator()
        self.perspective_action = self._action(
            view,
            "P&erspective Projection",
            None,
            "Ctrl+P",
            "Toggle parallel/perspective projection",
        )
        self.perspective_action.setCheckable(True)
        self.perspective_action.toggled.connect(
            lambda on: self.state.set_projection("perspective" if on else "parallel")
        )
        view.addSeparator()
        for dock in (self.tf_dock, self.light_dock, self.mpr_dock):
            view.addAction(dock.toggleViewAction())

        render = mb.addMenu("&Render")
        self.algorithm_actions = self._choices(
            render, ALGORITHMS, self.set_algorithm, "Ctrl+{}", "Render with {}"
        )
        for a in self.algorithm_actions.actions():
            a.setEnabled(a.data() in self.available)
        render.addSeparator()
        self.mode_actions = self._choices(
            render, MODES, self.set_mode, "Alt+{}", "Compositing mode: {}"
        )

        help_ = mb.addMenu("&Help")
        self._action(
            help_,
            "&Controls",
            self._show_controls,
            QKeySequence.StandardKey.HelpContents,
            "Mouse and keyboard controls",
        )
        self._action(help_, "&About shearcast", self._show_about, None, "Version and licence")

    def _choices(
        self,
        menu: QMenu,
        items: dict[str, str],
        slot: Callable[[str], None],
        shortcut: str,
        tip: str,
    ) -> QActionGroup:
        """Checkable actions, one per ``name: label`` item, numbered shortcuts."""
        group = QActionGroup(self)
        for i, (name, label) in enumerate(items.items(), start=1):
            a = self._action(
                menu, label, functools.partial(slot, name), shortcut.format(i), tip.format(label)
            )
            a.setCheckable(True)
            a.setData(name)
            group.addAction(a)
        return group

    def _action(
        self,
        menu: QMenu,
        text: str,
        slot: Callable[[], object] | None,
        shortcut: str | QKeySequence.StandardKey | None,
        tip: str,
    ) -> QAction:
        a = QAction(text, self)
        if isinstance(shortcut, str):
            a.setShortcut(QKeySequence(shortcut))
        elif shortcut is not None:
            a.setShortcut(QKeySequence(shortcut))
        a.setToolTip(tip)
        a.setStatusTip(tip)
        if slot is not None:
            a.triggered.connect(functools.partial(_call, slot))
        menu.addAction(a)
        return a

    # -- state -> widgets --------------------------------------------------------------

    def _on_state(self, changed: set[str]) -> None:
        if changed & {"algorithm", "mode", "iso_value", "camera"}:
            self._sync_controls()
        if changed & {"volume", "algorithm"}:
            self.compare_ms.clear()
            self.compare_label.setText("")
        if "volume" in changed:
            self._update_title()
            self._enable_volume_actions()

    def _enable_volume_actions(self) -> None:
        has = self.state.volume is not None
        for a in (self.export_action, self.save_recipe_action, self.open_recipe_action):
            a.setEnabled(has)

    def _sync_controls(self) -> None:
        s = self.state
        self.algorithm_box.setCurrentIndex(self.algorithm_box.findData(s.algorithm))
        self.mode_box.setCurrentIndex(self.mode_box.findData(s.mode))
        self.iso_box.blockSignals(True)
        self.iso_box.setValue(s.iso_value)
        self.iso_box.blockSignals(False)
        self.iso_box.setEnabled(s.mode == "isosurface")
        for a in self.algorithm_actions.actions():
            a.setChecked(a.data() == s.algorithm)
        for a in self.mode_actions.actions():
            a.setChecked(a.data() == s.mode)
        self.perspective_action.blockSignals(True)
        self.perspective_action.setChecked(s.camera.projection == "perspective")
        self.perspective_action.blockSignals(False)

    def _update_title(self) -> None:
        vol = self.state.volume
        if vol is None:
            self.setWindowTitle("shearcast viewer")
            return
        desc = vol.meta.get("description") or (Path(self.path).name if self.path else "volume")
        nz, ny, nx = vol.shape
        self.setWindowTitle(f"{desc} ({vol.modality}, {nx}x{ny}x{nz}) — shearcast viewer")

    # -- actions -----------------------------------------------------------------------

    def set_algorithm(self, name: str) -> None:
        """Switch the rendering algorithm (``"shear-warp"`` or ``"ray-cast"``).

        A mode the new algorithm does not render falls back to composite, with a message.
        """
        if name not in self.available:
            self.statusBar().showMessage(f"{ALGORITHMS.get(name, name)} is not available", 4000)
            self._sync_controls()
            return
        if self.state.mode not in supported_modes(name):
            self.statusBar().showMessage(
                f"{ALGORITHMS[name]} does not render {MODES[self.state.mode]}; using composite",
                6000,
            )
            self.state.update(algorithm=name, mode="composite")
        else:
            self.state.update(algorithm=name)

    def set_mode(self, name: str) -> None:
        """Switch the compositing mode.

        A mode the active algorithm does not render switches to one that does (ray casting
        renders every mode), with a message.
        """
        algorithm = self.state.algorithm
        if name not in supported_modes(algorithm):
            other = next((a for a in self.available if name in supported_modes(a)), None)
            if other is None:
                self.statusBar().showMessage(f"No algorithm renders {MODES[name]}", 6000)
                self._sync_controls()
                return
            self.statusBar().showMessage(
                f"{MODES[name]} is rendered by {ALGORITHMS[other]} "
                f"({ALGORITHMS[algorithm]} does not render it)",
                6000,
            )
            self.state.update(mode=name, algorithm=other)
        else:
            self.state.update(mode=name)

    def open_path(self, path: str | os.PathLike[str], *, series: str | None = None) -> None:
        """Open a folder, file or DICOMDIR in the background."""
        self.statusBar().showMessage(f"Opening {path} …")
        self.loader.open(path, series=series)

    def open_folder_dialog(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Open DICOM folder", self._last_dir())
        if path:
            self.open_path(path)

    def open_file_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(
            self,
            "Open file",
            self._last_dir(),
            "Volumes (*.dcm *.nii *.nii.gz *.nrrd *.nhdr *.mha *.mhd *.den *.npy DICOMDIR);;"
            "All files (*)",
        )
        if path:
            self.open_path(path)

    def open_dicomdir_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(
            self, "Open DICOMDIR", self._last_dir(), "DICOMDIR (DICOMDIR);;All files (*)"
        )
        if path:
            self.open_path(path)

    def _last_dir(self) -> str:
        recent = self.recent()
        return str(Path(recent[0]).parent) if recent else str(Path.home())

    # -- recent files ------------------------------------------------------------------

    def recent(self) -> list[str]:
        value = self.settings.value("recent", [])
        if isinstance(value, str):
            return [value]
        if isinstance(value, list | tuple):
            return [str(v) for v in value]
        return []

    def _add_recent(self, path: str) -> None:
        items = [path] + [p for p in self.recent() if p != path]
        self.settings.setValue("recent", items[:_MAX_RECENT])
        self._fill_recent()

    def _fill_recent(self) -> None:
        self.recent_menu.clear()
        items = self.recent()
        for i, path in enumerate(items, start=1):
            a = self.recent_menu.addAction(f"&{i} {path}")
            a.triggered.connect(lambda _c=False, p=path: self.open_path(p))
        self.recent_menu.setEnabled(bool(items))

    # -- loading -----------------------------------------------------------------------

    def _on_loaded(self, volume: Volume, problems: list[str], path: str, series_uid: str) -> None:
        self.path = path
        self.series_uid = series_uid
        self.problems = list(problems)
        self.state.set_volume(volume)
        self._add_recent(path)
        nz, ny, nx = volume.shape
        dz, dy, dx = volume.spacing
        self.statusBar().showMessage(
            f"Opened {path}: {nx}x{ny}x{nz}, {dx:.3g}x{dy:.3g}x{dz:.3g} mm", 8000
        )
        if problems:
            self.banner.setText("Geometry report: " + " · ".join(problems))
            self.banner.show()
            self.banner_close.show()
        else:
            self._hide_banner()
        self.volume_loaded.emit(volume)

    def _hide_banner(self) -> None:
        self.banner.hide()
        self.banner_close.hide()

    def _on_load_failed(self, message: str) -> None:
        self.statusBar().showMessage("Could not open the data", 8000)
        self.load_failed.emit(message)
        if self.error_dialogs:
            QMessageBox.critical(self, "Cannot open", message)

    # -- frames and status bar ---------------------------------------------------------

    def _on_frame(self, request: RenderRequest, frame: RenderedFrame) -> None:
        self.last_frame = frame
        label = ALGORITHMS.get(frame.settings.algorithm, frame.settings.algorithm)
        w, h = frame.size
        extra = ", dragging" if request.interactive else ""
        self.frame_label.setText(f"{label}: {frame.milliseconds:.0f} ms ({w}x{h}{extra})")
        if not request.interactive:
            self.compare_label.setText(self.compare_label.text().replace("same view", "last view"))

    def _on_comparison(self, algorithm: str, ms: float, serial: int) -> None:
        self.compare_ms[algorithm] = ms
        label = ALGORITHMS.get(algorithm, algorithm)
        if math.isnan(ms):
            self.compare_label.setText(f"  |  {label} does not render this view")
        else:
            self.compare_label.setText(f"  |  {label} on the same view: {ms:.0f} ms")

    def _on_render_failed(self, message: str) -> None:
        self.statusBar().showMessage(f"Render failed: {message}", 10000)

    # -- export ------------------------------------------------------------------------

    def export_dialog(self) -> None:
        """Ask for a size and a file, then render off screen and save."""
        if self.state.volume is None:
            return
        dlg = ExportDialog(self.view3d.view_size(), self)
        if dlg.exec() != QDialog.DialogCode.Accepted:
            return
        path, _ = QFileDialog.getSaveFileName(
            self, "Export screenshot", "shearcast.png", "PNG (*.png);;JPEG (*.jpg);;TIFF (*.tif)"
        )
        if path:
            self.export_screenshot(path, dlg.size_wh())

    def export_screenshot(
        self, path: str | os.PathLike[str], size: tuple[int, int] | None = None
    ) -> None:
        """Render the 3D view at ``size`` (default: the view's) off screen and save it.

        The frame is rendered by the library in the worker thread, not grabbed from the
        screen; ``exported(path)`` follows.
        """
        settings = self.state.frame()
        if settings is None:
            return
        wh = size or self.view3d.view_size()
        self.statusBar().showMessage(f"Rendering {wh[0]}x{wh[1]} screenshot …")
        self.worker.export(settings, wh, functools.partial(self._save_export, path=str(path)))

    def _on_export_ready(self, frame: RenderedFrame, done: Callable[[RenderedFrame], None]) -> None:
        done(frame)

    def _save_export(self, frame: RenderedFrame, path: str) -> None:
        img = rgba_to_qimage(frame.image)
        if not img.save(path):
            QMessageBox.critical(self, "Export screenshot", f"Cannot write {path}")
            return
        self.statusBar().showMessage(f"Saved {path} ({frame.size[0]}x{frame.size[1]})", 8000)
        self.exported.emit(path)

    # -- recipes -----------------------------------------------------------------------

    def current_recipe(self, *, size: tuple[int, int] | None = None, name: str = "") -> Recipe:
        """The render recipe of what the 3D view shows, at ``size`` (default: the view's)."""
        return recipe_from_state(
            self.state,
            series=self.series_uid or None,
            size=size or self.view3d.view_size(),
            name=name,
        )

    def save_recipe(
        self, path: str | os.PathLike[str], *, size: tuple[int, int] | None = None
    ) -> Recipe:
        """Write :meth:`current_recipe` to ``path`` (JSON, atomically) and return it."""
        desc = ""
        if self.state.volume is not None:
            desc = str(self.state.volume.meta.get("description") or "")
        recipe = self.current_recipe(size=size, name=f"shearcast viewer: {desc}".strip(": "))
        recipe.save(path)
        self.statusBar().showMessage(f"Saved recipe {path}", 8000)
        return recipe

    def open_recipe(self, path: str | os.PathLike[str]) -> Recipe:
        """Apply the recipe in ``path`` to the current volume; return it.

        Its camera (the first view), transfer function, algorithm, mode, iso value, shading
        and lighting are applied; what the viewer cannot show is named in the status bar.
        """
        recipe = Recipe.load(path)
        notes = apply_recipe(self.state, recipe, algorithms=self.available)
        self._sync_controls()
        msg = f"Applied recipe {Path(path).name}"
        self.statusBar().showMessage(msg + (f" ({'; '.join(notes)})" if notes else ""), 10000)
        return recipe

    def save_recipe_dialog(self) -> None:
        if self.state.volume is None:
            return
        path, _ = QFileDialog.getSaveFileName(
            self, "Save view as recipe", "recipe.json", "Recipe (*.json)"
        )
        if path:
            try:
                self.save_recipe(path)
            except (OSError, ShearcastError) as exc:
                QMessageBox.critical(self, "Save view as recipe", f"Cannot save {path}:\n{exc}")

    def open_recipe_dialog(self) -> None:
        if self.state.volume is None:
            return
        path, _ = QFileDialog.getOpenFileName(
            self, "Open recipe", self._last_dir(), "Recipe (*.json);;All files (*)"
        )
        if path:
            try:
                self.open_recipe(path)
            except (OSError, ShearcastError) as exc:
                QMessageBox.warning(self, "Open recipe", f"Cannot apply {path}:\n{exc}")

    # -- help --------------------------------------------------------------------------

    def _show_controls(self) -> None:
        QMessageBox.information(
            self,
            "Controls",
            "3D view: left-drag rotates, wheel zooms, right- or middle-drag pans, "
            "double-click resets.\nKeys A, P, L, R, S, I: anterior, posterior, left, right, "
            "superior, inferior views. Ctrl+P: perspective.\nCtrl+1/Ctrl+2: shear-warp/ray "
            "casting. Alt+1..5: composite, MIP, MinIP, average, isosurface.\n"
            "Transfer function: drag points, double-click adds, right-click removes; click a "
            "colour stop to pick its colour.\nSlices: click to move the cursor, wheel pages.",
        )

    def _show_about(self) -> None:
        QMessageBox.about(
            self,
            "About shearcast",
            f"shearcast {__version__}\nCPU volume rendering of CT and MR series with "
            "shear-warp and ray casting.\nBSD-3-Clause licence.",
        )

    # -- drag and drop -----------------------------------------------------------------

    def dragEnterEvent(self, event: QDragEnterEvent) -> None:
        if any(u.isLocalFile() for u in event.mimeData().urls()):
            event.acceptProposedAction()

    def dropEvent(self, event: QDropEvent) -> None:
        urls: list[QUrl] = [u for u in event.mimeData().urls() if u.isLocalFile()]
        if urls:
            event.acceptProposedAction()
            self.open_path(urls[0].toLocalFile())

    def closeEvent(self, event: QCloseEvent) -> None:
        self.loader.cancel()
        self.worker.stop()
        super().closeEvent(event)


def _call(slot: Callable[[], object], _checked: bool = False) -> None:
    slot()
