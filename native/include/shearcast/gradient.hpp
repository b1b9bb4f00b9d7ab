// SPDX-License-Identifier: BSD-3-Clause
// Gradients in patient space, for shading and gradient-opacity modulation.
//
// Central differences of the quantized values in index space (one-sided at the borders),
// d = (dq/di, dq/dj, dq/dk), mapped to patient space with the inverse transpose of the
// affine's linear part L (world = L * index + o):  grad_world = value_scale * L^-T d.
// This honours anisotropic spacing, the direction cosines and the shear of an uncorrected
// gantry tilt. Stored as int16 x 3 per voxel with one scale factor (an analytic bound, so
// one pass suffices): gradient = scale * stored. With `with_values` each voxel's record is
// (q, gx, gy, gz), q the quantized value's uint16 bits, so a renderer that needs both at a
// sample reads one 8-byte record per corner (the ray caster's shaded march).
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "shearcast/buffer.hpp"
#include "shearcast/math.hpp"
#include "shearcast/parallel.hpp"
#include "shearcast/volume.hpp"

namespace shearcast {

struct GradientField {
    int nx = 0, ny = 0, nz = 0;
    int components = 3;           // 3: (gx, gy, gz); 4: (q bits, gx, gy, gz)
    VoxelBuffer<std::int16_t> g;  // per voxel, gradient in LPS, voxel order as the volume
    float scale = 0.0f;           // value units per mm per stored count
    float max_magnitude = 0.0f;   // largest |gradient| that occurs, value units per mm

    std::size_t bytes() const { return g.size() * sizeof(std::int16_t); }
    const std::int16_t* at(std::size_t voxel) const { return g.data() + components * voxel; }
};

// `index_to_world` is the affine's linear part (columns: the i, j, k step vectors in mm).
GradientField compute_gradients(const VolumeGrid& grid, const Mat3& index_to_world,
                                double value_scale, int threads, bool with_values = false);

// What every gradient pass needs: m = value_scale * index_to_world^-T (float) and the bound
// on any component of a gradient (value_scale * max q * the largest row sum of |L^-T|).
// Throws ParameterError for a bad value_scale, VolumeError for a singular affine.
struct GradientSetup {
    float m[3][3] = {};
    double bound = 0.0;
    std::uint16_t q_max = 0;  // the largest quantized value of the volume (the bound's scan)
};
GradientSetup gradient_setup(const VolumeGrid& grid, const Mat3& index_to_world,
                             double value_scale, int threads);

// The loop compute_gradients runs, for renderers that keep something else per voxel (the
// shear-warp's quantized normals): fn(k, first, gx, gy, gz) for every voxel row (k its slice,
// first the linear index of its voxel i = 0, gx/gy/gz the row's nx gradient components in
// patient space, value units per mm, one array each), computed exactly as compute_gradients
// computes them before quantization. `m` is value_scale * index_to_world^-T (float). Slices
// are shared out with parallel_for; one slice is visited by one worker, row by row.
template <typename Fn>
void for_each_gradient(const VolumeGrid& grid, const float m[3][3], int threads, Fn&& fn) {
    const int nx = grid.nx, ny = grid.ny, nz = grid.nz;
    const std::size_t sy = grid.stride_y(), sz = grid.stride_z();
    parallel_for(nz, threads, [&](long kk, int) {
        const int k = static_cast<int>(kk);
        std::vector<float> rows(3 * static_cast<std::size_t>(nx));
        float* const gx = rows.data();
        float* const gy = gx + nx;
        float* const gz = gy + nx;
        const int k0 = k > 0 ? k - 1 : k, k1 = k < nz - 1 ? k + 1 : k;
        const float fk = (k1 - k0) == 2 ? 0.5f : 1.0f;
        for (int j = 0; j < ny; ++j) {
            const int j0 = j > 0 ? j - 1 : j, j1 = j < ny - 1 ? j + 1 : j;
            const float fj = (j1 - j0) == 2 ? 0.5f : 1.0f;
            const std::size_t base = k * sz + j * sy;
            const std::uint16_t* row = grid.data + base;
            const std::uint16_t* row_j0 = grid.data + k * sz + j0 * sy;
            const std::uint16_t* row_j1 = grid.data + k * sz + j1 * sy;
            const std::uint16_t* row_k0 = grid.data + k0 * sz + j * sy;
            const std::uint16_t* row_k1 = grid.data + k1 * sz + j * sy;
            const float m00 = m[0][0], m01 = m[0][1], m02 = m[0][2];
            const float m10 = m[1][0], m11 = m[1][1], m12 = m[1][2];
            const float m20 = m[2][0], m21 = m[2][1], m22 = m[2][2];
            // One voxel: d0 from the neighbours i0, i1 with factor fi.
            auto at = [&](int i, int i0, int i1, float fi) {
                const float d0 = fi * (static_cast<float>(row[i1]) - static_cast<float>(row[i0]));
                const float d1 = fj * (static_cast<float>(row_j1[i]) - static_cast<float>(row_j0[i]));
                const float d2 = fk * (static_cast<float>(row_k1[i]) - static_cast<float>(row_k0[i]));
                gx[i] = m00 * d0 + m01 * d1 + m02 * d2;
                gy[i] = m10 * d0 + m11 * d1 + m12 * d2;
                gz[i] = m20 * d0 + m21 * d1 + m22 * d2;
            };
            // The ends with the border rule (one-sided differences), the interior with the
            // central difference and no per-voxel tests, so the compiler vectorizes it (one
            // array per component: no interleaved stores).
            if (nx == 1) {
                at(0, 0, 0, 1.0f);
            } else {
                at(0, 0, 1, 1.0f);
                at(nx - 1, nx - 2, nx - 1, 1.0f);
            }
            for (int i = 1; i < nx - 1; ++i) at(i, i - 1, i + 1, 0.5f);
            fn(k, base, static_cast<const float*>(gx), static_cast<const float*>(gy),
               static_cast<const float*>(gz));
        }
    });
}

}  // namespace shearcast
