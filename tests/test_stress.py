"""Stress: adversarial scenes must render without a crash, a hang, a NaN or a wrong winner.

Bounded by default (ZRASTER_STRESS_EXAMPLES examples per property, 25 unless set);
`make stress` runs the long version with thousands.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import reference
import zraster
from scenes import emissive, grid_mesh

EXAMPLES = int(os.environ.get("ZRASTER_STRESS_EXAMPLES", "25"))
stress = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow],
                  derandomize=os.environ.get("ZRASTER_STRESS_RANDOM") is None)

# Magnitudes from 1e-30 to 1e30, both signs, and zero.
extreme = st.one_of(st.just(0.0), st.builds(lambda m, e, s: s * m * 10.0 ** e,
                                             st.floats(1, 9.99), st.integers(-30, 30), st.sampled_from([-1, 1])))
moderate = st.floats(-3, 3, allow_nan=False)


def finite_render(doc):
    r = zraster.render_result(doc, linear=True)
    assert np.isfinite(r.linear).all()
    assert r.stats.samples_shaded <= r.stats.fragments_passed
    return r


def scene(objects, **over):
    doc = {"width": 32, "height": 24, "ambient": 0.2,
           "lights": [{"type": "point", "position": [1, 2, 3]}, {"type": "directional", "direction": [0, -1, -1]}],
           "objects": objects, "render": {"cull": "none"}}
    doc.update(over)
    return doc


def mesh(positions, triangles=None, normals=None, material=None):
    m = {"positions": positions, "triangles": triangles or [[0, 1, 2]]}
    if normals is not None:
        m["normals"] = normals
    return {"mesh": m, "material": material or {"ks": 0.5}}


@stress
@given(st.lists(st.tuples(extreme, extreme, extreme), min_size=3, max_size=3),
       st.sampled_from(["phong", "gouraud", "flat"]), st.sampled_from([1, 4]))
def test_extreme_coordinates_render_finite(points, shading, samples):
    finite_render(scene([mesh([list(p) for p in points])], render={"cull": "none", "shading": shading,
                                                                  "samples": samples}))


@stress
@given(st.floats(1e-3, 1.0), st.integers(1, 7), st.lists(st.tuples(moderate, moderate, moderate), min_size=3, max_size=3))
def test_far_plane_up_to_ten_million_times_near(near, decades, points):
    doc = scene([mesh([list(p) for p in points])], camera={"eye": [0, 0, 4], "near": near, "far": near * 10.0 ** decades})
    finite_render(doc)


@stress
@given(st.tuples(moderate, moderate, moderate), st.tuples(moderate, moderate, moderate), st.floats(0, 1))
def test_degenerate_triangles_cover_nothing(a, b, t):
    c = tuple(a[k] + t * (b[k] - a[k]) for k in range(3))  # collinear
    for tri in ([a, a, a], [a, a, b], [a, b, c]):
        r = finite_render(scene([mesh([list(p) for p in tri])]))
        assert r.stats.samples_shaded <= 2 * 32  # at most the samples a line can pass exactly through


@stress
@given(st.floats(-1, 1), st.floats(0, math.pi), st.sampled_from([1e-7, 1e-9, 0.0]))
def test_slivers_8192_pixels_long(offset, angle, width_px):
    # A 1e-7 px wide triangle crossing a 64 px image 128 times over: a few samples at most.
    W = 64
    d = np.array([math.cos(angle), math.sin(angle)])
    n = np.array([-d[1], d[0]])
    px = 2.0 / W  # one pixel in NDC at ortho height 2
    a = offset * 0.5 + d * (-64)
    b = a + d * 128
    c = (a + b) / 2 + n * width_px * px
    doc = scene([mesh([[*a, 0], [*b, 0], [*c, 0]], material=emissive([1, 1, 1]))], width=W, height=W,
                camera={"projection": "orthographic"}, ambient=1, lights=[])
    r = finite_render(doc)
    assert r.stats.samples_shaded <= 2 * W


@stress
@given(st.tuples(moderate, moderate, moderate), st.tuples(moderate, moderate, moderate))
def test_triangles_through_or_behind_the_eye(u, v):
    eye = np.array([0.0, 0.0, 5.0])  # the default camera
    behind = [list(eye + [x, y, z + 0.5]) for x, y, z in ((0, 0, 0.2), (1, 0, 0.4), (0, 1, 0.3))]
    r = finite_render(scene([mesh(behind)]))
    assert r.stats.samples_shaded == 0
    through = [list(eye + np.array(u)), list(eye - np.array(u)), list(eye + np.array(v) - [0, 0, 2])]
    finite_render(scene([mesh(through)]))  # crosses the near plane, or passes through the eye


@stress
@given(st.lists(st.floats(1e-6, 1e6), min_size=3, max_size=3))
def test_normal_length_does_not_matter_and_zero_normals_get_ambient(scales):
    positions = [[-1, -1, 0], [1, -1, 0], [0, 1, 0]]
    unit = [[0, 0, 1], [0.3, 0, 1], [0, 0.3, 1]]
    scaled = [[c * s for c in n] for n, s in zip(unit, scales)]
    a = zraster.render_result(scene([mesh(positions, normals=unit)]), linear=True)
    b = zraster.render_result(scene([mesh(positions, normals=scaled)]), linear=True)
    np.testing.assert_allclose(a.linear, b.linear, rtol=1e-9, atol=1e-12)
    zero = zraster.render_result(scene([mesh(positions, normals=[[0, 0, 0]] * 3,
                                             material={"color": [1, 0.5, 0.25], "ka": 1})]), linear=True)
    mask = zero.image.any(axis=-1)
    np.testing.assert_allclose(zero.linear[mask], np.broadcast_to([0.2, 0.1, 0.05], zero.linear[mask].shape), rtol=1e-6)


@stress
@given(st.sampled_from([0.0, 1.0, 1e6]), st.sampled_from([0.0, 1.0]), st.sampled_from(["blinn", "phong"]))
def test_light_at_the_surface_and_extreme_exponents(ns, k, specular):
    material = {"ka": k, "kd": k, "ks": k, "ns": ns}
    doc = scene([mesh([[-1, -1, 0], [1, -1, 0], [0, 1, 0]], material=material)],
                lights=[{"type": "point", "position": [0, 0, 0]},  # exactly on the surface
                        {"type": "point", "position": [0.2, -0.3, 0]},
                        {"type": "point", "position": [0, 0, 4]}],
                render={"specular": specular})
    finite_render(doc)


@pytest.mark.parametrize("n_lights", [0, 1, 64])
def test_zero_one_and_64_lights(n_lights):
    lights = [{"type": "point", "position": [math.cos(i), math.sin(i), 3], "intensity": 1 / max(1, n_lights)}
              for i in range(n_lights)]
    r = finite_render(scene([{"primitive": {"type": "sphere"}}], lights=lights))
    assert r.stats.lights_expanded == n_lights


def test_one_pixel_and_the_biggest_image_the_service_allows():
    from zraster.app import Settings
    one = finite_render(scene([{"primitive": {"type": "sphere"}}], width=1, height=1))
    assert one.image.shape == (1, 1, 3) and one.stats.samples_shaded == 1
    side = int(math.isqrt(Settings().max_samples))
    big = zraster.render_result(scene([{"primitive": {"type": "sphere", "segments": 64, "rings": 32}}],
                                      width=side, height=side))
    assert big.image.shape == (side, side, 3)
    assert big.stats.samples_shaded > side * side // 20


@stress
@given(st.integers(0, 2**32 - 1), st.floats(0, 80), st.floats(0, 360), st.sampled_from([1, 4, 16]),
       st.sampled_from([3.0, 40.0, 1e4]))
def test_random_meshes_are_watertight(seed, tilt, spin, samples, size):
    # A jittered grid larger than the view: every sample is covered exactly once,
    # whatever the tilt, and also when the guard band has to clip it.
    rng = np.random.default_rng(seed)
    positions, triangles = grid_mesh(12, size=size)
    step = size / 12
    positions[:, :2] += rng.uniform(-0.2, 0.2, (len(positions), 2)) * step  # small enough never to fold
    doc = {"width": 40, "height": 30, "ambient": 1,
           "camera": {"eye": [0, 0, 1.5], "near": 0.05, "far": 1e6},
           "objects": [{"mesh": {"positions": positions, "triangles": triangles},
                        "transform": {"rotate_deg": [tilt * 0.5, 0, spin]}, "material": emissive([1, 1, 1])}],
           "render": {"cull": "none", "samples": samples}}
    r = zraster.render_result(doc)
    assume(r.stats.samples_shaded > 0)
    assert r.stats.fragments_tested == r.stats.samples_shaded
    if size >= 40 and tilt <= 30:  # the grid then covers the whole view
        assert r.stats.samples_shaded == 40 * 30 * samples


def floor_of_1e5_units(material):
    """A 10^5-unit square floor, an 8 x 8 grid of shared edges, level at y = 0: the triangle
    under the origin reaches 2000 units to its right and 8500 to its left, so where the near
    plane cuts it the guard band cuts it on both sides, 2^31 subpixels apart."""
    positions, triangles = grid_mesh(8, size=1e5)
    return {"mesh": {"positions": positions.tolist(), "triangles": triangles.tolist()},
            "transform": {"rotate_deg": [-90, 0, 0], "translate": [4000, 0, -2000]}, "material": material}


def widest_strip(side, samples, across, objects, **over):
    """A 4 px strip `side` px long (`across`: a row, else a column), the eye 1 unit above a
    floor of 10^5 units that runs through the near plane under it, 90 degrees along the strip."""
    width, height = (side, 4) if across else (4, side)
    fov = 90.0 if not across else 2 * math.degrees(math.atan(4 / side))
    return {"width": width, "height": height, "background": [0.1, 0.1, 0.15], "ambient": 0.2,
            "camera": {"eye": [0, 1, 0], "target": [0, 0.6, -10], "fov_y_deg": fov, "near": 0.05, "far": 2e5},
            "lights": [{"type": "point", "position": [3, 6, 2]},
                       {"type": "directional", "direction": [-1, -1, -0.3], "intensity": 0.3}],
            "objects": objects, "render": {"samples": samples, "cull": "none"}, **over}


def spheres_on_the_floor():
    return [{"primitive": {"type": "sphere", "radius": 0.6 + 0.1 * i, "segments": 24, "rings": 12},
             "transform": {"translate": [x, 0.6, -10 - 2 * i]}, "material": {"color": [0.9, 0.3 + 0.1 * i, 0.2]}}
            for i, x in enumerate([-9, -4, -0.5, 3, 8.5])]


# The largest images, at the fewest sub-pixel bits (16 up to 8192 px, 15, 14 at 32768): their
# coordinates come nearest the int64 limits of the edge functions, which the sanitizer build
# (make sanitize) checks on these tests. The core matched the reference on every pixel of
# these strips; at most 1 in 10^4 pixels may be off by one level, none by more.
WIDEST = [8192, 16384, 32768]


@pytest.mark.parametrize("side", WIDEST)
@pytest.mark.parametrize("samples", [1, 16])
@pytest.mark.parametrize("across", [True, False], ids=["row", "column"])
def test_the_widest_images_match_the_reference(side, samples, across):
    floor = floor_of_1e5_units({"color": [0.6, 0.55, 0.5], "ks": 0.3})
    doc = widest_strip(side, samples, across, [floor] + spheres_on_the_floor())
    got = finite_render(doc).image.astype(int)
    want = reference.render(doc).astype(int)
    diff = np.abs(got - want).max(axis=-1)
    assert (diff > 1).sum() == 0, f"off by more than one level at (y, x) {np.argwhere(diff > 1)[:10].tolist()}"
    assert (diff == 1).sum() <= diff.size // 10**4, f"{(diff == 1).sum()} pixels off by one"
    assert (want != np.round(255 * np.array(doc["background"]))).any(axis=-1).mean() > 0.5  # mostly floor


@pytest.mark.parametrize("side", WIDEST)
@pytest.mark.parametrize("samples", [1, 16])
@pytest.mark.parametrize("across", [True, False], ids=["row", "column"])
def test_the_widest_images_cover_each_sample_of_a_floor_once(side, samples, across):
    # Near-plane and guard-band clipping cut the floor's shared edges: no crack, no overlap.
    doc = widest_strip(side, samples, across, [floor_of_1e5_units(emissive([1, 1, 1]))], ambient=1, lights=[])
    r = finite_render(doc)
    covered = (r.image == 255).all(axis=-1)
    assert r.stats.fragments_tested == r.stats.samples_shaded  # no sample covered twice
    if across:  # the strip looks down at the floor: every sample
        assert covered.all() and r.stats.samples_shaded == side * 4 * samples
    else:  # the floor below the horizon, the sky above, and one row of pixels between
        rows = covered.all(axis=1)
        assert rows[-side // 4:].all() and not rows[: side // 4].any()


# The depth precision docs/accuracy.md documents: surfaces 1e-11 of their distance apart.
DEPTH_PRECISION = 1e-11


@stress
@given(st.permutations(range(5)), st.floats(1e-2, 10), st.integers(1, 7), st.floats(0.001, 0.95),
       st.floats(0, 75), st.sampled_from(["perspective", "orthographic"]), st.sampled_from(["plane", "incremental"]))
def test_separated_surfaces_win_by_depth_in_any_draw_order(order, near, decades, where, tilt, projection, depth):
    # Five parallel screen-filling quads, tilted alike, each DEPTH_PRECISION of the distance
    # behind the next: the nearest shows everywhere, whatever the order they are drawn in.
    far = near * 10.0 ** decades
    d0 = near + where * (far - near)
    colors = [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1]]
    quads = []
    for k in order:
        d = d0 * (1 + k * DEPTH_PRECISION)
        assume(d * 1.5 < far)
        h = 10 * d + 2  # beyond the view in both projections
        quads.append({"mesh": {"positions": [[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]],
                               "triangles": [[0, 1, 2], [0, 2, 3]]},
                      "transform": {"rotate_deg": [tilt, 0, 0], "translate": [0, 0, -d]},
                      "material": emissive(colors[k])})
    doc = {"width": 16, "height": 12, "ambient": 1,
           "camera": {"projection": projection, "eye": [0, 0, 0], "target": [0, 0, -1], "near": near, "far": far},
           "objects": quads, "render": {"depth": depth}}
    image = zraster.render(doc)
    shown = image.any(axis=-1)
    assert (image[shown] == np.array(colors[0]) * 255).all()


@stress
@given(st.integers(0, 2**32 - 1), st.sampled_from(["plane", "incremental"]), st.sampled_from([1, 4]))
def test_renders_are_identical_run_to_run_and_for_any_thread_count(seed, depth, samples):
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-1, 1, (30, 3))
    triangles = rng.integers(0, 30, (60, 3))
    doc = scene([{"mesh": {"positions": positions, "triangles": triangles}}], width=48, height=70,
                render={"cull": "none", "samples": samples, "depth": depth})
    first = zraster.render_result(doc, linear=True, depth=True, threads=1)
    for threads in (1, 2, 3, 8):
        again = zraster.render_result(doc, linear=True, depth=True, threads=threads)
        np.testing.assert_array_equal(first.linear, again.linear)
        np.testing.assert_array_equal(first.image, again.image)
        np.testing.assert_array_equal(first.depth, again.depth)
        assert first.stats.fragments_tested == again.stats.fragments_tested


unit = st.floats(0, 1)
edge = st.sampled_from([0.0, 1.0, 1e-300, 5e-324, 0.5, 1 - 2**-53, 0.0031308, 0.04045])


@stress
@given(st.lists(st.tuples(st.one_of(unit, edge), st.one_of(unit, edge), st.one_of(unit, edge)), min_size=1, max_size=20),
       st.sampled_from(["srgb", "xyz", "xyy", "yiq", "cmy", "cmyk", "hsv", "hls", "lab"]))
def test_color_round_trips_on_random_and_boundary_inputs(colors, space):
    rgb = np.array(colors, dtype=np.float64)
    back = zraster.convert(zraster.convert(rgb, "rgb", space), space, "rgb")
    np.testing.assert_allclose(back, rgb, rtol=0, atol=1e-9)


@stress
@given(st.lists(st.tuples(extreme, extreme, extreme), min_size=1, max_size=10),
       st.sampled_from(["rgb", "srgb", "xyz", "xyy", "yiq", "cmy", "hsv", "hls", "lab"]),
       st.sampled_from(["rgb", "srgb", "xyz", "xyy", "yiq", "cmy", "cmyk", "hsv", "hls", "lab", "dominant"]))
def test_any_conversion_of_any_finite_input_is_finite_or_a_clear_error(colors, src, dst):
    try:
        out = zraster.convert(np.array(colors), src, dst)
    except ValueError as e:
        assert str(e).startswith("values[")
    else:
        assert np.isfinite(out).all()
