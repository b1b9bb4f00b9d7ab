# SPDX-License-Identifier: BSD-3-Clause
"""``shearcast compare`` on a small volume file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import shearcast
from shearcast.cli import main
from shearcast.compare import GAP, MIN_COLUMN_WIDTH


@pytest.fixture(scope="module")
def volume_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    z, y, x = np.mgrid[0:24, 0:24, 0:24]
    a = np.where((x - 12) ** 2 + (y - 12) ** 2 + (z - 12) ** 2 < 60, 400, -1000).astype(np.int16)
    path = tmp_path_factory.mktemp("vol") / "ball.npy"
    np.save(path, a)
    return path


def run_compare(volume_file: Path, out: Path, *extra: str) -> int:
    """``shearcast compare`` on the ball with unit spacing, writing ``out``."""
    return main(["compare", str(volume_file), "--spacing", "1,1,1", "-o", str(out), *extra])


def test_compare_writes_one_panel_per_algorithm_and_prints_a_table(
    volume_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cmp.png"
    code = run_compare(volume_file, out, "--size", "32x32", "--frames", "2", "--preset", "ct-bone")
    assert code == 0
    text = capsys.readouterr().out
    for name in shearcast.available_renderers():
        assert name in text
    fig = np.asarray(Image.open(out))
    n = len(shearcast.available_renderers())
    assert fig.shape[1] == GAP + n * (max(32, MIN_COLUMN_WIDTH) + GAP)


def test_compare_json_has_real_numbers(
    volume_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cmp.png"
    code = run_compare(
        volume_file,
        out,
        "--size",
        "24x24",
        "--frames",
        "2",
        "--algorithms",
        "ray-cast",
        "--step",
        "0.25",
        "--json",
    )
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    (res,) = doc["results"]
    assert res["algorithm"] == "ray-cast" and res["median_ms"] > 0
    assert res["psnr_db"] is None  # same settings as the quality reference


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--algorithms", "warp-drive"], "available"),
        (["--frames", "0"], "frames"),
        (["--diff-gain", "-1"], "diff-gain"),
    ],
)
def test_bad_options_exit_non_zero_with_one_line(
    volume_file: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    extra: list[str],
    message: str,
) -> None:
    code = run_compare(volume_file, tmp_path / "c.png", "--size", "16x16", *extra)
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_bad_output_suffix_is_refused(volume_file: Path, tmp_path: Path) -> None:
    assert run_compare(volume_file, tmp_path / "c.bmpx") == 1
