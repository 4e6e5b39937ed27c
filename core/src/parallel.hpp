// Splitting a loop over the render's workers: the chunks are fixed by the count
// alone and each writes only its own elements, so results never depend on timing.
#pragma once

#include <algorithm>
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

template <class Body>
void parallel_for(int threads, size_t n, size_t grain, Body body) {
    size_t chunks = std::min<size_t>(size_t(std::max(1, threads)), (n + grain - 1) / std::max<size_t>(1, grain));
    if (chunks <= 1) {
        body(size_t(0), n);
        return;
    }
    std::vector<std::exception_ptr> failure(chunks);
    auto run = [&](size_t c) {
        try {
            body(n * c / chunks, n * (c + 1) / chunks);
        } catch (...) {
            failure[c] = std::current_exception();
        }
    };
    std::vector<std::thread> pool;
    for (size_t c = 1; c < chunks; ++c) pool.emplace_back(run, c);
    run(0);
    for (std::thread &t : pool) t.join();
    for (const std::exception_ptr &e : failure)
        if (e) std::rethrow_exception(e);
}

}  // namespace zr
