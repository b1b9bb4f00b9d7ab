# SPDX-License-Identifier: BSD-3-Clause
"""shearcast's ray caster against VTK's CPU ray caster, measured side by side in one run.

Usage::

    .venv-dev/bin/python bench/bench_raycast.py [--quick] [--json out.json]

Peer: ``vtkFixedPointVolumeRayCastMapper`` from PyPI ``vtk`` (offscreen through EGL and Mesa;
``VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow`` is set before vtk is imported). Both get:

* the same volumes: the bundled CT (512x512x28, 5 mm slices, int16 HU) and the same CT
  trilinearly upsampled to 512x512x300 (0.45 mm, nearly isotropic);
* the same image sizes (256^2 and 512^2), parallel projection, and the same 36 views
  (azimuth 0..350 at elevation 0, zoom 1 = the bounding sphere fits the image): the VTK
  camera is built from shearcast's documented camera convention (docs/architecture.md);
* the same sample distance: shearcast ``step`` (in reference lengths, the smallest spacing)
  and VTK ``SetSampleDistance(step * reference length)`` in mm, automatic adjustment off;
* the same transfer function (piecewise-linear opacity and colour with the same points; VTK's
  ``ScalarOpacityUnitDistance`` set to the reference length so opacity is per the same
  length), trilinear interpolation, and the same Phong shading (ambient, diffuse, specular,
  shininess, one white headlight).

Printed per volume and image size: median and min ms/frame of each in the same run (frames
interleaved view by view), and the ratio VTK / shearcast. VTK's time is given twice: the
wall time of ``vtkRenderWindow.Render()`` (what a VTK application waits for, including the
OpenGL upload and draw of the ray-cast image through Mesa) and the mapper's own
``GetTimeToDraw()`` (the ray casting alone); the ratio against the latter is the strict one.
One view is saved side by side to ``docs/images/bench_raycast_vs_vtk.png`` with the PSNR
between the two images -- two different renderers (VTK quantizes normals and opacities to
fixed point and shades per encoded normal), so the PSNR says how alike they are, not which
one is right.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as common

#: The transfer function of this bench: faint soft tissue and opaque-ish bone (HU), the same
#: points for both renderers. Opacity per reference length (one smallest-spacing voxel).
OPACITY = [
    (-1024.0, 0.0),
    (-100.0, 0.0),
    (40.0, 0.02),
    (150.0, 0.02),
    (300.0, 0.25),
    (700.0, 0.8),
    (3071.0, 0.8),
]
COLOR = [
    (-1024.0, (0.0, 0.0, 0.0)),
    (-100.0, (0.75, 0.45, 0.35)),
    (150.0, (0.9, 0.65, 0.5)),
    (300.0, (1.0, 0.9, 0.8)),
    (3071.0, (1.0, 1.0, 1.0)),
]
#: Phong coefficients, for both.
AMBIENT, DIFFUSE, SPECULAR, SHININESS = 0.2, 0.7, 0.3, 20.0
#: Sample distance in reference lengths (the smallest spacing).
STEP = 1.0
ELEVATION = 0.0
#: The view saved side by side (azimuth, degrees) and its image size.
SHOWN_AZIMUTH, SHOWN_SIZE = 30.0, 512


# -- VTK ------------------------------------------------------------------------------------


class VtkRayCast:
    """``vtkFixedPointVolumeRayCastMapper`` in an offscreen window, views set explicitly."""

    def __init__(self, array: np.ndarray, spacing: tuple[float, float, float], size: int) -> None:
        import vtk
        from vtk.util import numpy_support

        self.vtk = vtk
        self.numpy_support = numpy_support
        nz, ny, nx = array.shape
        image = vtk.vtkImageData()
        image.SetDimensions(nx, ny, nz)
        image.SetSpacing(spacing[2], spacing[1], spacing[0])
        image.SetOrigin(0.0, 0.0, 0.0)
        self._scalars = numpy_support.numpy_to_vtk(
            np.ascontiguousarray(array).ravel(), deep=True, array_type=vtk.VTK_SHORT
        )
        image.GetPointData().SetScalars(self._scalars)
        self.image = image
        self.reference = float(min(spacing))

        opacity = vtk.vtkPiecewiseFunction()
        for v, a in OPACITY:
            opacity.AddPoint(v, a)
        color = vtk.vtkColorTransferFunction()
        for v, rgb in COLOR:
            color.AddRGBPoint(v, *rgb)
        prop = vtk.vtkVolumeProperty()
        prop.SetScalarOpacity(opacity)
        prop.SetColor(color)
        prop.SetScalarOpacityUnitDistance(self.reference)
        prop.SetInterpolationTypeToLinear()
        prop.ShadeOn()
        prop.SetAmbient(AMBIENT)
        prop.SetDiffuse(DIFFUSE)
        prop.SetSpecular(SPECULAR)
        prop.SetSpecularPower(SHININESS)

        mapper = vtk.vtkFixedPointVolumeRayCastMapper()
        mapper.SetInputData(image)
        mapper.AutoAdjustSampleDistancesOff()
        mapper.SetSampleDistance(STEP * self.reference)
        mapper.SetImageSampleDistance(1.0)
        mapper.LockSampleDistanceToInputSpacingOff()
        self.mapper = mapper
        volume = vtk.vtkVolume()
        volume.SetMapper(mapper)
        volume.SetProperty(prop)

        ren = vtk.vtkRenderer()
        ren.SetBackground(0.0, 0.0, 0.0)
        ren.AddVolume(volume)
        win = vtk.vtkRenderWindow()
        win.SetOffScreenRendering(1)
        win.SetSize(size, size)
        win.AddRenderer(ren)
        self.renderer, self.window = ren, win
        self.mapper_ms: list[float] = []
        self.centre, self.diameter = common.bounding_sphere(array.shape, spacing)
        cam = ren.GetActiveCamera()
        cam.ParallelProjectionOn()
        ren.LightFollowCameraOn()  # the automatic headlight, as shearcast's default light

    def set_size(self, size: int) -> None:
        self.window.SetSize(size, size)

    def set_view(self, azimuth: float, elevation: float) -> None:
        to_camera, up, _ = common.camera_vectors(azimuth, elevation)
        cam = self.renderer.GetActiveCamera()
        cam.SetFocalPoint(*self.centre)
        cam.SetPosition(*(self.centre + to_camera * 2.0 * self.diameter))
        cam.SetViewUp(*up)
        cam.SetParallelScale(self.diameter / 2.0)  # zoom 1: the sphere fits the image height
        self.renderer.ResetCameraClippingRange()

    def render(self, azimuth: float, elevation: float) -> float:
        """Render one view; return the mapper's own ray-casting time in ms."""
        self.set_view(azimuth, elevation)
        self.window.Render()
        return float(self.mapper.GetTimeToDraw()) * 1e3

    def sweep_frame(self, azimuth: float, elevation: float) -> None:
        """Render one view of a sweep, keeping the mapper's time in ``mapper_ms``."""
        self.mapper_ms.append(self.render(azimuth, elevation))

    def snapshot(self) -> np.ndarray:
        """The last frame as uint8 (h, w, 3), row 0 at the top."""
        grab = self.vtk.vtkWindowToImageFilter()
        grab.SetInput(self.window)
        grab.SetInputBufferTypeToRGB()
        grab.ReadFrontBufferOff()
        grab.Update()
        out = grab.GetOutput()
        w, h, _ = out.GetDimensions()
        rgb = self.numpy_support.vtk_to_numpy(out.GetPointData().GetScalars()).reshape(h, w, -1)
        return np.ascontiguousarray(rgb[::-1, :, :3])


# -- shearcast ------------------------------------------------------------------------------


class ShearcastRayCast:
    """``shearcast.Renderer(..., algorithm="ray-cast")`` with this bench's settings."""

    def __init__(self, array: np.ndarray, spacing: tuple[float, float, float]) -> None:
        shearcast = common.shearcast_api()
        self.sc = shearcast
        vol = shearcast.Volume.from_array(array, spacing=spacing)
        tf = shearcast.TransferFunction(opacity=OPACITY, color=COLOR)
        ms, self.renderer = common.timed_ms(
            lambda: shearcast.Renderer(vol, tf, algorithm="ray-cast")
        )
        self.construct_ms = ms
        self.lighting = shearcast.Lighting(
            ambient=AMBIENT, diffuse=DIFFUSE, specular=SPECULAR, shininess=SHININESS
        )
        self.last: np.ndarray | None = None

    def render(self, azimuth: float, elevation: float, size: int) -> None:
        cam = self.sc.Camera(azimuth=azimuth, elevation=elevation)
        self.last = self.renderer.render(
            cam, size=(size, size), lighting=self.lighting, step=STEP, threads=None
        )

    def snapshot(self) -> np.ndarray:
        assert self.last is not None
        return common.to_rgb(np.asarray(self.last))


# -- the bench ------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = common.bench_parser(
        __doc__, quick_help="6 views instead of 36", image="docs/images/bench_raycast_vs_vtk.png"
    )
    args = parser.parse_args(argv)

    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    try:
        import vtk
    except ImportError as exc:
        print(
            f"SKIP: vtk is not importable ({exc}); install the PyPI 'vtk' wheel "
            "(it is in .venv-dev) to run this bench"
        )
        return 0
    skip_ours = common.shearcast_status()

    info = common.machine()
    common.print_machine(info)
    azimuths = common.QUICK_AZIMUTHS if args.quick else common.FULL_AZIMUTHS
    print(
        f"views: {len(azimuths)} azimuths {azimuths[0]:.0f}..{azimuths[-1]:.0f} at elevation "
        f"{ELEVATION:.0f}, parallel, zoom 1; step {STEP} reference length; shading "
        f"ka={AMBIENT} kd={DIFFUSE} ks={SPECULAR} n={SHININESS}; "
        f"VTK {vtk.vtkVersion.GetVTKVersion()} "
        f"({vtk.vtkFixedPointVolumeRayCastMapper().GetNumberOfThreads()} threads), "
        f"shearcast threads=None ({info['nproc']})"
    )
    if skip_ours:
        print(f"NOTE: {skip_ours}; measuring VTK alone")

    ct, ct_spacing = common.sample_ct()
    big, big_spacing = common.resampled_ct((300, 512, 512))
    volumes = [("CT 512x512x28", ct, ct_spacing), ("CT 512x512x300", big, big_spacing)]
    sizes = [256, 512]

    rows: list[list[Any]] = []
    first_rows: list[list[Any]] = []
    results: list[dict[str, Any]] = []
    shown: dict[str, np.ndarray] = {}
    for name, array, spacing in volumes:
        # First frames: the view-independent work (gradients, min-max blocks; VTK's gradient
        # encoding) happens here, outside the sweep.
        vtk_setup, vtk_r = common.timed_ms(lambda a=array, s=spacing: VtkRayCast(a, s, sizes[0]))
        vtk_first, _ = common.timed_ms(lambda v=vtk_r: v.render(azimuths[0], ELEVATION))
        ours = None if skip_ours else ShearcastRayCast(array, spacing)
        our_first = float("nan")
        if ours is not None:
            our_first, _ = common.timed_ms(
                lambda o=ours: o.render(azimuths[0], ELEVATION, sizes[0])
            )
            our_first += ours.construct_ms
        first_rows.append([name, f"{sizes[0]}^2", our_first, vtk_setup + vtk_first])
        for size in sizes:
            vtk_r.set_size(size)
            vtk_r.mapper_ms = []
            # VTK is timed by wall clock around Render(); the mapper's own time is kept aside.
            frames: dict[str, common.Frame] = {
                "vtk": lambda i, v=vtk_r: v.sweep_frame(azimuths[i], ELEVATION)
            }
            if ours is not None:
                frames["shearcast"] = lambda i, o=ours, s=size: o.render(azimuths[i], ELEVATION, s)
            res = common.interleaved_sweep(frames, len(azimuths), warmup=1)
            vtk_cast = common.Samples(vtk_r.mapper_ms[1:])  # drop the warm-up frame
            sc = res.get("shearcast", common.Samples())
            row = [
                name,
                f"{size}^2",
                sc.median,
                sc.min,
                res["vtk"].median,
                vtk_cast.median,
                res["vtk"].median / sc.median if sc.ms else float("nan"),
                vtk_cast.median / sc.median if sc.ms else float("nan"),
            ]
            rows.append(row)
            results.append(
                {
                    "volume": name,
                    "size": size,
                    "shearcast": sc,
                    "vtk_render": res["vtk"],
                    "vtk_mapper": vtk_cast,
                }
            )
            print(
                f"  {name} -> {size}^2: shearcast {sc.median:.1f} ms, VTK Render() "
                f"{res['vtk'].median:.1f} ms (mapper {vtk_cast.median:.1f} ms)",
                flush=True,
            )
            if name == volumes[-1][0] and size == SHOWN_SIZE:
                vtk_r.render(SHOWN_AZIMUTH, ELEVATION)
                shown["vtk"] = vtk_r.snapshot()
                if ours is not None:
                    ours.render(SHOWN_AZIMUTH, ELEVATION, size)
                    shown["shearcast"] = ours.snapshot()

    print()
    print("Ray casting, median over the sweep (ms/frame); ratio = VTK / shearcast")
    common.print_table(
        [
            "volume",
            "image",
            "shearcast median",
            "shearcast min",
            "VTK Render() median",
            "VTK mapper median",
            "ratio (Render)",
            "ratio (mapper)",
        ],
        rows,
    )
    print()
    print(
        "First frame (ms, wall: renderer construction + the first render, which does the "
        "view-independent work)"
    )
    common.print_table(["volume", "image", "shearcast", "VTK"], first_rows)
    if "shearcast" in shown:
        p = common.psnr(shown["shearcast"], shown["vtk"])
        print(
            f"\nPSNR shearcast vs VTK, {volumes[-1][0]}, azimuth {SHOWN_AZIMUTH:.0f}, "
            f"{SHOWN_SIZE}^2: {p:.1f} dB (two different renderers: a measure of likeness)"
        )
        if not args.no_image:
            sc_img, vtk_img = shown["shearcast"], shown["vtk"]
            common.save_grid(
                [
                    [
                        (sc_img, f"shearcast ray-cast ({p:.1f} dB PSNR vs VTK)"),
                        (vtk_img, "VTK FixedPointVolumeRayCastMapper"),
                    ],
                    [
                        (common.magnified_crop(sc_img, 0.5, 2), "shearcast, centre x2"),
                        (common.magnified_crop(vtk_img, 0.5, 2), "VTK, centre x2"),
                    ],
                ],
                common.IMAGES / "bench_raycast_vs_vtk.png",
            )
        worst = min(r[7] for r in rows)
        print(
            f"target shearcast >= 3x faster than VTK's mapper: worst ratio {worst:.2f}x -> "
            f"{'met' if worst >= 3 else 'NOT met'}"
        )
    common.write_json(
        args.json, {"machine": info, "results": results, "first_frame_ms": first_rows}
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
