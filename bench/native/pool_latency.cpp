// SPDX-License-Identifier: BSD-3-Clause
// Latency of a short parallel region: parallel_for over 8 items of ~4.5 us, 3000 times, on
// two threads and on one (docs/architecture.md, "Threads"). See bench/native/run.sh.
#include <chrono>
#include <cstdio>
#include <atomic>
#include "shearcast/parallel.hpp"
using namespace shearcast;
int main() {
    std::atomic<long> sink{0};
    for (int round = 0; round < 3; ++round) {
        // Tiny regions (what small frames have): 2 items of ~20 us each.
        auto t0 = std::chrono::steady_clock::now();
        const int calls = 3000;
        for (int c = 0; c < calls; ++c) {
            parallel_for(8, 2, [&](long item, int) {
                volatile double x = 0; for (int i = 0; i < 2000; ++i) x += i * 1e-9; sink += (long)x + item;
            });
        }
        auto t1 = std::chrono::steady_clock::now();
        // Same work on one thread.
        for (int c = 0; c < calls; ++c) {
            parallel_for(8, 1, [&](long item, int) {
                volatile double x = 0; for (int i = 0; i < 2000; ++i) x += i * 1e-9; sink += (long)x + item;
            });
        }
        auto t2 = std::chrono::steady_clock::now();
        double a = std::chrono::duration<double, std::micro>(t1 - t0).count() / calls;
        double b = std::chrono::duration<double, std::micro>(t2 - t1).count() / calls;
        printf("per call: 2 threads %.1f us, 1 thread %.1f us, speedup %.2f\n", a, b, b / a);
    }
}
