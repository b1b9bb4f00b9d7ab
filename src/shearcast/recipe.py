# SPDX-License-Identifier: BSD-3-Clause
"""Render recipes: everything needed to reproduce a set of renderings, in one JSON file.

A :class:`Recipe` names which series to use (a UID or a rule such as ``"largest CT"``), the
transfer function (a preset name or a full function), algorithm, compositing mode,
lighting, one or more cameras and/or a turntable, and the output size and format. The JSON
schema is in ``docs/recipes.md``. The command line (``shearcast render --recipe FILE``,
``shearcast batch --recipe FILE``) and the API (:func:`run_recipe`, :meth:`Recipe.images`)
all render through :meth:`Recipe.images`, so one recipe gives the same pixels everywhere.

Examples
--------
>>> from shearcast.recipe import Recipe, Turntable
>>> r = Recipe(transfer_function="ct-bone", turntable=Turntable(frames=4), size=(64, 64))
>>> list(r.views())
['turntable_000', 'turntable_001', 'turntable_002', 'turntable_003']
>>> Recipe.from_json(r.to_json()) == r
True
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from shearcast._jsondoc import JsonDocument
from shearcast._validate import finite
from shearcast.camera import Camera, validate_size
from shearcast.errors import ParameterError, SeriesNotFoundError
from shearcast.lighting import Lighting
from shearcast.transfer import TransferFunction
from shearcast.volume import Volume

if TYPE_CHECKING:
    from shearcast.io.dicom import SeriesInfo

__all__ = [
    "IMAGE_FORMATS",
    "JSON_SCHEMA",
    "SERIES_RULES",
    "Recipe",
    "Turntable",
    "load_for_recipe",
    "run_recipe",
    "select_series",
]

#: The ``schema`` value of a recipe document.
JSON_SCHEMA = "shearcast.recipe"
_JSON_VERSION = 1
#: Output image formats of a recipe.
IMAGE_FORMATS = ("png", "jpg", "tiff")
#: Series selector rules besides a UID: ``"largest"`` or ``"largest <MODALITY>"``.
SERIES_RULES = ("largest", "largest <MODALITY>")
_RULE = re.compile(r"^largest(?:\s+([A-Za-z]{2}))?$")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def _reject_unknown(doc: Mapping[str, Any], known: Sequence[str], what: str) -> None:
    unknown = sorted(set(doc) - set(known))
    if unknown:
        raise ParameterError(
            f"unknown {what} key(s) {', '.join(unknown)}; valid keys are {', '.join(known)}"
        )


def _camera_to_dict(camera: Camera) -> dict[str, Any]:
    d = dataclasses.asdict(camera)
    d["pan"] = list(camera.pan)
    return d


_CAMERA_KEYS = tuple(f.name for f in dataclasses.fields(Camera))
_LIGHTING_KEYS = tuple(f.name for f in dataclasses.fields(Lighting))


def _camera_from_dict(doc: Any, where: str) -> Camera:
    if not isinstance(doc, Mapping):
        raise ParameterError(f"{where} must be an object or a standard view name, got {doc!r}")
    _reject_unknown(doc, (*_CAMERA_KEYS, "name", "view"), where)
    fields = {k: v for k, v in doc.items() if k in _CAMERA_KEYS}
    if "pan" in fields:
        fields["pan"] = tuple(fields["pan"])
    if "view" in doc:
        return Camera.standard(doc["view"], **fields)
    return Camera(**fields)


@dataclasses.dataclass(frozen=True)
class Turntable:
    """A ring of cameras around the patient's superior axis.

    Parameters
    ----------
    frames : int
        Number of views, >= 1.
    start : float
        Azimuth of the first view in degrees (0 = anterior; see :class:`~shearcast.Camera`).
    degrees : float
        Total turn; frame ``i`` is at ``start + i * degrees / frames`` (360: a full loop
        without repeating the first view).
    elevation, zoom, projection, fov
        As for :class:`~shearcast.Camera`, the same for every frame.
    """

    frames: int = 36
    start: float = 0.0
    degrees: float = 360.0
    elevation: float = 0.0
    zoom: float = 1.0
    projection: str = "parallel"
    fov: float = 30.0

    def __post_init__(self) -> None:
        if isinstance(self.frames, bool) or not isinstance(self.frames, int) or self.frames < 1:
            raise ParameterError(
                f"turntable frames must be a positive integer, got {self.frames!r}"
            )
        for name in ("start", "degrees", "elevation", "zoom", "fov"):
            object.__setattr__(self, name, finite(getattr(self, name), f"turntable {name}"))
        self.cameras()  # validates elevation, zoom, projection and fov

    def cameras(self) -> dict[str, Camera]:
        """The frames as ``{"turntable_000": Camera, ...}``."""
        views = {}
        for i in range(self.frames):
            azimuth = self.start + i * self.degrees / self.frames
            azimuth = 180.0 - (180.0 - azimuth) % 360.0  # into (-180, 180], as Camera.orbit
            views[f"turntable_{i:03d}"] = Camera(
                azimuth=azimuth, elevation=self.elevation, zoom=self.zoom,
                projection=self.projection, fov=self.fov,  # type: ignore[arg-type]
            )  # fmt: skip
        return views


def _default_cameras() -> Mapping[str, Camera]:
    return {"anterior": Camera()}


@dataclasses.dataclass(frozen=True)
class Recipe(JsonDocument):
    """A reproducible set of renderings (see ``docs/recipes.md`` for the JSON form).

    Parameters
    ----------
    series : str
        Which series of a folder to render: ``"largest"`` (most voxels), ``"largest CT"`` /
        ``"largest MR"`` / ... (the largest of that Modality), or a series UID as
        ``shearcast info`` lists it. Ignored when the recipe is given a :class:`Volume`.
    transfer_function : str or TransferFunction
        A preset name (:meth:`TransferFunction.presets`; relative presets are fitted to the
        volume), ``"auto"`` for the modality's default preset, or a full function.
    algorithm, mode, iso_value, shading, step, background
        As for :func:`shearcast.render`.
    lighting : Lighting
    cameras : mapping of str to Camera, or sequence of Camera
        Named views; the name is the output file's stem (a sequence is named ``view_00``,
        ``view_01``, ...). Default: the anterior view, unless a turntable is given.
    turntable : Turntable, optional
        Extra views ``turntable_000``, ... after the cameras.
    size : (width, height)
    format : {"png", "jpg", "tiff"}
    name : str
        Free text, kept in the JSON.
    """

    DOCUMENT: ClassVar[str] = "recipe"

    series: str = "largest"
    transfer_function: str | TransferFunction = "auto"
    algorithm: str = "ray-cast"
    mode: str = "composite"
    iso_value: float | None = None
    shading: bool = True
    step: float = 1.0
    lighting: Lighting = dataclasses.field(default_factory=Lighting)
    background: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0)
    cameras: Mapping[str, Camera] | Sequence[Camera] | None = None
    turntable: Turntable | None = None
    size: tuple[int, int] = (512, 512)
    format: str = "png"
    name: str = ""

    def __post_init__(self) -> None:
        from shearcast.render import MODES
        from shearcast.renderers import available_renderers

        if not isinstance(self.series, str) or not self.series.strip():
            raise ParameterError(
                f"series must be a UID or one of {', '.join(SERIES_RULES)}; got {self.series!r}"
            )
        object.__setattr__(self, "series", " ".join(self.series.split()))
        tf = self.transfer_function
        if isinstance(tf, str):
            if tf != "auto" and tf not in TransferFunction.presets():
                valid = ", ".join(("auto", *TransferFunction.presets()))
                raise ParameterError(f"transfer_function preset must be one of {valid}; got {tf!r}")
        elif not isinstance(tf, TransferFunction):
            raise ParameterError(
                "transfer_function must be a preset name or a TransferFunction, "
                f"got {type(tf).__name__}"
            )
        if self.algorithm not in available_renderers():
            valid = ", ".join(available_renderers())
            raise ParameterError(f"algorithm must be one of {valid}; got {self.algorithm!r}")
        if self.mode not in MODES:
            raise ParameterError(f"mode must be one of {', '.join(MODES)}; got {self.mode!r}")
        if self.mode == "isosurface" and self.iso_value is None:
            raise ParameterError("mode 'isosurface' needs iso_value")
        if self.iso_value is not None:
            object.__setattr__(self, "iso_value", finite(self.iso_value, "iso_value"))
        object.__setattr__(self, "step", finite(self.step, "step"))
        object.__setattr__(self, "shading", bool(self.shading))
        if not isinstance(self.lighting, Lighting):
            raise ParameterError(f"lighting must be a Lighting, got {type(self.lighting).__name__}")
        background = tuple(finite(c, "background") for c in self.background)
        if len(background) not in (3, 4):
            raise ParameterError(f"background must be (r, g, b[, a]), got {self.background!r}")
        object.__setattr__(self, "background", background)
        object.__setattr__(self, "cameras", self._named_cameras(self.cameras, self.turntable))
        if self.turntable is not None and not isinstance(self.turntable, Turntable):
            raise ParameterError(f"turntable must be a Turntable, got {self.turntable!r}")
        object.__setattr__(self, "size", validate_size(self.size))
        if self.format not in IMAGE_FORMATS:
            valid = ", ".join(IMAGE_FORMATS)
            raise ParameterError(f"format must be one of {valid}; got {self.format!r}")
        object.__setattr__(self, "name", str(self.name))

    @staticmethod
    def _named_cameras(
        cameras: Mapping[str, Camera] | Sequence[Camera] | None, turntable: Turntable | None
    ) -> Mapping[str, Camera]:
        if cameras is None:
            return {} if turntable is not None else _default_cameras()
        if isinstance(cameras, Mapping):
            named = dict(cameras)
        else:
            named = {f"view_{i:02d}": c for i, c in enumerate(cameras)}
        for name, camera in named.items():
            if not isinstance(name, str) or not _NAME.match(name) or name.startswith("turntable_"):
                raise ParameterError(
                    f"camera names must be letters, digits, '_', '.' or '-' (not starting with "
                    f"'turntable_'); got {name!r}"
                )
            if not isinstance(camera, Camera):
                raise ParameterError(f"camera {name!r} must be a Camera, got {camera!r}")
        if not named and turntable is None:
            raise ParameterError("a recipe needs at least one camera or a turntable")
        return named

    # -- what to render ---------------------------------------------------------------------

    def views(self) -> dict[str, Camera]:
        """Every view to render, by output name: the cameras, then the turntable frames."""
        assert isinstance(self.cameras, Mapping)
        views = dict(self.cameras)
        if self.turntable is not None:
            views.update(self.turntable.cameras())
        return views

    def resolve_transfer_function(self, volume: Volume) -> TransferFunction:
        """The transfer function for ``volume`` (presets fitted to it when relative)."""
        tf = self.transfer_function
        if isinstance(tf, TransferFunction):
            return tf
        name = TransferFunction.default_preset(volume.modality) if tf == "auto" else tf
        return TransferFunction.preset(name, volume=volume)

    def images(
        self, volume: Volume, *, threads: int | None = None
    ) -> Iterator[tuple[str, np.ndarray]]:
        """Render every view; yield ``(name, rgba)`` with straight uint8 RGBA ``(h, w, 4)``.

        One :class:`~shearcast.Renderer` serves all views, so the view-independent work is
        done once. The pixels equal those of :func:`shearcast.render` called with the same
        options.
        """
        from shearcast.render import Renderer

        renderer = Renderer(
            volume, self.resolve_transfer_function(volume), algorithm=self.algorithm
        )
        for name, camera in self.views().items():
            yield name, renderer.render(camera, **self.render_options(threads=threads))

    def render_options(self, *, threads: int | None = None) -> dict[str, Any]:
        """The keyword arguments of :func:`shearcast.render` besides the camera."""
        return {
            "size": self.size,
            "mode": self.mode,
            "lighting": self.lighting,
            "shading": self.shading,
            "step": self.step,
            "threads": threads,
            "background": self.background,
            "iso_value": self.iso_value,
        }

    def output_names(self) -> list[str]:
        """The file names :func:`run_recipe` writes, in order."""
        return [f"{name}.{self.format}" for name in self.views()]

    # -- JSON -------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The JSON document as a dict (schema: ``docs/recipes.md``)."""
        assert isinstance(self.cameras, Mapping)
        tf = self.transfer_function
        lighting = dataclasses.asdict(self.lighting)
        if not isinstance(self.lighting.light, str):
            lighting["light"] = list(self.lighting.light)
        return {
            "schema": JSON_SCHEMA,
            "version": _JSON_VERSION,
            "name": self.name,
            "series": self.series,
            "transfer_function": tf if isinstance(tf, str) else tf.to_dict(),
            "algorithm": self.algorithm,
            "mode": self.mode,
            "iso_value": self.iso_value,
            "shading": self.shading,
            "step": self.step,
            "lighting": lighting,
            "background": list(self.background),
            "cameras": [{"name": n, **_camera_to_dict(c)} for n, c in self.cameras.items()],
            "turntable": None if self.turntable is None else dataclasses.asdict(self.turntable),
            "size": list(self.size),
            "format": self.format,
        }

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> Recipe:
        """Build from the dict form; unknown keys are rejected, missing ones default."""
        if not isinstance(doc, Mapping):
            raise ParameterError(f"a recipe must be a JSON object, got {type(doc).__name__}")
        known = ("schema", "version", *(f.name for f in dataclasses.fields(cls)))
        _reject_unknown(doc, known, "recipe")
        if doc.get("schema", JSON_SCHEMA) != JSON_SCHEMA:
            raise ParameterError(f"schema must be {JSON_SCHEMA!r}, got {doc.get('schema')!r}")
        if doc.get("version", _JSON_VERSION) != _JSON_VERSION:
            raise ParameterError(
                f"unsupported recipe version {doc.get('version')!r}; "
                f"this is version {_JSON_VERSION}"
            )
        kwargs: dict[str, Any] = {k: v for k, v in doc.items() if k not in ("schema", "version")}
        tf = kwargs.get("transfer_function")
        if isinstance(tf, Mapping):
            kwargs["transfer_function"] = TransferFunction.from_dict(tf)
        if kwargs.get("lighting") is not None:
            lighting = kwargs["lighting"]
            if not isinstance(lighting, Mapping):
                raise ParameterError(f"lighting must be an object, got {lighting!r}")
            _reject_unknown(lighting, _LIGHTING_KEYS, "lighting")
            light = lighting.get("light", "headlight")
            fields = dict(lighting, light=light if isinstance(light, str) else tuple(light))
            kwargs["lighting"] = Lighting(**fields)
        else:
            kwargs.pop("lighting", None)
        cameras = kwargs.pop("cameras", None)
        if cameras is not None:
            if not isinstance(cameras, list):
                raise ParameterError(f"cameras must be a list, got {cameras!r}")
            named: dict[str, Camera] = {}
            for i, entry in enumerate(cameras):
                if isinstance(entry, str):
                    named[entry] = Camera.standard(entry)
                    continue
                where = f"cameras[{i}]"
                name = entry.get("name") if isinstance(entry, Mapping) else None
                name = name or (entry.get("view") if isinstance(entry, Mapping) else None)
                named[str(name or f"view_{i:02d}")] = _camera_from_dict(entry, where)
            kwargs["cameras"] = named
        turntable = kwargs.get("turntable")
        if turntable is not None:
            if not isinstance(turntable, Mapping):
                raise ParameterError(f"turntable must be an object, got {turntable!r}")
            _reject_unknown(
                turntable, tuple(f.name for f in dataclasses.fields(Turntable)), "turntable"
            )
            kwargs["turntable"] = Turntable(**turntable)
        for key in ("size", "background"):
            if key in kwargs and isinstance(kwargs[key], list):
                kwargs[key] = tuple(kwargs[key])
        try:
            return cls(**kwargs)
        except TypeError as exc:  # e.g. a wrongly typed field the dataclass cannot take
            raise ParameterError(f"invalid recipe: {exc}") from None


# -- series selection and running --------------------------------------------------------


def select_series(series: Sequence[SeriesInfo], selector: str) -> SeriesInfo:
    """Pick the series a selector names from a scan's series.

    ``"largest"``: most voxels (ties: the first listed); ``"largest CT"``: the largest whose
    Modality is CT; anything else: the series whose ``uid`` (or bare ``series_uid``, when
    that is unique) equals the selector.

    Raises
    ------
    SeriesNotFoundError
        When nothing matches; the message lists what is there.
    """
    available = ", ".join(f"{s.uid} ({s.modality})" for s in series) or "none"
    rule = _RULE.match(selector)
    if rule:
        modality = (rule.group(1) or "").upper()
        pool = [s for s in series if not modality or s.modality.upper() == modality]
        if not pool:
            raise SeriesNotFoundError(
                f"no {modality or 'image'} series for {selector!r}; found: {available}"
            )
        return max(pool, key=lambda s: (math.prod(s.shape), -series.index(s)))
    exact = [s for s in series if s.uid == selector]
    if not exact:
        exact = [s for s in series if s.series_uid == selector]
    if len(exact) == 1:
        return exact[0]
    if exact:
        raise SeriesNotFoundError(
            f"series {selector!r} was split into {len(exact)} series; use one of "
            + ", ".join(s.uid for s in exact)
        )
    raise SeriesNotFoundError(f"series {selector!r} not found; available: {available}")


def load_for_recipe(recipe: Recipe, path: str | os.PathLike[str]) -> Volume:
    """Load the volume a recipe's series selector names from a DICOM folder or a file.

    Volume files (NIfTI, NRRD, ...) hold one volume, which is used whatever the selector.
    """
    import shearcast
    from shearcast.io.dicom import load_series, scan
    from shearcast.io.formats import file_format

    if not Path(path).is_dir() and file_format(path) is not None:
        return shearcast.load(path)
    result = scan(path)
    return load_series(select_series(result.series, recipe.series))


def run_recipe(
    recipe: Recipe,
    volume_or_path: Volume | str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    threads: int | None = None,
) -> list[Path]:
    """Render a recipe's views into ``out_dir`` as ``<view name>.<format>``.

    Parameters
    ----------
    recipe : Recipe
    volume_or_path : Volume or path
        A loaded volume, or a DICOM folder/file (the recipe's series selector picks the
        series) or a volume file.
    out_dir : path
        Created if missing; each image is written atomically.
    threads : int, optional
        Render threads (images are identical for any count).

    Returns
    -------
    list of Path
        The files written, in view order.
    """
    if not isinstance(recipe, Recipe):
        raise ParameterError(
            f"recipe must be a shearcast.recipe.Recipe, got {type(recipe).__name__}"
        )
    volume = (
        volume_or_path
        if isinstance(volume_or_path, Volume)
        else load_for_recipe(recipe, volume_or_path)
    )
    from shearcast.image import save_image

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # JPEG has no alpha: composite over the recipe's background, as the renderer did.
    background = recipe.background[:3]
    return [
        save_image(rgba, out / f"{name}.{recipe.format}", background=background)
        for name, rgba in recipe.images(volume, threads=threads)
    ]
