// SPDX-License-Identifier: BSD-3-Clause
// Gradients in patient space, for shading and gradient-opacity modulation.
//
// Central differences of the quantized values in index space (one-sided at the borders),
// d = (dq/di, dq/dj, dq/dk), mapped to patient space with the inverse transpose of the
// affine's linear part L (world = L * index + o):  grad_world = value_scale * L^-T d.
// This honours anisotropic spacing, the direction cosines and the shear of an uncorrected
// gantry tilt. Stored as int16 x 3 per voxel with one scale factor (an analytic bound, so
// one pass suffices): gradient = scale * stored.
#pragma once

#include <cstdint>
#include <vector>

#include "shearcast/math.hpp"
#include "shearcast/volume.hpp"

namespace shearcast {

struct GradientField {
    int nx = 0, ny = 0, nz = 0;
    std::vector<std::int16_t> g;  // 3 per voxel, (gx, gy, gz) in LPS, voxel order as the volume
    float scale = 0.0f;           // value units per mm per stored count
    float max_magnitude = 0.0f;   // largest |gradient| that occurs, value units per mm

    std::size_t bytes() const { return g.size() * sizeof(std::int16_t); }
    const std::int16_t* at(std::size_t voxel) const { return g.data() + 3 * voxel; }
};

// `index_to_world` is the affine's linear part (columns: the i, j, k step vectors in mm).
GradientField compute_gradients(const VolumeGrid& grid, const Mat3& index_to_world,
                                double value_scale, int threads);

}  // namespace shearcast
