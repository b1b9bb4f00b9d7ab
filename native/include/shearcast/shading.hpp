// SPDX-License-Identifier: BSD-3-Clause
// Phong shading (Phong 1975; Levoy 1988 §3), two-sided, shared by every renderer:
//
//   c = rgb * (ka + kd * |n.l|) + ks * |n.h|^p        (white specular)
//
// with n the unit gradient, l the unit vector towards the light and h the unit half vector
// between l and the vector towards the viewer, all in patient space. Two-sided: the absolute
// values make a surface lit from either side, as medical volumes have no outward normals.
// Where the gradient vanishes (homogeneous material) n is undefined; such samples get
// ka + kd (lit as if facing the light) and no specular, so uniform interiors are not black.
// With shading disabled, c = rgb.
//
// The specular term comes from a per-frame table of ks * x^p over x = |n.h| in [0, 1]
// (kSpecularEntries + 1 samples, linear interpolation) instead of a pow per sample: the
// interpolation error is at most ks * p (p - 1) / (8 N^2) (p >= 1), below 1e-4 for p = 20.
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

#include "shearcast/math.hpp"

namespace shearcast {

struct Lighting {
    bool enabled = true;
    float ambient = 0.2f;
    float diffuse = 0.7f;
    float specular = 0.3f;
    float shininess = 20.0f;
    Vec3 to_light{0.0, 0.0, -1.0};   // towards the light, patient space (unit)
    Vec3 to_viewer{0.0, 0.0, -1.0};  // towards the viewer, patient space (unit)

    // Throws ParameterError for negative or non-finite coefficients or zero vectors.
    void validate() const;
};

// Per-frame precomputation: unit light and half vectors as floats, the specular table.
struct ShadingSetup {
    // Table intervals over |n.h| in [0, 1] for shininess up to 64; more (p * 16) beyond.
    static constexpr int kSpecularEntries = 1024;

    bool enabled = true;
    float ka = 0.2f, kd = 0.7f, ks = 0.3f, shininess = 20.0f;
    float l[3] = {0.0f, 0.0f, -1.0f};
    float h[3] = {0.0f, 0.0f, -1.0f};
    std::vector<float> specular;  // ks * (e / n)^p, e = 0..n, n = specular.size() - 1
    float specular_scale = 0.0f;  // n as a float

    // specular_table = false leaves `specular` empty: for callers that evaluate the specular
    // term themselves (the shear-warp's per-normal table) and never call specular_of() or
    // shade(); the table is ~1000 pow() calls, rebuilt every frame under a headlight.
    explicit ShadingSetup(const Lighting& lighting, bool specular_table = true);
    ShadingSetup() : ShadingSetup(Lighting{}) {}

    // ks * x^p for x = |n.h| in [0, 1] (rounding just above 1 is clamped), by table.
    inline float specular_of(float x) const {
        const float s = std::min(x, 1.0f) * specular_scale;
        const int e = std::min(static_cast<int>(s), static_cast<int>(specular.size()) - 2);
        const float t = s - static_cast<float>(e);
        return specular[e] + t * (specular[e + 1] - specular[e]);
    }

    // Shade colour `rgb` at a sample with (unnormalised) gradient g; writes out[3].
    inline void shade(const float g[3], const float rgb[3], float out[3]) const {
        if (!enabled) {
            out[0] = rgb[0];
            out[1] = rgb[1];
            out[2] = rgb[2];
            return;
        }
        const float len2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
        float diffuse = kd, spec = 0.0f;
        if (len2 > 1e-12f) {
            const float inv = 1.0f / std::sqrt(len2);
            const float ndotl = std::fabs((g[0] * l[0] + g[1] * l[1] + g[2] * l[2]) * inv);
            const float ndoth = std::fabs((g[0] * h[0] + g[1] * h[1] + g[2] * h[2]) * inv);
            diffuse = kd * ndotl;
            spec = specular_of(ndoth);
        }
        const float k = ka + diffuse;
        out[0] = rgb[0] * k + spec;
        out[1] = rgb[1] * k + spec;
        out[2] = rgb[2] * k + spec;
    }
};

}  // namespace shearcast
