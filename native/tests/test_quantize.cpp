// SPDX-License-Identifier: BSD-3-Clause
// Volume quantization (quantize.hpp): the three cases, rounding half to even, clipping,
// non-finite values, integer types at their extremes and thread-count independence.
#include "shearcast/quantize.hpp"

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "check.hpp"
#include "shearcast/error.hpp"

using namespace shearcast;

namespace {

template <typename T>
std::vector<std::uint16_t> run(const std::vector<T>& v, Quantization& r, int threads = 2) {
    std::vector<std::uint16_t> q(v.size(), 0xBEEF);
    r = quantize(v.data(), v.size(), q.data(), threads);
    return q;
}

void test_constant_volumes_are_one_level() {
    Quantization r;
    const auto q = run(std::vector<float>(10, 0.3f), r);
    CHECK(r.exact && r.value_scale == 1.0 && r.q_max == 1.0);
    CHECK(r.value_offset == static_cast<double>(0.3f));
    for (auto c : q) CHECK(c == 0);
    const auto qi = run(std::vector<std::int32_t>(5, -7), r);
    CHECK(r.exact && r.value_offset == -7.0 && qi[4] == 0);
}

void test_integer_data_is_exact() {
    Quantization r;
    const std::vector<std::int16_t> v = {-1024, 0, 3071, 5};
    const auto q = run(v, r);
    CHECK(r.exact && r.value_scale == 1.0 && r.value_offset == -1024.0 && r.q_max == 4095.0);
    CHECK(q[0] == 0 && q[1] == 1024 && q[2] == 4095 && q[3] == 1029);
    // Integer-valued floats too, including -0.
    const auto qf = run(std::vector<double>{-0.0, 100.0, -200.0}, r);
    CHECK(r.exact && r.value_offset == -200.0 && qf[0] == 200 && qf[1] == 300 && qf[2] == 0);
    // Exactly 65536 levels is still exact; one more is not.
    run(std::vector<std::int32_t>{-70000, -70000 + 65535}, r);
    CHECK(r.exact && r.q_max == 65535.0);
    const auto qw = run(std::vector<std::int32_t>{-70000, -70000 + 65536}, r);
    CHECK(!r.exact && qw[0] == 0 && qw[1] == 65535 && r.q_max == 65535.0);
}

void test_scaled_levels_round_half_to_even() {
    // Range 0..65535 * 2 in steps of 1: value 2k + 1 is exactly half-way between codes k and
    // k + 1 and rounds to the even one.
    Quantization r;
    const std::vector<double> v = {0.0, 1.0, 3.0, 5.0, 0.5, 131070.0};
    const auto q = run(v, r);
    CHECK(!r.exact && r.value_scale == 2.0 && r.value_offset == 0.0);
    CHECK(q[0] == 0 && q[1] == 0 && q[2] == 2 && q[3] == 2 && q[4] == 0 && q[5] == 65535);
    // Non-integral data with a small range spreads over all 65536 levels.
    const auto qs = run(std::vector<float>{-0.5f, 0.0f, 0.5f}, r);
    CHECK(!r.exact && qs[0] == 0 && qs[1] == 32768 && qs[2] == 65535);
}

void test_integer_extremes() {
    Quantization r;
    const auto q32 = run(std::vector<std::int32_t>{std::numeric_limits<std::int32_t>::min(), 0,
                                                   std::numeric_limits<std::int32_t>::max()},
                         r);
    CHECK(!r.exact && q32[0] == 0 && q32[1] == 32768 && q32[2] == 65535);
    const auto q64 = run(std::vector<std::uint64_t>{0, std::numeric_limits<std::uint64_t>::max()}, r);
    CHECK(!r.exact && q64[0] == 0 && q64[1] == 65535);
    const auto q8 = run(std::vector<std::int8_t>{-128, 127}, r);
    CHECK(r.exact && r.value_offset == -128.0 && q8[0] == 0 && q8[1] == 255);
}

void test_non_finite_values_throw_with_the_count() {
    Quantization r;
    const double nan = std::numeric_limits<double>::quiet_NaN();
    const double inf = std::numeric_limits<double>::infinity();
    std::string what;
    try {
        run(std::vector<double>{1.0, nan, -inf, 2.0}, r);
    } catch (const VolumeError& e) {
        what = e.what();
    }
    CHECK(what.find("volume has 2 non-finite voxels (NaN or infinity)") == 0);
    CHECK_THROWS(VolumeError, run(std::vector<float>(3, std::numeric_limits<float>::quiet_NaN()), r));
    CHECK_THROWS(VolumeError, run(std::vector<double>{-1e308, 1e308}, r));  // range overflows
    std::uint16_t q = 0;
    CHECK_THROWS(VolumeError, quantize(static_cast<const float*>(nullptr), 0, &q, 1));
}

void test_thread_count_independence() {
    // Several chunks, the last one partial, values with a fraction.
    std::vector<float> v(3 * (1u << 18) + 1234);
    std::uint32_t s = 12345;
    for (float& x : v) {
        s = s * 1664525u + 1013904223u;
        x = static_cast<float>(s >> 8) / 4096.0f - 2000.0f;
    }
    Quantization r1, r;
    const auto q1 = run(v, r1, 1);
    for (int threads : {2, 3, 8}) {
        const auto q = run(v, r, threads);
        CHECK(std::memcmp(q.data(), q1.data(), q.size() * sizeof(std::uint16_t)) == 0);
        CHECK(r.value_offset == r1.value_offset && r.value_scale == r1.value_scale);
    }
    // The minimum lies in the last, partial chunk.
    v.back() = -5000.0f;
    run(v, r, 3);
    CHECK(r.value_offset == -5000.0);
}

}  // namespace

int main() {
    test_constant_volumes_are_one_level();
    test_integer_data_is_exact();
    test_scaled_levels_round_half_to_even();
    test_integer_extremes();
    test_non_finite_values_throw_with_the_count();
    test_thread_count_independence();
    return TEST_MAIN_RESULT();
}
