/* SPDX-License-Identifier: BSD-3-Clause */
/*
 * volpack_harness.c: drive VolPack (Lacroute's shear-warp library, Debian libvolpack1-dev)
 * from bench/bench_volpack.py, one command per line on stdin, one reply line on stdout, so
 * the Python side can interleave VolPack frames with shearcast frames in one run.
 *
 * Built at bench time:  cc -O2 -o volpack_harness volpack_harness.c -lvolpack -lm
 *
 * The pipeline is VolPack's standard classified path (examples/classifyvolume.c and
 * rendervolume.c of the package): vpVolumeNormals (8-bit central differences, 13-bit
 * encoded normals), vpClassifyVolume (one run-length encoded copy per principal axis),
 * then per frame vpShadeTable and vpRenderClassifiedVolume. Times are taken here with
 * CLOCK_MONOTONIC around the library calls only, so the pipe costs nothing.
 *
 * Commands (replies start with "ok" or "error"):
 *   load PATH NX NY NZ       read NX*NY*NZ uint8 voxels (x fastest) and compute normals
 *                            -> ok normals_ms=T
 *   classify N X0 Y0 ... XN-1 YN-1
 *                            opacity ramp over the 8-bit scalar (vpRamp breakpoints),
 *                            VP_MIN_VOXEL_OPACITY 0.05, vpClassifyVolume
 *                            -> ok classify_ms=T bytes=B bytes_x=.. bytes_y=.. bytes_z=..
 *   image W H                the output image size (VP_LUMINANCE, one byte per pixel)
 *   light DX DY DZ           the light direction (towards the light) in eye coordinates
 *   render M00 M01 .. M33 [PATH]
 *                            the 16 entries of the model matrix (object -> eye, row major,
 *                            column vectors), then vpShadeTable + vpRenderClassifiedVolume;
 *                            PATH, if given, receives the W*H luminance bytes
 *                            -> ok ms=T shade_ms=S axis=A
 *   quit
 *
 * Shading (fixed, as issue 4 asks): ambient 0.18, diffuse 0.35, specular 0.39, shininess 10,
 * both sides, one white light; VP_MAX_RAY_OPACITY 0.95. The light is set with the model
 * matrix at identity and the view matrix is never changed, so it stays fixed to the camera.
 */

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <volpack.h>

typedef struct {
    short normal;           /* 13-bit encoded normal (VP_NORM_MAX) */
    unsigned char scalar;   /* the 8-bit density */
    unsigned char gradient; /* gradient magnitude (VP_GRAD_MAX) */
} Voxel;

#define NORMAL_FIELD 0
#define SCALAR_FIELD 1
#define GRADIENT_FIELD 2

static double now_ms(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e3 + t.tv_nsec * 1e-6;
}

static int vp_check(vpContext *vpc, vpResult r, const char *what) {
    if (r == VP_OK) return 1;
    printf("error %s: %s\n", what, vpGetErrorString(vpGetError(vpc)));
    fflush(stdout);
    return 0;
}

int main(void) {
    vpContext *vpc = vpCreateContext();
    Voxel *voxels = NULL;
    unsigned char *scalars = NULL;
    unsigned char *image = NULL;
    int nx = 0, ny = 0, nz = 0, width = 0, height = 0;
    float ramp[VP_SCALAR_MAX + 1];
    float shade_table[VP_NORM_MAX + 1];
    char line[65536];

    /* Shading: one material, one white light (the lookup shader is set once a volume is). */
    vpSetMaterial(vpc, VP_MATERIAL0, VP_AMBIENT, VP_BOTH_SIDES, 0.18, 0.18, 0.18);
    vpSetMaterial(vpc, VP_MATERIAL0, VP_DIFFUSE, VP_BOTH_SIDES, 0.35, 0.35, 0.35);
    vpSetMaterial(vpc, VP_MATERIAL0, VP_SPECULAR, VP_BOTH_SIDES, 0.39, 0.39, 0.39);
    vpSetMaterial(vpc, VP_MATERIAL0, VP_SHINYNESS, VP_BOTH_SIDES, 10.0, 0.0, 0.0);
    vpSetLight(vpc, VP_LIGHT0, VP_COLOR, 1.0, 1.0, 1.0);
    vpSetLight(vpc, VP_LIGHT0, VP_DIRECTION, 0.0, 0.0, 1.0);
    vpEnable(vpc, VP_LIGHT0, 1);
    vpEnable(vpc, VP_LIGHT_BOTH_SIDES, 1);
    vpSetd(vpc, VP_MAX_RAY_OPACITY, 0.95);
    vpSetd(vpc, VP_MIN_VOXEL_OPACITY, 0.05);

    /* Projection: the unit cube around the origin fills the image (peers.md). */
    vpCurrentMatrix(vpc, VP_PROJECT);
    vpIdentityMatrix(vpc);
    vpWindow(vpc, VP_PARALLEL, -0.5, 0.5, -0.5, 0.5, -0.5, 0.5);
    vpCurrentMatrix(vpc, VP_MODEL);
    vpIdentityMatrix(vpc);

    while (fgets(line, sizeof line, stdin)) {
        char cmd[32];
        int consumed = 0;
        if (sscanf(line, "%31s%n", cmd, &consumed) != 1) continue;
        const char *args = line + consumed;

        if (!strcmp(cmd, "quit")) {
            break;
        } else if (!strcmp(cmd, "load")) {
            char path[4096];
            if (sscanf(args, "%4095s %d %d %d", path, &nx, &ny, &nz) != 4 || nx <= 0 ||
                ny <= 0 || nz <= 0) {
                printf("error load: expected PATH NX NY NZ\n");
                fflush(stdout);
                continue;
            }
            size_t count = (size_t)nx * ny * nz;
            free(scalars);
            free(voxels);
            scalars = malloc(count);
            voxels = malloc(count * sizeof(Voxel));
            FILE *f = fopen(path, "rb");
            if (!scalars || !voxels || !f || fread(scalars, 1, count, f) != count) {
                printf("error load: cannot read %zu voxels from %s\n", count, path);
                fflush(stdout);
                if (f) fclose(f);
                continue;
            }
            fclose(f);
            /* Describe the voxel layout, then compute normals and gradient magnitudes. */
            vpSetVolumeSize(vpc, nx, ny, nz);
            vpSetVoxelSize(vpc, sizeof(Voxel), 3, 1, 1);
            vpSetVoxelField(vpc, NORMAL_FIELD, sizeof(short), vpFieldOffset((Voxel *)0, normal),
                            VP_NORM_MAX);
            vpSetVoxelField(vpc, SCALAR_FIELD, 1, vpFieldOffset((Voxel *)0, scalar),
                            VP_SCALAR_MAX);
            vpSetVoxelField(vpc, GRADIENT_FIELD, 1, vpFieldOffset((Voxel *)0, gradient),
                            VP_GRAD_MAX);
            /* The lookup shader indexed by the encoded normal (needs the fields above). */
            if (!vp_check(vpc,
                          vpSetLookupShader(vpc, 1, 1, NORMAL_FIELD, shade_table,
                                            sizeof(shade_table), 0, NULL, 0),
                          "vpSetLookupShader"))
                continue;
            vpSetRawVoxels(vpc, voxels, (int)(count * sizeof(Voxel)), sizeof(Voxel),
                           nx * (int)sizeof(Voxel), nx * ny * (int)sizeof(Voxel));
            double t0 = now_ms();
            if (!vp_check(vpc,
                          vpVolumeNormals(vpc, scalars, (int)count, SCALAR_FIELD, GRADIENT_FIELD,
                                          NORMAL_FIELD),
                          "vpVolumeNormals"))
                continue;
            printf("ok normals_ms=%.3f\n", now_ms() - t0);
        } else if (!strcmp(cmd, "classify")) {
            int n = 0, off = 0, xs[64];
            float ys[64];
            const char *p = args;
            if (sscanf(p, "%d%n", &n, &off) != 1 || n < 2 || n > 64) {
                printf("error classify: expected N then N (x, y) pairs\n");
                fflush(stdout);
                continue;
            }
            p += off;
            int ok = 1;
            for (int i = 0; i < n && ok; ++i) {
                ok = sscanf(p, "%d %f%n", &xs[i], &ys[i], &off) == 2;
                p += off;
            }
            if (!ok) {
                printf("error classify: bad ramp points\n");
                fflush(stdout);
                continue;
            }
            vpRamp(ramp, sizeof(float), n, xs, ys);
            vpSetClassifierTable(vpc, 0, SCALAR_FIELD, ramp, sizeof(ramp));
            double t0 = now_ms();
            if (!vp_check(vpc, vpClassifyVolume(vpc), "vpClassifyVolume")) continue;
            double ms = now_ms() - t0;
            int bx = 0, by = 0, bz = 0;
            vpGeti(vpc, VP_VIEW_X_SIZE, &bx);
            vpGeti(vpc, VP_VIEW_Y_SIZE, &by);
            vpGeti(vpc, VP_VIEW_Z_SIZE, &bz);
            printf("ok classify_ms=%.3f bytes=%ld bytes_x=%d bytes_y=%d bytes_z=%d\n", ms,
                   (long)bx + by + bz, bx, by, bz);
        } else if (!strcmp(cmd, "image")) {
            if (sscanf(args, "%d %d", &width, &height) != 2 || width <= 0 || height <= 0) {
                printf("error image: expected W H\n");
                fflush(stdout);
                continue;
            }
            free(image);
            image = calloc((size_t)width * height, 1);
            if (!vp_check(vpc, vpSetImage(vpc, image, width, height, width, VP_LUMINANCE),
                          "vpSetImage"))
                continue;
            printf("ok\n");
        } else if (!strcmp(cmd, "light")) {
            double d[3];
            if (sscanf(args, "%lf %lf %lf", &d[0], &d[1], &d[2]) != 3) {
                printf("error light: expected DX DY DZ\n");
                fflush(stdout);
                continue;
            }
            /* Set it with the model matrix at identity: eye coordinates, fixed to the camera. */
            vpIdentityMatrix(vpc);
            if (!vp_check(vpc, vpSetLight(vpc, VP_LIGHT0, VP_DIRECTION, d[0], d[1], d[2]),
                          "vpSetLight"))
                continue;
            printf("ok\n");
        } else if (!strcmp(cmd, "render")) {
            vpMatrix4 m;
            const char *p = args;
            int ok = 1, off = 0;
            for (int i = 0; i < 16 && ok; ++i) {
                ok = sscanf(p, "%lf%n", &m[i / 4][i % 4], &off) == 1;
                p += off;
            }
            char dump[4096] = "";
            if (!ok || !image) {
                printf("error render: expected 16 matrix entries (after image W H)\n");
                fflush(stdout);
                continue;
            }
            sscanf(p, "%4095s", dump);
            vpCurrentMatrix(vpc, VP_MODEL);
            vpSetMatrix(vpc, m);
            /* Per frame: the shading table for this view, then the render. */
            double t0 = now_ms();
            if (!vp_check(vpc, vpShadeTable(vpc), "vpShadeTable")) continue;
            double t1 = now_ms();
            if (!vp_check(vpc, vpRenderClassifiedVolume(vpc), "vpRenderClassifiedVolume"))
                continue;
            double t2 = now_ms();
            int axis = -1;
            vpGeti(vpc, VP_VIEW_AXIS, &axis);
            if (dump[0]) {
                FILE *f = fopen(dump, "wb");
                if (!f || fwrite(image, 1, (size_t)width * height, f) != (size_t)width * height) {
                    printf("error render: cannot write %s\n", dump);
                    fflush(stdout);
                    if (f) fclose(f);
                    continue;
                }
                fclose(f);
            }
            printf("ok ms=%.3f shade_ms=%.3f axis=%d\n", t2 - t0, t1 - t0, axis);
        } else {
            printf("error unknown command %s\n", cmd);
        }
        fflush(stdout);
    }
    free(image);
    free(voxels);
    free(scalars);
    vpDestroyContext(vpc);
    return 0;
}
