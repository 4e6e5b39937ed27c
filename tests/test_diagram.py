"""The chromaticity diagram: the gamut triangle's corners are drawn at the sRGB primaries' xy."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from fastapi.testclient import TestClient

import zraster
from zraster.app import create_app
from zraster.diagram import SIZE_PX, pixel_of


def near(image, col, row, color, radius=3):
    patch = image[int(row) - radius:int(row) + radius + 1, int(col) - radius:int(col) + radius + 1, :3].astype(int)
    return (np.abs(patch - np.array(color)).max(axis=-1) <= 40).any()


def test_gamut_corners_sit_at_the_srgb_primaries():
    r = TestClient(create_app()).post("/convert/diagram", json={"from": "rgb", "values": [[1, 0.5, 0]]})
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    image = zraster.decode(r.content)
    assert image.shape[:2] == (SIZE_PX, SIZE_PX)
    for x, y in ((0.64, 0.33), (0.30, 0.60), (0.15, 0.06)):  # IEC 61966-2-1 primaries
        assert near(image, *pixel_of(x, y), (255, 0, 255))
    assert not near(image, *pixel_of(0.45, 0.15), (255, 0, 255), radius=2)  # inside the triangle: no edge
    x, y = zraster.convert([1, 0.5, 0], "rgb", "xyy")[:2]
    assert near(image, *pixel_of(x, y), (31, 119, 180))  # the posted color


def test_diagram_errors_and_cli(tmp_path):
    client = TestClient(create_app())
    r = client.post("/convert/diagram", json={"from": "rgb", "values": [[1, 0]]})
    assert r.status_code == 422 and "3 components" in r.json()["message"]
    assert client.post("/convert/diagram", json={"values": []}).json()["field"] == "from"
    out = tmp_path / "d.png"
    run = subprocess.run([sys.executable, "-m", "zraster", "diagram", "-o", str(out), "0.2", "0.6", "1"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert zraster.decode(out.read_bytes()).shape[:2] == (SIZE_PX, SIZE_PX)
