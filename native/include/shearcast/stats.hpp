// SPDX-License-Identifier: BSD-3-Clause
// Volume statistics used by `shearcast info`, the transfer-function editor and the
// renderers' empty-space skipping: value range, histogram and min-max blocks.
//
// Volumes are dense arrays in C order (z, y, x) = (k, j, i), i fastest.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace shearcast {

struct ValueRange {
    double min = 0.0;
    double max = 0.0;
    std::size_t nan_count = 0;  // NaN and infinities (floating-point volumes only)
};

// Minimum and maximum over all finite values; throws VolumeError if there are none.
template <typename T>
ValueRange value_range(const T* data, std::size_t count, int threads);

// Histogram of `bins` equal-width bins over [lo, hi]; values outside are clamped into the
// first/last bin, non-finite values are ignored. Deterministic for any thread count.
template <typename T>
std::vector<std::uint64_t> histogram(const T* data, std::size_t count, double lo, double hi,
                                     int bins, int threads);

// Min and max of each block of `block` x `block` x `block` voxels, dilated by one voxel on
// every side so that trilinear interpolation anywhere inside a block only reads values
// within [min, max]. Output arrays have shape (bz, by, bx), bz = ceil(nz / block), ...
template <typename T>
void minmax_blocks(const T* data, int nz, int ny, int nx, int block, T* out_min, T* out_max,
                   int threads);

// The same with a block edge per axis: blocks of block_x x block_y x block_z voxels (each
// edge in 1..4096), outputs of shape (ceil(nz / block_z), ceil(ny / block_y),
// ceil(nx / block_x)).
template <typename T>
void minmax_blocks(const T* data, int nz, int ny, int nx, int block_z, int block_y, int block_x,
                   T* out_min, T* out_max, int threads);

}  // namespace shearcast
