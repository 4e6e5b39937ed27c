// The checks of a mesh's arrays that both the scene's reader and zr_render make: loops of
// integer arithmetic without early exit, so that they compile to vector instructions (a
// comparison of doubles or an unsigned max would not).
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>

namespace zr {

// Whether every one of v[0 .. n) is finite.
inline bool finite(const double *v, size_t n) {
    const uint64_t exponent = 0x7ff0000000000000u, one = 0x0010000000000000u;
    uint64_t carry = 0;
    for (size_t i = 0; i < n; ++i) {
        uint64_t bits;
        std::memcpy(&bits, v + i, sizeof bits);
        carry |= (bits & exponent) + one;  // reaches bit 63 only from an all-ones exponent: inf, NaN
    }
    return !(carry >> 63);
}

// Whether every one of v[0 .. n) is below bound.
inline bool all_below(const uint32_t *v, size_t n, uint64_t bound) {
    uint64_t below = ~uint64_t(0);
    for (size_t i = 0; i < n; ++i) below &= uint64_t(v[i]) - bound;  // bit 63 stays set while v[i] < bound
    return below >> 63;
}

}  // namespace zr
