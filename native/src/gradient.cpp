// SPDX-License-Identifier: BSD-3-Clause
#include "shearcast/gradient.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "shearcast/error.hpp"
#include "shearcast/parallel.hpp"

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace shearcast {

GradientSetup gradient_setup(const VolumeGrid& grid, const Mat3& index_to_world,
                             double value_scale, int threads) {
    grid.validate();
    if (!std::isfinite(value_scale) || !(value_scale > 0.0)) {
        throw ParameterError("value_scale must be finite and positive");
    }
    if (std::fabs(index_to_world.determinant()) < 1e-12) {
        throw VolumeError("the volume's affine is singular");
    }
    GradientSetup setup;
    // grad_world = value_scale * L^-T d, d = index-space central differences.
    const Mat3 m = index_to_world.inverse().transposed();
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) setup.m[r][c] = static_cast<float>(m.m[r][c] * value_scale);

    // Bound each world component: |d_c| <= q_range (one-sided differences at borders),
    // so |g_r| <= value_scale * q_range * sum_c |m[r][c]|. One scale for all components.
    std::vector<std::uint16_t> slice_max(static_cast<std::size_t>(grid.nz), 0);
    parallel_for(grid.nz, threads, [&](long k, int) {
        const std::uint16_t* p = grid.data + static_cast<std::size_t>(k) * grid.stride_z();
        slice_max[static_cast<std::size_t>(k)] = *std::max_element(p, p + grid.stride_z());
    });
    const std::uint16_t qmax = *std::max_element(slice_max.begin(), slice_max.end());
    setup.q_max = qmax;
    double bound = 0.0;
    for (int r = 0; r < 3; ++r) {
        bound = std::max(bound, std::fabs(m.m[r][0]) + std::fabs(m.m[r][1]) + std::fabs(m.m[r][2]));
    }
    setup.bound = bound * value_scale * std::max<double>(qmax, 1.0);
    return setup;
}

GradientField compute_gradients(const VolumeGrid& grid, const Mat3& index_to_world,
                                double value_scale, int threads, bool with_values) {
    const GradientSetup setup = gradient_setup(grid, index_to_world, value_scale, threads);
    const double bound = setup.bound;
    const std::size_t count = grid.voxel_count();

    GradientField field;
    field.nx = grid.nx;
    field.ny = grid.ny;
    field.nz = grid.nz;
    field.components = with_values ? 4 : 3;
    const int stride = field.components, first_gradient = stride - 3;
    field.scale = static_cast<float>(bound / 32767.0);
    // Not zero-filled: the parallel gradient pass below is the first touch (buffer.hpp).
    field.g.allocate(static_cast<std::size_t>(stride) * count);

    const float inv_scale = 1.0f / field.scale;
    std::int16_t* out = field.g.data();

    // Each slice is one worker's: it keeps the largest squared magnitude of its slice.
    std::vector<float> slice_max(static_cast<std::size_t>(grid.nz), 0.0f);
    const int nx = grid.nx;
    // Quantize one voxel's gradient into o[first_gradient ..] (rounding half away from zero,
    // as lround, without the libm call per component); returns its squared magnitude.
    auto quantize = [&](float gx, float gy, float gz, std::int16_t* o) {
        const float gi[3] = {gx, gy, gz};
        for (int r = 0; r < 3; ++r) {
            const float s = gi[r] * inv_scale;
            o[first_gradient + r] = static_cast<std::int16_t>(s + (s >= 0.0f ? 0.5f : -0.5f));
        }
        return gx * gx + gy * gy + gz * gz;
    };
    for_each_gradient(grid, setup.m, threads,
                      [&](int k, std::size_t first, const float* gx, const float* gy,
                          const float* gz) {
        std::int16_t* o = out + stride * first;
        const std::uint16_t* q = grid.data + first;
        float mx = slice_max[static_cast<std::size_t>(k)];
        int i = 0;
#if defined(__SSE2__)
        if (with_values) {
            // The same arithmetic four voxels at a time, then interleaved into four 8-byte
            // (q, gx, gy, gz) records with two 16-bit and two 32-bit unpacks.
            const __m128 inv = _mm_set1_ps(inv_scale), half = _mm_set1_ps(0.5f);
            const __m128 sign = _mm_set1_ps(-0.0f);
            // s + (s >= 0 ? 0.5 : -0.5), truncated: -0.0 gives -0.5 here and 0.5 there, both 0.
            auto round4 = [&](__m128 v) {
                const __m128 sc = _mm_mul_ps(v, inv);
                return _mm_cvttps_epi32(_mm_add_ps(sc, _mm_or_ps(half, _mm_and_ps(sc, sign))));
            };
            __m128 best = _mm_set1_ps(mx);
            for (; i + 4 <= nx; i += 4) {
                const __m128 x = _mm_loadu_ps(gx + i), y = _mm_loadu_ps(gy + i),
                             z = _mm_loadu_ps(gz + i);
                const __m128i qx = _mm_packs_epi32(round4(x), round4(x));
                const __m128i yz = _mm_unpacklo_epi16(_mm_packs_epi32(round4(y), round4(y)),
                                                      _mm_packs_epi32(round4(z), round4(z)));
                const __m128i qv = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(q + i));
                const __m128i qg = _mm_unpacklo_epi16(qv, qx);  // (q, gx) per voxel
                _mm_storeu_si128(reinterpret_cast<__m128i*>(o + 4 * i), _mm_unpacklo_epi32(qg, yz));
                _mm_storeu_si128(reinterpret_cast<__m128i*>(o + 4 * i + 8), _mm_unpackhi_epi32(qg, yz));
                // (gx^2 + gy^2) + gz^2, in the scalar order.
                best = _mm_max_ps(best, _mm_add_ps(_mm_add_ps(_mm_mul_ps(x, x), _mm_mul_ps(y, y)),
                                                   _mm_mul_ps(z, z)));
            }
            alignas(16) float lanes[4];
            _mm_store_ps(lanes, best);
            mx = std::max(std::max(lanes[0], lanes[1]), std::max(lanes[2], lanes[3]));
        }
#endif
        for (; i < nx; ++i) {
            if (with_values) o[stride * i] = static_cast<std::int16_t>(q[i]);  // the uint16 bits
            mx = std::max(mx, quantize(gx[i], gy[i], gz[i], o + stride * i));
        }
        slice_max[static_cast<std::size_t>(k)] = mx;
    });
    for (float& v : slice_max) v = std::sqrt(v);
    field.max_magnitude = *std::max_element(slice_max.begin(), slice_max.end());
    return field;
}

}  // namespace shearcast
