// The allocator of a render's big arrays (vertices, triangles, bins): resize() leaves
// elements unset, as every one is written before it is read; zero-filling them first
// would cost a pass over up to a few hundred MB. (Huge pages were tried and dropped:
// the kernel's compaction made a cold 1M-triangle render twice as slow.)
#pragma once

#include <cstddef>
#include <memory>
#include <new>
#include <utility>
#include <vector>

namespace zr {

template <class T>
struct BigAllocator {
    using value_type = T;
    BigAllocator() = default;
    template <class U>
    BigAllocator(const BigAllocator<U> &) {}

    T *allocate(size_t n) { return std::allocator<T>().allocate(n); }
    void deallocate(T *p, size_t n) { std::allocator<T>().deallocate(p, n); }
    template <class U>
    void construct(U *p) noexcept { ::new (static_cast<void *>(p)) U; }  // default-initialized
    template <class U, class... A>
    void construct(U *p, A &&...a) { ::new (static_cast<void *>(p)) U(std::forward<A>(a)...); }

    template <class U>
    bool operator==(const BigAllocator<U> &) const { return true; }
    template <class U>
    bool operator!=(const BigAllocator<U> &) const { return false; }
};

template <class T>
using BigVector = std::vector<T, BigAllocator<T>>;

}  // namespace zr
