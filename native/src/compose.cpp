// SPDX-License-Identifier: BSD-3-Clause
#include "shearcast/compose.hpp"

#include <cmath>
#include <cstddef>
#include <cstring>

#include "shearcast/error.hpp"
#include "shearcast/simd.hpp"

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace shearcast {

namespace {

// Four lanes (one channel of four pixels) as one vector (GCC/Clang vector extension).
typedef float Float4 __attribute__((vector_size(16)));
typedef int Int4 __attribute__((vector_size(16)));

inline Float4 splat(float v) { return Float4{v, v, v, v}; }

// Clamp to [0, 1], NaN to 0. SSE: maxps returns its second operand when either is NaN, so
// max(v, 0) maps NaN to 0; two instructions instead of a compare-and-blend per bound.
// Elsewhere: both comparisons are false for NaN.
inline Float4 clamp01(Float4 v) {
    const Float4 zero = splat(0.0f), one = splat(1.0f);
#if defined(__SSE2__)
    return _mm_min_ps(_mm_max_ps(v, zero), one);  // __m128 is the same vector type
#else
    v = v > zero ? v : zero;
    return v < one ? v : one;
#endif
}

// The nearest of 256 levels, floor(255 v + 0.5) of the clamped value: a truncation, the
// argument being >= 0.5.
inline Int4 to_levels(Float4 v) { return __builtin_convertvector(clamp01(v) * 255.0f + 0.5f, Int4); }

// Four premultiplied pixels to four RGBA words over the background (bg: premultiplied
// colour, ba: its alpha).
// One pass over groups of four pixels, transposed to one vector per channel so every step is
// a 4-wide vector operation: the clamps and the choice of reciprocal are lane masks, not
// branches (GCC/Clang vector extensions; SSE2 at the baseline ISA, whose minps/maxps do the
// clamps). A scalar loop would not vectorise: its NaN-aware selects stay branches. Lanes never
// mix, so a pixel's word does not depend on the other three.
// `Opaque`: the background's alpha is 1. Then A' = a + (1 - a) is exactly 1 for every a in
// [0, 1] (1 - a is exact for a >= 1/2, and below it the sum is 1 + e with |e| <= 2^-25, which
// rounds to 1), so the reciprocal is 1 and the un-premultiply is left out: the same bytes.
template <bool Opaque>
inline Int4 group(const Float4* px, const float* bg, float ba) {
    const Float4 bg_r = splat(bg[0]), bg_g = splat(bg[1]), bg_b = splat(bg[2]);
    const Float4 b_a = splat(ba);
    // Transpose pixels (rows) to channels.
    const Float4 lo01 = __builtin_shufflevector(px[0], px[1], 0, 4, 1, 5);  // r0 r1 g0 g1
    const Float4 hi01 = __builtin_shufflevector(px[0], px[1], 2, 6, 3, 7);  // b0 b1 a0 a1
    const Float4 lo23 = __builtin_shufflevector(px[2], px[3], 0, 4, 1, 5);
    const Float4 hi23 = __builtin_shufflevector(px[2], px[3], 2, 6, 3, 7);
    const Float4 r = __builtin_shufflevector(lo01, lo23, 0, 1, 4, 5);
    const Float4 g = __builtin_shufflevector(lo01, lo23, 2, 3, 6, 7);
    const Float4 b = __builtin_shufflevector(hi01, hi23, 0, 1, 4, 5);
    const Float4 a = clamp01(__builtin_shufflevector(hi01, hi23, 2, 3, 6, 7));
    // "Over" the background.
    const Float4 t = 1.0f - a;
    if (Opaque) {
        constexpr int kAlpha = static_cast<int>(0xff000000u);  // 255 in the top byte
        return to_levels(r + t * bg_r) | to_levels(g + t * bg_g) << 8 |
               to_levels(b + t * bg_b) << 16 | Int4{kAlpha, kAlpha, kAlpha, kAlpha};
    }
    const Float4 alpha = a + t * b_a;
    // Un-premultiply where the result is not opaque (straight-alpha output): 1 / alpha
    // below 1, 0 where alpha is 0 (the reciprocal of 1 taken there, never of 0).
    const Float4 zero = splat(0.0f), one = splat(1.0f);
    const Float4 recip = one / (alpha > zero ? alpha : one);
    const Float4 inv = alpha >= one ? one : (alpha > zero ? recip : zero);
    // Bytes, packed back to RGBA order in one 32-bit word per pixel (little endian).
    return to_levels((r + t * bg_r) * inv) | to_levels((g + t * bg_g) * inv) << 8 |
           to_levels((b + t * bg_b) * inv) << 16 | to_levels(alpha) << 24;
}

}  // namespace

Compositor::Compositor(const std::array<float, 4>& background) {
    for (float b : background) {
        if (!std::isfinite(b) || b < 0.0f || b > 1.0f) {
            throw ParameterError("background components must be in [0, 1]");
        }
    }
    // The background premultiplied, added under whatever the rays left uncovered: C' = C + (1 - A) * bg, A' = A + (1 - A) * b_a.
    ba_ = background[3];
    bg_[0] = background[0] * ba_;
    bg_[1] = background[1] * ba_;
    bg_[2] = background[2] * ba_;
    // Pixels the rays never reached (all four floats zero, bit for bit) are the background
    // alone: the word of such pixels, computed once by the same code.
    const Float4 blank_px[4] = {};
    const Int4 blank = group<false>(blank_px, bg_, ba_);
    blank_ = static_cast<std::uint32_t>(blank[0]);
}

void Compositor::fill(std::size_t n, std::uint8_t* out) const {
    for (std::size_t p = 0; p < n; ++p) std::memcpy(out + 4 * p, &blank_, sizeof blank_);
}

namespace {

template <bool Opaque>
void compose_span(const float* premultiplied, std::size_t n, const float* bg, float ba,
                  std::uint32_t blank_word, std::uint8_t* out) {
    const int bw = static_cast<int>(blank_word);
    const Int4 blank = {bw, bw, bw, bw};
    for (std::size_t p = 0; p < n; p += 4) {
        // The last group is padded with transparent pixels and written only as far as n
        // (constant-size copies elsewhere, so they compile to plain vector loads and stores).
        const bool full = n - p >= 4;
        const std::size_t m = full ? 4 : n - p;
        Float4 px[4] = {};
        if (full) {
            std::memcpy(px, premultiplied + 4 * p, sizeof px);
            Int4 bits[4];
            std::memcpy(bits, px, sizeof bits);
            const Int4 any = bits[0] | bits[1] | bits[2] | bits[3];
            if ((any[0] | any[1] | any[2] | any[3]) == 0) {
                std::memcpy(out + 4 * p, &blank, sizeof blank);
                continue;
            }
        } else {
            std::memcpy(px, premultiplied + 4 * p, m * sizeof px[0]);
        }
        const Int4 word = group<Opaque>(px, bg, ba);
        if (full) {
            std::memcpy(out + 4 * p, &word, sizeof word);
        } else {
            std::memcpy(out + 4 * p, &word, m * 4);
        }
    }
}

#if defined(SHEARCAST_AVX2_DISPATCH)
// group() eight pixels at a time, the same float operations lane by lane (AVX's minps/maxps
// treat NaN as SSE's do; no FMA). Pixels p0 .. p7 are loaded two to a register and transposed
// within the 128-bit halves, so the channel vectors hold the pixels in the order
// 0 2 4 6 | 1 3 5 7; the words are put back in order by one permute.
SHEARCAST_AVX2 inline __m256i levels8(__m256 v, __m256 zero, __m256 one) {
    const __m256 c = _mm256_min_ps(_mm256_max_ps(v, zero), one);
    return _mm256_cvttps_epi32(_mm256_add_ps(_mm256_mul_ps(c, _mm256_set1_ps(255.0f)), _mm256_set1_ps(0.5f)));
}

template <bool Opaque>
SHEARCAST_AVX2 void compose_span_avx2(const float* premultiplied, std::size_t n, const float* bg,
                                      float ba, std::uint32_t blank_word, std::uint8_t* out) {
    const __m256i blank = _mm256_set1_epi32(static_cast<int>(blank_word));
    const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1.0f);
    const __m256 bg_r = _mm256_set1_ps(bg[0]), bg_g = _mm256_set1_ps(bg[1]), bg_b = _mm256_set1_ps(bg[2]);
    const __m256 b_a = _mm256_set1_ps(ba);
    const __m256i order = _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7);
    std::size_t p = 0;
    for (; n - p >= 8; p += 8) {
        const float* src = premultiplied + 4 * p;
        const __m256 v0 = _mm256_loadu_ps(src), v1 = _mm256_loadu_ps(src + 8);
        const __m256 v2 = _mm256_loadu_ps(src + 16), v3 = _mm256_loadu_ps(src + 24);
        __m256i* dst = reinterpret_cast<__m256i*>(out + 4 * p);
        const __m256i any = _mm256_castps_si256(_mm256_or_ps(_mm256_or_ps(v0, v1), _mm256_or_ps(v2, v3)));
        if (_mm256_testz_si256(any, any)) {
            _mm256_storeu_si256(dst, blank);
            continue;
        }
        const __m256 t0 = _mm256_unpacklo_ps(v0, v1), t1 = _mm256_unpackhi_ps(v0, v1);
        const __m256 t2 = _mm256_unpacklo_ps(v2, v3), t3 = _mm256_unpackhi_ps(v2, v3);
        const __m256 r = _mm256_shuffle_ps(t0, t2, 0x44), g = _mm256_shuffle_ps(t0, t2, 0xEE);
        const __m256 b = _mm256_shuffle_ps(t1, t3, 0x44);
        const __m256 a = _mm256_min_ps(_mm256_max_ps(_mm256_shuffle_ps(t1, t3, 0xEE), zero), one);
        const __m256 t = _mm256_sub_ps(one, a);
        __m256 cr = _mm256_add_ps(r, _mm256_mul_ps(t, bg_r));
        __m256 cg = _mm256_add_ps(g, _mm256_mul_ps(t, bg_g));
        __m256 cb = _mm256_add_ps(b, _mm256_mul_ps(t, bg_b));
        __m256i word;
        if (Opaque) {
            word = _mm256_set1_epi32(static_cast<int>(0xff000000u));
        } else {
            const __m256 alpha = _mm256_add_ps(a, _mm256_mul_ps(t, b_a));
            const __m256 positive = _mm256_cmp_ps(alpha, zero, _CMP_GT_OQ);
            const __m256 recip = _mm256_div_ps(one, _mm256_blendv_ps(one, alpha, positive));
            const __m256 inv = _mm256_blendv_ps(_mm256_and_ps(recip, positive), one,
                                                _mm256_cmp_ps(alpha, one, _CMP_GE_OQ));
            cr = _mm256_mul_ps(cr, inv);
            cg = _mm256_mul_ps(cg, inv);
            cb = _mm256_mul_ps(cb, inv);
            word = _mm256_slli_epi32(levels8(alpha, zero, one), 24);
        }
        word = _mm256_or_si256(word, levels8(cr, zero, one));
        word = _mm256_or_si256(word, _mm256_slli_epi32(levels8(cg, zero, one), 8));
        word = _mm256_or_si256(word, _mm256_slli_epi32(levels8(cb, zero, one), 16));
        _mm256_storeu_si256(dst, _mm256_permutevar8x32_epi32(word, order));
    }
    compose_span<Opaque>(premultiplied + 4 * p, n - p, bg, ba, blank_word, out + 4 * p);
}
#endif

// compose_span_avx2 where the CPU has AVX2, else compose_span.
template <bool Opaque>
void compose_any(const float* premultiplied, std::size_t n, const float* bg, float ba,
                 std::uint32_t blank_word, std::uint8_t* out) {
#if defined(SHEARCAST_AVX2_DISPATCH)
    if (cpu_has_avx2()) {
        compose_span_avx2<Opaque>(premultiplied, n, bg, ba, blank_word, out);
        return;
    }
#endif
    compose_span<Opaque>(premultiplied, n, bg, ba, blank_word, out);
}

}  // namespace

void Compositor::compose(const float* premultiplied, std::size_t n, std::uint8_t* out) const {
    // An opaque background (the default) needs no un-premultiply: chosen once per span.
    if (ba_ == 1.0f) {
        compose_any<true>(premultiplied, n, bg_, ba_, blank_, out);
    } else {
        compose_any<false>(premultiplied, n, bg_, ba_, blank_, out);
    }
}

void compose_rgba8(const float* premultiplied, int width, int height,
                   const std::array<float, 4>& background, std::uint8_t* out) {
    if (width < 0 || height < 0) throw ParameterError("image size must be non-negative");
    const Compositor c(background);
    c.compose(premultiplied, static_cast<std::size_t>(width) * static_cast<std::size_t>(height), out);
}

}  // namespace shearcast
