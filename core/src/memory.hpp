// The allocator of a render's big arrays (vertices, triangles, bins). A 1M-triangle
// frame touches ~200 MB: in 4 KiB pages a sixth of its time went to page faults.
#pragma once

#include <sys/mman.h>

#include <cstddef>
#include <cstdlib>
#include <new>
#include <utility>
#include <vector>

namespace zr {

constexpr size_t kHugePage = size_t(2) << 20;

template <class T>
struct BigAllocator {
    using value_type = T;
    BigAllocator() = default;
    template <class U>
    BigAllocator(const BigAllocator<U> &) {}

    T *allocate(size_t n) {
        size_t bytes = n * sizeof(T);
        if (bytes < kHugePage) return static_cast<T *>(::operator new(bytes));
        size_t rounded = (bytes + kHugePage - 1) / kHugePage * kHugePage;
        void *p = std::aligned_alloc(kHugePage, rounded);
        if (!p) throw std::bad_alloc();
        madvise(p, rounded, MADV_HUGEPAGE);  // a hint: without transparent huge pages it is a no-op
        return static_cast<T *>(p);
    }
    void deallocate(T *p, size_t n) {
        if (n * sizeof(T) < kHugePage) ::operator delete(p);
        else std::free(p);
    }
    // resize() default-initializes: every element is written before it is read, so
    // zero-filling it first would only cost a pass over memory.
    template <class U>
    void construct(U *p) noexcept { ::new (static_cast<void *>(p)) U; }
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
