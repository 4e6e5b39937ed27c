"""Image files through OpenImageIO: PNG and TIFF from 8-bit pixels, EXR from linear floats."""

from __future__ import annotations

import os
import tempfile

import numpy as np
import OpenImageIO as oiio

FORMATS = {"png": "image/png", "tiff": "image/tiff", "exr": "image/x-exr"}


def encode(pixels: np.ndarray, fmt: str = "png") -> bytes:
    """Encode an (H, W, 3) image: uint8 for png and tiff, float32 for exr."""
    if fmt not in FORMATS:
        raise ValueError(f"format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    want = np.float32 if fmt == "exr" else np.uint8
    if pixels.dtype != want or pixels.ndim != 3 or pixels.shape[2] != 3:
        raise ValueError(f"{fmt}: needs an (H, W, 3) {np.dtype(want).name} array")
    height, width, _ = pixels.shape
    spec = oiio.ImageSpec(width, height, 3, oiio.FLOAT if fmt == "exr" else oiio.UINT8)
    if fmt == "exr":
        spec.attribute("compression", "zip")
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
