// A zr_workspace: memory one call keeps for the next, a render's big arrays and a read's
// parser and text, so warm calls do not wait for the kernel to hand out fresh pages.
#pragma once

#include "pipeline.hpp"

#include <atomic>
#include <memory>

namespace zr {

struct ReaderMemory;  // read.cpp
struct FreeReaderMemory {
    void operator()(ReaderMemory *memory) const;
};

}  // namespace zr

struct zr_workspace {
    std::atomic<bool> busy{false};  // one call at a time
    uint64_t max_bytes = 0;
    zr::Arrays arrays;
    std::unique_ptr<zr::ReaderMemory, zr::FreeReaderMemory> reader;
};
