// SPDX-License-Identifier: BSD-3-Clause
// A camera as the core sees it (docs/architecture.md, "View").
//
// Eye space: x to the image's right, y down the image rows, z into the scene; millimetres.
// `index_to_eye` maps voxel indices (i, j, k) to eye space (the camera's view matrix times
// the volume's affine), so renderers can work in index space, where lines stay lines.
//   parallel:    pixel (px, py) -> ray origin ((px + .5 - w/2) * pixel_size,
//                                              (py + .5 - h/2) * pixel_size, 0), direction +z
//   perspective: pixel (px, py) -> ray from the eye (0, 0, 0) through
//                ((px + .5 - w/2), (py + .5 - h/2), focal) (pixel units)
// Parallel rays start at eye z = -infinity in principle: renderers clip every ray to the
// volume's box, so the eye plane's z only matters for perspective.
#pragma once

#include <cmath>
#include <string>

#include "shearcast/error.hpp"
#include "shearcast/math.hpp"

namespace shearcast {

enum class Projection { parallel, perspective };

// The largest image side (pixels) any renderer or the warp accepts.
constexpr int kMaxImageSide = 16384;

struct ViewSpec {
    Affine3 index_to_eye;
    Projection projection = Projection::parallel;
    double pixel_size = 1.0;  // parallel: mm per pixel
    double focal = 1.0;       // perspective: distance of the image plane, in pixels
    int width = 0, height = 0;

    void validate() const {
        if (width < 1 || height < 1 || width > kMaxImageSide || height > kMaxImageSide) {
            throw ParameterError("image size must be within 1..16384 pixels per side, got " +
                                 std::to_string(width) + "x" + std::to_string(height));
        }
        for (int r = 0; r < 3; ++r) {
            for (int c = 0; c < 3; ++c) {
                if (!std::isfinite(index_to_eye.linear.m[r][c])) {
                    throw ParameterError("view matrix must be finite");
                }
            }
            if (!std::isfinite(index_to_eye.offset[r])) throw ParameterError("view matrix must be finite");
        }
        if (std::fabs(index_to_eye.linear.determinant()) < 1e-12) {
            throw ParameterError("view matrix must be invertible");
        }
        if (projection == Projection::parallel && !(pixel_size > 0.0 && std::isfinite(pixel_size))) {
            throw ParameterError("pixel_size must be finite and positive");
        }
        if (projection == Projection::perspective && !(focal > 0.0 && std::isfinite(focal))) {
            throw ParameterError("focal length must be finite and positive");
        }
    }
};

}  // namespace shearcast
