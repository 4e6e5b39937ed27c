"""Color conversion between the scene format's color spaces, in the core, in double precision."""

from __future__ import annotations

import numpy as np

from . import _core

SPACES = {"rgb": 0, "srgb": 1, "xyz": 2, "xyy": 3, "yiq": 4, "cmy": 5, "cmyk": 6,
          "hsv": 7, "hls": 8, "lab": 9, "wavelength": 10, "dominant": 11}
SOURCE_ONLY = {"wavelength"}
TARGET_ONLY = {"dominant"}


def components(space: str) -> int:
    """How many numbers a color of this space has."""
    return int(_core.lib.zr_space_components(_space(space, "space")))


def _space(name, role: str) -> int:
    if not isinstance(name, str) or name not in SPACES:
        raise ValueError(f"{role}: unknown color space {name!r}; known: {', '.join(SPACES)}")
    return SPACES[name]


def _first_bad_element(values) -> str | None:
    """Where a list holds something that is not a number (booleans included)."""
    rows = values if isinstance(values, (list, tuple)) else [values]
    for i, row in enumerate(rows):
        items = row if isinstance(row, (list, tuple)) else [row]
        for j, x in enumerate(items):
            if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
                return f"{_where(i, j, row)}: expected a number, got {x!r}"
            if isinstance(x, int) and x.bit_length() > 1000 and _beyond_double(x):  # JSON allows any integer
                return f"{_where(i, j, row)}: an integer too large for a double"
    return None


def _where(i: int, j: int, row) -> str:
    return f"values[{i}][{j}]" if isinstance(row, (list, tuple)) else f"values[{i}]"


def _beyond_double(x: int) -> bool:
    try:
        float(x)
    except OverflowError:
        return True
    return False


def _as_array(values, space: str, k: int) -> np.ndarray:
    if isinstance(values, np.ndarray):
        if values.dtype.kind not in "iuf":
            raise ValueError(f"values: expected numbers, got an array of {values.dtype}")
        return values
    if isinstance(values, (list, tuple)):
        bad = _first_bad_element(values)
        if bad:
            raise ValueError(bad)
        try:
            return np.asarray(values, dtype=np.float64)
        except ValueError:  # ragged: name the first row of the wrong length
            for i, row in enumerate(values):
                n = len(row) if isinstance(row, (list, tuple)) else 1
                if n != k:
                    raise ValueError(f"values[{i}]: {_count(space, k)}, got {n}") from None
            raise
    if isinstance(values, (int, float, np.integer, np.floating)) and not isinstance(values, bool):
        if isinstance(values, int) and _beyond_double(values):
            raise ValueError("values: an integer too large for a double")
        return np.asarray([values], dtype=np.float64)
    raise ValueError(f"values: expected a color or a list of colors, got {type(values).__name__}")


def _count(space: str, k: int) -> str:
    return f"a {space} color has {k} component{'s' * (k > 1)}"


def convert(values, src: str, dst: str) -> np.ndarray:
    """Convert one color (a sequence of its components) or an (N, k) array of colors.

    Returns float64 of the same leading shape: (k',) for one color, (N, k') for N.
    A contiguous float64 (N, k) input is passed to the core without a copy.
    """
    s, d = _space(src, "from"), _space(dst, "to")
    if src in TARGET_ONLY:
        raise ValueError(f"from: {src} is a target space only")
    if dst in SOURCE_ONLY:
        raise ValueError(f"to: {dst} is a source space only")
    k_src, k_dst = components(src), components(dst)
    arr = _as_array(values, src, k_src)
    if len(arr) == 0:  # no colors; [[]] is one color with no components, an error below
        return np.empty((0, k_dst))
    single = arr.ndim == 1
    rows = arr.reshape(1, -1) if single else arr
    if rows.ndim != 2 or rows.shape[1] != k_src:
        got = rows.shape[1] if rows.ndim == 2 else f"shape {list(arr.shape)}"
        raise ValueError(f"values: {_count(src, k_src)}, got {got}")
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    bad = ~np.isfinite(rows)
    if bad.any():
        raise ValueError(f"values[{int(np.argwhere(bad)[0][0])}]: NaN or infinity is not allowed")
    out = np.empty((len(rows), k_dst))
    ffi, lib = _core.ffi, _core.lib
    err = ffi.new("zr_error *")
    _core.check(lib.zr_convert(s, d, ffi.from_buffer("double[]", rows), len(rows),
                               ffi.from_buffer("double[]", out, require_writable=True), err), err)
    return out[0] if single else out
