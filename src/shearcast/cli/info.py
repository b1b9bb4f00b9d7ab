# SPDX-License-Identifier: BSD-3-Clause
"""``shearcast info PATH``: the series found under PATH and a geometry report for each."""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from typing import Any

__all__ = ["register", "run"]

#: Version of the ``--json`` document layout (docs/loading.md).
SCHEMA_VERSION = 1

_EXAMPLES = """\
examples:
  shearcast info sample_data/ct_head_phantom_philips/dicom
  shearcast info /data/study --json > report.json
  shearcast info /data/study --series 1.2.840.113619.2.55.3#2
  shearcast info DICOMDIR --no-values      # headers only, no pixel decoding
"""


def register(subparsers: Any) -> None:
    """Add the ``info`` subcommand."""
    parser = subparsers.add_parser(
        "info",
        help="list the DICOM series under a path with a geometry report",
        description=(
            "List every DICOM series under PATH (a folder, searched recursively; a file; a "
            "DICOMDIR) with UID, modality, description, images and dimensions, and per "
            "series a geometry report: spacing, orientation, gantry tilt, slice-spacing "
            "uniformity, rescale, value range, transfer syntaxes and what the loader will "
            "do about each problem."
        ),
        epilog=_EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("path", metavar="PATH", help="folder, file or DICOMDIR")
    parser.add_argument(
        "--json", action="store_true", help="print one JSON document (schema: docs/loading.md)"
    )
    parser.add_argument(
        "--series", metavar="UID", help="report only this series (a uid from the list)"
    )
    parser.add_argument(
        "--no-values",
        action="store_true",
        help="skip decoding pixels (no value range); headers only, fast",
    )
    parser.set_defaults(func=run)


def _value_range(info: Any) -> dict[str, Any]:
    """Load the series as the loader would and measure its values."""
    from shearcast.io.dicom import load_series, value_report

    with warnings.catch_warnings():
        # The report already lists the geometry problems; no need to print them twice.
        warnings.simplefilter("ignore")
        return value_report(load_series(info))


def _text_report(doc: dict[str, Any]) -> str:
    lines = [
        f"{doc['source']}: {len(doc['series'])} series in {doc['n_files']} files"
        + "".join(f", {n} {k.replace('_', '-')} skipped" for k, n in doc["skipped"].items() if n)
    ]
    for s in doc["series"]:
        nz, ny, nx = s["shape"]
        dz, dy, dx = s["spacing"]
        gaps = s["slice_gaps"]
        lines.append("")
        lines.append(f"series {s['uid']}")
        lines.append(
            f"  {s['modality']} #{s['number']} {s['description']!r}: {s['n_images']} images, "
            f"{nx} x {ny} x {nz} (x, y, z)"
        )
        if s["split_reason"]:
            lines.append(f"  split from its UID by: {s['split_reason']}")
        lines.append(f"  spacing      {dx:.4g} x {dy:.4g} x {dz:.4g} mm, {s['orientation_label']}")
        tag = s["gantry_tilt_tag"]
        lines.append(
            f"  tilt         {s['tilt_deg']:+.2f}° from the slice positions"
            + (f" (GantryDetectorTilt {tag:g})" if tag is not None else "")
        )
        if gaps["min_gap"] is not None:
            lines.append(
                f"  slice gaps   {gaps['min_gap']:.4g} .. {gaps['max_gap']:.4g} mm, "
                + ("uniform" if gaps["uniform"] else "NOT uniform")
                + (f", {gaps['missing_slices']} missing" if gaps["missing_slices"] else "")
            )
        resc = s["rescale_values"]
        lines.append(
            "  rescale      "
            + ", ".join(f"slope {a:g} intercept {b:g}" for a, b in resc[:3])
            + (f" (+{len(resc) - 3} more)" if len(resc) > 3 else "")
        )
        bits = s["bits"]
        lines.append(
            f"  pixels       {s['photometric']}, {bits['stored']}/{bits['allocated']} bits "
            f"{'signed' if bits['signed'] else 'unsigned'}, "
            f"transfer syntax {', '.join(s['transfer_syntaxes'])}"
        )
        for p in s["invalid_geometry"]:
            lines.append(f"  left out     {p['image']}: {p['problem']}")
        for p in s["truncated_images"]:
            lines.append(f"  truncated    slice {p['slice']}, {p['image']}: {p['problem']}")
        if "value_range" in s:
            vr = s["value_range"]
            lines.append(f"  values       {vr['min']:g} .. {vr['max']:g} ({vr['dtype']})")
        elif "value_error" in s:
            lines.append(f"  values       cannot be loaded: {s['value_error']}")
        if s["planned_actions"]:
            for a in s["planned_actions"]:
                lines.append(f"  loader will  {a}")
        else:
            lines.append("  loader will  load it as is (regular grid)")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Print the report; return 0."""
    from shearcast.errors import ShearcastError
    from shearcast.io.dicom import scan, select_series

    result = scan(args.path)
    series = list(result.series)
    if args.series is not None:
        series = [select_series(result, args.series)]
    doc = result.to_dict()
    doc["schema_version"] = SCHEMA_VERSION
    doc["series"] = []
    for info in series:
        entry = info.to_dict()
        if not args.no_values:
            try:
                entry["value_range"] = _value_range(info)
            except ShearcastError as exc:
                # A series the loader refuses is still reported, with the reason.
                entry["value_error"] = " ".join(str(exc).split())
        doc["series"].append(entry)
    if not result.series:
        # Nothing to report on is an error: say why in one line (main() prints it).
        select_series(result, None)
    if args.json:
        json.dump(doc, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        print(_text_report(doc))
    return 0
