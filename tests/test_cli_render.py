# SPDX-License-Identifier: BSD-3-Clause
"""``shearcast render`` and ``shearcast turntable`` through cli.main."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shearcast import Camera, Renderer, TransferFunction, Volume
from shearcast.cli import main
from shearcast.image import load_image


@pytest.fixture(scope="module")
def npy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    z, y, x = np.mgrid[0:20, 0:24, 0:28]
    arr = (1000 * np.exp(-((x - 14) ** 2 + (y - 12) ** 2 + (z - 10) ** 2) / 40.0)).astype(np.int16)
    arr[8:12, 10:14, 22:26] = 1200  # a bright cube on the patient's left
    path = tmp_path_factory.mktemp("vol") / "blob.npy"
    np.save(path, arr)
    return path


def test_render_npy_prints_what_and_how_long(
    npy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "blob.png"
    code = main(
        [
            "render",
            str(npy),
            "--spacing",
            "2,1,1",
            "-o",
            str(out),
            "--preset",
            "ct-bone",
            "--size",
            "48x32",
            "--azimuth",
            "20",
            "--elevation",
            "10",
            "--threads",
            "1",
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "ray-cast, composite, preset ct-bone, 48x32, azimuth 20, elevation 10" in text
    assert "frame" in text and "ms" in text and str(out) in text
    image = load_image(out)
    # The CLI renders exactly what the API renders.
    vol = Volume.from_array(np.load(npy), spacing=(2, 1, 1))
    expected = Renderer(vol, TransferFunction.preset("ct-bone")).render(
        Camera(azimuth=20, elevation=10), size=(48, 32), threads=1
    )
    np.testing.assert_array_equal(image, expected)


def test_render_options_reach_the_renderer(
    npy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tf = tmp_path / "tf.json"
    TransferFunction(opacity=[(0.0, 0.0), (1200.0, 1.0)]).save(tf)
    out = tmp_path / "mip.jpg"
    assert (
        main(
            [
                "render",
                str(npy),
                "--spacing",
                "2,1,1",
                "-o",
                str(out),
                "--tf",
                str(tf),
                "--mode",
                "mip",
                "--view",
                "left",
                "--perspective",
                "--no-shading",
                "--size",
                "40x40",
                "--background",
                "1,1,1",
            ]
        )
        == 0
    )
    assert "mip" in capsys.readouterr().out
    assert load_image(out).shape == (40, 40, 3)


def test_render_sample_ct(sample_ct_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "ct.png"
    assert (
        main(["render", str(sample_ct_dir), "-o", str(out), "--size", "64x64", "--step", "2"]) == 0
    )
    img = load_image(out)
    assert img.shape == (64, 64, 4) and img[..., :3].max() > 100


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--mode", "xray"], "invalid choice"),
        (["--preset", "bone"], "invalid choice"),
        (["--size", "0x10"], "positive"),
        (["--size", "big"], "WxH"),
    ],
)
def test_usage_errors_exit_2(
    npy: Path, tmp_path: Path, argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["render", str(npy), "--spacing", "1,1,1", "-o", str(tmp_path / "x.png"), *argv])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--algorithm", "volpack"], "available algorithms are ray-cast"),
        (["--step", "0"], "step"),
        (["--zoom", "-1"], "zoom"),
        (["--mode", "isosurface"], "iso_value"),
        (["--size", "20000x20000"], "size"),
        (["--elevation", "200"], "--elevation must give an elevation in [-90, 90]"),
        (["--view", "superior", "--elevation", "5"], "--view superior is at 90"),
        (["--azimuth", "nan"], "--azimuth must be a finite number"),
        (["--pan", "0,inf"], "--pan"),
    ],
)
def test_bad_values_exit_1_with_one_line(
    npy: Path, tmp_path: Path, argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["render", str(npy), "--spacing", "1,1,1", "-o", str(tmp_path / "x.png"), *argv])
    assert code == 1
    err = capsys.readouterr().err
    assert err.startswith("shearcast render: error:") and message in err
    assert not (tmp_path / "x.png").exists()


def test_view_options_are_checked_before_loading(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The path does not exist: a bad view option must be reported first, without loading.
    missing = tmp_path / "nothing-here"
    assert main(["render", str(missing), "-o", str(tmp_path / "x.png"), "--elevation", "91"]) == 1
    assert "--elevation" in capsys.readouterr().err


def test_warnings_are_one_line_without_source(
    npy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import warnings

    import shearcast.cli._options as options

    real = options.load_volume

    def load_with_warning(args: object) -> Volume:
        warnings.warn("slice 3 is broken and was skipped", UserWarning, stacklevel=1)
        return real(args)  # type: ignore[arg-type]

    monkeypatch.setattr(options, "load_volume", load_with_warning)
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        code = main(["render", str(npy), "--spacing", "1,1,1", "-o", str(tmp_path / "w.png")])
    assert code == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["shearcast render: warning: slice 3 is broken and was skipped"]


def test_bad_output_extension(
    npy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["render", str(npy), "--spacing", "1,1,1", "-o", str(tmp_path / "x.bmp")]) == 1
    assert ".png" in capsys.readouterr().err


@pytest.mark.parametrize("target", ["spin.gif", "spin.mp4", "frames"])
def test_turntable(
    npy: Path, tmp_path: Path, target: str, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / target
    assert (
        main(
            [
                "turntable",
                str(npy),
                "--spacing",
                "2,1,1",
                "-o",
                str(out),
                "--frames",
                "4",
                "--size",
                "24x24",
                "--preset",
                "mip",
                "--mode",
                "mip",
            ]
        )
        == 0
    )
    captured = capsys.readouterr()
    assert "4 views" in captured.out and "median frame" in captured.out
    assert "4/4" in captured.err  # the progress bar's final state
    if target == "frames":
        frames = sorted(out.iterdir())
        assert [f.name for f in frames] == [f"frame_{i:04d}.png" for i in range(4)]
        # Frame 1 is a quarter turn: the left view.
        vol = Volume.from_array(np.load(npy), spacing=(2, 1, 1))
        tf = TransferFunction.preset("mip", volume=vol)
        left = Renderer(vol, tf).render(Camera(azimuth=90), size=(24, 24), mode="mip")
        np.testing.assert_array_equal(load_image(frames[1]), left)
    else:
        assert out.stat().st_size > 0


def test_turntable_rejects_bad_frames(
    npy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (
        main(
            [
                "turntable",
                str(npy),
                "--spacing",
                "1,1,1",
                "-o",
                str(tmp_path / "a.gif"),
                "--frames",
                "0",
            ]
        )
        == 1
    )
    assert "--frames" in capsys.readouterr().err
