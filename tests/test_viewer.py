# SPDX-License-Identifier: BSD-3-Clause
"""The PySide6 viewer, driven headless with pytest-qt (``QT_QPA_PLATFORM=offscreen``)."""

from __future__ import annotations

import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import dataclasses
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")

from PySide6.QtCore import QEvent, QPoint, QPointF, QSettings, Qt
from PySide6.QtGui import QMouseEvent
from PySide6.QtWidgets import QApplication, QDialog, QMessageBox, QWidget

from shearcast.viewer.loading import scan_with_thumbnails
from shearcast.viewer.main_window import MainWindow
from shearcast.viewer.model import CT_WINDOWS
from shearcast.viewer.mpr import plane_axes, plane_image
from shearcast.viewer.rendering import RenderedFrame, available_algorithms
from shearcast.viewer.series_dialog import SeriesDialog

TIMEOUT = 30_000  # ms


def _send_mouse(
    widget: QWidget,
    kind: QEvent.Type,
    pos: QPointF,
    button: Qt.MouseButton,
    buttons: Qt.MouseButton,
) -> None:
    event = QMouseEvent(
        kind, pos, widget.mapToGlobal(pos), button, buttons, Qt.KeyboardModifier.NoModifier
    )
    QApplication.sendEvent(widget, event)


def drag(
    widget: QWidget,
    start: QPointF,
    end: QPointF,
    steps: int = 8,
    button: Qt.MouseButton = Qt.MouseButton.LeftButton,
) -> None:
    """Press at ``start``, move to ``end`` in ``steps``, release (real mouse events)."""
    _send_mouse(widget, QEvent.Type.MouseButtonPress, start, button, button)
    for t in np.linspace(0, 1, steps + 1)[1:]:
        p = start + (end - start) * float(t)
        _send_mouse(widget, QEvent.Type.MouseMove, p, Qt.MouseButton.NoButton, button)
        QApplication.processEvents()
    _send_mouse(widget, QEvent.Type.MouseButtonRelease, end, button, Qt.MouseButton.NoButton)


@pytest.fixture
def window(qtbot: Any, tmp_path: Path) -> Iterator[MainWindow]:
    settings = QSettings(str(tmp_path / "viewer.ini"), QSettings.Format.IniFormat)
    win = MainWindow(settings=settings)
    win.worker.compare_delay = 0.05
    qtbot.addWidget(win)
    win.resize(900, 640)
    win.show()
    yield win
    win.close()


def newest_full_frame(win: MainWindow) -> RenderedFrame | None:
    """The frame on screen if it is the full-resolution one of the newest request."""
    f = win.view3d.frame
    if f is None or f.settings != win.state.frame() or f.size != win.view3d.view_size():
        return None
    return f


def wait_full_frame(qtbot: Any, win: MainWindow) -> RenderedFrame:
    qtbot.waitUntil(lambda: newest_full_frame(win) is not None, timeout=TIMEOUT)
    f = newest_full_frame(win)
    assert f is not None
    return f


@pytest.fixture
def loaded(window: MainWindow, qtbot: Any, sample_ct_dir: Path) -> MainWindow:
    window.open_path(sample_ct_dir)
    qtbot.waitUntil(lambda: window.state.volume is not None, timeout=TIMEOUT)
    wait_full_frame(qtbot, window)
    return window


def test_open_the_sample_series(loaded: MainWindow) -> None:
    win = loaded
    vol = win.state.volume
    assert vol is not None and vol.modality == "CT" and vol.shape == (28, 512, 512)
    assert "CT" in win.windowTitle() and "STD BRAIN" in win.windowTitle()
    assert win.state.preset == "ct-bone" and win.tf_editor.presets.currentText() == "ct-bone"
    frame = win.view3d.frame
    assert frame is not None
    rgb = frame.image[..., :3].astype(float)
    assert rgb.max() > 100 and rgb.std() > 10  # the skull, not a blank picture
    assert "ms" in win.frame_label.text()
    assert win.recent()[0] == str(Path(win.path or ""))


def test_drag_orbits_the_camera_and_changes_the_picture(loaded: MainWindow, qtbot: Any) -> None:
    win = loaded
    before = wait_full_frame(qtbot, win)
    view = win.view3d
    c = QPointF(view.width() / 2, view.height() / 2)
    drag(view, c, c + QPointF(80, 30))
    assert win.state.camera.azimuth == pytest.approx(-32.0)
    assert win.state.camera.elevation == pytest.approx(12.0)
    after = wait_full_frame(qtbot, win)
    assert after.settings.camera == win.state.camera
    assert np.abs(after.image.astype(int) - before.image.astype(int)).mean() > 1.0
    # Right-drag pans, the wheel zooms, double-click resets, keys pick standard views.
    drag(view, c, c + QPointF(40, 0), button=Qt.MouseButton.RightButton)
    assert win.state.camera.pan[0] > 0
    qtbot.keyClick(view, Qt.Key.Key_L)
    assert win.state.camera.azimuth == 90.0
    qtbot.mouseDClick(view, Qt.MouseButton.LeftButton, pos=c.toPoint())
    assert win.state.camera.azimuth == 0.0 and win.state.camera.pan == (0.0, 0.0)


def test_drag_renders_reduced_frames_then_the_full_one(loaded: MainWindow, qtbot: Any) -> None:
    win = loaded
    seen: list[tuple[bool, tuple[int, int]]] = []
    win.view3d.frame_shown.connect(lambda req, f: seen.append((req.interactive, f.size)))
    view = win.view3d
    c = QPointF(view.width() / 2, view.height() / 2)
    left, none = Qt.MouseButton.LeftButton, Qt.MouseButton.NoButton
    _send_mouse(view, QEvent.Type.MouseButtonPress, c, left, left)
    for step in range(1, 3):
        _send_mouse(view, QEvent.Type.MouseMove, c + QPointF(20 * step, 0), none, left)
        n = len(seen)
        qtbot.waitUntil(lambda n=n: len(seen) > n and seen[-1][0], timeout=TIMEOUT)
    _send_mouse(view, QEvent.Type.MouseButtonRelease, c + QPointF(40, 0), left, none)
    wait_full_frame(qtbot, win)
    reduced = [size for inter, size in seen if inter]
    assert reduced and all(w < view.view_size()[0] for w, _ in reduced)
    assert seen[-1] == (False, view.view_size())


def test_moving_a_transfer_function_point_rerenders(loaded: MainWindow, qtbot: Any) -> None:
    win = loaded
    before = wait_full_frame(qtbot, win)
    canvas = win.tf_editor.canvas
    old_tf = win.state.transfer_function
    p = canvas.opacity_point_pos(2)
    drag(canvas, p, p + QPointF(-30, -40))
    new_tf = win.state.transfer_function
    assert new_tf != old_tf and win.state.preset is None
    assert new_tf.opacity[2][0] < old_tf.opacity[2][0]
    assert new_tf.opacity[2][1] > old_tf.opacity[2][1]
    after = wait_full_frame(qtbot, win)
    assert after.settings.transfer_function == new_tf
    assert not np.array_equal(after.image, before.image)
    assert win.tf_editor.presets.currentText() == "(edited)"
    # Double-click adds a point, right-click removes it.
    n = len(new_tf.opacity)
    r = canvas._plot_rect()
    spot = QPoint(int(r.left() + 0.1 * r.width()), int(r.top() + 0.5 * r.height()))
    qtbot.mouseDClick(canvas, Qt.MouseButton.LeftButton, pos=spot)
    assert len(win.state.transfer_function.opacity) == n + 1
    qtbot.mouseClick(canvas, Qt.MouseButton.RightButton, pos=spot)
    assert len(win.state.transfer_function.opacity) == n


def test_window_level_moves_the_whole_curve_and_presets_apply(loaded: MainWindow) -> None:
    win = loaded
    ed = win.tf_editor
    level, width = win.state.transfer_function.window
    ed.level.setValue(level + 100)
    tf = win.state.transfer_function
    assert tf.window == pytest.approx((level + 100, width))
    ed.presets.setCurrentIndex(ed.presets.findData("ct-soft-tissue"))
    ed.presets.activated.emit(ed.presets.currentIndex())
    assert win.state.preset == "ct-soft-tissue"


def test_transfer_function_json_round_trip(loaded: MainWindow, tmp_path: Path) -> None:
    win = loaded
    win.state.update(transfer_function=win.state.transfer_function.with_window(300, 500))
    saved = win.state.transfer_function
    path = tmp_path / "tf.json"
    win.tf_editor.save(path)
    win.state.apply_preset("ct-lung")
    win.tf_editor.load(path)
    assert win.state.transfer_function == saved


def test_switching_mode_rerenders_and_updates_the_status_bar(
    loaded: MainWindow, qtbot: Any
) -> None:
    win = loaded
    before = wait_full_frame(qtbot, win)
    label_before = win.frame_label.text()
    win.mode_box.setCurrentIndex(win.mode_box.findData("mip"))
    win.mode_box.activated.emit(win.mode_box.currentIndex())
    assert win.state.mode == "mip"
    after = wait_full_frame(qtbot, win)
    assert after.settings.mode == "mip"
    assert not np.array_equal(after.image, before.image)
    assert win.frame_label.text() != label_before or after is not before
    # Isosurface enables the threshold box and renders with it.
    win.set_mode("isosurface")
    assert win.iso_box.isEnabled() and win.state.algorithm == "ray-cast"
    win.iso_box.setValue(500)
    assert win.state.iso_value == 500
    iso = wait_full_frame(qtbot, win)
    assert iso.settings.mode == "isosurface" and iso.settings.iso_value == 500
    assert iso.image[..., :3].max() > 50


def test_switching_algorithm_rerenders_and_compares(loaded: MainWindow, qtbot: Any) -> None:
    win = loaded
    if len(available_algorithms()) < 2:
        pytest.skip("needs both shear-warp and ray casting in the renderer registry")
    other = win.state.other_algorithm()
    qtbot.waitUntil(lambda: "same view" in win.compare_label.text(), timeout=TIMEOUT)
    win.set_algorithm(other)
    assert win.algorithm_box.currentData() == other
    after = wait_full_frame(qtbot, win)
    assert after.settings.algorithm == other
    label = {"ray-cast": "Ray casting", "shear-warp": "Shear-warp"}
    assert win.frame_label.text().startswith(label[other])
    qtbot.waitUntil(
        lambda: label[win.state.other_algorithm()] in win.compare_label.text(), timeout=TIMEOUT
    )


def test_lighting_panel_turns_shading_off(loaded: MainWindow, qtbot: Any) -> None:
    win = loaded
    before = wait_full_frame(qtbot, win)
    win.lighting.shading.setChecked(False)
    assert win.state.shading is False and not win.lighting.boxes["ambient"].isEnabled()
    after = wait_full_frame(qtbot, win)
    assert not after.settings.shading and not np.array_equal(after.image, before.image)
    win.lighting.shading.setChecked(True)
    win.lighting.boxes["specular"].setValue(0.9)
    assert win.state.lighting.specular == pytest.approx(0.9)


def test_mpr_views_follow_the_cursor_and_window_presets(loaded: MainWindow, qtbot: Any) -> None:
    win = loaded
    vol = win.state.volume
    assert vol is not None
    axial = win.mpr.views["axial"]
    ax = plane_axes(vol, "axial")
    assert ax.slice_axis == 0  # the sample CT is an axial stack
    assert plane_image(vol, ax, 3).shape == (512, 512)
    win.mpr.sliders["axial"].setValue(5)
    assert win.state.cursor[0] == 5
    t = axial._layout()
    click = QPoint(int(t.left() + 2), int(t.center().y()))
    qtbot.mouseClick(axial, Qt.MouseButton.LeftButton, pos=click)
    k, j, i = win.state.cursor
    # The left edge of the axial view is the patient's right (i = 0), the middle row j ~ 256.
    assert k == 5 and i <= 3 * 512 / t.width() and abs(j - 256) <= 2 * 512 / t.height()
    assert win.mpr.sliders["sagittal"].value() == i
    win.mpr.set_window_preset("lung")
    assert win.state.window == CT_WINDOWS["lung"]


def test_export_renders_a_larger_picture_off_screen(
    loaded: MainWindow, qtbot: Any, tmp_path: Path
) -> None:
    from PIL import Image

    win = loaded
    out = tmp_path / "shot.png"
    with qtbot.waitSignal(win.exported, timeout=TIMEOUT):
        win.export_screenshot(out, (1000, 700))
    with Image.open(out) as im:
        assert im.size == (1000, 700)
        assert np.asarray(im)[..., :3].std() > 10


def test_series_picker_lists_the_series_of_a_mixed_folder(
    window: MainWindow,
    qtbot: Any,
    tmp_path: Path,
    sample_ct_dir: Path,
    sample_mr_dir: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    mixed = tmp_path / "mixed"
    shutil.copytree(sample_ct_dir, mixed / "ct")
    shutil.copytree(sample_mr_dir, mixed / "mr")
    found = scan_with_thumbnails(mixed)
    assert sorted(info.modality for info, _ in found) == ["CT", "MR"]
    assert all(thumb is not None and thumb.ndim == 2 for _, thumb in found)
    shown: list[SeriesDialog] = []

    def fake_exec(dlg: SeriesDialog) -> int:
        shown.append(dlg)
        rows = [dlg.tree.topLevelItem(r) for r in range(dlg.tree.topLevelItemCount())]
        mr = next(it for it in rows if it is not None and it.text(1) == "MR")
        dlg.tree.setCurrentItem(mr)
        return int(QDialog.DialogCode.Accepted)

    monkeypatch.setattr(SeriesDialog, "exec", fake_exec)
    window.open_path(mixed)
    qtbot.waitUntil(lambda: window.state.volume is not None, timeout=TIMEOUT)
    dlg = shown[0]
    assert dlg.tree.topLevelItemCount() == 2
    texts = {dlg.tree.topLevelItem(r).text(1): dlg.tree.topLevelItem(r).text(3) for r in range(2)}  # type: ignore[union-attr]
    assert texts == {"CT": "28", "MR": "35"}
    assert window.state.volume.modality == "MR"
    assert window.state.preset == "mr-default"
    wait_full_frame(qtbot, window)


def test_a_broken_folder_shows_an_error_dialog(
    window: MainWindow, qtbot: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    broken = tmp_path / "broken"
    broken.mkdir()
    rng = np.random.default_rng(5)
    for n in range(3):
        (broken / f"IM{n}").write_bytes(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes())
    errors: list[str] = []
    monkeypatch.setattr(
        QMessageBox, "critical", lambda parent, title, text, *a: errors.append(text)
    )
    window.open_path(broken)
    qtbot.waitUntil(lambda: bool(errors), timeout=TIMEOUT)
    assert "broken" in errors[0] or "DICOM" in errors[0]
    assert window.state.volume is None and window.isVisible()
    assert not window.loader.busy


def run_view(*args: str) -> subprocess.CompletedProcess[str]:
    """``shearcast view ARGS`` in a subprocess, off screen."""
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    cmd = [sys.executable, "-m", "shearcast", "view", *args]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120, check=False)


def test_view_screenshot_command_saves_the_window(tmp_path: Path, sample_ct_dir: Path) -> None:
    from PIL import Image

    out = tmp_path / "window.png"
    proc = run_view(str(sample_ct_dir), "--screenshot", str(out), "--size", "1000x700")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    with Image.open(out) as im:
        assert im.size == (1000, 700)
        rgb = np.asarray(im.convert("RGB")).astype(float)
    # The 3D view (upper left) holds the rendered skull: bright, varied pixels.
    view = rgb[60:400, 0:600]
    assert view.max() > 150 and view.std() > 15


def test_view_command_reports_a_missing_path(tmp_path: Path) -> None:
    proc = run_view(str(tmp_path / "nope"), "--screenshot", str(tmp_path / "x.png"))
    assert proc.returncode == 1
    assert proc.stderr.count("\n") == 1 and "error" in proc.stderr and "nope" in proc.stderr


# -- recipes ----------------------------------------------------------------------------


def _custom_view(win: MainWindow) -> None:
    """A state far from the defaults: orbited camera, edited function, lighting changed."""
    s = win.state
    s.update(camera=s.camera.orbit(-35, 20).panned(0.05, -0.02))
    s.update(transfer_function=s.transfer_function.with_window(420, 900))
    s.update(lighting=dataclasses.replace(s.lighting, specular=0.55, shininess=30.0))


def test_save_view_as_recipe_records_the_viewer_state(
    loaded: MainWindow, tmp_path: Path, sample_ct_dir: Path
) -> None:
    from shearcast.io import list_series
    from shearcast.recipe import Recipe

    win = loaded
    _custom_view(win)
    win.set_mode("mip")
    win.lighting.shading.setChecked(False)
    path = tmp_path / "view.json"
    win.save_recipe(path)
    recipe = Recipe.load(path)
    s = win.state
    assert recipe.series == list_series(sample_ct_dir)[0].uid == win.series_uid
    assert recipe.transfer_function == s.transfer_function
    assert recipe.algorithm == s.algorithm and recipe.mode == "mip"
    assert recipe.shading is False and recipe.lighting == s.lighting
    assert recipe.views() == {"view": s.camera}
    assert recipe.size == win.view3d.view_size()
    assert recipe.iso_value is None  # only isosurface recipes carry the threshold


def test_open_recipe_applies_camera_function_algorithm_mode_and_lighting(
    loaded: MainWindow, qtbot: Any, tmp_path: Path
) -> None:
    from shearcast.camera import Camera
    from shearcast.lighting import Lighting
    from shearcast.recipe import Recipe

    win = loaded
    camera = Camera(azimuth=60, elevation=10, zoom=1.3, projection="perspective")
    path = tmp_path / "r.json"
    Recipe(
        transfer_function="ct-soft-tissue",
        algorithm="ray-cast",
        mode="isosurface",
        iso_value=250.0,
        lighting=Lighting(ambient=0.3, specular=0.1),
        cameras={"oblique": camera, "front": Camera()},
        step=0.5,
    ).save(path)
    win.open_recipe(path)
    s = win.state
    assert s.camera == camera and s.preset == "ct-soft-tissue"
    assert s.algorithm == "ray-cast" and s.mode == "isosurface" and s.iso_value == 250.0
    assert s.lighting == Lighting(ambient=0.3, specular=0.1)
    assert win.mode_box.currentData() == "isosurface" and win.perspective_action.isChecked()
    status = win.statusBar().currentMessage()
    assert "'oblique', the first of 2" in status and "step 0.5 ignored" in status
    frame = wait_full_frame(qtbot, win)
    assert frame.settings.camera == camera and frame.settings.mode == "isosurface"
    # A recipe that does not parse leaves the state alone and says why.
    bad = tmp_path / "bad.json"
    bad.write_text('{"mode": "xray"}')
    with pytest.raises(ValueError, match="mode must be one of"):
        win.open_recipe(bad)
    assert win.state.mode == "isosurface"


@pytest.mark.parametrize("algorithm", available_algorithms())
def test_same_recipe_same_pixels_from_viewer_cli_and_api(
    loaded: MainWindow,
    qtbot: Any,
    tmp_path: Path,
    sample_ct_dir: Path,
    algorithm: str,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Issue 6: a recipe saved by the viewer renders the same pixels in all three places."""
    from PIL import Image

    import shearcast
    from shearcast.cli import main
    from shearcast.recipe import Recipe

    win = loaded
    win.set_algorithm(algorithm)
    _custom_view(win)
    file = tmp_path / "recipe.json"
    recipe = win.save_recipe(file, size=(320, 240))
    assert Recipe.load(file) == recipe
    # (a) The viewer's off-screen export at the recipe's size.
    shot = tmp_path / "viewer.png"
    with qtbot.waitSignal(win.exported, timeout=TIMEOUT):
        win.export_screenshot(shot, recipe.size)
    # (b) The command line, which loads the series the recipe's selector names.
    assert (
        main(["render", str(sample_ct_dir), "--recipe", str(file), "-o", str(tmp_path / "cli")])
        == 0
    )
    assert "wrote 1 images" in capsys.readouterr().out
    # (c) The API on a volume loaded apart from the viewer's.
    api = dict(Recipe.load(file).images(shearcast.load(sample_ct_dir)))

    def pixels(path: Path) -> np.ndarray:
        with Image.open(path) as im:
            assert im.mode == "RGBA"
            return np.asarray(im)

    viewer_px, cli_px = pixels(shot), pixels(tmp_path / "cli" / "view.png")
    assert viewer_px.shape == (240, 320, 4) and viewer_px[..., :3].std() > 10
    assert viewer_px.tobytes() == cli_px.tobytes() == api["view"].tobytes()


# -- colour stops -----------------------------------------------------------------------


def test_colour_stop_dialog_sets_the_colour_and_rerenders(
    loaded: MainWindow, qtbot: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    from PySide6.QtGui import QColor
    from PySide6.QtWidgets import QColorDialog

    win = loaded
    win.lighting.shading.setChecked(False)  # the picture is the function's colour
    before = wait_full_frame(qtbot, win)
    canvas = win.tf_editor.canvas
    tf = win.state.transfer_function
    index = 2  # ct-bone's stop at 600 HU, inside the skull's values
    asked: list[QColor] = []

    def get_color(initial: QColor, *args: object) -> QColor:
        asked.append(QColor(initial))
        return QColor(255, 0, 0)

    monkeypatch.setattr(QColorDialog, "getColor", get_color)
    pos = canvas.color_stop_pos(index).toPoint()
    assert canvas.rect().contains(pos)
    qtbot.mouseClick(canvas, Qt.MouseButton.LeftButton, pos=pos)
    assert len(asked) == 1
    old = tf.color[index][1]
    assert (asked[0].redF(), asked[0].greenF(), asked[0].blueF()) == pytest.approx(old, abs=1e-2)
    new_tf = win.state.transfer_function
    assert new_tf.color[index] == (tf.color[index][0], (1.0, 0.0, 0.0))
    assert new_tf.color[:index] == tf.color[:index]
    after = wait_full_frame(qtbot, win)
    assert after.settings.transfer_function == new_tf

    # Unshaded, the picture is the function's colour: it turned redder.
    def redness(image: np.ndarray) -> float:
        rgb = image[..., :3].astype(float)
        return float(rgb[..., 0].sum() / max(rgb[..., 1:].sum(), 1.0))

    assert redness(after.image) > 1.1 * redness(before.image)


# -- loading stages and cancellation ----------------------------------------------------


def test_loading_reports_the_scan_then_the_decode(
    window: MainWindow, qtbot: Any, sample_ct_dir: Path
) -> None:
    stages: list[str] = []
    window.loader.progress.connect(stages.append)
    window.open_path(sample_ct_dir)
    qtbot.waitUntil(lambda: window.state.volume is not None, timeout=TIMEOUT)
    assert stages[0].startswith("Scanning")
    assert stages[-1] == "Scanned 28 files, 1 series · decoding 28 images …"
    assert window.series_uid


def _blocking(monkeypatch: pytest.MonkeyPatch, name: str) -> tuple[Any, list[str]]:
    """Make ``loading.<name>`` wait for the returned event; record calls of both stages."""
    import threading

    from shearcast.viewer import loading

    release = threading.Event()
    calls: list[str] = []
    for stage in ("_scan", "_decode"):
        real = getattr(loading, stage)

        def wrapped(arg: Any, real: Any = real, stage: str = stage) -> Any:
            calls.append(stage)
            if stage == name:
                assert release.wait(TIMEOUT / 1000)
            return real(arg)

        monkeypatch.setattr(loading, stage, wrapped)
    return release, calls


def test_cancel_during_the_scan_never_starts_the_decode(
    window: MainWindow, qtbot: Any, sample_ct_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    release, calls = _blocking(monkeypatch, "_scan")
    with qtbot.waitSignal(window.loader.cancelled, timeout=TIMEOUT):
        window.open_path(sample_ct_dir)
        qtbot.waitUntil(lambda: calls == ["_scan"], timeout=TIMEOUT)
        assert window.loader.busy and "Opening dicom" in window.loader.progress_text()
        window.loader.cancel()
    assert not window.loader.busy and window.loader.progress_text() == ""
    release.set()
    qtbot.waitUntil(lambda: window.loader.threads_running == 0, timeout=TIMEOUT)
    assert calls == ["_scan"] and window.state.volume is None


def test_cancel_during_the_decode_drops_the_volume(
    window: MainWindow, qtbot: Any, sample_ct_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    release, calls = _blocking(monkeypatch, "_decode")
    stages: list[str] = []
    window.loader.progress.connect(stages.append)
    window.open_path(sample_ct_dir)
    qtbot.waitUntil(lambda: calls == ["_scan", "_decode"] and len(stages) == 2, timeout=TIMEOUT)
    assert "decoding" in window.loader.progress_text()
    window.loader.cancel()
    release.set()  # the decode cannot be interrupted: it finishes, and its volume is dropped
    qtbot.waitUntil(lambda: window.loader.threads_running == 0, timeout=TIMEOUT)
    assert window.state.volume is None and not window.loader.busy
    # The next open works as usual.
    window.open_path(sample_ct_dir)
    qtbot.waitUntil(lambda: window.state.volume is not None, timeout=TIMEOUT)
