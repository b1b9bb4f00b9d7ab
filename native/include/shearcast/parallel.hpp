// SPDX-License-Identifier: BSD-3-Clause
// A minimal work-sharing helper: `parallel_for(n, threads, fn)` calls fn(item, worker)
// for item in [0, n) on up to `threads` threads, handing out items dynamically from an
// atomic counter (Lacroute 1995: dynamic task partitioning balances uneven scanlines).
// Items must write disjoint outputs, so results never depend on the thread count or on
// which worker ran an item. Exceptions thrown by fn are re-thrown on the calling thread.
#pragma once

#include <algorithm>
#include <atomic>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace shearcast {

// Number of worker threads for a request: <= 0 means "all hardware threads".
inline int resolve_threads(int requested) {
    if (requested > 0) return requested;
    unsigned hw = std::thread::hardware_concurrency();
    return hw == 0 ? 1 : static_cast<int>(hw);
}

template <typename Fn>
void parallel_for(long n, int threads, Fn&& fn) {
    if (n <= 0) return;
    const int workers = static_cast<int>(std::min<long>(resolve_threads(threads), n));
    if (workers <= 1) {
        for (long item = 0; item < n; ++item) fn(item, 0);
        return;
    }
    std::atomic<long> next{0};
    std::exception_ptr error;
    std::mutex error_mutex;
    auto work = [&](int worker) {
        try {
            for (long item = next.fetch_add(1); item < n; item = next.fetch_add(1)) {
                fn(item, worker);
            }
        } catch (...) {
            std::lock_guard<std::mutex> lock(error_mutex);
            if (!error) error = std::current_exception();
            next.store(n);  // stop handing out work
        }
    };
    std::vector<std::thread> pool;
    pool.reserve(static_cast<std::size_t>(workers - 1));
    for (int w = 1; w < workers; ++w) pool.emplace_back(work, w);
    work(0);
    for (auto& t : pool) t.join();
    if (error) std::rethrow_exception(error);
}

}  // namespace shearcast
