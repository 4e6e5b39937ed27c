"""The benchmark scripts run and report what they promise (smoke runs, no timing asserted)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import zraster
from bench import speed, sweep

ROOT = Path(__file__).resolve().parent.parent


def run(*args: str) -> str:
    out = subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_accuracy_benchmark_writes_table_and_plot(tmp_path):
    text = run("bench.accuracy", "--quick", "--out", str(tmp_path))
    assert "| curved: two spheres | incremental | 16 |" in text
    assert "smallest separation" in text
    report = (tmp_path / "accuracy.md").read_text()
    assert "python -m bench.accuracy --quick" in report
    assert (tmp_path / "images" / "accuracy.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_color_benchmark_prints_rates_and_agreement():
    text = run("bench.color_speed", "20000")
    assert "M colors/s" in text and "max |difference|" in text


def test_cold_benchmark_times_each_step_of_a_cold_frame_and_pairs_two_builds(tmp_path):
    package = Path(zraster.__file__).parent
    (tmp_path / "zraster").symlink_to(package, target_is_directory=True)  # the same build, found through --against
    out = subprocess.run([sys.executable, "-m", "bench.cold", "--quick", "--runs", "1", "--against", str(tmp_path)],
                         cwd=ROOT, capture_output=True, text=True, timeout=300, env=dict(os.environ, TMPDIR=str(tmp_path)))
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert "base scene of bench.sweep at 480x270" in text
    for build in ("this", "against"):
        line = next(line for line in text.splitlines() if line.startswith(build + ":"))
        assert all(step in line for step in ("import zraster", "load(dict)", "first render", "import + render(dict)"))
    assert "this / against, paired medians:" in text


# The sweep's scenes, generated as the sweep generates them (its timing is not run here).

SWEEP_POINTS = sweep.points()


@pytest.mark.parametrize("knob, label, point", SWEEP_POINTS, ids=[f"{k}: {l}" for k, l, _ in SWEEP_POINTS])
def test_sweep_scene_is_the_scene_its_knob_names(knob, label, point):
    doc = sweep.scene(point, 96, 54)
    scene = zraster.load(doc)
    gx, gy = point.grid
    assert len(scene.objects) == gx * gy * point.layers
    assert scene.triangle_count == len(scene.objects) * 2 * point.quads ** 2
    assert len({o.material for o in scene.objects}) == min(point.materials, len(scene.objects))
    assert len(scene.lights) == point.lights and {light.type for light in scene.lights} == {point.light}
    assert (scene.render.samples, scene.render.encoding) == (point.samples, point.encoding)
    if point.meshes == "shared":
        assert list(doc["meshes"]) == ["tile"] and {o["mesh"] for o in doc["objects"]} == {"tile"}
    # the wall covers the share of the screen it is meant to (its tiles' tilts leave a few gaps)
    empty = zraster.render(dict(doc, objects=[]))
    covered = float((zraster.render(scene) != empty).any(axis=-1).mean())
    assert point.coverage * 0.85 <= covered <= min(1.0, point.coverage * 1.15)


def test_sweep_knobs_each_change_only_their_own_fields_of_the_base():
    own = {"materials": {"materials"}, "screen coverage": {"coverage"}, "overdraw": {"layers"},
           "triangle size": {"grid", "quads"}, "transforms": {"transform"}, "meshes": {"meshes"},
           "lights": {"light", "lights"}, "samples": {"samples"}, "encoding": {"encoding"}}
    assert set(sweep.knobs()) == set(own)
    for knob, points in sweep.knobs().items():
        changed = {name for _, p in points for name in sweep.Point.__dataclass_fields__
                   if getattr(p, name) != getattr(sweep.BASE, name)}
        assert changed == own[knob], knob
        assert any(p == sweep.BASE for _, p in points), knob  # the base is a point of every knob


def test_sweep_writes_or_replaces_its_section_at_the_end(tmp_path):
    path = tmp_path / "performance.md"
    path.write_text("# Performance\n\nthe speed tables\n")
    sweep.write_section(path, f"{sweep.SECTION}\n\nfirst\n")
    sweep.write_section(path, f"{sweep.SECTION}\n\nsecond\n")
    assert path.read_text() == f"# Performance\n\nthe speed tables\n\n{sweep.SECTION}\n\nsecond\n"


def test_llvmpipe_is_given_an_area_light_as_its_grid_of_points():
    scene = zraster.load({"lights": [{"type": "area", "position": [0, 0, 4], "u": [2, 0, 0], "v": [0, 1, 0],
                                      "samples": [2, 3], "intensity": 0.6}]})
    points = speed.light_points(scene.lights[0])
    assert len(points) == 6
    assert np.allclose([p for p, _ in points], [[x, y, 4] for x in (-0.5, 0.5) for y in (-1 / 3, 0, 1 / 3)])
    assert np.allclose(sum(np.asarray(share) for _, share in points), 0.6)


def test_sweep_matrix_is_the_scene_formats_translate_rotate_scale():
    trs = {"translate": [1, 2, 3], "rotate_deg": [10, -20, 30], "scale": [2, 3, 4]}
    by_trs = zraster.load({"objects": [{"primitive": {"type": "cube"}, "transform": trs}]}).objects[0].matrix
    assert np.allclose(sweep.trs_matrix(trs["translate"], trs["rotate_deg"], trs["scale"]), by_trs)
