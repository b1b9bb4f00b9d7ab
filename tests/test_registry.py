# SPDX-License-Identifier: BSD-3-Clause
"""The renderer registry: built-ins, run-time registration and entry-point plug-ins."""

from __future__ import annotations

import importlib
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

import shearcast
from shearcast import Camera, ParameterError, Renderer, RenderError, TransferFunction, Volume
from shearcast.renderers import (
    ENTRY_POINT_GROUP,
    RendererBackend,
    available_renderers,
    get_renderer,
    register_renderer,
    unregister_renderer,
)
from shearcast.renderers.raycast import RayCastBackend

VOL = Volume.from_array(np.full((6, 6, 6), 10, np.int16))
TF = TransferFunction(opacity=[(0.0, 0.5)], color=[(0.0, (0.2, 0.4, 0.6))])


class FlatBackend:
    """Paints every pixel with the transfer function's colour at the volume's first value."""

    name: ClassVar[str] = "flat"
    modes: ClassVar[tuple[str, ...]] = ("composite",)
    projections: ClassVar[tuple[str, ...]] = ("parallel",)

    def __init__(self, prepared: shearcast.PreparedVolume) -> None:
        self.value = float(prepared.to_values(prepared.q.flat[0]))
        self.rgba = np.zeros(4)
        self.classified = 0

    def set_transfer_function(self, classification: object) -> None:
        self.classified += 1
        tf = classification.transfer_function  # type: ignore[attr-defined]
        r, g, b, a = tf.evaluate([self.value])[0]
        self.rgba = np.array([r * a, g * a, b * a, a])

    def render(self, view: object, params: object) -> np.ndarray:
        return np.broadcast_to(self.rgba, (view.height, view.width, 4)).astype(np.float32)  # type: ignore[attr-defined]

    @property
    def memory_bytes(self) -> int:
        return 32


@pytest.fixture
def flat() -> Iterator[str]:
    register_renderer("flat-test", FlatBackend)  # type: ignore[arg-type]
    yield "flat-test"
    unregister_renderer("flat-test")


def test_builtin_ray_caster_is_listed_first_and_satisfies_the_protocol() -> None:
    assert available_renderers()[0] == "ray-cast"
    cls = get_renderer("ray-cast")
    assert cls is RayCastBackend
    assert isinstance(cls(shearcast.PreparedVolume.from_volume(VOL)), RendererBackend)
    assert "composite" in cls.modes and "perspective" in cls.projections


def test_unknown_renderer_lists_the_available_ones() -> None:
    with pytest.raises(ParameterError, match="available algorithms are ray-cast"):
        get_renderer("volpack")
    with pytest.raises(ParameterError):
        get_renderer(3)  # type: ignore[arg-type]


def test_register_render_and_restrictions(flat: str) -> None:
    assert flat in available_renderers()
    r = Renderer(VOL, TF, algorithm=flat)
    img = r.render_float(Camera(), size=(5, 4))
    np.testing.assert_allclose(img[0, 0], [0.1, 0.2, 0.3, 0.5], atol=1e-6)
    assert r.memory_bytes == r.prepared.nbytes + 32
    with pytest.raises(ParameterError, match="supports modes composite"):
        r.render(size=(4, 4), mode="mip")
    with pytest.raises(ParameterError, match="supports projection parallel"):
        r.render(Camera(projection="perspective"), size=(4, 4))
    # Switching algorithms keeps both backends; the transfer function reaches each lazily.
    r.algorithm = "ray-cast"
    r.render(size=(4, 4))
    r.transfer_function = TransferFunction(opacity=[(0.0, 1.0)])
    r.algorithm = flat
    assert r.render_float(size=(2, 2))[0, 0, 3] == pytest.approx(1.0)
    assert r.backend.classified == 2  # type: ignore[attr-defined]


def test_registration_errors(flat: str) -> None:
    with pytest.raises(ParameterError, match="already registered"):
        register_renderer(flat, FlatBackend)  # type: ignore[arg-type]
    register_renderer(flat, FlatBackend, replace=True)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="built-in"):
        register_renderer("ray-cast", FlatBackend)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="renderer name"):
        register_renderer("Bad Name", FlatBackend)  # type: ignore[arg-type]
    with pytest.raises(RenderError, match="lacks"):
        register_renderer("incomplete", object)  # type: ignore[arg-type]
    with pytest.raises(RenderError, match="not a class"):
        register_renderer("instance", FlatBackend.__init__)  # type: ignore[arg-type]


def _fake_distribution(root: Path, entry_points: str, module_source: str) -> None:
    """A minimal installed distribution: a module and a .dist-info with entry_points.txt."""
    (root / "shearcast_fake_plugin.py").write_text(textwrap.dedent(module_source))
    info = root / "shearcast_fake_plugin-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: shearcast-fake-plugin\nVersion: 1.0\n"
    )
    (info / "entry_points.txt").write_text(
        f"[{ENTRY_POINT_GROUP}]\n{textwrap.dedent(entry_points)}"
    )


@pytest.fixture
def plugin_path(tmp_path: Path) -> Iterator[Path]:
    sys.path.insert(0, str(tmp_path))
    importlib.invalidate_caches()
    yield tmp_path
    sys.path.remove(str(tmp_path))
    sys.modules.pop("shearcast_fake_plugin", None)
    importlib.invalidate_caches()


def test_entry_point_plugin_is_listed_and_renders(plugin_path: Path) -> None:
    _fake_distribution(
        plugin_path,
        "fake-reference = shearcast_fake_plugin:Backend\nbroken = shearcast_fake_plugin:Missing\n",
        """
        from shearcast.reference import ReferenceBackend

        class Backend(ReferenceBackend):
            name = "fake-reference"
        """,
    )
    names = available_renderers()
    assert "fake-reference" in names and "broken" in names
    assert "shearcast_fake_plugin" not in sys.modules  # listing does not import plug-ins
    r = Renderer(VOL, TF, algorithm="fake-reference")
    img = r.render_float(Camera(azimuth=20), size=(12, 12), shading=False)
    from shearcast.reference import render_reference

    expected = render_reference(VOL, TF, camera=Camera(azimuth=20), size=(12, 12), shading=False)
    np.testing.assert_allclose(img, expected, atol=1e-6)
    assert img[6, 6, 3] > 0.5
    with pytest.raises(RenderError, match=r"broken.*failed to load"):
        get_renderer("broken")
