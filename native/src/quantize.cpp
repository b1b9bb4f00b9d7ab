// SPDX-License-Identifier: BSD-3-Clause
#include "shearcast/quantize.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>
#include <string>
#include <type_traits>
#include <vector>

#include "shearcast/error.hpp"
#include "shearcast/parallel.hpp"

namespace shearcast {

namespace {

// Work is split into fixed chunks of voxels, not slices (a one-slice 4096^2 image still
// uses every thread) and not per thread (the chunks, and so the result, never depend on the
// thread count).
constexpr std::size_t kChunk = std::size_t{1} << 18;

constexpr double kLevels = 65535.0;  // the largest code

// GCC/Clang vector extensions (as in compose.cpp and warp.cpp), which compile to plain SSE2
// on x86-64 without -march flags. The compiler does not vectorize the scalar loops itself
// (float min/max reductions and clipping selects need -ffast-math), and they were 5-10x
// slower on a 512x512x300 float32 volume.
template <typename T, int N>
struct Packet {
    typedef T type __attribute__((vector_size(N * sizeof(T))));
};

// Pass 1 works on one SSE register of T at a time.
template <typename T>
using Lanes = typename Packet<T, 16 / static_cast<int>(sizeof(T))>::type;

// Pass 2 converts 4 values at a time through double.
constexpr int kWrite = 4;
typedef double Double4 __attribute__((vector_size(4 * sizeof(double))));
typedef std::int32_t Int4 __attribute__((vector_size(4 * sizeof(std::int32_t))));
typedef std::uint16_t Code4 __attribute__((vector_size(4 * sizeof(std::uint16_t))));

template <typename V, typename T>
inline V load(const T* p) {
    V v;
    std::memcpy(&v, p, sizeof v);
    return v;
}

// Four values starting at p as doubles (a macro-like helper kept inline at each use: a
// function returning a 32-byte vector would change its ABI without AVX).
#define SHEARCAST_LOAD_DOUBLE4(T, p, out)                                       \
    do {                                                                        \
        typename Packet<T, kWrite>::type raw_;                                  \
        std::memcpy(&raw_, (p), sizeof raw_);                                   \
        (out) = __builtin_convertvector(raw_, Double4);                         \
    } while (0)

inline void store_codes(std::uint16_t* q, Int4 codes) {
    const Code4 c = __builtin_convertvector(codes, Code4);
    std::memcpy(q, &c, sizeof c);
}

// What pass 1 finds in one chunk.
template <typename T>
struct ChunkScan {
    T lo = std::numeric_limits<T>::max();
    T hi = std::numeric_limits<T>::lowest();
    std::size_t nonfinite = 0;
    bool integral = true;  // every value is an integer (floats only; integers always are)
};

template <typename T>
ChunkScan<T> scan_chunk(const T* p, std::size_t n) {
    using V = Lanes<T>;
    constexpr int W = 16 / static_cast<int>(sizeof(T));
    ChunkScan<T> s;
    V lo = V{} + s.lo, hi = V{} + s.hi;
    std::size_t i = 0;
    if constexpr (std::is_floating_point_v<T>) {
        // Masks (all bits set = true) that stay set while every value is finite and an
        // integer. |v| <= max is false for NaN and infinities. From 2^(digits - 1) up every
        // float is an integer; below, adding and subtracting that power of two rounds |v| to
        // the nearest integer, which equals |v| exactly when it is one.
        using M = decltype(V{} < V{});  // the matching integer vector
        constexpr T big = static_cast<T>(std::uint64_t{1} << (std::numeric_limits<T>::digits - 1));
        const M magnitude_bits = M{} + std::numeric_limits<decltype(M{}[0])>::max();
        M finite = ~M{}, integral = ~M{};
        for (; i + W <= n; i += W) {
            const V v = load<V>(p + i);
            lo = v < lo ? v : lo;
            hi = v > hi ? v : hi;
            const V a = reinterpret_cast<V>(reinterpret_cast<M>(v) & magnitude_bits);  // |v|
            finite &= a <= std::numeric_limits<T>::max();
            integral &= (a >= big) | ((a + big) - big == a);
        }
        bool all_finite = true;
        for (int l = 0; l < W; ++l) {
            all_finite = all_finite && finite[l] != 0;
            s.integral = s.integral && integral[l] != 0;
        }
        for (std::size_t k = i; k < n; ++k) {
            const T a = std::fabs(p[k]);
            all_finite = all_finite && std::isfinite(p[k]);
            s.integral = s.integral && (a >= big || (a + big) - big == a);
        }
        if (!all_finite) {
            // Rare (the volume is an error then): count the non-finite values one by one.
            for (std::size_t k = 0; k < n; ++k) s.nonfinite += !std::isfinite(p[k]);
        }
    } else {
        for (; i + W <= n; i += W) {
            const V v = load<V>(p + i);
            lo = v < lo ? v : lo;
            hi = v > hi ? v : hi;
        }
    }
    for (int l = 0; l < W; ++l) {
        s.lo = std::min(s.lo, lo[l]);
        s.hi = std::max(s.hi, hi[l]);
    }
    for (; i < n; ++i) {
        s.lo = p[i] < s.lo ? p[i] : s.lo;
        s.hi = p[i] > s.hi ? p[i] : s.hi;
    }
    return s;
}

// q = v - vmin for integer-valued data spanning at most 65536 levels, computed as the
// reference (numpy) did for each type.
template <typename T>
void write_exact(const T* p, std::size_t n, std::uint16_t* q, T lo, double vmin) {
    std::size_t i = 0;
    if constexpr (std::is_floating_point_v<T> || std::is_same_v<T, std::uint64_t>) {
        // In double (numpy promoted these to float64): v - vmin is an integer in [0, 65535],
        // exact because both are integers within 65535 of each other.
        for (; i + kWrite <= n; i += kWrite) {
            Double4 v;
            SHEARCAST_LOAD_DOUBLE4(T, p + i, v);
            store_codes(q + i, __builtin_convertvector(v - vmin, Int4));
        }
        for (; i < n; ++i) {
            q[i] = static_cast<std::uint16_t>(
                static_cast<std::int32_t>(static_cast<double>(p[i]) - vmin));
        }
    } else if constexpr (std::is_same_v<T, std::int64_t>) {
        // v - int64(vmin) modulo 2^16: beyond 2^53 vmin is the minimum rounded to a double,
        // which the reference subtracted as is. vmin < 2^63 here (else the volume would be
        // constant in double), so the conversion is defined.
        const auto w = static_cast<std::uint64_t>(static_cast<std::int64_t>(vmin));
        for (; i < n; ++i) q[i] = static_cast<std::uint16_t>(static_cast<std::uint64_t>(p[i]) - w);
    } else {
        // Up to 32 bits vmin is the minimum exactly; unsigned arithmetic modulo 2^32 gives the
        // difference, which fits 16 bits (the compiler vectorizes this loop itself).
        (void)vmin;
        const auto w = static_cast<std::uint32_t>(lo);
        for (; i < n; ++i) q[i] = static_cast<std::uint16_t>(static_cast<std::uint32_t>(p[i]) - w);
    }
}

// q = clip(rint((v - vmin) / scale), 0, 65535): 65536 uniform levels, rounded half to even.
template <typename T>
void write_scaled(const T* p, std::size_t n, std::uint16_t* q, double vmin, double scale) {
    // x = (v - vmin) / scale lies in [0, 65535 + a few ulps]: double(v) >= vmin =
    // double(min) as rounding is monotonic, and fl(v - vmin) <= R = fl(vmax - vmin) while
    // R / fl(R / 65535) <= 65535 (1 + 2^-52). So rint(x) is in [0, 65535] and numpy's clip
    // never acts; adding and subtracting 2^52 is rint for x in [0, 2^52) (round half to
    // even, like numpy's, in the current rounding mode) without a libm call. A division,
    // not a multiplication by 1 / scale: the same rounding as numpy. The scalar tail keeps
    // the clip, as cheap insurance for the rounding argument.
    constexpr double round_bias = 0x1p52;
    std::size_t i = 0;
    for (; i + kWrite <= n; i += kWrite) {
        Double4 v;
        SHEARCAST_LOAD_DOUBLE4(T, p + i, v);
        const Double4 x = (v - vmin) / scale;
        store_codes(q + i, __builtin_convertvector((x + round_bias) - round_bias, Int4));
    }
    for (; i < n; ++i) {
        const double x = (static_cast<double>(p[i]) - vmin) / scale;
        const double c = x > 0.0 ? (x < kLevels ? x : kLevels) : 0.0;
        q[i] = static_cast<std::uint16_t>(static_cast<std::int32_t>((c + round_bias) - round_bias));
    }
}

#undef SHEARCAST_LOAD_DOUBLE4

std::string non_finite_message(std::size_t bad) {
    return "volume has " + std::to_string(bad) + " non-finite voxel" + (bad != 1 ? "s" : "") +
           " (NaN or infinity); replace them first, e.g. with numpy.nan_to_num";
}

}  // namespace

template <typename T>
Quantization quantize(const T* data, std::size_t count, std::uint16_t* q, int threads) {
    if (count == 0) throw VolumeError("volume must not be empty");
    const long chunks = static_cast<long>((count + kChunk - 1) / kChunk);
    auto chunk_span = [&](long c) {
        const std::size_t begin = static_cast<std::size_t>(c) * kChunk;
        return std::make_pair(begin, std::min(count, begin + kChunk) - begin);
    };

    // Pass 1: range, finiteness and integrality, one partial result per chunk.
    std::vector<ChunkScan<T>> scans(static_cast<std::size_t>(chunks));
    parallel_for(chunks, threads, [&](long c, int) {
        const auto [begin, n] = chunk_span(c);
        scans[static_cast<std::size_t>(c)] = scan_chunk(data + begin, n);
    });
    ChunkScan<T> all;
    for (const ChunkScan<T>& s : scans) {
        all.lo = std::min(all.lo, s.lo);
        all.hi = std::max(all.hi, s.hi);
        all.nonfinite += s.nonfinite;
        all.integral = all.integral && s.integral;
    }
    if (all.nonfinite > 0) throw VolumeError(non_finite_message(all.nonfinite));

    // Choose the quantization from the extremes as doubles.
    const double vmin = static_cast<double>(all.lo), vmax = static_cast<double>(all.hi);
    Quantization r;
    r.value_offset = vmin;
    enum class Kind { constant, exact, scaled } kind;
    if (vmax == vmin) {
        kind = Kind::constant;  // one level, exactly, integral or not
    } else if (all.integral && vmax - vmin <= kLevels) {
        kind = Kind::exact;  // one code per integer value
    } else {
        const double range = vmax - vmin;
        if (!std::isfinite(range)) {
            std::ostringstream s;
            s << "volume's value range [" << vmin << ", " << vmax
              << "] is wider than a double can hold; rescale it first";
            throw VolumeError(s.str());
        }
        kind = Kind::scaled;
        r.value_scale = range / kLevels;
        r.exact = false;
    }
    r.q_max = std::max(1.0, (vmax - vmin) / r.value_scale);

    // Pass 2: the codes.
    const double scale = r.value_scale;
    const T lo = all.lo;
    parallel_for(chunks, threads, [&](long c, int) {
        const auto [begin, n] = chunk_span(c);
        std::uint16_t* out = q + begin;
        switch (kind) {
            case Kind::constant: std::memset(out, 0, n * sizeof(std::uint16_t)); break;
            case Kind::exact: write_exact(data + begin, n, out, lo, vmin); break;
            case Kind::scaled: write_scaled(data + begin, n, out, vmin, scale); break;
        }
    });
    return r;
}

#define SHEARCAST_INSTANTIATE_QUANTIZE(T) \
    template Quantization quantize<T>(const T*, std::size_t, std::uint16_t*, int);

SHEARCAST_INSTANTIATE_QUANTIZE(std::uint8_t)
SHEARCAST_INSTANTIATE_QUANTIZE(std::int8_t)
SHEARCAST_INSTANTIATE_QUANTIZE(std::uint16_t)
SHEARCAST_INSTANTIATE_QUANTIZE(std::int16_t)
SHEARCAST_INSTANTIATE_QUANTIZE(std::uint32_t)
SHEARCAST_INSTANTIATE_QUANTIZE(std::int32_t)
SHEARCAST_INSTANTIATE_QUANTIZE(std::uint64_t)
SHEARCAST_INSTANTIATE_QUANTIZE(std::int64_t)
SHEARCAST_INSTANTIATE_QUANTIZE(float)
SHEARCAST_INSTANTIATE_QUANTIZE(double)

}  // namespace shearcast
