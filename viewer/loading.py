# SPDX-License-Identifier: BSD-3-Clause
"""Opening a path without blocking the UI: header scan, series picker, decode, report.

:class:`Loader` runs each step in a :class:`Task` thread behind a cancellable progress
dialog whose label shows the stage the thread has reached:

1. the header scan (:func:`shearcast.io.scan`): "Scanned N files, M series";
2. with several series, a thumbnail per series (its middle image) and the
   :class:`~shearcast.viewer.series_dialog.SeriesDialog`;
3. "Decoding N images …": :func:`shearcast.io.dicom.load_series` of the chosen series
   (the scan is not repeated). With one series, steps 1 and 3 run in the same thread.

Volume files (NIfTI, NRRD, ...) are read by :func:`shearcast.load` in one stage.

*Cancel* closes the dialog at once and the result is dropped when it arrives. Between
stages cancelling is real: a scan cancelled before it ends never starts the decode. The
scan and the decode themselves cannot be interrupted (the loaders take no progress or
cancel callback), so a cancelled decode finishes in the background and its volume is
thrown away. The problems the geometry report found (gantry tilt corrected, missing
slices, irregular spacing, a partly broken series) are collected from the scan's planned
actions, the volume's ``meta["actions"]`` and the loader's warnings, and handed on with
the volume (``Loader.loaded``), never hidden.
"""

from __future__ import annotations

import dataclasses
import functools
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

__all__ = ["Cancelled", "Loader", "Task", "is_dicom_input", "scan_with_thumbnails"]

Report = Callable[[str], None]

_VOLUME_SUFFIXES = (".nii", ".nii.gz", ".nrrd", ".nhdr", ".mha", ".mhd", ".den", ".npy")


def is_dicom_input(path: str | os.PathLike[str]) -> bool:
    """True for a folder, a DICOMDIR or a file that is not one of the volume formats."""
    p = Path(path)
    if p.is_dir():
        return True
    name = p.name.lower()
    return not any(name.endswith(s) for s in _VOLUME_SUFFIXES)


def _scan(path: str | os.PathLike[str]) -> Any:
    from shearcast.io import scan

    return scan(path)


def _decode(info: Any) -> Volume:
    from shearcast.io.dicom import load_series

    return load_series(info)


def _list_series(path: str | os.PathLike[str]) -> list[Any]:
    return list(_scan(path).series)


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


class Cancelled(Exception):
    """Raised by a task's ``report`` once the task was cancelled: the task stops there."""


class Task(QThread):
    """Run ``fn(report)`` in a thread; emit ``succeeded((result, warning_messages))`` or ``failed``.

    ``fn`` calls ``report(text)`` at the start of each stage: the text goes to
    ``progress(text)``, and once the task is cancelled ``report`` raises
    :class:`Cancelled`, so no later stage starts.
    """

    succeeded = Signal(object)
    failed = Signal(str)
    progress = Signal(str)

    def __init__(self, fn: Callable[[Report], Any], parent: QObject | None = None):
        super().__init__(parent)
        self._fn = fn
        self.cancelled = False

    def report(self, text: str) -> None:
        """Announce a stage (worker thread); raise :class:`Cancelled` if cancelled."""
        if self.cancelled:
            raise Cancelled
        self.progress.emit(text)

    def run(self) -> None:
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                result = self._fn(self.report)
            messages = [str(w.message) for w in caught]
        except Cancelled:
            return
        except Exception as exc:
            if not self.cancelled:
                self.failed.emit(_one_line(exc))
            return
        if not self.cancelled:
            self.succeeded.emit((result, messages))


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text if isinstance(exc, shearcast.ShearcastError) else f"{type(exc).__name__}: {text}"


@dataclasses.dataclass(frozen=True)
class _Decoded:
    info: Any  # SeriesInfo
    volume: Volume


def _scan_stage(path: str, series: str | None, report: Report) -> Any:
    """Scan; decode the series when it is known (or the only one), else make thumbnails.

    Returns a :class:`_Decoded`, or the ``[(SeriesInfo, thumbnail)]`` for the picker.
    """
    from shearcast.io.dicom import select_series

    report("Scanning the DICOM headers …")
    result = _scan(path)
    scanned = f"Scanned {result.n_files} files, {len(result.series)} series"
    if series is None and len(result.series) > 1:
        report(f"{scanned} · reading thumbnails …")
        return [(info, _thumbnail(info)) for info in result.series]
    # One series (or the one asked for); no series at all raises the loader's own error.
    info = select_series(result, series)
    report(f"{scanned} · decoding {info.n_images} images …")
    return _Decoded(info, _decode(info))


def _decode_stage(info: Any, report: Report) -> _Decoded:
    report(f"Decoding {info.n_images} images …")
    return _Decoded(info, _decode(info))


def _read_stage(path: str, series: str | None, report: Report) -> _Decoded:
    report("Reading the volume file …")
    return _Decoded(None, shearcast.load(path, series=series))


class Loader(QObject):
    """Open paths in the background; see the module docstring.

    Signals
    -------
    loaded(volume, problems, path, series_uid)
        ``series_uid`` is the :attr:`SeriesInfo.uid` of a DICOM series, ``""`` for a
        volume file.
    failed(message)
    cancelled()
    progress(text)
        The running step reached a new stage ("Scanned 28 files, 1 series · decoding …").
    """

    loaded = Signal(object, object, str, str)
    failed = Signal(str)
    cancelled = Signal()
    progress = Signal(str)

    def __init__(self, parent_widget: QWidget):
        super().__init__(parent_widget)
        self._parent = parent_widget
        self._task: Task | None = None
        self._progress: QProgressDialog | None = None
        self._title = ""
        self._tasks: list[Task] = []  # started tasks, kept alive until they finish
        #: Called instead of showing the series dialog (tests, scripted use): gets the list
        #: of ``(SeriesInfo, thumbnail)`` and returns the chosen SeriesInfo or ``None``.
        self.choose_series: Callable[[list[tuple[Any, np.ndarray | None]]], Any] | None = None
        self.last_dialog: SeriesDialog | None = None

    @property
    def busy(self) -> bool:
        """True while a step runs that has not been cancelled."""
        return self._task is not None

    @property
    def threads_running(self) -> int:
        """Task threads still running, cancelled ones included (they cannot be stopped)."""
        return len(self._tasks)

    def progress_text(self) -> str:
        """The progress dialog's label ("" when no step runs)."""
        return self._progress.labelText() if self._progress is not None else ""

    def open(self, path: str | os.PathLike[str], *, series: str | None = None) -> None:
        """Start opening ``path`` (optionally a given series UID)."""
        self.cancel()
        path = str(path)
        name = Path(path).name or path
        if is_dicom_input(path):
            self._start(
                functools.partial(_scan_stage, path, series),
                f"Opening {name}",
                lambda r: self._scanned(path, r),
            )
        else:
            self._start(
                functools.partial(_read_stage, path, series),
                f"Opening {name}",
                lambda r: self._loaded(path, r),
            )

    def cancel(self) -> None:
        """Abandon the running step: no later stage starts, a result is dropped."""
        if self._task is not None:
            self._task.cancelled = True
            self._task = None
            self._close_progress()
            self.cancelled.emit()

    # -- steps -------------------------------------------------------------------------

    def _start(self, fn: Callable[[Report], Any], title: str, done: Callable[[Any], None]) -> None:
        task = Task(fn)
        self._task = task
        self._tasks.append(task)
        task.progress.connect(lambda text, t=task: self._on_progress(t, text))
        task.succeeded.connect(lambda r, t=task: self._finished(t, done, r))
        task.failed.connect(lambda msg, t=task: self._failed(t, msg))
        task.finished.connect(lambda t=task: self._tasks.remove(t) if t in self._tasks else None)
        self._title = title
        dlg = QProgressDialog(f"{title} …", "Cancel", 0, 0, self._parent)
        dlg.setWindowTitle("shearcast")
        dlg.setWindowModality(Qt.WindowModality.WindowModal)
        dlg.setMinimumDuration(400)
        dlg.canceled.connect(self.cancel)
        self._progress = dlg
        task.start()

    def _on_progress(self, task: Task, text: str) -> None:
        if task is not self._task or task.cancelled:
            return
        if self._progress is not None:
            self._progress.setLabelText(f"{self._title}\n{text}")
        self.progress.emit(text)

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
        value, messages = result
        if isinstance(value, _Decoded):
            self._loaded(path, (value, messages))
            return
        found = value
        if self.choose_series is not None:
            info = self.choose_series(found)
        else:
            dlg = SeriesDialog([f[0] for f in found], [f[1] for f in found], self._parent)
            self.last_dialog = dlg
            info = dlg.selected() if dlg.exec() == QDialog.DialogCode.Accepted else None
        if info is None:
            self.cancelled.emit()
            return
        what = getattr(info, "description", "") or Path(path).name
        self._start(
            functools.partial(_decode_stage, info),
            f"Loading {what}",
            lambda r: self._loaded(path, r),
        )

    def _loaded(self, path: str, result: tuple[_Decoded, list[str]]) -> None:
        decoded, messages = result
        info, volume = decoded.info, decoded.volume
        problems = geometry_problems(info, volume, messages)
        self.loaded.emit(volume, problems, path, str(info.uid) if info is not None else "")
