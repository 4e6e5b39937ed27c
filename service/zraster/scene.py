"""The scene model: the one place where a scene document is checked and converted.

``load`` takes a dict, JSON text or bytes, a path to a ``.json`` file or a ``Scene``
and returns a ``Scene`` whose arrays are ready for the core, so a scene rendered many
times is parsed once. Anything that breaks the scene format raises ``SceneError``, a
``ValueError`` whose message starts with the JSON path of the culprit, e.g.
``objects[2].mesh.triangles[17]: index 40 out of range (30 positions)``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping  # not typing's: its isinstance costs a detour
from typing import Any

import numpy as np

from . import _core
from ._kept import KeptMappings
from ._record import Record

MAX_SIDE = 32768  # ZR_MAX_IMAGE_SIDE


class SceneError(ValueError):
    """A scene that breaks the scene format; the message names the JSON path."""


class SceneTooLarge(SceneError):
    """A valid scene beyond the caller's limits (the service answers 413)."""


class Limits(Record):
    """What a caller (the service) accepts; None means only the core's own bounds.
    max_samples bounds width * height * render.samples; max_light_points the point lights
    after expanding area lights; max_lit_samples width * height * samples * light points."""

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


_DEFAULT_MATERIAL = Material()


class Object(Record):
    """A mesh in the world: float64 (N, 3) positions, optional normals, uint32 (M, 3)
    triangles, the row-major 4x4 model matrix and the material. convex: a primitive,
    closed and convex (or one flat square). A sphere primitive is the unit sphere with its
    radius in the matrix (its positions scaled instead where the radius is too extreme for
    that matrix to be inverted)."""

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


class Scene(Record):
    __slots__ = ("width", "height", "background", "camera", "ambient", "lights", "objects", "render")
    __eq__, __hash__ = object.__eq__, object.__hash__  # holds arrays: equal only to itself

    def __init__(self, width: int = 512, height: int = 512, background: Vec3 = (0.0, 0.0, 0.0),
                 camera: Camera = Camera(), ambient: Vec3 = (0.0, 0.0, 0.0), lights: tuple[Light, ...] = (),
                 objects: tuple[Object, ...] = (), render: RenderOptions = RenderOptions()):
        self._init(locals())  # the default camera and options are shared: they are immutable

    @property
    def triangle_count(self) -> int:
        return sum(len(o.triangles) for o in self.objects)


# ---- reading the document ------------------------------------------------------

def _all_finite(arr: np.ndarray) -> bool:
    """A finite sum proves every value finite without a temporary array (a fresh process's
    1M-triangle load: ~2.3 -> ~0.5 ms); only a sum that overflowed needs each value tested."""
    with np.errstate(over="ignore", invalid="ignore"):
        total = np.add.reduce(arr, axis=None)
    return bool(np.isfinite(total)) or bool(np.isfinite(arr).all())


def _core_b64decode(data) -> np.ndarray | None:
    """Canonical base64 decoded by the core at memory speed; None for any other text."""
    ffi, lib = _core.ffi, _core.lib
    out = np.empty(len(data) // 4 * 3, dtype=np.uint8)  # not zeroed: every byte kept is written
    written, err = ffi.new("uint64_t *"), ffi.new("zr_error *")
    if lib.zr_base64_decode(ffi.from_buffer(data), len(data), ffi.from_buffer(out, require_writable=True), len(out),
                            written, err) != lib.ZR_OK:
        return None
    return out[:written[0]]


def _strict_b64decode(text: str | Base64Text) -> bytes | np.ndarray:
    """base64.b64decode(validate=True): canonical base64 is decoded by the core at memory
    speed; any other text by Python itself, whose verdict it is."""
    if isinstance(text, Base64Text):
        return text.decoded
    data = text.encode("ascii")  # UnicodeEncodeError is a ValueError
    out = _core_b64decode(data)
    if out is not None:
        return out
    import base64  # only for text the core refuses

    return base64.b64decode(data, validate=True)


def _reject_constant(name: str):
    raise SceneError(f"scene: {name} is not a number in JSON")


def _unique_keys(pairs):
    out = {}
    for key, value in pairs:
        if key in out:
            raise SceneError(f"scene: duplicate key {key!r}")
        out[key] = value
    return out


def parse_json(text: str | bytes | memoryview) -> Any:
    """JSON as the scene format reads it: no NaN or Infinity, no duplicate keys."""
    import json  # here, not at import: a scene given as a dict never needs it (~2 ms of a cold start)

    if isinstance(text, memoryview):  # json reads no buffer but bytes and bytearray
        text = bytes(text)
    try:
        return json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as e:
        raise SceneError(f"scene: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    except UnicodeDecodeError as e:
        raise SceneError(f"scene: not UTF-8 ({e.reason} at byte {e.start})") from None
    except RecursionError:
        raise SceneError("scene: JSON nested too deeply") from None


# A scene's big arrays go straight from its text into numpy (zr_json_find_rows), and
# json parses only the rest: 16 MB of JSON lists parse ~15x faster. Below this size
# plain json is as quick.
FAST_JSON_BYTES = 1 << 16
# A smaller text's list of primitives is read by the core from this many on: 32 objects load
# in ~0.9 ms against ~1.0 through json, the 400k scene's 200 spheres in ~1.8 against ~4.9.
MIN_LISTED_PRIMITIVES = 32
_MIN_ROWS = 64


# A mapping of value slots is kept for later texts: a fresh one has the kernel fault in and
# zero again every page the values fill, ~8.8k for a 1M-triangle text of JSON lists, whose
# load took ~120 ms instead of ~98 with one kept (medians of 9, alternating, a busy host).
# Ten huge-page faults, as np.empty's memory had, made a 33 MB lists body's POST /render
# take 183 ms instead of 150 (four alternating pairs of servers, medians of 9 requests).
_VALUE_SLOTS = KeptMappings(2, 1 << 30, "the values of the scene's JSON arrays")  # texts up to 256 MiB


def _value_slots(count: int) -> np.ndarray:
    """count uint64 slots, of which only what the values fill is touched (~1/7 for JSON lists)."""
    return _VALUE_SLOTS.lend(count, np.uint64)


def _number_rows(text: bytes) -> list[tuple[int, int, np.ndarray]]:
    """(begin, end, array) of every [[n, n, n], ...] array of at least _MIN_ROWS rows."""
    ffi, lib = _core.ffi, _core.lib
    values = _value_slots(len(text) // 2 + 1)  # an array's values start at slot begin / 2 or before
    capacity = len(text) // (8 * _MIN_ROWS) + 1
    found = ffi.new("zr_json_rows[]", capacity)
    count, err = ffi.new("uint64_t *"), ffi.new("zr_error *")
    status = lib.zr_json_find_rows(ffi.from_buffer(text), len(text), _MIN_ROWS, found, capacity, count,
                                   ffi.from_buffer(values, require_writable=True), len(values), 0, err)
    _core.check(status, err)
    rows, blocks = [], {}
    for a in found[0:count[0]]:
        key = (a.first, a.rows, a.integers)
        block = blocks.get(key)
        if block is None:
            block = values[a.first:a.first + 3 * a.rows].view(np.int64 if a.integers else np.float64).reshape(a.rows, 3)
            blocks[key] = block
        else:  # an array repeated in the text: one array for all, read-only as a primitive's mesh
            block.flags.writeable = False
        rows.append((a.begin, a.end, block))
    return rows


class Base64Text:
    """A big base64 string of a scene's text, as the fast path hands it on: its text and
    the bytes the core decoded from it (a numpy array stands for a list of rows likewise)."""

    __slots__ = ("text", "decoded")

    def __init__(self, text: memoryview, decoded: np.ndarray):
        self.text, self.decoded = text, decoded

    def __str__(self) -> str:
        return str(self.text, "ascii")


_MIN_BASE64 = 256


def _base64_strings(text: bytes) -> list[tuple[int, int, Base64Text]]:
    """(begin, end, string) of the value of every "base64" key that is canonical base64
    of at least _MIN_BASE64 characters with no escape in it, decoded by the core at once."""
    ffi, lib = _core.ffi, _core.lib
    found, count = _base64_spans(text)
    if not count:
        return []
    spans = np.frombuffer(ffi.buffer(found, count * ffi.sizeof("zr_json_span")), dtype=np.uint64).reshape(count, 2)
    err = ffi.new("zr_error *")
    first = np.empty(count, dtype=np.uint64)  # a string repeated (a mesh's, for each instance) is decoded once
    _core.check(lib.zr_json_first_alike(ffi.from_buffer(text), len(text), found, count,
                                        ffi.from_buffer("uint64_t[]", first, require_writable=True), err), err)
    distinct = np.flatnonzero(first == np.arange(count, dtype=np.uint64))
    unique = np.ascontiguousarray(spans[distinct])
    sizes = (unique[:, 1] - unique[:, 0] - 2) // 4 * 3
    slots = (sizes + 63) // 64 * 64  # each array 64-byte aligned
    offsets = np.zeros(len(unique), dtype=np.uint64)
    np.cumsum(slots[:-1], out=offsets[1:])
    out = np.empty(int(slots.sum()), dtype=np.uint8)
    written = np.empty(len(unique), dtype=np.uint64)
    _core.check(lib.zr_base64_decode_spans(ffi.from_buffer(text), len(text), ffi.from_buffer("zr_json_span[]", unique),
                                           len(unique), ffi.from_buffer(out, require_writable=True), len(out),
                                           ffi.from_buffer("uint64_t[]", offsets),
                                           ffi.from_buffer("uint64_t[]", written, require_writable=True),
                                           0, err), err)
    refused = np.iinfo(np.uint64).max
    decoded = {}
    for i, at, size in zip(distinct.tolist(), offsets.tolist(), written.tolist()):
        if size != refused:
            decoded[i] = out[at:at + size]
    view, strings = memoryview(text), []
    for k, (begin, end, i) in enumerate(zip(spans[:, 0].tolist(), spans[:, 1].tolist(), first.tolist())):
        if i in decoded:
            if i != k:  # one string's bytes for all its repeats: read-only, as a primitive's mesh
                decoded[i].flags.writeable = False
            strings.append((begin, end, Base64Text(view[begin + 1:end - 1], decoded[i])))
    return strings


def _base64_spans(text: bytes):
    """The spans (zr_json_span[]) of each long escape-free string that is a "base64" key's
    value, and their count."""
    ffi, lib = _core.ffi, _core.lib
    capacity = len(text) // _MIN_BASE64 + 1
    found = ffi.new("zr_json_span[]", capacity)
    count, err = ffi.new("uint64_t *"), ffi.new("zr_error *")
    _core.check(lib.zr_json_find_base64(ffi.from_buffer(text), len(text), _MIN_BASE64, found, capacity, count, err), err)
    return found, count[0]


class PrimitiveList:
    """A scene's "objects" list as the core read it, every object a primitive: one
    zr_json_primitive record each, and the list's text, for the reader's own path."""

    __slots__ = ("text", "records")

    def __init__(self, text: memoryview, records: np.ndarray):
        self.text, self.records = text, records


# zr_json_primitive's numbers, in the order of its `given` bits.
_LISTED_FIELDS = ("size", "radius", "segments", "rings", "base", "height", "translate", "rotate_deg", "scale",
                  "color", "ka", "kd", "ks", "ns")
_LISTED_BIT = {name: 1 << k for k, name in enumerate(_LISTED_FIELDS)}
_PRIMITIVE_BITS = sum(_LISTED_BIT[name] for name in _LISTED_FIELDS[:6])  # those of the primitive's own numbers
_PRIMITIVE_RECORD = _core.record("zr_json_primitive", (
    ("type", np.int32, ("type",)), ("given", np.uint32, ("given",)), ("integers", np.uint32, ("integers",)),
    *((name, (np.float64, (3,)) if name in ("translate", "rotate_deg", "scale", "color") else np.float64, (name,))
      for name in _LISTED_FIELDS)))


def _primitive_list(text: bytes) -> tuple[int, int, PrimitiveList] | None:
    """(begin, end, list) of the scene's "objects" list when it is all primitives in plain JSON."""
    capacity = text.count(b'"primitive"')  # each object read has the key once, as it is here
    if not capacity:
        return None
    ffi, lib = _core.ffi, _core.lib
    records = np.empty(capacity, dtype=_PRIMITIVE_RECORD)
    span, count, err = ffi.new("zr_json_span *"), ffi.new("uint64_t *"), ffi.new("zr_error *")
    _core.check(lib.zr_json_read_primitives(ffi.from_buffer(text), len(text), span,
                                            ffi.cast("zr_json_primitive *", ffi.from_buffer(records, require_writable=True)),
                                            capacity, count, err), err)
    if span.end == span.begin:
        return None
    return span.begin, span.end, PrimitiveList(memoryview(text)[span.begin:span.end], records[:count[0]])


def parse_scene_json(text: str | bytes | memoryview) -> Any:
    """parse_json, with the big number arrays, the base64 strings and a list of many
    primitives read by the core: the same document, the same errors (any text the fast
    path does not take whole goes to parse_json)."""
    original = text
    small = len(text) < FAST_JSON_BYTES
    if small and text.count('"primitive"' if isinstance(text, str) else b'"primitive"') < MIN_LISTED_PRIMITIVES:
        return parse_json(original)
    if isinstance(text, str):
        text = text.encode("utf-8", "surrogatepass")
    found = [] if small else _number_rows(text) + _base64_strings(text)
    if not found:
        if isinstance(text, memoryview):  # read in place for its big arrays; it has none
            text = original = bytes(text)
        primitives = _primitive_list(text)
        if primitives is None:
            return parse_json(original)
        found = [primitives]
    # Each becomes {"<key>": i} in the text json sees; the key cannot be guessed.
    key = "\\u0000zraster-" + os.urandom(8).hex()  # JSON text: \u0000 is a NUL character
    pieces, at = [], 0
    for i, (begin, end, _) in sorted(enumerate(found), key=lambda f: f[1][0]):
        pieces += [text[at:begin], b'{"%s": %d}' % (key.encode(), i)]
        at = end
    pieces.append(text[at:])
    import json

    placeholder = json.loads('"' + key + '"')

    def pairs_hook(pairs):
        if len(pairs) == 1 and pairs[0][0] == placeholder:
            return found[pairs[0][1]][2]
        return _unique_keys(pairs)

    try:
        return json.loads(b"".join(pieces), parse_constant=_reject_constant, object_pairs_hook=pairs_hook)
    except (ValueError, RecursionError):  # bad JSON: its message, positions in the original
        return parse_json(original)


MESH_FILE_TYPES = ("obj", "stl", "ply", "glb")


def load(doc: Any, limits: Limits | None = None, files: Mapping[str, bytes] | None = None, *,
         cancel=None) -> Scene:
    """Validate a scene document once and convert it for the core.

    A mesh may be {"file": NAME}: NAME is looked up in files (the parts of a multipart
    request), or, for a scene read from a path, relative to that file's folder.
    cancel: a zraster.Cancel; once it is set, reading stops with RenderCancelled within a
    thousand objects (the JSON text itself is parsed at once). A memoryview of 64 KiB or
    more (the service's request body) is read where it is, not copied: leave it alone
    until load returns.
    """
    if isinstance(doc, Scene):
        return doc
    text = None
    if isinstance(doc, memoryview) and doc.c_contiguous and doc.nbytes >= FAST_JSON_BYTES:
        text = doc.cast("B")  # read in place: the caller leaves it alone until load returns
    elif isinstance(doc, (bytes, bytearray, memoryview)):
        text = bytes(doc)
    elif isinstance(doc, str) and doc.lstrip().startswith("{"):
        text = doc
    elif isinstance(doc, (str, os.PathLike)):
        path = os.fspath(doc)
        try:
            with open(path, "rb") as f:
                text = f.read()
        except OSError as e:
            raise SceneError(f"scene: cannot read {path}: {e.strerror}") from None
        if files is None:
            files = _Folder(os.path.dirname(path))
    # JSON text holds a boolean only if it spells one: then arrays are walked to find it.
    # A big text's big arrays arrive as numpy arrays, the rest is small: walk it always.
    may_hold_booleans = True
    if text is not None:
        if len(text) < FAST_JSON_BYTES:
            needles = ("true", "false") if isinstance(text, str) else (b"true", b"false")
            may_hold_booleans = any(n in text for n in needles)
        doc = parse_scene_json(text)
    return _Reader(may_hold_booleans, limits or Limits(), {} if files is None else files, cancel).scene(doc)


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


def _where(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def _spelled(path: str | tuple[str, str | int]) -> str:
    """A path, or a (path, key) pair spelled out only when an error needs it."""
    return path if isinstance(path, str) else _where(*path)


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (str, Base64Text)):
        return "a string"
    if isinstance(value, Mapping):
        return "an object"
    if isinstance(value, (list, tuple)):
        return "a list"
    return type(value).__name__


class _Reader:
    """Walks one document; every check says where it failed."""

    def __init__(self, may_hold_booleans: bool, limits: Limits, files: Mapping[str, bytes], cancel=None):
        self.may_hold_booleans = may_hold_booleans
        self.limits = limits
        self.files = files
        self.cancel = cancel
        self.triangles = 0
        self.checked = {}  # what shared() names -> (the value, kept so its id stays its own; the array checked)
        self.mesh_files = {}  # name -> (positions, triangles) as read

    def check_cancel(self) -> None:
        if self.cancel is not None and self.cancel.is_set:
            raise _core.RenderCancelled("reading the scene was stopped: its Cancel was set")

    def count_triangles(self, n: int, path: str) -> None:
        self.triangles += n
        cap = self.limits.max_triangles
        if cap is not None and self.triangles > cap:
            raise SceneTooLarge(f"{path}: the scene exceeds the limit of {cap} triangles")

    # -- scalars and small vectors
    def fields(self, value: Any, path: str, allowed: tuple[str, ...]) -> Mapping:
        if type(value) is not dict and not isinstance(value, Mapping):
            raise SceneError(f"{path or 'scene'}: expected an object, got {_kind(value)}")
        for key in value:
            if key not in allowed:
                raise SceneError(f"{_where(path, str(key))}: unknown field (known: {', '.join(allowed)})")
        return value

    def number(self, value: Any, path: str | tuple[str, str | int], *, minimum: float | None = None,
               above: float | None = None, below: float | None = None) -> float:
        if type(value) is not float and type(value) is not int and (  # JSON's own types go straight on
                isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating))):
            raise SceneError(f"{_spelled(path)}: expected a number, got {_kind(value)}")
        try:
            x = float(value)
        except OverflowError:  # a JSON integer literal of 309 digits or more
            raise SceneError(f"{_spelled(path)}: an integer too large for a double") from None
        if not math.isfinite(x):
            raise SceneError(f"{_spelled(path)}: NaN or infinity is not allowed")
        if minimum is not None and x < minimum:
            raise SceneError(f"{_spelled(path)}: must be >= {minimum:g}, got {x:g}")
        if above is not None and not x > above:
            raise SceneError(f"{_spelled(path)}: must be > {above:g}, got {x:g}")
        if below is not None and not x < below:
            raise SceneError(f"{_spelled(path)}: must be < {below:g}, got {x:g}")
        return x

    def integer(self, value: Any, path: str | tuple[str, str | int], lo: int, hi: int) -> int:
        if type(value) is not int and (isinstance(value, bool) or not isinstance(value, (int, np.integer))):
            got = repr(value) if isinstance(value, float) else _kind(value)
            raise SceneError(f"{_spelled(path)}: expected an integer, got {got}")
        if not lo <= value <= hi:
            raise SceneError(f"{_spelled(path)}: must be {lo} .. {hi}, got {value}")
        return int(value)

    def vec3(self, value: Any, path: str, *, minimum: float | None = None) -> tuple[float, float, float]:
        if type(value) is list and len(value) == 3:  # JSON's three finite floats: every check at once
            x, y, z = value
            if (type(x) is float and type(y) is float and type(z) is float and math.isfinite(x * 0 + y * 0 + z * 0)
                    and (minimum is None or min(x, y, z) >= minimum)):
                return x, y, z
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if not isinstance(value, (list, tuple)):
            raise SceneError(f"{path}: expected 3 numbers, got {_kind(value)}")
        if len(value) != 3:
            raise SceneError(f"{path}: expected 3 numbers, got {len(value)}")
        x, y, z = value
        return (self.number(x, (path, 0), minimum=minimum), self.number(y, (path, 1), minimum=minimum),
                self.number(z, (path, 2), minimum=minimum))

    def rgb(self, value: Any, path: str, *, scalar: bool, maximum: float | None = None) -> tuple[float, float, float]:
        if scalar and not isinstance(value, (list, tuple, np.ndarray)):
            c = (self.number(value, path, minimum=0),) * 3
        else:
            c = self.vec3(value, path, minimum=0)
        if maximum is not None and max(c) > maximum:
            raise SceneError(f"{path}: each channel must be in [0, {maximum:g}]")
        return c

    def choice(self, value: Any, path: str | tuple[str, str | int], options: tuple[str, ...]) -> str:
        if not isinstance(value, str) or value not in options:
            shown = repr(value) if isinstance(value, str) else _kind(value)
            raise SceneError(f"{_spelled(path)}: expected one of {', '.join(options)}, got {shown}")
        return value

    # -- big arrays, checked with numpy
    def first_boolean(self, rows: Any) -> str | None:
        for i, row in enumerate(rows):
            if isinstance(row, bool):
                return f"[{i}]"
            if isinstance(row, (list, tuple)):
                for j, x in enumerate(row):
                    if isinstance(x, bool):
                        return f"[{i}][{j}]"
        return None

    BINARY_DTYPES = {False: ("float32", "float64"), True: ("uint32",)}
    LITTLE_ENDIAN = {name: np.dtype(name).newbyteorder("<") for name in ("float32", "float64", "uint32")}

    BINARY_KEYS = frozenset(("dtype", "shape", "base64"))

    def binary(self, value: Mapping, path: str, *, indices: bool) -> np.ndarray:
        """{"dtype", "shape": [N, 3], "base64"}: little-endian bytes, no JSON number parsing."""
        if type(value) is dict and value.keys() == self.BINARY_KEYS:  # as the fast path hands it on: checked at once
            dtype, shape, text = value["dtype"], value["shape"], value["base64"]
            if (type(text) is Base64Text and dtype in self.BINARY_DTYPES[indices] and type(shape) is list
                    and len(shape) == 2 and shape[1] == 3 and type(shape[0]) is int and shape[0] >= 0):
                item = self.LITTLE_ENDIAN[dtype]
                if len(text.decoded) == shape[0] * 3 * item.itemsize:
                    return np.frombuffer(text.decoded, dtype=item).reshape(shape[0], 3)
        d = self.fields(value, path, ("dtype", "shape", "base64"))
        for key in ("dtype", "shape", "base64"):
            if key not in d:
                raise SceneError(f"{path}.{key}: required in a binary array")
        dtype = self.choice(d["dtype"], (path, "dtype"), self.BINARY_DTYPES[indices])
        shape = d["shape"]
        if (not isinstance(shape, (list, tuple)) or len(shape) != 2 or shape[1] != 3
                or isinstance(shape[0], bool) or not isinstance(shape[0], int) or shape[0] < 0):
            raise SceneError(f"{path}.shape: expected [N, 3] with N >= 0, got {shape!r}")
        if not isinstance(d["base64"], (str, Base64Text)):
            raise SceneError(f"{path}.base64: expected a string, got {_kind(d['base64'])}")
        try:
            raw = _strict_b64decode(d["base64"])
        except ValueError:  # binascii.Error is one
            raise SceneError(f"{path}.base64: not valid base64") from None
        item = self.LITTLE_ENDIAN[dtype]
        if len(raw) != shape[0] * 3 * item.itemsize:
            raise SceneError(f"{path}.base64: {len(raw)} bytes, but {shape[0]} x 3 {dtype} need "
                             f"{shape[0] * 3 * item.itemsize}")
        return np.frombuffer(raw, dtype=item).reshape(shape[0], 3)

    def shared(self, value: Any, *context) -> tuple | None:
        """A name for an array value that objects may share, and that is checked alike
        wherever it is (the context saying how): the same numpy array, or the same bytes
        decoded for a binary array of the same dtype and shape. None for any other."""
        if type(value) is np.ndarray:
            return (id(value),) + context
        if type(value) is dict and value.keys() == self.BINARY_KEYS and type(value["base64"]) is Base64Text:
            dtype, shape = value["dtype"], value["shape"]
            if type(dtype) is str and type(shape) is list and len(shape) == 2 and type(shape[0]) is type(shape[1]) is int:
                return (id(value["base64"].decoded), dtype, shape[0], shape[1]) + context
        return None

    def once(self, value: Any, context: tuple, check):
        """check(value), or what it gave before for the same shared array: a mesh given
        again for each of its instances is checked once (and so the core reads one array)."""
        name = self.shared(value, *context)
        if name is None:
            return check(value)
        seen = self.checked.get(name)
        if seen is None:
            seen = self.checked[name] = (value, check(value))
        elif seen[1] is not value:  # made here and shared: read-only, as a primitive's mesh
            seen[1].flags.writeable = False
        return seen[1]

    def vectors(self, value: Any, path: str) -> np.ndarray:
        """Positions or normals: float64 (N, 3), finite."""
        return self.once(value, ("vectors",), lambda v: self.read_array(v, path, indices=False))

    def read_array(self, value: Any, path: str, *, indices: bool) -> np.ndarray:
        if isinstance(value, Mapping):
            arr = self.binary(value, path, indices=indices)
        elif isinstance(value, np.ndarray):
            arr = value
        elif isinstance(value, (list, tuple)):
            if self.may_hold_booleans:
                where = self.first_boolean(value)
                if where is not None:
                    raise SceneError(f"{path}{where}: expected a number, got a boolean")
            try:
                arr = np.asarray(value)
            except (ValueError, TypeError):
                raise SceneError(f"{path}: every row must be 3 numbers") from None
        else:
            raise SceneError(f"{path}: expected a list of [x, y, z] rows or a binary array, got {_kind(value)}")
        if arr.size == 0:
            arr = arr.reshape(0, 3)
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise SceneError(f"{path}: every row must be 3 numbers (got shape {list(arr.shape)})")
        kinds = "iu" if indices else "iuf"
        if arr.dtype.kind not in kinds:
            if indices and arr.dtype.kind in "fO":  # non-integers, or integers beyond 64 bits
                raise SceneError(f"{path}: must hold integer indices below 2^32 only, got {self.describe_dtype(arr)}")
            raise SceneError(f"{path}: must hold numbers only, got {self.describe_dtype(arr)}")
        if not indices:
            if arr.dtype.kind == "f" and not _all_finite(arr):  # integers are finite
                raise SceneError(f"{path}[{int(np.argwhere(~np.isfinite(arr))[0][0])}]: NaN or infinity is not allowed")
            return np.ascontiguousarray(arr, dtype=np.float64)
        return arr

    @staticmethod
    def describe_dtype(arr: np.ndarray) -> str:
        return {"b": "booleans", "f": "non-integers", "U": "strings", "S": "bytes",
                "O": "mixed values"}.get(arr.dtype.kind, str(arr.dtype))

    def triangle_indices(self, value: Any, path: str, n_positions: int) -> np.ndarray:
        return self.once(value, ("triangles", n_positions), lambda v: self.read_triangles(v, path, n_positions))

    def read_triangles(self, value: Any, path: str, n_positions: int) -> np.ndarray:
        arr = self.read_array(value, path, indices=True)
        if arr.size:
            low = 0 if arr.dtype.kind == "u" else int(arr.min())
            if low < 0:
                row = int(np.argwhere(arr < 0)[0][0])
                raise SceneError(f"{path}[{row}]: index {int(arr[row].min())} is negative")
            high = int(arr.max())
            if high >= n_positions:
                row = int(np.argwhere(arr >= n_positions)[0][0])
                raise SceneError(f"{path}[{row}]: index {int(arr[row].max())} out of range ({n_positions} positions)")
        return np.ascontiguousarray(arr, dtype=np.uint32)  # native order: no copy for little-endian uint32

    # -- the document
    def scene(self, doc: Any) -> Scene:
        d = self.fields(doc, "", ("width", "height", "background", "camera", "ambient",
                                  "lights", "objects", "render"))
        lights = d.get("lights", [])
        objects = d.get("objects", [])
        if not isinstance(lights, (list, tuple)):
            raise SceneError(f"lights: expected a list, got {_kind(lights)}")
        if not isinstance(objects, (list, tuple, PrimitiveList)):
            raise SceneError(f"objects: expected a list, got {_kind(objects)}")
        width = self.integer(d.get("width", 512), "width", 1, MAX_SIDE)
        height = self.integer(d.get("height", 512), "height", 1, MAX_SIDE)
        render = self.render_options(d.get("render", {}))
        self.check_size(width, height, render.samples)
        primitives: dict = {}
        return Scene(
            width=width, height=height,
            background=self.rgb(d.get("background", [0, 0, 0]), "background", scalar=False, maximum=1),
            camera=self.camera(d.get("camera", {})),
            ambient=self.rgb(d.get("ambient", 0), "ambient", scalar=True),
            lights=tuple(self.light(l, f"lights[{i}]") for i, l in enumerate(lights)),
            objects=self.objects(objects, primitives),
            render=render,
        )

    def objects(self, objects: list | PrimitiveList, primitives: dict) -> tuple[Object, ...]:
        if isinstance(objects, PrimitiveList):
            read = self.primitive_list(objects.records, primitives)
            if read is not None:
                return read
            objects = parse_json(bytes(objects.text))  # for the message of the object at fault
        out = []
        for i, o in enumerate(objects):
            if i % 1024 == 0:  # a scene of a million small objects takes half a minute to read
                self.check_cancel()
            out.append(self.object(o, f"objects[{i}]", primitives))
        return tuple(out)

    # -- a list of primitives the core read: what object() does, for all objects at once
    def primitive_list(self, r: np.ndarray, cache: dict) -> tuple[Object, ...] | None:
        """The objects of zr_json_primitive records, the same as object() makes of each
        one's JSON; None when a field is another type's, a number is outside its field's
        range or the list passes the triangle limit (object() then says where)."""
        self.check_cancel()
        params = self.listed_params(r)
        t, degrees, s = (_listed(r, name, default) for name, default in
                         (("translate", 0.0), ("rotate_deg", 0.0), ("scale", 1.0)))
        color = _listed(r, "color", _DEFAULT_MATERIAL.color)
        coefficients = [_listed(r, name, getattr(_DEFAULT_MATERIAL, name)) for name in ("ka", "kd", "ks", "ns")]
        if params is None or np.any(color < 0) or any(np.any(c < 0) for c in coefficients):
            return None
        sphere = np.flatnonzero(r["type"] == self.PRIMITIVES["sphere"][0])
        radius = params[sphere, 0].tolist()
        params[sphere, 0] = 1.0  # the unit sphere, shared by every radius: see placed_sphere
        listed = self.listed_meshes(r["type"], params, cache)
        if listed is None:
            return None
        meshes, which, triangles = listed
        matrices = _listed_matrices(t, degrees, s)
        positions = [meshes[m][0] for m in which]
        for i, rad in zip(sphere.tolist(), radius):
            positions[i], rows = placed_sphere(positions[i], meshes[which[i]][2], matrices[i].tolist(), rad)
            matrices[i] = rows
        det = _det3(matrices[:, :3, :3].transpose(1, 2, 0))  # _det3's arithmetic, one object per element
        if not np.all((det != 0) & np.isfinite(det)):
            return None
        self.triangles += triangles
        triangles_of, normals_of = [meshes[m][1] for m in which], [meshes[m][2] for m in which]
        colors, numbers = list(map(tuple, color.tolist())), [c.tolist() for c in coefficients]
        out: list = []
        for i in range(0, len(r), 1 << 14):  # ~10 ms of objects between checks of the Cancel
            self.check_cancel()
            part = slice(i, i + (1 << 14))
            materials = Material._bulk(colors[part], *(c[part] for c in numbers))
            out += Object._bulk(positions[part], triangles_of[part], normals_of[part], matrices[part], materials,
                                [True] * len(materials))
        return tuple(out)

    def listed_params(self, r: np.ndarray) -> np.ndarray | None:
        """Each object's primitive numbers as primitive() takes them, or None."""
        params, given = np.zeros((len(r), 3)), r["given"]
        for code, fields in self.PRIMITIVES.values():
            mine = r["type"] == code
            if np.any(given[mine] & (_PRIMITIVE_BITS & ~sum(_LISTED_BIT[name] for name, _ in fields))):
                return None
            for j, (name, default) in enumerate(fields):
                v = _listed(r, name, float(default))[mine]
                if isinstance(default, int):  # a JSON integer within INTEGER_RANGES
                    bit = _LISTED_BIT[name]
                    if np.any((given[mine] & bit != 0) & (r["integers"][mine] & bit == 0)):
                        return None
                    lo, hi = self.INTEGER_RANGES[name]
                    if np.any((v < lo) | (v > hi)):
                        return None
                elif not np.all(v > 0):
                    return None
                params[mine, j] = v
        return params

    def listed_meshes(self, types: np.ndarray, params: np.ndarray, cache: dict) -> tuple[list, list[int], int] | None:
        """The distinct meshes, which one each object has, and their triangles in all; None
        past the triangle limit, found before any mesh is built."""
        kinds = {code: (kind, len(fields)) for kind, (code, fields) in self.PRIMITIVES.items()}
        distinct: dict = {}  # a row of (type, numbers) as bytes -> its mesh's index
        rows = np.ascontiguousarray(np.c_[types, params])
        which = [distinct.setdefault(row, len(distinct)) for row in rows.view(f"V{rows.itemsize * 4}").ravel().tolist()]
        keys = []
        for row in distinct:
            code, *values = np.frombuffer(row).tolist()
            kind, count = kinds[int(code)]
            keys.append((int(code), tuple(values[:count]), primitive_triangle_count(kind, values)))
        triangles = int(np.array([n for _, _, n in keys], dtype=np.int64)[which].sum())
        cap = self.limits.max_triangles
        if cap is not None and self.triangles + triangles > cap:
            return None
        for code, values, _ in keys:
            if (code, values) not in cache:
                cache[code, values] = primitive_mesh(code, values)
        return [cache[code, values] for code, values, _ in keys], which, triangles

    def check_size(self, width: int, height: int, samples: int) -> None:
        side = self.limits.max_side
        if side is not None and max(width, height) > side:
            name = "width" if width > side else "height"
            raise SceneTooLarge(f"{name}: {max(width, height)} exceeds the limit of {side} pixels")
        cap = self.limits.max_samples
        if cap is not None and width * height * samples > cap:
            raise SceneTooLarge(f"width: {width} x {height} pixels x {samples} samples exceeds the limit of {cap} samples")

    def camera(self, value: Any) -> Camera:
        p = "camera"
        d = self.fields(value, p, ("projection", "eye", "target", "up", "fov_y_deg",
                                   "ortho_height", "near", "far"))
        base = Camera()
        cam = Camera(
            projection=self.choice(d.get("projection", base.projection), f"{p}.projection",
                                   ("perspective", "orthographic")),
            eye=self.vec3(d.get("eye", base.eye), f"{p}.eye"),
            target=self.vec3(d.get("target", base.target), f"{p}.target"),
            up=self.vec3(d.get("up", base.up), f"{p}.up"),
            fov_y_deg=self.number(d.get("fov_y_deg", base.fov_y_deg), f"{p}.fov_y_deg", above=0, below=180),
            ortho_height=self.number(d.get("ortho_height", base.ortho_height), f"{p}.ortho_height", above=0),
            near=self.number(d.get("near", base.near), f"{p}.near", above=0),
            far=self.number(d.get("far", base.far), f"{p}.far", above=0),
        )
        if not cam.far > cam.near:
            raise SceneError(f"{p}.far: must be > near ({cam.near:g}), got {cam.far:g}")
        forward = np.subtract(cam.target, cam.eye)
        if not forward.any():
            raise SceneError(f"{p}.target: equals eye; the view direction is undefined")
        if not np.cross(cam.up, forward).any():
            raise SceneError(f"{p}.up: parallel to the view direction (or zero)")
        return cam

    def light(self, value: Any, path: str) -> Light:
        if not isinstance(value, Mapping):
            raise SceneError(f"{path}: expected an object, got {_kind(value)}")
        kind = self.choice(value.get("type"), f"{path}.type", ("point", "directional", "area"))
        allowed = {"point": ("type", "position", "intensity"),
                   "directional": ("type", "direction", "intensity"),
                   "area": ("type", "position", "u", "v", "samples", "intensity")}[kind]
        d = self.fields(value, path, allowed)
        for key in allowed:
            if key not in d and key in ("position", "direction", "u"):
                raise SceneError(f"{_where(path, key)}: required for a {kind} light")
        intensity = self.rgb(d.get("intensity", 1), f"{path}.intensity", scalar=True)
        if kind == "point":
            return Light(kind, intensity, position=self.vec3(d["position"], f"{path}.position"))
        if kind == "directional":
            direction = self.vec3(d["direction"], f"{path}.direction")
            if not any(direction):
                raise SceneError(f"{path}.direction: must not be [0, 0, 0]")
            return Light(kind, intensity, direction=direction)
        samples = d.get("samples", [4, 4])
        if not isinstance(samples, (list, tuple)) or len(samples) != 2:
            raise SceneError(f"{path}.samples: expected [nu, nv]")
        nu = self.integer(samples[0], f"{path}.samples[0]", 1, 1024)
        nv = self.integer(samples[1], f"{path}.samples[1]", 1, 1024)
        return Light(kind, intensity, position=self.vec3(d["position"], f"{path}.position"),
                     u=self.vec3(d["u"], f"{path}.u"),
                     v=self.vec3(d.get("v", [0, 0, 0]), f"{path}.v"), samples=(nu, nv))

    def object(self, value: Any, path: str, primitives: dict) -> Object:
        d = self.fields(value, path, ("mesh", "primitive", "transform", "material"))
        if ("mesh" in d) == ("primitive" in d):
            raise SceneError(f"{path}: needs exactly one of mesh or primitive")
        radius = None
        if "mesh" in d:
            positions, triangles, normals = self.mesh(d["mesh"], f"{path}.mesh")
        else:
            mesh, radius = self.primitive(d["primitive"], f"{path}.primitive", primitives)
            positions, triangles, normals = mesh
        rows = self.transform(d.get("transform", {}), f"{path}.transform")
        if radius is not None:
            positions, rows = placed_sphere(positions, normals, rows, radius)
        det = _det3(rows)  # a matrix given was checked; one made of a scale of 1e-150, whose cube underflows, is not
        if not det != 0 or not math.isfinite(det):
            raise SceneError(f"{path}.transform: the model matrix is singular in doubles (determinant {det:g}); "
                             "normals need its inverse")
        return Object(positions, triangles, normals, np.array(rows, dtype=np.float64),
                      self.material(d.get("material", {}), f"{path}.material"), convex="primitive" in d)

    def mesh_file(self, name: Any, path: str):
        """A mesh file, read with trimesh as it is stored (no merging, no reordering)."""
        if not isinstance(name, str) or "." not in name:
            raise SceneError(f"{path}: expected a file name ending in .{', .'.join(MESH_FILE_TYPES)}")
        kind = name.rsplit(".", 1)[1].lower()
        if kind not in MESH_FILE_TYPES:
            raise SceneError(f"{path}: {name!r} is not one of .{', .'.join(MESH_FILE_TYPES)}")
        try:
            data = self.files[name]
        except KeyError as e:
            raise SceneError(f"{path}: no mesh file {name!r} was given ({e.args[0] if e.args else 'no such part'})") from None
        import io
        import trimesh
        try:
            mesh = trimesh.load(io.BytesIO(data), file_type=kind, process=False, force="mesh")
            positions = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
            triangles = np.asarray(mesh.faces)
        except Exception as e:  # trimesh raises many kinds for a bad file
            raise SceneError(f"{path}: cannot read {name!r} as {kind}: {type(e).__name__}: {e}"[:500]) from None
        if (positions.ndim != 2 or positions.shape[1:] != (3,) or triangles.ndim != 2 or triangles.shape[1:] != (3,)
                or len(triangles) == 0):
            raise SceneError(f"{path}: cannot read {name!r} as {kind}: it holds no triangles")
        return positions, triangles

    def mesh(self, value: Any, path: str):
        if isinstance(value, Mapping) and "file" in value:
            self.fields(value, path, ("file",))
            name = value["file"]
            read = self.mesh_files.get(name) if type(name) is str else None  # a file named again: its arrays again
            if read is None:
                read = self.mesh_files[name] = self.mesh_file(name, f"{path}.file")
            raw_positions, raw_triangles = read
            value = {"positions": raw_positions, "triangles": raw_triangles}
        d = self.fields(value, path, ("positions", "triangles", "normals"))
        for key in ("positions", "triangles"):
            if key not in d:
                raise SceneError(f"{path}.{key}: required")
        positions = self.vectors(d["positions"], f"{path}.positions")
        if len(positions) >= 2**31:
            raise SceneError(f"{path}.positions: more than 2^31 positions")
        triangles = self.triangle_indices(d["triangles"], f"{path}.triangles", len(positions))
        self.count_triangles(len(triangles), f"{path}.triangles")
        normals = None
        if d.get("normals") is not None:
            normals = self.vectors(d["normals"], f"{path}.normals")
            if len(normals) != len(positions):
                raise SceneError(f"{path}.normals: {len(normals)} normals for {len(positions)} positions")
        return positions, triangles, normals

    PRIMITIVES = {
        # type: (zr_primitive, ((field, default), ...)); integers are marked with int defaults
        "cube": (0, (("size", 2.0),)),
        "sphere": (1, (("radius", 1.0), ("segments", 32), ("rings", 16))),
        "pyramid": (2, (("base", 2.0), ("height", 2.0))),
        "plane": (3, (("size", 2.0),)),
    }
    PRIMITIVE_FIELDS = {kind: ("type",) + tuple(name for name, _ in params) for kind, (_, params) in PRIMITIVES.items()}
    PRIMITIVE_TYPES = tuple(PRIMITIVES)
    INTEGER_RANGES = {"segments": (3, 4096), "rings": (2, 4096)}  # the bounds of the integer fields

    def primitive(self, value: Any, path: str, cache: dict):
        if type(value) is not dict and not isinstance(value, Mapping):
            raise SceneError(f"{path}: expected an object, got {_kind(value)}")
        kind = self.choice(value.get("type"), (path, "type"), self.PRIMITIVE_TYPES)
        code, params = self.PRIMITIVES[kind]
        d = self.fields(value, path, self.PRIMITIVE_FIELDS[kind])
        values = []
        for name, default in params:
            if isinstance(default, int):
                values.append(float(self.integer(d.get(name, default), (path, name), *self.INTEGER_RANGES[name])))
            else:
                values.append(self.number(d.get(name, default), (path, name), above=0))
        self.count_triangles(primitive_triangle_count(kind, values), path)
        radius = None
        if kind == "sphere":  # the unit sphere, shared by every radius: see placed_sphere
            radius, values[0] = values[0], 1.0
        key = (code, tuple(values))
        if key not in cache:
            cache[key] = primitive_mesh(code, values)
        return cache[key], radius

    # A model matrix travels as 4 rows of 4 floats until the Object is made: numpy is slow
    # for 16 numbers, and a scene of many small objects makes many of them.
    def transform(self, value: Any, path: str) -> list:
        if isinstance(value, (list, tuple, np.ndarray)):
            return self.matrix(value, path)
        d = self.fields(value, path, ("matrix", "translate", "rotate_deg", "scale"))
        if "matrix" in d:
            if len(d) > 1:
                raise SceneError(f"{path}: matrix cannot be combined with translate, rotate_deg or scale")
            return self.matrix(d["matrix"], f"{path}.matrix")
        # An absent part is its default, which needs no checking.
        t = self.vec3(d["translate"], f"{path}.translate") if "translate" in d else (0.0, 0.0, 0.0)
        angles = (tuple(math.radians(a) for a in self.vec3(d["rotate_deg"], f"{path}.rotate_deg"))
                  if "rotate_deg" in d else (0.0, 0.0, 0.0))
        s = (1.0, 1.0, 1.0)
        if "scale" in d:
            scale = d["scale"]
            s = (self.vec3(scale, f"{path}.scale") if isinstance(scale, (list, tuple))
                 else (self.number(scale, f"{path}.scale"),) * 3)
            if 0 in s:
                raise SceneError(f"{path}.scale: must not be zero")
        return compose_trs(t, angles, s)

    def matrix(self, value: Any, path: str) -> list:
        rows = value.tolist() if isinstance(value, np.ndarray) else value
        if not isinstance(rows, (list, tuple)) or len(rows) != 4:
            raise SceneError(f"{path}: expected 4 rows of 4 numbers")
        for r, row in enumerate(rows):
            if not isinstance(row, (list, tuple)) or len(row) != 4:
                raise SceneError(f"{path}[{r}]: expected 4 numbers")
            for c, x in enumerate(row):
                if type(x) is not float or not math.isfinite(x):  # a finite JSON float goes straight on
                    self.number(x, (f"{path}[{r}]", c))
        m = [[float(x) for x in row] for row in rows]  # each a number now: as np.array(rows) converts them
        if m[3] != [0, 0, 0, 1]:
            raise SceneError(f"{path}[3]: an affine matrix has the last row [0, 0, 0, 1]")
        det = _det3(m)
        if not det != 0 or not math.isfinite(det):
            raise SceneError(f"{path}: singular matrix (normals need its inverse)")
        return m

    def material(self, value: Any, path: str) -> Material:
        d = self.fields(value, path, ("color", "ka", "kd", "ks", "ns"))
        base, number = _DEFAULT_MATERIAL, self.number
        return Material(
            self.rgb(d["color"], f"{path}.color", scalar=False) if "color" in d else base.color,
            number(d["ka"], (path, "ka"), minimum=0) if "ka" in d else base.ka,
            number(d["kd"], (path, "kd"), minimum=0) if "kd" in d else base.kd,
            number(d["ks"], (path, "ks"), minimum=0) if "ks" in d else base.ks,
            number(d["ns"], (path, "ns"), minimum=0) if "ns" in d else base.ns,
        )

    def render_options(self, value: Any) -> RenderOptions:
        p = "render"
        d = self.fields(value, p, ("cull", "shading", "specular", "samples", "encoding", "depth"))
        samples = d.get("samples", 1)
        if isinstance(samples, bool) or samples not in (1, 4, 16) or not isinstance(samples, int):
            raise SceneError(f"{p}.samples: expected 1, 4 or 16, got {samples!r}")
        return RenderOptions(
            cull=self.choice(d.get("cull", "back"), f"{p}.cull", ("back", "front", "none")),
            shading=self.choice(d.get("shading", "phong"), f"{p}.shading", ("phong", "gouraud", "flat")),
            specular=self.choice(d.get("specular", "blinn"), f"{p}.specular", ("blinn", "phong")),
            samples=samples,
            encoding=self.choice(d.get("encoding", "linear"), f"{p}.encoding", ("linear", "srgb")),
            depth=self.choice(d.get("depth", "plane"), f"{p}.depth", ("plane", "incremental")),
        )


def _listed(r: np.ndarray, name: str, default) -> np.ndarray:
    """A field of zr_json_primitive records, its default where the text has none."""
    given = r["given"] & _LISTED_BIT[name] != 0
    return np.where(given[:, None] if r[name].ndim == 2 else given, r[name], default)


def _listed_matrices(t: np.ndarray, degrees: np.ndarray, s: np.ndarray) -> np.ndarray:
    """compose_trs of each object's translate, rotate_deg and scale, as an (n, 4, 4) array."""
    matrices = np.zeros((len(t), 4, 4))
    for k in range(3):
        matrices[:, k, k], matrices[:, k, 3] = s[:, k], t[:, k]
    matrices[:, 3, 3] = 1.0
    for i in np.flatnonzero(np.any(degrees != 0, axis=1)).tolist():  # compose_trs itself: the same bits
        matrices[i] = compose_trs(t[i].tolist(), [math.radians(a) for a in degrees[i].tolist()], s[i].tolist())
    return matrices


def _mul3(a, b):
    return [[0.0 + a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j] for j in range(3)] for i in range(3)]


def _det3(m) -> float:
    # Plain arithmetic, not numpy.linalg: BLAS would wake its spinning threads on every scene.
    return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))


def compose_trs(t, angles, s) -> list:
    """T * Rz * Ry * Rx * S as 4 rows, rotations by the right-hand rule (floats in, floats out)."""
    r = rotation_scale(angles, s) if any(angles) else ((s[0], 0.0, 0.0), (0.0, s[1], 0.0), (0.0, 0.0, s[2]))  # the same bits
    return [[*r[0], t[0]], [*r[1], t[1]], [*r[2], t[2]], [0.0, 0.0, 0.0, 1.0]]


def rotation_scale(angles, s) -> list:
    """Rz * Ry * Rx * S as rows."""
    rx, ry, rz = angles
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    Rx = [[1, 0, 0], [0, cx, -sx], [0, sx, cx]]
    Ry = [[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]]
    Rz = [[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]]
    S = [[s[0], 0, 0], [0, s[1], 0], [0, 0, s[2]]]
    return _mul3(_mul3(_mul3(Rz, Ry), Rx), S)


def primitive_triangle_count(kind: str, params) -> int:
    """The triangles of a primitive, known before it is built."""
    if kind == "sphere":
        return 2 * int(params[1]) * (int(params[2]) - 1)
    return {"cube": 12, "pyramid": 6, "plane": 2}[kind]


def placed_sphere(positions: np.ndarray, normals: np.ndarray, rows: list, radius: float) -> tuple[np.ndarray, list]:
    """(positions, model matrix rows) of a sphere of this radius from the unit sphere and
    its model matrix's rows: the radius goes into the matrix, so every sphere of a scene
    shares one mesh; 200 spheres of different radii load in 3.9 ms instead of 5.4 in a
    fresh process (medians of 10 alternating), where each had its own positions. Where
    radius^3 * det would leave the doubles' safe range, the normal matrix could not be
    inverted: the positions are scaled instead, radius times the unit normal, as the core
    builds its sphere."""
    (a, b, c, d), (e, f, g, h), (i, j, k, m), last = rows
    folded = [[a * radius, b * radius, c * radius, d], [e * radius, f * radius, g * radius, h],
              [i * radius, j * radius, k * radius, m], last]
    if 1e-290 < abs(_det3(folded)) < 1e290:
        return positions, folded
    scaled = radius * normals
    scaled.flags.writeable = False
    return scaled, rows


def primitive_mesh(code: int, params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A primitive's (positions, triangles, normals) as the core builds them."""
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
    for a in (positions, normals, triangles):
        a.flags.writeable = False  # shared by every object with the same primitive
    return positions, triangles, normals
