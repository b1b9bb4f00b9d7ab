# SPDX-License-Identifier: BSD-3-Clause
"""The viewer's state as a render recipe and back (Qt-free; ``docs/recipes.md``).

:func:`recipe_from_state` writes what the 3D view shows: the loaded series' UID as the
series selector, the current transfer function in full (not a preset name, so the recipe
gives the same pixels even after edits), algorithm, mode, iso value, shading, lighting, the
current camera and the view's size. The viewer always renders with the recipe defaults
``step=1`` and an opaque black background, so those are what the recipe says.

:func:`apply_recipe` does the reverse on the current volume: camera (the first of the
recipe's views), transfer function (presets fitted to the volume, as
:meth:`Recipe.resolve_transfer_function` does), algorithm, mode, iso value, shading and
lighting. What the viewer cannot show (other views, a non-default step or background, an
algorithm it does not offer) is left out and described in the returned notes.
"""

from __future__ import annotations

from collections.abc import Sequence

from shearcast.errors import ParameterError
from shearcast.recipe import Recipe
from shearcast.viewer.model import ALGORITHMS, ViewState, default_preset
from shearcast.viewer.rendering import available_algorithms

__all__ = ["VIEW_NAME", "apply_recipe", "recipe_from_state"]

#: The camera name (and so the output file stem) of a recipe saved from the viewer.
VIEW_NAME = "view"

_DEFAULTS = Recipe()


def recipe_from_state(
    state: ViewState, *, series: str | None, size: tuple[int, int], name: str = ""
) -> Recipe:
    """The recipe that renders what the viewer shows at ``size`` = (w, h).

    Parameters
    ----------
    state : ViewState
        Needs a volume.
    series : str or None
        The loaded series' UID (:attr:`SeriesInfo.uid`); ``None`` for a volume file, which
        holds one volume, so the selector is ``"largest"``.
    size : (width, height)
        Output pixels: the 3D view's size.
    name : str
        Free text kept in the recipe.
    """
    if state.volume is None:
        raise ParameterError("the viewer has no volume to save as a recipe")
    return Recipe(
        name=name,
        series=series or "largest",
        transfer_function=state.transfer_function,
        algorithm=state.algorithm,
        mode=state.mode,
        # The viewer keeps a threshold for every mode; it only means something here.
        iso_value=state.iso_value if state.mode == "isosurface" else None,
        shading=state.shading,
        lighting=state.lighting,
        cameras={VIEW_NAME: state.camera},
        size=size,
        format="png",
    )


def apply_recipe(
    state: ViewState, recipe: Recipe, *, algorithms: Sequence[str] | None = None
) -> list[str]:
    """Show ``recipe`` on the state's volume; return notes on what was left out.

    Parameters
    ----------
    state : ViewState
        Needs a volume; the recipe's series selector is not applied (the volume shown is
        the one the recipe is applied to).
    recipe : Recipe
    algorithms : sequence of str, optional
        The algorithms the viewer can render with (default: those available).
    """
    volume = state.volume
    if volume is None:
        raise ParameterError("open a volume before applying a recipe")
    have = tuple(available_algorithms() if algorithms is None else algorithms)
    notes: list[str] = []
    views = recipe.views()
    name, camera = next(iter(views.items()))
    if len(views) > 1:
        notes.append(f"showing view {name!r}, the first of {len(views)}")
    algorithm = recipe.algorithm
    if algorithm not in have:
        label = ALGORITHMS.get(algorithm, algorithm)
        algorithm = state.algorithm if state.algorithm in have else have[0]
        notes.append(f"{label} is not available in the viewer; using {ALGORITHMS[algorithm]}")
    if not _renders(algorithm, recipe.mode, camera.projection):
        other = next((a for a in have if _renders(a, recipe.mode, camera.projection)), None)
        if other is None:
            raise ParameterError(
                f"no available algorithm renders mode {recipe.mode!r} "
                f"with {camera.projection} projection"
            )
        notes.append(
            f"{ALGORITHMS[algorithm]} does not render this view ({recipe.mode}, "
            f"{camera.projection}); using {ALGORITHMS[other]}"
        )
        algorithm = other
    if recipe.step != _DEFAULTS.step:
        notes.append(f"step {recipe.step:g} ignored (the viewer renders with step 1)")
    if recipe.background != _DEFAULTS.background:
        notes.append("background ignored (the viewer renders over opaque black)")
    tf = recipe.transfer_function
    preset: str | None = None
    if isinstance(tf, str):
        preset = default_preset(volume.modality) if tf == "auto" else tf
    changes: dict[str, object] = {
        "camera": camera,
        "transfer_function": recipe.resolve_transfer_function(volume),
        "preset": preset,
        "algorithm": algorithm,
        "mode": recipe.mode,
        "shading": recipe.shading,
        "lighting": recipe.lighting,
    }
    if recipe.iso_value is not None:
        changes["iso_value"] = recipe.iso_value
    state.update(**changes)
    return notes


def _renders(algorithm: str, mode: str, projection: str) -> bool:
    from shearcast.renderers import get_renderer

    cls = get_renderer(algorithm)
    return mode in cls.modes and projection in cls.projections
