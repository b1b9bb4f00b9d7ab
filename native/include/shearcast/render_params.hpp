// SPDX-License-Identifier: BSD-3-Clause
// Per-frame options shared by every renderer (ray caster, shear-warp, reference).
#pragma once

#include <array>
#include <cmath>
#include <string>
#include <vector>

#include "shearcast/error.hpp"
#include "shearcast/shading.hpp"

namespace shearcast {

// Compositing modes. Hot loops are templated on the mode; dispatch happens once per frame.
enum class Mode { composite, mip, minip, average, isosurface };

inline const char* mode_name(Mode m) {
    switch (m) {
        case Mode::composite: return "composite";
        case Mode::mip: return "mip";
        case Mode::minip: return "minip";
        case Mode::average: return "average";
        case Mode::isosurface: return "isosurface";
    }
    return "?";
}

inline Mode parse_mode(const std::string& s) {
    if (s == "composite") return Mode::composite;
    if (s == "mip") return Mode::mip;
    if (s == "minip") return Mode::minip;
    if (s == "average") return Mode::average;
    if (s == "isosurface") return Mode::isosurface;
    throw ParameterError("mode must be one of composite, mip, minip, average, isosurface; got '" +
                         s + "'");
}

// A clipping plane in voxel index space: points with a*i + b*j + c*k + d < 0 are removed.
struct ClipPlane {
    double a = 0.0, b = 0.0, c = 0.0, d = 0.0;
};

struct RenderParams {
    Mode mode = Mode::composite;
    double step = 1.0;              // sample distance, mm (ray caster; shear-warp's is per view)
    double max_ray_opacity = 0.95;  // early ray termination threshold (composite modes)
    Lighting lighting;
    std::array<float, 4> background{0.0f, 0.0f, 0.0f, 1.0f};  // straight RGBA, 0..1
    float iso_value = 0.0f;         // isosurface threshold, quantized units
    // Crop box in voxel index space (inclusive voxel-centre coordinates): i0, i1, j0, j1, k0, k1.
    std::array<double, 6> crop{-1e30, 1e30, -1e30, 1e30, -1e30, 1e30};
    std::vector<ClipPlane> clip_planes;
    bool empty_space_skipping = true;
    int threads = 0;  // <= 0: all hardware threads

    void validate() const {
        if (!(step > 0.0) || !std::isfinite(step)) {
            throw ParameterError("step must be finite and positive");
        }
        if (!(max_ray_opacity > 0.0 && max_ray_opacity <= 1.0)) {
            throw ParameterError("max_ray_opacity must be in (0, 1]");
        }
        for (float b : background) {
            if (!std::isfinite(b) || b < 0.0f || b > 1.0f) {
                throw ParameterError("background components must be in [0, 1]");
            }
        }
        if (!std::isfinite(iso_value)) throw ParameterError("iso_value must be finite");
        for (double c : crop) {
            if (std::isnan(c)) throw ParameterError("crop box must not contain NaN");
        }
        for (const auto& p : clip_planes) {
            if (!std::isfinite(p.a) || !std::isfinite(p.b) || !std::isfinite(p.c) ||
                !std::isfinite(p.d) || (p.a == 0.0 && p.b == 0.0 && p.c == 0.0)) {
                throw ParameterError("clip planes must be finite with a non-zero normal");
            }
        }
        lighting.validate();
    }
};

}  // namespace shearcast
