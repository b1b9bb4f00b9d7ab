// SPDX-License-Identifier: BSD-3-Clause
#include "shearcast/warp.hpp"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <utility>
#include <vector>

#include "shearcast/compose.hpp"
#include "shearcast/parallel.hpp"
#include "shearcast/simd.hpp"

namespace shearcast {

namespace {

// One premultiplied RGBA pixel as a 4-float vector (GCC/Clang vector extension).
typedef float Rgba __attribute__((vector_size(16)));

inline Rgba load(const float* p) {
    Rgba v;
    __builtin_memcpy(&v, p, sizeof v);
    return v;
}

// The pyramid's first level is used from this footprint (source pixels per output pixel,
// along both output axes) on. Each level widens the bilinear kernel, so below it the taps on
// the full-resolution image stay (sharper; tests/test_shear_warp.py compares with the ray
// caster); above it they would number 9 to 64 per pixel.
constexpr double kPyramidFootprint = 3.0;

// Taps may fall this far (intermediate pixels) outside the sample grid and still count.
constexpr float kGridEdge = 1e-3f;

// Bilinear tap of a premultiplied RGBA image, added to `out`. Only taps on the image's sample
// grid [0, w - 1] x [0, h - 1] count: that is the projection of the volume's box, and a tap
// beyond it would blend the edge samples with zero, drawing a fading band up to one
// intermediate pixel (one voxel: 5 mm for thick CT slices) outside the volume.
inline void bilinear(const float* src, int w, int h, float x, float y, Rgba& out) {
    if (!(x >= -kGridEdge && y >= -kGridEdge && x <= w - 1 + kGridEdge && y <= h - 1 + kGridEdge)) {
        return;
    }
    // x + 1 > 0 here, so truncation is floor (no libm call without SSE4.1).
    const int x0 = static_cast<int>(x + 1.0f) - 1, y0 = static_cast<int>(y + 1.0f) - 1;
    const float fx = x - static_cast<float>(x0), fy = y - static_cast<float>(y0);
    const float wts[4] = {(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy};
    if (x0 >= 0 && y0 >= 0 && x0 + 1 < w && y0 + 1 < h) {
        // Interior: all four neighbours exist.
        const float* p = src + 4 * (static_cast<std::size_t>(y0) * w + x0);
        const float* q = p + 4 * static_cast<std::size_t>(w);
        out += wts[0] * load(p) + wts[1] * load(p + 4) + wts[2] * load(q) + wts[3] * load(q + 4);
        return;
    }
    for (int c = 0; c < 4; ++c) {
        const int xx = x0 + (c & 1), yy = y0 + (c >> 1);
        if (xx < 0 || yy < 0 || xx >= w || yy >= h) continue;
        out += wts[c] * load(src + 4 * (static_cast<std::size_t>(yy) * w + xx));
    }
}

// Length of one output pixel's footprint in the source image along the output's x and y:
// the columns of the Jacobian of G, by differences at the corners and the centre (the
// largest wins; G is smooth).
void footprint(const Homography& g, int width, int height, double& lx, double& ly) {
    lx = 0.0;
    ly = 0.0;
    const double pts[5][2] = {{0, 0}, {width - 1.0, 0}, {0, height - 1.0},
                              {width - 1.0, height - 1.0}, {0.5 * width, 0.5 * height}};
    for (const auto& p : pts) {
        double x0, y0, x1, y1, x2, y2;
        if (!g.apply(p[0], p[1], x0, y0) || !g.apply(p[0] + 1.0, p[1], x1, y1) ||
            !g.apply(p[0], p[1] + 1.0, x2, y2)) {
            continue;
        }
        lx = std::max(lx, std::hypot(x1 - x0, y1 - y0));
        ly = std::max(ly, std::hypot(x2 - x0, y2 - y0));
    }
}

int taps_for(double length, int max_taps) {
    return std::min(max_taps, std::max(1, static_cast<int>(std::ceil(length - 1e-6))));
}

// One level of a 2x box-filter pyramid: dst pixel (X, Y) is the mean of src pixels
// (2X + a, 2Y + b), a, b in {0, 1}, with zero beyond the source (the intermediate image is
// zero outside the volume's projection, as the taps beyond its grid count zero). Its centre
// lies at source coordinates (2X + 1/2, 2Y + 1/2).
void downsample2(const float* src, int w, int h, float* dst, int dw, int dh, int threads) {
    parallel_for(dh, threads, [&](long row, int) {
        const int y = static_cast<int>(row);
        const float* r0 = src + 4 * static_cast<std::size_t>(2 * y) * w;
        // A missing last row of an odd height counts zero: read row 0's sum twice as zero.
        const bool has_r1 = 2 * y + 1 < h;
        const float* r1 = has_r1 ? r0 + 4 * static_cast<std::size_t>(w) : r0;
        const float k1 = has_r1 ? 0.25f : 0.0f;
        float* out = dst + 4 * static_cast<std::size_t>(y) * dw;
        const int pairs = w / 2;
        // Whole 2x2 blocks: a straight loop over floats the compiler vectorises.
        for (int x = 0; x < pairs; ++x) {
            for (int c = 0; c < 4; ++c) {
                const int i = 8 * x + c;
                out[4 * x + c] = 0.25f * (r0[i] + r0[i + 4]) + k1 * (r1[i] + r1[i + 4]);
            }
        }
        if (pairs < dw) {
            // Odd width: the last column's partner beyond the image counts zero.
            for (int c = 0; c < 4; ++c) {
                const int i = 8 * pairs + c;
                out[4 * pairs + c] = 0.25f * r0[i] + k1 * r1[i];
            }
        }
    });
}

// The homography to level-1 coordinates X' = (X - 1/2) / 2 of downsample2's output.
Homography halved(const Homography& g) {
    Homography h = g;
    for (int c = 0; c < 3; ++c) {
        h.m[0][c] = 0.5 * g.m[0][c] - 0.25 * g.m[2][c];
        h.m[1][c] = 0.5 * g.m[1][c] - 0.25 * g.m[2][c];
    }
    return h;
}

// The pyramid levels of the calling thread, kept across frames (grown, never shrunk), so a
// frame allocates nothing once the sizes have been seen.
struct Pyramid {
    std::vector<float> level[2];
};

Pyramid& thread_pyramid() {
    thread_local Pyramid p;
    return p;
}

// The bilinear tap of bilinear() at a point whose four neighbours all exist (interior()),
// with no bounds checks: the same arithmetic, so the same floats.
inline bool interior(int w, int h, float x, float y) {
    if (!(x >= 0.0f && y >= 0.0f)) return false;
    const int x0 = static_cast<int>(x + 1.0f) - 1, y0 = static_cast<int>(y + 1.0f) - 1;
    return x0 >= 0 && y0 >= 0 && x0 + 1 < w && y0 + 1 < h;
}
inline Rgba bilinear_interior(const float* src, int w, float x, float y) {
    const int x0 = static_cast<int>(x + 1.0f) - 1, y0 = static_cast<int>(y + 1.0f) - 1;
    const float fx = x - static_cast<float>(x0), fy = y - static_cast<float>(y0);
    const float* p = src + 4 * (static_cast<std::size_t>(y0) * w + x0);
    const float* q = p + 4 * static_cast<std::size_t>(w);
    return ((1 - fx) * (1 - fy)) * load(p) + (fx * (1 - fy)) * load(p + 4) +
           ((1 - fx) * fy) * load(q) + (fx * fy) * load(q + 4);
}

// Per source row pair (y, y + 1): the first and last column holding a non-zero pixel in either
// row (first > last when both are empty), so a tap whose four neighbours all lie outside is
// zero without loading them (the intermediate image is mostly empty around the volume).
struct RowExtents {
    std::vector<int> first, last;  // src_h entries (the last row pairs with nothing)
};

#if defined(SHEARCAST_AVX2_DISPATCH)
// Whether the eight pixels (128 bytes) at p are all zero (all bits).
SHEARCAST_AVX2 inline bool zero8(const float* p) {
    const __m256i* v = reinterpret_cast<const __m256i*>(p);
    const __m256i a = _mm256_or_si256(_mm256_loadu_si256(v), _mm256_loadu_si256(v + 1));
    const __m256i b = _mm256_or_si256(_mm256_loadu_si256(v + 2), _mm256_loadu_si256(v + 3));
    const __m256i any = _mm256_or_si256(a, b);
    return _mm256_testz_si256(any, any) != 0;
}

// row_extents()' scans eight pixels at a time: `lo` past the all-zero blocks of `row` from
// the left (within w), `hi` back past those ending at it (staying above lo).
SHEARCAST_AVX2 int skip_zero_left8(const float* row, int w, int lo) {
    while (lo + 8 <= w && zero8(row + 4 * static_cast<std::size_t>(lo))) lo += 8;
    return lo;
}
SHEARCAST_AVX2 int skip_zero_right8(const float* row, int lo, int hi) {
    while (hi - 7 > lo && zero8(row + 4 * static_cast<std::size_t>(hi - 7))) hi -= 8;
    return hi;
}
#endif

void row_extents(const float* src, int w, int h, RowExtents& e) {
    e.first.resize(static_cast<std::size_t>(h));
    e.last.resize(static_cast<std::size_t>(h));
    // Any bit set (a -0.0 counts as non-zero: only a conservative answer is needed).
    auto nonzero = [&](int x, int y) {
        std::uint64_t b[2];
        std::memcpy(b, src + 4 * (static_cast<std::size_t>(y) * w + x), sizeof b);
        return (b[0] | b[1]) != 0;
    };
    // Four pixels (64 bytes) at a time across the empty ends, then pixel by pixel; with AVX2
    // eight (128 bytes) first. Each end stops at the same column whatever the steps.
    auto zero4 = [&](int x, int y) {
        std::uint64_t b[8];
        std::memcpy(b, src + 4 * (static_cast<std::size_t>(y) * w + x), sizeof b);
        return ((b[0] | b[1]) | (b[2] | b[3]) | (b[4] | b[5]) | (b[6] | b[7])) == 0;
    };
#if defined(SHEARCAST_AVX2_DISPATCH)
    const bool wide = cpu_has_avx2();
#endif
    for (int y = 0; y < h; ++y) {
        int lo = 0, hi = w - 1;
#if defined(SHEARCAST_AVX2_DISPATCH)
        const float* row = src + 4 * static_cast<std::size_t>(y) * w;
        if (wide) lo = skip_zero_left8(row, w, lo);
#endif
        while (lo + 4 <= w && zero4(lo, y)) lo += 4;
        while (lo < w && !nonzero(lo, y)) ++lo;
#if defined(SHEARCAST_AVX2_DISPATCH)
        if (wide) hi = skip_zero_right8(row, lo, hi);
#endif
        while (hi - 3 > lo && zero4(hi - 3, y)) hi -= 4;
        while (hi > lo && !nonzero(hi, y)) --hi;
        e.first[static_cast<std::size_t>(y)] = lo;
        e.last[static_cast<std::size_t>(y)] = lo < w ? hi : -1;
    }
    for (int y = 0; y + 1 < h; ++y) {
        const std::size_t i = static_cast<std::size_t>(y);
        e.first[i] = std::min(e.first[i], e.first[i + 1]);
        e.last[i] = std::max(e.last[i], e.last[i + 1]);
    }
}

// The real interval [lo, hi] (within [0, dst_w]) of pixels px whose tap (x0 + px gx,
// y0 + px gy) lies, along both axes, between `lower` and the axis' upper bound (ux, uy;
// excluded), `lower` itself included when `closed_lower`. A step of 0 along an axis leaves
// the start alone to decide (hi = lo when it is outside).
inline void tap_interval(double x0, double gx, double y0, double gy, double lower, double ux,
                         double uy, bool closed_lower, int dst_w, double& lo, double& hi) {
    lo = 0.0;
    hi = dst_w;
    const double bounds[2][3] = {{x0, gx, ux}, {y0, gy, uy}};
    for (const auto& bd : bounds) {
        if (bd[1] == 0.0) {
            const bool above = closed_lower ? bd[0] >= lower : bd[0] > lower;
            if (!(above && bd[0] < bd[2])) hi = lo;
        } else {
            const double t0 = (lower - bd[0]) / bd[1], t1 = (bd[2] - bd[0]) / bd[1];
            lo = std::max(lo, std::min(t0, t1));
            hi = std::min(hi, std::max(t0, t1));
        }
    }
}

// The taps of one affine tap row: pixel px's tap is (x0 + px gx, y0 + px gy), each rounded
// to float.
struct TapLine {
    double x0, gx, y0, gy;
};

// The interior pixels [pa, pb) of affine_taps (every tap's four neighbours exist): the tap
// of bilinear_interior(), or 0 without loading the neighbours where the row extents say all
// four are zero. `First`: written; otherwise added (an empty tap leaves the pixel alone).
template <bool First>
inline void interior_taps_scalar(const float* src, int src_w, const TapLine& t, Rgba* out,
                                 int pa, int pb, const RowExtents& ext) {
    for (int px = pa; px < pb; ++px) {
        const float x = static_cast<float>(t.x0 + px * t.gx), y = static_cast<float>(t.y0 + px * t.gy);
        const int x0 = static_cast<int>(x + 1.0f) - 1, y0 = static_cast<int>(y + 1.0f) - 1;
        const std::size_t r = static_cast<std::size_t>(y0);
        // All four neighbours zero: the tap is 0 (= 0 * 4 neighbours, as computed).
        const bool empty = x0 + 1 < ext.first[r] || x0 > ext.last[r];
        if (First) {
            out[px] = empty ? Rgba{} : bilinear_interior(src, src_w, x, y);
        } else if (!empty) {
            out[px] += bilinear_interior(src, src_w, x, y);
        }
    }
}

#if defined(SHEARCAST_AVX2_DISPATCH)
// o + p g for the pixel indices p of lanes 0-3 (`lo`) and 4-7 (`hi`), in double, each rounded
// to float.
SHEARCAST_AVX2 inline __m256 tap_coord8(__m256d o, __m256d g, __m256d lo, __m256d hi) {
    const __m128 a = _mm256_cvtpd_ps(_mm256_add_pd(o, _mm256_mul_pd(lo, g)));
    const __m128 b = _mm256_cvtpd_ps(_mm256_add_pd(o, _mm256_mul_pd(hi, g)));
    return _mm256_insertf128_ps(_mm256_castps128_ps256(a), b, 1);
}

// Pixels p[0] (low half) and p[1] (high half) of a pair.
SHEARCAST_AVX2 inline __m256 load_pair(const float* a, const float* b) {
    return _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(a)), _mm_loadu_ps(b), 1);
}

// interior_taps_scalar() eight pixels at a time: the taps' positions, their neighbours'
// indices and the extents test as 8-lane vectors (the same double and float operations per
// lane: x0 + px gx in double, rounded to float, + 1, truncated, - 1), a block whose eight
// taps are all empty costing no more; the weights (1 - fx)(1 - fy), fx(1 - fy), (1 - fx)fy,
// fx fy as 8-lane vectors; then two pixels at a time (one per 128-bit half), their four
// neighbours' loads, products and sums in bilinear_interior()'s order, an empty pixel of a
// pair written 0 (`First`) or left alone. Pixel offsets are 32-bit (the caller checks the
// source's size). The last pb - pa mod 8 pixels take the scalar loop.
template <bool First>
SHEARCAST_AVX2 void interior_taps_avx2(const float* src, int src_w, const TapLine& t, Rgba* out,
                                       int pa, int pb, const RowExtents& ext) {
    const int* first = ext.first.data();
    const int* last = ext.last.data();
    const std::size_t stride = 4 * static_cast<std::size_t>(src_w);
    const __m256d x0 = _mm256_set1_pd(t.x0), gx = _mm256_set1_pd(t.gx);
    const __m256d y0 = _mm256_set1_pd(t.y0), gy = _mm256_set1_pd(t.gy);
    const __m256d eight = _mm256_set1_pd(8.0);
    const __m256 one = _mm256_set1_ps(1.0f);
    const __m256i ione = _mm256_set1_epi32(1), two = _mm256_set1_epi32(2);
    const __m256i width = _mm256_set1_epi32(src_w);
    // Pixel indices as doubles (exact), lanes 0-3 and 4-7.
    __m256d plo = _mm256_add_pd(_mm256_set1_pd(pa), _mm256_setr_pd(0.0, 1.0, 2.0, 3.0));
    __m256d phi = _mm256_add_pd(_mm256_set1_pd(pa), _mm256_setr_pd(4.0, 5.0, 6.0, 7.0));
    int px = pa;
    for (; pb - px >= 8; px += 8, plo = _mm256_add_pd(plo, eight), phi = _mm256_add_pd(phi, eight)) {
        const __m256 x = tap_coord8(x0, gx, plo, phi), y = tap_coord8(y0, gy, plo, phi);
        const __m256i xi = _mm256_sub_epi32(_mm256_cvttps_epi32(_mm256_add_ps(x, one)), ione);
        const __m256i yi = _mm256_sub_epi32(_mm256_cvttps_epi32(_mm256_add_ps(y, one)), ione);
        const __m256i lo = _mm256_i32gather_epi32(first, yi, 4);
        const __m256i hi = _mm256_i32gather_epi32(last, yi, 4);
        const __m256i empty = _mm256_or_si256(_mm256_cmpgt_epi32(lo, _mm256_add_epi32(xi, ione)),
                                              _mm256_cmpgt_epi32(xi, hi));
        const unsigned live = ~static_cast<unsigned>(_mm256_movemask_ps(_mm256_castsi256_ps(empty))) & 0xffu;
        float* o = reinterpret_cast<float*>(out + px);
        if (live == 0) {
            if (First) {
                for (int k = 0; k < 4; ++k) _mm256_storeu_ps(o + 8 * k, _mm256_setzero_ps());
            }
            continue;
        }
        const __m256 fx = _mm256_sub_ps(x, _mm256_cvtepi32_ps(xi));
        const __m256 fy = _mm256_sub_ps(y, _mm256_cvtepi32_ps(yi));
        const __m256 gx1 = _mm256_sub_ps(one, fx), gy1 = _mm256_sub_ps(one, fy);
        const __m256 w00 = _mm256_mul_ps(gx1, gy1), w10 = _mm256_mul_ps(fx, gy1);
        const __m256 w01 = _mm256_mul_ps(gx1, fy), w11 = _mm256_mul_ps(fx, fy);
        const __m256i full = _mm256_xor_si256(empty, _mm256_set1_epi32(-1));  // live lanes
        alignas(32) int at[8];  // y0 w + x0 per lane
        _mm256_store_si256(reinterpret_cast<__m256i*>(at), _mm256_add_epi32(_mm256_mullo_epi32(yi, width), xi));
        // Lane k of the block to the pair's low half, lane k + 1 to its high half.
        __m256i sel = _mm256_setr_epi32(0, 0, 0, 0, 1, 1, 1, 1);
        for (int k = 0; k < 8; k += 2, sel = _mm256_add_epi32(sel, two)) {
            float* d = o + 4 * k;
            if (((live >> k) & 3u) == 0) {
                if (First) _mm256_storeu_ps(d, _mm256_setzero_ps());
                continue;
            }
            const float* p0 = src + 4 * static_cast<std::size_t>(at[k]);
            const float* p1 = src + 4 * static_cast<std::size_t>(at[k + 1]);
            const __m256 s = _mm256_add_ps(
                _mm256_add_ps(
                    _mm256_add_ps(
                        _mm256_mul_ps(_mm256_permutevar8x32_ps(w00, sel), load_pair(p0, p1)),
                        _mm256_mul_ps(_mm256_permutevar8x32_ps(w10, sel), load_pair(p0 + 4, p1 + 4))),
                    _mm256_mul_ps(_mm256_permutevar8x32_ps(w01, sel),
                                  load_pair(p0 + stride, p1 + stride))),
                _mm256_mul_ps(_mm256_permutevar8x32_ps(w11, sel),
                              load_pair(p0 + stride + 4, p1 + stride + 4)));
            // The pair's live halves: an empty pixel's sum (its neighbours are 0) is dropped.
            const __m256 keep = _mm256_castsi256_ps(_mm256_permutevar8x32_epi32(full, sel));
            if (First) {
                _mm256_storeu_ps(d, _mm256_and_ps(s, keep));
            } else {
                const __m256 old = _mm256_loadu_ps(d);
                _mm256_storeu_ps(d, _mm256_blendv_ps(old, _mm256_add_ps(old, s), keep));
            }
        }
    }
    interior_taps_scalar<First>(src, src_w, t, out, px, pb, ext);
}
#endif

// interior_taps_avx2() where the CPU has AVX2, else interior_taps_scalar().
template <bool First>
inline void interior_taps(const float* src, int src_w, int src_h, const TapLine& t, Rgba* out,
                          int pa, int pb, const RowExtents& ext) {
#if defined(SHEARCAST_AVX2_DISPATCH)
    // (Its pixel offsets y w + x are 32-bit.)
    if (cpu_has_avx2() && static_cast<long long>(src_w) * src_h <= INT32_MAX) {
        interior_taps_avx2<First>(src, src_w, t, out, pa, pb, ext);
        return;
    }
#else
    (void)src_h;
#endif
    interior_taps_scalar<First>(src, src_w, t, out, pa, pb, ext);
}

// One tap per pixel of an affine map at offset (ox, oy) from the pixel centres of row py
// (warp_row's tap positions): pixels whose tap has all four neighbours take
// bilinear_interior() with no checks; the few at the volume's outline go through bilinear().
// `first`: the row's first tap, written, so the row need not be cleared; otherwise added, as
// bilinear() does. The span [p0, p1) of pixels this tap may make non-zero is added to the
// span [lo, hi) of the row written so far (lo >= hi: none). `whole`: the first tap writes the
// whole row (zero outside its span); otherwise only the span is written, and a later tap first
// zeroes the pixels it adds to the written span (those no earlier tap reached), so the pixels
// of [lo, hi) hold the same sums either way and those beyond it are not written.
void affine_taps(const float* src, int src_w, int src_h, const Homography& g, double ox,
                 double oy, Rgba* out, int dst_w, bool first, bool whole, const RowExtents& ext,
                 int& lo, int& hi) {
    const double gx = g.m[0][0], gy = g.m[1][0];
    const double x0 = g.m[0][0] * ox + g.m[0][1] * oy + g.m[0][2];
    const double y0 = g.m[1][0] * ox + g.m[1][1] * oy + g.m[1][2];
    auto tap_x = [&](int px) { return static_cast<float>(x0 + px * gx); };
    auto tap_y = [&](int px) { return static_cast<float>(y0 + px * gy); };
    // The interior is an interval of px (the tap moves monotonically along the row): a
    // guess from the exact map, shrunk until both ends pass the float test that bilinear()
    // applies (pixels the guess leaves out still get the checked tap).
    double ilo, ihi;
    tap_interval(x0, gx, y0, gy, 0.0, src_w - 1.0, src_h - 1.0, true, dst_w, ilo, ihi);
    int pa = 0, pb = 0;
    if (ihi > ilo) {
        pa = std::max(0, std::min(dst_w, static_cast<int>(std::ceil(ilo))));
        pb = std::max(pa, std::min(dst_w, static_cast<int>(std::floor(ihi)) + 1));
        while (pa < pb && !interior(src_w, src_h, tap_x(pa), tap_y(pa))) ++pa;
        while (pb > pa && !interior(src_w, src_h, tap_x(pb - 1), tap_y(pb - 1))) --pb;
    }
    // Outside the conservative range of warp_row (taps within (-1, w) x (-1, h)) a pixel is
    // zero without a test.
    double clo, chi;
    tap_interval(x0, gx, y0, gy, -1.0, src_w, src_h, false, dst_w, clo, chi);
    clo = std::min(clo, static_cast<double>(dst_w));
    chi = std::max(chi, -1.0);
    int p0 = std::min(pa, std::max(0, static_cast<int>(std::floor(clo))));
    int p1 = std::max(pb, std::min(dst_w, static_cast<int>(std::ceil(chi)) + 1));
    if (pa == pb) {  // no interior: the whole conservative range is checked
        p0 = std::max(0, static_cast<int>(std::floor(clo)));
        p1 = std::max(p0, std::min(dst_w, static_cast<int>(std::ceil(chi)) + 1));
        pa = pb = p1;
    }
    const TapLine t{x0, gx, y0, gy};
    if (first) {
        auto checked = [&](int px) {
            Rgba v{};
            bilinear(src, src_w, src_h, tap_x(px), tap_y(px), v);
            out[px] = v;
        };
        if (whole) std::fill(out, out + p0, Rgba{});
        for (int px = p0; px < pa; ++px) checked(px);
        interior_taps<true>(src, src_w, src_h, t, out, pa, pb, ext);
        for (int px = pb; px < p1; ++px) checked(px);
        if (whole) std::fill(out + p1, out + dst_w, Rgba{});
    } else {
        if (!whole && p0 < p1) {
            if (lo >= hi) {
                std::fill(out + p0, out + p1, Rgba{});
            } else {
                std::fill(out + std::min(p0, lo), out + lo, Rgba{});
                std::fill(out + hi, out + std::max(p1, hi), Rgba{});
            }
        }
        for (int px = p0; px < pa; ++px) bilinear(src, src_w, src_h, tap_x(px), tap_y(px), out[px]);
        interior_taps<false>(src, src_w, src_h, t, out, pa, pb, ext);
        for (int px = pb; px < p1; ++px) bilinear(src, src_w, src_h, tap_x(px), tap_y(px), out[px]);
    }
    if (p0 < p1) {
        lo = std::min(lo, p0);
        hi = std::max(hi, p1);
    }
}

// Resample one output row, `ty` tap rows x `tx` taps per pixel, into `out` (projective maps:
// zeroed first when several taps are averaged). Affine maps step the source point by a
// constant per pixel (no division); projective maps step the homogeneous numerators and
// divide once. Returns the span [lo, hi) outside which the row is zero; with `whole` false
// (affine maps) only that span of `out` is written.
std::pair<int, int> warp_row(const float* src, int src_w, int src_h, const Homography& g,
                             bool affine, int py, int tx, int ty, Rgba* out, int dst_w,
                             const RowExtents& ext, bool whole = true) {
    if (affine) {
        // The union of the taps' spans bounds the row (with `whole` false, only it is
        // written).
        int lo = dst_w, hi = 0;
        for (int sy = 0; sy < ty; ++sy) {
            const double oy = py + (sy + 0.5) / ty - 0.5;
            for (int sx = 0; sx < tx; ++sx) {
                affine_taps(src, src_w, src_h, g, (sx + 0.5) / tx - 0.5, oy, out, dst_w,
                            sx == 0 && sy == 0, whole, ext, lo, hi);
            }
        }
        if (tx * ty > 1) {
            const float norm = 1.0f / static_cast<float>(tx * ty);
            for (int n = whole ? 0 : lo; n < (whole ? dst_w : hi); ++n) out[n] *= norm;
        }
        return lo < hi ? std::make_pair(lo, hi) : std::make_pair(0, 0);
    }
    std::fill(out, out + dst_w, Rgba{});
    const double gx = g.m[0][0], gy = g.m[1][0], gh = g.m[2][0];
    // Taps at the centres of a tx x ty grid over the pixel [px - .5, px + .5]^2.
    for (int sy = 0; sy < ty; ++sy) {
        const double oy = py + (sy + 0.5) / ty - 0.5;
        for (int sx = 0; sx < tx; ++sx) {
            const double ox = (sx + 0.5) / tx - 0.5;
            const double x0 = g.m[0][0] * ox + g.m[0][1] * oy + g.m[0][2];
            const double y0 = g.m[1][0] * ox + g.m[1][1] * oy + g.m[1][2];
            if (affine) {
                // Only the pixels whose tap falls within (-1, w) x (-1, h) can be non-zero
                // (a conservative range: bilinear() checks the exact grid).
                double lo, hi;
                tap_interval(x0, gx, y0, gy, -1.0, src_w, src_h, false, dst_w, lo, hi);
                const int p0 = std::max(0, static_cast<int>(std::floor(lo)));
                const int p1 = std::min(dst_w, static_cast<int>(std::ceil(hi)) + 1);
                for (int px = p0; px < p1; ++px) {
                    bilinear(src, src_w, src_h, static_cast<float>(x0 + px * gx),
                             static_cast<float>(y0 + px * gy), out[px]);
                }
            } else {
                const double h0 = g.m[2][0] * ox + g.m[2][1] * oy + g.m[2][2];
                for (int px = 0; px < dst_w; ++px) {
                    const double h = h0 + px * gh;
                    if (!(h > 0.0)) continue;  // at or behind the horizon
                    const double inv = 1.0 / h;
                    bilinear(src, src_w, src_h, static_cast<float>((x0 + px * gx) * inv),
                             static_cast<float>((y0 + px * gy) * inv), out[px]);
                }
            }
        }
    }
    if (tx * ty > 1) {
        const float norm = 1.0f / static_cast<float>(tx * ty);
        for (int n = 0; n < dst_w; ++n) out[n] *= norm;
    }
    return {0, dst_w};
}

}  // namespace

void warp_taps(const Homography& g, int width, int height, int max_taps, int& taps_x,
               int& taps_y) {
    double lx, ly;
    footprint(g, width, height, lx, ly);
    taps_x = taps_for(lx, max_taps);
    taps_y = taps_for(ly, max_taps);
}

namespace {

// What every output row of one warp reads: the source level (the image or a pyramid level),
// its homography, the taps per pixel and the row extents (affine maps).
struct WarpPlan {
    const float* level;
    int lw, lh;
    Homography lg;
    int tx = 1, ty = 1;
    bool affine;
    const RowExtents* ext;
};

WarpPlan plan_warp(const float* src, int src_w, int src_h, const Homography& g, int dst_w,
                   int dst_h, bool prefilter, int threads) {
    // Minification: halve the source with a 2x2 box filter while an output pixel's footprint
    // spans at least kPyramidFootprint source pixels along both output axes, so the area
    // sampling below needs at most 3 x 3 taps instead of up to 8 x 8 (a mip-map level for
    // the whole frame, Williams 1983; the box levels and the taps together still average
    // the footprint, so the output does not alias).
    WarpPlan w{src, src_w, src_h, g, 1, 1, false, nullptr};
    if (prefilter) {
        double lx, ly;
        footprint(w.lg, dst_w, dst_h, lx, ly);
        Pyramid& pyr = thread_pyramid();
        // Only for affine maps, whose footprint is the same everywhere: a perspective
        // footprint varies over the image, and a level chosen for its largest would blur the
        // rest (those keep the taps at full resolution).
        const bool uniform = g.m[2][0] == 0.0 && g.m[2][1] == 0.0 && g.m[2][2] == 1.0;
        for (int n = 0; uniform && lx >= kPyramidFootprint && ly >= kPyramidFootprint && w.lw >= 2 &&
                        w.lh >= 2;
             ++n) {
            const int dw = (w.lw + 1) / 2, dh = (w.lh + 1) / 2;
            std::vector<float>& buf = pyr.level[n & 1];
            const std::size_t need = 4 * static_cast<std::size_t>(dw) * dh;
            if (buf.size() < need) buf.resize(need);
            downsample2(w.level, w.lw, w.lh, buf.data(), dw, dh, threads);
            w.level = buf.data();
            w.lw = dw;
            w.lh = dh;
            w.lg = halved(w.lg);
            footprint(w.lg, dst_w, dst_h, lx, ly);
        }
        w.tx = taps_for(lx, 8);
        w.ty = taps_for(ly, 8);
    }
    w.affine = w.lg.m[2][0] == 0.0 && w.lg.m[2][1] == 0.0 && w.lg.m[2][2] == 1.0;
    // The calling thread's extents buffer (grown, never shrunk), read by the workers.
    thread_local RowExtents mine;
    if (w.affine) row_extents(w.level, w.lw, w.lh, mine);
    w.ext = &mine;
    return w;
}

}  // namespace

// Output rows per item of the warps (neighbouring rows read neighbouring source rows: a
// worker keeps reading lines it has already fetched, rather than rows both cores wrote).
constexpr int kWarpRows = 8;

// row(py) for every output row py in [0, rows), kWarpRows consecutive rows per item.
template <typename Row>
void for_each_row(int rows, int threads, Row&& row) {
    parallel_for((rows + kWarpRows - 1) / kWarpRows, threads, [&](long chunk, int) {
        const int y1 = std::min<int>(rows, static_cast<int>(chunk + 1) * kWarpRows);
        for (int py = static_cast<int>(chunk) * kWarpRows; py < y1; ++py) row(py);
    });
}

void warp_image(const float* src, int src_w, int src_h, const Homography& g, float* dst,
                int dst_w, int dst_h, bool prefilter, int threads) {
    const WarpPlan w = plan_warp(src, src_w, src_h, g, dst_w, dst_h, prefilter, threads);
    for_each_row(dst_h, threads, [&](int py) {
        Rgba* out = reinterpret_cast<Rgba*>(dst + 4 * static_cast<std::size_t>(py) * dst_w);
        warp_row(w.level, w.lw, w.lh, w.lg, w.affine, py, w.tx, w.ty, out, dst_w, *w.ext);
    });
}

void warp_image_rgba8(const float* src, int src_w, int src_h, const Homography& g,
                      const Compositor& compositor, std::uint8_t* dst, int dst_w, int dst_h,
                      bool prefilter, int threads) {
    const WarpPlan w = plan_warp(src, src_w, src_h, g, dst_w, dst_h, prefilter, threads);
    for_each_row(dst_h, threads, [&](int py) {
        // The worker's float row (grown, never shrunk): the warp's floats for this row, each
        // composed as compose_rgba8 would compose it from the float image.
        thread_local std::vector<Rgba> scratch;
        if (scratch.size() < static_cast<std::size_t>(dst_w)) scratch.resize(static_cast<std::size_t>(dst_w));
        Rgba* out = scratch.data();
        const std::pair<int, int> span =
            warp_row(w.level, w.lw, w.lh, w.lg, w.affine, py, w.tx, w.ty, out, dst_w, *w.ext, false);
        // Outside the span the floats are zero: the background word, written directly.
        std::uint8_t* line = dst + 4 * static_cast<std::size_t>(py) * dst_w;
        const auto lo = static_cast<std::size_t>(span.first), hi = static_cast<std::size_t>(span.second);
        compositor.fill(lo, line);
        compositor.compose(reinterpret_cast<const float*>(out + lo), hi - lo, line + 4 * lo);
        compositor.fill(static_cast<std::size_t>(dst_w) - hi, line + 4 * hi);
    });
}

}  // namespace shearcast
