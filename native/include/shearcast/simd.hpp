// SPDX-License-Identifier: BSD-3-Clause
// Run-time AVX2 and AVX-512 dispatch (raycast.cpp's shaded march and packets, warp.cpp's
// interior taps). The default build targets any x86-64; the AVX2 code lives in functions with
// the target attribute, or in `#pragma GCC target` regions (the ray caster's packets, GCC
// only: SHEARCAST_PACKET_DISPATCH), not in a TU compiled with -mavx2, so every inline function
// of the shared headers keeps one baseline definition whatever inlines it. "avx2" does not
// enable FMA, and the AVX-512 region (which implies FMA) turns contraction off, as the build
// does (-ffp-contract=off): the SIMD code performs the scalar code's float operations, lane
// by lane, in the same order (bit-identical results). SHEARCAST_NO_AVX2 compiles the AVX2
// paths out, SHEARCAST_NO_AVX512 the AVX-512 ones.
#pragma once

#if defined(__GNUC__) && defined(__SSE2__) && (defined(__x86_64__) || defined(__i386__)) && \
    !defined(SHEARCAST_NO_AVX2)
#define SHEARCAST_AVX2_DISPATCH 1
#include <immintrin.h>
#define SHEARCAST_AVX2 __attribute__((target("avx2")))
// The packet marches' regions use GCC's target and optimize pragmas.
#if !defined(__clang__) && !defined(__INTEL_COMPILER)
#define SHEARCAST_PACKET_DISPATCH 1
#if !defined(SHEARCAST_NO_AVX512)
#define SHEARCAST_AVX512_DISPATCH 1
#endif
#endif

namespace shearcast {

// Whether the CPU runs AVX2 (asked once).
inline bool cpu_has_avx2() {
    static const bool has = __builtin_cpu_supports("avx2") != 0;
    return has;
}

// Whether the CPU (and OS) runs AVX-512 F, DQ, BW and VL (asked once): with GCC, the ray
// caster's packets then march 16 lanes (raycast.cpp, compiled in `#pragma GCC target`
// regions; SHEARCAST_PACKET_DISPATCH, SHEARCAST_AVX512_DISPATCH).
inline bool cpu_has_avx512() {
    static const bool has = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
                            __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl");
    return has;
}

}  // namespace shearcast
#endif
