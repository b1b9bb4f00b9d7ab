// SPDX-License-Identifier: BSD-3-Clause
#include "shearcast/classify.hpp"

#include <cmath>
#include <string>

#include "shearcast/error.hpp"

namespace shearcast {

TransferTable::TransferTable(const float* rgba, int entries, double q_max,
                             double reference_length_mm)
    : entries_(entries), q_max_(q_max), reference_length_(reference_length_mm) {
    if (rgba == nullptr) throw ParameterError("transfer table is null");
    if (entries < 2 || entries > (1 << 16)) {
        throw ParameterError("transfer table must have 2..65536 entries, got " +
                             std::to_string(entries));
    }
    if (!(q_max > 0.0) || !std::isfinite(q_max)) {
        throw ParameterError("transfer table q_max must be finite and positive");
    }
    if (!(reference_length_mm > 0.0) || !std::isfinite(reference_length_mm)) {
        throw ParameterError("reference length must be finite and positive");
    }
    index_scale_ = static_cast<float>((entries - 1) / q_max);
    rgba_.assign(rgba, rgba + 4 * static_cast<std::size_t>(entries));
    for (std::size_t n = 0; n < rgba_.size(); ++n) {
        const float v = rgba_[n];
        if (!std::isfinite(v) || v < 0.0f || v > 1.0f) {
            throw ParameterError("transfer table entry " + std::to_string(n / 4) +
                                 " has a component outside [0, 1] (or NaN)");
        }
    }
    build_visibility();
}

void TransferTable::set_gradient_opacity(const float* factors, int entries, double max_magnitude) {
    if (factors == nullptr || entries < 2 || entries > (1 << 16)) {
        throw ParameterError("gradient opacity table must have 2..65536 entries");
    }
    if (!(max_magnitude > 0.0) || !std::isfinite(max_magnitude)) {
        throw ParameterError("gradient opacity range must be finite and positive");
    }
    gradient_.assign(factors, factors + entries);
    for (float f : gradient_) {
        if (!std::isfinite(f) || f < 0.0f || f > 1.0f) {
            throw ParameterError("gradient opacity factors must be in [0, 1]");
        }
    }
    gradient_max_ = max_magnitude;
    gradient_scale_ = static_cast<float>((entries - 1) / max_magnitude);
}

TransferTable TransferTable::corrected(double step_mm) const {
    if (!(step_mm > 0.0) || !std::isfinite(step_mm)) {
        throw ParameterError("sample distance must be finite and positive");
    }
    TransferTable t = *this;
    const double exponent = step_mm / reference_length_;
    for (int e = 0; e < entries_; ++e) {
        const double a = rgba_[4 * e + 3];
        t.rgba_[4 * e + 3] =
            a >= 1.0 ? 1.0f : static_cast<float>(1.0 - std::pow(1.0 - a, exponent));
    }
    t.build_visibility();
    return t;
}

void TransferTable::build_visibility() {
    visible_prefix_.assign(static_cast<std::size_t>(entries_) + 1, 0);
    for (int e = 0; e < entries_; ++e) {
        visible_prefix_[e + 1] = visible_prefix_[e] + (rgba_[4 * e + 3] > 0.0f ? 1 : 0);
    }
}

bool TransferTable::any_visible(std::uint16_t lo, std::uint16_t hi) const {
    if (hi < lo) return false;
    // A value q interpolates entries floor(x) and floor(x) + 1 with x = q * scale, so the
    // range [lo, hi] touches entries floor(lo * s) .. ceil(hi * s).
    const double s = (entries_ - 1) / q_max_;
    int e0 = static_cast<int>(std::floor(lo * s));
    int e1 = static_cast<int>(std::ceil(hi * s));
    e0 = std::max(0, std::min(e0, entries_ - 1));
    e1 = std::max(0, std::min(e1, entries_ - 1));
    return visible_prefix_[e1 + 1] - visible_prefix_[e0] > 0;
}

}  // namespace shearcast
