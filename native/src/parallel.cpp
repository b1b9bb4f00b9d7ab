// SPDX-License-Identifier: BSD-3-Clause
// The process-wide worker pool behind parallel_for (see parallel.hpp for the contract).
#include "shearcast/parallel.hpp"

#include <chrono>
#include <deque>
#include <mutex>
#include <system_error>
#include <vector>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#if defined(__unix__) || defined(__APPLE__)
#include <unistd.h>
#define SHEARCAST_HAVE_GETPID 1
#endif

namespace shearcast {

int max_pool_workers() {
    static const int cap = 4 * resolve_threads(0);
    return cap;
}

namespace detail {

namespace {

#if defined(SHEARCAST_HAVE_GETPID)
long process_id() { return static_cast<long>(::getpid()); }
#else
long process_id() { return 0; }
#endif

std::atomic<int> thread_budget{-1};

// Before sleeping on a condition variable, a pool thread looking for work (and a caller
// waiting for its helpers) spins this long: a frame runs several short parallel regions
// back to back (shear-warp: bands, then the warp's rows), and waking a sleeping thread took
// ~30 us here, as long as a whole small region (the microbenchmark in docs/architecture.md).
constexpr std::chrono::microseconds kSpin{100};

inline void cpu_relax() {
#if defined(__SSE2__)
    _mm_pause();
#elif defined(__aarch64__)
    __asm__ __volatile__("yield");
#endif
}

// Spin until ready() or kSpin has passed; true when ready() held.
template <typename Ready>
bool spin_until(Ready&& ready) {
    const auto until = std::chrono::steady_clock::now() + kSpin;
    for (;;) {
        for (int i = 0; i < 64; ++i) {
            if (ready()) return true;
            cpu_relax();
        }
        if (std::chrono::steady_clock::now() >= until) return ready();
        // Give the core to any other runnable thread (on a loaded machine a spinning pool
        // thread would otherwise delay the very caller it waits for).
        std::this_thread::yield();
    }
}

class Pool {
  public:
    // The pool of this process. It is never destroyed (its threads sleep until the process
    // ends); a forked child, which inherits the memory but not the threads, gets a new one.
    static Pool& instance() {
        static std::atomic<Pool*> current{nullptr};
        const long pid = process_id();
        Pool* p = current.load(std::memory_order_acquire);
        if (p != nullptr && p->pid_ == pid) return *p;
        // Lock-free creation (a mutex could be inherited locked by a forked child): the
        // loser of a race deletes its pool, which has no threads yet.
        Pool* fresh = new Pool(pid);
        if (current.compare_exchange_strong(p, fresh, std::memory_order_acq_rel)) return *fresh;
        delete fresh;
        return *p;
    }

    bool submit(PoolJob& job, int helpers) {
        std::lock_guard<std::mutex> lock(mutex_);
        // Grow until the idle threads cover the request, within the cap; a thread that
        // cannot be created leaves the call with the workers it already has.
        const int cap = max_pool_workers() - 1;
        while (idle_ < helpers && static_cast<int>(threads_.size()) < cap) {
            try {
                if (thread_budget.load() == 0) {
                    throw std::system_error(std::make_error_code(std::errc::resource_unavailable_try_again));
                }
                threads_.emplace_back([this] { work(); });
                if (thread_budget.load() > 0) thread_budget.fetch_sub(1);
            } catch (...) {
                break;
            }
            ++idle_;
        }
        if (idle_ == 0) return false;
        try {
            queue_.push_back(&job);
        } catch (...) {
            return false;
        }
        queued_.store(static_cast<int>(queue_.size()), std::memory_order_release);
        job.helpers_wanted = helpers;
        job.queued = true;
        if (helpers >= idle_) {
            wake_.notify_all();
        } else {
            for (int h = 0; h < helpers; ++h) wake_.notify_one();
        }
        return true;
    }

    int threads() {
        std::lock_guard<std::mutex> lock(mutex_);
        return static_cast<int>(threads_.size());
    }

    // Wake the sleeping threads without work: they spin again (work()).
    void prewake() {
        if (sleeping_.load(std::memory_order_acquire) == 0) return;
        std::lock_guard<std::mutex> lock(mutex_);
        ++wake_generation_;
        wake_.notify_all();
    }

    void retire(PoolJob& job) {
        std::unique_lock<std::mutex> lock(mutex_);
        close(job);
        if (job.active.load() != 0) {
            lock.unlock();
            spin_until([&] { return job.active.load(std::memory_order_acquire) == 0; });
            // Taken again even when the spin saw 0: the last helper decrements and notifies
            // under the lock, so once we hold it that helper is done with job.
            lock.lock();
        }
        job.done.wait(lock, [&] { return job.active.load() == 0; });
    }

  private:
    explicit Pool(long pid) : pid_(pid) {}

    // Remove a job from the queue: no further helper joins it.
    void close(PoolJob& job) {
        if (!job.queued) return;
        job.queued = false;
        for (auto it = queue_.begin(); it != queue_.end(); ++it) {
            if (*it == &job) {
                queue_.erase(it);
                break;
            }
        }
        queued_.store(static_cast<int>(queue_.size()), std::memory_order_release);
    }

    // A pool thread: join the oldest open job, run its items, repeat.
    void work() {
        std::unique_lock<std::mutex> lock(mutex_);
        for (;;) {
            if (queue_.empty()) {
                // Spin a little before sleeping: the next region of a frame usually follows.
                lock.unlock();
                spin_until([&] { return queued_.load(std::memory_order_acquire) > 0; });
                lock.lock();
            }
            if (queue_.empty()) {
                // Asleep until work comes or prewake() asks for a spin ahead of it.
                const unsigned generation = wake_generation_;
                sleeping_.fetch_add(1, std::memory_order_acq_rel);
                wake_.wait(lock, [&] { return !queue_.empty() || wake_generation_ != generation; });
                sleeping_.fetch_sub(1, std::memory_order_acq_rel);
                if (queue_.empty()) {  // woken ahead of work: spin for it
                    prewake_wakeups_.fetch_add(1, std::memory_order_relaxed);
                    continue;
                }
            }
            PoolJob& job = *queue_.front();
            const int worker = ++job.helpers_joined;  // 1 .. helpers_wanted
            if (job.helpers_joined >= job.helpers_wanted) close(job);
            ++job.active;
            --idle_;
            lock.unlock();
            run_items(job, worker);
            lock.lock();
            ++idle_;
            // Notify under the lock: once active is 0 the caller may return and destroy job.
            if (--job.active == 0) job.done.notify_all();
        }
    }

    const long pid_;
    std::mutex mutex_;
    std::condition_variable wake_;
    std::deque<PoolJob*> queue_;
    std::atomic<int> queued_{0};        // queue_.size(), for spinning threads (no lock)
    std::vector<std::thread> threads_;  // never joined: the pool lives as long as the process
    int idle_ = 0;                      // threads not running a job's items
    unsigned wake_generation_ = 0;      // bumped by prewake() (guarded by mutex_)
    std::atomic<int> sleeping_{0};      // threads waiting on wake_ (read without the lock)

  public:
    std::atomic<long> prewake_wakeups_{0};  // for tests
    int sleeping() const { return sleeping_.load(); }
};

}  // namespace

void run_items(PoolJob& job, int worker) noexcept {
    try {
        for (long item = job.next.fetch_add(1); item < job.n; item = job.next.fetch_add(1)) {
            job.invoke(job.fn, item, worker);
        }
    } catch (...) {
        // Stop handing out items; keep the first exception for the caller (retire() orders a
        // helper's write before the caller's read).
        job.next.store(job.n);
        std::lock_guard<std::mutex> lock(job.error_mutex);
        if (!job.error) job.error = std::current_exception();
    }
}

bool submit(PoolJob& job, int helpers) noexcept {
    try {
        return Pool::instance().submit(job, helpers);
    } catch (...) {
        return false;  // no pool (out of memory): the caller runs alone
    }
}

void retire(PoolJob& job) noexcept { Pool::instance().retire(job); }

int set_thread_budget_for_testing(int budget) { return thread_budget.exchange(budget); }

int sleeping_threads_for_testing() { return Pool::instance().sleeping(); }
long prewake_wakeups_for_testing() { return Pool::instance().prewake_wakeups_.load(); }


}  // namespace detail

int pool_threads() { return detail::Pool::instance().threads(); }

void prewake_pool() noexcept {
    try {
        detail::Pool::instance().prewake();
    } catch (...) {
        // no pool (out of memory): nothing to wake
    }
}

}  // namespace shearcast
