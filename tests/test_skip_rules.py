"""Skip what a scene doesn't need: each rule read back from the render statistics."""

from __future__ import annotations

import numpy as np
from fastapi.testclient import TestClient

import zraster
from scenes import lit_spheres

LIGHT = [{"type": "point", "position": [2, 3, 4]}]


def sphere(**material):
    return {"primitive": {"type": "sphere", "radius": 1, "segments": 24, "rings": 12},
            "material": {"ks": 0.5, **material}}


def doc(objects, **over):
    d = {"width": 64, "height": 48, "ambient": 0.2, "lights": LIGHT, "objects": objects}
    d.update(over)
    return d


def test_back_faces_never_reach_the_rasterizer():
    s = zraster.render_result(doc([sphere()])).stats
    assert s.triangles_culled > 0
    assert s.triangles_rasterized == s.triangles_in - s.triangles_culled - s.triangles_outside - s.triangles_edge_on


def test_objects_outside_the_view_never_reach_triangle_setup():
    behind = dict(sphere(), transform={"translate": [0, 0, 9]})  # behind the eye at z = 5
    s = zraster.render_result(doc([behind, sphere()])).stats
    assert s.objects_outside == 1
    assert s.triangles_outside == 2 * 24 * 11
    assert s.triangles_rasterized < 2 * 24 * 11


def test_a_big_objects_bounds_take_all_its_positions_for_any_number_of_threads():
    # 68702 positions each: enough for the workers to share out each object's bounds.
    big = {"primitive": {"type": "sphere", "radius": 1, "segments": 300, "rings": 230}}
    behind = dict(big, transform={"translate": [0, 0, 9]})
    # Only its lowest rings, the last positions, are in view (the view reaches y = 2.07).
    peeking = dict(big, transform={"translate": [0, 2.9, 0]})
    for threads in (1, 2, 3):
        s = zraster.render_result(doc([behind, peeking]), threads=threads).stats
        assert s.objects_outside == 1
        assert s.triangles_rasterized > 0


def test_a_lone_convex_mesh_needs_no_depth_buffer_and_renders_the_same():
    alone = zraster.render_result(doc([sphere()]), depth=True)
    assert alone.stats.depth_buffer == 0 and alone.stats.fragments_tested == 0
    # The same triangles as a plain mesh (not known convex) go through the depth buffer.
    p, t, n = zraster.scene.primitive_mesh(1, [1, 24, 12])
    as_mesh = zraster.render_result(doc([{"mesh": {"positions": p, "triangles": t, "normals": n},
                                          "material": {"ks": 0.5}}]), depth=True)
    assert as_mesh.stats.depth_buffer == 1 and as_mesh.stats.fragments_tested > 0
    np.testing.assert_array_equal(alone.image, as_mesh.image)
    np.testing.assert_array_equal(alone.depth, as_mesh.depth)
    for other in (doc([sphere(), sphere()]), doc([sphere()], render={"cull": "none"})):
        assert zraster.render_result(other).stats.depth_buffer == 1


def test_specular_only_where_ks_and_n_dot_l_are_positive():
    dull = zraster.render_result(doc([sphere(ks=0)])).stats
    shiny = zraster.render_result(doc([sphere(ks=0.5)])).stats
    assert dull.specular_evaluations == 0
    assert 0 < shiny.specular_evaluations < shiny.samples_shaded * len(LIGHT)  # the unlit side is skipped


def test_no_lights_no_lighting_loop():
    r = zraster.render_result(doc([sphere(color=[1, 0.5, 0.25], ka=1)], lights=[]), linear=True)
    assert r.stats.specular_evaluations == 0
    mask = r.image.any(axis=-1)
    np.testing.assert_allclose(r.linear[mask], np.broadcast_to([0.2, 0.1, 0.05], r.linear[mask].shape), rtol=1e-6)


def test_flat_lights_once_per_triangle_and_gouraud_once_per_vertex():
    flat = zraster.render_result(doc([sphere()], render={"shading": "flat"})).stats
    drawn = flat.triangles_in - flat.triangles_culled - flat.triangles_outside - flat.triangles_edge_on
    assert flat.lighting_evaluations == drawn
    gouraud = zraster.render_result(doc([sphere()], render={"shading": "gouraud"})).stats
    assert gouraud.lighting_evaluations <= 2 + 24 * 11  # each vertex once, for its one side
    assert gouraud.lighting_evaluations < gouraud.samples_shaded
    phong = zraster.render_result(doc([sphere()])).stats
    assert phong.lighting_evaluations == phong.samples_shaded


def test_one_sample_per_pixel_needs_no_sample_buffer():
    one = zraster.render_result(doc([sphere()]))
    four = zraster.render_result(doc([sphere()], render={"samples": 4}))
    assert one.stats.sample_buffer == 0 and four.stats.sample_buffer == 1
    assert one.stats.samples_shaded > 0


def test_an_empty_scene_is_a_clear():
    r = zraster.render_result({"width": 64, "height": 40, "background": [0.5, 0.25, 1]}, depth=True)
    assert r.stats.bands_cleared == 3 and r.stats.samples_shaded == 0 and r.stats.depth_buffer == 0
    assert (r.image == [128, 64, 255]).all() and np.isinf(r.depth).all()


def test_bands_no_triangle_touches_are_cleared_not_rendered():
    small = dict(sphere(), transform={"translate": [0, 1.2, 0], "scale": 0.3})
    s = zraster.render_result(doc([small], height=160)).stats
    assert 0 < s.bands_cleared < 10


def test_the_color_endpoint_never_touches_the_renderer(monkeypatch):
    import zraster.api.render
    import zraster.app

    calls = []
    real = zraster.api.render.render_result

    def spy(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(zraster.api.render, "render_result", spy)
    with TestClient(zraster.app.create_app()) as client:
        assert client.post("/convert", json={"from": "rgb", "to": "lab", "values": [[1, 0, 0]]}).status_code == 200
        assert calls == []
        assert client.post("/render", json=lit_spheres(8, 8)).status_code == 200
        assert calls == [1]  # the spy does see renders


def test_the_faces_debug_view_shows_kept_faces_green_and_culled_ones_red():
    cube = {"primitive": {"type": "cube", "size": 1.2}, "transform": {"rotate_deg": [20, 30, 0]}}
    normal = zraster.render_result(doc([cube]))
    debug = zraster.render_result(doc([cube]), debug_faces=True)
    assert debug.stats.triangles_culled == normal.stats.triangles_culled == 6  # counted, and drawn
    green = (debug.image[..., 1] > 2 * debug.image[..., 0])
    red = (debug.image[..., 0] > 2 * debug.image[..., 1])
    assert green.sum() > 300 and red.sum() == 0  # a closed cube hides its back faces behind its front
    inside = zraster.render_result(doc([cube], render={"cull": "front"}), debug_faces=True)
    assert (inside.image[..., 0] > 2 * inside.image[..., 1]).sum() > 300  # now the front faces are the culled ones
    with TestClient(__import__("zraster.app").app.create_app()) as client:
        r = client.post("/render?aov=faces", json=doc([cube]))
        assert r.status_code == 200
        np.testing.assert_array_equal(zraster.decode(r.content), debug.image)
