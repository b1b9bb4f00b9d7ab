# SPDX-License-Identifier: BSD-3-Clause
"""save_image / load_image and turntable animations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shearcast import FormatError, ParameterError
from shearcast.image import AnimationWriter, flatten_alpha, load_image, save_animation, save_image

RGBA = np.zeros((7, 9, 4), np.uint8)
RGBA[..., 0] = np.arange(9) * 28
RGBA[..., 1] = 200
RGBA[..., 3] = 255
RGBA[0, 0] = (10, 20, 30, 0)  # one transparent pixel
RGBA[1, 1] = (200, 100, 50, 128)


@pytest.mark.parametrize("suffix", [".png", ".tif", ".tiff"])
def test_lossless_formats_round_trip_rgba(tmp_path: Path, suffix: str) -> None:
    path = save_image(RGBA, tmp_path / f"img{suffix}")
    np.testing.assert_array_equal(load_image(path), RGBA)


def test_jpeg_drops_alpha_over_the_background(tmp_path: Path) -> None:
    path = save_image(RGBA, tmp_path / "img.jpg", background=(1.0, 1.0, 1.0), quality=100)
    got = load_image(path)
    assert got.shape == (7, 9, 3)
    expected = flatten_alpha(RGBA, (1.0, 1.0, 1.0))
    np.testing.assert_array_equal(expected[0, 0], [255, 255, 255])
    np.testing.assert_array_equal(
        expected[1, 1],
        np.rint(
            [
                200 * 128 / 255 + 255 * 127 / 255,
                100 * 128 / 255 + 255 * 127 / 255,
                50 * 128 / 255 + 255 * 127 / 255,
            ]
        ),
    )
    assert np.abs(got.astype(int) - expected).mean() < 10  # JPEG is lossy (4:2:0 chroma)


def test_float_and_grey_images(tmp_path: Path) -> None:
    grey = np.linspace(0.0, 1.0, 12).reshape(3, 4)
    got = load_image(save_image(grey, tmp_path / "g.png"))
    np.testing.assert_array_equal(got, np.rint(grey * 255).astype(np.uint8))


@pytest.mark.parametrize(
    "image",
    [
        np.zeros((3, 3, 2)),
        np.zeros(5),
        np.full((2, 2), np.nan),
        np.full((2, 2), 300),
        np.zeros((0, 3)),
    ],
)
def test_bad_images_raise(tmp_path: Path, image: np.ndarray) -> None:
    with pytest.raises(ParameterError):
        save_image(image, tmp_path / "x.png")


def test_bad_paths_raise(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match=r"\.png"):
        save_image(RGBA, tmp_path / "x.bmp")
    with pytest.raises(ParameterError, match="does not exist"):
        save_image(RGBA, tmp_path / "missing" / "x.png")
    with pytest.raises(FormatError):
        load_image(tmp_path / "none.png")
    (tmp_path / "junk.png").write_bytes(b"not an image")
    with pytest.raises(FormatError):
        load_image(tmp_path / "junk.png")


def _frames(n: int = 4) -> list[np.ndarray]:
    out = []
    for i in range(n):
        f = np.zeros((15, 21, 4), np.uint8)
        f[..., 3] = 255
        f[:, i * 5 : i * 5 + 4, 0] = 255
        out.append(f)
    return out


def test_gif_has_every_frame(tmp_path: Path) -> None:
    from PIL import Image

    path = save_animation(_frames(), tmp_path / "spin.gif", fps=10)
    with Image.open(path) as im:
        assert im.n_frames == 4 and im.size == (21, 15)
        assert im.info["duration"] == 100
        im.seek(2)
        rgb = np.asarray(im.convert("RGB"))
        assert rgb[7, 11, 0] > 200 and rgb[7, 1, 0] < 50


def test_mp4_has_every_frame_with_odd_sizes_padded(tmp_path: Path) -> None:
    import subprocess

    import imageio_ffmpeg

    path = save_animation(_frames(5), tmp_path / "spin.mp4", fps=12)
    # Decode with the bundled ffmpeg itself (imageio's readers leak pipes on this version).
    raw = subprocess.run(
        [
            imageio_ffmpeg.get_ffmpeg_exe(),
            "-v",
            "error",
            "-i",
            str(path),
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-",
        ],
        capture_output=True,
        check=True,
    ).stdout
    video = np.frombuffer(raw, np.uint8).reshape(-1, 16, 22, 3)
    assert video.shape[0] == 5 and video.shape[1:3] == (16, 22)
    assert video[3, 7, 16, 0] > 150 and video[3, 7, 2, 0] < 80


def test_frames_folder(tmp_path: Path) -> None:
    out = save_animation(_frames(3), tmp_path / "frames")
    files = sorted(p.name for p in out.iterdir())
    assert files == ["frame_0000.png", "frame_0001.png", "frame_0002.png"]
    np.testing.assert_array_equal(load_image(out / "frame_0001.png"), _frames(3)[1])


def test_animation_errors_leave_nothing_behind(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match=r"\.gif, \.mp4"):
        AnimationWriter(tmp_path / "x.avi")
    with pytest.raises(ParameterError, match="fps"):
        AnimationWriter(tmp_path / "x.gif", fps=0)
    with (
        pytest.raises(ParameterError, match="every frame"),
        AnimationWriter(tmp_path / "x.mp4") as w,
    ):
        w.append(_frames(1)[0])
        w.append(np.zeros((4, 4, 3), np.uint8))
    assert not (tmp_path / "x.mp4").exists()
    assert list(tmp_path.iterdir()) == []
