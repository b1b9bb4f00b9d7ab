# SPDX-License-Identifier: BSD-3-Clause
"""Opening a path without blocking the UI: header scan, series picker, load, report.

:class:`Loader` runs each step in a :class:`Task` thread behind a cancellable progress
dialog:

1. the header scan (:func:`shearcast.io.list_series`) with a thumbnail per series (its
   middle image, loaded through :func:`shearcast.load` like any other file);
2. the :class:`~shearcast.viewer.series_dialog.SeriesDialog` when there are several series;
3. :func:`shearcast.load` of the chosen series.

The loaders cannot be interrupted half way, so *Cancel* abandons the task: the dialog
closes at once and the result is dropped when it arrives. The problems the geometry report
found (gantry tilt corrected, missing slices, irregular spacing, a partly broken series)
are collected from the scan's planned actions, the volume's ``meta["actions"]`` and the
loader's warnings, and handed on with the volume (``Loader.loaded``), never hidden.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import QObject, Qt, QThread, Signal
from PySide6.QtWidgets import QDialog, QProgressDialog, QWidget

import shearcast
from shearcast.viewer.series_dialog import SeriesDialog
from shearcast.volume import Volume

__all__ = ["Loader", "Task", "is_dicom_input", "scan_with_thumbnails"]

_VOLUME_SUFFIXES = (".nii", ".nii.gz", ".nrrd", ".nhdr", ".mha", ".mhd", ".den", ".npy")


def is_dicom_input(path: str | os.PathLike[str]) -> bool:
    """True for a folder, a DICOMDIR or a file that is not one of the volume formats."""
    p = Path(path)
    if p.is_dir():
        return True
    name = p.name.lower()
    return not any(name.endswith(s) for s in _VOLUME_SUFFIXES)


def _list_series(path: str | os.PathLike[str]) -> list[Any]:
    from shearcast.io import list_series

    return list(list_series(path))


def _thumbnail(info: Any) -> np.ndarray | None:
    files = list(getattr(info, "files", ()) or ())
    if not files:
        return None
    try:
        vol = shearcast.load([files[len(files) // 2]])
    except Exception:  # a thumbnail is a nicety: a series that fails here fails on load too
        return None
    a = vol.array
    return np.asarray(a[a.shape[0] // 2])


def scan_with_thumbnails(path: str | os.PathLike[str]) -> list[tuple[Any, np.ndarray | None]]:
    """The series under ``path`` with a thumbnail each (``[]`` if there are none)."""
    return [(info, _thumbnail(info)) for info in _list_series(path)]


def geometry_problems(series_info: Any | None, volume: Volume, messages: list[str]) -> list[str]:
    """Human-readable geometry problems and what the loader did about them."""
    out: list[str] = []
    if series_info is not None:
        out.extend(str(a) for a in getattr(series_info, "planned_actions", ()) or ())
    for action in volume.meta.get("actions", ()) or ():
        text = str(action.get("what", action)) if isinstance(action, dict) else str(action)
        if text not in out:
            out.append(text)
    for m in messages:
        if m not in out:
            out.append(m)
    return out


class Task(QThread):
    """Run ``fn()`` in a thread; emit ``succeeded((result, warning_messages))`` or ``failed``."""

    succeeded = Signal(object)
    failed = Signal(str)

    def __init__(self, fn: Callable[[], Any], parent: QObject | None = None):
        super().__init__(parent)
        self._fn = fn
        self.cancelled = False

    def run(self) -> None:
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                result = self._fn()
            messages = [str(w.message) for w in caught]
        except Exception as exc:
            if not self.cancelled:
                self.failed.emit(_one_line(exc))
            return
        if not self.cancelled:
            self.succeeded.emit((result, messages))


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text if isinstance(exc, shearcast.ShearcastError) else f"{type(exc).__name__}: {text}"


class Loader(QObject):
    """Open paths in the background; see the module docstring.

    Signals
    -------
    loaded(volume, problems, path)
    failed(message)
    cancelled()
    """

    loaded = Signal(object, object, str)
    failed = Signal(str)
    cancelled = Signal()

    def __init__(self, parent_widget: QWidget):
        super().__init__(parent_widget)
        self._parent = parent_widget
        self._task: Task | None = None
        self._progress: QProgressDialog | None = None
        self._tasks: list[Task] = []  # abandoned tasks, kept alive until they finish
        #: Called instead of showing the series dialog (tests, scripted use): gets the list
        #: of ``(SeriesInfo, thumbnail)`` and returns the chosen SeriesInfo or ``None``.
        self.choose_series: Callable[[list[tuple[Any, np.ndarray | None]]], Any] | None = None
        self.last_dialog: SeriesDialog | None = None

    @property
    def busy(self) -> bool:
        return self._task is not None

    def open(self, path: str | os.PathLike[str], *, series: str | None = None) -> None:
        """Start opening ``path`` (optionally a given series UID)."""
        self.cancel()
        path = str(path)
        if series is not None or not is_dicom_input(path):
            self._load(path, series, None)
            return
        self._start(
            lambda: scan_with_thumbnails(path),
            f"Scanning {Path(path).name or path} …",
            lambda r: self._scanned(path, r),
        )

    def cancel(self) -> None:
        """Abandon the running step (its result is ignored)."""
        if self._task is not None:
            self._task.cancelled = True
            self._task = None
            self._close_progress()
            self.cancelled.emit()

    # -- steps -------------------------------------------------------------------------

    def _start(self, fn: Callable[[], Any], label: str, done: Callable[[Any], None]) -> None:
        task = Task(fn)
        self._task = task
        self._tasks.append(task)
        task.succeeded.connect(lambda r, t=task: self._finished(t, done, r))
        task.failed.connect(lambda msg, t=task: self._failed(t, msg))
        task.finished.connect(lambda t=task: self._tasks.remove(t) if t in self._tasks else None)
        dlg = QProgressDialog(label, "Cancel", 0, 0, self._parent)
        dlg.setWindowTitle("shearcast")
        dlg.setWindowModality(Qt.WindowModality.WindowModal)
        dlg.setMinimumDuration(400)
        dlg.canceled.connect(self.cancel)
        self._progress = dlg
        task.start()

    def _close_progress(self) -> None:
        if self._progress is not None:
            self._progress.canceled.disconnect(self.cancel)
            self._progress.reset()
            self._progress.deleteLater()
            self._progress = None

    def _finished(self, task: Task, done: Callable[[Any], None], result: Any) -> None:
        if task is not self._task or task.cancelled:
            return
        self._task = None
        self._close_progress()
        done(result)

    def _failed(self, task: Task, message: str) -> None:
        if task is not self._task or task.cancelled:
            return
        self._task = None
        self._close_progress()
        self.failed.emit(message)

    def _scanned(self, path: str, result: Any) -> None:
        found, _messages = result
        if not found:
            self.failed.emit(f"no DICOM image series found in {path!r}")
            return
        if len(found) == 1:
            info = found[0][0]
        elif self.choose_series is not None:
            info = self.choose_series(found)
        else:
            dlg = SeriesDialog([f[0] for f in found], [f[1] for f in found], self._parent)
            self.last_dialog = dlg
            info = dlg.selected() if dlg.exec() == QDialog.DialogCode.Accepted else None
        if info is None:
            self.cancelled.emit()
            return
        self._load(path, info.uid, info)

    def _load(self, path: str, series: str | None, info: Any | None) -> None:
        what = (getattr(info, "description", "") or Path(path).name) if info else Path(path).name
        self._start(
            lambda: shearcast.load(path, series=series),
            f"Loading {what} …",
            lambda r: self._loaded(path, info, r),
        )

    def _loaded(self, path: str, info: Any | None, result: Any) -> None:
        volume, messages = result
        self.loaded.emit(volume, geometry_problems(info, volume, messages), path)
