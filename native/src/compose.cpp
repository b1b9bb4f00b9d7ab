// SPDX-License-Identifier: BSD-3-Clause
#include "shearcast/compose.hpp"

#include <cmath>
#include <cstddef>

#include "shearcast/error.hpp"

namespace shearcast {

namespace {

// Clamp to [0, 1] (NaN to 0) and round to the nearest of 256 levels.
inline std::uint8_t to_u8(float v) {
    if (!(v > 0.0f)) return 0;
    if (v >= 1.0f) return 255;
    return static_cast<std::uint8_t>(v * 255.0f + 0.5f);
}

}  // namespace

void compose_rgba8(const float* premultiplied, int width, int height,
                   const std::array<float, 4>& background, std::uint8_t* out) {
    if (width < 0 || height < 0) throw ParameterError("image size must be non-negative");
    for (float b : background) {
        if (!std::isfinite(b) || b < 0.0f || b > 1.0f) {
            throw ParameterError("background components must be in [0, 1]");
        }
    }
    // The background's premultiplied colour, added under whatever the rays left uncovered.
    const float ba = background[3];
    const float bg[3] = {background[0] * ba, background[1] * ba, background[2] * ba};
    const std::size_t n = static_cast<std::size_t>(width) * static_cast<std::size_t>(height);
    for (std::size_t p = 0; p < n; ++p) {
        const float* s = premultiplied + 4 * p;
        std::uint8_t* d = out + 4 * p;
        const float a = std::fmin(std::fmax(s[3], 0.0f), 1.0f);  // fmax maps NaN to 0
        const float t = 1.0f - a;
        const float alpha = a + t * ba;
        // Un-premultiply where the result is not opaque (straight-alpha output).
        const float inv = alpha >= 1.0f ? 1.0f : (alpha > 0.0f ? 1.0f / alpha : 0.0f);
        for (int c = 0; c < 3; ++c) d[c] = to_u8((s[c] + t * bg[c]) * inv);
        d[3] = to_u8(alpha);
    }
}

}  // namespace shearcast
