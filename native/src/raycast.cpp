// SPDX-License-Identifier: BSD-3-Clause
// The ray caster: see raycast.hpp for the frames, the sample lattice and the modes.
#include "shearcast/raycast.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>

#include "shearcast/compose.hpp"
#include "shearcast/error.hpp"
#include "shearcast/parallel.hpp"
#include "shearcast/shading.hpp"
#include "shearcast/stats.hpp"

#if defined(__SSE2__)
#include <emmintrin.h>
#endif
// Shaded samples interpolate with AVX2, and composite, MIP and MinIP frames march packets of
// 8 rays (AVX2) or 16 (AVX-512) where the CPU has them, chosen at run time once per frame
// (simd.hpp; the packets are built with GCC only: SHEARCAST_PACKET_DISPATCH).
#include "shearcast/simd.hpp"

namespace shearcast {

namespace {

// Skipped samples stay this far (voxels) inside a block's safe region, which absorbs the
// rounding of float sample positions (~1e-4 voxels for volumes of a few thousand voxels).
constexpr float kSkipMargin = 1e-3f;
// Samples within this fraction of a step outside the ray interval are still taken, so a
// sample lying exactly on a face of the volume is never lost to rounding; the sampler clamps.
constexpr double kLatticeSlack = 1e-6;
// Prefetch the cell this many samples ahead: marching is bound by memory latency (a frame's
// samples touch fresh cache lines), and the positions of the next samples are known. The
// march keeps the cells in between in a ring, so each cell is computed once; a run that
// follows a skip requests its first kPrefetch cells at once, so their misses overlap.
constexpr int kPrefetch = 8;
static_assert((kPrefetch & (kPrefetch - 1)) == 0, "march() keeps the cells in a power-of-two ring");

// A trilinear interpolation cell: the index of its lowest corner and the fractions.
struct Cell {
    std::ptrdiff_t base;
    float f[4];  // along x, y, z; f[3] (0) pads the sampler's 4-wide store
};

// One ray on its sample lattice: sample m sits at o + m * d (index space), m in [0, n).
struct Ray {
    float o[4];  // o[3] = d[3] = 0: the sampler reads the position as one 4-wide vector
    float d[4];
    float inv_d[3];  // 1 / d per axis (infinite along an axis the ray does not move on)
    int n = 0;
    int first = 0;  // the march starts at sample `first`: the ones before cannot be visible
    // The lattice index of sample 0: sample m is the lattice point t = (lattice + m) * step
    // of the frame's common lattice (parallel: t from the eye plane; perspective: from the eye).
    double lattice = 0.0;
};

// What a march reads per sample besides the volume: nothing (the values alone), the 8-byte
// (q, gx, gy, gz) records or the 4-byte packed gradient records (gradient.hpp; shaded frames
// without gradient opacity of volumes whose values fit 12 bits).
enum class Records { none, gradients, packed };

// The per-sample helpers must inline into the march (GCC otherwise keeps some out of line).
#if defined(__GNUC__)
#define SHEARCAST_HOT inline __attribute__((always_inline))
#else
#define SHEARCAST_HOT inline
#endif

SHEARCAST_HOT float lerp(float a, float b, float t) { return a + t * (b - a); }

#if defined(SHEARCAST_AVX2_DISPATCH)
// The AVX2 helpers of Sampler::value_gradient_avx2 (lerp as lerp() above, 8 lanes; no FMA).
SHEARCAST_AVX2 SHEARCAST_HOT __m256 lerp8(__m256 a, __m256 b, __m256 t) {
    return _mm256_add_ps(a, _mm256_mul_ps(t, _mm256_sub_ps(b, a)));
}

// The records of a corner pair along x, (x0 | x1), as floats: lane 0 of each record holds the
// value's uint16 bits, zero-extended; the gradient lanes are sign-extended.
SHEARCAST_AVX2 SHEARCAST_HOT __m256 corner_pair8(const std::int16_t* at) {
    const __m256i low16 = _mm256_setr_epi32(0xFFFF, -1, -1, -1, 0xFFFF, -1, -1, -1);
    const __m256i v = _mm256_cvtepi16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(at)));
    return _mm256_cvtepi32_ps(_mm256_and_si256(v, low16));
}

// Interpolate the halves of two vectors (a_lo | b_lo) to (a_hi | b_hi) by t.
SHEARCAST_AVX2 SHEARCAST_HOT __m256 lerp_halves8(__m256 a, __m256 b, __m256 t) {
    return lerp8(_mm256_permute2f128_ps(a, b, 0x20), _mm256_permute2f128_ps(a, b, 0x31), t);
}
#endif

// The volume box along an axis of n voxels, index space: [0, n - 1] between the voxel
// centres, and [-0.5, 0.5] for n = 1, so that a single slice is a slab one voxel thick.
constexpr double volume_box_lo(int n) { return n > 1 ? 0.0 : -0.5; }
constexpr double volume_box_hi(int n) { return n > 1 ? n - 1.0 : 0.5; }

// Trilinear sampling of the uint16 volume, and of the (q, gx, gy, gz) records of the
// gradient field with values (gradient.hpp) where a sample needs both. Base indices
// are clamped to [0, n - 2] so a position rounded just past the last voxel centre stays in
// bounds; along a one-voxel axis the neighbour offset is 0, so the fraction (in [-0.5, 0.5]
// there) weighs a voxel against itself and the slab is uniform through its thickness.
struct Sampler {
    const std::uint16_t* q = nullptr;
    int hx = 0, hy = 0, hz = 0;
    std::ptrdiff_t sy = 0, sz = 0;
    std::ptrdiff_t ox = 0, oy = 0, oz = 0;
    float top[4] = {0.0f, 0.0f, 0.0f, 0.0f};  // (hx, hy, hz, 0)

    explicit Sampler(const VolumeGrid& g)
        : q(g.data),
          hx(std::max(g.nx - 2, 0)),
          hy(std::max(g.ny - 2, 0)),
          hz(std::max(g.nz - 2, 0)),
          sy(static_cast<std::ptrdiff_t>(g.stride_y())),
          sz(static_cast<std::ptrdiff_t>(g.stride_z())),
          ox(g.nx > 1 ? 1 : 0),
          oy(g.ny > 1 ? sy : 0),
          oz(g.nz > 1 ? sz : 0),
          top{static_cast<float>(hx), static_cast<float>(hy), static_cast<float>(hz), 0.0f} {}
    Sampler() = default;

#if defined(__SSE2__)
    // The cell of position p = (x, y, z, 0), all three axes in one vector. Clamping the
    // position to [0, n - 2] before truncating gives the scalar form's clamped truncation
    // (positions are far inside the int range), so both give the same cell.
    SHEARCAST_HOT Cell cell(__m128 p) const {
        const __m128 clamped = _mm_min_ps(_mm_max_ps(p, _mm_setzero_ps()), _mm_loadu_ps(top));
        const __m128i i = _mm_cvttps_epi32(clamped);
        Cell c;
        _mm_storeu_ps(c.f, _mm_sub_ps(p, _mm_cvtepi32_ps(i)));
        c.base = _mm_cvtsi128_si32(i) + _mm_cvtsi128_si32(_mm_shuffle_epi32(i, 0x55)) * sy +
                 _mm_cvtsi128_si32(_mm_shuffle_epi32(i, 0xAA)) * sz;
        return c;
    }
#endif

    SHEARCAST_HOT Cell cell(float x, float y, float z) const {
#if defined(__SSE2__)
        return cell(_mm_setr_ps(x, y, z, 0.0f));
#else
        const int i = std::min(std::max(static_cast<int>(x), 0), hx);
        const int j = std::min(std::max(static_cast<int>(y), 0), hy);
        const int k = std::min(std::max(static_cast<int>(z), 0), hz);
        return {i + j * sy + k * sz,
                {x - static_cast<float>(i), y - static_cast<float>(j), z - static_cast<float>(k),
                 0.0f}};
#endif
    }

    // The cell of sample s of ray r, at o + s * d.
    SHEARCAST_HOT Cell cell(const Ray& r, int s) const {
        const float t = static_cast<float>(s);
#if defined(__SSE2__)
        return cell(_mm_add_ps(_mm_loadu_ps(r.o), _mm_mul_ps(_mm_set1_ps(t), _mm_loadu_ps(r.d))));
#else
        return cell(r.o[0] + t * r.d[0], r.o[1] + t * r.d[1], r.o[2] + t * r.d[2]);
#endif
    }

    // Prefetch the cache lines a cell reads: the (value, gradient) records of vg, the packed
    // records of vp or the volume's values, as R says.
    template <Records R>
    SHEARCAST_HOT void prefetch(const Cell& c, const std::int16_t* vg,
                                const std::uint32_t* vp) const {
#if defined(__GNUC__)
        if constexpr (R == Records::gradients) {
            const std::int16_t* h = vg + 4 * c.base;
            __builtin_prefetch(h);
            __builtin_prefetch(h + 4 * oy);
            __builtin_prefetch(h + 4 * oz);
            __builtin_prefetch(h + 4 * (oz + oy));
        } else if constexpr (R == Records::packed) {
            const std::uint32_t* h = vp + c.base;
            __builtin_prefetch(h);
            __builtin_prefetch(h + oy);
            __builtin_prefetch(h + oz);
            __builtin_prefetch(h + oz + oy);
        } else {
            const std::uint16_t* p = q + c.base;
            __builtin_prefetch(p);
            __builtin_prefetch(p + oy);
            __builtin_prefetch(p + oz);
            __builtin_prefetch(p + oz + oy);
        }
#endif
        (void)c, (void)vg, (void)vp;
    }

    SHEARCAST_HOT float value(const Cell& c) const {
        const std::uint16_t* p = q + c.base;
#if defined(__SSE2__)
        if (ox != 0) {
            // The four corner pairs along x, each one 32-bit load (x0 low, x1 high), lerped
            // as one vector (c00, c10, c01, c11), then y and z: value()'s operations, lane by
            // lane, in the same order.
            auto pair = [](const std::uint16_t* at) {
                std::uint32_t v;
                std::memcpy(&v, at, sizeof v);
                return _mm_cvtsi32_si128(static_cast<int>(v));
            };
            const __m128i v = _mm_unpacklo_epi64(_mm_unpacklo_epi32(pair(p), pair(p + oy)),
                                                 _mm_unpacklo_epi32(pair(p + oz), pair(p + oz + oy)));
            const __m128 a = _mm_cvtepi32_ps(_mm_and_si128(v, _mm_set1_epi32(0xFFFF)));
            const __m128 b = _mm_cvtepi32_ps(_mm_srli_epi32(v, 16));
            const __m128 x = _mm_add_ps(a, _mm_mul_ps(_mm_set1_ps(c.f[0]), _mm_sub_ps(b, a)));
            // (c00, c01) against (c10, c11) along y.
            const __m128 y0 = _mm_shuffle_ps(x, x, _MM_SHUFFLE(2, 0, 2, 0));
            const __m128 y1 = _mm_shuffle_ps(x, x, _MM_SHUFFLE(3, 1, 3, 1));
            const __m128 y = _mm_add_ps(y0, _mm_mul_ps(_mm_set1_ps(c.f[1]), _mm_sub_ps(y1, y0)));
            const float lo = _mm_cvtss_f32(y);
            const float hi = _mm_cvtss_f32(_mm_shuffle_ps(y, y, _MM_SHUFFLE(1, 1, 1, 1)));
            return lerp(lo, hi, c.f[2]);
        }
#endif
        const float c00 = lerp(p[0], p[ox], c.f[0]);
        const float c10 = lerp(p[oy], p[oy + ox], c.f[0]);
        const float c01 = lerp(p[oz], p[oz + ox], c.f[0]);
        const float c11 = lerp(p[oz + oy], p[oz + oy + ox], c.f[0]);
        return lerp(lerp(c00, c10, c.f[1]), lerp(c01, c11, c.f[1]), c.f[2]);
    }

    // The interpolated value and gradient at once from the (q, gx, gy, gz) records vg:
    // out = (value, gradient in value units per mm), scale = (1, s, s, s) with the field's
    // scale s (a per-frame vector, so no sample builds it). The same
    // arithmetic, lane by lane, as value() and a scalar gradient: the four components of a
    // corner pair along x are one 16-byte load, interpolated as one 4-wide vector.
    SHEARCAST_HOT void value_gradient(const Cell& c, const std::int16_t* vg, const float scale[4],
                                      float out[4]) const {
        const std::int16_t* p = vg + 4 * c.base;
        const std::ptrdiff_t y = 4 * oy, z = 4 * oz;
#if defined(__SSE2__)
        if (ox != 0) {
            // Lane 0 holds the value's uint16 bits: zero-extended; lanes 1-3 sign-extended.
            const __m128i low16 = _mm_setr_epi32(0xFFFF, -1, -1, -1);
            const __m128 fx = _mm_set1_ps(c.f[0]);
            auto lerp4 = [](__m128 a, __m128 b, __m128 t) {
                return _mm_add_ps(a, _mm_mul_ps(t, _mm_sub_ps(b, a)));
            };
            auto pair = [&](const std::int16_t* at) {
                const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(at));
                const __m128i a = _mm_and_si128(_mm_srai_epi32(_mm_unpacklo_epi16(v, v), 16), low16);
                const __m128i b = _mm_and_si128(_mm_srai_epi32(_mm_unpackhi_epi16(v, v), 16), low16);
                return lerp4(_mm_cvtepi32_ps(a), _mm_cvtepi32_ps(b), fx);
            };
            const __m128 fy = _mm_set1_ps(c.f[1]);
            const __m128 lo = lerp4(pair(p), pair(p + y), fy);
            const __m128 hi = lerp4(pair(p + z), pair(p + z + y), fy);
            const __m128 r = lerp4(lo, hi, _mm_set1_ps(c.f[2]));
            _mm_storeu_ps(out, _mm_mul_ps(r, _mm_loadu_ps(scale)));
            return;
        }
#endif
        const std::ptrdiff_t x = 4 * ox;
        for (int r = 0; r < 4; ++r) {
            auto at = [&](std::ptrdiff_t o) {
                return r == 0 ? static_cast<float>(static_cast<std::uint16_t>(p[o]))
                              : static_cast<float>(p[o + r]);
            };
            const float c00 = lerp(at(0), at(x), c.f[0]);
            const float c10 = lerp(at(y), at(y + x), c.f[0]);
            const float c01 = lerp(at(z), at(z + x), c.f[0]);
            const float c11 = lerp(at(z + y), at(z + y + x), c.f[0]);
            const float v = lerp(lerp(c00, c10, c.f[1]), lerp(c01, c11, c.f[1]), c.f[2]);
            out[r] = r == 0 ? v : v * scale[r];
        }
    }

    // value_gradient() from the packed records vp (gradient.hpp): each corner decoded to
    // (q, gx, gy, gz) before the field's scale (decode_packed_gradient), then the same
    // interpolation and scaling, lane by lane as the packets' (march_composite).
    SHEARCAST_HOT void value_packed(const Cell& c, const std::uint32_t* vp, const float scale[4],
                                    float out[4]) const {
        const std::uint32_t* p = vp + c.base;
        auto corner = [](std::uint32_t w, float o[4]) {
            o[0] = static_cast<float>(w & 0xFFFu);
            decode_packed_gradient(w, o + 1);
        };
#if defined(__SSE2__)
        auto lerp4 = [](__m128 a, __m128 b, __m128 t) {
            return _mm_add_ps(a, _mm_mul_ps(t, _mm_sub_ps(b, a)));
        };
        auto load = [&](std::ptrdiff_t at) {
            alignas(16) float o[4];
            corner(p[at], o);
            return _mm_load_ps(o);
        };
        const __m128 fx = _mm_set1_ps(c.f[0]), fy = _mm_set1_ps(c.f[1]);
        auto pair = [&](std::ptrdiff_t at) { return lerp4(load(at), load(at + ox), fx); };
        const __m128 lo = lerp4(pair(0), pair(oy), fy);
        const __m128 hi = lerp4(pair(oz), pair(oz + oy), fy);
        const __m128 r = lerp4(lo, hi, _mm_set1_ps(c.f[2]));
        _mm_storeu_ps(out, _mm_mul_ps(r, _mm_loadu_ps(scale)));
#else
        float k[8][4];
        const std::ptrdiff_t at[8] = {0, ox, oy, oy + ox, oz, oz + ox, oz + oy, oz + oy + ox};
        for (int n = 0; n < 8; ++n) corner(p[at[n]], k[n]);
        for (int r = 0; r < 4; ++r) {
            const float c00 = lerp(k[0][r], k[1][r], c.f[0]);
            const float c10 = lerp(k[2][r], k[3][r], c.f[0]);
            const float c01 = lerp(k[4][r], k[5][r], c.f[0]);
            const float c11 = lerp(k[6][r], k[7][r], c.f[0]);
            const float v = lerp(lerp(c00, c10, c.f[1]), lerp(c01, c11, c.f[1]), c.f[2]);
            out[r] = v * scale[r];
        }
#endif
    }

#if defined(SHEARCAST_AVX2_DISPATCH)
    // value_gradient() with AVX2: the two corner pairs along x of each z slice are
    // interpolated as one 8-wide vector, y as one more, z 4-wide. Every lane computes the
    // float operations of value_gradient() in the same order, so results are bit-identical.
    // Not always_inline (default-target code cannot inline it): march_avx2 flattens it in.
    // Reads both x corners: for volumes more than one voxel wide only (wide_interpolation).
    SHEARCAST_AVX2 void value_gradient_avx2(const Cell& c, const std::int16_t* vg,
                                            const float scale[4], float out[4]) const {
        const std::int16_t* p = vg + 4 * c.base;
        const std::ptrdiff_t y = 4 * oy, z = 4 * oz;
        // Along x: (y0 | y1) of the slices z0 and z1; along y: (z0 | z1).
        const __m256 fx = _mm256_set1_ps(c.f[0]);
        const __m256 z0 = lerp_halves8(corner_pair8(p), corner_pair8(p + y), fx);
        const __m256 z1 = lerp_halves8(corner_pair8(p + z), corner_pair8(p + z + y), fx);
        const __m256 yz = lerp_halves8(z0, z1, _mm256_set1_ps(c.f[1]));
        const __m128 lo = _mm256_castps256_ps128(yz), hi = _mm256_extractf128_ps(yz, 1);
        const __m128 r = _mm_add_ps(lo, _mm_mul_ps(_mm_set1_ps(c.f[2]), _mm_sub_ps(hi, lo)));
        _mm_storeu_ps(out, _mm_mul_ps(r, _mm_loadu_ps(scale)));
    }
#endif
};

}  // namespace

// The transfer table corrected for one sample distance, and what the samples test before they
// interpolate it, kept across the frames of one step and one table (recomputing it took ~90 us
// a frame: a pow per entry).
struct RayCaster::Corrected {
    std::uint64_t generation = 0;  // table_generation_ it was made for
    double step = 0.0;
    TransferTable table;
    // Per segment e of `table` (entries e, e + 1): 0 when both alphas are 0, so that every
    // value in it is transparent; a transparent sample then skips the alpha interpolation,
    // which shortens the dependency chain of most samples.
    std::vector<std::uint8_t> segment_visible;
    // The first segment with a visible end, as a float (-infinity when it is segment 0,
    // +infinity when there is none): a sample whose scaled value lies below it is transparent,
    // told by one comparison (most transparent samples are air, below every visible entry).
    float transparent_below = 0.0f;
};

// Everything a frame's rays read, prepared once per frame.
struct RayCaster::Frame {
    // Geometry.
    Projection projection = Projection::parallel;
    int width = 0, height = 0;
    double pixel_size = 1.0, focal = 1.0, step = 1.0;
    Affine3 eye_to_index, index_to_eye;
    Mat3 eye_to_world;     // linear part: measures ray directions in patient mm
    Vec3 parallel_dir;     // index-space direction of every parallel ray, 1 mm per unit t
    // What setup_ray_in_box computes for every parallel ray alike: step * parallel_dir as
    // floats (Ray::d) and their reciprocals (Ray::inv_d).
    float parallel_step[3] = {0.0f, 0.0f, 0.0f}, parallel_inv_step[3] = {0.0f, 0.0f, 0.0f};
    double t_per_eye_z = 1.0;  // parallel: t of a point = its eye-space z times this
    double lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};  // crop box ∩ volume box, index space
    bool empty = false;                            // the crop box is empty
    std::vector<ClipPlane> planes;

    // Sampling and classification.
    Sampler sampler;
    // The per-voxel records of shaded or gradient-opacity frames (one of the two).
    const std::int16_t* vg = nullptr;   // (q, gx, gy, gz)
    const std::uint32_t* vp = nullptr;  // packed gradient records (gradient.hpp)
    float gradient_scale[4] = {1.0f, 0.0f, 0.0f, 0.0f};  // (1, s, s, s): see value_gradient()
    // The table corrected for the step and its segments' visibility (RayCaster::Corrected,
    // kept across frames of one step and table).
    const TransferTable* corrected = nullptr;  // alpha per sample (composite)
    const std::uint8_t* segment_visible = nullptr;
    float transparent_below = 0.0f;
    const TransferTable* raw = nullptr;  // alpha per reference length (mip, minip, average)
    // render_rgba8: each finished tile of the float image composed into `out8` (same size).
    const Compositor* compositor = nullptr;
    std::uint8_t* out8 = nullptr;
    ShadingSetup shading;
    float max_ray_opacity = 0.95f;
    float iso = 0.0f;

    // Min-max blocks: the grid, and the edge of a block per axis (voxels, a power of two, so
    // that p * inv_block is exact and block_of never disagrees with the walk's bounds).
    int bx = 0, by = 0, bz = 0;
    int block[3] = {RayCaster::kBlock, RayCaster::kBlock, RayCaster::kBlock};
    float inv_block[4] = {1.0f, 1.0f, 1.0f, 0.0f};  // lane 3 pads a 4-wide load (as last_block)
    float last_block[4] = {0.0f, 0.0f, 0.0f, 0.0f};  // bx - 1, by - 1, bz - 1 as floats
    // Chessboard distance (in blocks, capped at 255) to the nearest visible block; 0: visible.
    const std::uint8_t* distance = nullptr;
    const std::uint16_t* block_min = nullptr;
    const std::uint16_t* block_max = nullptr;
    // Parallel frames that skip by visibility: per pixel (row-major), the interval of the
    // ray parameter t outside which its ray meets no visible block (ray_intervals); null
    // when not used.
    const float* enter = nullptr;
    const float* exit = nullptr;
};

namespace {

using Frame = RayCaster::Frame;

SHEARCAST_HOT int block_of(const Frame& f, const Ray& r, int s, int b[4]);

// Whether sample s of ray r lies in or next to a visible block (distance < 2).
// The blocks of ray r's first and last samples (block_of).
struct RayEnds {
    int first, last;
};
RayEnds end_blocks(const Frame& f, const Ray& r) {
    int b[4];
    const int first = block_of(f, r, 0, b);
    return {first, block_of(f, r, r.n - 1, b)};
}

// Cut ray r of pixel (px, py), whose sample 0 sits at t = m0 * step (m0 = r.lattice) and
// whose first and last samples lie in the blocks `ends`, to the pixel's interval
// [enter, exit] (ray_intervals): samples outside it lie in blocks that are not visible, so
// they are transparent and the march need not reach them. The interval is found from the
// boundary blocks, through which a ray enters (leaves) the visible blocks only when it
// starts (ends) outside them: a ray whose first (last) sample is in or next to a visible
// block keeps that end. One sample of slack at either end. Returns false when no sample is
// left: the pixel is transparent.
bool trim_to_interval(const Frame& f, int px, int py, const RayEnds& ends, Ray& ray) {
    const std::size_t at = static_cast<std::size_t>(py) * f.width + px;
    const double n = ray.n, m0 = ray.lattice;
    double first = 0.0, last = n;
    if (f.distance[ends.first] >= 2) {  // the first sample is far from visible blocks
        first = std::min(n, std::max(0.0, std::ceil(f.enter[at] / f.step - m0) - 1.0));
    }
    if (f.distance[ends.last] >= 2) {
        last = std::max(0.0, std::min(n, std::floor(f.exit[at] / f.step - m0) + 2.0));
    }
    if (!(first < last)) return false;
    ray.first = static_cast<int>(first);
    ray.n = static_cast<int>(last);
    return true;
}

// 1 / d, infinite along an axis the ray does not move on.
inline float inverse_step(float d) { return d != 0.0f ? 1.0f / d : std::numeric_limits<float>::infinity(); }

// Set up pixel (px, py)'s ray and clip it to the crop box, the volume and the clip planes,
// not yet to the pixel's interval (setup_ray). Returns false when no sample of the lattice
// lies inside.
bool setup_ray_in_box(const Frame& f, int px, int py, Ray& ray) {
    const double ex = px + 0.5 - 0.5 * f.width, ey = py + 0.5 - 0.5 * f.height;
    Vec3 o, d;
    double t0, t1 = std::numeric_limits<double>::infinity();
    if (f.projection == Projection::parallel) {
        // Parallel: from the eye plane along eye +z.
        o = f.eye_to_index.apply({ex * f.pixel_size, ey * f.pixel_size, 0.0});
        d = f.parallel_dir;
        t0 = -std::numeric_limits<double>::infinity();
    } else {
        // Perspective: from the eye through the pixel, in front of the eye only.
        const Vec3 de{ex, ey, f.focal};
        o = f.eye_to_index.offset;
        d = (1.0 / length(f.eye_to_world * de)) * f.eye_to_index.apply_vector(de);
        t0 = 0.0;
    }
    // Clip to the box, one slab per axis.
    for (int a = 0; a < 3; ++a) {
        if (d[a] == 0.0) {
            if (o[a] < f.lo[a] || o[a] > f.hi[a]) return false;
            continue;
        }
        double ta = (f.lo[a] - o[a]) / d[a], tb = (f.hi[a] - o[a]) / d[a];
        if (ta > tb) std::swap(ta, tb);
        t0 = std::max(t0, ta);
        t1 = std::min(t1, tb);
    }
    // Clip to the half-spaces a i + b j + c k + dist >= 0.
    for (const ClipPlane& p : f.planes) {
        const double f0 = p.a * o.x + p.b * o.y + p.c * o.z + p.d;
        const double fd = p.a * d.x + p.b * d.y + p.c * d.z;
        if (fd == 0.0) {
            if (f0 < 0.0) return false;
        } else if (fd > 0.0) {
            t0 = std::max(t0, -f0 / fd);
        } else {
            t1 = std::min(t1, -f0 / fd);
        }
    }
    if (!(t0 <= t1)) return false;
    // The lattice samples t = m * step inside [t0, t1].
    const double m0 = std::ceil(t0 / f.step - kLatticeSlack);
    const double m1 = std::floor(t1 / f.step + kLatticeSlack);
    if (m0 > m1) return false;
    ray.n = static_cast<int>(std::min(m1 - m0 + 1.0, 1e9));
    const Vec3 start = o + (m0 * f.step) * d;
    if (f.projection == Projection::parallel) {
        for (int a = 0; a < 3; ++a) {
            ray.o[a] = static_cast<float>(start[a]);
            ray.d[a] = f.parallel_step[a];
            ray.inv_d[a] = f.parallel_inv_step[a];
        }
    } else {
        const Vec3 delta = f.step * d;
        for (int a = 0; a < 3; ++a) {
            ray.o[a] = static_cast<float>(start[a]);
            ray.d[a] = static_cast<float>(delta[a]);
            ray.inv_d[a] = inverse_step(ray.d[a]);
        }
    }
    ray.o[3] = ray.d[3] = 0.0f;
    ray.first = 0;
    ray.lattice = m0;
    return true;
}

// setup_ray_in_box, then the cut to the pixel's interval when the frame has them.
bool setup_ray(const Frame& f, int px, int py, Ray& ray) {
    if (!setup_ray_in_box(f, px, py, ray)) return false;
    return f.enter == nullptr || trim_to_interval(f, px, py, end_blocks(f, ray), ray);
}

// The rays of a packet, set up in two steps so that the cache misses of the first are
// overlapped with other work: begin_rays() clips each ray to the box and requests the block
// distances of its ends (which trim_to_interval reads: mostly cache misses), end_rays() cuts
// the rays to their intervals. render_packets begins a packet's rays before it marches the
// packet before it, so those misses are served during that march.
template <int N>
struct PacketRays {
    int px[N], py[N];
    Ray rays[N];
    bool hit[N];
    RayEnds ends[N];
};

// Lane i: pixel (px + i % 4, py + i / 4), none where x >= x1 or y >= y1.
template <int N>
void begin_rays(const Frame& f, int px, int py, int x1, int y1, PacketRays<N>& r) {
    for (int i = 0; i < N; ++i) {
        r.px[i] = px + (i & 3), r.py[i] = py + (i >> 2);
        r.hit[i] = r.px[i] < x1 && r.py[i] < y1 && setup_ray_in_box(f, r.px[i], r.py[i], r.rays[i]);
    }
    if (f.enter == nullptr) return;
    for (int i = 0; i < N; ++i) {
        if (!r.hit[i]) continue;
        r.ends[i] = end_blocks(f, r.rays[i]);
#if defined(__GNUC__)
        __builtin_prefetch(f.distance + r.ends[i].first);
        __builtin_prefetch(f.distance + r.ends[i].last);
#endif
    }
}

template <int N>
void end_rays(const Frame& f, PacketRays<N>& r) {
    if (f.enter == nullptr) return;
    for (int i = 0; i < N; ++i) {
        if (r.hit[i]) r.hit[i] = trim_to_interval(f, r.px[i], r.py[i], r.ends[i], r.rays[i]);
    }
}

// The block holding sample s of ray r (see raycast.hpp for its safe region): its
// coordinates into b[0..2] and its index. Clamping the scaled position to the last block
// before truncating equals clamping the truncation (positions are far inside the int range).
SHEARCAST_HOT int block_of(const Frame& f, const Ray& r, int s, int b[4]) {
    const float t = static_cast<float>(s);
#if defined(__SSE2__)
    const __m128 p = _mm_add_ps(_mm_loadu_ps(r.o), _mm_mul_ps(_mm_set1_ps(t), _mm_loadu_ps(r.d)));
    const __m128 scaled = _mm_mul_ps(_mm_max_ps(p, _mm_setzero_ps()), _mm_loadu_ps(f.inv_block));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(b),
                     _mm_cvttps_epi32(_mm_min_ps(scaled, _mm_loadu_ps(f.last_block))));
#else
    const int last[3] = {f.bx - 1, f.by - 1, f.bz - 1};
    for (int a = 0; a < 3; ++a) {
        const float p = r.o[a] + t * r.d[a];
        b[a] = std::min(static_cast<int>(std::max(p, 0.0f) * f.inv_block[a]), last[a]);
    }
    b[3] = 0;
#endif
    return (b[2] * f.by + b[1]) * f.bx + b[0];
}

// A ray's walk through the min-max blocks, block by block along the ray (a 3D DDA:
// Amanatides & Woo 1987, "A Fast Voxel Traversal Algorithm for Ray Tracing"). Per axis it
// keeps the ray parameter (in samples, from the ray's first sample) at which the ray leaves
// the safe region of its block along that axis, [b * K - 1, (b + 1) * K) minus kSkipMargin
// (raycast.hpp); the block after b along the axis the ray leaves first is b +- 1 there, whose
// safe region reaches a voxel back over that exit, so the samples past it lie inside the next
// block. Each exit is computed from the block coordinate and the ray's origin, never
// accumulated, so its rounding stays that of one sample position.
struct BlockWalk {
    int b[4] = {0, 0, 0, 0};  // the block's coordinates (b[3] = 0) and linear index
    int index = 0;
    float exit[4] = {0.0f, 0.0f, 0.0f, 0.0f};  // exit[3] = +infinity
    // Per ray: the direction's sign per axis, the index stride of a step and the grid; the
    // bound of the safe region of block c as c * edge - origin, infinite along an axis the
    // ray does not move on (lane 3 likewise, so that 4-wide exits have an infinite lane 3).
    int dir[3], stride[3], blocks[3];
    float sign[4], edge[4], origin[4], inv_d[4];

    SHEARCAST_HOT BlockWalk(const Frame& f, const Ray& r) {
        const int n[3] = {f.bx, f.by, f.bz}, s[3] = {1, f.bx, f.bx * f.by};
        constexpr float kInf = std::numeric_limits<float>::infinity();
        for (int a = 0; a < 3; ++a) {
            // A direction so small that 1 / d overflows never moves a float position.
            const bool moves = std::fabs(r.inv_d[a]) < kInf;
            dir[a] = !moves ? 0 : (r.d[a] > 0.0f ? 1 : -1);
            stride[a] = dir[a] * s[a];
            blocks[a] = n[a];
            sign[a] = static_cast<float>(dir[a]);
            edge[a] = static_cast<float>(f.block[a]);
            const float off = dir[a] > 0 ? edge[a] - kSkipMargin
                                         : (dir[a] < 0 ? kSkipMargin - 1.0f : kInf);
            origin[a] = r.o[a] - off;
            inv_d[a] = moves ? r.inv_d[a] : kInf;
        }
        sign[3] = 0.0f, edge[3] = 1.0f, origin[3] = -kInf, inv_d[3] = kInf;
        exit[3] = kInf;
    }

    // Where the ray leaves the safe region of block coordinate c along axis a.
    SHEARCAST_HOT float exit_at(int a, int c) const {
        return (static_cast<float>(c) * edge[a] - origin[a]) * inv_d[a];
    }

    // Into e[0..3]: where the ray leaves the cube of blocks within `radius` of block
    // coordinates c along each axis (through the far faces: the ray moves away from the
    // others). c + radius * sign is an exact small integer either way, so both forms agree.
    SHEARCAST_HOT void cube_exits(const int c[4], int radius, float e[4]) const {
#if defined(__SSE2__)
        const __m128 far = _mm_add_ps(
            _mm_cvtepi32_ps(_mm_loadu_si128(reinterpret_cast<const __m128i*>(c))),
            _mm_mul_ps(_mm_loadu_ps(sign), _mm_set1_ps(static_cast<float>(radius))));
        const __m128 bound = _mm_sub_ps(_mm_mul_ps(far, _mm_loadu_ps(edge)), _mm_loadu_ps(origin));
        _mm_storeu_ps(e, _mm_mul_ps(bound, _mm_loadu_ps(inv_d)));
#else
        for (int a = 0; a < 3; ++a) e[a] = exit_at(a, c[a] + dir[a] * radius);
        e[3] = std::numeric_limits<float>::infinity();
#endif
    }

    // The first sample (at least lo, at most n) past the exit t.
    static SHEARCAST_HOT int end_at(float t, int lo, int n) {
        // float(n) rounds for n >= 2^24: clamp the rounded-up sample to n as well.
        if (!(t < static_cast<float>(n))) return n;
        return std::min(n, std::max(lo, iceil(t)));
    }

    // The end of the run of samples from lo that stay in the cube of blocks within `radius`
    // of block coordinates c.
    SHEARCAST_HOT int cube_end(const int c[4], int radius, int lo, int n) const {
        float e[4];
        cube_exits(c, radius, e);
#if defined(__SSE2__)
        const __m128 v = _mm_loadu_ps(e);
        const __m128 pair = _mm_min_ps(v, _mm_movehl_ps(v, v));
        const float t = _mm_cvtss_f32(_mm_min_ss(pair, _mm_shuffle_ps(pair, pair, 1)));
#else
        const float t = std::min(std::min(e[0], e[1]), e[2]);
#endif
        return end_at(t, lo, n);
    }

    // Start the walk at block coordinates c (linear index `at`).
    SHEARCAST_HOT void enter(const int c[4], int at) {
        for (int a = 0; a < 4; ++a) b[a] = c[a];
        cube_exits(c, 0, exit);
        index = at;
    }

    // The end of the current block's run of samples from lo. Scalar: step() has just stored
    // one exit, which a 4-wide load could not take from the store buffer.
    SHEARCAST_HOT int end(int lo, int n) const {
        return end_at(std::min(std::min(exit[0], exit[1]), exit[2]), lo, n);
    }

    // Step into the next block along the ray; false when that leaves the grid.
    SHEARCAST_HOT bool step() {
        int a = exit[1] < exit[0] ? 1 : 0;
        a = exit[2] < exit[a] ? 2 : a;
        b[a] += dir[a];
        if (static_cast<unsigned>(b[a]) >= static_cast<unsigned>(blocks[a])) return false;
        index += stride[a];
        exit[a] = exit_at(a, b[a]);
        return true;
    }
};

// Per-mode ray state. Each provides: kRecords (whether a sample is read from the exact or
// the packed value and gradient records, s = (value, gradient), or from the volume,
// s = (value)),
// skip(f, block) (-1 when the block must be sampled, else the radius r >= 0 of an
// all-skippable cube of blocks around it), add(f, ray, cell, s, m) (take sample m; returns
// true to stop the ray) and finish(out).
template <bool Shade, bool GradOpacity, bool Packed>
struct CompositeRay {
    // Shaded samples read value and gradient together (one 4-wide interpolation costs less
    // than the scalar value alone, so transparent samples do not read the volume first), from
    // the packed records when Packed (not with gradient opacity).
    static constexpr Records kRecords =
        (Shade || GradOpacity) ? (Packed && !GradOpacity ? Records::packed : Records::gradients)
                               : Records::none;
    float c[3] = {0.0f, 0.0f, 0.0f};
    float a = 0.0f;

    int skip(const Frame& f, int block) const { return static_cast<int>(f.distance[block]) - 1; }

    bool add(const Frame& f, const Ray&, const Cell&, const float* s, int) {
        // Classify the interpolated value (alpha first: most samples are transparent).
        const float v = s[0];
        if (v * f.corrected->index_scale() < f.transparent_below) return false;
        float t;
        const int e = f.corrected->segment(v, t);
        if (!f.segment_visible[e]) return false;
        float alpha = f.corrected->alpha_at(e, t);
        if (alpha <= 0.0f) return false;
        float g[3];
        if constexpr (kRecords != Records::none) g[0] = s[1], g[1] = s[2], g[2] = s[3];
        if constexpr (GradOpacity) {
            alpha *= f.corrected->gradient_factor(std::sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]));
            if (alpha <= 0.0f) return false;
        }
        float rgba[4], rgb[3];
        f.corrected->lookup_at(e, t, rgba);
        if constexpr (Shade) {
            f.shading.shade(g, rgba, rgb);
        } else {
            rgb[0] = rgba[0], rgb[1] = rgba[1], rgb[2] = rgba[2];
        }
        // Front-to-back "over" in premultiplied colour; stop once nearly opaque.
        const float w = (1.0f - a) * alpha;
        c[0] += w * rgb[0];
        c[1] += w * rgb[1];
        c[2] += w * rgb[2];
        a += w;
        return a >= f.max_ray_opacity;
    }

    void finish(const Frame&, const Ray&, float out[4]) const {
        out[0] = c[0], out[1] = c[1], out[2] = c[2], out[3] = a;
    }
};

// Classify a projected value with the uncorrected table: premultiplied, unshaded.
inline void classify_projection(const Frame& f, float v, float out[4]) {
    float rgba[4];
    f.raw->lookup(v, rgba);
    out[0] = rgba[0] * rgba[3], out[1] = rgba[1] * rgba[3], out[2] = rgba[2] * rgba[3];
    out[3] = rgba[3];
}

template <bool Max>
struct ExtremumRay {
    static constexpr Records kRecords = Records::none;
    float best = Max ? -std::numeric_limits<float>::infinity()
                     : std::numeric_limits<float>::infinity();

    // Interpolated values inside a block lie in [min, max]: it cannot change the extremum.
    int skip(const Frame& f, int block) const {
        return (Max ? static_cast<float>(f.block_max[block]) <= best
                    : static_cast<float>(f.block_min[block]) >= best)
                   ? 0
                   : -1;
    }
    bool add(const Frame&, const Ray&, const Cell&, const float* s, int) {
        const float v = s[0];
        best = Max ? std::max(best, v) : std::min(best, v);
        return false;
    }
    void finish(const Frame& f, const Ray&, float out[4]) const { classify_projection(f, best, out); }
};

struct AverageRay {
    static constexpr Records kRecords = Records::none;
    float sum = 0.0f;
    int skip(const Frame&, int) const { return -1; }
    bool add(const Frame&, const Ray&, const Cell&, const float* s, int) {
        sum += s[0];
        return false;
    }
    void finish(const Frame& f, const Ray& r, float out[4]) const {
        classify_projection(f, sum / static_cast<float>(r.n), out);
    }
};

template <bool Shade>
struct IsoRay {
    static constexpr Records kRecords = Records::none;  // the normal is read at the hit only
    float out_rgba[4] = {0.0f, 0.0f, 0.0f, 0.0f};

    int skip(const Frame& f, int block) const { return static_cast<int>(f.distance[block]) - 1; }

    bool add(const Frame& f, const Ray& r, const Cell& cell, const float* s, int m) {
        const float v = s[0];
        if (v < f.iso) return false;
        // First sample at or above the threshold: refine the crossing between the previous
        // sample (recomputed, so skipping cannot change it) and this one.
        Cell hit = cell;
        if (m > 0) {
            const float pm = static_cast<float>(m - 1);
            const Cell prev_cell = f.sampler.cell(r, m - 1);
            const float prev = f.sampler.value(prev_cell);
            const float frac = v > prev ? (f.iso - prev) / (v - prev) : 1.0f;
            const float t = pm + std::min(std::max(frac, 0.0f), 1.0f);
            hit = f.sampler.cell(r.o[0] + t * r.d[0], r.o[1] + t * r.d[1], r.o[2] + t * r.d[2]);
        }
        float rgba[4];
        f.raw->lookup(f.iso, rgba);
        if constexpr (Shade) {
            float vg[4];
            if (f.vp != nullptr) {
                f.sampler.value_packed(hit, f.vp, f.gradient_scale, vg);
            } else {
                f.sampler.value_gradient(hit, f.vg, f.gradient_scale, vg);
            }
            f.shading.shade(vg + 1, rgba, out_rgba);
        } else {
            (void)hit;
            out_rgba[0] = rgba[0], out_rgba[1] = rgba[1], out_rgba[2] = rgba[2];
        }
        out_rgba[3] = 1.0f;
        return true;
    }
    void finish(const Frame&, const Ray&, float out[4]) const {
        for (int c = 0; c < 4; ++c) out[c] = out_rgba[c];
    }
};

// The ray-march skeleton, shared by every mode: walk the lattice, in runs of samples that
// share a min-max block when skipping; skip whole runs the mode says cannot matter. Wide:
// interpolate with Sampler::value_gradient_avx2 (only inside march_avx2). Resumable: each
// advance() takes one step (one sample, or one decision of the next run), so that two rays
// can march interleaved (march2) and their dependency chains overlap; a ray's arithmetic is
// the same either way.
template <typename State, bool Skip, bool Wide>
struct Marcher {
    // The cells of the samples [m, ready), already prefetched; kept across runs that follow
    // each other, dropped by a skip that jumps past them. Twice kPrefetch slots, so that the
    // cell of sample m is read in place while the one kPrefetch ahead is written.
    static constexpr int kMask = 2 * kPrefetch - 1;
    const Frame& f;
    const Ray& r;
    Cell ring[2 * kPrefetch];
    int ready = 0;
    State state;
    int m = 0;
    int end = 0;  // the current run of samples is [m, end)
    // Skipping: from a block that must be sampled or is next to one, the walk steps from
    // block to block along the ray, sampling or skipping (radius 0) each, and hands back to
    // a visit of the block of sample m (which can jump a whole cube of blocks) at one that is
    // far from visible blocks or when it leaves the grid.
    BlockWalk walk;
    bool walking = false;

    SHEARCAST_HOT Marcher(const Frame& frame, const Ray& ray)
        : f(frame), r(ray), ready(ray.first), m(ray.first), walk(frame, ray) {}

    SHEARCAST_HOT Cell cell_at(int s) const { return f.sampler.cell(r, s); }

    // One step; false once the ray is finished (into out).
    SHEARCAST_HOT bool advance(float out[4]) {
        if (m < end) {
            // Sample m; the cell kPrefetch samples ahead is computed and prefetched now.
            const Cell& cell = ring[m & kMask];
            Cell& ahead = ring[ready & kMask];
            ahead = cell_at(ready);
            f.sampler.template prefetch<State::kRecords>(ahead, f.vg, f.vp);
            float s[4];
            if constexpr (State::kRecords == Records::packed) {
                f.sampler.value_packed(cell, f.vp, f.gradient_scale, s);
            } else if constexpr (Wide) {
#if defined(SHEARCAST_AVX2_DISPATCH)
                f.sampler.value_gradient_avx2(cell, f.vg, f.gradient_scale, s);
#endif
            } else if constexpr (State::kRecords == Records::gradients) {
                f.sampler.value_gradient(cell, f.vg, f.gradient_scale, s);
            } else {
                s[0] = f.sampler.value(cell);
            }
            if (state.add(f, r, cell, s, m)) {
                state.finish(f, r, out);
                return false;
            }
            ++m, ++ready;
            return true;
        }
        if (m >= r.n) {
            state.finish(f, r, out);
            return false;
        }
        int next = r.n;
        if constexpr (Skip) {
            if (!walking) {
                int b[4];
                const int block = block_of(f, r, m, b);
                const int radius = state.skip(f, block);
                // At least one sample per visit, so that every visit makes progress. A block
                // next to visible ones starts a walk as well: the walk's steps form a shorter
                // dependency chain than a visit's (position, block, distance, cube exits).
                if (radius > 0) {
                    m = walk.cube_end(b, radius, m + 1, r.n);
                    return true;
                }
                walk.enter(b, block);
                next = walk.end(m + 1, r.n);
                walking = true;
                if (radius == 0) {
                    m = next;
                    return true;
                }
            } else {
                const int radius = walk.step() ? state.skip(f, walk.index) : 1;
                if (radius > 0) {
                    walking = false;
                    return true;
                }
                next = walk.end(m, r.n);
                if (radius == 0) {
                    m = next;
                    return true;
                }
            }
        }
        // Request the cells of the next kPrefetch samples at once (their misses overlap).
        ready = std::max(ready, m);
        for (; ready < m + kPrefetch; ++ready) {
            ring[ready & kMask] = cell_at(ready);
            f.sampler.template prefetch<State::kRecords>(ring[ready & kMask], f.vg, f.vp);
        }
        end = next;
        return true;
    }
};

template <typename State, bool Skip, bool Wide>
void march(const Frame& f, const Ray& r, float out[4]) {
    Marcher<State, Skip, Wide> a(f, r);
    while (a.advance(out)) {
    }
}

// Two rays marched interleaved, one step of each per iteration while both last.
template <typename State, bool Skip, bool Wide>
void march2(const Frame& f, const Ray& r0, float out0[4], const Ray& r1, float out1[4]) {
    Marcher<State, Skip, Wide> a(f, r0), b(f, r1);
    for (;;) {
        const bool more_a = a.advance(out0);
        const bool more_b = b.advance(out1);
        if (!more_a) {
            if (more_b) {
                while (b.advance(out1)) {
                }
            }
            return;
        }
        if (!more_b) {
            while (a.advance(out0)) {
            }
            return;
        }
    }
}

// The frame's kTile x kTile image tiles handed out by parallel_for: tile(x0, y0, x1, y1) for
// the pixels x0 <= x < x1, y0 <= y < y1 of `image`; then, for render_rgba8, the same pixels
// composed to bytes by the same thread.
template <typename Fn>
void for_each_tile(const Frame& f, const float* image, int threads, Fn&& tile) {
    const int k = RayCaster::kTile;
    const int tx = (f.width + k - 1) / k, ty = (f.height + k - 1) / k;
    parallel_for(static_cast<long>(tx) * ty, threads, [&](long item, int) {
        const int x0 = static_cast<int>(item % tx) * k, y0 = static_cast<int>(item / tx) * k;
        const int x1 = std::min(x0 + k, f.width), y1 = std::min(y0 + k, f.height);
        tile(x0, y0, x1, y1);
        if (f.out8 == nullptr) return;
        for (int y = y0; y < y1; ++y) {
            const std::size_t at = static_cast<std::size_t>(y) * f.width + x0;
            f.compositor->compose(image + 4 * at, static_cast<std::size_t>(x1 - x0), f.out8 + 4 * at);
        }
    });
}

#if defined(SHEARCAST_AVX2_DISPATCH)
// The march compiled for AVX2: flatten inlines the whole march, value_gradient_avx2 included,
// into this one function, the only code built with AVX2 enabled (no FMA: the float operations
// stay those of the baseline march).
template <typename State, bool Skip>
SHEARCAST_AVX2 __attribute__((flatten)) void march_avx2(const Frame& f, const Ray& r,
                                                        float out[4]) {
    march<State, Skip, true>(f, r, out);
}

template <typename State, bool Skip>
SHEARCAST_AVX2 __attribute__((flatten)) void march2_avx2(const Frame& f, const Ray& r0,
                                                         float out0[4], const Ray& r1,
                                                         float out1[4]) {
    march2<State, Skip, true>(f, r0, out0, r1, out1);
}

// The states marched in packets: composite (march_composite), MIP and MinIP
// (march_extremum; raycast_packets.inc).
template <typename State>
struct PacketState {
    static constexpr bool kPackets = false, kExtremum = false;
};
template <bool Shade, bool GradOpacity, bool Packed>
struct PacketState<CompositeRay<Shade, GradOpacity, Packed>> {
    static constexpr bool kPackets = true, kExtremum = false, kShade = Shade,
                          kGradOpacity = GradOpacity, kPacked = Packed;
};
template <bool Max>
struct PacketState<ExtremumRay<Max>> {
    static constexpr bool kPackets = true, kExtremum = true, kMax = Max;
};

// -- Rays in lockstep: packets of 8 (AVX2) or 16 (AVX-512) ----------------------------------
//
// The rays of 4 x 2 (4 x 4) neighbouring pixels are marched together, one sample of each per
// step, the state of each in one lane of 8-wide (16-wide) vectors (Wald et al. 2001, "Interactive
// Rendering with Coherent Ray Tracing", for rays; here the lanes' samples are gathered). All
// rays of a frame sample one lattice t = m * step (Ray::lattice), so the lanes' sample
// indices differ by a constant: lane i takes its sample k - off[i] at step k. Every lane
// computes the float operations of march() for its ray in the same order (position, cell,
// trilinear value and gradient, classification, shading, "over"; no FMA), and each lane's
// ray stops where march() stops it, so the images are bit-identical to the scalar march's.
// What differs is which transparent samples are evaluated: a step samples the lanes whose
// sample lies in a visible block (a block that is not visible holds only transparent
// samples, so leaving them out, as the walk does, changes nothing), and steps where no lane
// does jump, together, to the nearest of the lanes' cube exits (the cube of radius distance -
// 1 around each lane's block, as a visit of march() computes it).
#if defined(SHEARCAST_PACKET_DISPATCH)
// Steps ahead at which march_composite prefetches its lanes' cells.
constexpr int kPacketPrefetch = 3;
#endif

template <int N>
struct PacketLanes {
    alignas(64) float o[3][N];    // sample 0 of each lane's ray
    alignas(64) float d[3][N];    // the step between samples
    alignas(64) int off[N];       // lane i's sample at step k is k - off[i]
    alignas(64) int begin[N];     // steps [begin, end) of each lane (end <= begin: no ray)
    alignas(64) int end[N];
    // The lanes' cube exits (BlockWalk: sign, edge * sign-adjusted origin, inverse direction).
    alignas(64) float sign[3][N], origin[3][N], inv_d[3][N];
    int first_step = 0, last_step = 0;  // the union of the lanes' steps
};

// Set up the packet's N lanes from their rays (hit[i]: ray i has samples; the others are
// lanes without a ray); false when their lattice offsets do not fit the packet's int steps
// (the caller marches them one by one).
template <int N>
bool setup_lanes(const Frame& f, const Ray (&rays)[N], const bool (&hit)[N], PacketLanes<N>& p) {
    double base = std::numeric_limits<double>::infinity();
    for (int i = 0; i < N; ++i) {
        if (hit[i]) base = std::min(base, rays[i].lattice);
    }
    p.first_step = std::numeric_limits<int>::max();
    p.last_step = std::numeric_limits<int>::min();
    for (int i = 0; i < N; ++i) {
        if (!hit[i]) {
            p.off[i] = p.begin[i] = p.end[i] = 0;
            for (int a = 0; a < 3; ++a) {
                p.o[a][i] = p.d[a][i] = p.sign[a][i] = p.origin[a][i] = 0.0f;
                p.inv_d[a][i] = std::numeric_limits<float>::infinity();
            }
            continue;
        }
        const Ray& r = rays[i];
        const double rel = r.lattice - base;
        if (!(rel <= (1 << 29))) return false;
        p.off[i] = static_cast<int>(rel);
        p.begin[i] = p.off[i] + r.first;
        p.end[i] = p.off[i] + r.n;
        p.first_step = std::min(p.first_step, p.begin[i]);
        p.last_step = std::max(p.last_step, p.end[i]);
        const BlockWalk walk(f, r);  // the constants of the lane's cube exits
        for (int a = 0; a < 3; ++a) {
            p.o[a][i] = r.o[a];
            p.d[a][i] = r.d[a];
            p.sign[a][i] = walk.sign[a];
            p.origin[a][i] = walk.origin[a];
            p.inv_d[a][i] = walk.inv_d[a];
        }
    }
    return true;  // with no ray at all, first_step > last_step: the march takes no step
}

#if defined(SHEARCAST_PACKET_DISPATCH)
// The lane types of the packet marches (raycast_packets.inc, included once per type). Each
// operation is the instruction of the scalar operation it stands for; masks are all-ones
// lanes with AVX2 and mask registers with AVX-512.
namespace lanes8 {
#pragma GCC push_options
#pragma GCC target("avx2")

struct V {
    static constexpr int N = 8;
    using F = __m256;
    using I = __m256i;
    using M = __m256i;
    static SHEARCAST_HOT F zero() { return _mm256_setzero_ps(); }
    static SHEARCAST_HOT I izero() { return _mm256_setzero_si256(); }
    static SHEARCAST_HOT F set(float x) { return _mm256_set1_ps(x); }
    static SHEARCAST_HOT I seti(int x) { return _mm256_set1_epi32(x); }
    static SHEARCAST_HOT F load(const float* p) { return _mm256_load_ps(p); }
    static SHEARCAST_HOT I loadi(const int* p) { return _mm256_load_si256(reinterpret_cast<const __m256i*>(p)); }
    static SHEARCAST_HOT void store(float* p, F a) { _mm256_store_ps(p, a); }
    static SHEARCAST_HOT void storei(int* p, I a) { _mm256_store_si256(reinterpret_cast<__m256i*>(p), a); }
    static SHEARCAST_HOT F add(F a, F b) { return _mm256_add_ps(a, b); }
    static SHEARCAST_HOT F sub(F a, F b) { return _mm256_sub_ps(a, b); }
    static SHEARCAST_HOT F mul(F a, F b) { return _mm256_mul_ps(a, b); }
    static SHEARCAST_HOT F div(F a, F b) { return _mm256_div_ps(a, b); }
    static SHEARCAST_HOT F sqrt(F a) { return _mm256_sqrt_ps(a); }
    static SHEARCAST_HOT F min(F a, F b) { return _mm256_min_ps(a, b); }
    static SHEARCAST_HOT F max(F a, F b) { return _mm256_max_ps(a, b); }
    static SHEARCAST_HOT F abs(F a) { return _mm256_and_ps(a, _mm256_castsi256_ps(_mm256_set1_epi32(0x7FFFFFFF))); }
    static SHEARCAST_HOT F band(F a, F b) { return _mm256_and_ps(a, b); }
    static SHEARCAST_HOT F bor(F a, F b) { return _mm256_or_ps(a, b); }
    static SHEARCAST_HOT F andnot(F a, F b) { return _mm256_andnot_ps(a, b); }  // ~a & b
    static SHEARCAST_HOT F as_float(I a) { return _mm256_castsi256_ps(a); }
    static SHEARCAST_HOT F cvt(I a) { return _mm256_cvtepi32_ps(a); }
    static SHEARCAST_HOT I cvtt(F a) { return _mm256_cvttps_epi32(a); }
    static SHEARCAST_HOT I iadd(I a, I b) { return _mm256_add_epi32(a, b); }
    static SHEARCAST_HOT I isub(I a, I b) { return _mm256_sub_epi32(a, b); }
    static SHEARCAST_HOT I imul(I a, I b) { return _mm256_mullo_epi32(a, b); }
    static SHEARCAST_HOT I iand(I a, I b) { return _mm256_and_si256(a, b); }
    static SHEARCAST_HOT I imin(I a, I b) { return _mm256_min_epi32(a, b); }
    template <int S> static SHEARCAST_HOT I srli(I a) { return _mm256_srli_epi32(a, S); }
    template <int S> static SHEARCAST_HOT I slli(I a) { return _mm256_slli_epi32(a, S); }
    template <int S> static SHEARCAST_HOT I srai(I a) { return _mm256_srai_epi32(a, S); }
    // Comparisons (ordered, except nle: not a <= b, true for NaN).
    static SHEARCAST_HOT M lt(F a, F b) { return _mm256_castps_si256(_mm256_cmp_ps(a, b, _CMP_LT_OQ)); }
    static SHEARCAST_HOT M le(F a, F b) { return _mm256_castps_si256(_mm256_cmp_ps(a, b, _CMP_LE_OQ)); }
    static SHEARCAST_HOT M gt(F a, F b) { return _mm256_castps_si256(_mm256_cmp_ps(a, b, _CMP_GT_OQ)); }
    static SHEARCAST_HOT M ge(F a, F b) { return _mm256_castps_si256(_mm256_cmp_ps(a, b, _CMP_GE_OQ)); }
    static SHEARCAST_HOT M nle(F a, F b) { return _mm256_castps_si256(_mm256_cmp_ps(a, b, _CMP_NLE_UQ)); }
    static SHEARCAST_HOT M ieq(I a, I b) { return _mm256_cmpeq_epi32(a, b); }
    static SHEARCAST_HOT M igt(I a, I b) { return _mm256_cmpgt_epi32(a, b); }
    static SHEARCAST_HOT M mand(M a, M b) { return _mm256_and_si256(a, b); }
    static SHEARCAST_HOT M mandnot(M a, M b) { return _mm256_andnot_si256(a, b); }  // ~a & b
    static SHEARCAST_HOT M mnot(M a) { return _mm256_xor_si256(a, _mm256_set1_epi32(-1)); }
    static SHEARCAST_HOT bool none(M a) { return _mm256_testz_si256(a, a) != 0; }
    static SHEARCAST_HOT unsigned bits(M a) {
        return static_cast<unsigned>(_mm256_movemask_ps(_mm256_castsi256_ps(a)));
    }
    static SHEARCAST_HOT F blend(M m, F a, F b) { return _mm256_blendv_ps(a, b, _mm256_castsi256_ps(m)); }
    static SHEARCAST_HOT F maskz(M m, F a) { return _mm256_and_ps(a, _mm256_castsi256_ps(m)); }
    // The 32-bit words at base + S * idx of the lanes in m (0 elsewhere).
    template <int S> static SHEARCAST_HOT I gather(const void* base, I idx, M m) {
        return _mm256_mask_i32gather_epi32(_mm256_setzero_si256(), static_cast<const int*>(base), idx, m, S);
    }
    static SHEARCAST_HOT F gatherf(const float* base, I idx, M m) {
        return _mm256_mask_i32gather_ps(_mm256_setzero_ps(), base, idx, _mm256_castsi256_ps(m), 4);
    }
    // kEighthOctave[i] of each lane (i in 0..7).
    static SHEARCAST_HOT F eighth_octave(I i) { return _mm256_permutevar8x32_ps(_mm256_loadu_ps(kEighthOctave), i); }
};

#include "raycast_packets.inc"  // NOLINT(bugprone-suspicious-include)

#pragma GCC pop_options
}  // namespace lanes8

#if defined(SHEARCAST_AVX512_DISPATCH)
namespace lanes16 {
// AVX-512 F implies FMA, which GCC would contract a * b + c into: contraction off, so the
// float operations stay the scalar march's.
#pragma GCC push_options
#pragma GCC target("avx512f,avx512dq,avx512bw,avx512vl")
#pragma GCC optimize("fp-contract=off")
// GCC 12's AVX-512 headers leave the unused source of unmasked conversions undefined, which
// -Wmaybe-uninitialized reports once inlined (GCC bug 105593).
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"

struct V {
    static constexpr int N = 16;
    using F = __m512;
    using I = __m512i;
    using M = __mmask16;
    static SHEARCAST_HOT F zero() { return _mm512_setzero_ps(); }
    static SHEARCAST_HOT I izero() { return _mm512_setzero_si512(); }
    static SHEARCAST_HOT F set(float x) { return _mm512_set1_ps(x); }
    static SHEARCAST_HOT I seti(int x) { return _mm512_set1_epi32(x); }
    static SHEARCAST_HOT F load(const float* p) { return _mm512_load_ps(p); }
    static SHEARCAST_HOT I loadi(const int* p) { return _mm512_load_si512(p); }
    static SHEARCAST_HOT void store(float* p, F a) { _mm512_store_ps(p, a); }
    static SHEARCAST_HOT void storei(int* p, I a) { _mm512_store_si512(p, a); }
    static SHEARCAST_HOT F add(F a, F b) { return _mm512_add_ps(a, b); }
    static SHEARCAST_HOT F sub(F a, F b) { return _mm512_sub_ps(a, b); }
    static SHEARCAST_HOT F mul(F a, F b) { return _mm512_mul_ps(a, b); }
    static SHEARCAST_HOT F div(F a, F b) { return _mm512_div_ps(a, b); }
    static SHEARCAST_HOT F sqrt(F a) { return _mm512_sqrt_ps(a); }
    static SHEARCAST_HOT F min(F a, F b) { return _mm512_min_ps(a, b); }
    static SHEARCAST_HOT F max(F a, F b) { return _mm512_max_ps(a, b); }
    static SHEARCAST_HOT F abs(F a) { return _mm512_and_ps(a, _mm512_castsi512_ps(_mm512_set1_epi32(0x7FFFFFFF))); }
    static SHEARCAST_HOT F band(F a, F b) { return _mm512_and_ps(a, b); }
    static SHEARCAST_HOT F bor(F a, F b) { return _mm512_or_ps(a, b); }
    static SHEARCAST_HOT F andnot(F a, F b) { return _mm512_andnot_ps(a, b); }  // ~a & b
    static SHEARCAST_HOT F as_float(I a) { return _mm512_castsi512_ps(a); }
    static SHEARCAST_HOT F cvt(I a) { return _mm512_cvtepi32_ps(a); }
    static SHEARCAST_HOT I cvtt(F a) { return _mm512_cvttps_epi32(a); }
    static SHEARCAST_HOT I iadd(I a, I b) { return _mm512_add_epi32(a, b); }
    static SHEARCAST_HOT I isub(I a, I b) { return _mm512_sub_epi32(a, b); }
    static SHEARCAST_HOT I imul(I a, I b) { return _mm512_mullo_epi32(a, b); }
    static SHEARCAST_HOT I iand(I a, I b) { return _mm512_and_si512(a, b); }
    static SHEARCAST_HOT I imin(I a, I b) { return _mm512_min_epi32(a, b); }
    template <int S> static SHEARCAST_HOT I srli(I a) { return _mm512_srli_epi32(a, S); }
    template <int S> static SHEARCAST_HOT I slli(I a) { return _mm512_slli_epi32(a, S); }
    template <int S> static SHEARCAST_HOT I srai(I a) { return _mm512_srai_epi32(a, S); }
    static SHEARCAST_HOT M lt(F a, F b) { return _mm512_cmp_ps_mask(a, b, _CMP_LT_OQ); }
    static SHEARCAST_HOT M le(F a, F b) { return _mm512_cmp_ps_mask(a, b, _CMP_LE_OQ); }
    static SHEARCAST_HOT M gt(F a, F b) { return _mm512_cmp_ps_mask(a, b, _CMP_GT_OQ); }
    static SHEARCAST_HOT M ge(F a, F b) { return _mm512_cmp_ps_mask(a, b, _CMP_GE_OQ); }
    static SHEARCAST_HOT M nle(F a, F b) { return _mm512_cmp_ps_mask(a, b, _CMP_NLE_UQ); }
    static SHEARCAST_HOT M ieq(I a, I b) { return _mm512_cmpeq_epi32_mask(a, b); }
    static SHEARCAST_HOT M igt(I a, I b) { return _mm512_cmpgt_epi32_mask(a, b); }
    static SHEARCAST_HOT M mand(M a, M b) { return static_cast<M>(a & b); }
    static SHEARCAST_HOT M mandnot(M a, M b) { return static_cast<M>(~a & b); }
    static SHEARCAST_HOT M mnot(M a) { return static_cast<M>(~a); }
    static SHEARCAST_HOT bool none(M a) { return a == 0; }
    static SHEARCAST_HOT unsigned bits(M a) { return a; }
    static SHEARCAST_HOT F blend(M m, F a, F b) { return _mm512_mask_blend_ps(m, a, b); }
    static SHEARCAST_HOT F maskz(M m, F a) { return _mm512_maskz_mov_ps(m, a); }
    template <int S> static SHEARCAST_HOT I gather(const void* base, I idx, M m) {
        return _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), m, idx, base, S);
    }
    static SHEARCAST_HOT F gatherf(const float* base, I idx, M m) {
        return _mm512_mask_i32gather_ps(_mm512_setzero_ps(), m, idx, base, 4);
    }
    static SHEARCAST_HOT F eighth_octave(I i) {
        return _mm512_permutexvar_ps(i, _mm512_broadcast_f32x8(_mm256_loadu_ps(kEighthOctave)));
    }
};

#include "raycast_packets.inc"  // NOLINT(bugprone-suspicious-include)

#pragma GCC diagnostic pop
#pragma GCC pop_options
}  // namespace lanes16
#endif

// The packet march of a state, N lanes (8: AVX2, 16: AVX-512).
template <typename State, bool Skip, int N>
void march_packet(const Frame& f, const PacketLanes<N>& p, float out[N][4]) {
    if constexpr (N == 16) {
#if defined(SHEARCAST_AVX512_DISPATCH)
        lanes16::march_state<State, Skip>(f, p, out);
#endif
    } else {
        lanes8::march_state<State, Skip>(f, p, out);
    }
}

// The pixels of a 4 x (N / 4) block (PacketRays, its rays begun), clipped to the tile, as one
// packet (march_packet), or ray by ray when their lattice offsets are too far apart for the
// packet's int steps. `next` is the tile's next packet (its first pixel x, y, or x < 0 for
// none, then the tile's x1, y1, which also clip this one), whose rays are begun in `rays`
// once this packet's lanes hold what its march reads. Square packets keep the lanes' rays
// close together, so that more of them sample the same stretch of the volume.
template <typename State, bool Skip, int N>
void trace_packet(const Frame& f, PacketRays<N>& rays, const int (&next)[4], float* image) {
    end_rays(f, rays);
    int xs[N], ys[N];
    for (int i = 0; i < N; ++i) xs[i] = rays.px[i], ys[i] = rays.py[i];
    float res[N][4];
    PacketLanes<N> p;
    if (setup_lanes(f, rays.rays, rays.hit, p)) {
        // The lanes hold what the march reads: `rays` takes the next packet.
        if (next[0] >= 0) begin_rays(f, next[0], next[1], next[2], next[3], rays);
        march_packet<State, Skip>(f, p, res);
    } else {
        for (int i = 0; i < N; ++i) {
            res[i][0] = res[i][1] = res[i][2] = res[i][3] = 0.0f;
            if (!rays.hit[i]) continue;
            if constexpr (State::kRecords != Records::none) {
                march_avx2<State, Skip>(f, rays.rays[i], res[i]);
            } else {
                march<State, Skip, false>(f, rays.rays[i], res[i]);
            }
        }
        if (next[0] >= 0) begin_rays(f, next[0], next[1], next[2], next[3], rays);
    }
    for (int i = 0; i < N; ++i) {
        if (xs[i] < next[2] && ys[i] < next[3]) {
            std::memcpy(image + 4 * (static_cast<std::size_t>(ys[i]) * f.width + xs[i]), res[i],
                        sizeof res[i]);
        }
    }
}

template <typename State, bool Skip, int N>
void render_packets(const Frame& f, float* image, int threads) {
    constexpr int kRows = N / 4;  // packets of 4 x kRows pixels
    for_each_tile(f, image, threads, [&](int x0, int y0, int x1, int y1) {
        PacketRays<N> rays;
        begin_rays(f, x0, y0, x1, y1, rays);
        for (int y = y0; y < y1; y += kRows) {
            for (int x = x0; x < x1; x += 4) {
                const bool row_end = x + 4 >= x1;
                int next[4] = {-1, 0, 0, 0};
                if (!row_end) {
                    next[0] = x + 4, next[1] = y;
                } else if (y + kRows < y1) {
                    next[0] = x0, next[1] = y + kRows;
                }
                next[2] = x1, next[3] = y1;
                trace_packet<State, Skip, N>(f, rays, next, image);
            }
        }
    });
}

#endif  // SHEARCAST_PACKET_DISPATCH
#endif

// Whether shaded frames interpolate with value_gradient_avx2: on CPUs with AVX2, for volumes
// more than one voxel wide (a one-voxel axis has no x neighbour to load).
bool wide_interpolation(const VolumeGrid& g) {
#if defined(SHEARCAST_AVX2_DISPATCH)
    return g.nx > 1 && cpu_has_avx2();
#else
    (void)g;
    return false;
#endif
}

// Whether frames march rays in packets (packet_lanes says how many): with AVX2, for volumes
// more than one voxel wide whose voxel indices fit the gathers' 32-bit lanes.
bool packet_marching(const VolumeGrid& g) {
    return wide_interpolation(g) &&
           static_cast<double>(g.nx) * g.ny * g.nz < 2147483648.0 - 8.0 * g.stride_z();
}

// set_packet_lanes' setting (0: automatic).
std::atomic<int> g_packet_lanes{0};

// The packet width of a frame (0: one ray at a time, where packet_marching says no): 16 where the CPU has AVX-512 (half the
// instructions per sample of 8 lanes), unless set_packet_lanes sets it. But a 4 x 4 packet's step
// reads the cache lines of four rows of rays, and where successive pixels' rays lie 2 voxels
// or more apart across the volume's x lines (y and z) and the voxels a composite sample reads
// (records or values) exceed 64 MiB, more of its misses go to memory than a core keeps in
// flight: composite frames take 4 x 2 packets there. Measured on this project's 2-core VM
// (Sapphire Rapids), 16 lanes against 8 in one process (`LANES=16,8 raycast_driver`): the
// 512x512x300 CT at 256^2 (rays 3.1 voxels apart, 315 MB of records) 0.96x as fast, at 512^2
// 1.10x; the 512x512x28 CT (29 MB) 1.19x and 1.24x; MIP 1.36-1.41x on both.
int packet_lanes(const Frame& f, const RenderParams& params, const VolumeGrid& g) {
    const int set = g_packet_lanes.load(std::memory_order_relaxed);
    if (set == 1 || !packet_marching(g)) return 0;
#if defined(SHEARCAST_AVX512_DISPATCH)
    if (set == 8 || !cpu_has_avx512()) return 8;
    if (set == 16) return 16;
    if (params.mode != Mode::composite) return 16;
    const bool shaded = params.lighting.enabled || f.vg != nullptr;
    const double bytes = static_cast<double>(g.nx) * g.ny * g.nz *
                         (shaded ? (f.vp != nullptr ? 4.0 : 8.0) : 2.0);
    if (bytes <= 64.0 * 1048576.0) return 16;
    // The index-space step between neighbouring pixels' rays, at the volume's centre.
    double pixel = f.pixel_size;
    if (f.projection == Projection::perspective) {
        const Vec3 centre{0.5 * (g.nx - 1), 0.5 * (g.ny - 1), 0.5 * (g.nz - 1)};
        pixel = std::fabs(f.index_to_eye.apply(centre).z) / f.focal;
    }
    double across = 0.0;
    for (const Vec3& step : {Vec3{pixel, 0.0, 0.0}, Vec3{0.0, pixel, 0.0}}) {
        const Vec3 d = f.eye_to_index.apply_vector(step);
        across = std::max(across, std::hypot(d.y, d.z));
    }
    return across < 2.0 ? 16 : 8;
#else
    (void)f, (void)params, (void)g;
    return 8;
#endif
}

template <typename State, bool Skip, bool Wide>
void trace_pixel(const Frame& f, int px, int py, float out[4]) {
    Ray ray;
    if (!setup_ray(f, px, py, ray)) {
        out[0] = out[1] = out[2] = out[3] = 0.0f;
        return;
    }
#if defined(SHEARCAST_AVX2_DISPATCH)
    if constexpr (Wide) {
        march_avx2<State, Skip>(f, ray, out);
    } else
#endif
    {
        march<State, Skip, false>(f, ray, out);
    }
}

// Pixels (px, py) and (px + 1, py), their rays marched interleaved when both hit.
template <typename State, bool Skip, bool Wide>
void trace_pixel_pair(const Frame& f, int px, int py, float out[8]) {
    Ray r0, r1;
    const bool hit0 = setup_ray(f, px, py, r0), hit1 = setup_ray(f, px + 1, py, r1);
    if (!hit0 || !hit1) {
        float* outs[2] = {out, out + 4};
        const bool hits[2] = {hit0, hit1};
        const Ray* rays[2] = {&r0, &r1};
        for (int i = 0; i < 2; ++i) {
            if (!hits[i]) {
                outs[i][0] = outs[i][1] = outs[i][2] = outs[i][3] = 0.0f;
                continue;
            }
#if defined(SHEARCAST_AVX2_DISPATCH)
            if constexpr (Wide) {
                march_avx2<State, Skip>(f, *rays[i], outs[i]);
                continue;
            }
#endif
            march<State, Skip, false>(f, *rays[i], outs[i]);
        }
        return;
    }
#if defined(SHEARCAST_AVX2_DISPATCH)
    if constexpr (Wide) {
        march2_avx2<State, Skip>(f, r0, out, r1, out + 4);
        return;
    }
#endif
    march2<State, Skip, false>(f, r0, out, r1, out + 4);
}

template <typename State, bool Skip, bool Wide>
void render_tiles(const Frame& f, float* image, int threads) {
    for_each_tile(f, image, threads, [&](int x0, int y0, int x1, int y1) {
        for (int y = y0; y < y1; ++y) {
            float* row = image + 4 * (static_cast<std::size_t>(y) * f.width);
            int x = x0;
            for (; x + 1 < x1; x += 2) trace_pixel_pair<State, Skip, Wide>(f, x, y, row + 4 * x);
            if (x < x1) trace_pixel<State, Skip, Wide>(f, x, y, row + 4 * x);
        }
    });
}

// The frame's kernels, chosen once per frame.
struct Kernels {
    void (*tiles)(const Frame&, float*, int);
    void (*pixel)(const Frame&, int, int, float[4]);
};

template <typename State, bool Skip>
Kernels kernels(bool wide, int packets) {
    Kernels k{&render_tiles<State, Skip, false>, &trace_pixel<State, Skip, false>};
#if defined(SHEARCAST_AVX2_DISPATCH)
    if constexpr (State::kRecords != Records::none) {
        if (wide) k = {&render_tiles<State, Skip, true>, &trace_pixel<State, Skip, true>};
    }
#if defined(SHEARCAST_PACKET_DISPATCH)
    if constexpr (PacketState<State>::kPackets) {
        if (packets >= 8) k.tiles = &render_packets<State, Skip, 8>;
#if defined(SHEARCAST_AVX512_DISPATCH)
        if (packets >= 16) k.tiles = &render_packets<State, Skip, 16>;
#endif
    }
#endif
#endif
    (void)wide, (void)packets;
    return k;
}

template <typename State>
Kernels kernels(bool skip, bool wide, int packets = 0) {
    return skip ? kernels<State, true>(wide, packets) : kernels<State, false>(wide, packets);
}

// `packets`: composite, MIP and MinIP frames march that many rays at a time (0: one ray at
// a time; packet_lanes); `packed`: shaded composite frames without gradient opacity read the
// packed records.
Kernels select_kernels(Mode mode, bool skip, bool shade, bool gradient_opacity, bool wide,
                       int packets, bool packed) {
    switch (mode) {
        case Mode::composite:
            if (shade) {
                if (gradient_opacity) return kernels<CompositeRay<true, true, false>>(skip, wide, packets);
                return packed ? kernels<CompositeRay<true, false, true>>(skip, wide, packets)
                              : kernels<CompositeRay<true, false, false>>(skip, wide, packets);
            }
            return gradient_opacity ? kernels<CompositeRay<false, true, false>>(skip, wide, packets)
                                    : kernels<CompositeRay<false, false, false>>(skip, wide, packets);
        case Mode::mip: return kernels<ExtremumRay<true>>(skip, wide, packets);
        case Mode::minip: return kernels<ExtremumRay<false>>(skip, wide, packets);
        case Mode::average: return kernels<AverageRay, false>(wide, 0);
        case Mode::isosurface:
            return shade ? kernels<IsoRay<true>>(skip, wide) : kernels<IsoRay<false>>(skip, wide);
    }
    throw RenderError("unknown rendering mode");
}

// In place: d[b] = 0 for visible blocks, 255 otherwise, becomes the chessboard (L-infinity)
// distance in blocks to the nearest visible block, capped at 255. Two raster passes over the
// 26-neighbourhood split into its causal and anti-causal halves (Rosenfeld & Pfaltz 1966)
// are exact for this metric. Skipping by the cube of radius d - 1 (Cohen & Sheffer 1994,
// "proximity clouds") crosses large empty regions in a few jumps instead of one per block.
void chessboard_distance(std::uint8_t* d, int nx, int ny, int nz) {
    const long sy = nx, sz = static_cast<long>(nx) * ny;
    auto pass = [&](int dir) {
        const int k0 = dir > 0 ? 0 : nz - 1, j0 = dir > 0 ? 0 : ny - 1, i0 = dir > 0 ? 0 : nx - 1;
        for (int k = k0; k >= 0 && k < nz; k += dir) {
            for (int j = j0; j >= 0 && j < ny; j += dir) {
                for (int i = i0; i >= 0 && i < nx; i += dir) {
                    std::uint8_t* c = d + k * sz + j * sy + i;
                    if (*c == 0) continue;
                    int best = *c;
                    // Neighbours already visited in this pass: the previous slice (all 9),
                    // the previous row of this slice (3) and the previous voxel.
                    for (int dk = -1; dk <= 0; ++dk) {
                        const int kk = k + dir * dk;
                        if (kk < 0 || kk >= nz) continue;
                        for (int dj = -1; dj <= 1; ++dj) {
                            if (dk == 0 && dj > 0) break;
                            const int jj = j + dir * dj;
                            if (jj < 0 || jj >= ny) continue;
                            for (int di = -1; di <= 1; ++di) {
                                if (dk == 0 && dj == 0 && di >= 0) break;
                                const int ii = i + dir * di;
                                if (ii < 0 || ii >= nx) continue;
                                best = std::min(best, d[kk * sz + jj * sy + ii] + 1);
                            }
                        }
                    }
                    *c = static_cast<std::uint8_t>(std::min(best, 255));
                }
            }
        }
    };
    pass(+1);
    pass(-1);
}

// 1 for the visible blocks (distance 0) that have a block that is not visible among their
// 26 neighbours (blocks outside the grid count as visible): the visible blocks minus their
// 3 x 3 x 3 erosion, eroded one axis at a time.
std::vector<std::uint8_t> boundary_blocks(const std::uint8_t* d, const int n[3], int threads) {
    const int nx = n[0], ny = n[1], nz = n[2];
    const std::size_t sy = nx, sz = static_cast<std::size_t>(nx) * ny, count = sz * nz;
    std::vector<std::uint8_t> a(count), b(count);
    // One pass over the blocks, slice k by slice (each writes its own slice of the output).
    auto slices = [&](auto&& block) {
        parallel_for(nz, threads, [&](long k, int) {
            std::size_t i = static_cast<std::size_t>(k) * sz;
            for (int j = 0; j < ny; ++j) {
                for (int x = 0; x < nx; ++x, ++i) block(i, x, j, static_cast<int>(k));
            }
        });
    };
    // out = in eroded along `axis` (index stride `stride`).
    auto erode = [&](const std::vector<std::uint8_t>& in, std::vector<std::uint8_t>& out,
                     std::size_t stride, int axis) {
        slices([&](std::size_t i, int x, int j, int k) {
            const int c = axis == 0 ? x : (axis == 1 ? j : k);
            out[i] = in[i] & (c == 0 ? 1 : in[i - stride]) & (c == n[axis] - 1 ? 1 : in[i + stride]);
        });
    };
    slices([&](std::size_t i, int, int, int) { a[i] = d[i] == 0; });
    erode(a, b, 1, 0);
    erode(b, a, sy, 1);
    erode(a, b, sz, 2);
    slices([&](std::size_t i, int, int, int) { a[i] = d[i] == 0 && !b[i]; });
    return a;
}

// The boxes (block coordinates, inclusive) around the boundary blocks (`boundary`) of each
// group of group[0] x group[1] x group[2] blocks that has some, in ascending order of groups.
std::vector<RayCaster::BlockBox> boundary_boxes(const std::vector<std::uint8_t>& boundary,
                                                const int n[3], const int group[3]) {
    const int nx = n[0], ny = n[1], nz = n[2];
    const std::size_t sy = nx, sz = static_cast<std::size_t>(nx) * ny;
    std::vector<RayCaster::BlockBox> boxes;
    for (int k0 = 0; k0 < nz; k0 += group[2]) {
        for (int j0 = 0; j0 < ny; j0 += group[1]) {
            for (int x0 = 0; x0 < nx; x0 += group[0]) {
                RayCaster::BlockBox box{{nx, ny, nz}, {-1, -1, -1}};
                for (int k = k0; k < std::min(k0 + group[2], nz); ++k) {
                    for (int j = j0; j < std::min(j0 + group[1], ny); ++j) {
                        for (int x = x0; x < std::min(x0 + group[0], nx); ++x) {
                            if (!boundary[k * sz + j * sy + x]) continue;
                            const int c[3] = {x, j, k};
                            for (int e = 0; e < 3; ++e) {
                                box.lo[e] = std::min(box.lo[e], c[e]);
                                box.hi[e] = std::max(box.hi[e], c[e]);
                            }
                        }
                    }
                }
                if (box.hi[0] >= 0) boxes.push_back(box);
            }
        }
    }
    return boxes;
}

// Per pixel of a parallel frame: [enter[p], exit[p]] covers the ray parameter t of every
// point where pixel p's ray is inside a box of boundary blocks (+infinity, -infinity where
// it meets none). A block holds the cells [b * K, (b + 1) * K) per axis, so a sample in one
// of its cells lies in the box [b * K, (b + 1) * K] (widened by one voxel at the grid's
// faces, where samples clamp to the outer cells); each box, widened by kIntervalMargin, is
// projected onto the image: pixels whose ray centre lies within the bounding rectangle of
// its corners get the t range of its corners. Two parallel passes: the boxes' rectangles
// (into `rects`), then one band of image rows per thread, taking the rectangles that reach it.
// Minima and maxima do not depend on the order, so the result is the same for any thread
// count.
constexpr double kIntervalMargin = 0.05;  // voxels; far above the rounding of positions
constexpr int kIntervalBand = 32;          // the least image rows per item of the second pass
constexpr long kIntervalBoxes = 2048;      // boxes per item of the first pass
void ray_intervals(const Frame& f, const std::vector<RayCaster::BlockBox>& boxes,
                   std::vector<RayCaster::PixelRect>& rects, float* enter, float* exit,
                   int threads) {
    const Mat3& e = f.index_to_eye.linear;
    const int n[3] = {f.bx, f.by, f.bz};
    // Eye x, y to pixel coordinates (pixel centres at integers); eye z to t.
    const double to_px[3] = {1.0 / f.pixel_size, 1.0 / f.pixel_size, f.t_per_eye_z};
    const double px_off[3] = {0.5 * f.width - 0.5, 0.5 * f.height - 0.5, 0.0};
    const double w_max = f.width, h_max = f.height;
    rects.resize(boxes.size());
    const long count = static_cast<long>(boxes.size());
    // A box's faces along axis a lie at the low face of block c0 = box.lo[a] and the high face
    // of block c1 = box.hi[a]; a face's contribution to eye coordinate r is e[r][a] times its
    // position, so the per-block products are tabled once per frame: faces[2 r total + at[a]
    // + c] for the low face of block c, faces[(2 r + 1) total + at[a] + c] for its high face
    // (the corners' extremes along r are then the sums of the per-axis minima and maxima of
    // the two).
    thread_local std::vector<double> faces;
    std::size_t at[3] = {0, 0, 0};
    std::size_t total = 0;
    for (int a = 0; a < 3; ++a) {
        at[a] = total;
        total += static_cast<std::size_t>(n[a]);
    }
    faces.resize(6 * total);
    for (int r = 0; r < 3; ++r) {
        for (int a = 0; a < 3; ++a) {
            double* lo_face = faces.data() + (2 * r) * total + at[a];
            double* hi_face = faces.data() + (2 * r + 1) * total + at[a];
            for (int c = 0; c < n[a]; ++c) {
                lo_face[c] = e.m[r][a] * (c * f.block[a] - kIntervalMargin - (c == 0 ? 1.0 : 0.0));
                hi_face[c] = e.m[r][a] * ((c + 1) * f.block[a] + kIntervalMargin + (c == n[a] - 1 ? 1.0 : 0.0));
            }
        }
    }
    const double* fc = faces.data();  // the calling thread's (a worker's thread_local is another)
    parallel_for((count + kIntervalBoxes - 1) / kIntervalBoxes, threads, [&](long item, int) {
        const long end = std::min(count, (item + 1) * kIntervalBoxes);
        for (long i = item * kIntervalBoxes; i < end; ++i) {
            const RayCaster::BlockBox& box = boxes[static_cast<std::size_t>(i)];
            double r_lo[3], r_hi[3];
            for (int r = 0; r < 3; ++r) {
                double v_lo = f.index_to_eye.offset[r], v_hi = v_lo;
                for (int a = 0; a < 3; ++a) {
                    const double p = fc[(2 * r) * total + at[a] + static_cast<std::size_t>(box.lo[a])];
                    const double q = fc[(2 * r + 1) * total + at[a] + static_cast<std::size_t>(box.hi[a])];
                    v_lo += std::min(p, q);
                    v_hi += std::max(p, q);
                }
                r_lo[r] = v_lo * to_px[r] + px_off[r];
                r_hi[r] = v_hi * to_px[r] + px_off[r];
            }
            RayCaster::PixelRect& out = rects[static_cast<std::size_t>(i)];
            out.x0 = std::max(iceil(std::max(r_lo[0], -1.0)), 0);
            out.x1 = std::min(ifloor(std::min(r_hi[0], w_max)), f.width - 1);
            out.y0 = std::max(iceil(std::max(r_lo[1], -1.0)), 0);
            out.y1 = std::min(ifloor(std::min(r_hi[1], h_max)), f.height - 1);
            out.t0 = static_cast<float>(r_lo[2]);
            out.t1 = static_cast<float>(r_hi[2]);
        }
    });
    // One band of rows per thread (each band reads every rectangle), at least kIntervalBand
    // rows high.
    const int bands = std::max(1, std::min(resolve_threads(threads), f.height / kIntervalBand));
    const int band = (f.height + bands - 1) / bands;
    parallel_for(bands, threads, [&](long item, int) {
        const int y0 = static_cast<int>(item) * band;
        const int y1 = std::min(y0 + band, f.height) - 1;
        const std::size_t first = static_cast<std::size_t>(y0) * f.width;
        const std::size_t last = static_cast<std::size_t>(y1 + 1) * f.width;
        std::fill(enter + first, enter + last, std::numeric_limits<float>::infinity());
        std::fill(exit + first, exit + last, -std::numeric_limits<float>::infinity());
        for (const RayCaster::PixelRect& r : rects) {
            const int ya = std::max(r.y0, y0), yb = std::min(r.y1, y1);
            for (int y = ya; y <= yb; ++y) {
                float* en = enter + static_cast<std::size_t>(y) * f.width;
                float* ex = exit + static_cast<std::size_t>(y) * f.width;
                for (int x = r.x0; x <= r.x1; ++x) {
                    en[x] = r.t0 < en[x] ? r.t0 : en[x];
                    ex[x] = r.t1 > ex[x] ? r.t1 : ex[x];
                }
            }
        }
    });
}

// The records a frame's samples read: gradient opacity the exact gradient, other shaded
// composite and isosurface frames the packed records where the values fit them.
// The records of frames that read them: the exact ones for gradient opacity or values
// beyond the packed records' 12 bits, else the packed ones.
Records shaded_records(bool gradient_opacity, bool packable) {
    return gradient_opacity || !packable ? Records::gradients : Records::packed;
}

Records records_needed(const RenderParams& p, const TransferTable& t, bool packable) {
    const bool composite = p.mode == Mode::composite, iso = p.mode == Mode::isosurface;
    const bool gradient_opacity = composite && t.has_gradient_opacity();
    if (gradient_opacity || ((composite || iso) && p.lighting.enabled)) {
        return shaded_records(gradient_opacity, packable);
    }
    return Records::none;
}

}  // namespace

int set_packet_lanes(int lanes) {
    if (lanes != 0 && lanes != 1 && lanes != 8 && lanes != 16) {
        throw ParameterError("packet lanes must be 0 (automatic), 1, 8 or 16, got " + std::to_string(lanes));
    }
    return g_packet_lanes.exchange(lanes);
}

RayCaster::RayCaster(VolumeGrid grid, Affine3 index_to_world, double value_scale, int threads)
    : grid_(grid), index_to_world_(index_to_world), value_scale_(value_scale) {
    grid_.validate();
    const Mat3& l = index_to_world_.linear;
    for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) {
            if (!std::isfinite(l.m[r][c])) throw VolumeError("index_to_world must be finite");
        }
        if (!std::isfinite(index_to_world_.offset[r])) {
            throw VolumeError("index_to_world must be finite");
        }
    }
    if (std::fabs(l.determinant()) < 1e-12) throw VolumeError("index_to_world is singular");
    if (!(value_scale > 0.0) || !std::isfinite(value_scale)) {
        throw ParameterError("value_scale must be finite and positive, got " +
                             std::to_string(value_scale));
    }
    // Min-max blocks, dilated by one voxel, for empty-space skipping: about kBlock voxels of
    // the smallest spacing along every axis (raycast.hpp).
    double spacing[3], smallest = 0.0;
    for (int a = 0; a < 3; ++a) {
        spacing[a] = length(Vec3{l.m[0][a], l.m[1][a], l.m[2][a]});
        smallest = a == 0 ? spacing[a] : std::min(smallest, spacing[a]);
    }
    for (int a = 0; a < 3; ++a) {
        int edge = 1;
        while (edge < kBlock && 2.0 * edge * spacing[a] <= kBlock * smallest * (1.0 + 1e-9)) {
            edge *= 2;
        }
        block_[a] = edge;
        // Boxes of boundary blocks group two blocks along axes where a block is about
        // kBlock voxels of the smallest spacing, one where it is already longer.
        group_[a] = edge * spacing[a] <= kBlock * smallest * (1.0 + 1e-9) ? kGroup : 1;
    }
    block_mm_ = kBlock * smallest;
    bx_ = (grid_.nx + block_[0] - 1) / block_[0];
    by_ = (grid_.ny + block_[1] - 1) / block_[1];
    bz_ = (grid_.nz + block_[2] - 1) / block_[2];
    const std::size_t blocks = static_cast<std::size_t>(bx_) * by_ * bz_;
    block_min_.resize(blocks + 1);  // + 1: march_extremum gathers 32-bit words of them
    block_max_.resize(blocks + 1);
    block_distance_.resize(blocks + 3);  // + 3: march_composite gathers 32-bit words of it
    minmax_blocks(grid_.data, grid_.nz, grid_.ny, grid_.nx, block_[2], block_[1], block_[0],
                  block_min_.data(), block_max_.data(), threads);
    // The blocks' maxima cover every voxel: whether the values fit the packed records.
    packable_ = *std::max_element(block_max_.begin(), block_max_.begin() + static_cast<long>(blocks)) <=
                kPackedMaxValue;
}

RayCaster::~RayCaster() = default;

void RayCaster::set_transfer(const TransferTable& table) {
    if (table.entries() < 2) throw ParameterError("transfer table is empty");
    std::lock_guard<std::mutex> lock(mutex_);
    table_ = table;
    has_table_ = true;
    ++table_generation_;  // the block visibility must be recomputed
}

void RayCaster::ensure_gradients(int threads) {
    if (!gradients_) {
        gradients_ = std::make_unique<GradientField>(
            compute_gradients(grid_, index_to_world_.linear, value_scale_, threads,
                              /*with_values=*/true));
    }
}

void RayCaster::ensure_packed(int threads) {
    if (!packed_) {
        packed_ = std::make_unique<PackedGradientField>(
            compute_packed_gradients(grid_, index_to_world_.linear, value_scale_, threads));
    }
}

void RayCaster::prepare_gradients(int threads) {
    std::lock_guard<std::mutex> lock(mutex_);
    const bool gradient_opacity = has_table_ && table_.has_gradient_opacity();
    if (shaded_records(gradient_opacity, packable_) == Records::gradients) {
        ensure_gradients(threads);
    } else {
        ensure_packed(threads);
    }
}

std::size_t RayCaster::gradient_bytes() const {
    return (gradients_ ? gradients_->bytes() : 0) + (packed_ ? packed_->bytes() : 0);
}

std::size_t RayCaster::memory_bytes() const {
    return (block_min_.size() + block_max_.size()) * sizeof(std::uint16_t) +
           block_distance_.size() +
           (boundary_boxes_[0].size() + boundary_boxes_[1].size()) * sizeof(BlockBox) +
           gradient_bytes();
}

void RayCaster::setup_frame(const ViewSpec& view, const RenderParams& params, Frame& f) {
    view.validate();
    params.validate();
    if (!has_table_) throw RenderError("no transfer table: call set_transfer before render");

    // Geometry: eye -> index, and the direction of parallel rays at 1 mm per unit t.
    f.projection = view.projection;
    f.width = view.width;
    f.height = view.height;
    f.pixel_size = view.pixel_size;
    f.focal = view.focal;
    f.step = params.step;
    f.eye_to_index = view.index_to_eye.inverse();
    f.index_to_eye = view.index_to_eye;
    f.eye_to_world = index_to_world_.linear * f.eye_to_index.linear;
    const Vec3 z_eye{0.0, 0.0, 1.0};
    f.t_per_eye_z = length(f.eye_to_world * z_eye);
    f.parallel_dir = (1.0 / f.t_per_eye_z) * f.eye_to_index.apply_vector(z_eye);
    const Vec3 parallel_delta = params.step * f.parallel_dir;
    for (int a = 0; a < 3; ++a) {
        f.parallel_step[a] = static_cast<float>(parallel_delta[a]);
        f.parallel_inv_step[a] = inverse_step(f.parallel_step[a]);
    }
    const int n[3] = {grid_.nx, grid_.ny, grid_.nz};
    for (int a = 0; a < 3; ++a) {
        // The box between voxel centres; a one-voxel axis is a one-voxel slab (raycast.hpp).
        f.lo[a] = std::max(volume_box_lo(n[a]), params.crop[2 * a]);
        f.hi[a] = std::min(volume_box_hi(n[a]), params.crop[2 * a + 1]);
        if (f.lo[a] > f.hi[a]) f.empty = true;
    }
    f.planes = params.clip_planes;
    // Guard the lattice: a step so small that one ray would take billions of samples.
    double diag = 0.0;
    for (int a = 0; a < 3; ++a) diag += static_cast<double>(n[a]) * n[a];
    double max_len = 0.0;
    for (int c = 0; c < 3; ++c) {
        Vec3 col{index_to_world_.linear.m[0][c], index_to_world_.linear.m[1][c],
                 index_to_world_.linear.m[2][c]};
        max_len = std::max(max_len, length(col));
    }
    if (std::sqrt(diag) * max_len / params.step > 1e8) {
        throw ParameterError("step " + std::to_string(params.step) +
                             " mm is too small for this volume (more than 1e8 samples per ray)");
    }

    // Classification, shading and the kernels' flags.
    f.sampler = Sampler(grid_);
    if (!corrected_ || corrected_->generation != table_generation_ || corrected_->step != params.step) {
        auto c = std::make_unique<Corrected>();
        c->table = table_.corrected(params.step);
        const float* rgba = c->table.rgba();
        c->segment_visible.resize(static_cast<std::size_t>(c->table.entries()) - 1);
        c->transparent_below = std::numeric_limits<float>::infinity();
        for (std::size_t e = c->segment_visible.size(); e-- > 0;) {
            c->segment_visible[e] = rgba[4 * e + 3] > 0.0f || rgba[4 * e + 7] > 0.0f;
            if (c->segment_visible[e]) c->transparent_below = static_cast<float>(e);
        }
        // Clamping maps scaled values below 0 to segment 0, so segment 0 allows no shortcut.
        if (c->transparent_below == 0.0f) c->transparent_below = -std::numeric_limits<float>::infinity();
        c->generation = table_generation_;
        c->step = params.step;
        corrected_ = std::move(c);
    }
    f.corrected = &corrected_->table;
    f.segment_visible = corrected_->segment_visible.data();
    f.transparent_below = corrected_->transparent_below;
    f.raw = &table_;
    f.shading = ShadingSetup(params.lighting);
    f.max_ray_opacity = static_cast<float>(params.max_ray_opacity);
    f.iso = params.iso_value;
    const Records records = records_needed(params, table_, packable_);
    if (records == Records::gradients) {
        ensure_gradients(params.threads);
        f.vg = gradients_->g.data();
        for (int c = 1; c < 4; ++c) f.gradient_scale[c] = gradients_->scale;
    } else if (records == Records::packed) {
        ensure_packed(params.threads);
        f.vp = packed_->r.data();
        for (int c = 1; c < 4; ++c) f.gradient_scale[c] = packed_->scale;
    }

    // Min-max blocks: which are visible under this table (or threshold), unless known
    // from an earlier frame.
    f.bx = bx_;
    f.by = by_;
    f.bz = bz_;
    for (int a = 0; a < 3; ++a) {
        f.block[a] = block_[a];
        f.inv_block[a] = 1.0f / static_cast<float>(block_[a]);
        f.last_block[a] = static_cast<float>((a == 0 ? bx_ : a == 1 ? by_ : bz_) - 1);
    }
    f.block_min = block_min_.data();
    f.block_max = block_max_.data();
    f.distance = block_distance_.data();
    if (params.empty_space_skipping &&
        (params.mode == Mode::composite || params.mode == Mode::isosurface)) {
        const bool iso = params.mode == Mode::isosurface;
        const VisibilityKey key{table_generation_, params.mode, iso ? params.iso_value : 0.0f};
        if (!has_visibility_ || !(key == visibility_key_)) {
            has_visibility_ = false;  // stays false if the computation throws
            const long plane = static_cast<long>(bx_) * by_;
            parallel_for(bz_, params.threads, [&](long kb, int) {
                for (long b = kb * plane; b < (kb + 1) * plane; ++b) {
                    const bool visible = iso ? static_cast<float>(block_max_[b]) >= f.iso
                                             : table_.any_visible(block_min_[b], block_max_[b]);
                    block_distance_[b] = visible ? 0 : 255;
                }
            });
            chessboard_distance(block_distance_.data(), bx_, by_, bz_);
            const int blocks[3] = {bx_, by_, bz_};
            const std::vector<std::uint8_t> boundary =
                boundary_blocks(block_distance_.data(), blocks, params.threads);
            const int coarse[3] = {2 * group_[0], 2 * group_[1], 2 * group_[2]};
            boundary_boxes_[0] = boundary_boxes(boundary, blocks, group_);
            boundary_boxes_[1] = boundary_boxes(boundary, blocks, coarse);
            visibility_key_ = key;
            has_visibility_ = true;
        }
    }
}

void RayCaster::render(const ViewSpec& view, const RenderParams& params, float* out) {
    if (out == nullptr) throw ParameterError("output image is null");
    std::lock_guard<std::mutex> lock(mutex_);
    draw(view, params, out, nullptr);
}

void RayCaster::render_rgba8(const ViewSpec& view, const RenderParams& params, std::uint8_t* out8) {
    if (out8 == nullptr) throw ParameterError("output image is null");
    view.validate();
    std::lock_guard<std::mutex> lock(mutex_);
    const std::size_t floats = 4 * static_cast<std::size_t>(view.width) * view.height;
    if (float_image_.size() < floats) float_image_.resize(floats);
    // Kept for the next frames up to kKeptFloats (a 2048^2 frame): a one-off poster-sized
    // frame does not leave its scratch resident in the renderer.
    constexpr std::size_t kKeptFloats = std::size_t{4} << 22;
    struct Trim {
        std::vector<float>& v;
        ~Trim() {
            if (v.size() > kKeptFloats) std::vector<float>().swap(v);
        }
    } trim{float_image_};
    draw(view, params, float_image_.data(), out8);
}

void RayCaster::draw(const ViewSpec& view, const RenderParams& params, float* out, std::uint8_t* out8) {
    Frame f;
    setup_frame(view, params, f);
    const std::size_t pixels = static_cast<std::size_t>(f.width) * f.height;
    const Compositor compositor(params.background);
    if (f.empty) {
        if (out8 != nullptr) {
            compositor.fill(pixels, out8);
        } else {
            std::fill(out, out + 4 * pixels, 0.0f);
        }
        return;
    }
    f.compositor = &compositor;
    f.out8 = out8;
    const Kernels k = select_kernels(params.mode, params.empty_space_skipping,
                                     params.lighting.enabled, table_.has_gradient_opacity(),
                                     wide_interpolation(grid_),
                                     packet_lanes(f, params, grid_),
                                     f.vp != nullptr);
    if (params.empty_space_skipping && f.projection == Projection::parallel &&
        (params.mode == Mode::composite || params.mode == Mode::isosurface)) {
        enter_.resize(pixels);
        exit_.resize(pixels);
        // Boxes of about two pixels or more: fewer, larger boxes where blocks are small in
        // the image (the pass's cost is mostly per box; larger boxes leave wider intervals).
        const bool coarse = block_mm_ < 2.0 * view.pixel_size;
        ray_intervals(f, boundary_boxes_[coarse ? 1 : 0], rects_, enter_.data(), exit_.data(),
                      params.threads);
        f.enter = enter_.data();
        f.exit = exit_.data();
    }
    k.tiles(f, out, params.threads);
}

void RayCaster::render_pixel(const ViewSpec& view, const RenderParams& params, int px, int py,
                             float out[4]) {
    std::lock_guard<std::mutex> lock(mutex_);
    Frame f;
    setup_frame(view, params, f);
    if (px < 0 || py < 0 || px >= f.width || py >= f.height) {
        throw ParameterError("pixel (" + std::to_string(px) + ", " + std::to_string(py) +
                             ") is outside the image");
    }
    if (f.empty) {
        out[0] = out[1] = out[2] = out[3] = 0.0f;
        return;
    }
    const Kernels k = select_kernels(params.mode, params.empty_space_skipping,
                                     params.lighting.enabled, table_.has_gradient_opacity(),
                                     wide_interpolation(grid_), 0, f.vp != nullptr);
    k.pixel(f, px, py, out);
}

}  // namespace shearcast
