"""openapi/openapi.json is the published API: generated from the app and kept in step."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest

import zraster
from zraster import openapi, schema

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = sorted((ROOT / "examples").glob("*.json"))


def test_checked_in_openapi_matches_the_app():
    checked_in = (ROOT / "openapi" / "openapi.json").read_text()
    assert checked_in == openapi.document(), "openapi/openapi.json drifted: run `make openapi`"


def test_routes_and_schemas_are_published():
    doc = json.loads(openapi.document())
    assert set(doc["paths"]) == {"/render", "/convert", "/convert/diagram", "/examples", "/healthz", "/version"}
    body = doc["paths"]["/render"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    assert body == {"$ref": "#/components/schemas/Scene"}
    assert set(doc["paths"]["/render"]["post"]["responses"]) >= {"200", "413", "415", "422"}
    assert doc["components"]["schemas"]["Scene"]["examples"]


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_files_satisfy_the_schema_and_load(path):
    doc = json.loads(path.read_text())
    jsonschema.validate(doc, schema.SCENE)
    zraster.load(doc)


@pytest.mark.parametrize("bad", [
    {"colour": [1, 0, 0]},
    {"width": 0},
    {"objects": [{"mesh": {"positions": [[0, 0, 0]], "triangles": [[0, 0, 0]]}, "primitive": {"type": "cube"}}]},
    {"lights": [{"type": "directional", "direction": [0, 0, 1], "position": [0, 0, 0]}]},
    {"render": {"samples": 3}},
])
def test_shape_errors_are_rejected_by_both_schema_and_model(bad):
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema.SCENE)
    with pytest.raises(zraster.SceneError):
        zraster.load(bad)


def test_convert_example_validates():
    for example in schema.CONVERT_REQUEST["examples"]:
        jsonschema.validate(example, schema.CONVERT_REQUEST)
