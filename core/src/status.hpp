// The C boundary: every entry point runs its body through guarded(), so no
// exception crosses into C and every failure becomes a status and a message.
#pragma once

#include "pipeline.hpp"

#include <cstdio>
#include <new>
#include <stdexcept>

namespace zr {

// Thrown where a valid document passes one of the caller's zr_limits: ZR_TOO_LARGE.
struct TooLarge : Invalid {
    using Invalid::Invalid;
};

inline int32_t report(zr_error *err, int32_t status, const char *message) {
    if (err) {
        err->status = status;
        std::snprintf(err->message, sizeof err->message, "%s", message);
    }
    return status;
}

template <class Body>
int32_t guarded(zr_error *err, Body &&body) {
    try {
        body();
        return report(err, ZR_OK, "");
    } catch (const TooLarge &e) {
        return report(err, ZR_TOO_LARGE, e.what());
    } catch (const Invalid &e) {
        return report(err, ZR_INVALID, e.what());
    } catch (const Cancelled &) {
        return report(err, ZR_CANCELLED, "render cancelled");
    } catch (const std::bad_alloc &) {
        return report(err, ZR_NO_MEMORY, "out of memory");
    } catch (const std::length_error &) {
        return report(err, ZR_NO_MEMORY, "out of memory");
    } catch (const std::exception &e) {
        return report(err, ZR_INTERNAL, e.what());
    } catch (...) {
        return report(err, ZR_INTERNAL, "unknown exception");
    }
}

}  // namespace zr
