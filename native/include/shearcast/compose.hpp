// SPDX-License-Identifier: BSD-3-Clause
// Final compositing: a renderer's premultiplied RGBA image over a background, to 8 bits.
//
// Renderers return premultiplied colour C and coverage A (front-to-back "over", Porter &
// Duff 1984; Levoy 1988). Over a straight background (b_rgb, b_a):
//
//   C' = C + (1 - A) * b_a * b_rgb,      A' = A + (1 - A) * b_a.
//
// The 8-bit output is *straight* (non-premultiplied) RGBA, as PNG expects: where A' < 1 the
// colour is un-premultiplied, rgb = C' / A' (and 0 where A' = 0), so an image rendered over a
// transparent background keeps its true colours in the alpha-blended PNG. With an opaque
// background A' = 1 and nothing is divided. Every channel is clamped to [0, 1] (NaN -> 0)
// and rounded to nearest: u8 = floor(255 v + 0.5).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace shearcast {

// The compositing of compose_rgba8 over one background, for a span of pixels at a time (the
// shear-warp's warp composes each output row as it resamples it, docs/shear_warp.md): every
// pixel gets the same float operations as in compose_rgba8, whatever span it arrives in.
class Compositor {
  public:
    // Throws ParameterError for a background outside [0, 1].
    explicit Compositor(const std::array<float, 4>& background);

    // `n` premultiplied pixels (4 floats each) to `n` RGBA words at `out`.
    void compose(const float* premultiplied, std::size_t n, std::uint8_t* out) const;

    // The word of a pixel the rays never reached (all four floats zero): the background
    // alone. `fill` writes it to `n` pixels.
    std::uint32_t background_word() const { return blank_; }
    void fill(std::size_t n, std::uint8_t* out) const;

  private:
    float bg_[3];  // the background premultiplied
    float ba_;     // its alpha
    std::uint32_t blank_;
};

// `premultiplied`: height x width x 4 floats; `out`: height x width x 4 bytes. Throws
// ParameterError for a background outside [0, 1].
void compose_rgba8(const float* premultiplied, int width, int height,
                   const std::array<float, 4>& background, std::uint8_t* out);

}  // namespace shearcast
