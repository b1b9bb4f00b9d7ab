# SPDX-License-Identifier: BSD-3-Clause
"""Shared helpers for the peer benchmarks (``bench_raycast.py``, ``bench_volpack.py``).

The rule every bench follows ("same run"): all contenders are measured in one process run,
frame by frame interleaved over the same views (see :func:`interleaved_sweep`), so machine
load hits them alike and the ratio of their medians is what counts. The machine these run
on is shared (2 cores, other people building), so absolute numbers are noisy; ratios of
medians over a 36-view sweep are stable.

Data helpers:

* :func:`sample_ct`: the bundled CT (``sample_data/ct_head_phantom_philips/dicom``, 512x512x28,
  5 mm slices) as ``int16`` HU, through ``shearcast.load`` or, while the DICOM loader is not
  there, pydicom directly (slices sorted by ImagePositionPatient along the slice normal).
* :func:`resampled_ct`: the same CT trilinearly upsampled to 512x512x300 (nearly isotropic:
  135 mm over 299 intervals is 0.4515 mm against 0.4512 mm pixels).
* :func:`brainsmall`: VolPack's example MR head (128x128x84 ``uint8``) and
  :func:`upsample_trilinear` to 256x256x168 and 512x512x336.

Arrays are ``(z, y, x)`` as everywhere in shearcast; spacings ``(dz, dy, dx)`` in mm.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import argparse

def use_site(site: str) -> None:
    """Import shearcast from ``site`` (a directory holding another build's ``shearcast``
    package, e.g. ``pip install --target``) instead of the editable install: drop the editable
    finders, which would resolve it first. Call it before shearcast is imported."""
    sys.meta_path[:] = [
        f
        for f in sys.meta_path
        if "editable" not in type(f).__module__.lower()
        and "scikit_build" not in type(f).__module__.lower()
    ]
    sys.path.insert(0, site)


# Every bench that imports this module honours SHEARCAST_SITE=DIR: it times or checks that
# build (docs/benchmarks.md's comparisons between builds; e.g. bench_volpack.py --shapes 128
# under two builds' sites, alternated).
if os.environ.get("SHEARCAST_SITE"):
    use_site(os.environ["SHEARCAST_SITE"])

REPO = Path(__file__).resolve().parent.parent
SAMPLE_CT = REPO / "sample_data" / "ct_head_phantom_philips" / "dicom"
VOLPACK_EXAMPLES = Path("/usr/share/doc/libvolpack1-dev/examples")
BRAINSMALL = VOLPACK_EXAMPLES / "brainsmall.den"
IMAGES = REPO / "docs" / "images"

#: The 36-view sweep of the issues: azimuths 0, 10, ..., 350 degrees.
FULL_AZIMUTHS = tuple(float(a) for a in range(0, 360, 10))
#: ``--quick``: 6 views of the same sweep.
QUICK_AZIMUTHS = tuple(float(a) for a in range(0, 360, 60))


# -- machine and run description ------------------------------------------------------------


def machine() -> dict[str, Any]:
    """nproc, CPU model, load average and date: what ``docs/benchmarks.md`` records."""
    model = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    return {
        "nproc": os.cpu_count(),
        "cpu": model,
        "loadavg": [round(x, 2) for x in load],
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "python": platform.python_version(),
    }


def print_machine(info: dict[str, Any]) -> None:
    print(
        f"machine: {info['nproc']} cores, {info['cpu']}, load average "
        f"{' '.join(str(x) for x in info['loadavg'])} (1/5/15 min), {info['date']}"
    )


# -- timing ---------------------------------------------------------------------------------


@dataclass
class Samples:
    """Per-frame milliseconds of one contender on one configuration."""

    ms: list[float] = field(default_factory=list)

    @property
    def median(self) -> float:
        return statistics.median(self.ms) if self.ms else float("nan")

    @property
    def min(self) -> float:
        return min(self.ms) if self.ms else float("nan")


#: A contender's frame: render view number ``i``; return its own measured milliseconds (when it
#: times itself, e.g. the C harness) or ``None`` to be timed here by wall clock.
Frame = Callable[[int], "float | None"]


def interleaved_sweep(
    frames: dict[str, Frame], n_views: int, *, warmup: int = 1
) -> dict[str, Samples]:
    """Render ``n_views`` views with every contender, interleaved view by view.

    The order of the contenders rotates from view to view so that none always runs right
    after another (cache and turbo effects). ``warmup`` frames of view 0 are rendered by each
    contender first and not counted (first-frame costs: lazy encodings, page faults).
    """
    names = list(frames)
    for name in names:
        for _ in range(warmup):
            frames[name](0)
    out = {name: Samples() for name in names}
    for i in range(n_views):
        shift = i % len(names)
        for name in names[shift:] + names[:shift]:
            t0 = time.perf_counter()
            own = frames[name](i)
            wall = (time.perf_counter() - t0) * 1e3
            out[name].ms.append(wall if own is None else own)
    return out


def timed_ms(fn: Callable[[], Any]) -> tuple[float, Any]:
    """Run ``fn`` once; return (milliseconds, its result)."""
    t0 = time.perf_counter()
    result = fn()
    return (time.perf_counter() - t0) * 1e3, result


# -- tables and JSON ------------------------------------------------------------------------


def print_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    """Print a Markdown table (pasteable into ``docs/benchmarks.md`` as is)."""
    cells = [[_cell(v) for v in row] for row in rows]
    widths = [
        max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)
    ]
    print("| " + " | ".join(h.ljust(w) for h, w in zip(headers, widths, strict=False)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in cells:
        print("| " + " | ".join(c.rjust(w) for c, w in zip(r, widths, strict=False)) + " |")
    sys.stdout.flush()


def _cell(v: Any) -> str:
    if isinstance(v, float):
        if v != v:
            return "-"
        if abs(v) >= 100:
            return f"{v:.0f}"
        if abs(v) >= 10:
            return f"{v:.1f}"
        return f"{v:.2f}"
    return str(v)


def bench_parser(doc: str, *, quick_help: str, image: str) -> argparse.ArgumentParser:
    """The options every peer bench takes: ``--quick``, ``--json PATH``, ``--no-image``."""
    import argparse

    parser = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help=quick_help)
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    parser.add_argument("--no-image", action="store_true", help=f"do not write {image}")
    return parser


def write_json(path: str | os.PathLike[str] | None, obj: Any) -> None:
    """Write the results as JSON if ``--json PATH`` was given."""
    if not path:
        return
    Path(path).write_text(json.dumps(obj, indent=2, default=_json_default) + "\n")
    print(f"wrote {path}")


def _json_default(o: Any) -> Any:
    if isinstance(o, Samples):
        return {"median_ms": o.median, "min_ms": o.min, "ms": o.ms}
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o).__name__)


def fmt_mb(nbytes: float | None) -> str:
    return "-" if nbytes is None else f"{nbytes / 1e6:.1f} MB"


# -- images ---------------------------------------------------------------------------------


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    """PSNR in dB between two uint8 images (``shearcast.metrics.psnr``, peak 255)."""
    from shearcast.metrics import psnr as _psnr

    return _psnr(a, b)


def to_rgb(image: np.ndarray) -> np.ndarray:
    """uint8 (h, w), (h, w, 3) or straight (h, w, 4) over black -> (h, w, 3)."""
    if image.ndim == 2:
        return np.repeat(image[:, :, None], 3, axis=2)
    if image.shape[2] == 4:
        a = image[:, :, 3:4].astype(np.float32) / 255.0
        return np.clip(image[:, :, :3].astype(np.float32) * a + 0.5, 0, 255).astype(np.uint8)
    return image[:, :, :3]


def save_side_by_side(
    images: Sequence[np.ndarray], labels: Sequence[str], path: str | os.PathLike[str]
) -> None:
    """Save uint8 images next to each other with a caption strip under each."""
    save_grid([list(zip(images, labels, strict=True))], path)


def save_grid(
    rows: Sequence[Sequence[tuple[np.ndarray, str]]], path: str | os.PathLike[str]
) -> None:
    """Save rows of captioned uint8 images (``(image, caption)`` pairs) as one PNG."""
    from PIL import Image, ImageDraw

    gap, caption = 8, 22
    tiled = [[(Image.fromarray(to_rgb(im)), label) for im, label in row] for row in rows]
    widths = [sum(t.width for t, _ in row) + gap * (len(row) - 1) for row in tiled]
    heights = [max(t.height for t, _ in row) + caption for row in tiled]
    canvas = Image.new("RGB", (max(widths), sum(heights) + gap * (len(rows) - 1)), (40, 40, 40))
    draw = ImageDraw.Draw(canvas)
    y = 0
    for row, h in zip(tiled, heights, strict=True):
        x = 0
        for tile, label in row:
            canvas.paste(tile, (x, y))
            draw.text((x + 6, y + tile.height + 5), label, fill=(230, 230, 230))
            x += tile.width + gap
        y += h + gap
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    canvas.save(path)
    print(f"wrote {Path(path).relative_to(REPO) if Path(path).is_relative_to(REPO) else path}")


def magnified_crop(image: np.ndarray, fraction: float, factor: int) -> np.ndarray:
    """The central ``fraction`` of ``image`` enlarged ``factor`` times by pixel replication,
    so resampling artefacts (pinholes, aliasing, blocky edges) stay visible."""
    h, w = image.shape[:2]
    ch, cw = int(h * fraction), int(w * fraction)
    y0, x0 = (h - ch) // 2, (w - cw) // 2
    crop = image[y0 : y0 + ch, x0 : x0 + cw]
    return np.repeat(np.repeat(crop, factor, axis=0), factor, axis=1)


# -- views --------------------------------------------------------------------------------


def camera_vectors(azimuth: float, elevation: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(towards the camera, view up, image right) in LPS for shearcast's camera convention.

    Azimuth 0, elevation 0 looks from anterior to posterior (+y) with superior up and the
    patient's left (+x) on the image's right; azimuth turns the camera about the superior
    axis towards the patient's left (azimuth 90 sees the left side); elevation raises it
    towards superior (docs/architecture.md, "The camera convention").
    """
    a, e = np.radians(azimuth), np.radians(elevation)
    to_camera = np.array([np.sin(a) * np.cos(e), -np.cos(a) * np.cos(e), np.sin(e)])
    up = np.array([-np.sin(a) * np.sin(e), np.cos(a) * np.sin(e), np.cos(e)])
    return to_camera, up, np.cross(up, to_camera)


def bounding_sphere(shape: tuple[int, ...], spacing: tuple[float, ...]) -> tuple[np.ndarray, float]:
    """Centre (LPS, origin 0) and diameter in mm of the box through the corner voxel centres."""
    # x, y, z extents
    ext = np.array([(n - 1) * s for n, s in zip(shape[::-1], spacing[::-1], strict=True)])
    return ext / 2.0, float(np.linalg.norm(ext))


# -- data -----------------------------------------------------------------------------------


def upsample_trilinear(array: np.ndarray, shape: Sequence[int]) -> np.ndarray:
    """Trilinear resampling of ``array`` (z, y, x) to ``shape``, corners aligned.

    Output sample ``o`` of an axis of ``n`` -> ``m`` samples sits at input coordinate
    ``o * (n - 1) / (m - 1)``, so the first and last samples coincide and the physical extent
    is kept (the new spacing is ``old * (n - 1) / (m - 1)``). Separable: x, then y (float32),
    then z one output slice at a time into the input's dtype (rounded), so the float
    intermediate is only the size of the input times the in-plane factor.
    """
    nz, ny, nx = array.shape
    mz, my, mx = (int(s) for s in shape)

    def weights(n: int, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pos = np.arange(m, dtype=np.float64) * ((n - 1) / (m - 1) if m > 1 else 0.0)
        i0 = np.minimum(np.floor(pos).astype(np.intp), max(n - 2, 0))
        f = (pos - i0).astype(np.float32)
        return i0, np.minimum(i0 + 1, n - 1), f

    x0, x1, fx = weights(nx, mx)
    a = array.astype(np.float32)
    a = a[:, :, x0] * (1 - fx) + a[:, :, x1] * fx
    y0, y1, fy = weights(ny, my)
    a = a[:, y0, :] * (1 - fy)[:, None] + a[:, y1, :] * fy[:, None]
    z0, z1, fz = weights(nz, mz)
    out = np.empty((mz, my, mx), dtype=array.dtype)
    info = np.iinfo(array.dtype) if array.dtype.kind in "iu" else None
    for k in range(mz):
        s = a[z0[k]] * (1 - fz[k]) + a[z1[k]] * fz[k]
        if info is not None:
            s = np.clip(np.rint(s), info.min, info.max)
        out[k] = s
    return out


def upsampled_spacing(
    spacing: Sequence[float], old: Sequence[int], new: Sequence[int]
) -> tuple[float, float, float]:
    """The spacing after :func:`upsample_trilinear` (corners aligned)."""
    return tuple(float(s) * (n - 1) / (m - 1) for s, n, m in zip(spacing, old, new, strict=False))  # type: ignore[return-value]


def sample_ct() -> tuple[np.ndarray, tuple[float, float, float]]:
    """The bundled CT as int16 HU (z, y, x) and its spacing (dz, dy, dx) in mm."""
    try:
        import shearcast

        vol = shearcast.load(SAMPLE_CT)
        return np.ascontiguousarray(vol.array, dtype=np.int16), tuple(vol.spacing)  # type: ignore[return-value]
    except (ImportError, ModuleNotFoundError, AttributeError):
        pass
    # The DICOM loader has not landed: read the series with pydicom, sorted geometrically.
    import pydicom

    slices = [pydicom.dcmread(p) for p in sorted(SAMPLE_CT.iterdir()) if p.is_file()]
    iop = np.array(slices[0].ImageOrientationPatient, dtype=np.float64)
    normal = np.cross(iop[:3], iop[3:])
    slices.sort(key=lambda d: float(np.dot(normal, np.array(d.ImagePositionPatient, float))))
    pos = [float(np.dot(normal, np.array(d.ImagePositionPatient, float))) for d in slices]
    dz = float(np.median(np.diff(pos)))
    dy, dx = (float(v) for v in slices[0].PixelSpacing)
    arr = np.stack(
        [
            d.pixel_array.astype(np.float32) * float(d.RescaleSlope) + float(d.RescaleIntercept)
            for d in slices
        ]
    )
    return np.rint(arr).astype(np.int16), (dz, dy, dx)


def resampled_ct(
    shape: Sequence[int] = (300, 512, 512),
) -> tuple[np.ndarray, tuple[float, float, float]]:
    """The sample CT trilinearly upsampled to ``shape`` (default 512x512x300)."""
    arr, spacing = sample_ct()
    return upsample_trilinear(arr, shape), upsampled_spacing(spacing, arr.shape, shape)


def read_den(path: str | os.PathLike[str] = BRAINSMALL) -> np.ndarray:
    """A VolPack ``.den`` file as uint8 (z, y, x).

    The header (``examples/denfile.c``) is 29 int16 -- the version (1), the min, max and len
    triples of the original, extracted and map boxes, the warp count -- and one int32 voxel
    count; the map lengths (x, y, z) are int16 number 25..27 (0-based, after the version); x
    varies fastest.
    """
    raw = Path(path).read_bytes()
    version = int(np.frombuffer(raw, "<i2", 1)[0])
    order = "<" if version == 1 else ">"
    header = np.frombuffer(raw, order + "i2", 29)
    nx, ny, nz = (int(v) for v in header[25:28])
    count = int(np.frombuffer(raw, order + "i4", 1, offset=58)[0])
    if count != nx * ny * nz or len(raw) < 62 + count:
        raise ValueError(f"{path}: inconsistent .den header ({nx}x{ny}x{nz}, count {count})")
    return np.frombuffer(raw, np.uint8, count, offset=62).reshape(nz, ny, nx).copy()


def brainsmall(shape: Sequence[int] | None = None) -> np.ndarray:
    """brainsmall.den (128x128x84, z=84 slices), optionally trilinearly upsampled to ``shape``."""
    arr = read_den(BRAINSMALL)
    return arr if shape is None or tuple(shape) == arr.shape else upsample_trilinear(arr, shape)


# -- shearcast ------------------------------------------------------------------------------


def shearcast_api() -> Any:
    """The shearcast render API (``Renderer``, ``TransferFunction``, ``Camera``, ``Lighting``,
    ``Volume``): from the package, or from its modules while ``__init__`` does not export them.

    Raises ImportError with the reason when it is not there.
    """
    import types

    import shearcast

    names = ("Renderer", "TransferFunction", "Camera", "Lighting", "Volume")
    if all(hasattr(shearcast, n) for n in names):
        return shearcast
    from shearcast.camera import Camera
    from shearcast.lighting import Lighting
    from shearcast.render import Renderer
    from shearcast.transfer import TransferFunction

    return types.SimpleNamespace(
        Renderer=Renderer,
        TransferFunction=TransferFunction,
        Camera=Camera,
        Lighting=Lighting,
        Volume=shearcast.Volume,
    )


def shearcast_status(algorithm: str = "ray-cast") -> str | None:
    """None when shearcast can render with ``algorithm``, else why not (for a skip message)."""
    try:
        api = shearcast_api()
        from shearcast.renderers import get_renderer

        get_renderer(algorithm)
    except Exception as exc:
        return f"shearcast cannot render with {algorithm!r} yet ({type(exc).__name__}: {exc})"
    del api
    return None


def frame_options(
    lighting: Any, *, step: float = 1.0, max_ray_opacity: float = 0.95
) -> dict[str, Any]:
    """Every per-frame keyword of ``Renderer.render`` at its default but these (the options
    dict ``Renderer._frame_inputs`` takes; the native drivers' dump scripts use it)."""
    return dict(
        lighting=lighting,
        step=step,
        mode="composite",
        shading=True,
        max_ray_opacity=max_ray_opacity,
        threads=None,
        background=(0, 0, 0, 1),
        iso_value=None,
        crop=None,
        clip_plane=None,
        empty_space_skipping=True,
    )
