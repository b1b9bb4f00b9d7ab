# SPDX-License-Identifier: BSD-3-Clause
"""Tests of ``shearcast info``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import dicom_factory as fac

from shearcast.cli import main


def test_info_text_sample_ct(sample_ct_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(sample_ct_dir)]) == 0
    out = capsys.readouterr().out
    assert "1 series in 28 files" in out
    assert "STD BRAIN 5MM" in out
    assert "512 x 512 x 28" in out
    assert "axial" in out
    assert "values       -1024 .. 782 (int16)" in out
    assert "load it as is" in out


def test_info_json_schema(sample_mr_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(sample_mr_dir), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["schema_version"] == 1
    assert doc["n_files"] == 35 and doc["skipped"]["non_dicom"] == 0
    (s,) = doc["series"]
    for key in (
        "uid",
        "series_uid",
        "modality",
        "description",
        "number",
        "n_images",
        "shape",
        "spacing",
        "orientation_label",
        "slice_gaps",
        "tilt_deg",
        "rescale",
        "transfer_syntaxes",
        "planned_actions",
        "value_range",
        "corrected_shape",
    ):
        assert key in s, key
    assert s["orientation_label"] == "sagittal"
    assert s["shape"] == [35, 256, 256]
    assert s["value_range"]["min"] == 0 and s["value_range"]["max"] == 1948
    assert s["slice_gaps"]["uniform"] is True


def test_info_mixed_folder_and_series_filter(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a = fac.write_series(tmp_path / "a", n=3, series_number=1)
    fac.write_series(tmp_path / "b", n=2, series_number=2)
    fac.write_sr(tmp_path / "sr.dcm")
    (tmp_path / "readme.txt").write_text("hello")
    assert main(["info", str(tmp_path), "--json", "--no-values"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["series"]) == 2
    assert doc["skipped"] == {"non_dicom": 1, "non_image": 1, "no_pixel_data": 0, "unreadable": 0}
    assert "value_range" not in doc["series"][0]
    assert main(["info", str(tmp_path), "--series", a.series_uid, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [s["uid"] for s in doc["series"]] == [a.series_uid]


def test_info_reports_tilt_plan(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import numpy as np

    a = np.radians(15)
    iop = (1.0, 0.0, 0.0, 0.0, float(np.cos(a)), float(-np.sin(a)))
    fac.write_series(tmp_path, n=4, orientation=iop, step=(0.0, 0.0, 2.0))
    assert main(["info", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "tilt         -15.00°" in out
    assert "loader will  resample tilt -15.0°" in out


def test_info_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("shearcast info: error: no DICOM image series") and "\n" not in err
    fac.write_series(tmp_path, n=2)
    assert main(["info", str(tmp_path), "--series", "9.9.9"]) == 1
    assert "not found; available" in capsys.readouterr().err
    assert main(["info", str(tmp_path / "missing")]) == 1
    assert "does not exist" in capsys.readouterr().err


def test_info_help_has_examples(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["info", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "examples:" in out and "--json" in out


def test_info_reports_truncated_images_without_decoding(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import shearcast.io._dicom_pixels as px

    w = fac.write_series(tmp_path, n=5, rows=32, cols=32)
    fac.truncate_pixel_data(w.files[2], 0.8)  # inside the stack: interpolated
    fac.truncate_pixel_data(w.files[4], 0.8)  # at its end: the stack is shorter

    def no_decoding(*_: object) -> None:
        raise AssertionError("info --no-values decoded pixels")

    monkeypatch.setattr(px.FileDecoder, "stored", no_decoding)
    assert main(["info", str(tmp_path), "--json", "--no-values"]) == 0
    (s,) = json.loads(capsys.readouterr().out)["series"]
    assert [(p["file"], p["slice"]) for p in s["truncated_images"]] == [
        (str(w.files[2]), 3),
        (str(w.files[4]), 5),
    ]
    assert "truncated Pixel Data" in s["truncated_images"][0]["problem"]
    assert s["planned_actions"][0] == (
        f"skip 2 truncated images (files {w.files[2]}, {w.files[4]}), interpolate slice 3 of 5 "
        "from the neighbours (resample='none' refuses: DicomSeriesError), shorten the stack "
        "to 4 slices"
    )
    assert main(["info", str(tmp_path), "--no-values"]) == 0
    out = capsys.readouterr().out
    assert f"truncated    slice 3, {w.files[2]}: " in out
    assert "loader will  skip 2 truncated images" in out


def test_info_reports_invalid_geometry_and_a_refused_series(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    w = fac.write_series(tmp_path / "a", n=4, rows=8, cols=8)
    fac.corrupt_element(w.files[1], "ImagePositionPatient", b"nan\\0\\0")
    assert main(["info", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert "1 series in 4 files" in out and "3 images" in out
    assert f"left out     {w.files[1]}: ImagePositionPatient (0020,0032) 'nan\\0\\0'" in out
    assert f"loader will  leave out 1 image with invalid geometry ({w.files[1]})" in out
    # Two of three bad: load refuses, info still reports the series and why.
    w = fac.write_series(tmp_path / "b", n=3, rows=8, cols=8)
    for f in w.files[:2]:
        fac.corrupt_element(f, "PixelSpacing", b"0\\0")
    assert main(["info", str(tmp_path / "b"), "--json"]) == 0
    (s,) = json.loads(capsys.readouterr().out)["series"]
    assert len(s["invalid_geometry"]) == 2 and s["n_images"] == 1
    assert "value_range" not in s and "fewer than the 2 a stack needs" in s["value_error"]


def test_value_report_is_the_info_value_range(
    sample_mr_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from shearcast.io.dicom import load_dicom, value_report

    assert main(["info", str(sample_mr_dir), "--json"]) == 0
    (s,) = json.loads(capsys.readouterr().out)["series"]
    assert value_report(load_dicom(sample_mr_dir)) == s["value_range"]
