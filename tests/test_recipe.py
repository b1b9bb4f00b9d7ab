# SPDX-License-Identifier: BSD-3-Clause
"""Tests for shearcast.recipe: JSON form, series selection, and the same pixels everywhere."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import shearcast
from shearcast import ParameterError, SeriesNotFoundError
from shearcast.camera import Camera
from shearcast.lighting import Lighting
from shearcast.recipe import Recipe, Turntable, run_recipe, select_series
from shearcast.render import render
from shearcast.transfer import TransferFunction

SIZE = (48, 40)


@pytest.fixture(scope="module")
def ct(sample_ct_dir: Path) -> shearcast.Volume:
    return shearcast.load(sample_ct_dir)


@pytest.fixture(scope="module")
def two_series(
    tmp_path_factory: pytest.TempPathFactory, sample_ct_dir: Path, sample_mr_dir: Path
) -> Path:
    """A study folder holding the sample CT and MR (symlinked files)."""
    root = tmp_path_factory.mktemp("study")
    for name, src in (("ct", sample_ct_dir), ("mr", sample_mr_dir)):
        (root / name).mkdir()
        for f in src.iterdir():
            os.symlink(f, root / name / f.name)
    return root


def _full_recipe() -> Recipe:
    return Recipe(
        name="every field",
        series="largest CT",
        transfer_function=TransferFunction.preset("ct-soft-tissue"),
        algorithm="ray-cast",
        mode="composite",
        shading=True,
        step=0.75,
        lighting=Lighting(ambient=0.3, specular=0.1, light=(0.0, -1.0, 1.0)),
        background=(0.1, 0.2, 0.3),
        cameras={
            "front": Camera(),
            "oblique": Camera(azimuth=30, elevation=20, zoom=1.3, pan=(0.1, 0)),
        },
        turntable=Turntable(frames=3, elevation=10),
        size=SIZE,
        format="tiff",
    )


def test_json_round_trip(tmp_path: Path) -> None:
    recipe = _full_recipe()
    assert Recipe.from_json(recipe.to_json()) == recipe
    doc = json.loads(recipe.to_json())
    assert doc["schema"] == "shearcast.recipe" and doc["version"] == 1
    assert doc["cameras"][1]["name"] == "oblique" and doc["turntable"]["frames"] == 3
    path = recipe.save(tmp_path / "r.json")
    assert Recipe.load(path) == recipe
    assert list(recipe.views()) == [
        "front",
        "oblique",
        "turntable_000",
        "turntable_001",
        "turntable_002",
    ]
    assert recipe.output_names()[0] == "front.tiff"


def test_short_forms_and_defaults() -> None:
    recipe = Recipe.from_dict(
        {
            "transfer_function": "ct-bone",
            "cameras": ["left", {"view": "superior", "zoom": 2}, {"azimuth": 45}],
        }
    )
    views = recipe.views()
    assert list(views) == ["left", "superior", "view_02"]
    assert views["left"] == Camera.standard("left")
    assert views["superior"] == Camera.standard("superior", zoom=2)
    assert views["view_02"].azimuth == 45
    assert Recipe().views() == {"anterior": Camera()}
    assert Recipe(cameras=[Camera(), Camera(azimuth=90)]).output_names() == [
        "view_00.png",
        "view_01.png",
    ]
    turn = Turntable(frames=4, start=90).cameras()
    assert [c.azimuth for c in turn.values()] == [90.0, 180.0, -90.0, 0.0]


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        ({"colour": 1}, "unknown recipe key"),
        ({"mode": "xray"}, "composite, mip"),
        ({"algorithm": "magic"}, "ray-cast"),
        ({"format": "bmp"}, "png, jpg, tiff"),
        ({"transfer_function": "ct-brain"}, "auto, ct-bone"),
        ({"mode": "isosurface"}, "iso_value"),
        ({"size": [0, 10]}, "size"),
        ({"cameras": [{"azimuth": 0, "tilt": 3}]}, "unknown cameras"),
        ({"cameras": []}, "at least one camera"),
        ({"cameras": ["behind"]}, "standard view"),
        ({"turntable": {"frames": 0}}, "frames"),
        ({"lighting": {"glow": 1}}, "unknown lighting"),
        ({"schema": "other"}, "schema"),
        ({"version": 2}, "version"),
    ],
)
def test_invalid_documents_name_the_problem(doc: dict[str, object], match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        Recipe.from_dict(doc)


def test_bad_json_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="invalid"):
        Recipe.from_json("{")
    with pytest.raises(ParameterError, match="does not exist"):
        Recipe.load(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text('{"mode": "xray"}')
    with pytest.raises(ParameterError, match=r"bad\.json"):
        Recipe.load(tmp_path / "bad.json")


def test_series_selection(two_series: Path) -> None:
    from shearcast.io.dicom import scan

    series = scan(two_series).series
    ct_info = next(s for s in series if s.modality == "CT")
    mr_info = next(s for s in series if s.modality == "MR")
    assert select_series(series, "largest") is ct_info  # 512 x 512 x 28 > 256 x 256 x 35
    assert select_series(series, "largest MR") is mr_info
    assert select_series(series, "largest ct") is ct_info
    assert select_series(series, mr_info.uid) is mr_info
    with pytest.raises(SeriesNotFoundError, match="no PT series"):
        select_series(series, "largest PT")
    with pytest.raises(SeriesNotFoundError, match="available"):
        select_series(series, "1.2.3.4")


def _read(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im)


def test_run_recipe_gives_the_pixels_of_render(tmp_path: Path, ct: shearcast.Volume) -> None:
    recipe = _full_recipe()
    files = run_recipe(recipe, ct, tmp_path / "api")
    assert [f.name for f in files] == recipe.output_names()
    for name, camera in recipe.views().items():
        tf = TransferFunction.preset("ct-soft-tissue")
        direct = render(ct, tf, camera=camera, size=SIZE, step=0.75, lighting=recipe.lighting,
                        background=(0.1, 0.2, 0.3))  # fmt: skip
        np.testing.assert_array_equal(_read(tmp_path / "api" / f"{name}.tiff"), direct)
    assert not list((tmp_path / "api").glob(".*"))


def test_run_recipe_on_a_folder_uses_the_selector(
    tmp_path: Path, two_series: Path, sample_mr_dir: Path
) -> None:
    recipe = Recipe(series="largest MR", transfer_function="auto", mode="mip", size=SIZE,
                    cameras={"lat": Camera.standard("left")})  # fmt: skip
    (path,) = run_recipe(recipe, two_series, tmp_path / "a")
    mr = shearcast.load(sample_mr_dir)
    (expected,) = run_recipe(recipe, mr, tmp_path / "b")
    np.testing.assert_array_equal(_read(path), _read(expected))
    tf = TransferFunction.preset("mr-default", volume=mr)  # "auto" for MR, fitted to it
    direct = render(mr, tf, camera=Camera.standard("left"), size=SIZE, mode="mip")
    np.testing.assert_array_equal(_read(path), direct)


def test_jpeg_output_drops_alpha(tmp_path: Path, ct: shearcast.Volume) -> None:
    (path,) = run_recipe(Recipe(size=(32, 32), format="jpg"), ct, tmp_path)
    with Image.open(path) as im:
        assert im.format == "JPEG" and im.mode == "RGB" and im.size == (32, 32)
    with pytest.raises(ParameterError, match="Recipe"):
        run_recipe({"size": [32, 32]}, ct, tmp_path)  # type: ignore[arg-type]


def test_cli_render_recipe_gives_the_api_pixels(
    tmp_path: Path, two_series: Path, ct: shearcast.Volume, capsys: pytest.CaptureFixture[str]
) -> None:
    from shearcast.cli import main

    recipe = _full_recipe()
    recipe_file = recipe.save(tmp_path / "recipe.json")
    # The folder holds CT and MR; the recipe's "largest CT" picks the CT.
    assert (
        main(["render", str(two_series), "--recipe", str(recipe_file), "-o", str(tmp_path / "cli")])
        == 0
    )
    assert "wrote 5 images" in capsys.readouterr().out
    api = run_recipe(recipe, ct, tmp_path / "api")
    for path in api:
        assert (tmp_path / "cli" / path.name).read_bytes() == path.read_bytes()
    # --series overrides the selector.
    from shearcast.io.dicom import scan

    mr_uid = next(s.uid for s in scan(two_series).series if s.modality == "MR")
    mip = Recipe(transfer_function="mip", mode="mip", size=SIZE, cameras=None)
    mip_file = mip.save(tmp_path / "mip.json")
    argv = [
        "render",
        str(two_series),
        "--recipe",
        str(mip_file),
        "--series",
        mr_uid,
        "-o",
        str(tmp_path / "mr"),
    ]
    assert main(argv) == 0
    mr = shearcast.load(two_series, series=mr_uid)
    (expected,) = run_recipe(mip, mr, tmp_path / "mr_api")
    assert (tmp_path / "mr" / "anterior.png").read_bytes() == expected.read_bytes()
    assert (
        main(["render", str(two_series), "--recipe", str(tmp_path / "none.json"), "-o", "x"]) == 1
    )
