# SPDX-License-Identifier: BSD-3-Clause
"""The viewer's Qt-free parts: the view state, camera gestures, projection, rendering adapter,
and the import contract (``import shearcast`` and the model never import Qt)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from shearcast.camera import Camera
from shearcast.errors import ParameterError
from shearcast.lighting import Lighting
from shearcast.recipe import Recipe
from shearcast.transfer import TransferFunction
from shearcast.viewer.model import ViewState, default_preset, patient_axes
from shearcast.viewer.projection import world_to_pixel
from shearcast.viewer.recipes import apply_recipe, recipe_from_state
from shearcast.viewer.rendering import RendererCache
from shearcast.volume import Volume


def _phantom(modality: str = "CT") -> Volume:
    a = np.full((20, 24, 28), -1000, np.int16)
    a[5:15, 6:18, 7:21] = 400
    return Volume.from_array(a, spacing=(2.0, 1.0, 1.0), modality=modality)


def test_observers_get_the_changed_fields_only() -> None:
    state = ViewState()
    seen: list[set[str]] = []
    unsubscribe = state.subscribe(seen.append)
    state.update(mode="mip", algorithm=state.algorithm)
    assert seen == [{"mode"}]
    state.update(mode="mip")  # no change, no notification
    assert seen == [{"mode"}]
    unsubscribe()
    state.update(mode="average")
    assert seen == [{"mode"}]


def test_update_validates_choices_and_names() -> None:
    state = ViewState()
    with pytest.raises(ParameterError, match="composite"):
        state.update(mode="xray")
    with pytest.raises(ParameterError, match="ray-cast"):
        state.update(algorithm="splatting")
    with pytest.raises(ParameterError, match="unknown view state field"):
        state.update(colour="red")


def test_editing_the_transfer_function_forgets_the_preset() -> None:
    state = ViewState()
    state.apply_preset("ct-soft-tissue")
    assert state.preset == "ct-soft-tissue"
    state.update(transfer_function=state.transfer_function.with_window(100, 200))
    assert state.preset is None


@pytest.mark.parametrize(("modality", "preset"), [("CT", "ct-bone"), ("MR", "mr-default")])
def test_set_volume_picks_the_modality_preset_and_centres_the_cursor(
    modality: str, preset: str
) -> None:
    state = ViewState()
    state.update(camera=Camera(azimuth=40, zoom=3))
    vol = _phantom(modality)
    state.set_volume(vol)
    assert default_preset(modality) == preset
    assert state.preset == preset
    assert state.camera == Camera()
    assert state.cursor == (10, 12, 14)
    frame = state.frame()
    assert frame is not None and frame.volume is vol


def test_orbit_zoom_pan_and_standard_views() -> None:
    state = ViewState()
    state.orbit(-100, 0)  # drag left: the camera moves towards the patient's left
    assert state.camera.azimuth == pytest.approx(40.0)
    state.orbit(0, 1000)
    assert state.camera.elevation == 90.0  # clamped
    state.zoom_by(2.0)
    state.zoom_by(1000.0)
    assert state.camera.zoom == 50.0
    state.pan_by(50, -25, (500, 400))
    assert state.camera.pan == pytest.approx((0.125, -0.0625))
    state.set_projection("perspective")
    state.standard_view("left")
    assert (state.camera.azimuth, state.camera.elevation) == (90.0, 0.0)
    assert state.camera.zoom == 50.0 and state.camera.projection == "perspective"
    state.reset_camera()
    assert state.camera == Camera(projection="perspective")
    with pytest.raises(ParameterError, match="anterior"):
        state.standard_view("oblique")


def test_patient_axes_for_axial_and_sagittal_stacks() -> None:
    assert patient_axes(_phantom()) == (2, 1, 0)
    # A sagittal stack: i runs posterior, j inferior, k towards the patient's left.
    sag = Volume.from_array(
        np.zeros((4, 5, 6), np.int16), direction=[[0, 0, 1], [1, 0, 0], [0, -1, 0]]
    )
    assert patient_axes(sag) == (0, 2, 1)


def test_projection_puts_the_patient_left_on_the_image_right() -> None:
    vol = _phantom()
    cam = Camera()
    size = (200, 100)
    cx, cy = world_to_pixel(cam, vol, size, vol.center) or (0, 0)
    assert (cx, cy) == pytest.approx((100.0, 50.0))
    left = vol.center + np.array([10.0, 0.0, 0.0])  # +x LPS: the patient's left
    up = vol.center + np.array([0.0, 0.0, 10.0])  # +z: superior
    lx, _ = world_to_pixel(cam, vol, size, left) or (0, 0)
    _, uy = world_to_pixel(cam, vol, size, up) or (0, 0)
    assert lx > cx and uy < cy
    persp = world_to_pixel(Camera(projection="perspective"), vol, size, vol.center)
    assert persp == pytest.approx((100.0, 50.0))


def test_renderer_cache_keeps_one_renderer_and_follows_the_state() -> None:
    state = ViewState()
    state.set_volume(_phantom())
    state.update(algorithm="ray-cast")
    cache = RendererCache()
    settings = state.frame()
    assert settings is not None
    frame = cache.render(settings, (48, 32))
    assert frame.image.shape == (32, 48, 4) and frame.image[..., :3].max() > 0
    assert frame.milliseconds > 0
    r = cache.renderer(settings)
    state.update(transfer_function=TransferFunction(opacity=[(0, 0.0), (1, 0.0)]))
    settings2 = state.frame()
    assert settings2 is not None
    blank = cache.render(settings2, (48, 32))
    assert cache.renderer(settings2) is r
    assert blank.image[..., :3].max() == 0


def test_import_shearcast_never_imports_qt() -> None:
    code = (
        "import sys, shearcast, shearcast.io, shearcast.render, shearcast.renderers, "
        "shearcast.cli, shearcast.viewer, shearcast.viewer.model, shearcast.viewer.rendering, "
        "shearcast.viewer.projection, shearcast.viewer.recipes\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('PySide6', 'shiboken6'))\n"
        "print(bad)\n"
        "sys.exit(1 if bad else 0)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_a_recipe_from_the_state_applies_back_to_the_same_state() -> None:
    state = ViewState()
    state.set_volume(_phantom())
    state.update(
        camera=Camera(azimuth=25, elevation=-10, zoom=1.5, pan=(0.1, 0.0)),
        transfer_function=state.transfer_function.with_window(300, 700),
        algorithm="ray-cast",
        mode="isosurface",
        iso_value=123.0,
        shading=False,
        lighting=Lighting(ambient=0.25, specular=0.6),
    )
    recipe = recipe_from_state(state, series="1.2.3#2", size=(64, 48))
    assert Recipe.from_json(recipe.to_json()) == recipe
    assert (recipe.series, recipe.size, recipe.iso_value) == ("1.2.3#2", (64, 48), 123.0)
    before = state.frame()
    other = ViewState()
    other.set_volume(state.volume)  # type: ignore[arg-type]
    assert apply_recipe(other, recipe, algorithms=("shear-warp", "ray-cast")) == []
    assert other.frame() == before and other.preset is None
    # A volume file has no series UID: the selector is the rule that picks its only volume.
    state.update(mode="composite")
    file_recipe = recipe_from_state(state, series=None, size=(64, 48))
    assert file_recipe.series == "largest" and file_recipe.iso_value is None
    with pytest.raises(ParameterError, match="no volume"):
        recipe_from_state(ViewState(), series=None, size=(8, 8))


def test_apply_recipe_fits_presets_and_notes_what_the_viewer_cannot_show() -> None:
    state = ViewState()
    with pytest.raises(ParameterError, match="open a volume"):
        apply_recipe(state, Recipe())
    vol = _phantom("MR")
    state.set_volume(vol)
    doc = {"algorithm": "shear-warp", "mode": "average", "step": 0.5, "background": [1, 1, 1]}
    recipe = Recipe.from_dict({**doc, "cameras": ["left", "right"]})
    notes = apply_recipe(state, recipe, algorithms=("shear-warp", "ray-cast"))
    assert state.preset == "mr-default"
    assert state.transfer_function == TransferFunction.preset("mr-default", volume=vol)
    assert state.algorithm == "ray-cast" and state.mode == "average"  # shear-warp has no average
    assert state.camera == Camera.standard("left")  # the first view
    assert len(notes) == 4 and "'left', the first of 2" in notes[0] and "Ray casting" in notes[1]
    assert "step 0.5" in notes[2] and "background" in notes[3]
    # An algorithm the viewer does not offer keeps the current one.
    notes = apply_recipe(state, Recipe(algorithm="ray-cast"), algorithms=("shear-warp",))
    assert state.algorithm == "shear-warp" and "not available" in notes[0]
