// SPDX-License-Identifier: BSD-3-Clause
// The renderers' view of a volume: a dense uint16 array of quantized values in C order
// (z, y, x) = (k, j, i), i fastest, with value = value_offset + value_scale * q
// (docs/architecture.md, "Quantized scalar volume"). The renderers never own the data.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

#include "shearcast/error.hpp"

namespace shearcast {

struct VolumeGrid {
    const std::uint16_t* data = nullptr;
    int nx = 0, ny = 0, nz = 0;

    std::size_t stride_y() const { return static_cast<std::size_t>(nx); }
    std::size_t stride_z() const { return static_cast<std::size_t>(nx) * static_cast<std::size_t>(ny); }
    std::size_t voxel_count() const { return stride_z() * static_cast<std::size_t>(nz); }
    std::uint16_t at(int i, int j, int k) const {
        return data[static_cast<std::size_t>(k) * stride_z() + static_cast<std::size_t>(j) * stride_y() +
                    static_cast<std::size_t>(i)];
    }

    // Throws VolumeError unless the grid is usable (non-null, every dimension >= 1 and
    // small enough that index arithmetic cannot overflow).
    void validate() const {
        if (data == nullptr) throw VolumeError("volume data is null");
        if (nx < 1 || ny < 1 || nz < 1) {
            throw VolumeError("volume dimensions must be >= 1, got " + std::to_string(nz) + "x" +
                              std::to_string(ny) + "x" + std::to_string(nx));
        }
        constexpr int kMaxDim = 1 << 15;
        if (nx > kMaxDim || ny > kMaxDim || nz > kMaxDim) {
            throw VolumeError("volume dimensions must be <= 32768 per axis");
        }
    }
};

}  // namespace shearcast
