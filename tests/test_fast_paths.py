"""The fast paths change no bit: SIMD copies of the lighting, workspaces, spheres placed by radius, a cold import."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import zraster
from zraster import _core
from zraster.render import _pack

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = int(os.environ.get("ZRASTER_STRESS_EXAMPLES", "25"))


def available_paths() -> list[str]:
    """The SIMD paths this CPU can run; "baseline" always."""
    doc = {"width": 4, "height": 4}
    paths = []
    for simd in ("baseline", "avx2", "avx512"):
        try:
            assert zraster.render_result(doc, simd=simd).stats.simd == simd
            paths.append(simd)
        except zraster.SceneError as e:
            assert "this CPU has no" in str(e)
    return paths


PATHS = available_paths()


def lit_mesh(seed: int, specular: str, projection: str, samples: int, shading: str = "phong") -> dict:
    rng = np.random.default_rng(seed)  # an odd seed views the mesh from outside, an even one from within it:
    positions = rng.uniform(-1, 1, (40, 3))  # vertices behind the near plane are clipped, not projected
    normals = rng.normal(size=(40, 3))
    normals[::7] = 0  # zero normals: ambient only
    normals[3] *= 1e-200  # tiny, but a direction
    triangles = rng.integers(0, 40, (80, 3))
    lights = [{"type": "point", "position": rng.uniform(-3, 3, 3).tolist(), "intensity": rng.uniform(0, 1, 3).tolist()},
              {"type": "directional", "direction": rng.normal(size=3).tolist()},
              {"type": "area", "position": [0, 3, 1], "u": [1, 0, 0], "v": [0, 0, 1], "samples": [2, 3]}]
    material = {"color": rng.uniform(0, 1, 3).tolist(), "ka": 0.3, "kd": 0.8,
                "ks": float(rng.choice([0.0, 0.6])), "ns": float(rng.choice([0.0, 1.0, 17.0, 12.75, 300.0]))}
    return {"width": 37, "height": 23, "ambient": 0.25, "lights": lights,
            "camera": {"projection": projection, "eye": [0.3, 0.2, 3 if seed % 2 else 0.4], "ortho_height": 3},
            "objects": [{"mesh": {"positions": positions, "normals": normals, "triangles": triangles},
                         "material": material}],
            "render": {"cull": "none", "specular": specular, "samples": samples, "shading": shading}}


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=os.environ.get("ZRASTER_STRESS_RANDOM") is None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["blinn", "phong"]), st.sampled_from(["perspective", "orthographic"]),
       st.sampled_from([1, 4]), st.sampled_from(["phong", "gouraud", "flat"]))
def test_every_simd_path_gives_the_same_bits(seed, specular, projection, samples, shading):
    # Vertices are transformed, and Phong samples, Gouraud vertices and flat faces lit, in the SIMD lanes.
    doc = lit_mesh(seed, specular, projection, samples, shading)
    base = zraster.render_result(doc, linear=True, depth=True, simd="baseline")
    assert base.stats.specular_evaluations <= base.stats.lighting_evaluations * base.stats.lights_expanded
    for simd in PATHS:
        other = zraster.render_result(doc, linear=True, depth=True, simd=simd, threads=2)
        np.testing.assert_array_equal(base.linear, other.linear)
        np.testing.assert_array_equal(base.depth, other.depth)
        np.testing.assert_array_equal(base.image, other.image)
        assert other.stats.lighting_evaluations == base.stats.lighting_evaluations
        assert other.stats.specular_evaluations == base.stats.specular_evaluations


def test_a_big_mesh_without_normals_is_the_same_on_any_number_of_threads():
    # Enough vertices that the face-normal sums split between workers and the vertex array
    # (over 16 MB) is written with streaming stores into a workspace's memory and with plain
    # ones into fresh memory, indices shuffled so that every block of faces reaches into
    # every worker's range.
    n = 380
    xs = np.linspace(-1.5, 1.5, n)
    X, Y = np.meshgrid(xs, xs)
    positions = np.c_[X.ravel(), Y.ravel(), 0.2 * np.sin(3 * X.ravel()) * np.cos(2 * Y.ravel())]
    a = (np.arange(n - 1)[None, :] + n * np.arange(n - 1)[:, None]).ravel()
    triangles = np.concatenate([np.c_[a, a + 1, a + n + 1], np.c_[a, a + n + 1, a + n]])
    order = np.random.default_rng(7).permutation(len(positions))
    triangles = np.argsort(order)[triangles]  # the same mesh, its vertices renumbered
    positions = positions[order]
    doc = {"width": 160, "height": 120, "ambient": 0.1, "camera": {"eye": [0, -2.5, 2.5]},
           "lights": [{"type": "point", "position": [2, -2, 3]}],
           "objects": [{"mesh": {"positions": positions, "triangles": triangles}, "material": {"ks": 0.5, "ns": 30}}]}
    first = zraster.render_result(doc, linear=True, threads=1)
    assert first.stats.samples_shaded > 10_000
    for threads in (2, 3, 5):
        np.testing.assert_array_equal(zraster.render_result(doc, linear=True, threads=threads).linear, first.linear)


def test_the_band_buffers_held_depend_on_the_workers_and_not_on_which_band_each_took():
    # 40 rows are bands of 16, 16 and 8 rows; one triangle lies in the short last band, the other in the first
    def scene(y: float) -> dict:
        return {"width": 64, "height": 40, "camera": {"projection": "orthographic"}, "ambient": 1,
                "objects": [{"mesh": {"positions": [[-0.5, y, 0], [0.5, y, 0], [0, y + 0.2, 0]],
                                      "triangles": [[0, 1, 2]]}}]}
    low, high = scene(-0.9), scene(0.7)
    drawn = [np.flatnonzero(zraster.render_result(d).image.any(axis=(1, 2))) for d in (low, high)]
    assert drawn[0].min() >= 32 and drawn[1].max() < 16
    one = {name: zraster.render_result(d, threads=1).stats.memory_bands for name, d in (("low", low), ("high", high))}
    assert one["low"] == one["high"] > 0
    for d in (low, high):  # whichever worker drew the one band, each holds a band's buffers
        assert {zraster.render_result(d, threads=2).stats.memory_bands for _ in range(20)} == {2 * one["low"]}


def test_the_widest_path_is_the_default_and_unknown_ones_are_refused():
    assert zraster.render_result({"width": 4, "height": 4}).stats.simd == PATHS[-1]
    with pytest.raises(ValueError, match="simd: expected one of auto, baseline, avx2, avx512"):
        zraster.render_result({"width": 4, "height": 4}, simd="sse9")
    with pytest.raises(ValueError, match="simd: expected one of"):
        zraster.render_result({"width": 4, "height": 4}, simd=["avx2"])


# ---- workspaces ---------------------------------------------------------------

def test_each_object_reaches_the_core_with_its_own_arrays_matrix_and_material():
    # Objects differing in every field, three sharing the cube's arrays: what zr_render reads, field by field.
    rng = np.random.default_rng(5)
    mesh = {"positions": rng.normal(size=(7, 3)), "normals": rng.normal(size=(7, 3)),
            "triangles": rng.integers(0, 7, (4, 3)).astype(np.uint32)}
    doc = {"objects": [{"mesh": mesh, "transform": {"rotate_deg": [10, 20, 30], "scale": [1, 2, 3]},
                        "material": {"color": [0.1, 0.2, 0.3], "ka": 0.4, "kd": 0.5, "ks": 0.6, "ns": 7}},
                       {"mesh": dict(mesh, normals=None)},
                       *({"primitive": {"type": "cube", "size": 1}, "transform": {"translate": [x, -x, 2 * x]},
                          "material": {"ks": x}} for x in (1, 2, 3))]}
    scene = zraster.load(doc)
    ffi = _core.ffi
    packed = _pack(scene, 1, None)
    assert packed.n_objects == 5
    address = lambda a: int(ffi.cast("uintptr_t", ffi.from_buffer(a)))  # noqa: E731
    for c, o in zip(packed.objects[0:5], scene.objects):
        assert int(ffi.cast("uintptr_t", c.positions)) == address(o.positions)
        assert int(ffi.cast("uintptr_t", c.triangles)) == address(o.triangles)
        assert c.normals == ffi.NULL if o.normals is None else int(ffi.cast("uintptr_t", c.normals)) == address(o.normals)
        assert (c.n_positions, c.n_triangles) == (len(o.positions), len(o.triangles))
        assert list(c.matrix) == o.matrix.ravel().tolist()
        m = o.material
        assert (list(c.material.color), c.material.ka, c.material.kd, c.material.ks, c.material.ns) == \
            (list(m.color), m.ka, m.kd, m.ks, m.ns)
        assert c.convex == int(o.convex)
    assert scene.objects[2].positions is scene.objects[4].positions and packed.objects[2].positions == packed.objects[4].positions
    assert [o.convex for o in scene.objects] == [False, False, True, True, True]


def raw_render(scene: zraster.Scene, workspace) -> tuple[int, str, np.ndarray]:
    """zr_render straight through cffi, with the workspace given (or ffi.NULL)."""
    ffi, lib = _core.ffi, _core.lib
    packed = _pack(scene, 1, None)
    packed.workspace = workspace
    image = np.zeros((scene.height, scene.width, 3), np.uint8)
    target = ffi.new("zr_target *")
    target.rgb8 = ffi.from_buffer("uint8_t[]", image, require_writable=True)
    err = ffi.new("zr_error *")
    status = lib.zr_render(packed, target, ffi.NULL, err)
    return status, ffi.string(err.message).decode(), image


def new_workspace(max_bytes: int):
    ffi, lib = _core.ffi, _core.lib
    out, err = ffi.new("zr_workspace **"), ffi.new("zr_error *")
    _core.check(lib.zr_workspace_new(max_bytes, out, err), err)
    return ffi.gc(out[0], lib.zr_workspace_free)


def test_a_workspace_carries_no_state_from_one_render_to_the_next():
    gouraud, flat = lit_mesh(2, "phong", "orthographic", 4), lit_mesh(3, "blinn", "perspective", 1)
    gouraud["render"]["shading"], flat["render"]["shading"] = "gouraud", "flat"
    scenes = [lit_mesh(1, "blinn", "perspective", 1), gouraud, {"width": 9, "height": 5}, flat,
              lit_mesh(1, "blinn", "perspective", 1)]
    loaded = [zraster.load(d) for d in scenes]
    fresh = [raw_render(s, _core.ffi.NULL)[2] for s in loaded]
    for kept in (0, 1 << 30):  # freed after each render, or kept
        workspace = new_workspace(kept)
        for scene, expected in zip(loaded, fresh):
            status, message, image = raw_render(scene, workspace)
            assert status == _core.lib.ZR_OK, message
            np.testing.assert_array_equal(image, expected)


def test_a_workspace_serves_one_render_at_a_time():
    big = zraster.load({"width": 640, "height": 480, "lights": [{"type": "point", "position": [1, 2, 3]}],
                        "objects": [{"primitive": {"type": "sphere", "segments": 400, "rings": 300}}]})
    small = zraster.load({"width": 8, "height": 8, "objects": [{"primitive": {"type": "cube"}}]})
    expected = raw_render(small, _core.ffi.NULL)[2]
    workspace = new_workspace(1 << 30)
    done = threading.Event()
    outcomes = []

    def other():
        while not done.is_set():
            status, message, image = raw_render(small, workspace)
            outcomes.append(status == _core.lib.ZR_OK and np.array_equal(image, expected)
                            or (status == _core.lib.ZR_INVALID and message == "workspace: in use by another render"))
            if status == _core.lib.ZR_INVALID:
                outcomes.append("refused")

    thread = threading.Thread(target=other)
    thread.start()
    try:
        while True:  # until the big render has held the workspace once
            status, message, _ = raw_render(big, workspace)
            if status == _core.lib.ZR_OK:
                break
            assert message == "workspace: in use by another render"
    finally:
        done.set()
        thread.join()
    assert "refused" in outcomes  # the small renders ran while the big one held it ...
    assert all(o for o in outcomes)  # ... and every one was either refused or right


# ---- spheres ---------------------------------------------------------

@pytest.mark.parametrize("radius", [1.0, 0.2, 0.37, 3.3e5, 1e-3, 1e-120, 1e120])
def test_every_sphere_is_the_cores_unit_sphere_placed_by_its_radius(radius):
    """Spheres share one mesh, the core's unit sphere, with the radius in the model matrix;
    where radius^3 would take the matrix out of what can be inverted, the positions are the
    core's own sphere of that radius instead. Either way the world has the same vertices."""
    from zraster.scene import primitive_mesh
    transform = {"translate": [1, 2, 3], "rotate_deg": [10, 20, 30], "scale": [1, 2, 0.5]}
    sphere = {"primitive": {"type": "sphere", "radius": radius, "segments": 40, "rings": 26}, "transform": transform}
    triangle = {"mesh": {"positions": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "triangles": [[0, 1, 2]]}, "transform": transform}
    # the second sphere, from the mesh the first one built, and a mesh under the same transform
    loaded, plain = zraster.load({"objects": [sphere, sphere, triangle]}).objects[1:]
    unit, core = primitive_mesh(1, (1.0, 40.0, 26.0)), primitive_mesh(1, (radius, 40.0, 26.0))
    np.testing.assert_array_equal(loaded.triangles, unit[1])
    np.testing.assert_array_equal(loaded.normals, unit[2])
    if 1e-90 < radius < 1e90:
        np.testing.assert_array_equal(loaded.positions, unit[0])
        np.testing.assert_array_equal(loaded.matrix[:3, :3], plain.matrix[:3, :3] * radius)
        np.testing.assert_array_equal(loaded.matrix[:, 3], plain.matrix[:, 3])
    else:
        np.testing.assert_array_equal(loaded.positions, core[0])
        np.testing.assert_array_equal(loaded.matrix, plain.matrix)
    world = loaded.positions @ loaded.matrix[:3, :3].T + loaded.matrix[:3, 3]
    np.testing.assert_allclose(world, core[0] @ plain.matrix[:3, :3].T + plain.matrix[:3, 3],
                               rtol=1e-14, atol=1e-14 * max(1.0, radius))


def test_a_spheres_radius_can_make_up_for_its_scale():
    """A scale of 1e-150 alone leaves a matrix with no inverse in doubles (its determinant
    underflows), and is refused; a sphere of radius 1e150 under it is the unit sphere at
    scale 1, and is drawn where the unit sphere is."""
    def doc(radius, scale):
        return {"width": 32, "height": 24, "camera": {"eye": [0, 0, 4]}, "lights": [{"type": "point", "position": [2, 2, 5]}],
                "objects": [{"primitive": {"type": "sphere", "radius": radius}, "transform": {"scale": scale}}]}
    with pytest.raises(zraster.SceneError, match=r"objects\[0\]\.transform: the model matrix is singular"):
        zraster.load(doc(1.0, 1e-150))
    big = zraster.render(doc(1e150, 1e-150))
    assert (big != 0).any()
    np.testing.assert_array_equal(big, zraster.render(doc(1.0, 1.0)))


def test_spheres_of_every_radius_share_one_mesh():
    doc = {"objects": [{"primitive": {"type": "sphere", "radius": r}} for r in (0.5, 1.0, 2.0)]}
    a, b, c = zraster.load(doc).objects
    assert a.positions is b.positions is c.positions and a.normals is b.normals
    assert [o.matrix[0, 0] for o in (a, b, c)] == [0.5, 1.0, 2.0]


def test_import_needs_no_c_parser_no_package_metadata_no_dataclasses_and_no_threading():
    modules = ('pycparser', 'importlib.metadata', 'OpenImageIO', 'dataclasses', 'threading')  # each costs 0.5 ms or more
    code = f"import sys, zraster; print(sorted(m for m in {modules!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd="/")
    assert out.stdout.strip() == "[]"


def test_one_version_for_the_package_the_core_and_the_build():
    pyproject = re.search(r'^version = "([^"]+)"', (ROOT / "pyproject.toml").read_text(), re.M).group(1)
    cmake = re.search(r"project\(zraster VERSION (\S+)", (ROOT / "CMakeLists.txt").read_text()).group(1)
    assert zraster.__version__ == zraster.CORE_VERSION == pyproject == cmake


# ---- encoding rows while the rest renders ---------------------------------------------

def test_rows_reach_on_rows_once_each_top_to_bottom():
    doc = dict(lit_mesh(5, "blinn", "perspective", 4), width=61, height=203)  # 13 bands, the last short
    runs = []
    result = zraster.render_result(doc, threads=2, on_rows=lambda rows: runs.append(rows.copy()))
    assert runs and all(len(r) > 0 for r in runs)
    np.testing.assert_array_equal(np.concatenate(runs), result.image)
    plain = zraster.render_result(doc)
    np.testing.assert_array_equal(result.image, plain.image)
    assert result.stats.seconds_on_rows > 0 and plain.stats.seconds_on_rows == 0


def test_a_failing_on_rows_stops_the_render_and_is_raised():
    doc = dict(lit_mesh(6, "phong", "perspective", 16), width=300, height=400)
    calls = []

    def refuse(rows):
        calls.append(len(rows))
        raise OSError("disk full")

    for threads in (1, 2):
        calls.clear()
        with pytest.raises(OSError, match="disk full"):
            zraster.render_result(doc, threads=threads, on_rows=refuse)
        assert len(calls) == 1  # no row is given after the refusal
    # one worker gives the first band's 16 rows and stops there
    calls.clear()
    with pytest.raises(OSError, match="disk full"):
        zraster.render_result(doc, threads=1, on_rows=refuse)
    assert calls == [16]

    with pytest.raises(ValueError, match="on_rows: expected a callable or None"):
        zraster.render_result(doc, on_rows=3)
    np.testing.assert_array_equal(zraster.render_result(doc, on_rows=lambda rows: None).image, zraster.render(doc))


@pytest.mark.parametrize("fmt", ["png", "tiff"])
def test_an_image_written_rows_at_a_time_is_the_same_file(fmt):
    image = zraster.render(dict(lit_mesh(7, "blinn", "orthographic", 1), width=50, height=70))
    whole = zraster.encode(image, fmt)
    with zraster.image.ImageWriter(fmt, 50, 70) as out:
        for begin, end in ((0, 16), (16, 17), (17, 70)):
            out.write(image[begin:end])
        assert out.finish() == whole
    np.testing.assert_array_equal(zraster.decode(whole, fmt), image)
    assert zraster.render_png(dict(lit_mesh(7, "blinn", "orthographic", 1), width=50, height=70)) == \
        zraster.encode(image, "png")


def test_the_scratch_file_is_in_memory_only_where_there_is_room(monkeypatch, tmp_path):
    image = zraster.render(dict(lit_mesh(7, "blinn", "orthographic", 1), width=50, height=70))
    memory = tmp_path / "memory"
    memory.mkdir()
    monkeypatch.setattr(zraster.image, "_MEMORY_FS", str(memory))
    room = os.statvfs(memory).f_bavail * os.statvfs(memory).f_frsize
    assert zraster.image._scratch_dir(50, 70, 1) == (str(memory) if room >= 4 * 70 * 151 + (256 << 20) else None)
    side = int((room // 12) ** 0.5) + 1  # four times its rawest file would not fit
    assert zraster.image._scratch_dir(side, side, 1) is None
    with zraster.image.ImageWriter("png", 50, 70) as out:
        out.write(image)
        assert out.finish() == zraster.encode(image, "png")
        assert os.path.dirname(out._tmp.name) == (zraster.image._scratch_dir(50, 70, 1) or tempfile.gettempdir())
    assert list(memory.iterdir()) == []  # the scratch file and its folder are gone
    monkeypatch.setattr(zraster.image, "_MEMORY_FS", str(tmp_path / "none"))  # no such file system
    assert zraster.image._scratch_dir(50, 70, 1) is None
    assert zraster.encode(image, "png") == zraster.render_png(dict(lit_mesh(7, "blinn", "orthographic", 1), width=50, height=70))


def test_a_writer_given_no_rows_says_nothing(capfd):
    # A render that fails before its first rows (a timeout, a core-only scene error) must not
    # make libpng print "No IDATs written into file" into the service's log.
    for fmt in ("png", "tiff"):
        with zraster.image.ImageWriter(fmt, 8, 4):
            pass
    assert capfd.readouterr().err == ""


def test_an_image_writer_refuses_rows_that_do_not_fit():
    with zraster.image.ImageWriter("png", 8, 4) as out:
        with pytest.raises(ValueError, match=r"png: needs an \(H, 8, 3\) uint8 array, got uint8 of shape \(2, 9, 3\)"):
            out.write(np.zeros((2, 9, 3), np.uint8))
        with pytest.raises(ValueError, match="png: needs an .* uint8 array, got float32"):
            out.write(np.zeros((2, 8, 3), np.float32))
        out.write(np.zeros((3, 8, 3), np.uint8))
        with pytest.raises(ValueError, match="png: 3 of 4 rows written"):
            out.finish()
        with pytest.raises(ValueError, match="png: 5 rows written to an image of 4"):
            out.write(np.zeros((2, 8, 3), np.uint8))
    with pytest.raises(ValueError, match=r"png: needs an \(H, W, 3\) or \(H, W\) array, got shape \(5,\)"):
        zraster.encode(np.zeros(5, np.uint8))
