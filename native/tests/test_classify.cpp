// SPDX-License-Identifier: BSD-3-Clause
// Transfer tables (lookup, opacity correction, visibility, gradient opacity) and the final
// compositing to 8-bit straight RGBA.
#include "shearcast/classify.hpp"

#include <cmath>
#include <cstdint>
#include <vector>

#include "check.hpp"
#include "shearcast/compose.hpp"
#include "shearcast/error.hpp"

using namespace shearcast;

namespace {

void test_lookup_and_correction() {
    // Three entries over q in [0, 100]: alpha 0, 0.5, 1 at q = 0, 50, 100.
    const std::vector<float> rgba = {0, 0, 0, 0, 0.5f, 0.5f, 0.5f, 0.5f, 1, 1, 1, 1};
    TransferTable t(rgba.data(), 3, 100.0, 2.0);
    float o[4];
    t.lookup(25.0f, o);
    CHECK_NEAR(o[3], 0.25, 1e-6);
    CHECK_NEAR(t.alpha(75.0f), 0.75, 1e-6);
    CHECK_NEAR(t.alpha(-5.0f), 0.0, 1e-6);   // clamped below
    CHECK_NEAR(t.alpha(500.0f), 1.0, 1e-6);  // clamped above
    // Correction for a step of half the reference length: 1 - (1 - a)^0.5; 1 stays 1.
    TransferTable c = t.corrected(1.0);
    CHECK_NEAR(c.alpha(50.0f), 1.0 - std::sqrt(0.5), 1e-6);
    CHECK_NEAR(c.alpha(100.0f), 1.0, 1e-6);
    CHECK_NEAR(c.alpha(0.0f), 0.0, 1e-7);
    CHECK_THROWS(ParameterError, t.corrected(0.0));
    // Visibility: only q in [0, 0] is transparent, exactly.
    CHECK(!t.any_visible(0, 0));
    CHECK(t.any_visible(0, 1));
    CHECK(t.any_visible(60, 70));
    CHECK(!t.any_visible(10, 5));
}

void test_gradient_opacity() {
    const std::vector<float> rgba = {1, 1, 1, 1, 1, 1, 1, 1};
    TransferTable t(rgba.data(), 2, 10.0, 1.0);
    CHECK(t.gradient_factor(123.0f) == 1.0f);
    const std::vector<float> f = {0.0f, 1.0f};
    t.set_gradient_opacity(f.data(), 2, 100.0);
    CHECK_NEAR(t.gradient_factor(25.0f), 0.25, 1e-6);
    CHECK_NEAR(t.gradient_factor(1e6f), 1.0, 1e-6);
    CHECK_THROWS(ParameterError, t.set_gradient_opacity(f.data(), 1, 100.0));
    CHECK_THROWS(ParameterError, t.set_gradient_opacity(f.data(), 2, 0.0));
    const std::vector<float> bad = {0.0f, 2.0f};
    CHECK_THROWS(ParameterError, t.set_gradient_opacity(bad.data(), 2, 1.0));
}

void test_bad_tables() {
    const std::vector<float> ok = {0, 0, 0, 0, 1, 1, 1, 1};
    CHECK_THROWS(ParameterError, TransferTable(nullptr, 2, 1.0, 1.0));
    CHECK_THROWS(ParameterError, TransferTable(ok.data(), 1, 1.0, 1.0));
    CHECK_THROWS(ParameterError, TransferTable(ok.data(), 2, 0.0, 1.0));
    CHECK_THROWS(ParameterError, TransferTable(ok.data(), 2, 1.0, std::nan("")));
    std::vector<float> bad = ok;
    bad[3] = std::nan("");
    CHECK_THROWS(ParameterError, TransferTable(bad.data(), 2, 1.0, 1.0));
    bad[3] = 1.5f;
    CHECK_THROWS(ParameterError, TransferTable(bad.data(), 2, 1.0, 1.0));
}

void test_compose() {
    // Half-covered red over a transparent background stays red at alpha 128 (straight
    // alpha); over opaque white it blends. Rounding is to nearest.
    const std::vector<float> img = {0.25f, 0, 0, 0.5f, 1, 1, 1, 1, 0, 0, 0, 0, NAN, 0, 0, NAN};
    std::vector<std::uint8_t> out(16);
    compose_rgba8(img.data(), 4, 1, {0, 0, 0, 0}, out.data());
    CHECK(out[0] == 128 && out[1] == 0 && out[3] == 128);
    CHECK(out[4] == 255 && out[7] == 255);
    CHECK(out[8] == 0 && out[11] == 0);
    CHECK(out[12] == 0 && out[15] == 0);  // NaN -> 0
    compose_rgba8(img.data(), 4, 1, {1, 1, 1, 1}, out.data());
    CHECK(out[0] == 191 && out[1] == 128 && out[3] == 255);  // 0.25 + 0.5 = 0.75 -> 191
    CHECK(out[8] == 255 && out[11] == 255);
    compose_rgba8(img.data(), 4, 1, {0, 0, 1, 0.5f}, out.data());
    // alpha = 0.5 + 0.5 * 0.5 = 0.75; blue = 0.5 * 0.5 / 0.75 = 1/3 -> 85; red = 0.25 / 0.75.
    CHECK(out[3] == 191 && out[2] == 85 && out[0] == 85);
    CHECK_THROWS(ParameterError, compose_rgba8(img.data(), 4, 1, {0, 0, 0, 2}, out.data()));
}

}  // namespace

int main() {
    test_lookup_and_correction();
    test_gradient_opacity();
    test_bad_tables();
    test_compose();
    return TEST_MAIN_RESULT();
}
