"""Image files through OpenImageIO: PNG and TIFF from 8-bit pixels, EXR from linear floats."""

from __future__ import annotations

import os
import tempfile

import numpy as np

FORMATS = {"png": "image/png", "tiff": "image/tiff", "exr": "image/x-exr"}

# zlib level 1 with the "up" filter: at 1920x1080 it encodes in ~29 ms against ~140 ms for
# OpenImageIO's default (level 6, adaptive filters), for files ~18% larger (bench in the notes).
PNG_COMPRESSION = 1
_PNG_FILTER_UP = 32


def _oiio():
    import OpenImageIO  # imported on first use: it costs ~20 ms at start-up

    return OpenImageIO


def encode(pixels: np.ndarray, fmt: str = "png", *, compression: int = PNG_COMPRESSION) -> bytes:
    """Encode an (H, W, 3) image: uint8 for png and tiff, float32 for exr.

    compression is PNG's zlib level, 0 (none, fastest) to 9 (smallest).
    """
    if fmt not in FORMATS:
        raise ValueError(f"format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    if isinstance(compression, bool) or not isinstance(compression, int) or not 0 <= compression <= 9:
        raise ValueError(f"compression: expected an integer 0 .. 9, got {compression!r}")
    oiio = _oiio()
    want = np.float32 if fmt == "exr" else np.uint8
    if pixels.dtype != want or pixels.ndim != 3 or pixels.shape[2] != 3:
        raise ValueError(f"{fmt}: needs an (H, W, 3) {np.dtype(want).name} array")
    height, width, _ = pixels.shape
    spec = oiio.ImageSpec(width, height, 3, oiio.FLOAT if fmt == "exr" else oiio.UINT8)
    if fmt == "exr":
        spec.attribute("compression", "zip")
    elif fmt == "png":
        spec.attribute("png:compressionLevel", compression)
        spec.attribute("png:filter", _PNG_FILTER_UP)
    # The Python bindings write only to files: encode into a private temporary one.
    with tempfile.TemporaryDirectory(prefix="zraster-") as tmp:
        path = os.path.join(tmp, f"image.{fmt}")
        out = oiio.ImageOutput.create(path)
        if out is None or not out.open(path, spec):
            raise RuntimeError(f"OpenImageIO cannot write {fmt}: {oiio.geterror()}")
        ok = out.write_image(np.ascontiguousarray(pixels))
        error = out.geterror()
        out.close()
        if not ok:
            raise RuntimeError(f"OpenImageIO failed to write {fmt}: {error}")
        with open(path, "rb") as f:
            return f.read()


def decode(data: bytes, suffix: str = "png") -> np.ndarray:
    """Read an encoded image back (uint8 for png/tiff, float32 for exr)."""
    oiio = _oiio()
    with tempfile.TemporaryDirectory(prefix="zraster-") as tmp:
        path = os.path.join(tmp, f"image.{suffix}")
        with open(path, "wb") as f:
            f.write(data)
        inp = oiio.ImageInput.open(path)
        if inp is None:
            raise ValueError(f"not a readable {suffix} image: {oiio.geterror()}")
        try:
            pixels = inp.read_image(oiio.FLOAT if suffix == "exr" else oiio.UINT8)
        finally:
            inp.close()
        return np.asarray(pixels)
