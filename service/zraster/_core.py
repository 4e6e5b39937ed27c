"""The cffi binding: the core's own header, the shared library beside it, nothing else.

ABI mode (``ffi.dlopen``) on purpose: every call is coarse (one render, one batch of
colors), so cffi's per-call cost is immaterial, the library stays a plain CMake
target that serves every Python version, and the declarations are read from the
installed ``zraster.h`` itself, so they cannot drift from the library. What ABI mode
cannot check, the struct layouts, is checked below against the compiled library.
"""

from __future__ import annotations

import importlib.resources
import os
import re

import cffi

_STRUCTS = ("zr_error", "zr_camera", "zr_light", "zr_material", "zr_object", "zr_scene", "zr_stats",
            "zr_target")


def _declarations(header: str) -> str:
    match = re.search(r"/\* ZR_CDEF_BEGIN \*/(.*)/\* ZR_CDEF_END \*/", header, re.S)
    if match is None:
        raise ImportError("zraster.h has no ZR_CDEF_BEGIN ... ZR_CDEF_END section")
    return match.group(1)


def _load() -> tuple[cffi.FFI, object]:
    package = importlib.resources.files("zraster")
    ffi = cffi.FFI()
    ffi.cdef(_declarations((package / "zraster.h").read_text(encoding="utf-8")))
    override = os.environ.get("ZRASTER_CORE_LIBRARY")  # e.g. the sanitizer build, in CI
    if override:
        lib = ffi.dlopen(override)
    else:
        libraries = [p for p in package.iterdir() if p.name.startswith("libzraster")]
        if not libraries:
            raise ImportError("the zraster core library is missing: reinstall with `pip install .`")
        with importlib.resources.as_file(libraries[0]) as path:
            lib = ffi.dlopen(str(path))
    for index, name in enumerate(_STRUCTS):
        if lib.zr_struct_size(index) != ffi.sizeof(name):
            raise ImportError(f"zraster.h and the core library disagree on sizeof({name})")
    return ffi, lib


ffi, lib = _load()

CORE_VERSION: str = ffi.string(lib.zr_version()).decode()


class CoreError(RuntimeError):
    """The core reported a failure that the Python layer did not foresee."""


class RenderCancelled(RuntimeError):
    """A render stopped because its Cancel was set."""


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
