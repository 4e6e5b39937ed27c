"""The cffi binding: the core's own header, the shared library beside it, nothing else.

ABI mode (``ffi.dlopen``) on purpose: every call is coarse (one render, one batch of
colors), so cffi's per-call cost is immaterial, and the library stays a plain CMake
target that serves every Python version. The declarations come from the installed
``zraster.h`` itself, parsed once when the package is built into the out-of-line module
``_ffi`` (service/ffi_build.py), so they cannot drift and import needs no C parser.
What ABI mode cannot check, the struct layouts, is checked below against the library.

The library is found beside this module. importlib.resources would find the same file
(a shared library is never loaded from a zip), but importing it cost 14 ms of a 33 ms
cold import, measured with ``python -X importtime``.
"""

from __future__ import annotations

import atexit
import os
from _thread import allocate_lock  # threading.Lock itself: importing threading costs 0.6 ms
from contextlib import contextmanager

from ._ffi import ffi

_STRUCTS = ("zr_error", "zr_camera", "zr_light", "zr_material", "zr_object", "zr_scene", "zr_stats",
            "zr_target", "zr_buffer", "zr_mesh_file", "zr_limits", "zr_read_input", "zr_read_stats")


def _load():
    override = os.environ.get("ZRASTER_CORE_LIBRARY")  # e.g. the sanitizer build, in CI
    if override:
        lib = ffi.dlopen(override)
    else:
        here = os.path.dirname(os.path.abspath(__file__))
        libraries = sorted(name for name in os.listdir(here) if name.startswith("libzraster"))
        if not libraries:
            raise ImportError("the zraster core library is missing: reinstall with `pip install .`")
        lib = ffi.dlopen(os.path.join(here, libraries[0]))
    for index, name in enumerate(_STRUCTS):
        if lib.zr_struct_size(index) != ffi.sizeof(name):
            raise ImportError(f"zraster.h and the core library disagree on sizeof({name})")
    return lib


lib = _load()

CORE_VERSION: str = ffi.string(lib.zr_version()).decode()


class CoreError(RuntimeError):
    """The core reported a failure that the Python layer did not foresee."""


class RenderCancelled(RuntimeError):
    """A render, or the reading of its scene, stopped because its Cancel was set."""


def record(struct: str, fields: tuple):
    """The C struct as a numpy record dtype at cffi's own offsets, so an array of structs is
    filled or read one field for all at a time. fields: (name, numpy format, its path in
    the struct) for each field the record names."""
    import numpy as np  # here: the binding itself needs no numpy

    return np.dtype({"names": [name for name, _, _ in fields], "formats": [kind for _, kind, _ in fields],
                     "offsets": [ffi.offsetof(struct, *path) for _, _, path in fields], "itemsize": ffi.sizeof(struct)})


def check(status: int, err) -> None:
    """Turn a zr_status and its per-call message into the matching exception."""
    if status == lib.ZR_OK:
        return
    message = ffi.string(err.message).decode("utf-8", "replace")
    if status == lib.ZR_INVALID:
        raise ValueError(message)
    if status == lib.ZR_NO_MEMORY:
        raise MemoryError(message)
    if status == lib.ZR_CANCELLED:
        raise RenderCancelled(message)
    raise CoreError(message)


# Workspaces keep a call's memory for the next (zr_workspace_new): a render's big arrays, a
# read's parser and text, so warm calls skip the kernel's zeroing of fresh pages. A call
# takes an idle one or makes one, and gives it back; at most _IDLE wait, each keeping at
# most _KEPT_BYTES.
_IDLE = 2
_KEPT_BYTES = 384 << 20
_idle: list = []
_idle_lock = allocate_lock()


@contextmanager
def workspace():
    """An idle workspace, or a new one, for one call of the core."""
    with _idle_lock:
        taken = _idle.pop() if _idle else None
    if taken is None:
        out, err = ffi.new("zr_workspace **"), ffi.new("zr_error *")
        check(lib.zr_workspace_new(_KEPT_BYTES, out, err), err)
        taken = ffi.gc(out[0], lib.zr_workspace_free)
    try:
        yield taken
    finally:
        with _idle_lock:
            if len(_idle) < _IDLE:
                _idle.append(taken)


def release_idle_workspaces() -> None:
    """Free the memory the idle workspaces keep (a server gone quiet gives it back)."""
    with _idle_lock:
        _idle.clear()


# Freed while the core is still loaded: at interpreter exit modules are torn down in no
# set order, and a workspace freed after the library is unloaded would call into nothing.
atexit.register(_idle.clear)
