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

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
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

// Packed gradient records (the ray caster's shaded frames without gradient opacity, for
// volumes whose quantized values fit 12 bits, q_max <= 4095: CT in HU, most MR): per voxel
// one 32-bit word holding the value and its gradient in half the bytes of the (q, gx, gy,
// gz) records, so a sample's eight corners read half as many cache lines (what a frame of a
// volume larger than the cache waits for):
//
//     bits  0..11  q, the quantized value
//     bits 12..25  the gradient's direction: the nearest of 127 x 127 points of the
//                  octahedral map (Meyer et al. 2010), x, y = (i - 63) / 63 for i = 0..126,
//                  about 1.4 degrees apart; code = iy * 128 + ix. The six axis directions
//                  are points of the grid, so axis-aligned gradients keep their direction.
//     bits 26..31  its length, level k: 0 where the gradient vanishes, else 1..63 in steps
//                  of an eighth of an octave, the gradient being
//                  octahedral_point(code) * 2^((k - 63) / 8) * scale
//
// octahedral_point is that point of |x| + |y| + |z| = 1 (not unit length, so the level
// encodes |gradient| / |octahedral_point|) and scale = 2^(E / 8), E the
// largest level of the volume before the offset. Interpolating these gradients weighs the
// corners by their lengths as the exact records do (unit normals would give the weak, noisy
// gradients of flat regions the weight of a surface's); against the brute-force reference
// the images differ by about 5e-4 on average (tests/test_reference.py).
constexpr std::uint16_t kPackedMaxValue = 4095;
constexpr int kPackedDirectionSide = 127;
constexpr float kPackedDirectionStep = 1.0f / 63.0f;  // 63 times it is exactly 1.0f

// The direction code of gradient g != 0: the octahedral map (the lower hemisphere folded
// over the diagonals), each coordinate rounded to the nearest grid point (the operations of
// compute_packed_gradients' AVX2 loop, lane by lane).
inline std::uint32_t packed_direction_code(float gx, float gy, float gz) {
    const float inv = 1.0f / (std::fabs(gx) + std::fabs(gy) + std::fabs(gz));
    float px = gx * inv, py = gy * inv;
    if (gz < 0.0f) {
        const float ox = std::copysign(1.0f - std::fabs(py), px);
        const float oy = std::copysign(1.0f - std::fabs(px), py);
        px = ox;
        py = oy;
    }
    // (p * 63 + 63.5) truncated: the nearest of the points (i - 63) / 63.
    auto index = [](float p) {
        return static_cast<int>(std::min(std::max(p * 63.0f + 63.5f, 0.0f), 126.0f));
    };
    return static_cast<std::uint32_t>(index(py) << 7 | index(px));
}

// The octahedral point of direction code d (iy * 128 + ix, both < 127) and the length
// factor 2^((k - 63) / 8) of level k (0 for k = 0): the ray caster's AVX2 march computes them
// for eight corners at once with the same float operations (raycast.cpp).
inline void packed_direction(std::uint32_t d, float out[3]) {
    const int ix = static_cast<int>(d & 127u), iy = static_cast<int>(d >> 7);
    float px = static_cast<float>(ix - 63) * kPackedDirectionStep;
    float py = static_cast<float>(iy - 63) * kPackedDirectionStep;
    const float ax = std::fabs(px), ay = std::fabs(py);
    const float z = (1.0f - ax) - ay;
    if (z < 0.0f) {  // the lower hemisphere, folded over the octahedron's diagonals
        px = std::copysign(1.0f - ay, px);
        py = std::copysign(1.0f - ax, py);
    }
    out[0] = px;
    out[1] = py;
    out[2] = z;
}
// 2^(r / 8), r = 0..7.
constexpr float kEighthOctave[8] = {1.0f,         1.0905077327f, 1.1892071150f, 1.2968395547f,
                                    1.4142135624f, 1.5422108254f, 1.6817928305f, 1.8340080864f};
inline float packed_length(std::uint32_t k) {
    if (k == 0) return 0.0f;
    // 2^((k + 1) / 8 - 8): an eighth-octave step times a power of two built in the exponent.
    const std::uint32_t bits = ((k + 1) >> 3) + 127u - 8u;
    float pow2;
    const std::uint32_t word = bits << 23;
    std::memcpy(&pow2, &word, sizeof pow2);
    return kEighthOctave[(k + 1) & 7u] * pow2;
}

// The gradient of one record, before the field's scale: out = octahedral point * length.
inline void decode_packed_gradient(std::uint32_t w, float out[3]) {
    float n[3];
    packed_direction((w >> 12) & 0x3FFFu, n);
    const float f = packed_length(w >> 26);
    out[0] = n[0] * f;
    out[1] = n[1] * f;
    out[2] = n[2] * f;
}

struct PackedGradientField {
    int nx = 0, ny = 0, nz = 0;
    VoxelBuffer<std::uint32_t> r;  // one record per voxel, voxel order as the volume
    float scale = 0.0f;            // 2^(E / 8): value units per mm at level 63

    std::size_t bytes() const { return r.size() * sizeof(std::uint32_t); }
};

// Throws ParameterError when a quantized value exceeds kPackedMaxValue (the caller keeps
// the 8-byte records for such volumes), and what gradient_setup throws.
PackedGradientField compute_packed_gradients(const VolumeGrid& grid, const Mat3& index_to_world,
                                             double value_scale, int threads);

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
