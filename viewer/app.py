# SPDX-License-Identifier: BSD-3-Clause
"""Start the viewer: the application object, one window, and the headless screenshot mode."""

from __future__ import annotations

import os
import sys
from pathlib import Path

__all__ = ["run"]

#: Seconds ``--screenshot`` waits for the first full frame before giving up.
SCREENSHOT_TIMEOUT = 300.0


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def run(
    path: str | None = None,
    *,
    series: str | None = None,
    screenshot: str | None = None,
    size: tuple[int, int] | None = None,
) -> int:
    """Open the viewer (on ``path`` if given) and run it; return the exit code.

    With ``screenshot``, the window opens (off screen when there is no display), renders
    its first full frame, saves a picture of the whole window (``QWidget.grab``) to that
    file and exits: 0 on success, 1 if the data cannot be opened or rendered.
    """
    if screenshot and not _has_display():
        if not os.environ.get("QT_QPA_PLATFORM"):
            os.environ["QT_QPA_PLATFORM"] = "offscreen"
    from PySide6.QtCore import QTimer, QtMsgType, qInstallMessageHandler
    from PySide6.QtWidgets import QApplication

    from shearcast.viewer.main_window import MainWindow
    from shearcast.viewer.rendering import RenderedFrame
    from shearcast.viewer.worker import RenderRequest

    if os.environ.get("QT_QPA_PLATFORM") == "offscreen":
        # The offscreen platform warns about window-manager hints it has no use for.
        def quiet(kind: QtMsgType, context: object, message: str) -> None:
            if "propagateSizeHints" not in message:
                print(message, file=sys.stderr)

        qInstallMessageHandler(quiet)
    app = QApplication.instance() or QApplication([sys.argv[0] if sys.argv else "shearcast"])
    assert isinstance(app, QApplication)
    app.setApplicationName("shearcast viewer")
    app.setOrganizationName("shearcast")
    win = MainWindow()
    if size is not None:
        win.resize(*size)
    status = {"code": 0}

    if screenshot:
        win.error_dialogs = False
        out = Path(screenshot)

        def fail(message: str) -> None:
            print(f"shearcast view: error: {message}", file=sys.stderr)
            status["code"] = 1
            win.close()
            app.quit()

        def save() -> None:
            if not win.grab().save(str(out)):
                fail(f"cannot write {str(out)!r}")
                return
            print(f"saved {out} ({win.width()}x{win.height()})")
            win.close()
            app.quit()

        def on_frame(request: RenderRequest, frame: RenderedFrame) -> None:
            # The newest full frame of the loaded volume: the window is as the user sees it.
            if request.interactive or request.serial != win.view3d.serial:
                return
            if frame.settings.volume is not win.state.volume:
                return
            QTimer.singleShot(0, save)

        win.view3d.frame_shown.connect(on_frame)
        win.worker.failed.connect(fail)
        win.load_failed.connect(fail)
        QTimer.singleShot(
            int(SCREENSHOT_TIMEOUT * 1000), lambda: fail("timed out waiting for a frame")
        )
        if path is None:
            QTimer.singleShot(100, save)
    win.show()
    if path is not None:
        win.open_path(path, series=series)
    code = app.exec()
    if win.isVisible():
        win.close()
    return status["code"] or int(code)
