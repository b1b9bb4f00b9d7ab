// SPDX-License-Identifier: BSD-3-Clause
// parallel_for and its worker pool: every item exactly once, worker ids in range, exceptions
// reach the caller, a thread that cannot be created costs speed and never aborts, concurrent
// and nested calls finish, and the pool is reused rather than grown per call.
#include "shearcast/parallel.hpp"

#include <atomic>
#include <chrono>
#include <cstdio>
#include <stdexcept>
#include <thread>
#include <vector>

#include "check.hpp"

using namespace shearcast;

namespace {

// Run parallel_for(n, threads) counting each item's visits and the workers seen; returns
// true when every item ran exactly once and every worker id was in [0, threads).
bool exactly_once(long n, int threads, std::vector<int>* workers_seen = nullptr) {
    std::vector<std::atomic<int>> hits(static_cast<std::size_t>(n));
    const int limit = resolve_threads(threads);
    std::vector<std::atomic<int>> seen(static_cast<std::size_t>(limit));
    std::atomic<bool> in_range{true};
    parallel_for(n, threads, [&](long item, int worker) {
        if (worker < 0 || worker >= limit) {
            in_range = false;
            return;
        }
        hits[static_cast<std::size_t>(item)].fetch_add(1);
        seen[static_cast<std::size_t>(worker)].fetch_add(1);
        // A little work, so that several workers get to join.
        volatile double x = 0.0;
        for (int r = 0; r < 200; ++r) x = x + r;
    });
    bool ok = in_range.load();
    for (auto& h : hits) ok = ok && h.load() == 1;
    if (workers_seen) {
        workers_seen->clear();
        for (int w = 0; w < limit; ++w) {
            if (seen[static_cast<std::size_t>(w)].load() > 0) workers_seen->push_back(w);
        }
    }
    return ok;
}

// First, while the pool is still empty: thread creation that fails part-way (as under an
// address-space limit) leaves the call with fewer workers, not with std::terminate.
void test_thread_creation_failure_falls_back() {
    CHECK(pool_threads() == 0);
    detail::set_thread_budget_for_testing(0);
    std::vector<int> seen;
    CHECK(exactly_once(1000, 6, &seen));
    CHECK(seen.size() == 1 && seen[0] == 0);  // the caller alone
    CHECK(pool_threads() == 0);
    detail::set_thread_budget_for_testing(1);
    CHECK(exactly_once(20000, 6, &seen));
    CHECK(pool_threads() == 1);
    for (int w : seen) CHECK(w == 0 || w == 1);
    detail::set_thread_budget_for_testing(-1);
}

void test_every_item_once_and_worker_ids_in_range() {
    for (int threads : {1, 2, 3, 7, 64, 0, -3}) {
        for (long n : {1L, 2L, 5L, 100L, 10007L}) CHECK(exactly_once(n, threads));
    }
    parallel_for(0, 4, [](long, int) { CHECK(false); });
    parallel_for(-5, 4, [](long, int) { CHECK(false); });
    // A request above the cap runs with the cap, and the ids still fit the request.
    std::vector<int> seen;
    CHECK(exactly_once(50000, 100000, &seen));
    for (int w : seen) CHECK(w < max_pool_workers());
}

void test_exceptions_reach_the_caller() {
    for (int threads : {1, 4}) {
        std::atomic<long> ran{0};
        bool caught = false;
        try {
            parallel_for(10000, threads, [&](long item, int) {
                ran.fetch_add(1);
                if (item == 77) throw std::runtime_error("item 77");
                // Items take a little time, so the other workers cannot finish all 10000
                // while the exception unwinds (slow under ASan): the check below is about
                // the hand-out stopping, not about a race.
                std::this_thread::sleep_for(std::chrono::microseconds(20));
            });
        } catch (const std::runtime_error& e) {
            caught = std::string(e.what()) == "item 77";
        }
        CHECK(caught);
        CHECK(ran.load() < 10000);  // handing out stopped
    }
    // Every item throws: exactly one exception arrives, and the pool still works afterwards.
    CHECK_THROWS(std::logic_error,
                 parallel_for(1000, 4, [](long, int) { throw std::logic_error("all"); }));
    CHECK(exactly_once(1000, 4));
}

void test_concurrent_and_nested_calls() {
    // Several threads call at once (two renderers in two Python threads do): each call
    // completes with its own items, whatever the pool's threads are busy with.
    std::atomic<int> good{0};
    std::vector<std::thread> callers;
    for (int c = 0; c < 6; ++c) {
        callers.emplace_back([&, c] {
            bool ok = true;
            for (int r = 0; r < 40; ++r) ok = ok && exactly_once(500 + 37 * c, 1 + (c + r) % 5);
            if (ok) good.fetch_add(1);
        });
    }
    for (auto& t : callers) t.join();
    CHECK(good.load() == 6);

    // A call from inside an item never waits for the (busy) outer workers.
    std::vector<std::atomic<int>> hits(64 * 64);
    parallel_for(64, 4, [&](long outer, int) {
        parallel_for(64, 4, [&](long inner, int) { hits[outer * 64 + inner].fetch_add(1); });
    });
    bool all_once = true;
    for (auto& h : hits) all_once = all_once && h.load() == 1;
    CHECK(all_once);
}

void test_pool_is_reused() {
    const int before = pool_threads();
    for (int r = 0; r < 2000; ++r) parallel_for(8, 4, [](long, int) {});
    CHECK(pool_threads() <= max_pool_workers() - 1);
    CHECK(pool_threads() >= before);
    std::printf("pool: %d threads (cap %d workers per call)\n", pool_threads(), max_pool_workers());
}

// Poll `ready` every 100 us for up to `seconds`.
template <typename Ready>
bool eventually(Ready&& ready, double seconds = 5.0) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
    while (std::chrono::steady_clock::now() < until) {
        if (ready()) return true;
        std::this_thread::sleep_for(std::chrono::microseconds(100));
    }
    return ready();
}

void test_prewake() {
    // Idle pool threads fall asleep; prewake_pool() wakes each sleeping one (it spins again,
    // finds no work, sleeps again); calls made around and during prewakes still run every
    // item exactly once. Cheap and harmless when nothing sleeps, or before any pool exists.
    parallel_for(64, 3, [](long, int) {});
    const int threads = pool_threads();
    CHECK(threads >= 1);
    CHECK(eventually([&] { return detail::sleeping_threads_for_testing() == threads; }));
    const long before = detail::prewake_wakeups_for_testing();
    prewake_pool();
    CHECK(eventually([&] { return detail::prewake_wakeups_for_testing() >= before + threads; }));
    CHECK(eventually([&] { return detail::sleeping_threads_for_testing() == threads; }));
    bool ok = true;
    for (int r = 0; r < 200; ++r) {
        prewake_pool();
        ok = ok && exactly_once(300 + r, 1 + r % 4);
        if (r % 50 == 0) std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    CHECK(ok);
    std::atomic<bool> stop{false};
    std::thread waker([&] {
        while (!stop.load()) prewake_pool();
    });
    for (int r = 0; r < 200; ++r) ok = ok && exactly_once(200 + r, 2 + r % 3);
    stop = true;
    waker.join();
    CHECK(ok);
}

}  // namespace

int main() {
    test_thread_creation_failure_falls_back();
    test_every_item_once_and_worker_ids_in_range();
    test_exceptions_reach_the_caller();
    test_concurrent_and_nested_calls();
    test_pool_is_reused();
    test_prewake();
    return TEST_MAIN_RESULT();
}
