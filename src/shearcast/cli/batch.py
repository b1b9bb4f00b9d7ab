# SPDX-License-Identifier: BSD-3-Clause
"""``shearcast batch``: every series under a folder to renderings, slices and an index."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from shearcast.cli.slices import add_slice_options, int_at_least, slice_options

__all__ = ["register", "run"]

_EPILOG = """\
examples:
  shearcast batch /data/studies -o out
  shearcast batch /data/studies -o out --recipe bone.json --slices --slices-every 4 --workers 4
  shearcast batch /shared/studies -o /shared/out --recipe bone.json --scheduler tcp://head:8786

Per series, OUT/<series key>/ gets info.json (as 'shearcast info --json'), renders/ (the
recipe's views; default: the anterior view at 256x256 with the modality's preset), slices/
with --slices, thumb.png and a done-marker; OUT/index.csv and OUT/index.html list them all.
A failed series is recorded and the batch goes on; re-running skips finished series.
--scheduler needs the optional extra: pip install 'shearcast[batch]'. See docs/batch.md.
"""


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``batch`` subcommand."""
    parser = subparsers.add_parser(
        "batch",
        help="convert every series under a folder: renderings, slices, info, index",
        description="Find every DICOM series under ROOT and write its renderings, slices and "
        "info report, plus an index (CSV and an HTML gallery) for the whole run.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("root", metavar="ROOT", help="folder searched recursively for DICOM series")
    parser.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output folder")
    parser.add_argument("--recipe", metavar="FILE", help="render recipe JSON (docs/recipes.md)")
    parser.add_argument(
        "--no-render", action="store_true", help="render nothing (info and slices only)"
    )
    parser.add_argument("--slices", action="store_true", help="also export slices (options below)")
    add_slice_options(parser, prefix="slices-")
    parser.add_argument(
        "--workers", type=int_at_least(0), metavar="N",
        help="local worker processes (default: CPU count; 0: in this process)",
    )  # fmt: skip
    parser.add_argument(
        "--scheduler", metavar="ADDRESS",
        help="Dask scheduler address, e.g. tcp://host:8786 (needs shearcast[batch])",
    )  # fmt: skip
    parser.add_argument(
        "--threads", type=int_at_least(0), metavar="N",
        help="load/render threads per series (default: CPU count / workers)",
    )  # fmt: skip
    parser.add_argument("--retry-failed", action="store_true",
                        help="redo series an earlier run recorded as failed")  # fmt: skip
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the batch; exit code 0 when every series converted, 1 when some failed."""
    from shearcast.batch import run_batch
    from shearcast.recipe import Recipe

    recipe = Recipe.load(args.recipe) if args.recipe else None
    options: dict[str, Any] | None = slice_options(args, prefix="slices-") if args.slices else None
    result = run_batch(
        args.root,
        args.output,
        recipe=recipe,
        render=not args.no_render,
        slices=options,
        workers=args.workers,
        scheduler=args.scheduler,
        threads=args.threads or None,
        retry_failed=args.retry_failed,
        progress=not args.no_progress,
    )
    print(
        f"{len(result.series)} series: {result.processed} converted now, {result.skipped} "
        f"already done, {result.failed} failed; index: {result.index_html}"
    )
    for r in result.series:
        if r.status == "error":
            print(f"  failed {r.uid}: {r.error}", file=sys.stderr)
    return 1 if result.failed else 0
