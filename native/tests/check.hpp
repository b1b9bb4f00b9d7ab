// SPDX-License-Identifier: BSD-3-Clause
// A tiny check macro for the native unit tests (no framework): each failed check prints
// where and what, and the test's main returns the failure count (non-zero fails ctest).
#pragma once

#include <cmath>
#include <cstdio>

namespace shearcast::test {

inline int& failures() {
    static int n = 0;
    return n;
}

}  // namespace shearcast::test

#define CHECK(cond)                                                                  \
    do {                                                                             \
        if (!(cond)) {                                                               \
            std::fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
            ++shearcast::test::failures();                                           \
        }                                                                            \
    } while (0)

#define CHECK_NEAR(a, b, tol)                                                            \
    do {                                                                                 \
        const double check_a_ = (a), check_b_ = (b);                                     \
        if (!(std::fabs(check_a_ - check_b_) <= (tol))) {                                \
            std::fprintf(stderr, "%s:%d: CHECK_NEAR failed: %s = %.9g, %s = %.9g (tol %g)\n", \
                         __FILE__, __LINE__, #a, check_a_, #b, check_b_, double(tol));   \
            ++shearcast::test::failures();                                               \
        }                                                                                \
    } while (0)

// Check that `stmt` throws exactly an exception of type `type` (or a subclass).
#define CHECK_THROWS(type, stmt)                                                          \
    do {                                                                                  \
        bool check_thrown_ = false;                                                       \
        try {                                                                             \
            stmt;                                                                         \
        } catch (const type&) {                                                           \
            check_thrown_ = true;                                                         \
        } catch (...) {                                                                   \
        }                                                                                 \
        if (!check_thrown_) {                                                             \
            std::fprintf(stderr, "%s:%d: CHECK_THROWS failed: %s does not throw %s\n",    \
                         __FILE__, __LINE__, #stmt, #type);                               \
            ++shearcast::test::failures();                                                \
        }                                                                                 \
    } while (0)

#define TEST_MAIN_RESULT()                                                          \
    (shearcast::test::failures() == 0                                               \
         ? (std::printf("all checks passed\n"), 0)                                  \
         : (std::fprintf(stderr, "%d check(s) failed\n", shearcast::test::failures()), 1))
