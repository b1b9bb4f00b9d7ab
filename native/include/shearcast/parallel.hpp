// SPDX-License-Identifier: BSD-3-Clause
// A minimal work-sharing helper: `parallel_for(n, threads, fn)` calls fn(item, worker) for
// every item in [0, n) exactly once, on up to `threads` threads, handing out items dynamically
// from an atomic counter (Lacroute 1995: dynamic task partitioning balances uneven scanlines).
// Items must write disjoint outputs, so results never depend on the thread count or on which
// worker ran an item. Items are handed out in ascending order: when item i is handed out,
// every item below i has been handed out to a worker that is running it or has finished it,
// so an item may wait for lower items (never for higher ones) without deadlocking the call.
//
// Workers. The calling thread is always worker 0 and runs items itself; workers 1.. are idle
// threads of one process-wide pool that join the call while it still has items. A call
// therefore never waits for a thread that is busy elsewhere (concurrent calls from several
// threads, and nested calls from inside fn, cannot deadlock), and a call whose helpers are all
// busy simply runs on fewer threads. Worker ids are distinct within a call and lie in
// [0, min(threads, n, max_pool_workers())), so per-thread scratch sized by resolve_threads()
// may be indexed by worker.
//
// The pool is created lazily on the first call that wants helpers and grows on demand up to
// max_pool_workers() - 1 threads (4 x hardware_concurrency() workers per call, the caller
// included); a request above that cap runs with the cap. Threads live until the process ends.
// When a thread cannot be created (std::system_error, e.g. an address-space limit) the call
// goes on with the workers it has, at worst the caller alone. An exception thrown by fn stops
// the handing out of items and is re-thrown on the calling thread once every worker of the call
// has returned (the first one, if several throw). A child process made by fork() starts a pool
// of its own.
#pragma once

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <exception>
#include <mutex>
#include <thread>
#include <type_traits>

namespace shearcast {

// Number of worker threads for a request: <= 0 means "all hardware threads".
inline int resolve_threads(int requested) {
    if (requested > 0) return requested;
    unsigned hw = std::thread::hardware_concurrency();
    return hw == 0 ? 1 : static_cast<int>(hw);
}

// The most workers one parallel_for call uses (caller included): 4 x hardware threads.
int max_pool_workers();
// Threads the process-wide pool holds now (0 before the first call that wanted helpers).
int pool_threads();

// Wake the pool's sleeping threads ahead of work: each spins again for a while (as after a
// call) waiting for the next parallel_for. For callers that know a parallel call is coming but
// have serial work first (the Python around a frame): waking a sleeping thread takes tens of
// microseconds on a VM, which this overlaps with that work instead of adding it to the call.
// Cheap when no thread sleeps (an atomic load); never creates threads.
void prewake_pool() noexcept;

namespace detail {

// One parallel_for call as the pool sees it; lives on the caller's stack. Every field except
// the atomics is guarded by the pool's mutex.
struct PoolJob {
    void (*invoke)(void* fn, long item, int worker) = nullptr;
    void* fn = nullptr;
    long n = 0;
    std::atomic<long> next{0};    // the next item to hand out; n once stopped
    int helpers_wanted = 0;       // pool threads that may still join
    int helpers_joined = 0;       // worker ids handed out so far, minus the caller
    std::atomic<int> active{0};   // pool threads running this job's items now (changed under the pool's lock)
    bool queued = false;          // still open for helpers to join
    std::mutex error_mutex;       // guards error among the workers of this job
    std::exception_ptr error;     // the first exception thrown by fn
    std::condition_variable done; // signalled when active drops to 0
};

// Run items of `job` as `worker` until none are left; record the first exception.
void run_items(PoolJob& job, int worker) noexcept;
// Offer `job` to the pool's idle threads (growing the pool if it may); false when no helper
// can join, in which case the caller runs every item alone.
bool submit(PoolJob& job, int helpers) noexcept;
// Close `job` to new helpers and wait until the helpers that joined have returned.
void retire(PoolJob& job) noexcept;

// Fault injection for tests: after `budget` more pool threads, creating one throws
// std::system_error as an exhausted address space would; a negative budget (the default)
// never fails. Returns the previous budget.
int set_thread_budget_for_testing(int budget);

// For tests: pool threads asleep now, and how many times one was woken by prewake_pool()
// (woken with no work, it spins again) since the process started.
int sleeping_threads_for_testing();
long prewake_wakeups_for_testing();

}  // namespace detail

template <typename Fn>
void parallel_for(long n, int threads, Fn&& fn) {
    if (n <= 0) return;
    const int workers = static_cast<int>(
        std::min<long>(std::min(resolve_threads(threads), max_pool_workers()), n));
    if (workers <= 1) {
        for (long item = 0; item < n; ++item) fn(item, 0);
        return;
    }
    using F = std::remove_reference_t<Fn>;
    detail::PoolJob job;
    job.invoke = [](void* f, long item, int worker) { (*static_cast<F*>(f))(item, worker); };
    job.fn = const_cast<void*>(static_cast<const void*>(&fn));
    job.n = n;
    const bool shared = detail::submit(job, workers - 1);
    // The caller always works too, so the call finishes even when no helper ever joins.
    detail::run_items(job, 0);
    if (shared) detail::retire(job);
    if (job.error) std::rethrow_exception(job.error);
}

}  // namespace shearcast
