# SPDX-License-Identifier: BSD-3-Clause
"""``shearcast render --recipe FILE``: replay a render recipe (docs/recipes.md).

The recipe supplies the transfer function, algorithm, mode, lighting, views, size and
format; the command line supplies the data (``PATH``, ``--series`` overriding the recipe's
series selector, ``--spacing``), the output folder (``-o DIR``) and ``--threads``. The images
come from :func:`shearcast.recipe.run_recipe`, so they are the API's pixels.
"""

from __future__ import annotations

import argparse
import dataclasses

__all__ = ["add_recipe_option", "run_recipe_command"]


def add_recipe_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--recipe FILE`` to a render-like command."""
    parser.add_argument(
        "--recipe",
        metavar="FILE",
        help="replay a render recipe (docs/recipes.md): its transfer function, views, size and "
        "format replace the options; -o is then a folder getting one image per view",
    )


def run_recipe_command(args: argparse.Namespace) -> int:
    """Load the data the recipe selects, render every view into ``args.output``."""
    from shearcast.cli._options import load_volume
    from shearcast.recipe import Recipe, load_for_recipe, run_recipe

    recipe = Recipe.load(args.recipe)
    if getattr(args, "series", None):
        recipe = dataclasses.replace(recipe, series=args.series)
    if getattr(args, "spacing", None) is not None:
        volume = load_volume(args)  # .npy / .den: one volume, the selector does not apply
    else:
        volume = load_for_recipe(recipe, args.path)
    files = run_recipe(recipe, volume, args.output, threads=getattr(args, "threads", None))
    print(f"rendered {volume!r}")
    print(f"  recipe {args.recipe}: {len(files)} view(s), {recipe.algorithm}, {recipe.mode}")
    print(f"wrote {len(files)} images to {args.output}")
    return 0
