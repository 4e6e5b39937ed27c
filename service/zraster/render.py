"""Rendering: a validated Scene packed into the core's structs, zero copy for arrays."""

from __future__ import annotations

import atexit
from _thread import allocate_lock  # threading.Lock itself: importing threading costs 0.6 ms
from collections.abc import Callable

import numpy as np

from . import _core
from ._record import Record
from .image import PNG_COMPRESSION, ImageWriter
from .scene import Scene, SceneError, load

_PROJECTION = {"perspective": 0, "orthographic": 1}
_LIGHT = {"point": 0, "directional": 1, "area": 2}
_CULL = {"back": 0, "front": 1, "none": 2}
_SHADING = {"phong": 0, "gouraud": 1, "flat": 2}
_SPECULAR = {"blinn": 0, "phong": 1}
_ENCODING = {"linear": 0, "srgb": 1}
_DEPTH = {"plane": 0, "incremental": 1}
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


# Workspaces keep a render's big arrays for the next render (zr_workspace_new), so warm
# renders skip the kernel's zeroing of fresh pages. A render takes an idle one or makes
# one, and gives it back; at most _IDLE wait, each keeping at most _KEPT_BYTES.
_IDLE = 2
_KEPT_BYTES = 256 << 20
_idle: list = []
_idle_lock = allocate_lock()


def _take_workspace():
    with _idle_lock:
        if _idle:
            return _idle.pop()
    ffi, lib = _core.ffi, _core.lib
    out, err = ffi.new("zr_workspace **"), ffi.new("zr_error *")
    _core.check(lib.zr_workspace_new(_KEPT_BYTES, out, err), err)
    return ffi.gc(out[0], lib.zr_workspace_free)


def _give_back(workspace) -> None:
    with _idle_lock:
        if len(_idle) < _IDLE:
            _idle.append(workspace)


# Freed while the core is still loaded: at interpreter exit modules are torn down in no
# set order, and a workspace freed after the library is unloaded would call into nothing.
atexit.register(_idle.clear)


# zr_object as a numpy record: a scene's 30k objects are filled in ~30 ms, against ~75 a struct at a time.
_OBJECT_RECORD = _core.record("zr_object", (
    ("positions", np.uintp, ("positions",)), ("normals", np.uintp, ("normals",)), ("triangles", np.uintp, ("triangles",)),
    ("n_positions", np.uint64, ("n_positions",)), ("n_triangles", np.uint64, ("n_triangles",)),
    ("matrix", (np.float64, (4, 4)), ("matrix",)), ("color", (np.float64, (3,)), ("material", "color")),
    ("ka", np.float64, ("material", "ka")), ("kd", np.float64, ("material", "kd")), ("ks", np.float64, ("material", "ks")),
    ("ns", np.float64, ("material", "ns")), ("convex", np.int32, ("convex",))))


def _fill_objects(objects, scene_objects: tuple, keep: list) -> None:
    """Fill the zr_object array from the Scene's objects; keep gets one view of each array
    (shared by every object that holds it), which the pointers are borrowed from."""
    if not scene_objects:
        return
    ffi = _core.ffi
    addresses: dict = {}

    def address(ctype: str, array: np.ndarray) -> int:
        a = addresses.get(id(array))
        if a is None:
            view = ffi.from_buffer(ctype, array)
            keep.append(view)
            a = addresses[id(array)] = int(ffi.cast("uintptr_t", view))
        return a

    table = np.frombuffer(ffi.buffer(objects), dtype=_OBJECT_RECORD)[:len(scene_objects)]
    table["positions"] = [address("double[]", o.positions) for o in scene_objects]
    table["triangles"] = [address("uint32_t[]", o.triangles) for o in scene_objects]
    table["normals"] = [0 if o.normals is None else address("double[]", o.normals) for o in scene_objects]
    table["n_positions"] = [len(o.positions) for o in scene_objects]
    table["n_triangles"] = [len(o.triangles) for o in scene_objects]
    table["matrix"] = [o.matrix for o in scene_objects]
    materials = [o.material for o in scene_objects]
    table["color"] = [m.color for m in materials]
    for name in ("ka", "kd", "ks", "ns"):
        table[name] = [getattr(m, name) for m in materials]
    table["convex"] = [o.convex for o in scene_objects]


def _pack(scene: Scene, keep: list, threads: int, cancel: Cancel | None, debug_faces: bool = False,
          simd: str = "auto"):
    """The zr_scene for a Scene; keep holds every buffer the structs point into."""
    ffi = _core.ffi
    s = ffi.new("zr_scene *")
    keep.append(s)
    s.width, s.height = scene.width, scene.height
    s.background = list(scene.background)
    s.ambient = list(scene.ambient)
    c = scene.camera
    s.camera.projection = _PROJECTION[c.projection]
    s.camera.eye, s.camera.target, s.camera.up = list(c.eye), list(c.target), list(c.up)
    s.camera.fov_y_deg, s.camera.ortho_height = c.fov_y_deg, c.ortho_height
    s.camera.near_plane, s.camera.far_plane = c.near, c.far

    lights = ffi.new("zr_light[]", max(1, len(scene.lights)))
    keep.append(lights)
    for dst, l in zip(lights, scene.lights):
        dst.type = _LIGHT[l.type]
        dst.samples = list(l.samples)
        dst.position, dst.direction = list(l.position), list(l.direction)
        dst.u, dst.v, dst.intensity = list(l.u), list(l.v), list(l.intensity)
    s.lights, s.n_lights = lights, len(scene.lights)

    objects = ffi.new("zr_object[]", max(1, len(scene.objects)))
    keep.append(objects)
    _fill_objects(objects, scene.objects, keep)
    s.objects, s.n_objects = objects, len(scene.objects)

    r = scene.render
    s.cull, s.shading, s.specular = _CULL[r.cull], _SHADING[r.shading], _SPECULAR[r.specular]
    s.samples, s.encoding, s.depth_mode = r.samples, _ENCODING[r.encoding], _DEPTH[r.depth]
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
    keep: list = []
    packed = _pack(scene, keep, threads, cancel, debug_faces, simd)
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
    packed.workspace = workspace = _take_workspace()
    try:
        status = lib.zr_render(packed, target, stats, err)
    finally:
        _give_back(workspace)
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
