"""The scene format's rendering rules, each proved on a scene whose answer is known."""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import reference
import zraster
from scenes import emissive, flat_scene, grid_mesh, lit_spheres, quad


def code(i):
    """The stored value of an intensity: floor(255 clamp(I, 0, 1) + 1/2)."""
    return np.floor(255 * np.clip(np.asarray(i, float), 0, 1) + 0.5).astype(np.uint8)


def covered(image, background=(0, 0, 0)):
    return np.any(image != np.asarray(background, np.uint8), axis=-1)


# ---- lighting, analytically -------------------------------------------------------

C, IA, IL = np.array([0.8, 0.5, 0.25]), np.array([0.2, 0.3, 0.4]), np.array([0.9, 0.6, 0.3])
KA, KD, KS = 0.3, 0.5, 0.1


def facing_triangle(projection, specular, ks):
    return {"width": 48, "height": 40, "ambient": IA.tolist(),
            "camera": {"projection": projection, "eye": [0, 0, 3]},
            "lights": [{"type": "directional", "direction": [0, 0, -1], "intensity": IL.tolist()}],
            "objects": [{"mesh": {"positions": [[-0.8, -0.7, 0], [0.9, -0.6, 0], [0.1, 0.8, 0]],
                                  "triangles": [[0, 1, 2]]},
                         "material": {"color": C.tolist(), "ka": KA, "kd": KD, "ks": ks, "ns": 20}}],
            "render": {"specular": specular}}


@pytest.mark.parametrize("specular", ["blinn", "phong"])
def test_lambert_triangle_orthographic_has_the_formula_color_everywhere(specular):
    # N = L = V = +z: N.L = 1 and S = 1 for both specular models.
    image = zraster.render(facing_triangle("orthographic", specular, KS))
    expected = code(KA * IA * C + IL * (KD * C + KS))
    mask = covered(image)
    assert mask.sum() > 300
    assert (image[mask] == expected).all()


@pytest.mark.parametrize("shading", ["phong", "gouraud", "flat"])
def test_lambert_triangle_perspective_without_specular(shading):
    doc = facing_triangle("perspective", "blinn", 0.0)
    doc["render"]["shading"] = shading
    image = zraster.render(doc)
    mask = covered(image)
    assert mask.sum() > 300
    assert (image[mask] == code(KA * IA * C + IL * KD * C)).all()


def test_lights_add_up_and_area_light_is_its_grid_of_point_lights():
    base = lit_spheres()
    area = dict(base, lights=[{"type": "area", "position": [2, 4, 4], "u": [2, 0, 0], "v": [0, 0, 1],
                               "samples": [3, 2], "intensity": [0.6, 0.9, 1.2]}])
    grid = dict(base, lights=[
        {"type": "point", "position": [2 + ((a + .5) / 3 - .5) * 2, 4, 4 + ((b + .5) / 2 - .5)],
         "intensity": [0.1, 0.15, 0.2]} for a in range(3) for b in range(2)])
    a, g = zraster.render_result(area, linear=True), zraster.render_result(grid, linear=True)
    assert a.stats.lights_expanded == 6
    np.testing.assert_allclose(a.linear, g.linear, rtol=1e-6, atol=1e-7)


# ---- coverage ---------------------------------------------------------------------

@pytest.mark.parametrize("samples", [1, 4, 16])
@pytest.mark.parametrize("triangles", [[[0, 1, 2], [0, 2, 3]], [[0, 1, 3], [1, 2, 3]]])
def test_full_screen_quad_covers_every_sample_exactly_once(samples, triangles):
    # 32 x 32: the diagonal runs exactly through 32 sample centers, where the
    # top-left rule must give each to exactly one of the two triangles.
    doc = flat_scene([{"mesh": {"positions": [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],
                                "triangles": triangles}, "material": emissive([1, 1, 1])}],
                     width=32, height=32, render={"samples": samples})
    r = zraster.render_result(doc)
    assert r.stats.fragments_tested == 32 * 32 * samples
    assert r.stats.samples_shaded == 32 * 32 * samples
    assert (r.image == 255).all()


def _inside_convex(px, py, corners, margin):
    """Signed test of points against a convex polygon given counter-clockwise (y down: clockwise)."""
    inside = np.ones(px.shape, bool)
    outside = np.zeros(px.shape, bool)
    m = len(corners)
    area = sum(corners[i][0] * corners[(i + 1) % m][1] - corners[(i + 1) % m][0] * corners[i][1] for i in range(m))
    s = 1 if area > 0 else -1
    for i in range(m):
        (ax, ay), (bx, by) = corners[i], corners[(i + 1) % m]
        length = math.hypot(bx - ax, by - ay)
        d = s * ((bx - ax) * (py - ay) - (by - ay) * (px - ax)) / length
        inside &= d > margin
        outside |= d < -margin
    return inside, outside


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_grid_of_quads_covers_each_pixel_of_its_footprint_exactly_once(projection):
    positions, triangles = grid_mesh(32)
    W = H = 96
    transform = {"rotate_deg": [25 if projection == "perspective" else 0, 0, 17]}
    doc = {"width": W, "height": H, "ambient": 1,
           "camera": {"projection": projection, "eye": [0, 0, 2.6], "ortho_height": 2.2},
           "objects": [{"mesh": {"positions": positions.tolist(), "triangles": triangles.tolist()},
                        "transform": transform, "material": emissive([1, 1, 1])}]}
    r = zraster.render_result(doc)
    # Each covered sample was tested once: no two triangles of the grid share one.
    assert r.stats.fragments_tested == r.stats.samples_shaded
    assert r.stats.triangles_rasterized == 2 * 32 * 32
    # Every pixel whose center lies inside the footprint is covered: no cracks.
    corners3 = np.array([[-0.8, -0.8, 0], [0.8, -0.8, 0], [0.8, 0.8, 0], [-0.8, 0.8, 0]])
    M = reference.model_matrix(transform)
    cam = doc["camera"]
    view = reference.look_at(np.array(cam["eye"], float), np.zeros(3), np.array([0, 1.0, 0]))
    proj = (reference.ortho(2.2, 1, 0.1, 100) if projection == "orthographic"
            else reference.perspective(45, 1, 0.1, 100))
    clip = (proj @ view @ M @ np.c_[corners3, np.ones(4)].T).T
    corners = [((c[0] / c[3] + 1) * W / 2, (1 - c[1] / c[3]) * H / 2) for c in clip]
    PX, PY = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    inside, outside = _inside_convex(PX, PY, corners, margin=0.01)
    mask = covered(r.image)
    assert inside.sum() > 2000
    assert mask[inside].all()
    assert not mask[outside].any()
    assert r.stats.samples_shaded == mask.sum()


# ---- back faces -------------------------------------------------------------------

def _cube_scene(cull, **over):
    doc = {"width": 80, "height": 60, "ambient": 0.2,
           "camera": {"eye": [2.5, 2, 3.5]},
           "lights": [{"type": "point", "position": [3, 4, 5]},
                      {"type": "directional", "direction": [1, -0.5, -1], "intensity": [0.3, 0.2, 0.1]}],
           "objects": [{"primitive": {"type": "cube", "size": 1.6},
                        "transform": {"rotate_deg": [10, 20, 5]},
                        "material": {"color": [0.7, 0.6, 0.3], "ks": 0.4}}],
           "render": {"cull": cull}}
    doc.update(over)
    return doc


@pytest.mark.parametrize("shading", ["phong", "gouraud", "flat"])
def test_closed_cube_renders_the_same_with_cull_back_and_cull_none(shading):
    back = zraster.render_result(_cube_scene("back", render={"cull": "back", "shading": shading}))
    none = zraster.render_result(_cube_scene("none", render={"cull": "none", "shading": shading}))
    np.testing.assert_array_equal(back.image, none.image)
    assert back.stats.triangles_culled == 6  # three faces of two triangles turn away
    assert none.stats.triangles_culled == 0
    assert none.stats.fragments_tested > back.stats.fragments_tested


def test_cull_front_shows_the_inside_lit_two_sided():
    # Face-on and orthographic: only the far wall's inside is seen, its normal
    # flipped to +z, lit by a light along the view direction.
    doc = {"width": 64, "height": 64, "ambient": IA.tolist(),
           "camera": {"projection": "orthographic", "eye": [0, 0, 4], "ortho_height": 2},
           "lights": [{"type": "directional", "direction": [0, 0, -1], "intensity": IL.tolist()}],
           "objects": [{"primitive": {"type": "cube", "size": 1},
                        "material": {"color": C.tolist(), "ka": KA, "kd": KD, "ks": KS, "ns": 8}}],
           "render": {"cull": "front"}}
    image = zraster.render(doc)
    mask = covered(image)
    assert mask.sum() == 32 * 32  # the cube's square: x, y in [-0.5, 0.5] is pixels 16..47
    assert mask[16:48, 16:48].all()
    assert (image[mask] == code(KA * IA * C + IL * (KD * C + KS))).all()


def test_cull_front_in_perspective_lights_every_inner_wall():
    doc = _cube_scene("front", camera={"eye": [1.5, 1.2, 3]},
                      lights=[{"type": "point", "position": [1.5, 1.2, 3]}], ambient=0.1)
    doc["objects"][0]["material"] = {"color": [1, 1, 1], "ka": 1, "kd": 1, "ks": 0}
    r = zraster.render_result(doc, linear=True)
    mask = covered(r.image)
    # Ambient alone would be 0.1: every visible inner wall faces the light.
    assert mask.sum() > 500
    assert (r.linear[mask] > 0.1 + 1e-3).all()


def test_edge_on_triangles_are_never_drawn():
    doc = flat_scene([{"mesh": {"positions": [[-1, -1, 0], [1, 1, 0], [0, 0, 1]],  # contains the view ray
                                "triangles": [[0, 1, 2]]}, "material": emissive([1, 1, 1])}],
                     render={"cull": "none"})
    r = zraster.render_result(doc)
    assert r.stats.triangles_edge_on == 1
    assert not covered(r.image).any()


def scaled_world(k, projection):
    """A sphere and a cube, two lights and the camera, every length times 2^k."""
    s = 2.0 ** k
    return {"width": 96, "height": 64, "ambient": 0.1,
            "camera": {"projection": projection, "eye": [0.3 * s, 0.2 * s, 3 * s], "target": [0, 0.1 * s, 0],
                       "near": s / 8, "far": 16 * s, "ortho_height": 3 * s},
            "lights": [{"type": "directional", "direction": [-1, -1, -1]},
                       {"type": "point", "position": [2 * s, 3 * s, 4 * s], "intensity": 0.5}],
            "objects": [{"primitive": {"type": "sphere", "radius": s, "segments": 24, "rings": 12},
                         "material": {"ks": 0.5, "color": [0.9, 0.3, 0.2]}},
                        {"primitive": {"type": "cube", "size": s},
                         "transform": {"translate": [1.2 * s, 0, -0.5 * s], "rotate_deg": [10, 30, 0]}}]}


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_a_world_scaled_by_a_power_of_two_renders_the_same_image_from_1e_minus_153_to_1e153(projection):
    # Scaling by 2^k is exact, and the lighting sees only directions: the same bits, the
    # depth 2^k times as far. The lecture's C, a product of three clip coordinates, alone
    # would leave the doubles' range beyond 2^±341 and call every face edge-on.
    base = zraster.render_result(scaled_world(0, projection), depth=True)
    assert covered(base.image).sum() > 1000
    for k in (-510, -341, -64, -1, 1, 7, 64, 341, 510):
        r = zraster.render_result(scaled_world(k, projection), depth=True)
        np.testing.assert_array_equal(r.image, base.image, err_msg=f"2^{k}")
        np.testing.assert_array_equal(r.depth, base.depth * 2.0 ** k, err_msg=f"2^{k}")
        assert r.stats.triangles_edge_on == base.stats.triangles_edge_on == 0


def moved_world(offset):
    """The same sphere, cube, lights and camera, all moved by (offset, offset, offset)."""
    o = float(offset)
    return {"width": 160, "height": 120, "ambient": 0.1,
            "camera": {"eye": [0.3 + o, 0.2 + o, 3 + o], "target": [o, 0.1 + o, o], "near": 0.1, "far": 20},
            "lights": [{"type": "directional", "direction": [-1, -1, -1]},
                       {"type": "point", "position": [2 + o, 3 + o, 4 + o], "intensity": 0.5}],
            "objects": [{"primitive": {"type": "sphere", "radius": 1, "segments": 48, "rings": 24},
                         "transform": {"translate": [o, o, o]}, "material": {"ks": 0.5, "color": [0.9, 0.3, 0.2]}},
                        {"primitive": {"type": "cube", "size": 1},
                         "transform": {"translate": [1.2 + o, o, -0.5 + o], "rotate_deg": [10, 30, 0]}}]}


def test_a_world_far_from_the_origin_renders_as_it_does_at_the_origin():
    # Map or CAD coordinates: a scene a million units out draws the same pixels, and one a
    # billion out (doubles keep ~1e-7 of a unit there) nearly so, its depth to ~1e-5.
    base = zraster.render_result(moved_world(0), depth=True)
    assert covered(base.image).sum() > 5000
    for offset in (1e3, 1e6):
        np.testing.assert_array_equal(zraster.render_result(moved_world(offset)).image, base.image, err_msg=f"{offset}")
    far = zraster.render_result(moved_world(1e9), depth=True)
    assert (far.image != base.image).any(axis=-1).mean() < 0.005
    np.testing.assert_array_equal(np.isfinite(far.depth), np.isfinite(base.depth))
    drawn = np.isfinite(base.depth)
    np.testing.assert_allclose(far.depth[drawn], base.depth[drawn], rtol=1e-5)


# ---- clipping and depth -----------------------------------------------------------

def test_triangle_crossing_the_near_plane_renders_without_wrap_around():
    # A floor under the eye that reaches far behind it: only the lower half of the
    # image may show it; without clipping its vertices behind the eye fold over the top.
    doc = {"width": 64, "height": 48, "ambient": 1,
           "camera": {"eye": [0, 0, 0], "target": [0, 0, -1], "fov_y_deg": 60, "near": 0.1, "far": 100},
           "objects": [{"mesh": {"positions": [[-50, -1, 40], [50, -1, 40], [0, -1, -60]],
                                 "triangles": [[0, 1, 2]]}, "material": emissive([1, 1, 1])}]}
    r = zraster.render_result(doc)
    assert r.stats.triangles_clipped == 1
    mask = covered(r.image)
    assert not mask[:23].any()  # above the horizon (row 24)
    assert mask[26:].all()
    np.testing.assert_array_equal(r.image, reference.render(doc))


def test_geometry_between_the_eye_and_the_near_plane_is_cut():
    # A floor from 0.1 to 3 in front of the eye, near = 0.5: the strip nearer than
    # 0.5 would fill the bottom rows; clipped, they show the background.
    doc = {"width": 64, "height": 48, "ambient": 1,
           "camera": {"eye": [0, 0, 0], "target": [0, 0, -1], "fov_y_deg": 60, "near": 0.5, "far": 10},
           "objects": [{"mesh": {"positions": [[-2, -0.1, -0.1], [2, -0.1, -0.1], [2, -0.1, -3], [-2, -0.1, -3]],
                                 "triangles": [[0, 1, 2], [0, 2, 3]]}, "material": emissive([1, 1, 1])}]}
    r = zraster.render_result(doc)
    assert r.stats.triangles_clipped == 2
    mask = covered(r.image)
    assert mask[28:32].all() and not mask[34:].any()  # the near edge is at row 48 * (1 + 0.346) / 2
    np.testing.assert_array_equal(r.image, reference.render(doc))


def test_far_plane_drops_what_is_beyond_it():
    doc = flat_scene([quad(z=0, color=[1, 0, 0])], camera={"eye": [0, 0, 5], "far": 4.5, "near": 0.1,
                                                              "projection": "orthographic"})
    assert not covered(zraster.render(doc)).any()
    doc["camera"]["far"] = 5.5
    assert covered(zraster.render(doc)).all()


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
@pytest.mark.parametrize("depth", ["plane", "incremental"])
def test_nearer_wins_regardless_of_draw_order(projection, depth):
    red = quad(z=0.0, half=0.6, color=[1, 0, 0])
    green = quad(z=0.4, half=0.6, color=[0, 1, 0])
    green["mesh"]["positions"] = [[x + 0.3, y + 0.2, z] for x, y, z in green["mesh"]["positions"]]
    def scene(objects):
        return flat_scene(objects, camera={"projection": projection, "eye": [0.4, 0.3, 3]},
                          render={"depth": depth})
    a, b = zraster.render(scene([red, green])), zraster.render(scene([green, red]))
    np.testing.assert_array_equal(a, b)
    assert (a == [0, 255, 0]).all(axis=-1).sum() > 300
    assert (a == [255, 0, 0]).all(axis=-1).sum() > 100


def test_coplanar_ties_go_to_the_earlier_triangle():
    red, green = quad(color=[1, 0, 0]), quad(color=[0, 1, 0])
    assert (zraster.render(flat_scene([red, green])) == [255, 0, 0]).all()
    assert (zraster.render(flat_scene([green, red])) == [0, 255, 0]).all()


# ---- encoding, orientation ----------------------------------------------------------

def test_srgb_encoding_of_half_stores_188_and_linear_128():
    doc = flat_scene([quad(half=0.5, color=[0.5, 0.5, 0.5])], background=[0.5, 0.5, 0.5])
    assert (zraster.render(doc) == 128).all()
    doc["render"] = {"encoding": "srgb"}
    assert (zraster.render(doc) == 188).all()  # background too: encoded the same way


def _letter_f():
    bars = [(-0.6, -0.3, -0.8, 0.8), (-0.3, 0.6, 0.5, 0.8), (-0.3, 0.3, 0.0, 0.25)]
    positions, triangles = [], []
    for x0, x1, y0, y1 in bars:
        k = len(positions)
        positions += [[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]]
        triangles += [[k, k + 1, k + 2], [k, k + 2, k + 3]]
    return bars, positions, triangles


def test_asymmetric_letter_f_proves_rows_columns_and_channels(tmp_path):
    bars, positions, triangles = _letter_f()
    W, H = 64, 48
    doc = flat_scene([{"mesh": {"positions": positions, "triangles": triangles},
                       "material": emissive([1.0, 0.5, 0.0])}], width=W, height=H)
    image = zraster.render(doc)
    # Pixel centers back to world: x spans [-W/H, W/H], y from +1 (row 0) down to -1.
    X = ((np.arange(W) + 0.5) * 2 / W - 1) * (W / H)
    Y = 1 - (np.arange(H) + 0.5) * 2 / H
    PX, PY = np.meshgrid(X, Y)
    expected = np.zeros((H, W), bool)
    for x0, x1, y0, y1 in bars:
        expected |= (PX > x0) & (PX < x1) & (PY > y0) & (PY < y1)
    np.testing.assert_array_equal(covered(image), expected)
    assert (image[expected] == [255, 128, 0]).all()
    top_rows = covered(image)[: int(H * 0.15)]
    assert top_rows[:, W // 2 + 8].any()  # the top bar reaches right; the foot does not
    assert not covered(image)[H - 4, W // 2 + 8]
    png = tmp_path / "f.png"
    png.write_bytes(zraster.render_png(doc))
    np.testing.assert_array_equal(zraster.decode(png.read_bytes(), "png"), image)


def test_linear_output_is_the_unclamped_mean():
    doc = flat_scene([quad(half=0.5, color=[2.0, 0.25, 0.0])], render={"samples": 4})
    r = zraster.render_result(doc, linear=True)
    center = r.linear[32, 32]
    np.testing.assert_allclose(center, [2.0, 0.25, 0.0], rtol=1e-6)
    assert (r.image[32, 32] == [255, 64, 0]).all()


# ---- reentrancy -------------------------------------------------------------------

def test_thread_count_is_checked():
    with pytest.raises(ValueError, match="threads: expected an integer 0 .. 256"):
        zraster.render(lit_spheres(8, 8), threads=-1)


def test_depth_output_is_the_eye_distance():
    doc = flat_scene([quad(z=0.5, half=0.5)], camera={"projection": "orthographic", "eye": [0, 0, 3]})
    r = zraster.render_result(doc, depth=True)
    mask = covered(r.image)
    np.testing.assert_allclose(r.depth[mask], 2.5, rtol=1e-12)
    assert np.isinf(r.depth[~mask]).all()
    persp = zraster.render_result(dict(doc, camera={"eye": [0, 0, 3]}), depth=True)
    np.testing.assert_allclose(persp.depth[covered(persp.image)], 2.5, rtol=1e-12)  # distance along the view axis


def test_concurrent_renders_from_threads_match_sequential_ones():
    docs = [lit_spheres(), _cube_scene("back"), _cube_scene("none", render={"shading": "gouraud"}),
            dict(lit_spheres(), render={"samples": 4, "encoding": "srgb"})]
    expected = [zraster.render(d) for d in docs]
    scenes = [zraster.load(d) for d in docs]
    with ThreadPoolExecutor(max_workers=8) as pool:
        results = list(pool.map(zraster.render, scenes * 6))
    for i, image in enumerate(results):
        np.testing.assert_array_equal(image, expected[i % len(docs)])
