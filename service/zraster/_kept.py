"""Memory mappings kept from one load or request to the next: a fresh page costs the kernel
a fault and a zeroing when it is first written (~2-3 us here), a kept one nothing."""

from __future__ import annotations

import weakref
from _thread import allocate_lock  # threading.Lock itself: importing threading costs 0.6 ms

import numpy as np


class KeptMappings:
    """Anonymous mappings in 4 KiB pages, lent as numpy arrays. Not np.empty: numpy asks
    the kernel for transparent huge pages for any array over 4 MB, and a fresh huge page
    costs more here than the small pages it replaces, most of all for a reservation of
    which only part is written. A mapping is lent again only once the array lent over it
    is gone, and with it every view of it (a view's base is that array). At most `keep`
    mappings are kept, the biggest, each of at most max_bytes."""

    def __init__(self, keep: int, max_bytes: int, what: str):
        self._keep, self._max_bytes, self._what = keep, max_bytes, what
        self._kept: list = []  # [mapping, weak reference to the array lent over it], biggest first
        self._lock = allocate_lock()

    def lend(self, count: int, dtype) -> np.ndarray:
        """count items of dtype, not all of them zero; MemoryError when they cannot be mapped."""
        size = count * np.dtype(dtype).itemsize
        with self._lock:
            for kept in reversed(self._kept):  # the smallest that holds them
                if len(kept[0]) >= size and kept[1]() is None:
                    array = np.frombuffer(kept[0], dtype=dtype, count=count)
                    kept[1] = weakref.ref(array)
                    return array
        import mmap  # here, not at import: a cold first render never needs it (~0.3 ms)

        try:
            memory = mmap.mmap(-1, max(size, 1))
        except OSError as e:  # ENOMEM: what np.empty would raise as MemoryError (the service's 503)
            raise MemoryError(f"cannot map {size} bytes for {self._what}: {e.strerror}") from None
        if hasattr(mmap, "MADV_NOHUGEPAGE"):  # Linux; elsewhere the kernel's default stands
            memory.madvise(mmap.MADV_NOHUGEPAGE)
        array = np.frombuffer(memory, dtype=dtype, count=count)  # keeps the mapping alive, as do its views
        if size <= self._max_bytes:
            with self._lock:
                self._kept.append([memory, weakref.ref(array)])
                self._kept.sort(key=lambda kept: -len(kept[0]))
                del self._kept[self._keep:]  # a mapping let go lives on in the array lent over it
        return array
