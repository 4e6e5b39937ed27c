"""Image files through OpenImageIO: PNG and TIFF from 8-bit pixels, EXR from linear floats."""

from __future__ import annotations

import os

import numpy as np

FORMATS = {"png": "image/png", "tiff": "image/tiff", "exr": "image/x-exr"}

# zlib level 2 with the "up" filter. The 1080p frame of the 400k scene: with zlib-ng, which
# `zraster serve` preloads, ~32 ms for 556 kB (level 1: ~20 ms but 812 kB); with the
# system's zlib 1.2.13 ~53 ms for 580 kB (level 1: ~48 ms, 603 kB; OpenImageIO's default,
# level 6 with adaptive filters, ~140 ms).
PNG_COMPRESSION = 2
_PNG_FILTER_UP = 32


# A file system in memory, for the encoder's scratch file when it has room to spare: a
# 1080p PNG's write and read back cost ~2.6 ms more through /tmp on a disk (~10 ms stored).
_MEMORY_FS = "/dev/shm"


def _scratch_dir(width: int, height: int, item: int) -> str | None:
    """Where the scratch file goes: the memory file system when it holds four times the
    rawest file of this size and 256 MiB more (other renders write theirs too), else the
    default temporary directory (None)."""
    try:
        fs = os.statvfs(_MEMORY_FS)
    except OSError:  # none here (not Linux, or a container without it)
        return None
    room = fs.f_bavail * fs.f_frsize
    rawest = height * (width * 3 * item + 1)
    return _MEMORY_FS if os.access(_MEMORY_FS, os.W_OK) and room >= 4 * rawest + (256 << 20) else None


def _oiio():
    import OpenImageIO  # imported on first use: it costs ~20 ms at start-up

    return OpenImageIO


def load_encoder() -> None:
    """Import OpenImageIO now, not at the first image (a server's start-up)."""
    _oiio()


def encode(pixels: np.ndarray, fmt: str = "png", *, compression: int = PNG_COMPRESSION) -> bytes:
    """Encode an (H, W, 3) image (uint8 for png and tiff, float32 for exr) or an (H, W) one
    (uint16 for png, float32 for exr: a depth image).

    compression is PNG's zlib level, 0 (none, fastest) to 9 (smallest).
    """
    if pixels.ndim not in (2, 3):
        raise ValueError(f"{fmt}: needs an (H, W, 3) or (H, W) array, got shape {pixels.shape}")
    height, width = pixels.shape[:2]
    with ImageWriter(fmt, width, height, pixels.dtype, gray=pixels.ndim == 2, compression=compression) as out:
        out.write(pixels)
        return out.finish()


class ImageWriter:
    """An image file written by OpenImageIO a run of rows at a time, top to bottom, so a
    caller can encode rows while later ones are still being rendered; finish() gives the
    file's bytes. Use it as a context manager: its temporary file goes when it closes."""

    def __init__(self, fmt: str, width: int, height: int, dtype=np.uint8, *, gray: bool = False,
                 compression: int = PNG_COMPRESSION):
        if fmt not in FORMATS:
            raise ValueError(f"format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
        if isinstance(compression, bool) or not isinstance(compression, int) or not 0 <= compression <= 9:
            raise ValueError(f"compression: expected an integer 0 .. 9, got {compression!r}")
        want = np.float32 if fmt == "exr" else (np.uint16 if gray else np.uint8)
        if np.dtype(dtype) != want or (gray and fmt == "tiff"):
            raise ValueError(f"{fmt}: needs an (H, W, 3) {np.dtype(want).name} array" +
                             ("" if fmt == "tiff" else f" or an (H, W) {np.dtype(want).name} one"))
        oiio = _oiio()
        self._fmt, self._width, self._height, self._gray, self._dtype = fmt, width, height, gray, np.dtype(want)
        self._rows = 0
        kind = {np.dtype(np.float32): oiio.FLOAT, np.dtype(np.uint16): oiio.UINT16, np.dtype(np.uint8): oiio.UINT8}
        spec = oiio.ImageSpec(width, height, 1 if gray else 3, kind[self._dtype])
        if gray:
            spec.channelnames = ("Z",) if fmt == "exr" else ("Y",)
        if fmt == "exr":
            spec.attribute("compression", "zip")
        elif fmt == "png":
            spec.attribute("png:compressionLevel", compression)
            spec.attribute("png:filter", _PNG_FILTER_UP)
        # The Python bindings write only to files: encode into a private temporary one, in
        # memory where there is room.
        import tempfile  # here, not at import: it costs a cold start ~6 ms

        self._tmp = tempfile.TemporaryDirectory(prefix="zraster-", dir=_scratch_dir(width, height, self._dtype.itemsize))
        self._path = os.path.join(self._tmp.name, f"image.{fmt}")
        self._out = oiio.ImageOutput.create(self._path)
        if self._out is None:
            self._tmp.cleanup()
            raise RuntimeError(f"OpenImageIO cannot write {fmt}: {oiio.geterror()}")
        # Opened at the first rows: a writer given none (its render failed first) then leaves
        # no file to close, and libpng no "No IDATs written" on stderr.
        self._spec, self._opened = spec, False

    def write(self, rows: np.ndarray) -> None:
        """The next rows: an (n, W, 3) array, or (n, W) for a gray image."""
        shape = (self._width,) if self._gray else (self._width, 3)
        if rows.dtype != self._dtype or rows.ndim != len(shape) + 1 or rows.shape[1:] != shape:
            what = f"(H, {self._width}" + (")" if self._gray else ", 3)")
            raise ValueError(f"{self._fmt}: needs an {what} {self._dtype.name} array, got {rows.dtype.name} "
                             f"of shape {rows.shape}")
        if self._rows + len(rows) > self._height:
            raise ValueError(f"{self._fmt}: {self._rows + len(rows)} rows written to an image of {self._height}")
        pixels = np.ascontiguousarray(rows[..., None] if self._gray else rows)  # (n, W, channels)
        if not self._opened:
            if not self._out.open(self._path, self._spec):
                raise RuntimeError(f"OpenImageIO cannot write {self._fmt}: {self._out.geterror()}")
            self._opened = True
        if not self._out.write_scanlines(self._rows, self._rows + len(rows), 0, pixels):
            raise RuntimeError(f"OpenImageIO failed to write {self._fmt}: {self._out.geterror()}")
        self._rows += len(rows)

    def finish(self) -> bytes:
        """The file's bytes, once every row is written."""
        if self._rows != self._height:
            raise ValueError(f"{self._fmt}: {self._rows} of {self._height} rows written")
        out, self._out = self._out, None
        if not out.close():
            raise RuntimeError(f"OpenImageIO failed to write {self._fmt}: {out.geterror()}")
        with open(self._path, "rb") as f:
            return f.read()

    def __enter__(self) -> ImageWriter:
        return self

    def __exit__(self, *exc) -> None:
        if self._out is not None and self._opened:
            self._out.close()
        self._out = None
        self._tmp.cleanup()


def depth_png(depth: np.ndarray, near: float, far: float) -> np.ndarray:
    """Eye depth as 16-bit gray: 0 at the near plane, 65535 at far and where nothing was drawn."""
    scaled = np.clip((np.nan_to_num(depth, posinf=far) - near) / (far - near), 0, 1)
    return np.floor(scaled * 65535 + 0.5).astype(np.uint16)


def decode(data: bytes, suffix: str = "png") -> np.ndarray:
    """Read an encoded image back (uint8 for png/tiff, float32 for exr; 16-bit png as uint16)."""
    oiio = _oiio()
    import tempfile

    with tempfile.TemporaryDirectory(prefix="zraster-") as tmp:
        path = os.path.join(tmp, f"image.{suffix}")
        with open(path, "wb") as f:
            f.write(data)
        inp = oiio.ImageInput.open(path)
        if inp is None:
            raise ValueError(f"not a readable {suffix} image: {oiio.geterror()}")
        try:
            native = inp.spec().format
            fmt = oiio.FLOAT if suffix == "exr" else (oiio.UINT16 if native == oiio.UINT16 else oiio.UINT8)
            pixels = inp.read_image(fmt)
        finally:
            inp.close()
        return np.asarray(pixels)
