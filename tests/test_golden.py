"""Golden scenes: the core against the independent float64 reference renderer.

The reference is exact (unsnapped float64 edges). The core snaps vertices to 1/65536 px
at these sizes (16 sub-pixel bits) and shades from the unsnapped positions: every pixel of
every golden scene is identical to the reference's. Where one is not, the test names it.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

import reference
import zraster
from scenes import grid_mesh, lit_spheres

W, H = 128, 96
LIGHTS = [{"type": "point", "position": [3, 4, 5], "intensity": [0.9, 0.85, 0.8]},
          {"type": "directional", "direction": [-1, -0.6, -0.4], "intensity": [0.2, 0.25, 0.4]}]


def base(**over):
    doc = {"width": W, "height": H, "background": [0.05, 0.05, 0.08], "ambient": 0.15,
           "camera": {"eye": [0.5, 1.2, 4.5], "target": [0, 0, 0]}, "lights": LIGHTS}
    doc.update(copy.deepcopy(over))
    return doc


def wavy_surface():
    p, t = grid_mesh(24, size=3.0)
    p[:, 2] = 0.25 * np.sin(3 * p[:, 0]) * np.cos(2 * p[:, 1])
    return {"mesh": {"positions": p.tolist(), "triangles": t.tolist()},  # no normals: area-weighted
            "transform": {"rotate_deg": [-70, 0, 10], "translate": [0, -0.6, 0]},
            "material": {"color": [0.3, 0.8, 0.4], "ks": 0.3, "ns": 16}}


def cubes_sharing_materials():
    """A row of touching cubes whose materials repeat in runs; b, c and d each differ from a
    in one value only (the color, ns, ks)."""
    a = {"color": [0.9, 0.3, 0.2], "ks": 0.6, "ns": 3}
    b, c, d = dict(a, color=[0.2, 0.6, 0.9]), dict(a, ns=30), dict(a, ks=0.0)
    return [{"primitive": {"type": "cube", "size": 0.7}, "material": m,
             "transform": {"rotate_deg": [15, 20, 0], "translate": [0.62 * i - 2.5, 0.08 * i - 0.3, 0]}}
            for i, m in enumerate([a, a, b, a, c, c, a, d, b])]


GOLDEN = {
    "lit_triangle": base(objects=[{"mesh": {"positions": [[-1, -0.8, 0], [1.2, -0.5, 0.2], [0, 1, -0.3]],
                                            "triangles": [[0, 1, 2]],
                                            "normals": [[0, 0, 1], [0.3, 0, 1], [-0.2, 0.4, 1]]},
                                   "material": {"color": [0.9, 0.7, 0.2], "ks": 0.6, "ns": 40}}]),
    "two_spheres_blinn": dict(lit_spheres(W, H)),
    "two_spheres_phong_specular": dict(lit_spheres(W, H), render={"specular": "phong"}),
    "spheres_gouraud": dict(lit_spheres(W, H), render={"shading": "gouraud"}),
    "cube_flat_rotated": base(objects=[{"primitive": {"type": "cube", "size": 1.5},
                                        "transform": {"rotate_deg": [25, 35, 10]},
                                        "material": {"color": [0.8, 0.3, 0.3], "ks": 0.5}}],
                              render={"shading": "flat"}),
    "pyramid_cull_front_two_sided": base(objects=[{"primitive": {"type": "pyramid", "base": 2, "height": 1.6},
                                                   "transform": {"rotate_deg": [0, 30, 0], "translate": [0, -0.6, 0]},
                                                   "material": {"color": [0.9, 0.8, 0.3]}}],
                                         render={"cull": "front"}),
    "orthographic_cube_on_plane": base(camera={"projection": "orthographic", "eye": [3, 2.5, 4], "ortho_height": 3.5},
                                       objects=[{"primitive": {"type": "cube", "size": 1},
                                                 "material": {"color": [0.3, 0.5, 0.9]}},
                                                {"primitive": {"type": "plane", "size": 4},
                                                 "transform": {"translate": [0, -0.5, 0]},
                                                 "material": {"color": [0.7, 0.7, 0.7], "ks": 0}}]),
    "floor_through_the_near_plane": base(camera={"eye": [0, 0.5, 0], "target": [0, 0.3, -1], "near": 0.2},
                                         objects=[{"primitive": {"type": "plane", "size": 60},
                                                   "material": {"color": [0.6, 0.5, 0.4]}},
                                                  {"primitive": {"type": "sphere", "radius": 0.5, "segments": 20, "rings": 10},
                                                   "transform": {"translate": [0.3, 0.5, -3]}}]),
    "area_light_panel": base(lights=[{"type": "area", "position": [0, 2.5, 1], "u": [2, 0, 0], "v": [0, 0, 1.5],
                                      "samples": [4, 3], "intensity": [1.2, 1.1, 0.9]}],
                             objects=[{"primitive": {"type": "plane", "size": 4},
                                       "transform": {"translate": [0, -0.8, 0]}},
                                      {"primitive": {"type": "sphere", "radius": 0.7, "segments": 24, "rings": 12},
                                       "material": {"color": [0.8, 0.4, 0.9], "ks": 0.4, "ns": 50}}]),
    "supersampled_srgb": dict(lit_spheres(W, H), render={"samples": 4, "encoding": "srgb"}),
    "sixteen_samples_gouraud": base(objects=[{"primitive": {"type": "cube"},
                                              "transform": {"rotate_deg": [30, 45, 0], "scale": 0.8}}],
                                    render={"samples": 16, "shading": "gouraud"}),
    "incremental_depth_interpenetrating": base(objects=[
        {"primitive": {"type": "sphere", "radius": 1, "segments": 24, "rings": 12},
         "material": {"color": [0.9, 0.3, 0.2]}},
        {"primitive": {"type": "cube", "size": 1.4}, "transform": {"rotate_deg": [20, 40, 0], "translate": [0.4, 0, 0.2]},
         "material": {"color": [0.2, 0.7, 0.9]}}], render={"depth": "incremental"}),
    "nonuniform_matrix_and_derived_normals": base(objects=[wavy_surface(), {
        "primitive": {"type": "sphere", "radius": 1, "segments": 24, "rings": 12},
        "transform": [[0.5, 0, 0, 0.8], [0, 1.0, 0, 0.2], [0, 0, 0.7, -0.5], [0, 0, 0, 1]],
        "material": {"color": [0.9, 0.9, 0.3]}}]),
    "cubes_sharing_materials": base(objects=cubes_sharing_materials()),
    "cubes_sharing_materials_flat": base(objects=cubes_sharing_materials(), render={"shading": "flat"}),
    "colored_lights_many": base(lights=[{"type": "point", "position": [np.cos(a) * 3, 2, np.sin(a) * 3 + 1],
                                         "intensity": [abs(np.cos(a)) * 0.5, abs(np.sin(a)) * 0.5, 0.3]}
                                        for a in np.linspace(0, 6, 8)],
                                objects=[{"primitive": {"type": "sphere", "radius": 1.2, "segments": 32, "rings": 16},
                                          "material": {"color": [1, 1, 1], "ks": 0.7, "ns": 24}}]),
}


def pixels_unlike(got, want, most=20):
    """The pixels where got differs from want, as "(x, y) got/want" lines, at most `most`."""
    ys, xs = np.nonzero((got != want).any(axis=-1))
    lines = [f"({x}, {y}) {tuple(got[y, x])}/{tuple(want[y, x])}" for y, x in zip(ys[:most], xs[:most])]
    return "; ".join(lines) + (f"; and {len(ys) - most} more" if len(ys) > most else "")


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_golden_scene_matches_the_reference(name):
    doc = GOLDEN[name]
    got = zraster.render(doc)
    want = reference.render(doc)
    assert (got == want).all(), f"{name}: pixels (x, y) core/reference unlike: {pixels_unlike(got, want)}"
    assert (want != np.asarray(np.floor(255 * np.asarray(doc.get("background", [0, 0, 0])) + 0.5),
                               np.uint8)).any(axis=-1).mean() > 0.05  # the scene shows something
