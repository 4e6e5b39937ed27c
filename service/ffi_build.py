"""Write cffi's out-of-line ABI module for the core: python ffi_build.py zraster.h OUT.py

CMake runs this when the Python package is built (see CMakeLists.txt). The module holds
the declarations of the header it is given, between ZR_CDEF_BEGIN and ZR_CDEF_END, already
parsed: importing it needs no C parser, where parsing the header at import (pycparser)
took about half of a cold `import zraster`.
"""

import re
import sys

import cffi


def declarations(header: str) -> str:
    match = re.search(r"/\* ZR_CDEF_BEGIN \*/(.*)/\* ZR_CDEF_END \*/", header, re.S)
    if match is None:
        sys.exit("zraster.h has no ZR_CDEF_BEGIN ... ZR_CDEF_END section")
    return match.group(1)


def main(header_path: str, out_path: str) -> None:
    with open(header_path, encoding="utf-8") as f:
        header = f.read()
    ffi = cffi.FFI()
    ffi.cdef(declarations(header))
    ffi.set_source("zraster._ffi", None)  # None: ABI mode, nothing to compile
    ffi.emit_python_code(out_path)


if __name__ == "__main__":
    main(*sys.argv[1:])
