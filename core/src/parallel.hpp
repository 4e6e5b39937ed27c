// Splitting a loop over the render's workers: the pieces are fixed by the count alone
// and each writes only its own elements, so results never depend on timing.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <thread>
#include <vector>

namespace zr {

// Workers for a call asked for `wanted`: 0 means one per core.
inline int worker_count(int32_t wanted) {
    return wanted > 0 ? wanted : int(std::max(1u, std::min(64u, std::thread::hardware_concurrency())));
}

// Workers for a pass over `elements` small items: one below 64 Ki, where starting a
// thread costs more than it saves.
inline int worth_threads(int32_t wanted, uint64_t elements) {
    return elements < (uint64_t(1) << 16) ? 1 : worker_count(wanted);
}

// Pieces per worker: a worker on a core the machine slows down takes fewer of them.
constexpr size_t kPiecesPerWorker = 8;

// body(begin, end) over [0, n) cut into fixed pieces of at least `grain` (the last may be
// shorter), taken in turn by up to `threads` workers. A piece that throws stops only itself;
// the first failing piece's exception is rethrown, the same one for any number of workers.
template <class Body>
void parallel_for(int threads, size_t n, size_t grain, Body body) {
    const size_t most = (n + grain - 1) / std::max<size_t>(1, grain);
    const size_t workers = std::min<size_t>(size_t(std::max(1, threads)), most);
    if (workers <= 1) {
        body(size_t(0), n);
        return;
    }
    const size_t pieces = std::min(most, workers * kPiecesPerWorker);
    std::vector<std::exception_ptr> failure(pieces);
    std::atomic<size_t> next{0};
    auto run = [&] {
        for (size_t p = next++; p < pieces; p = next++) {
            try {
                body(n * p / pieces, n * (p + 1) / pieces);
            } catch (...) {
                failure[p] = std::current_exception();
            }
        }
    };
    std::vector<std::thread> pool;
    for (size_t w = 1; w < workers; ++w) pool.emplace_back(run);
    run();
    for (std::thread &t : pool) t.join();
    for (const std::exception_ptr &e : failure)
        if (e) std::rethrow_exception(e);
}

}  // namespace zr
