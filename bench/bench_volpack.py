# SPDX-License-Identifier: BSD-3-Clause
"""shearcast's shear-warp (and ray caster) against VolPack, measured side by side in one run.

Usage::

    .venv-dev/bin/python bench/bench_volpack.py [--quick] [--json out.json]

Peer: VolPack 1.0b3 (Debian ``libvolpack1-dev``), driven by ``bench/volpack_harness.c``,
compiled here with ``cc`` into a temporary folder; the bench installs the package with
``apt-get install -y libvolpack1-dev`` when it is missing and we are root, and skips with a
message otherwise. The harness reads commands on stdin and times VolPack's calls itself, so
its frames interleave with shearcast's frame by frame in one run (``_common.interleaved_sweep``).

The same work for all (issue 4, "Benchmark against VolPack"):

* volumes: VolPack's own example ``brainsmall.den`` (8-bit MR head, 128x128x84) and its
  trilinear upsamplings to 256x256x168 and 512x512x336, 1 mm isotropic voxels;
* classification: the opacity ramp 0 below 30 rising linearly to 1 at 50, and a translucent
  ramp 0 at 30, 0.2 at 80, 0.3 at 255 (opacity per voxel for both: VolPack's alpha is per
  voxel along the ray, shearcast's per reference length = one voxel here), white colour;
  VolPack drops voxels at or below ``VP_MIN_VOXEL_OPACITY`` 0.05 when it classifies;
* shading: ambient 0.18, diffuse 0.35, specular 0.39, shininess 10, two-sided, one white light
  fixed to the camera (VolPack: a lookup shader over its 13-bit normals, ``vpShadeTable`` every
  frame; shearcast: ``Lighting(...)`` with the headlight);
* views: 36 azimuths 0..350 at elevation -15, parallel, zoom 1 (the bounding sphere of the
  volume fits the image): VolPack's model matrix is built from shearcast's camera convention
  and VolPack's object space (voxel ``i`` at ``(i - n/2) / max(n)``, the unit cube filling the
  ``vpWindow(VP_PARALLEL, -0.5, 0.5, ...)`` image; peers.md), so both show the same picture;
* images 256^2 and 512^2; early ray termination at 0.95 for both (``VP_MAX_RAY_OPACITY``,
  ``max_ray_opacity``); shearcast with ``threads=None`` (all cores), VolPack single-threaded
  (it has no threads);
* output: VolPack renders into the one image buffer its harness allocates per size, shearcast
  into one array per contender and size reused from frame to frame (``Renderer.render(...,
  out=)``); each frame is timed alone and its image copied for the PSNR after the timing. The
  ``new-array`` column times the shear-warp's frames through the default path too, a new array
  each frame (whose first touch of fresh memory it then includes).

Printed per ramp, volume and image size: median and min ms/frame of VolPack and of shear-warp,
the ratio shear-warp / VolPack (target <= 0.5), the ray caster on the same views (step 1 voxel)
and the PSNR shear-warp vs ray caster (median and worst view); then per ramp and volume the
preprocessing of each (VolPack: vpVolumeNormals + vpClassifyVolume; shearcast: quantization,
gradients, classification and all the encodings a sweep needs) and the memory of the
encodings. Our image and VolPack's are saved side by side to
``docs/images/bench_shearwarp_vs_volpack.png``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as common

HARNESS = Path(__file__).resolve().parent / "volpack_harness.c"

#: The ramps of issue 4, as (value, opacity) breakpoints over 0..255.
RAMPS = {
    "opaque": [(0, 0.0), (30, 0.0), (50, 1.0), (255, 1.0)],
    "translucent": [(0, 0.0), (30, 0.0), (80, 0.2), (255, 0.3)],
}
AMBIENT, DIFFUSE, SPECULAR, SHININESS = 0.18, 0.35, 0.39, 10.0
MAX_RAY_OPACITY = 0.95
ELEVATION = -15.0
#: Volume shapes (z, y, x): brainsmall.den and its upsamplings.
SHAPES = [(84, 128, 128), (168, 256, 256), (336, 512, 512)]
SIZES = [256, 512]
#: The view shown side by side: (azimuth, volume shape, image size) for the opaque ramp.
SHOWN = [(40.0, (336, 512, 512), 256), (40.0, (84, 128, 128), 512)]


# -- VolPack --------------------------------------------------------------------------------


def volpack_unavailable() -> str | None:
    """None when VolPack's header and library are there (installing them if we can)."""
    if not Path("/usr/include/volpack.h").exists():
        if hasattr(os, "geteuid") and os.geteuid() == 0 and shutil.which("apt-get"):
            print("libvolpack1-dev is missing: apt-get install -y libvolpack1-dev", flush=True)
            r = subprocess.run(
                ["apt-get", "install", "-y", "libvolpack1-dev"],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
            )
            if r.returncode != 0:
                return f"apt-get install libvolpack1-dev failed: {r.stderr.strip()[-300:]}"
        else:
            return (
                "libvolpack1-dev is not installed (/usr/include/volpack.h is missing) and "
                "this is not root, so it cannot be installed here: "
                "sudo apt-get install libvolpack1-dev"
            )
    if shutil.which("cc") is None:
        return "no C compiler ('cc') to build bench/volpack_harness.c"
    return None


class VolPack:
    """The harness as a subprocess: one command line in, one reply line out."""

    def __init__(self, workdir: Path) -> None:
        exe = workdir / "volpack_harness"
        r = subprocess.run(
            ["cc", "-O2", "-o", str(exe), str(HARNESS), "-lvolpack", "-lm"],
            capture_output=True,
            text=True,
        )
        if r.returncode != 0:
            raise RuntimeError(f"cannot build the VolPack harness:\n{r.stderr}")
        self.workdir = workdir
        self.proc = subprocess.Popen(
            [str(exe)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1
        )
        self.size = 0

    def cmd(self, line: str) -> dict[str, float]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        reply = self.proc.stdout.readline().strip()
        if not reply.startswith("ok"):
            raise RuntimeError(f"VolPack harness: {line.split()[0]}: {reply or 'no reply'}")
        return {k: float(v) for k, v in (kv.split("=") for kv in reply.split()[1:])}

    def load(self, array: np.ndarray) -> float:
        """Hand over a uint8 (z, y, x) volume; return vpVolumeNormals ms."""
        path = self.workdir / "volume.raw"
        np.ascontiguousarray(array, dtype=np.uint8).tofile(path)
        nz, ny, nx = array.shape
        self.shape = array.shape
        ms = self.cmd(f"load {path} {nx} {ny} {nz}")["normals_ms"]
        path.unlink()
        return ms

    def classify(self, ramp: list[tuple[int, float]]) -> dict[str, float]:
        pts = " ".join(f"{int(x)} {y}" for x, y in ramp)
        return self.cmd(f"classify {len(ramp)} {pts}")

    def set_size(self, size: int) -> None:
        self.cmd(f"image {size} {size}")
        self.size = size

    def model_matrix(self, azimuth: float, elevation: float) -> np.ndarray:
        """VolPack object -> eye for shearcast's ``Camera(azimuth, elevation)`` at zoom 1.

        Eye axes: VolPack's eye space here has x along the image columns, y down the rows
        (row 0 first in memory) and z into the scene, like shearcast's (checked with marker
        phantoms). Object ``o = (i - n/2) / max(n)``, so index ``i = max(n) o + n/2``;
        shearcast's eye position is ``R (i - c)`` (1 mm voxels, centre ``c = (n - 1)/2``) and
        the bounding-sphere diameter ``D = |n - 1|`` spans the image, which VolPack's window
        spans with eye coordinates -0.5..0.5: eye_vp = R (max(n) o + 1/2) / D.
        """
        to_camera, up, right = common.camera_vectors(azimuth, elevation)
        rot = np.stack([right, -up, -to_camera])  # rows: eye x, y, z in LPS = index axes
        n = np.array(self.shape[::-1], dtype=np.float64)  # x, y, z
        diameter = float(np.linalg.norm(n - 1))
        m = np.eye(4)
        m[:3, :3] = rot * (n.max() / diameter)
        m[:3, 3] = rot @ np.full(3, 0.5) / diameter
        return m

    def render(self, azimuth: float, elevation: float, dump: Path | None = None) -> float:
        m = self.model_matrix(azimuth, elevation)
        line = "render " + " ".join(f"{v:.17g}" for v in m.ravel())
        if dump is not None:
            line += f" {dump}"
        return self.cmd(line)["ms"]

    def snapshot(self, azimuth: float, elevation: float) -> np.ndarray:
        path = self.workdir / "frame.gray"
        self.render(azimuth, elevation, path)
        img = np.fromfile(path, np.uint8).reshape(self.size, self.size)
        path.unlink()
        return img

    def close(self) -> None:
        if self.proc.poll() is None:
            assert self.proc.stdin is not None
            self.proc.stdin.write("quit\n")
            self.proc.stdin.flush()
            self.proc.wait(timeout=30)


# -- shearcast ------------------------------------------------------------------------------


#: The quality variant: ``supersample=0`` supersamples the intermediate image to the output
#: resolution (sharper when a small volume fills a large image); the default is 1, the
#: classic one intermediate pixel per voxel, as VolPack.
SUPERSAMPLED = "shear-warp S=auto"
#: The shear-warp's frames through the default path, a new array each (``Renderer.render``
#: without ``out``), timed beside the reused-array ones.
FRESH = "shear-warp new array"


class Shearcast:
    """shear-warp (default and supersampled) and ray-cast renderers sharing one prepared
    volume; keys are the labels of ``algorithms`` (``SUPERSAMPLED``: shear-warp with
    ``supersample=0``)."""

    def __init__(
        self, array: np.ndarray, ramp: list[tuple[int, float]], algorithms: list[str]
    ) -> None:
        self.sc = common.shearcast_api()
        vol = self.sc.Volume.from_array(array, spacing=(1.0, 1.0, 1.0))
        self.tf = self.sc.TransferFunction(
            opacity=[(float(x), float(y)) for x, y in ramp],
            color=[(0.0, (1.0, 1.0, 1.0)), (255.0, (1.0, 1.0, 1.0))],
        )
        self.lighting = self.sc.Lighting(
            ambient=AMBIENT, diffuse=DIFFUSE, specular=SPECULAR, shininess=SHININESS
        )
        self.renderers: dict[str, Any] = {}
        prepared = None
        for alg in algorithms:
            if alg == FRESH:
                continue  # the shear-warp renderer's other path
            name = "shear-warp" if alg == SUPERSAMPLED else alg
            r = self.sc.Renderer(vol if prepared is None else prepared, self.tf, algorithm=name)
            if alg == SUPERSAMPLED:
                r.backend.supersample = 0.0
            prepared = r.prepared
            self.renderers[alg] = r
        self.images: dict[str, list[np.ndarray]] = {alg: [] for alg in algorithms}
        self.buffers: dict[tuple[str, int], np.ndarray] = {}

    def render(
        self, alg: str, azimuth: float, size: int, out: np.ndarray | None = None
    ) -> np.ndarray:
        cam = self.sc.Camera(azimuth=azimuth, elevation=ELEVATION)
        kw: dict[str, Any] = {"step": 1.0} if alg == "ray-cast" else {}
        if out is not None:
            kw["out"] = out
        name = "shear-warp" if alg == FRESH else alg
        return np.asarray(
            self.renderers[name].render(
                cam,
                size=(size, size),
                lighting=self.lighting,
                max_ray_opacity=MAX_RAY_OPACITY,
                threads=None,
                **kw,
            )
        )

    def sweep_frame(self, alg: str, i: int, azimuth: float, size: int) -> float:
        """Render view ``i`` of a sweep into the contender's own array, reused from frame to
        frame as VolPack's harness reuses its image, and return its milliseconds; the image
        is copied for the PSNR after the timing. ``FRESH``: the default path, a new array per
        frame (timed the same way, not kept)."""
        if alg == FRESH:
            t0 = time.perf_counter()
            self.render(alg, azimuth, size)
            return (time.perf_counter() - t0) * 1e3
        buf = self.buffers.get((alg, size))
        if buf is None:
            buf = self.buffers[(alg, size)] = np.zeros((size, size, 4), np.uint8)
        t0 = time.perf_counter()
        self.render(alg, azimuth, size, out=buf)
        ms = (time.perf_counter() - t0) * 1e3
        self.images[alg][i] = buf.copy()
        return ms

    def set_ramp(self, ramp: list[tuple[int, float]]) -> None:
        """A new transfer function on the same renderers (re-classifies only, as VolPack)."""
        self.tf = self.sc.TransferFunction(
            opacity=[(float(x), float(y)) for x, y in ramp],
            color=[(0.0, (1.0, 1.0, 1.0)), (255.0, (1.0, 1.0, 1.0))],
        )
        for r in self.renderers.values():
            r.transfer_function = self.tf

    def preprocess(self, alg: str) -> tuple[float, float, int | None]:
        """(gradients ms, classification ms, encoding bytes) of the ``alg`` renderer.

        The view-independent work is done by the first frames after construction or a
        transfer-function change: quantization and the backend's construction (gradients),
        then the classification tables and, for shear-warp, the run-length encodings, which
        are built lazily per principal axis. VolPack builds all three axes at classification,
        so three tiny frames, one along each axis, build all three of ours too. From
        ``last_timing``: gradients = ``preprocess_ms - classify_ms`` (quantization + backend
        construction), classification = ``classify_ms``, which includes the lazy encodings
        (reported by the backend's ``last_preprocess_ms``; the frames' own rendering is not
        counted).
        """
        r = self.renderers[alg]
        for az, el in ((0.0, 0.0), (90.0, 0.0), (0.0, 90.0)):
            r.render(
                self.sc.Camera(azimuth=az, elevation=el),
                size=(8, 8),
                lighting=self.lighting,
                max_ray_opacity=MAX_RAY_OPACITY,
            )
        t = r.last_timing
        backend = r.backend
        classify = float(t.classify_ms)
        if not hasattr(backend, "last_preprocess_ms"):  # lazy encodings not in last_timing
            classify += float(getattr(backend, "preprocessing_ms", 0.0))
        enc = getattr(backend, "encoding_bytes", None)
        return (
            float(t.preprocess_ms - t.classify_ms),
            classify,
            (int(sum(enc)) if enc is not None else None),
        )


def side_by_side_row(
    ours: Shearcast | None, vp: VolPack, azimuth: float, vname: str, size: int
) -> list[tuple[np.ndarray, str]]:
    """Our image and VolPack's of one view, then the central half of each magnified 2x."""
    vimg = vp.snapshot(azimuth, ELEVATION)
    if ours is None or "shear-warp" not in ours.renderers:
        return [(vimg, f"VolPack, {vname}, {size}^2")]
    img = gray(ours.render("shear-warp", azimuth, size))
    p = common.psnr(img, vimg)
    return [
        (img, f"shear-warp {vname}, {size}^2"),
        (vimg, f"VolPack ({p:.1f} dB vs ours)"),
        (common.magnified_crop(img, 0.5, 2), "shear-warp, centre x2"),
        (common.magnified_crop(vimg, 0.5, 2), "VolPack, centre x2"),
    ]


def gray(image: np.ndarray) -> np.ndarray:
    """shearcast's white-transfer-function RGBA (straight, over black) -> one channel."""
    return common.to_rgb(image)[:, :, 0]


# -- the bench ------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = common.bench_parser(
        __doc__,
        quick_help="6 views instead of 36, the opaque ramp only",
        image="docs/images/bench_shearwarp_vs_volpack.png",
    )
    parser.add_argument(
        "--shapes", default=None, help="volume sizes to run, e.g. 128,256 (default 128,256,512)"
    )
    args = parser.parse_args(argv)

    reason = volpack_unavailable()
    if reason:
        print(f"SKIP: {reason}")
        return 0
    if not common.BRAINSMALL.exists():
        print(f"SKIP: {common.BRAINSMALL} is missing (it ships with libvolpack1-dev)")
        return 0
    algorithms = [a for a in ("shear-warp", "ray-cast") if common.shearcast_status(a) is None]
    if "shear-warp" in algorithms:
        algorithms.insert(1, SUPERSAMPLED)
        algorithms.insert(2, FRESH)
    info = common.machine()
    common.print_machine(info)
    azimuths = common.QUICK_AZIMUTHS if args.quick else common.FULL_AZIMUTHS
    ramps = ["opaque"] if args.quick else list(RAMPS)
    shapes = SHAPES
    if args.shapes:
        keep = {int(s) for s in args.shapes.split(",")}
        shapes = [s for s in SHAPES if s[2] in keep]
    print(
        f"views: {len(azimuths)} azimuths {azimuths[0]:.0f}..{azimuths[-1]:.0f} at elevation "
        f"{ELEVATION:.0f}, parallel, zoom 1; shading ka={AMBIENT} kd={DIFFUSE} ks={SPECULAR} "
        f"n={SHININESS}, headlight; max ray opacity {MAX_RAY_OPACITY}; VolPack 1 thread, "
        f"shearcast threads=None ({info['nproc']})"
    )
    missing = [a for a in ("shear-warp", "ray-cast") if a not in algorithms]
    for a in missing:
        print(f"NOTE: {common.shearcast_status(a)}; not measured")

    speed_rows: list[list[Any]] = []
    prep_rows: list[list[Any]] = []
    results: list[dict[str, Any]] = []
    shown: list[list[tuple[np.ndarray, str]]] = []
    with tempfile.TemporaryDirectory(prefix="volpack-bench-") as tmp:
        vp = VolPack(Path(tmp))
        try:
            for shape in shapes:
                array = common.brainsmall(shape)
                vname = "x".join(str(n) for n in shape[::-1])
                normals_ms = vp.load(array)
                ours = Shearcast(array, RAMPS[ramps[0]], algorithms) if algorithms else None
                for ramp_name in ramps:
                    ramp = RAMPS[ramp_name]
                    cls = vp.classify(ramp)
                    if ours is not None and ramp_name != ramps[0]:
                        ours.set_ramp(ramp)
                    pre = (
                        {alg: ours.preprocess(alg) for alg in algorithms if alg != FRESH}
                        if ours is not None
                        else {}
                    )
                    for size in SIZES:
                        vp.set_size(size)
                        if ours is not None:
                            for alg in algorithms:
                                ours.images[alg] = [np.empty(0)] * len(azimuths)
                        frames: dict[str, common.Frame] = {
                            "volpack": lambda i: vp.render(azimuths[i], ELEVATION)
                        }
                        for alg in algorithms:
                            frames[alg] = lambda i, a=alg, o=ours, s=size: o.sweep_frame(
                                a, i, azimuths[i], s
                            )
                        res = common.interleaved_sweep(frames, len(azimuths), warmup=1)
                        v = res["volpack"]
                        sw = res.get("shear-warp", common.Samples())
                        s1 = res.get(SUPERSAMPLED, common.Samples())
                        fresh = res.get(FRESH, common.Samples())
                        rc = res.get("ray-cast", common.Samples())
                        if ours is not None and sw.ms and rc.ms:
                            pairs = zip(
                                ours.images["shear-warp"], ours.images["ray-cast"], strict=True
                            )
                            ps = [common.psnr(gray(a), gray(b)) for a, b in pairs]
                            p_med, p_min = float(np.median(ps)), float(np.min(ps))
                        else:
                            p_med = p_min = float("nan")
                        ratio = sw.median / v.median if sw.ms else float("nan")
                        rc_sw = rc.median / sw.median if sw.ms and rc.ms else float("nan")
                        s1_ratio = s1.median / v.median if s1.ms else float("nan")
                        speed_rows.append(
                            [
                                ramp_name,
                                vname,
                                f"{size}^2",
                                v.median,
                                v.min,
                                sw.median,
                                sw.min,
                                ratio,
                                fresh.median,
                                fresh.median / v.median if fresh.ms else float("nan"),
                                s1.median,
                                s1_ratio,
                                rc.median,
                                rc_sw,
                                p_med,
                                p_min,
                            ]
                        )
                        results.append(
                            {
                                "ramp": ramp_name,
                                "volume": vname,
                                "size": size,
                                "volpack": v,
                                "shear_warp": sw,
                                "shear_warp_supersampled": s1,
                                "shear_warp_new_array": fresh,
                                "ray_cast": rc,
                                "psnr_sw_rc_median": p_med,
                                "psnr_sw_rc_min": p_min,
                            }
                        )
                        print(
                            f"  {ramp_name} {vname} -> {size}^2: VolPack {v.median:.2f} ms, "
                            f"shear-warp {sw.median:.2f} ms, ray-cast {rc.median:.2f} ms",
                            flush=True,
                        )
                        for az, sshape, ssize in SHOWN:
                            if ramp_name == "opaque" and sshape == shape and ssize == size:
                                shown.append(side_by_side_row(ours, vp, az, vname, size))
                    vp_cls = cls["classify_ms"]
                    sw_grad, sw_cls, sw_enc = pre.get("shear-warp", (float("nan"),) * 2 + (None,))
                    sw_mem = (
                        ours.renderers["shear-warp"].memory_bytes
                        if ours is not None and "shear-warp" in algorithms
                        else None
                    )
                    prep_rows.append(
                        [
                            ramp_name,
                            vname,
                            normals_ms,
                            vp_cls,
                            sw_grad,
                            sw_cls,
                            (sw_grad + sw_cls) / (normals_ms + vp_cls),
                            sw_cls / vp_cls,
                            common.fmt_mb(cls["bytes"]),
                            common.fmt_mb(sw_enc),
                            common.fmt_mb(sw_mem),
                        ]
                    )
                    results.append(
                        {
                            "ramp": ramp_name,
                            "volume": vname,
                            "volpack_normals_ms": normals_ms,
                            "volpack_classify_ms": cls["classify_ms"],
                            "volpack_encoding_bytes": cls["bytes"],
                            "shearcast_preprocess_ms": pre,
                            "shearcast_encoding_bytes": sw_enc,
                            "shearcast_memory_bytes": sw_mem,
                        }
                    )
        finally:
            vp.close()

    print()
    print(
        "Frame time, ms/frame over the sweep (ratio = shear-warp / VolPack, target <= 0.5; "
        "shear-warp at its default, one intermediate pixel per voxel as VolPack, rendering into "
        "an array reused from frame to frame as VolPack's harness reuses its image (out=), "
        "new-array: the same frames into a new array each (the first touch of fresh memory "
        "included), and S=auto, the intermediate image supersampled to the output resolution); "
        "ray-cast on the "
        "same views (rc/sw = ray-cast / shear-warp time); PSNR = shear-warp vs ray-cast (dB, "
        "median and worst view)"
    )
    common.print_table(
        [
            "ramp",
            "volume",
            "image",
            "VolPack median",
            "VolPack min",
            "shear-warp median",
            "shear-warp min",
            "ratio",
            "new-array median",
            "new-array ratio",
            "S=auto median",
            "S=auto ratio",
            "ray-cast median",
            "rc/sw",
            "PSNR median",
            "PSNR worst",
        ],
        speed_rows,
    )
    print()
    print(
        "Preprocessing (ms; ratios = shearcast / VolPack, target <= 0.5): normals / gradients "
        "once per volume, then classification + encoding of all three axes per ramp (the "
        "second ramp is a transfer-function change on the same renderer); encoding memory"
    )
    common.print_table(
        [
            "ramp",
            "volume",
            "VolPack normals",
            "VolPack classify",
            "shearcast gradients",
            "shearcast classify",
            "ratio total",
            "ratio classify",
            "VolPack encodings",
            "shearcast encodings",
            "shearcast renderer",
        ],
        prep_rows,
    )
    if speed_rows and "shear-warp" in algorithms:
        worst = max(r[7] for r in speed_rows)
        worst_pre = max(max(r[6], r[7]) for r in prep_rows)
        print(
            f"targets: frame ratio worst {worst:.2f} ({'met' if worst <= 0.5 else 'NOT met'}), "
            f"preprocessing ratio worst {worst_pre:.2f} "
            f"({'met' if worst_pre <= 0.5 else 'NOT met'})"
        )
    if shown and not args.no_image:
        common.save_grid(shown, common.IMAGES / "bench_shearwarp_vs_volpack.png")
    common.write_json(args.json, {"machine": info, "results": results})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
