// The allocator of a render's big arrays (vertices, triangles, bins): resize() leaves
// elements unset, as every one is written before it is read; zero-filling them first
// would cost a pass over up to a few hundred MB. (Huge pages were tried twice and dropped:
// on a VM that hands free 2 MB blocks back to its host, as virtio-balloon free page
// reporting does, a fresh huge page costs ~12 us per 4 KiB against ~2.7 for a small page,
// and a cold 1M-triangle render was no faster, with some runs more than twice as slow.)
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <new>
#include <utility>
#include <vector>
#if defined(__linux__)
#include <sys/mman.h>
#include <unistd.h>
#endif

namespace zr {

// Skew: the array starts that many elements past where its allocation does. glibc maps
// each big allocation from a fresh page, so two arrays of the same element size start at
// the same offset in a page; streamed into at the same index in one loop, they then slowed
// the stores down (the transform of a warm 400k-triangle frame ~5.2 ms, ~1.8 skewed apart).
template <class T, size_t Skew = 0>
struct BigAllocator {
    using value_type = T;
    template <class U>
    struct rebind {
        using other = BigAllocator<U, Skew>;
    };
    BigAllocator() = default;
    template <class U>
    BigAllocator(const BigAllocator<U, Skew> &) {}

    T *allocate(size_t n) { return std::allocator<T>().allocate(n + Skew) + Skew; }
    void deallocate(T *p, size_t n) { std::allocator<T>().deallocate(p - Skew, n + Skew); }
    template <class U>
    void construct(U *p) noexcept { ::new (static_cast<void *>(p)) U; }  // default-initialized
    template <class U, class... A>
    void construct(U *p, A &&...a) { ::new (static_cast<void *>(p)) U(std::forward<A>(a)...); }

    template <class U>
    bool operator==(const BigAllocator<U, Skew> &) const { return true; }
    template <class U>
    bool operator!=(const BigAllocator<U, Skew> &) const { return false; }
};

template <class T, size_t Skew = 0>
using BigVector = std::vector<T, BigAllocator<T, Skew>>;

// The whole pages of memory just allocated, faulted in by one call rather than a fault
// per page as they are first written (a cold 400k-triangle transform: ~8.4 -> ~7.3 ms).
// Only advice: a kernel before 5.14 refuses it, and the pages fault in as they are written.
inline void populate(void *begin, size_t bytes) {
#if defined(__linux__) && defined(MADV_POPULATE_WRITE)
    const uintptr_t page = uintptr_t(sysconf(_SC_PAGESIZE));
    const uintptr_t lo = (uintptr_t(begin) + page - 1) & ~(page - 1), hi = (uintptr_t(begin) + bytes) & ~(page - 1);
    if (hi > lo) madvise(reinterpret_cast<void *>(lo), hi - lo, MADV_POPULATE_WRITE);
#else
    (void)begin, (void)bytes;
#endif
}

}  // namespace zr
