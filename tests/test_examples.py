"""The example scenes render, from Python and from the command line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import zraster

EXAMPLES = sorted((Path(__file__).resolve().parent.parent / "examples").glob("*.json"))


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_renders_from_the_cli_as_from_python(path, tmp_path):
    out = tmp_path / "out.png"
    run = subprocess.run([sys.executable, "-m", "zraster", "render", str(path), "-o", str(out)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    image = zraster.render(path)
    np.testing.assert_array_equal(zraster.decode(out.read_bytes()), image)
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 3  # a picture, not a flat fill


def test_pyramid_example_culls_its_back_faces():
    stats = zraster.render_result(Path(EXAMPLES[0].parent / "pyramid_back_faces.json")).stats
    assert stats.triangles_in == 6 and stats.triangles_culled >= 2


def test_shading_examples_differ_only_in_shading():
    flat, gouraud, phong = (zraster.render(EXAMPLES[0].parent / f"shading_{m}.json") for m in ("flat", "gouraud", "phong"))
    mask = (phong != phong[0, 0]).any(axis=-1)
    assert (flat != gouraud)[mask].any() and (gouraud != phong)[mask].any()
    np.testing.assert_array_equal(mask, (flat != flat[0, 0]).any(axis=-1))


def test_cli_render_formats_stats_and_errors(tmp_path):
    scene = EXAMPLES[0].parent / "shading_phong.json"
    for suffix, fmt in ((".exr", "exr"), (".tiff", "tiff")):
        out = tmp_path / f"x{suffix}"
        run = subprocess.run([sys.executable, "-m", "zraster", "render", str(scene), "-o", str(out), "--stats"],
                             capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        assert '"samples_shaded"' in run.stdout
        assert zraster.decode(out.read_bytes(), fmt).shape == (320, 320, 3)
    bad = tmp_path / "bad.json"
    bad.write_text('{"width": -1}')
    run = subprocess.run([sys.executable, "-m", "zraster", "render", str(bad), "-o", str(tmp_path / "b.png")],
                         capture_output=True, text=True)
    assert run.returncode == 1 and "width: must be 1 .. 32768" in run.stderr
    run = subprocess.run([sys.executable, "-m", "zraster", "render", str(scene), "-o", str(tmp_path / "b.bmp")],
                         capture_output=True, text=True)
    assert run.returncode == 2 and "cannot tell the format" in run.stderr


def test_cli_convert():
    run = subprocess.run([sys.executable, "-m", "zraster", "convert", "--from", "rgb", "--to", "yiq", "1", "0", "0",
                          "1", "1", "1"], capture_output=True, text=True)
    assert run.returncode == 0
    assert run.stdout.splitlines() == ["0.299 0.596 0.211", "1.0 0.0 0.0"]
    run = subprocess.run([sys.executable, "-m", "zraster", "convert", "--from", "rgb", "--to", "yiq", "1", "0"],
                         capture_output=True, text=True)
    assert run.returncode == 2 and "3 components" in run.stderr
