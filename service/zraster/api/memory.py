"""The process's memory: glibc's allocator tuned for reuse between requests, and memory given
back to the system when the server is quiet and holds much more than at idle."""

from __future__ import annotations

import ctypes
import gc
import os
import platform
import threading
from contextlib import contextmanager

from .. import _core, image

_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096
_GLIBC = platform.libc_ver()[0] == "glibc"
_trim_lock = threading.Lock()
trims = 0  # how many times memory was given back: a counter the tests read


def resident_bytes() -> int:
    """This process's resident memory (0 where /proc is missing)."""
    try:
        with open("/proc/self/statm", "rb") as f:
            return int(f.read().split()[1]) * _PAGE
    except OSError:
        return 0


def reuse_freed_memory() -> None:
    """Let glibc keep freed memory for the next request (elsewhere the allocator's defaults stand).

    By default it hands every freed block over a few MiB straight back to the kernel, so
    each request's body, text and arrays land on fresh pages the kernel must fault in and
    zero: 9400 page faults (~15 ms) for a 19 MB body. With blocks up to 32 MiB served from
    the heap, and up to 256 MiB of freed heap kept, the next request reuses them; what a
    big request leaves beyond that is given back by give_back_if_over once the server is quiet."""
    if _GLIBC:
        mallopt = ctypes.CDLL(None).mallopt
        m_trim_threshold, m_mmap_threshold = -1, -3  # malloc.h
        mallopt(m_mmap_threshold, 32 << 20)
        mallopt(m_trim_threshold, 256 << 20)


def give_back_if_over(idle: int, above: int) -> bool:
    """When resident memory is more than `above` bytes over `idle`: the idle workspaces (the
    core's kept arrays and parser) freed, and malloc_trim of every arena, so the freed heap of
    big requests (in the work threads' own arenas too) goes back to the system."""
    global trims
    if not _GLIBC or resident_bytes() - idle <= above:
        return False
    with _trim_lock:  # one trim at a time: a second would walk the same arenas for nothing
        if resident_bytes() - idle <= above:
            return False
        _core.release_idle_workspaces()
        gc.collect()
        ctypes.CDLL(None).malloc_trim(0)
        trims += 1
    return True


@contextmanager
def startup_heap_frozen():
    """Leave the objects alive at start-up (modules, the app: never garbage) out of the
    garbage collections while the app runs: a /convert of many colors allocates lists by the
    hundred thousand, and the collector's passes over the older generations would scan the
    whole start-up heap again each time. What requests allocate is collected as before.
    Unfrozen at shutdown, so that the interpreter's exit frees them (nanobind, OpenImageIO's
    binding, reports what it does not)."""
    image.load_encoder()  # loaded now rather than in the first request, and frozen with the rest
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()
