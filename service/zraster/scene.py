"""The scene model: a scene document read and checked by the core, once.

``load`` takes a dict, JSON text or bytes, a path to a ``.json`` file or a ``Scene`` and
returns a ``Scene`` that the core's reader (``zr_read``) has built, ready to render any
number of times. Every entry point, HTTP, the CLI and Python, goes through that one reader,
so a scene gives the same image and the same error whichever way it comes. Anything that
breaks the scene format raises ``SceneError``, a ``ValueError`` whose message starts with
the JSON path of the culprit, e.g. ``objects[2].mesh.triangles[17]: index 40 out of range
(30 positions)``; the path is also its ``field``.

A dict is written out as JSON text for the reader; its numpy arrays of N x 3 numbers go
with it as buffers that the core reads where they are, so a big mesh costs no copy. orjson
writes it where it can write it as json.dumps would (the same values: plain dicts, lists,
tuples, strings, numbers of 64 bits, numpy's numbers, no NaN), json.dumps otherwise; a
scene the reader rejects is read again from json.dumps's text, so its message is the same.
"""

from __future__ import annotations

import gc
import math
import os
import re
from collections.abc import Mapping  # not typing's: its isinstance costs a detour
from typing import Any

import numpy as np

from . import _core
from ._record import Record

MAX_SIDE = 32768  # ZR_MAX_IMAGE_SIDE
MESH_FILE_TYPES = ("obj", "stl", "ply", "glb")

_FIELD = re.compile(r"^([A-Za-z_][\w.\[\]-]*): ")


class SceneError(ValueError):
    """A scene that breaks the scene format; the message starts with the JSON path of the
    culprit, which is also ``field`` (None for the document as a whole)."""

    @property
    def field(self) -> str | None:
        match = _FIELD.match(str(self))
        return match.group(1) if match and match.group(1) != "scene" else None


class SceneTooLarge(SceneError):
    """A valid scene beyond the caller's limits (the service answers 413)."""


class Limits(Record):
    """What a caller (the service) accepts, checked from what a scene declares before it is
    spent; None means only the core's own bounds. max_samples bounds width * height *
    render.samples, max_triangles every placement of a mesh, max_light_points the point
    lights after expanding area lights, max_lit_samples samples x light points."""

    __slots__ = ("max_side", "max_samples", "max_triangles", "max_light_points", "max_lit_samples")

    def __init__(self, max_side: int | None = None, max_samples: int | None = None,
                 max_triangles: int | None = None, max_light_points: int | None = None,
                 max_lit_samples: int | None = None):
        self._init(locals())


Vec3 = tuple[float, float, float]


class Camera(Record):
    __slots__ = ("projection", "eye", "target", "up", "fov_y_deg", "ortho_height", "near", "far")

    def __init__(self, projection: str = "perspective", eye: Vec3 = (0.0, 0.0, 5.0), target: Vec3 = (0.0, 0.0, 0.0),
                 up: Vec3 = (0.0, 1.0, 0.0), fov_y_deg: float = 45.0, ortho_height: float = 2.0,
                 near: float = 0.1, far: float = 100.0):
        self._init(locals())


class Light(Record):
    __slots__ = ("type", "intensity", "position", "direction", "u", "v", "samples")

    def __init__(self, type: str, intensity: Vec3, position: Vec3 = (0.0, 0.0, 0.0),
                 direction: Vec3 = (0.0, 0.0, 0.0), u: Vec3 = (0.0, 0.0, 0.0), v: Vec3 = (0.0, 0.0, 0.0),
                 samples: tuple[int, int] = (4, 4)):
        self._init(locals())


class Material(Record):
    __slots__ = ("color", "ka", "kd", "ks", "ns")

    def __init__(self, color: Vec3 = (1.0, 1.0, 1.0), ka: float = 0.1, kd: float = 0.7, ks: float = 0.2,
                 ns: float = 32.0):
        self._init(locals())


class Object(Record):
    """A mesh in the world: float64 (N, 3) positions, optional normals, uint32 (M, 3)
    triangles, the row-major 4x4 model matrix and the material. convex: a primitive,
    closed and convex (or one flat square). A sphere primitive is the unit sphere with its
    radius in the matrix (its positions scaled instead where the radius is too extreme for
    that matrix to be inverted). Arrays the caller lent are those very arrays; the others
    are read-only views of the core's memory."""

    __slots__ = ("positions", "triangles", "normals", "matrix", "material", "convex")
    __eq__, __hash__ = object.__eq__, object.__hash__  # holds arrays: equal only to itself

    def __init__(self, positions: np.ndarray, triangles: np.ndarray, normals: np.ndarray | None,
                 matrix: np.ndarray, material: Material, convex: bool = False):
        self._init(locals())


class RenderOptions(Record):
    """How to render; depth is zraster's addition: "plane" or the lecture's "incremental"."""

    __slots__ = ("cull", "shading", "specular", "samples", "encoding", "depth")

    def __init__(self, cull: str = "back", shading: str = "phong", specular: str = "blinn", samples: int = 1,
                 encoding: str = "linear", depth: str = "plane"):
        self._init(locals())


_PROJECTIONS = ("perspective", "orthographic")
_LIGHTS = ("point", "directional", "area")
_CULLS = ("back", "front", "none")
_SHADINGS = ("phong", "gouraud", "flat")
_SPECULARS = ("blinn", "phong")
_ENCODINGS = ("linear", "srgb")
_DEPTHS = ("plane", "incremental")
_READ_COUNTS = ("meshes_read", "files_read", "buffers_borrowed", "values_parsed", "bytes_decoded")


def _vec(values) -> tuple[float, ...]:
    return tuple(values)


class _CoreMemory:
    """An array of a document's own memory, as numpy takes it: the array keeps the document."""

    __slots__ = ("__array_interface__", "document")

    def __init__(self, document, address: int, rows: int, typestr: str):
        self.document = document
        self.__array_interface__ = {"data": (address, True), "shape": (rows, 3), "typestr": typestr, "version": 3}


class Scene:
    """A scene the core has read and checked (``zraster.load``), immutable. Its fields read
    the core's scene: width, height, background, camera, ambient, lights, objects, render."""

    __slots__ = ("_document", "_scene", "_source", "_objects", "__weakref__")
    __eq__, __hash__ = object.__eq__, object.__hash__  # holds arrays: equal only to itself

    def __init__(self, document, source: tuple):
        set_field = object.__setattr__
        set_field(self, "_document", document)
        set_field(self, "_scene", _core.lib.zr_document_scene(document))
        set_field(self, "_source", source)  # (text, lent arrays, mesh files read): what it was read from
        set_field(self, "_objects", None)

    def __setattr__(self, name: str, value) -> None:
        raise AttributeError(f"Scene is immutable: cannot assign to {name}")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"Scene is immutable: cannot delete {name}")

    @property
    def width(self) -> int:
        return self._scene.width

    @property
    def height(self) -> int:
        return self._scene.height

    @property
    def background(self) -> Vec3:
        return _vec(self._scene.background)

    @property
    def ambient(self) -> Vec3:
        return _vec(self._scene.ambient)

    @property
    def camera(self) -> Camera:
        c = self._scene.camera
        return Camera(_PROJECTIONS[c.projection], _vec(c.eye), _vec(c.target), _vec(c.up), c.fov_y_deg,
                      c.ortho_height, c.near_plane, c.far_plane)

    @property
    def lights(self) -> tuple[Light, ...]:
        s = self._scene
        return tuple(Light(_LIGHTS[l.type], _vec(l.intensity), _vec(l.position), _vec(l.direction), _vec(l.u),
                           _vec(l.v), tuple(l.samples)) for l in s.lights[0:s.n_lights])

    @property
    def render(self) -> RenderOptions:
        s = self._scene
        return RenderOptions(_CULLS[s.cull], _SHADINGS[s.shading], _SPECULARS[s.specular], s.samples,
                             _ENCODINGS[s.encoding], _DEPTHS[s.depth_mode])

    @property
    def objects(self) -> tuple[Object, ...]:
        if self._objects is None:
            object.__setattr__(self, "_objects", self._read_objects())
        return self._objects

    @property
    def triangle_count(self) -> int:
        s = self._scene
        return sum(o.n_triangles for o in s.objects[0:s.n_objects])

    @property
    def read_counts(self) -> dict[str, int]:
        """What reading it did (zr_read_stats): meshes read and checked (a mesh of "meshes"
        once, however many objects place it), files read, buffers used where they were
        lent, numbers parsed from JSON lists, bytes decoded from base64."""
        stats = _core.lib.zr_document_stats(self._document)
        return {name: getattr(stats, name) for name in _READ_COUNTS}

    def _read_objects(self) -> tuple[Object, ...]:
        ffi, s = _core.ffi, self._scene
        lent = {array.__array_interface__["data"][0]: array for array in self._source[1]}
        for positions, triangles, normals in self._source[2].values():
            for array in (positions, triangles, normals):
                if array is not None:
                    lent[array.__array_interface__["data"][0]] = array
        views: dict = {}

        def array(pointer, rows: int, typestr: str, dtype) -> np.ndarray | None:
            address = int(ffi.cast("uintptr_t", pointer))
            if address == 0:
                return None
            known = lent.get(address)
            if known is not None and known.dtype == dtype and len(known) == rows:
                return known
            key = (address, rows, typestr)
            if key not in views:
                views[key] = np.asarray(_CoreMemory(self._document, address, rows, typestr))
            return views[key]

        out = []
        for o in s.objects[0:s.n_objects]:
            m = o.material
            out.append(Object(array(o.positions, o.n_positions, "<f8", np.float64),
                              array(o.triangles, o.n_triangles, "<u4", np.uint32),
                              array(o.normals, o.n_positions, "<f8", np.float64),
                              np.array(list(o.matrix)).reshape(4, 4),
                              Material(_vec(m.color), m.ka, m.kd, m.ks, m.ns), bool(o.convex)))
        return tuple(out)

    def __repr__(self) -> str:
        return (f"Scene(width={self.width}, height={self.height}, background={self.background!r}, "
                f"camera={self.camera!r}, ambient={self.ambient!r}, lights={self.lights!r}, "
                f"objects=<{self._scene.n_objects} objects>, render={self.render!r})")

    def __reduce__(self):
        text, lent, mesh_files = self._source
        return _read_again, (bytes(text), lent, mesh_files)

    def __copy__(self) -> Scene:
        return self

    def __deepcopy__(self, memo) -> Scene:
        return self


def _read_again(text, lent: list, mesh_files: dict) -> Scene:
    return _read(bytes(text), lent, None, {name: _Geometry(arrays) for name, arrays in mesh_files.items()}, None)


class _Geometry(tuple):
    """A mesh file already read: (positions, triangles, normals), as a files= value."""


# ---- writing a dict out for the reader -------------------------------------------------

# numpy dtypes the core reads where they are (zr_dtype names), in native byte order
_LENT_DTYPES = {np.dtype(name): name for name in ("float32", "float64", "uint32", "int32", "uint64", "int64")}


class _Writer:
    """A document's JSON text, its N x 3 numpy arrays lent as buffers."""

    def __init__(self):
        self.lent: list[np.ndarray] = []

    def default(self, value):
        if isinstance(value, np.ndarray):
            return self.array(value)
        if isinstance(value, np.generic):
            return value.item()
        if isinstance(value, Mapping):
            return dict(value)
        raise TypeError(f"{type(value).__name__} is not a JSON value")

    def numpy(self, value):
        """orjson's default: numpy's numbers and arrays of numbers as default writes them,
        nothing else (json.dumps writes the rest: an array of objects or dates could hold
        what orjson writes and json cannot)."""
        if type(value) is np.float64:  # the commonest: a float subclass, which orjson leaves to default
            return float(value)
        if type(value) is np.ndarray and value.dtype.kind in "biuf":
            return self.array(value)
        if type(value) in _NUMPY_NUMBERS:
            return value.item()
        raise TypeError(f"{type(value).__name__} is left to json.dumps")

    def array(self, a: np.ndarray):
        if a.ndim != 2 or a.shape[1] != 3 or a.dtype.kind not in "fiu":
            return a.tolist()  # the reader says what is wrong with it, element by element
        if a.dtype not in _LENT_DTYPES:  # float16, int8, big-endian, ...: the values, in a type the core reads
            a = a.astype(np.float64 if a.dtype.kind == "f" else np.int64)
        a = np.ascontiguousarray(a)
        self.lent.append(a)
        return {"dtype": _LENT_DTYPES[a.dtype], "shape": [len(a), 3], "buffer": len(self.lent) - 1}


def _marked(value, marks: dict):
    """A copy of a document in which what json cannot write (NaN, infinities, integers of
    over 4300 digits) is a marker string, and marks maps each marker to the JSON text
    that stands for it, so the reader says what and where."""
    if isinstance(value, float) and not math.isfinite(value):
        return _mark("1e999" if value > 0 or math.isnan(value) else "-1e999", marks)
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 14000:
        return _mark(_decimal(value), marks)
    if isinstance(value, Mapping):
        return {k: _marked(v, marks) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_marked(v, marks) for v in value]
    return value


def _mark(literal: str, marks: dict) -> str:
    marker = f"\u0000zraster-{os.urandom(8).hex()}"
    marks[marker] = literal
    return marker


def _decimal(n: int) -> str:
    """str(n) past Python's limit on the digits of an int, 4000 digits at a time."""
    chunks, magnitude = [], abs(n)
    while magnitude >= 10**4000:
        magnitude, low = divmod(magnitude, 10**4000)
        chunks.append(f"{low:04000d}")
    return ("-" if n < 0 else "") + str(magnitude) + "".join(reversed(chunks))


# What orjson writes as json.dumps does: not an Enum, UUID or orjson.Fragment (which orjson
# writes and json cannot), nor a subclass (json.dumps calls a dict subclass's items()).
_NUMPY_NUMBERS = frozenset(np.dtype(code).type for code in "?bhilqpBHILQPefd")
_PLAIN_TYPES = frozenset({dict, list, tuple, str, int, float, bool, type(None), np.ndarray}) | _NUMPY_NUMBERS
_CONTAINERS = frozenset({dict, list, tuple})


def _fast_json(doc) -> tuple[bytes, list[np.ndarray]] | None:
    """The document's text and lent arrays written by orjson, or None where orjson cannot
    write it exactly as json.dumps would (then json.dumps writes it)."""
    import orjson  # here: a scene given as text never needs it

    writer = _Writer()
    try:  # subclasses, dataclasses and datetimes go to default, which refuses them
        text = orjson.dumps(doc, default=writer.numpy, option=orjson.OPT_PASSTHROUGH_SUBCLASS
                            | orjson.OPT_PASSTHROUGH_DATACLASS | orjson.OPT_PASSTHROUGH_DATETIME)
    except TypeError:  # orjson.JSONEncodeError: over 64 bits, a key not a str, a cycle, 255 levels, ...
        return None
    # orjson writes NaN and infinities as null: the nulls must be the document's own None
    nulls = text.count(b"null")
    if not _plain(doc) or (nulls and nulls != _nones(doc)):
        return None
    return text, writer.lent


def _levels(doc):
    """The document a level of its tree at a time: gc.get_referents visits a level in C (a
    dict's values, and its keys if one is not a str). No cycle: orjson has written it."""
    level = [doc]
    while level:
        yield level
        level = gc.get_referents(*level)


def _plain(doc) -> bool:
    for level in _levels(doc):
        kinds = set(map(type, level))
        if not kinds <= _PLAIN_TYPES:
            return False
        if kinds.isdisjoint(_CONTAINERS):  # leaves only: no level below
            return True
    return True


def _nones(doc) -> int:
    return sum(list(map(type, level)).count(type(None)) for level in _levels(doc))


def _as_json(doc) -> tuple[bytes, list[np.ndarray]]:
    """The document's text and lent arrays written by json.dumps, which says what it cannot
    write, or marks it for the reader to say where."""
    import json  # here: a scene given as text never needs it

    writer = _Writer()
    try:
        try:
            text = json.dumps(doc, default=writer.default, allow_nan=False, separators=(",", ":"))
        except ValueError as e:
            if "circular" in str(e).lower():
                raise SceneError("scene: a list or object contains itself") from None
            marks: dict = {}
            writer = _Writer()
            text = json.dumps(_marked(doc, marks), default=writer.default, separators=(",", ":"))
            for marker, literal in marks.items():
                text = text.replace(json.dumps(marker), literal)
    except TypeError as e:
        raise SceneError(f"scene: cannot be written as JSON: {e}") from None
    except RecursionError:
        raise SceneError("scene: JSON nested too deeply") from None
    return text.encode("utf-8", "surrogatepass"), writer.lent


# ---- reading ------------------------------------------------------------------------------

def load(doc: Any, limits: Limits | None = None, files: Mapping[str, Any] | None = None, *,
         cancel=None) -> Scene:
    """Read a scene document once, with the core's reader, ready to render.

    doc: a dict (its numpy arrays of N x 3 numbers are read where they are: leave them
    unchanged while the scene is in use), JSON text as str or bytes, a path to a .json file,
    or a Scene (returned as it is). A mesh may be {"file": NAME}: files maps NAME to the
    file's bytes or path; for a scene read from a path, NAME is relative to its folder.
    limits: a Limits the scene must keep to (SceneTooLarge otherwise). cancel: a
    zraster.Cancel; once it is set, reading stops with RenderCancelled.
    """
    if isinstance(doc, Scene):
        return doc
    lent: list = []
    if isinstance(doc, (bytes, bytearray, memoryview)):
        text = doc
    elif isinstance(doc, str) and doc.lstrip().startswith("{"):
        text = doc.encode("utf-8", "surrogatepass")
    elif isinstance(doc, (str, os.PathLike)):
        path = os.fspath(doc)
        try:
            with open(path, "rb") as f:
                text = f.read()
        except OSError as e:
            raise SceneError(f"scene: cannot read {path}: {e.strerror}") from None
        if files is None:
            files = _Folder(os.path.dirname(path))
    else:
        fast = _fast_json(doc)
        if fast is not None:
            try:
                return _read(*fast, limits, files, cancel)
            except SceneError:
                pass  # read again from json.dumps's text: the message quotes what that text says
        text, lent = _as_json(doc)
    return _read(text, lent, limits, files, cancel)


def _read(text, lent: list, limits: Limits | None, files: Mapping | None, cancel) -> Scene:
    ffi, lib = _core.ffi, _core.lib
    source = ffi.from_buffer(text)
    buffers = ffi.new("zr_buffer[]", max(1, len(lent)))
    for b, array in zip(buffers, lent):
        b.data, b.size = ffi.from_buffer(array), array.nbytes
    mesh_files: dict = {}
    failure: list = []
    read_file = ffi.callback("zr_file_fn", _file_reader(files, mesh_files, cancel), onerror=_callback_error(failure))
    inp = ffi.new("zr_read_input *")
    inp.text, inp.length = source, len(source)  # no room past its end: the core reads a copy
    inp.buffers, inp.n_buffers = buffers, len(lent)
    inp.read_file = read_file
    if limits is not None:
        for name in Limits.__slots__:
            setattr(inp.limits, name, getattr(limits, name) or 0)
    inp.cancel = ffi.NULL if cancel is None else cancel._flag
    out, err = ffi.new("zr_document **"), ffi.new("zr_error *")
    with _core.workspace() as inp.workspace:
        status = lib.zr_read(inp, out, err)
    if failure:
        raise failure[0]
    if status != lib.ZR_OK:
        message = ffi.string(err.message).decode("utf-8", "replace")
        if status == lib.ZR_TOO_LARGE:
            raise SceneTooLarge(message)
        if status == lib.ZR_INVALID:
            raise SceneError(message)
        if status == lib.ZR_CANCELLED:
            raise _core.RenderCancelled("reading the scene was stopped: its Cancel was set")
        _core.check(status, err)
    document = ffi.gc(out[0], lib.zr_document_free)
    return Scene(document, (text, lent, mesh_files))


def _callback_error(failure: list):
    def refuse(exception, value, traceback) -> int:  # an exception cffi caught in the file reader
        failure.append(value)
        return _core.lib.ZR_INVALID
    return refuse


def _file_reader(files: Mapping | None, read: dict, cancel):
    """zr_file_fn: a mesh file's geometry (_mesh_file); read keeps its arrays, which the
    document borrows."""
    ffi, lib = _core.ffi, _core.lib

    def read_file(user, name, max_triangles, mesh, err) -> int:
        key = ffi.string(name).decode("utf-8", "surrogateescape")
        try:
            geometry = _mesh_file(key, files, None if max_triangles == 2**64 - 1 else max_triangles, cancel)
        except _core.RenderCancelled:
            return _answer(err, lib.ZR_CANCELLED, "cancelled")
        except SceneTooLarge as e:
            return _answer(err, lib.ZR_TOO_LARGE, str(e))
        except SceneError as e:
            return _answer(err, lib.ZR_INVALID, str(e))
        read[key] = geometry
        positions, triangles, normals = geometry
        mesh.positions, mesh.triangles = ffi.from_buffer(positions), ffi.from_buffer(triangles)
        mesh.normals = ffi.NULL if normals is None else ffi.from_buffer(normals)
        mesh.n_positions, mesh.n_triangles = len(positions), len(triangles)
        mesh.vector_dtype = list(_LENT_DTYPES).index(positions.dtype)
        mesh.index_dtype = list(_LENT_DTYPES).index(triangles.dtype)
        return lib.ZR_OK

    return read_file


def _answer(err, status: int, message: str) -> int:
    encoded = message.encode("utf-8")[:_core.ffi.sizeof(err.message) - 1]
    _core.ffi.memmove(err.message, encoded + b"\0", len(encoded) + 1)
    return status


def _mesh_file(name: str, files: Mapping | None, max_triangles: int | None, cancel) -> _Geometry:
    """A mesh file's geometry from the files given (its bytes or a path each), read by
    mesh_files (geometry only, its declared sizes checked first)."""
    try:
        if files is None:
            raise KeyError(name)
        data = files[name]
    except KeyError as e:
        reason = e.args[0] if e.args and e.args[0] != name else f"pass it as files={{{name!r}: its bytes or path}}"
        raise SceneError(f"no mesh file {name!r} was given ({reason})") from None
    if isinstance(data, _Geometry):
        return data
    if isinstance(data, (str, os.PathLike)):
        try:
            with open(data, "rb") as f:
                data = f.read()
        except OSError as e:
            raise SceneError(f"cannot read {os.fspath(data)}: {e.strerror}") from None
    from .mesh_files import MeshFileError, MeshFileTooLarge, read_mesh_file  # here: most scenes name no file

    try:
        positions, triangles, normals = read_mesh_file(name, data, max_triangles=max_triangles, cancel=cancel)
    except MeshFileTooLarge as e:
        raise SceneTooLarge(str(e)) from None
    except MeshFileError as e:
        raise SceneError(str(e)) from None
    return _Geometry((np.ascontiguousarray(positions, dtype=np.float64), np.ascontiguousarray(triangles, dtype=np.int64),
                      normals))


class _Folder(Mapping):
    """Mesh files beside a scene file (the CLI's and Python's case, never the service's)."""

    def __init__(self, root: str):
        self.root = root

    def __getitem__(self, name: str) -> bytes:
        try:
            with open(os.path.join(self.root, name), "rb") as f:
                return f.read()
        except OSError as e:
            raise KeyError(f"{os.path.join(self.root, name)}: {e.strerror}") from None

    def __iter__(self):
        return iter(())

    def __len__(self) -> int:
        return 0


def primitive_mesh(code: int, params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A primitive's (positions, triangles, normals) as the core builds them (zr_primitive_mesh)."""
    ffi, lib = _core.ffi, _core.lib
    p = ffi.new("double[3]", list(params) + [0.0] * (3 - len(params)))
    n_pos, n_tri = ffi.new("uint64_t *"), ffi.new("uint64_t *")
    err = ffi.new("zr_error *")
    _core.check(lib.zr_primitive_mesh(code, p, ffi.NULL, ffi.NULL, ffi.NULL, n_pos, n_tri, err), err)
    positions = np.empty((n_pos[0], 3))
    normals = np.empty((n_pos[0], 3))
    triangles = np.empty((n_tri[0], 3), dtype=np.uint32)
    _core.check(lib.zr_primitive_mesh(
        code, p, ffi.from_buffer("double[]", positions, require_writable=True),
        ffi.from_buffer("double[]", normals, require_writable=True),
        ffi.from_buffer("uint32_t[]", triangles, require_writable=True), n_pos, n_tri, err), err)
    return positions, triangles, normals
