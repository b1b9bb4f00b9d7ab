// SPDX-License-Identifier: BSD-3-Clause
// Classification: a transfer function as lookup tables over the quantized value range.
//
// The table holds `entries` RGBA samples taken uniformly over q in [0, q_max]; sample e sits
// at q = e * q_max / (entries - 1). Colour is in 0..1; alpha is the opacity of one
// *reference length* of material (the volume's smallest spacing, "one voxel", in mm).
// Post-classification (Levoy 1988; Engel et al. 2001): the renderer interpolates q first
// and classifies the interpolated value, with linear interpolation between table entries.
//
// Opacity correction for a sample distance s (mm): alpha' = 1 - (1 - alpha)^(s / ref)
// (Lacroute & Levoy 1994 §4; Max 1995), applied once per frame by `corrected()`.
#pragma once

#include <algorithm>
#include <cstdint>
#include <vector>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace shearcast {

class TransferTable {
  public:
    TransferTable() = default;

    // `rgba`: entries x 4 floats. Throws ParameterError on a bad size, non-finite or
    // out-of-range values (colour and alpha must be in [0, 1]), q_max <= 0 or a
    // non-positive reference length.
    TransferTable(const float* rgba, int entries, double q_max, double reference_length_mm);

    // Optional gradient-magnitude opacity modulation: `factors` samples uniformly over
    // |grad| in [0, max_magnitude] (value units per mm); alpha is multiplied by the factor
    // (clamped to the last entry beyond max_magnitude). Factors must be in [0, 1].
    void set_gradient_opacity(const float* factors, int entries, double max_magnitude);

    // A copy whose alpha column is corrected for sample distance `step_mm` (per-sample
    // opacity), so the inner loop never calls pow().
    TransferTable corrected(double step_mm) const;

    int entries() const { return entries_; }
    double q_max() const { return q_max_; }
    double reference_length() const { return reference_length_; }
    const float* rgba() const { return rgba_.data(); }
    bool has_gradient_opacity() const { return !gradient_.empty(); }
    const std::vector<float>& gradient_factors() const { return gradient_; }
    double gradient_max() const { return gradient_max_; }
    // Scale from gradient magnitude to fractional index into gradient_factors().
    float gradient_lookup_scale() const { return gradient_scale_; }

    // Scale from quantized value to fractional table index.
    float index_scale() const { return index_scale_; }

    // The table segment of a (fractional) quantized value: the entry e in [0, entries - 2]
    // and the fraction f of the way to entry e + 1, which lookup() and alpha() interpolate
    // between; a caller that needs alpha first and colour later finds the segment once.
    inline int segment(float q, float& f) const {
        float x = q * index_scale();
        x = std::min(std::max(x, 0.0f), static_cast<float>(entries_ - 1));
        int e = static_cast<int>(x);
        if (e >= entries_ - 1) e = entries_ - 2;
        f = x - static_cast<float>(e);
        return e;
    }
    inline void lookup_at(int e, float f, float out[4]) const {
        const float* a = rgba_.data() + 4 * e;
#if defined(__SSE2__)
        // The four channels as one vector: the same operations, lane by lane.
        const __m128 lo = _mm_loadu_ps(a), hi = _mm_loadu_ps(a + 4);
        _mm_storeu_ps(out, _mm_add_ps(lo, _mm_mul_ps(_mm_set1_ps(f), _mm_sub_ps(hi, lo))));
#else
        for (int c = 0; c < 4; ++c) out[c] = a[c] + f * (a[c + 4] - a[c]);
#endif
    }
    inline float alpha_at(int e, float f) const {
        const float* a = rgba_.data() + 4 * e + 3;
        return a[0] + f * (a[4] - a[0]);
    }

    // Classify a (fractional) quantized value: linear interpolation between entries.
    inline void lookup(float q, float out[4]) const {
        float f;
        const int e = segment(q, f);
        lookup_at(e, f, out);
    }

    // Alpha only (the early-out test before colour and shading are needed).
    inline float alpha(float q) const {
        float f;
        const int e = segment(q, f);
        return alpha_at(e, f);
    }

    // Gradient-opacity factor for a gradient magnitude in value units per mm.
    inline float gradient_factor(float magnitude) const {
        if (gradient_.empty()) return 1.0f;
        const int n = static_cast<int>(gradient_.size());
        float x = magnitude * gradient_scale_;
        x = std::min(std::max(x, 0.0f), static_cast<float>(n - 1));
        int e = static_cast<int>(x);
        if (e >= n - 1) return gradient_[n - 1];
        const float f = x - static_cast<float>(e);
        return gradient_[e] + f * (gradient_[e + 1] - gradient_[e]);
    }

    // True when some value in [lo, hi] (quantized, inclusive) can have non-zero alpha.
    // Used for empty-space skipping (min-max blocks, run-length encoding): exact with
    // respect to the linear interpolation done by lookup().
    bool any_visible(std::uint16_t lo, std::uint16_t hi) const;

  private:
    void build_visibility();

    std::vector<float> rgba_;
    int entries_ = 0;
    double q_max_ = 1.0;
    double reference_length_ = 1.0;
    float index_scale_ = 0.0f;  // (entries - 1) / q_max, cached: lookup() runs per sample
    std::vector<float> gradient_;
    double gradient_max_ = 0.0;
    float gradient_scale_ = 0.0f;
    std::vector<int> visible_prefix_;  // visible_prefix_[e + 1] = #entries <= e with alpha > 0
};

}  // namespace shearcast
