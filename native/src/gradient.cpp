// SPDX-License-Identifier: BSD-3-Clause
#include "shearcast/gradient.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>

#include "shearcast/error.hpp"
#include "shearcast/parallel.hpp"
#include "shearcast/simd.hpp"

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

namespace {

// round(8 log2 m) = round(4 log2 m^2) from m2 = m^2, a positive normal float (no square
// root): the exponent's quarter levels and the mantissa's, against the half-step thresholds
// 2^((j + 0.5) / 4), j = 0..3.
constexpr float kHalfQuarters[4] = {1.0905077327f, 1.2968395547f, 1.5422108254f, 1.8340080864f};

int eighth_octave_level_of_square(float m2) {
    std::uint32_t bits;
    std::memcpy(&bits, &m2, sizeof bits);
    const int e = static_cast<int>(bits >> 23) - 127;
    const std::uint32_t unit = (bits & 0x7FFFFFu) | 0x3F800000u;  // the mantissa in [1, 2)
    float mant;
    std::memcpy(&mant, &unit, sizeof mant);
    int r = 0;
    for (float t : kHalfQuarters) r += mant >= t ? 1 : 0;
    return 4 * e + r;
}

constexpr int kNoLevel = std::numeric_limits<int>::min();

// Level k = max(1, l - top + 63) into bits 26..31 of the records o whose level l is not
// kNoLevel (those keep level 0).
void set_levels(std::uint32_t* o, const int* level, int n, int top) {
    int i = 0;
#if defined(__SSE2__)
    const __m128i offset = _mm_set1_epi32(63 - top), one = _mm_set1_epi32(1);
    const __m128i none = _mm_set1_epi32(kNoLevel);
    for (; i + 4 <= n; i += 4) {
        const __m128i l = _mm_loadu_si128(reinterpret_cast<const __m128i*>(level + i));
        const __m128i k = _mm_add_epi32(l, offset);  // kNoLevel wraps: masked below
        const __m128i low = _mm_cmplt_epi32(k, one);
        const __m128i kk = _mm_or_si128(_mm_and_si128(low, one), _mm_andnot_si128(low, k));
        const __m128i keep = _mm_andnot_si128(_mm_cmpeq_epi32(l, none), _mm_slli_epi32(kk, 26));
        __m128i* at = reinterpret_cast<__m128i*>(o + i);
        _mm_storeu_si128(at, _mm_or_si128(_mm_loadu_si128(at), keep));
    }
#endif
    for (; i < n; ++i) {
        if (level[i] == kNoLevel) continue;
        o[i] |= static_cast<std::uint32_t>(std::max(1, level[i] - top + 63)) << 26;
    }
}

// Levels k > 0 of the records o lowered by `shift` (at least 1).
void shift_levels(std::uint32_t* o, int n, int shift) {
    int i = 0;
#if defined(__SSE2__)
    const __m128i by = _mm_set1_epi32(shift), one = _mm_set1_epi32(1);
    const __m128i rest = _mm_set1_epi32(0x03FFFFFF);
    for (; i + 4 <= n; i += 4) {
        __m128i* at = reinterpret_cast<__m128i*>(o + i);
        const __m128i w = _mm_loadu_si128(at);
        const __m128i k = _mm_srli_epi32(w, 26);
        const __m128i s = _mm_sub_epi32(k, by);
        const __m128i low = _mm_cmplt_epi32(s, one);
        const __m128i ks = _mm_or_si128(_mm_and_si128(low, one), _mm_andnot_si128(low, s));
        const __m128i flat = _mm_cmpeq_epi32(k, _mm_setzero_si128());
        _mm_storeu_si128(at, _mm_or_si128(_mm_and_si128(w, rest),
                                          _mm_andnot_si128(flat, _mm_slli_epi32(ks, 26))));
    }
#endif
    for (; i < n; ++i) {
        const std::uint32_t k = o[i] >> 26;
        if (k == 0) continue;
        o[i] = (o[i] & 0x03FFFFFFu) | static_cast<std::uint32_t>(std::max(1, static_cast<int>(k) - shift)) << 26;
    }
}

#if defined(SHEARCAST_AVX2_DISPATCH)
// The nearest grid point (p * 63 + 63.5) truncated, clamped to 0..126, eight at a time.
SHEARCAST_AVX2 inline __attribute__((always_inline)) __m256i grid_index8(__m256 p) {
    const __m256 t = _mm256_add_ps(_mm256_mul_ps(p, _mm256_set1_ps(63.0f)), _mm256_set1_ps(63.5f));
    return _mm256_cvttps_epi32(
        _mm256_min_ps(_mm256_max_ps(t, _mm256_setzero_ps()), _mm256_set1_ps(126.0f)));
}

// compute_packed_gradients' per-voxel loop eight voxels at a time (the same float operations
// lane by lane: packed_direction_code, the length2 table's formula, the level of the squared
// ratio; so the records are the same on every CPU, with or without AVX2): the records o[0, n8) and their
// levels, n8 = n rounded down to a multiple of 8; returns the largest level (kNoLevel if none).
SHEARCAST_AVX2 int encode_packed_avx2(const float* gx, const float* gy, const float* gz,
                                      const std::uint16_t* q, std::uint32_t* o, int* level, int n) {
    const __m256 sign = _mm256_set1_ps(-0.0f), one = _mm256_set1_ps(1.0f);
    const __m256 zero = _mm256_setzero_ps();
    const __m256 tiny = _mm256_set1_ps(std::numeric_limits<float>::min());
    const __m256 step = _mm256_set1_ps(kPackedDirectionStep);
    const __m256i centre = _mm256_set1_epi32(63), none = _mm256_set1_epi32(kNoLevel);
    __m256i best = none;
    for (int i = 0; i + 8 <= n; i += 8) {
        const __m256 x = _mm256_loadu_ps(gx + i), y = _mm256_loadu_ps(gy + i),
                     z = _mm256_loadu_ps(gz + i);
        const __m256 m2 = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(x, x), _mm256_mul_ps(y, y)),
                                        _mm256_mul_ps(z, z));
        const __m256 live = _mm256_cmp_ps(m2, tiny, _CMP_GE_OS);
        const __m256 l1 = _mm256_add_ps(_mm256_add_ps(_mm256_andnot_ps(sign, x), _mm256_andnot_ps(sign, y)),
                                        _mm256_andnot_ps(sign, z));
        const __m256 inv = _mm256_div_ps(one, _mm256_or_ps(l1, _mm256_andnot_ps(live, one)));
        __m256 px = _mm256_mul_ps(x, inv), py = _mm256_mul_ps(y, inv);
        const __m256 below = _mm256_cmp_ps(z, zero, _CMP_LT_OS);
        const __m256 ox = _mm256_or_ps(_mm256_sub_ps(one, _mm256_andnot_ps(sign, py)), _mm256_and_ps(px, sign));
        const __m256 oy = _mm256_or_ps(_mm256_sub_ps(one, _mm256_andnot_ps(sign, px)), _mm256_and_ps(py, sign));
        px = _mm256_or_ps(_mm256_and_ps(below, ox), _mm256_andnot_ps(below, px));
        py = _mm256_or_ps(_mm256_and_ps(below, oy), _mm256_andnot_ps(below, py));
        const __m256i ix = grid_index8(px), iy = grid_index8(py);
        const __m256 cx = _mm256_mul_ps(_mm256_cvtepi32_ps(_mm256_sub_epi32(ix, centre)), step);
        const __m256 cy = _mm256_mul_ps(_mm256_cvtepi32_ps(_mm256_sub_epi32(iy, centre)), step);
        const __m256 acx = _mm256_andnot_ps(sign, cx), acy = _mm256_andnot_ps(sign, cy);
        const __m256 cz = _mm256_sub_ps(_mm256_sub_ps(one, acx), acy);
        const __m256 fold = _mm256_cmp_ps(cz, zero, _CMP_LT_OS);
        const __m256 fx = _mm256_or_ps(_mm256_and_ps(fold, _mm256_sub_ps(one, acy)), _mm256_andnot_ps(fold, acx));
        const __m256 fy = _mm256_or_ps(_mm256_and_ps(fold, _mm256_sub_ps(one, acx)), _mm256_andnot_ps(fold, acy));
        const __m256 len2 = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(fx, fx), _mm256_mul_ps(fy, fy)),
                                          _mm256_mul_ps(cz, cz));
        const __m256 r = _mm256_div_ps(_mm256_or_ps(m2, _mm256_andnot_ps(live, one)), len2);
        const __m256i bits = _mm256_castps_si256(r);
        const __m256i e = _mm256_sub_epi32(_mm256_srli_epi32(bits, 23), _mm256_set1_epi32(127));
        const __m256 mant = _mm256_castsi256_ps(_mm256_or_si256(
            _mm256_and_si256(bits, _mm256_set1_epi32(0x7FFFFF)), _mm256_set1_epi32(0x3F800000)));
        __m256i steps = _mm256_setzero_si256();
        for (float t : kHalfQuarters) {
            steps = _mm256_sub_epi32(steps, _mm256_castps_si256(_mm256_cmp_ps(mant, _mm256_set1_ps(t), _CMP_GE_OS)));
        }
        const __m256i on = _mm256_castps_si256(live);
        const __m256i l = _mm256_blendv_epi8(none, _mm256_add_epi32(_mm256_slli_epi32(e, 2), steps), on);
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(level + i), l);
        best = _mm256_max_epi32(best, l);
        const __m256i d = _mm256_or_si256(_mm256_slli_epi32(iy, 7), ix);
        const __m256i qv = _mm256_cvtepu16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(q + i)));
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(o + i),
                            _mm256_or_si256(qv, _mm256_and_si256(on, _mm256_slli_epi32(d, 12))));
    }
    alignas(32) int lanes[8];
    _mm256_store_si256(reinterpret_cast<__m256i*>(lanes), best);
    int top = kNoLevel;
    for (int v : lanes) top = v > top ? v : top;
    return top;
}
#endif

}  // namespace

PackedGradientField compute_packed_gradients(const VolumeGrid& grid, const Mat3& index_to_world,
                                             double value_scale, int threads) {
    const GradientSetup setup = gradient_setup(grid, index_to_world, value_scale, threads);
    if (setup.q_max > kPackedMaxValue) {
        throw ParameterError("packed gradient records need quantized values <= " +
                             std::to_string(kPackedMaxValue) + ", the volume has " +
                             std::to_string(setup.q_max));
    }
    PackedGradientField field;
    field.nx = grid.nx;
    field.ny = grid.ny;
    field.nz = grid.nz;
    // Not zero-filled: the parallel pass below is the first touch (buffer.hpp).
    field.r.allocate(grid.voxel_count());
    std::uint32_t* out = field.r.data();
    const int nx = grid.nx;
    // |octahedral point|^2 per direction code (as encode_packed_avx2 computes it; codes with
    // ix = 127 do not occur).
    std::vector<float> length2(static_cast<std::size_t>(128) * kPackedDirectionSide);
    for (std::size_t d = 0; d < length2.size(); ++d) {
        float n[3];
        packed_direction(static_cast<std::uint32_t>(d), n);
        const float x = std::fabs(n[0]), y = std::fabs(n[1]);
        length2[d] = (x * x + y * y) + n[2] * n[2];
    }
    // Each row's levels are first stored relative to the row's largest level; rows below the
    // volume's largest are shifted down afterwards, which gives exactly the levels relative
    // to the volume's (a level clamped to 1 stays 1 either way).
    const std::size_t rows = grid.voxel_count() / static_cast<std::size_t>(nx);
    std::vector<int> row_level(rows, kNoLevel);
#if defined(SHEARCAST_AVX2_DISPATCH)
    const bool wide = cpu_has_avx2();
#endif
    for_each_gradient(grid, setup.m, threads,
                      [&](int, std::size_t first, const float* gx, const float* gy,
                          const float* gz) {
        std::uint32_t* o = out + first;
        const std::uint16_t* q = grid.data + first;
        thread_local std::vector<int> level;
        level.resize(static_cast<std::size_t>(nx));
        int top = kNoLevel;
        int i = 0;
#if defined(SHEARCAST_AVX2_DISPATCH)
        if (wide) {
            top = encode_packed_avx2(gx, gy, gz, q, o, level.data(), nx);
            i = nx / 8 * 8;
        }
#endif
        for (; i < nx; ++i) {
            const float m2 = (gx[i] * gx[i] + gy[i] * gy[i]) + gz[i] * gz[i];
            if (!(m2 >= std::numeric_limits<float>::min())) {  // zero (or below normal floats)
                o[i] = q[i];
                level[static_cast<std::size_t>(i)] = kNoLevel;
                continue;
            }
            const std::uint32_t d = packed_direction_code(gx[i], gy[i], gz[i]);
            o[i] = q[i] | d << 12;
            const int l = eighth_octave_level_of_square(m2 / length2[d]);
            level[static_cast<std::size_t>(i)] = l;
            top = std::max(top, l);
        }
        if (top != kNoLevel) set_levels(o, level.data(), nx, top);
        row_level[first / static_cast<std::size_t>(nx)] = top;
    });
    const int top = *std::max_element(row_level.begin(), row_level.end());
    if (top == kNoLevel) {  // no gradient anywhere: every level is 0
        field.scale = 1.0f;
        return field;
    }
    parallel_for(static_cast<long>(rows), threads, [&](long row, int) {
        const int level = row_level[static_cast<std::size_t>(row)];
        if (level == kNoLevel || level == top) return;
        const int shift = top - level;
        shift_levels(out + static_cast<std::size_t>(row) * static_cast<std::size_t>(nx), nx, shift);
    });
    field.scale = static_cast<float>(std::exp2(top / 8.0));
    return field;
}

}  // namespace shearcast
