# SPDX-License-Identifier: BSD-3-Clause
"""Viewer interactivity: frames per second while a scripted drag orbits the sample CT.

Opens the real viewer window off screen (``QT_QPA_PLATFORM=offscreen``) on the bundled
sample CT, then for each algorithm drags the 3D view with mouse-move events at 60 Hz for a
few seconds and counts the frames that reach the screen. While dragging the worker renders
reduced-resolution frames (adapting the scale to its target frame time); the full frame
after the release is timed too. Run::

    QT_QPA_PLATFORM=offscreen .venv-dev/bin/python bench/bench_viewer.py [--seconds 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

from PySide6.QtCore import QEvent, QPointF, Qt, QTimer
from PySide6.QtGui import QMouseEvent
from PySide6.QtWidgets import QApplication

from shearcast.viewer.main_window import MainWindow
from shearcast.viewer.rendering import RenderedFrame
from shearcast.viewer.worker import RenderRequest

SAMPLE_CT = Path(__file__).resolve().parents[1] / "sample_data/ct_head_phantom_philips/dicom"


def _mouse(widget: object, kind: QEvent.Type, pos: QPointF, button: Qt.MouseButton,
           buttons: Qt.MouseButton) -> None:  # fmt: skip
    ev = QMouseEvent(kind, pos, pos, button, buttons, Qt.KeyboardModifier.NoModifier)
    QApplication.sendEvent(widget, ev)  # type: ignore[arg-type]


def _pump_until(app: QApplication, cond: object, timeout: float = 120.0) -> None:
    end = time.perf_counter() + timeout
    while not cond():  # type: ignore[operator]
        app.processEvents()
        if time.perf_counter() > end:
            raise TimeoutError("viewer did not answer in time")
        time.sleep(0.002)


def drag_fps(app: QApplication, win: MainWindow, seconds: float) -> dict[str, float]:
    """Drag for ``seconds`` at 60 Hz; frames per second on screen and their sizes/times."""
    view = win.view3d
    shown: list[tuple[float, RenderRequest, RenderedFrame]] = []

    def record(req: RenderRequest, frame: RenderedFrame) -> None:
        shown.append((time.perf_counter(), req, frame))

    view.frame_shown.connect(record)
    left, none = Qt.MouseButton.LeftButton, Qt.MouseButton.NoButton
    c = QPointF(view.width() / 2, view.height() / 2)
    _mouse(view, QEvent.Type.MouseButtonPress, c, left, left)
    t0 = time.perf_counter()
    step = [0]

    def move() -> None:
        step[0] += 1
        _mouse(view, QEvent.Type.MouseMove, c + QPointF(3.0 * (step[0] % 200), 0.0), none, left)

    timer = QTimer()
    timer.setInterval(16)
    timer.timeout.connect(move)
    timer.start()
    _pump_until(app, lambda: time.perf_counter() - t0 >= seconds)
    timer.stop()
    t_release = time.perf_counter()
    _mouse(view, QEvent.Type.MouseButtonRelease, c, left, none)
    _pump_until(
        app, lambda: bool(shown) and not shown[-1][1].interactive and shown[-1][0] > t_release
    )
    view.frame_shown.disconnect(record)
    during = [(t, f) for t, r, f in shown if r.interactive and t <= t_release]
    # Skip the first second: the worker adapts its resolution to the target frame time.
    steady = [(t, f) for t, f in during if t - t0 >= 1.0]
    span = max(1e-9, t_release - (t0 + 1.0))
    full = shown[-1][2]
    return {
        "fps": len(steady) / span,
        "drag_ms": statistics.median(f.milliseconds for _, f in steady) if steady else float("nan"),
        "drag_w": statistics.median(f.size[0] for _, f in steady) if steady else 0,
        "drag_h": statistics.median(f.size[1] for _, f in steady) if steady else 0,
        "full_ms": full.milliseconds,
        "full_w": full.size[0],
        "full_h": full.size[1],
        "release_to_full_ms": (shown[-1][0] - t_release) * 1e3,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="drag duration per algorithm")
    parser.add_argument("--size", default="1280x860", help="window size WxH")
    args = parser.parse_args(argv)
    w, h = (int(v) for v in args.size.split("x"))
    app = QApplication.instance() or QApplication(sys.argv[:1])
    assert isinstance(app, QApplication)
    win = MainWindow()
    win.worker.compare_enabled = False  # measure the drag alone
    win.resize(w, h)
    win.show()
    win.open_path(SAMPLE_CT)
    _pump_until(app, lambda: win.view3d.frame is not None)
    print(f"sample CT {win.state.volume!r}")
    print(f"window {w}x{h}, 3D view {win.view3d.view_size()[0]}x{win.view3d.view_size()[1]} px, "
          f"{os.cpu_count()} cores")  # fmt: skip
    print("| algorithm | fps while dragging | drag frame | drag ms | full frame | full ms |")
    print("|---|---|---|---|---|---|")
    for algorithm in win.available:
        win.set_algorithm(algorithm)
        _pump_until(app, lambda a=algorithm: (f := win.view3d.frame) is not None
                    and f.settings.algorithm == a)  # fmt: skip
        r = drag_fps(app, win, args.seconds)
        drag = f"{r['drag_w']:.0f}x{r['drag_h']:.0f}"
        full = f"{r['full_w']:.0f}x{r['full_h']:.0f}"
        print(
            f"| {algorithm} | {r['fps']:.1f} | {drag} | {r['drag_ms']:.1f} | {full} "
            f"| {r['full_ms']:.0f} |"
        )
    win.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
