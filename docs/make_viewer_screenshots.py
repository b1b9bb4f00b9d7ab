# SPDX-License-Identifier: BSD-3-Clause
"""Make the screenshots of docs/viewer.md with the real viewer under Xvfb::

    xvfb-run -a -s "-screen 0 1600x1000x24" \\
        .venv-dev/bin/python docs/make_viewer_screenshots.py [NAME ...]

Each picture is the window (or dialog) as ``QWidget.grab`` draws it, saved as a palette PNG
to stay small; an open menu is drawn onto the window's picture where it pops up. With NAMEs
(``main``, ``file_menu``, ``mip``, ...) only those pictures are written.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from PIL import Image
from PySide6.QtCore import QEvent, QPointF, Qt
from PySide6.QtGui import QMouseEvent, QPainter, QPixmap
from PySide6.QtWidgets import QApplication, QDialog, QMenu, QWidget

from shearcast.viewer.main_window import MainWindow
from shearcast.viewer.series_dialog import SeriesDialog

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "images"
CT = ROOT / "sample_data/ct_head_phantom_philips/dicom"
MR = ROOT / "sample_data/mr_brain_t1_siemens_sag/dicom"
TILT = ROOT.parent / "shared/data/ct_head_ge_tilt/dicom"
ONLY = set(sys.argv[1:])


def pump(app: QApplication, cond: Callable[[], bool], timeout: float = 120.0) -> None:
    end = time.perf_counter() + timeout
    while not cond():
        app.processEvents()
        if time.perf_counter() > end:
            raise TimeoutError("viewer did not answer in time")
        time.sleep(0.005)


def settle(app: QApplication, win: MainWindow) -> None:
    """Wait for the full frame of the current state and the comparison render."""

    def done() -> bool:
        f = win.view3d.frame
        return (
            f is not None
            and f.settings == win.state.frame()
            and f.size == win.view3d.view_size()
            and win.worker.is_idle()
        )

    pump(app, done)
    if win.worker.compare_enabled:
        t = time.perf_counter()
        pump(app, lambda: "same view" in win.compare_label.text() or time.perf_counter() - t > 8)
    for _ in range(10):
        app.processEvents()


def save(widget: QWidget | QPixmap, name: str) -> None:
    if ONLY and name not in ONLY:
        return
    path = OUT / f"viewer_{name}.png"
    tmp = path.with_suffix(".tmp.png")
    (widget if isinstance(widget, QPixmap) else widget.grab()).save(str(tmp))
    with Image.open(tmp) as im:
        im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(
            path, optimize=True
        )
    tmp.unlink()
    print(f"{path.relative_to(ROOT)}: {path.stat().st_size // 1024} KB")


def grab_with_menu(app: QApplication, win: MainWindow, title: str, active: str) -> QPixmap:
    """The window with its menu ``title`` open and the item starting with ``active`` lit."""
    bar = win.menuBar()
    action = next(a for a in bar.actions() if a.text().replace("&", "") == title)
    menu = action.menu()
    assert isinstance(menu, QMenu)
    bar.setActiveAction(action)
    item = next(a for a in menu.actions() if a.text().replace("&", "").startswith(active))
    menu.setActiveAction(item)
    for _ in range(20):
        app.processEvents()
    picture = win.grab()
    painter = QPainter(picture)
    painter.drawPixmap(win.mapFromGlobal(menu.mapToGlobal(menu.rect().topLeft())), menu.grab())
    painter.end()
    menu.hide()
    for _ in range(5):
        app.processEvents()
    return picture


def open_and_wait(app: QApplication, win: MainWindow, path: Path) -> None:
    win.state.volume = None
    win.open_path(path)
    pump(app, lambda: win.state.volume is not None and not win.loader.busy)
    settle(app, win)


def main() -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    app = QApplication.instance() or QApplication(sys.argv[:1])
    assert isinstance(app, QApplication)
    win = MainWindow()
    win.resize(1280, 860)
    win.show()

    # 1. The sample CT as it opens: ct-bone, shear-warp, slices, status bar comparison.
    open_and_wait(app, win, CT)
    win.state.update(camera=win.state.camera.orbit(-30, 15))
    settle(app, win)
    save(win, "main")
    # The File menu: the view saved as a render recipe, or a recipe applied to it.
    save(grab_with_menu(app, win, "File", "Save View as Recipe"), "file_menu")

    # 2. Transfer-function editing: soft-tissue preset, one point dragged higher.
    win.state.apply_preset("ct-soft-tissue")
    canvas = win.tf_editor.canvas
    p = canvas.opacity_point_pos(1)
    for kind, q, b in (
        (QEvent.Type.MouseButtonPress, p, Qt.MouseButton.LeftButton),
        (QEvent.Type.MouseMove, p + QPointF(0, -30), Qt.MouseButton.NoButton),
        (QEvent.Type.MouseButtonRelease, p + QPointF(0, -30), Qt.MouseButton.LeftButton),
    ):
        held = (
            Qt.MouseButton.LeftButton
            if kind != QEvent.Type.MouseButtonRelease
            else Qt.MouseButton.NoButton
        )
        QApplication.sendEvent(
            canvas, QMouseEvent(kind, q, q, b, held, Qt.KeyboardModifier.NoModifier)
        )
    settle(app, win)
    save(win, "transfer_function")

    # 3. MIP with ray casting, seen from the left.
    win.state.apply_preset("mip")
    win.set_algorithm("ray-cast")
    win.set_mode("mip")
    win.state.standard_view("left")
    settle(app, win)
    save(win, "mip")

    # 4. Isosurface at 300 HU, perspective, from above and in front.
    win.state.apply_preset("ct-bone")
    win.set_mode("isosurface")
    win.state.update(iso_value=300.0)
    win.state.update(camera=win.state.camera.orbit(-120, 25))
    win.state.set_projection("perspective")
    settle(app, win)
    save(win, "isosurface")

    # 5. MPR: soft-tissue window, cursor moved; the 3D view marks the cursor.
    win.set_mode("composite")
    win.set_algorithm("shear-warp")
    win.state.reset_camera()
    win.state.set_projection("parallel")
    win.mpr.set_window_preset("soft tissue")
    win.state.update(cursor=(12, 300, 200))
    settle(app, win)
    save(win, "mpr")

    # 6. Series picker on a folder holding the sample CT and MR.
    with tempfile.TemporaryDirectory() as tmp:
        mixed = Path(tmp) / "study"
        shutil.copytree(CT, mixed / "ct")
        shutil.copytree(MR, mixed / "mr")
        shown: list[SeriesDialog] = []

        def fake_exec(dlg: SeriesDialog) -> int:
            dlg.show()
            for _ in range(20):
                app.processEvents()
            save(dlg, "series_picker")
            shown.append(dlg)
            for r in range(dlg.tree.topLevelItemCount()):
                item = dlg.tree.topLevelItem(r)
                if item is not None and item.text(1) == "MR":
                    dlg.tree.setCurrentItem(item)
            return int(QDialog.DialogCode.Accepted)

        SeriesDialog.exec = fake_exec  # type: ignore[method-assign, assignment]
        open_and_wait(app, win, mixed)
    save(win, "mr")

    # 7. A gantry-tilted CT with gaps: the geometry report stays visible.
    if TILT.is_dir():
        open_and_wait(app, win, TILT)
        save(win, "geometry_report")
    win.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
