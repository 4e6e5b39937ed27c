"""JSON Schemas of the scene format and the conversion request, for the published API.

The core's reader (core/src/read.cpp) is what enforces the format; these schemas describe it to
clients and tools. tests/test_openapi.py checks that every example scene and the
repository's example files validate against them and load, and that bad scenes the
model rejects for their shape are rejected here too.
"""

from __future__ import annotations

import copy

NUMBER = {"type": "number"}
NONNEG = {"type": "number", "minimum": 0}


def _triple(item: dict) -> dict:
    return {"type": "array", "items": item, "minItems": 3, "maxItems": 3}


VEC3 = _triple(NUMBER)
RGB = _triple(NONNEG)
RGB_OR_NUMBER = {"oneOf": [NONNEG, RGB]}
ROW4 = {"type": "array", "items": NUMBER, "minItems": 4, "maxItems": 4}
MATRIX = {"type": "array", "items": ROW4, "minItems": 4, "maxItems": 4,
          "description": "4x4 row-major affine matrix; the last row is [0, 0, 0, 1]"}


def _closed(properties: dict, required=(), **extra) -> dict:
    out = {"type": "object", "properties": properties, "additionalProperties": False}
    if required:
        out["required"] = list(required)
    out.update(extra)
    return out


def _primitive(kind: str, **fields) -> dict:
    return _closed({"type": {"const": kind}, **fields}, required=("type",))


POSITIVE = {"type": "number", "exclusiveMinimum": 0}


def _binary(dtypes: list[str]) -> dict:
    return _closed({"dtype": {"enum": dtypes},
                    "shape": {"type": "array", "items": {"type": "integer", "minimum": 0}, "minItems": 2, "maxItems": 2},
                    "base64": {"type": "string", "contentEncoding": "base64"}},
                   required=("dtype", "shape", "base64"),
                   description="N x 3 little-endian array as base64: no JSON number parsing for big meshes")


INDEX_DTYPES = ["uint32", "int32", "uint64", "int64"]
ROWS = {"oneOf": [{"type": "array", "items": VEC3}, _binary(["float32", "float64", *INDEX_DTYPES])]}
INDEX_ROWS = {"oneOf": [{"type": "array", "items": _triple({"type": "integer", "minimum": 0})}, _binary(INDEX_DTYPES)]}
MESH = {"oneOf": [
    _closed({"positions": ROWS, "triangles": INDEX_ROWS,
             "normals": {"oneOf": [*ROWS["oneOf"], {"type": "null", "description": "none: derived from the faces"}]}},
            required=("positions", "triangles")),
    _closed({"file": {"type": "string", "pattern": r"\.(obj|stl|ply|glb)$",
                      "description": "a mesh file sent as a multipart part of this name (CLI: beside the scene file)"}},
            required=("file",)),
]}

SCENE_EXAMPLE = {
    "width": 640, "height": 480,
    "background": [0.05, 0.05, 0.08],
    "camera": {"projection": "perspective", "eye": [0, 1.5, 5], "target": [0, 0, 0], "up": [0, 1, 0],
               "fov_y_deg": 45, "near": 0.1, "far": 100},
    "ambient": [0.2, 0.2, 0.2],
    "lights": [{"type": "point", "position": [4, 6, 5], "intensity": [1, 1, 1]},
               {"type": "directional", "direction": [-1, -1, -0.5], "intensity": 0.4}],
    "objects": [
        {"mesh": {"positions": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "triangles": [[0, 1, 2]],
                  "normals": [[0, 0, 1], [0, 0, 1], [0, 0, 1]]},
         "transform": {"translate": [0, 0, 0], "rotate_deg": [0, 30, 0], "scale": [1, 1, 1]},
         "material": {"color": [0.9, 0.2, 0.2], "ka": 0.3, "kd": 0.7, "ks": 0.5, "ns": 64}},
        {"primitive": {"type": "sphere", "radius": 1, "segments": 48, "rings": 24},
         "material": {"color": [0.2, 0.4, 0.9]}},
    ],
    "render": {"cull": "back", "shading": "phong", "specular": "blinn", "samples": 1, "encoding": "linear"},
}

SCENE = _closed({
    "width": {"type": "integer", "minimum": 1, "default": 512},
    "height": {"type": "integer", "minimum": 1, "default": 512},
    "background": _triple({"type": "number", "minimum": 0, "maximum": 1}),
    "camera": _closed({
        "projection": {"enum": ["perspective", "orthographic"], "default": "perspective"},
        "eye": VEC3, "target": VEC3, "up": VEC3,
        "fov_y_deg": {"type": "number", "exclusiveMinimum": 0, "exclusiveMaximum": 180, "default": 45},
        "ortho_height": {**POSITIVE, "default": 2},
        "near": {**POSITIVE, "default": 0.1},
        "far": {**POSITIVE, "default": 100},
    }),
    "ambient": RGB_OR_NUMBER,
    "lights": {"type": "array", "items": {"oneOf": [
        _closed({"type": {"const": "point"}, "position": VEC3, "intensity": RGB_OR_NUMBER},
                required=("type", "position")),
        _closed({"type": {"const": "directional"}, "direction": VEC3, "intensity": RGB_OR_NUMBER},
                required=("type", "direction")),
        _closed({"type": {"const": "area"}, "position": VEC3, "u": VEC3, "v": VEC3,
                 "samples": {"type": "array", "items": {"type": "integer", "minimum": 1, "maximum": 1024},
                             "minItems": 2, "maxItems": 2},
                 "intensity": RGB_OR_NUMBER},
                required=("type", "position", "u")),
    ]}},
    "objects": {"type": "array", "items": _closed({
        "mesh": {"oneOf": [*MESH["oneOf"], {"type": "string", "description": "the name of an entry of meshes"}]},
        "primitive": {"oneOf": [
            _primitive("cube", size=POSITIVE),
            _primitive("sphere", radius=POSITIVE,
                       segments={"type": "integer", "minimum": 3, "maximum": 4096},
                       rings={"type": "integer", "minimum": 2, "maximum": 4096}),
            _primitive("pyramid", base=POSITIVE, height=POSITIVE),
            _primitive("plane", size=POSITIVE),
        ]},
        "transform": {"oneOf": [
            MATRIX,
            _closed({"matrix": MATRIX}, required=("matrix",)),
            _closed({"translate": VEC3, "rotate_deg": VEC3,
                     "scale": {"oneOf": [NUMBER, VEC3]}}),
        ]},
        "material": _closed({"color": RGB, "ka": NONNEG, "kd": NONNEG, "ks": NONNEG, "ns": NONNEG}),
    }, oneOf=[{"required": ["mesh"]}, {"required": ["primitive"]}])},
    "meshes": {"type": "object", "additionalProperties": MESH,
               "description": "named meshes, each placed by the objects that name it: read and checked once"},
    "render": _closed({
        "cull": {"enum": ["back", "front", "none"]},
        "shading": {"enum": ["phong", "gouraud", "flat"]},
        "specular": {"enum": ["blinn", "phong"]},
        "samples": {"enum": [1, 4, 16]},
        "encoding": {"enum": ["linear", "srgb"]},
        "depth": {"enum": ["plane", "incremental"],
                  "description": "zraster's addition: per-sample plane evaluation or the lecture's incremental z' = z - A/C"},
    }),
}, title="Scene", description="The zraster scene format, version 1.1 (docs/scene-format.md).",
    examples=[SCENE_EXAMPLE])

SPACE_NAMES = ["rgb", "srgb", "xyz", "xyy", "yiq", "cmy", "cmyk", "hsv", "hls", "lab", "wavelength", "dominant"]

CONVERT_REQUEST = _closed({
    "from": {"enum": [s for s in SPACE_NAMES if s != "dominant"]},
    "to": {"enum": [s for s in SPACE_NAMES if s != "wavelength"]},
    "values": {"type": "array", "items": {"type": "array", "items": NUMBER, "minItems": 1, "maxItems": 4}},
}, required=("from", "to", "values"), title="ConvertRequest",
    examples=[{"from": "rgb", "to": "yiq", "values": [[1, 0, 0], [1, 1, 1]]}])

DIAGRAM_REQUEST = _closed({
    "from": {"enum": [s for s in SPACE_NAMES if s != "dominant"]},
    "values": CONVERT_REQUEST["properties"]["values"],
}, required=("from", "values"), title="DiagramRequest",
    examples=[{"from": "rgb", "values": [[1, 0.5, 0], [0.2, 0.6, 1]]}])

CONVERT_RESPONSE = _closed({"values": {"type": "array", "items": {"type": "array", "items": NUMBER}}},
                           required=("values",), title="ConvertResponse")

ERROR = _closed({
    "error": {"type": "string", "description": "invalid_scene, invalid_request, too_large, unsupported_media_type, busy, render_timeout, no_memory"},
    "field": {"type": "string", "description": "JSON path of the culprit, when there is one"},
    "message": {"type": "string"},
}, required=("error", "message"), title="Error")


def components() -> dict:
    return copy.deepcopy({"Scene": SCENE, "ConvertRequest": CONVERT_REQUEST, "DiagramRequest": DIAGRAM_REQUEST,
                          "ConvertResponse": CONVERT_RESPONSE, "Error": ERROR})
