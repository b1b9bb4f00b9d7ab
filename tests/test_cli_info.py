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
