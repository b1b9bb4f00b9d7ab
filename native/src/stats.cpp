// SPDX-License-Identifier: BSD-3-Clause
#include "shearcast/stats.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <type_traits>

#include "shearcast/error.hpp"
#include "shearcast/parallel.hpp"

namespace shearcast {

namespace {

template <typename T>
inline bool is_finite_value(T v) {
    if constexpr (std::is_floating_point_v<T>) {
        return std::isfinite(v);
    } else {
        (void)v;
        return true;
    }
}

// Work is split into fixed chunks (independent of the thread count) so that every
// reduction adds up the same partial results in the same order.
constexpr std::size_t kChunk = std::size_t{1} << 20;

}  // namespace

template <typename T>
ValueRange value_range(const T* data, std::size_t count, int threads) {
    if (count == 0) throw VolumeError("value_range: the volume is empty");
    const long chunks = static_cast<long>((count + kChunk - 1) / kChunk);
    std::vector<double> lo(chunks, std::numeric_limits<double>::infinity());
    std::vector<double> hi(chunks, -std::numeric_limits<double>::infinity());
    std::vector<std::size_t> bad(chunks, 0);
    parallel_for(chunks, threads, [&](long c, int) {
        const std::size_t begin = static_cast<std::size_t>(c) * kChunk;
        const std::size_t end = std::min(count, begin + kChunk);
        T mn = std::numeric_limits<T>::max();
        T mx = std::numeric_limits<T>::lowest();
        std::size_t nonfinite = 0;
        for (std::size_t n = begin; n < end; ++n) {
            const T v = data[n];
            if (!is_finite_value(v)) {
                ++nonfinite;
                continue;
            }
            mn = std::min(mn, v);
            mx = std::max(mx, v);
        }
        if (nonfinite < end - begin) {
            lo[c] = static_cast<double>(mn);
            hi[c] = static_cast<double>(mx);
        }
        bad[c] = nonfinite;
    });
    ValueRange r;
    r.min = *std::min_element(lo.begin(), lo.end());
    r.max = *std::max_element(hi.begin(), hi.end());
    for (auto b : bad) r.nan_count += b;
    if (r.nan_count == count) throw VolumeError("value_range: the volume holds no finite value");
    return r;
}

template <typename T>
std::vector<std::uint64_t> histogram(const T* data, std::size_t count, double lo, double hi,
                                     int bins, int threads) {
    if (bins <= 0 || bins > (1 << 24)) {
        throw ParameterError("histogram: bins must be in 1..16777216, got " + std::to_string(bins));
    }
    if (!std::isfinite(lo) || !std::isfinite(hi) || !(hi >= lo)) {
        throw ParameterError("histogram: range must be finite with hi >= lo");
    }
    const long chunks = static_cast<long>((count + kChunk - 1) / kChunk);
    std::vector<std::vector<std::uint64_t>> partial(static_cast<std::size_t>(chunks));
    const double scale = hi > lo ? bins / (hi - lo) : 0.0;
    parallel_for(chunks, threads, [&](long c, int) {
        auto& h = partial[static_cast<std::size_t>(c)];
        h.assign(static_cast<std::size_t>(bins), 0);
        const std::size_t begin = static_cast<std::size_t>(c) * kChunk;
        const std::size_t end = std::min(count, begin + kChunk);
        for (std::size_t n = begin; n < end; ++n) {
            const T v = data[n];
            if (!is_finite_value(v)) continue;
            double b = (static_cast<double>(v) - lo) * scale;
            long bi = static_cast<long>(std::floor(b));
            bi = std::clamp(bi, 0L, static_cast<long>(bins - 1));
            ++h[static_cast<std::size_t>(bi)];
        }
    });
    std::vector<std::uint64_t> total(static_cast<std::size_t>(bins), 0);
    for (const auto& h : partial) {
        for (std::size_t b = 0; b < h.size(); ++b) total[b] += h[b];
    }
    return total;
}

template <typename T>
void minmax_blocks(const T* data, int nz, int ny, int nx, int block, T* out_min, T* out_max,
                   int threads) {
    minmax_blocks(data, nz, ny, nx, block, block, block, out_min, out_max, threads);
}

template <typename T>
void minmax_blocks(const T* data, int nz, int ny, int nx, int block_z, int block_y, int block_x,
                   T* out_min, T* out_max, int threads) {
    if (nz <= 0 || ny <= 0 || nx <= 0) throw VolumeError("minmax_blocks: empty volume");
    for (const int block : {block_z, block_y, block_x}) {
        if (block <= 0 || block > 4096) {
            throw ParameterError("minmax_blocks: block must be in 1..4096, got " +
                                 std::to_string(block));
        }
    }
    const int bz = (nz + block_z - 1) / block_z, by = (ny + block_y - 1) / block_y,
              bx = (nx + block_x - 1) / block_x;
    const std::size_t sy = static_cast<std::size_t>(nx), sz = sy * static_cast<std::size_t>(ny);
    // One item per (block z, block y) row of blocks: the min and max of each x column over
    // the row's dilated (z, y) range first (whole rows, contiguous), then per block over its
    // dilated range of columns.
    parallel_for(static_cast<long>(bz) * by, threads, [&](long item, int) {
        const int kb = static_cast<int>(item / by), jb = static_cast<int>(item % by);
        const int k0 = std::max(0, kb * block_z - 1), k1 = std::min(nz, (kb + 1) * block_z + 1);
        const int j0 = std::max(0, jb * block_y - 1), j1 = std::min(ny, (jb + 1) * block_y + 1);
        std::vector<T> col_min(static_cast<std::size_t>(nx), std::numeric_limits<T>::max());
        std::vector<T> col_max(static_cast<std::size_t>(nx), std::numeric_limits<T>::lowest());
        T* cmn = col_min.data();
        T* cmx = col_max.data();
        for (int k = k0; k < k1; ++k) {
            for (int j = j0; j < j1; ++j) {
                const T* row = data + static_cast<std::size_t>(k) * sz + j * sy;
                for (int i = 0; i < nx; ++i) {
                    cmn[i] = std::min(cmn[i], row[i]);
                    cmx[i] = std::max(cmx[i], row[i]);
                }
            }
        }
        for (int ib = 0; ib < bx; ++ib) {
            const int i0 = std::max(0, ib * block_x - 1);
            const int i1 = std::min(nx, (ib + 1) * block_x + 1);
            T mn = std::numeric_limits<T>::max();
            T mx = std::numeric_limits<T>::lowest();
            for (int i = i0; i < i1; ++i) {
                mn = std::min(mn, cmn[i]);
                mx = std::max(mx, cmx[i]);
            }
            const std::size_t o = (static_cast<std::size_t>(kb) * by + jb) * bx + ib;
            out_min[o] = mn;
            out_max[o] = mx;
        }
    });
}

#define SHEARCAST_INSTANTIATE_STATS(T)                                                       \
    template ValueRange value_range<T>(const T*, std::size_t, int);                          \
    template std::vector<std::uint64_t> histogram<T>(const T*, std::size_t, double, double, \
                                                     int, int);                              \
    template void minmax_blocks<T>(const T*, int, int, int, int, T*, T*, int);            \
    template void minmax_blocks<T>(const T*, int, int, int, int, int, int, T*, T*, int);

SHEARCAST_INSTANTIATE_STATS(std::uint8_t)
SHEARCAST_INSTANTIATE_STATS(std::int8_t)
SHEARCAST_INSTANTIATE_STATS(std::uint16_t)
SHEARCAST_INSTANTIATE_STATS(std::int16_t)
SHEARCAST_INSTANTIATE_STATS(std::int32_t)
SHEARCAST_INSTANTIATE_STATS(std::uint32_t)
SHEARCAST_INSTANTIATE_STATS(float)
SHEARCAST_INSTANTIATE_STATS(double)

}  // namespace shearcast
