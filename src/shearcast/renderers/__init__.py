# SPDX-License-Identifier: BSD-3-Clause
"""The renderer registry: rendering algorithms looked up by name.

A *backend* renders one prepared volume (:class:`shearcast.render.PreparedVolume`); it is a
class satisfying :class:`RendererBackend`. :class:`shearcast.Renderer` owns the prepared
volume and one backend per algorithm it has used, so switching algorithms never redoes the
quantization.

Three sources, looked up in this order:

1. built-ins, listed in :data:`BUILTIN_RENDERERS` as ``"module:Class"`` (imported on first
   use): ``"ray-cast"`` (:mod:`shearcast.renderers.raycast`) and ``"shear-warp"``;
2. :func:`register_renderer` at run time;
3. the ``shearcast.renderers`` entry-point group of installed distributions (the entry
   point's name is the algorithm name, its value ``"package.module:Class"``); see
   ``docs/plugins.md``.

Adding a built-in: put the backend in ``shearcast/renderers/<name>.py`` and add one line to
:data:`BUILTIN_RENDERERS`.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import re
import threading
from typing import TYPE_CHECKING, ClassVar, Protocol, runtime_checkable

import numpy as np

from shearcast.errors import ParameterError, RenderError

if TYPE_CHECKING:
    from shearcast.camera import ViewSpec
    from shearcast.render import Classification, FrameParams, PreparedVolume

__all__ = [
    "BUILTIN_RENDERERS",
    "ENTRY_POINT_GROUP",
    "RendererBackend",
    "available_renderers",
    "get_renderer",
    "register_renderer",
]

#: The entry-point group third-party renderers register in.
ENTRY_POINT_GROUP = "shearcast.renderers"

#: Built-in algorithms: name -> "module:Class", imported on first use.
BUILTIN_RENDERERS: dict[str, str] = {
    "ray-cast": "shearcast.renderers.raycast:RayCastBackend",
    "shear-warp": "shearcast.renderers.shear_warp:ShearWarpBackend",
}

_NAME = re.compile(r"^[a-z0-9][a-z0-9_.-]*$")


@runtime_checkable
class RendererBackend(Protocol):
    """What a rendering algorithm implements.

    Class attributes
    ----------------
    name : str
        The algorithm name it is registered under (e.g. ``"ray-cast"``).
    modes : tuple of str
        The compositing modes it supports, a subset of ``shearcast.render.MODES``.
    projections : tuple of str
        ``"parallel"`` and/or ``"perspective"``.

    Methods
    -------
    ``__init__(prepared)``
        Build view-independent, transfer-function-independent structures (e.g. gradients)
        from a :class:`~shearcast.render.PreparedVolume`. Must not modify it.
    ``set_transfer_function(classification)``
        Called before the first frame and whenever the transfer function changes, with a
        :class:`~shearcast.render.Classification` (the function, its tables and their native
        form); rebuild what depends on it (min-max block visibility, run-length encodings).
    ``render(view, params)``
        Render one frame: :class:`~shearcast.camera.ViewSpec` and
        :class:`~shearcast.render.FrameParams` in, float32 ``(h, w, 4)`` *premultiplied*
        RGBA out (not yet composited over the background). Must release the GIL for long
        native work and be safe to call concurrently on *different* backend instances.
    ``memory_bytes``
        Bytes held by its acceleration structures (not counting the prepared volume).
    ``last_preprocess_ms`` (optional)
        Milliseconds of the last ``render`` call spent on preprocessing done lazily (e.g. the
        shear-warp's per-axis encodings, built by the first frame that needs an axis).
        :class:`~shearcast.Renderer` reports them as preprocessing, not as frame time.
        Backends without it do all their preprocessing in ``__init__`` and
        ``set_transfer_function``.
    ``render_rgba8(view, params)`` (optional)
        The frame already composited over ``params.background``: uint8 ``(h, w, 4)``
        straight RGBA, byte-identical to ``compose(render(view, params), background)``.
        :meth:`~shearcast.Renderer.render` uses it when present (the shear-warp composes
        inside its warp, without a full-size float image; the ray caster each image tile as
        it finishes it); ``render_float`` always calls ``render``.
    ``render_rgba8_into(view, params, out)`` (optional)
        The same bytes written into ``out``, a writeable C-contiguous uint8 ``(h, w, 4)``
        array (checked by :meth:`~shearcast.Renderer.render`), for
        ``Renderer.render(..., out=out)``; without it the frame is copied into ``out``.
    """

    name: ClassVar[str]
    modes: ClassVar[tuple[str, ...]]
    projections: ClassVar[tuple[str, ...]]

    def __init__(self, prepared: PreparedVolume) -> None: ...

    def set_transfer_function(self, classification: Classification) -> None: ...

    def render(self, view: ViewSpec, params: FrameParams) -> np.ndarray: ...

    @property
    def memory_bytes(self) -> int: ...


_lock = threading.Lock()
_registered: dict[str, type[RendererBackend]] = {}
_loaded_builtins: dict[str, type[RendererBackend]] = {}


def _check_name(name: object) -> str:
    if not isinstance(name, str) or not _NAME.match(name):
        raise ParameterError(
            f"renderer name must be lower-case letters, digits, '-', '_' or '.', got {name!r}"
        )
    return name


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    found: dict[str, importlib.metadata.EntryPoint] = {}
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep)
    return found


def _check_backend(cls: object, name: str, origin: str) -> type[RendererBackend]:
    if not isinstance(cls, type):
        raise RenderError(f"renderer {name!r} from {origin} is not a class: {cls!r}")
    missing = [
        attr
        for attr in ("modes", "projections", "set_transfer_function", "render", "memory_bytes")
        if not hasattr(cls, attr)
    ]
    if missing:
        raise RenderError(
            f"renderer {name!r} from {origin} lacks {', '.join(missing)} "
            "(see shearcast.renderers.RendererBackend)"
        )
    return cls


def register_renderer(name: str, cls: type[RendererBackend], *, replace: bool = False) -> None:
    """Register a backend class under ``name``.

    Parameters
    ----------
    name : str
        Lower-case letters, digits, ``-``, ``_`` and ``.``.
    cls : type
        A class satisfying :class:`RendererBackend`.
    replace : bool, optional
        Allow replacing an earlier registration (never a built-in).

    Raises
    ------
    ParameterError
        For a bad name, a name taken by a built-in, or an existing registration without
        ``replace=True``.
    """
    _check_name(name)
    if name in BUILTIN_RENDERERS:
        raise ParameterError(f"renderer name {name!r} is a built-in and cannot be replaced")
    backend = _check_backend(cls, name, "register_renderer")
    with _lock:
        if name in _registered and not replace:
            raise ParameterError(
                f"renderer {name!r} is already registered; pass replace=True to replace it"
            )
        _registered[name] = backend


def unregister_renderer(name: str) -> None:
    """Remove a renderer added by :func:`register_renderer` (a no-op for unknown names)."""
    with _lock:
        _registered.pop(name, None)


def available_renderers() -> tuple[str, ...]:
    """Names of every renderer: built-ins, then registered, then entry points (sorted).

    Entry points are listed without importing them.
    """
    with _lock:
        names = list(BUILTIN_RENDERERS) + sorted(
            n for n in _registered if n not in BUILTIN_RENDERERS
        )
    names += sorted(n for n in _entry_points() if n not in names)
    return tuple(names)


def get_renderer(name: str) -> type[RendererBackend]:
    """The backend class registered under ``name``.

    Raises
    ------
    ParameterError
        For an unknown name (the message lists the available ones).
    RenderError
        When a built-in or plug-in fails to import or is not a backend class.
    """
    if not isinstance(name, str):
        raise ParameterError(f"algorithm must be a string, got {name!r}")
    with _lock:
        if name in _loaded_builtins:
            return _loaded_builtins[name]
        if name in _registered:
            return _registered[name]
    if name in BUILTIN_RENDERERS:
        module_name, _, attr = BUILTIN_RENDERERS[name].partition(":")
        try:
            cls = getattr(importlib.import_module(module_name), attr)
        except (ImportError, AttributeError) as exc:
            raise RenderError(f"built-in renderer {name!r} is unavailable: {exc}") from exc
        backend = _check_backend(cls, name, module_name)
        with _lock:
            _loaded_builtins[name] = backend
        return backend
    eps = _entry_points()
    if name in eps:
        ep = eps[name]
        dist = getattr(ep, "dist", None)
        origin = f"entry point {ep.value!r}" + (f" of {dist.name}" if dist is not None else "")
        try:
            cls = ep.load()
        except Exception as exc:  # a broken plug-in must not look like a shearcast bug
            raise RenderError(
                f"renderer plug-in {name!r} ({origin}) failed to load: {exc}"
            ) from exc
        return _check_backend(cls, name, origin)
    raise ParameterError(
        f"unknown algorithm {name!r}; available algorithms are " + ", ".join(available_renderers())
    )
