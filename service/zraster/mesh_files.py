"""Mesh files (.obj .stl .ply .glb): geometry only, with the sizes they declare bounded first.

trimesh allocates what a file declares (a ~420-byte GLB can declare 10^7 zero-filled
positions) and decodes embedded images. So each file's declared counts are checked here
against the limits and against its own length before trimesh sees it, and a GLB is handed
over stripped to its geometry: no images, textures, materials, animations, skins or
extensions, and every accessor no mesh uses emptied. What trimesh then reads is as it is
stored (process=False, force="mesh"): no merging, no reordering.
"""

from __future__ import annotations

import io
import json
import struct

import numpy as np

from ._core import RenderCancelled

KINDS = ("obj", "stl", "ply", "glb")
# A GLB's scene graph is walked by trimesh in Python: ~0.3 ms a node.
MAX_GLB_NODES = 20_000
# json.loads holds the GIL throughout: ~10 ms a MiB, which /healthz would wait behind.
MAX_GLB_JSON_BYTES = 4 << 20
_GLB_MAGIC, _JSON_CHUNK, _BIN_CHUNK = 0x46546C67, 0x4E4F534A, 0x004E4942
_COMPONENT_BYTES = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
_TYPE_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_TRIANGLES, _STRIP = 4, 5
_SURFACE_MODES = (_TRIANGLES, _STRIP)  # points and lines are no mesh: trimesh leaves them out
_SKIPPED_MODES = (0, 1, 2, 3)
_PLY_BYTES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
              "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}


class MeshFileError(ValueError):
    """A mesh file that cannot be read as its kind; the message names the file."""


class MeshFileTooLarge(ValueError):
    """A mesh file that declares more than a limit allows; the message names the file."""


def read_mesh_file(name: str, data: bytes, *, max_triangles: int | None, max_vertices: int | None = None,
                   cancel=None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """positions (N, 3) float64, triangles (M, 3) integer and normals of the mesh file `name`
    (its extension tells the kind), refused before anything big is allocated when it declares
    more than max_triangles triangles or max_vertices positions (None: three per allowed
    triangle, what an unindexed mesh needs). normals is None: trimesh keeps no stored normals
    with process=False, so the core derives them, as for an inline mesh."""
    kind = _kind(name)
    bound = _Bound(name, max_triangles, max_vertices)
    data = bounded_file(name, data, max_triangles=max_triangles, max_vertices=max_vertices, cancel=cancel)
    _check_cancel(cancel)
    return _read_with_trimesh(name, kind, data, bound)


def bounded_file(name: str, data: bytes, *, max_triangles: int | None, max_vertices: int | None = None,
                 cancel=None) -> bytes:
    """The file as trimesh may read it, after checking what it declares (read_mesh_file's
    limits and errors): a GLB stripped to its geometry, any other kind as it is."""
    kind = _kind(name)
    bound = _Bound(name, max_triangles, max_vertices)
    data = bytes(data)
    _check_cancel(cancel)
    if kind == "glb":
        return _geometry_only_glb(data, bound, cancel)
    {"obj": _bound_obj, "stl": _bound_stl, "ply": _bound_ply}[kind](data, bound)
    return data


def _kind(name: str) -> str:
    kind = name.rsplit(".", 1)[-1].lower() if "." in name else ""
    if kind not in KINDS:
        raise MeshFileError(f"{name!r} is not one of .{', .'.join(KINDS)}")
    return kind


def _check_cancel(cancel) -> None:
    if cancel is not None and cancel.is_set:
        raise RenderCancelled("render cancelled")


class _Bound:
    """The limits one file is held to, and the messages naming it."""

    def __init__(self, name: str, max_triangles: int | None, max_vertices: int | None):
        if max_vertices is None and max_triangles is not None:
            max_vertices = 3 * max_triangles
        self.name, self.max_triangles, self.max_vertices = name, max_triangles, max_vertices

    def triangles(self, n: int) -> None:
        if self.max_triangles is not None and n > self.max_triangles:
            raise MeshFileTooLarge(f"{self.name!r}: declares {n} triangles, over the limit of {self.max_triangles}")

    def vertices(self, n: int) -> None:
        if self.max_vertices is not None and n > self.max_vertices:
            raise MeshFileTooLarge(f"{self.name!r}: declares {n} vertices, over the limit of {self.max_vertices}")

    def error(self, what: str) -> MeshFileError:
        return MeshFileError(f"{self.name!r}: {what}")


def _read_with_trimesh(name: str, kind: str, data: bytes, bound: _Bound):
    import trimesh

    try:
        mesh = trimesh.load(io.BytesIO(data), file_type=kind, process=False, force="mesh")
        positions = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
        triangles = np.ascontiguousarray(mesh.faces)
    except (MeshFileError, MeshFileTooLarge):
        raise
    except Exception as e:  # trimesh raises many kinds for a bad file
        raise MeshFileError(f"cannot read {name!r} as {kind}: {type(e).__name__}: {e}"[:500]) from None
    if (positions.ndim != 2 or positions.shape[1:] != (3,) or triangles.ndim != 2 or triangles.shape[1:] != (3,)
            or len(triangles) == 0):
        raise MeshFileError(f"cannot read {name!r} as {kind}: it holds no triangles")
    bound.triangles(len(triangles))  # a polygon's fan can hold more than its line declared
    bound.vertices(len(positions))
    return positions, triangles, None


# --- OBJ: text, so its length bounds what it holds; its v and f lines are counted first.

def _lines_starting(data: bytes, word: bytes) -> int:
    """Lines that start with word and a space or tab (one pass of bytes.count each: a regex
    over 100 MB would hold the GIL for seconds); trimesh reads no indented ones either."""
    return sum(data.count(b"\n" + word + gap) + data.startswith(word + gap) for gap in (b" ", b"\t"))


def _bound_obj(data: bytes, bound: _Bound) -> None:
    bound.vertices(_lines_starting(data, b"v"))
    bound.triangles(_lines_starting(data, b"f"))  # each face line is one triangle at least


# --- STL: binary when 84 + 50 n bytes long with n in its header, as trimesh decides; else text.

def _bound_stl(data: bytes, bound: _Bound) -> None:
    if len(data) >= 84:
        (n,) = struct.unpack_from("<I", data, 80)
        if len(data) == 84 + 50 * n:
            bound.triangles(n)
            bound.vertices(3 * n)
            return
    if not data.lstrip()[:5].lower() == b"solid":
        declared = struct.unpack_from("<I", data, 80)[0] if len(data) >= 84 else None
        raise bound.error(f"a binary STL of {len(data)} bytes must be 84 + 50 x its {declared} triangles"
                          if declared is not None else f"not an STL file ({len(data)} bytes)")
    n = data.count(b"facet")  # "facet normal" opens a triangle, "endfacet" closes it
    bound.triangles(n // 2)
    bound.vertices(3 * (n // 2))


# --- PLY: the header declares each element's count; those rows must fit in the file.

def _bound_ply(data: bytes, bound: _Bound) -> None:
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise bound.error("not a PLY file (no 'ply' ... 'end_header' header)")
    body = len(data) - end - len(b"end_header")
    header = data[:end].decode("ascii", "replace").splitlines()
    fmt, elements = None, []  # [name, count, least bytes of one row]
    for line in header:
        words = line.split()
        if not words:
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            if not words[2].isdigit() or len(words[2]) > 19:
                raise bound.error(f"element {words[1]}: a count of {words[2][:30]!r}")
            elements.append([words[1], int(words[2]), 0])
        elif words[0] == "property" and elements:
            elements[-1][2] += _ply_least_bytes(words, fmt, bound)
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise bound.error(f"unknown PLY format {fmt!r}")
    counts = {name: count for name, count, _ in elements}
    bound.vertices(counts.get("vertex", 0))
    bound.triangles(counts.get("face", 0))
    need = sum(count * least for _, count, least in elements)
    if need > body:
        raise bound.error(f"its header declares {need} bytes of elements or more, but {body} follow it")


def _ply_least_bytes(words: list[str], fmt: str | None, bound: _Bound) -> int:
    """The fewest bytes a property takes in a row: a list its count (and, as text, a separator)."""
    if fmt == "ascii":
        return 2  # a digit and a space at least
    kind = words[2] if words[1] == "list" and len(words) >= 5 else words[1] if len(words) >= 3 else ""
    if kind not in _PLY_BYTES:
        raise bound.error(f"property {' '.join(words[1:])[:60]!r}: unknown type {kind!r}")
    return _PLY_BYTES[kind]


# --- GLB: the JSON chunk is read here, every size it declares checked against the file and
# the limits, and only the meshes' positions, normals and indices are left for trimesh.

def _geometry_only_glb(data: bytes, bound: _Bound, cancel) -> bytes:
    header, binary = _glb_chunks(data, bound)
    views = _glb_views(header, binary, bound)
    accessors = header.get("accessors", [])
    if not isinstance(accessors, list):
        raise bound.error("accessors: expected a list")
    used: set[int] = set()
    meshes = _glb_meshes(header, accessors, views, used, bound)
    _glb_instances(header, meshes, bound, cancel)
    kept = {"asset": header.get("asset", {"version": "2.0"}), "buffers": header.get("buffers", []),
            "bufferViews": header.get("bufferViews", []),
            "accessors": [a if i in used else {"componentType": 5126, "type": "SCALAR", "count": 0}
                          for i, a in enumerate(accessors)],
            "meshes": [_kept_mesh(header["meshes"][i], prims) for i, prims in enumerate(meshes)]}
    for key in ("nodes", "scenes", "scene", "cameras"):
        if key in header:
            kept[key] = header[key]
    return _glb_pack(kept, binary)


def _kept_mesh(mesh: dict, primitives: list) -> dict:
    kept = {"primitives": primitives}
    if isinstance(mesh.get("name"), str):
        kept["name"] = mesh["name"]
    return kept


def _glb_chunks(data: bytes, bound: _Bound) -> tuple[dict, bytes]:
    if len(data) < 20:
        raise bound.error(f"not a GLB file ({len(data)} bytes)")
    magic, version, length = struct.unpack_from("<III", data, 0)
    if magic != _GLB_MAGIC or version != 2:
        raise bound.error("not a GLB 2.0 file (no glTF magic and version 2 in its header)")
    if length != len(data):
        raise bound.error(f"its header declares {length} bytes, but it has {len(data)}")
    json_length, json_type = struct.unpack_from("<II", data, 12)
    if json_type != _JSON_CHUNK or 20 + json_length > len(data):
        raise bound.error(f"the first chunk must be JSON within the file (declares {json_length} bytes)")
    if json_length > MAX_GLB_JSON_BYTES:
        raise MeshFileTooLarge(f"{bound.name!r}: declares a JSON chunk of {json_length} bytes, over the limit of "
                               f"{MAX_GLB_JSON_BYTES}")
    try:
        header = json.loads(data[20:20 + json_length], parse_constant=_refuse_constant)
    except ValueError as e:  # bad text, NaN, or an integer past Python's digit limit
        raise bound.error(f"its JSON chunk is not valid JSON: {e}"[:300]) from None
    if not isinstance(header, dict):
        raise bound.error("its JSON chunk must be an object")
    binary = b""
    at = 20 + json_length
    if at + 8 <= len(data):
        bin_length, bin_type = struct.unpack_from("<II", data, at)
        if bin_type != _BIN_CHUNK or at + 8 + bin_length > len(data):
            raise bound.error(f"the second chunk must be BIN within the file (declares {bin_length} bytes)")
        binary = data[at + 8:at + 8 + bin_length]
    return header, binary


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not JSON")


def _natural(value, what: str, bound: _Bound, low: int = 0) -> int:
    if type(value) is not int or value < low:
        raise bound.error(f"{what}: expected an integer >= {low}, got {str(value)[:40]}")
    return value


def _glb_views(header: dict, binary: bytes, bound: _Bound) -> list[tuple[int, int]]:
    """(byteLength, byteStride or 0) of each bufferView, each checked to lie in the BIN chunk."""
    buffers = header.get("buffers", [])
    if not isinstance(buffers, list):
        raise bound.error("buffers: expected a list")
    for i, b in enumerate(buffers):
        if not isinstance(b, dict) or "uri" in b or i > 0:
            raise bound.error(f"buffers[{i}]: only the GLB's own BIN chunk is read, never a uri")
        if _natural(b.get("byteLength"), f"buffers[{i}].byteLength", bound) > len(binary):
            raise bound.error(f"buffers[{i}]: declares {b['byteLength']} bytes, the BIN chunk has {len(binary)}")
    views = []
    for i, v in enumerate(header.get("bufferViews", [])):
        at = f"bufferViews[{i}]"
        if not isinstance(v, dict):
            raise bound.error(f"{at}: expected an object")
        if _natural(v.get("buffer"), f"{at}.buffer", bound) >= len(buffers):
            raise bound.error(f"{at}.buffer: no buffer {v['buffer']}")
        offset = _natural(v.get("byteOffset", 0), f"{at}.byteOffset", bound)
        length = _natural(v.get("byteLength"), f"{at}.byteLength", bound)
        stride = _natural(v.get("byteStride", 0), f"{at}.byteStride", bound)
        if offset + length > buffers[v["buffer"]]["byteLength"]:
            raise bound.error(f"{at}: bytes {offset} .. {offset + length} lie past its buffer")
        views.append((length, stride))
    return views


def _glb_accessor(accessors: list, index, views: list, bound: _Bound, used: set, limit) -> int:
    """The count of accessor `index`, after checking its data lies in its view and `limit` allows it."""
    at = f"accessors[{index}]"
    if type(index) is not int or not 0 <= index < len(accessors) or not isinstance(accessors[index], dict):
        raise bound.error(f"{at}: no such accessor")
    a = accessors[index]
    count = _natural(a.get("count"), f"{at}.count", bound, 1)
    limit(count)  # before anything of that size exists
    size = _COMPONENT_BYTES.get(a.get("componentType"))
    width = _TYPE_WIDTH.get(a.get("type"))
    if size is None or width is None:
        raise bound.error(f"{at}: unknown componentType {a.get('componentType')!r} or type {a.get('type')!r}")
    item = size * width
    if "bufferView" in a:
        view = _natural(a["bufferView"], f"{at}.bufferView", bound)
        if view >= len(views):
            raise bound.error(f"{at}.bufferView: no bufferView {view}")
        length, stride = views[view]
        offset = _natural(a.get("byteOffset", 0), f"{at}.byteOffset", bound)
        end = offset + (count - 1) * (stride or item) + item
        if end > length:
            raise bound.error(f"{at}: declares {count} items, {end} bytes, in a bufferView of {length}")
    if "sparse" in a:  # trimesh reads the dense part only; the sparse one's sizes are checked still
        _glb_sparse(a["sparse"], count, views, at, bound)
    used.add(index)
    return count


def _glb_sparse(sparse, count: int, views: list, at: str, bound: _Bound) -> None:
    if not isinstance(sparse, dict):
        raise bound.error(f"{at}.sparse: expected an object")
    n = _natural(sparse.get("count"), f"{at}.sparse.count", bound, 1)
    if n > count:
        raise bound.error(f"{at}.sparse.count: {n} values for {count} items")
    for part in ("indices", "values"):
        p = sparse.get(part)
        if not isinstance(p, dict) or _natural(p.get("bufferView"), f"{at}.sparse.{part}.bufferView", bound) >= len(views):
            raise bound.error(f"{at}.sparse.{part}: expected an object with an existing bufferView")
        offset = _natural(p.get("byteOffset", 0), f"{at}.sparse.{part}.byteOffset", bound)
        if offset + n > views[p["bufferView"]][0]:  # a byte each at the least
            raise bound.error(f"{at}.sparse.{part}: {n} items lie past its bufferView")


def _glb_meshes(header: dict, accessors: list, views: list, used: set, bound: _Bound) -> list[list[dict]]:
    """Each mesh's triangle primitives, reduced to POSITION, NORMAL and indices, with their
    triangle and vertex counts checked (kept in "_triangles", "_vertices")."""
    meshes = header.get("meshes", [])
    if not isinstance(meshes, list):
        raise bound.error("meshes: expected a list")
    out = []
    for i, m in enumerate(meshes):
        prims = m.get("primitives") if isinstance(m, dict) else None
        if not isinstance(prims, list):
            raise bound.error(f"meshes[{i}].primitives: expected a list")
        kept = []
        for j, p in enumerate(prims):
            at = f"meshes[{i}].primitives[{j}]"
            attributes = p.get("attributes") if isinstance(p, dict) else None
            mode = p.get("mode", _TRIANGLES) if isinstance(p, dict) else None
            if not isinstance(attributes, dict) or "POSITION" not in attributes:
                raise bound.error(f"{at}: expected attributes with a POSITION")
            if mode in _SKIPPED_MODES:
                continue
            if mode not in _SURFACE_MODES:
                raise bound.error(f"{at}.mode: {str(mode)[:20]} is no primitive mode")
            n = _glb_accessor(accessors, attributes["POSITION"], views, bound, used, bound.vertices)
            prim = {"attributes": {"POSITION": attributes["POSITION"]}, "mode": mode}
            if "NORMAL" in attributes:
                _glb_accessor(accessors, attributes["NORMAL"], views, bound, used, bound.vertices)
                prim["attributes"]["NORMAL"] = attributes["NORMAL"]
            corners = n
            if "indices" in p:
                corners = _glb_accessor(accessors, p["indices"], views, bound, used, lambda c: bound.triangles(c // 3))
                prim["indices"] = p["indices"]
            kept.append((prim, corners // 3 if mode == _TRIANGLES else max(0, corners - 2), n))
        out.append(kept)
    return out


def _glb_instances(header: dict, meshes: list, bound: _Bound, cancel) -> None:
    """The triangles and vertices of every placed mesh, summed over the scene graph's edges as
    trimesh walks them (each edge once), checked against the limits; strips the counts off."""
    nodes = header.get("nodes", [])
    if not isinstance(nodes, list) or len(nodes) > MAX_GLB_NODES:
        raise MeshFileTooLarge(f"{bound.name!r}: declares {len(nodes) if isinstance(nodes, list) else '?'} nodes, "
                               f"over the limit of {MAX_GLB_NODES}")
    triangles = vertices = 0
    edges = [(None, r) for r in _glb_roots(header, len(nodes), bound)]
    seen = set()
    while edges:
        edge = edges.pop()
        if edge in seen:
            continue
        seen.add(edge)
        if len(seen) % 1024 == 0:
            _check_cancel(cancel)
        node = nodes[edge[1]]
        if not isinstance(node, dict):
            raise bound.error(f"nodes[{edge[1]}]: expected an object")
        children = node.get("children", [])
        if not isinstance(children, list) or any(type(c) is not int or not 0 <= c < len(nodes) for c in children):
            raise bound.error(f"nodes[{edge[1]}].children: expected indices of nodes")
        edges.extend((edge[1], c) for c in children)
        if "mesh" in node and "camera" not in node:
            m = node["mesh"]
            if type(m) is not int or not 0 <= m < len(meshes):
                raise bound.error(f"nodes[{edge[1]}].mesh: no mesh {str(m)[:20]}")
            triangles += sum(t for _, t, _ in meshes[m])
            vertices += sum(v for _, _, v in meshes[m])
            bound.triangles(triangles)
            bound.vertices(vertices)
    for i, kept in enumerate(meshes):
        meshes[i] = [prim for prim, _, _ in kept]


def _glb_roots(header: dict, n_nodes: int, bound: _Bound) -> list[int]:
    scenes = header.get("scenes")
    if not scenes:
        return list(range(n_nodes))  # no scene: every node, as trimesh does
    if not isinstance(scenes, list) or not all(isinstance(s, dict) for s in scenes):
        raise bound.error("scenes: expected a list of objects")
    roots = [r for s in scenes for r in s.get("nodes", [])]
    if any(type(r) is not int or not 0 <= r < n_nodes for r in roots):
        raise bound.error("scenes[].nodes: expected indices of nodes")
    return roots


def _glb_pack(header: dict, binary: bytes) -> bytes:
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    chunks = struct.pack("<II", len(text), _JSON_CHUNK) + text
    if binary:
        padded = binary + b"\0" * (-len(binary) % 4)
        chunks += struct.pack("<II", len(padded), _BIN_CHUNK) + padded
    return struct.pack("<III", _GLB_MAGIC, 2, 12 + len(chunks)) + chunks
