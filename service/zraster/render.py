"""Rendering: a Scene the core has read, rendered into numpy arrays or an encoded image."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from . import _core
from ._record import Record
from .image import PNG_COMPRESSION, ImageWriter
from .scene import Scene, SceneError, load

SIMD = {"auto": 0, "baseline": 1, "avx2": 2, "avx512": 3}
_SIMD_NAME = {v: k for k, v in SIMD.items()}


class Stats(Record):
    """What one render did, stage by stage (see zr_stats in zraster.h): integer counts and
    bytes, simd (the instruction set of the vertex transform and the lighting: "baseline",
    "avx2" or "avx512") and the seconds_ of each stage."""

    __slots__ = ("triangles_in", "objects_outside", "triangles_outside", "triangles_culled", "triangles_edge_on",
                 "triangles_clipped", "triangles_rasterized", "fragments_tested", "fragments_passed",
                 "samples_shaded", "lights_expanded", "lighting_evaluations", "specular_evaluations",
                 "bands_cleared", "depth_buffer", "sample_buffer", "simd", "memory_geometry", "memory_bands",
                 "seconds_setup", "seconds_cull_clip", "seconds_raster", "seconds_shade", "seconds_resolve",
                 "seconds_on_rows")

    def __init__(self, **fields: int | float | str):
        if fields.keys() != set(self.__slots__):
            raise TypeError(f"Stats: expected exactly the fields {', '.join(self.__slots__)}")
        self._init(fields)


class Cancel:
    """Set it from any thread to stop a render, or the reading of a scene (load), that was
    given it: it raises RenderCancelled within one band of rows, a few thousand triangles
    or a thousand objects."""

    def __init__(self):
        self._flag = _core.ffi.new("int32_t *")

    def set(self) -> None:
        self._flag[0] = 1

    @property
    def is_set(self) -> bool:
        return bool(self._flag[0])


class RenderResult(Record):
    """image: (H, W, 3) uint8, row 0 at the top; linear: (H, W, 3) float32 mean sample
    intensity, unclamped; depth: (H, W) float64 eye-space depth of the nearest surface, inf
    where there is none; each None unless asked for."""

    __slots__ = ("image", "linear", "depth", "stats")
    __eq__, __hash__ = object.__eq__, object.__hash__  # holds arrays: equal only to itself

    def __init__(self, image: np.ndarray, linear: np.ndarray | None, depth: np.ndarray | None, stats: Stats):
        self._init(locals())


def _pack(scene: Scene, threads: int, cancel: Cancel | None, debug_faces: bool = False, simd: str = "auto"):
    """The zr_scene of a read Scene, with this render's own settings."""
    s = _core.ffi.new("zr_scene *", scene._scene[0])
    s.threads = threads
    s.cancel = _core.ffi.NULL if cancel is None else cancel._flag
    s.debug_faces = int(debug_faces)
    s.simd = SIMD[simd]
    return s


def render_result(scene, *, linear: bool = False, depth: bool = False, threads: int = 0,
                  cancel: Cancel | None = None, debug_faces: bool = False, simd: str = "auto",
                  on_rows: Callable[[np.ndarray], None] | None = None) -> RenderResult:
    """Render and return the image, optionally the linear float image and the depth, and the stats.

    threads: the core's workers for this render, 0 for one per core; the image does not
    depend on it. debug_faces: draw every face, green where the cull mode keeps it, red
    where it would be culled. simd: the instruction set of the vertex transform and the
    lighting, "auto" for the widest this CPU has, or "baseline", "avx2", "avx512"; every one
    gives the same bits. The GIL is released while the core runs, so Python threads render
    in parallel too.

    on_rows: called with each run of rows of the image that became final (a view of the
    uint8 image, top to bottom, every row once, one call at a time) on one of the core's
    threads while the others render on, e.g. to encode them meanwhile. An exception from
    it stops the render and is raised.
    """
    if isinstance(threads, bool) or not isinstance(threads, int) or not 0 <= threads <= 256:
        raise ValueError(f"threads: expected an integer 0 .. 256, got {threads!r}")
    if not isinstance(simd, str) or simd not in SIMD:
        raise ValueError(f"simd: expected one of {', '.join(SIMD)}, got {simd!r}")
    if on_rows is not None and not callable(on_rows):
        raise ValueError(f"on_rows: expected a callable or None, got {on_rows!r}")
    scene = load(scene, cancel=cancel)
    ffi, lib = _core.ffi, _core.lib
    keep: list = [scene]  # the scene's document holds the arrays the core reads
    packed = _pack(scene, threads, cancel, debug_faces, simd)
    image = np.empty((scene.height, scene.width, 3), dtype=np.uint8)
    hdr = np.empty((scene.height, scene.width, 3), dtype=np.float32) if linear else None
    z = np.empty((scene.height, scene.width)) if depth else None
    views = (ffi.from_buffer("uint8_t[]", image, require_writable=True),
             ffi.NULL if hdr is None else ffi.from_buffer("float[]", hdr, require_writable=True),
             ffi.NULL if z is None else ffi.from_buffer("double[]", z, require_writable=True))
    keep.extend(views)
    target = ffi.new("zr_target *")
    target.rgb8, target.linear, target.depth = views
    stats = ffi.new("zr_stats *")
    err = ffi.new("zr_error *")
    failed: list = []
    if on_rows is not None:
        def give_rows(user, begin: int, end: int) -> int:
            on_rows(image[begin:end])
            return 0

        def refuse(exception, value, traceback) -> int:  # cffi's onerror: an exception in give_rows
            failed.append(value)
            return 1  # the core stops the render

        target.on_rows = callback = ffi.callback("zr_rows_fn", give_rows, onerror=refuse)
        keep.append(callback)
    with _core.workspace() as packed.workspace:
        status = lib.zr_render(packed, target, stats, err)
    if failed:
        raise failed[0]
    try:
        _core.check(status, err)
    except ValueError as e:  # a rule only the core can check, e.g. numerically parallel up
        raise SceneError(str(e)) from None
    counts = {name: getattr(stats, name) for name in Stats.__slots__ if name != "simd"}
    return RenderResult(image, hdr, z, Stats(**counts, simd=_SIMD_NAME[stats.simd]))


def render_encoded(scene, fmt: str = "png", *, compression: int = PNG_COMPRESSION,
                   threads: int = 0) -> tuple[bytes, RenderResult]:
    """The scene rendered to an 8-bit PNG or TIFF file's bytes, and the result. Rows are
    encoded by OpenImageIO as they become final, while the core renders the rest."""
    scene = load(scene)
    with ImageWriter(fmt, scene.width, scene.height, compression=compression) as out:
        result = render_result(scene, threads=threads, on_rows=out.write)
        return out.finish(), result


def render(scene, *, threads: int = 0, cancel: Cancel | None = None) -> np.ndarray:
    """The scene as an (H, W, 3) uint8 RGB array, row 0 at the top."""
    return render_result(scene, threads=threads, cancel=cancel).image
