// SPDX-License-Identifier: BSD-3-Clause
#include "shearcast/shading.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "shearcast/error.hpp"

namespace shearcast {

void Lighting::validate() const {
    auto check = [](float v, const char* name) {
        if (!std::isfinite(v) || v < 0.0f) {
            throw ParameterError(std::string(name) + " must be finite and >= 0");
        }
    };
    check(ambient, "ambient");
    check(diffuse, "diffuse");
    check(specular, "specular");
    check(shininess, "shininess");
    for (const Vec3* v : {&to_light, &to_viewer}) {
        if (!std::isfinite(v->x) || !std::isfinite(v->y) || !std::isfinite(v->z) ||
            length(*v) < 1e-12) {
            throw ParameterError("light and view directions must be finite non-zero vectors");
        }
    }
}

ShadingSetup::ShadingSetup(const Lighting& lighting, bool specular_table)
    : enabled(lighting.enabled),
      ka(lighting.ambient),
      kd(lighting.diffuse),
      ks(lighting.specular),
      shininess(lighting.shininess) {
    lighting.validate();
    const Vec3 ln = normalize(lighting.to_light);
    Vec3 hv = normalize(ln + normalize(lighting.to_viewer));
    if (length(hv) < 1e-12) hv = ln;  // light exactly behind the surface from the viewer
    for (int c = 0; c < 3; ++c) {
        l[c] = static_cast<float>(ln[c]);
        h[c] = static_cast<float>(hv[c]);
    }
    if (!specular_table) return;
    // The specular table: ks * x^p at n + 1 points (all zero when ks = 0).
    const int n = std::max(kSpecularEntries,
                           static_cast<int>(std::min(65536.0f, std::ceil(16.0f * shininess))));
    specular.resize(static_cast<std::size_t>(n) + 1);
    for (int e = 0; e <= n; ++e) {
        const double x = static_cast<double>(e) / n;
        specular[static_cast<std::size_t>(e)] =
            ks > 0.0f ? static_cast<float>(ks * std::pow(x, static_cast<double>(shininess))) : 0.0f;
    }
    specular_scale = static_cast<float>(n);
}

}  // namespace shearcast
