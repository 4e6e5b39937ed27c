"""A render's geometry arrays hold nothing twice (stats.memory_geometry, a deterministic count).

An object without normals gets area-weighted vertex normals: their sums live where the
drawn triangles go next, so deriving normals costs no memory of its own, unless a mesh has
too few triangles for its positions; then they get an array, and the image is the same.
"""

from __future__ import annotations

import numpy as np

import zraster
from scenes import grid_mesh


def surface(normals: bool, unused: int = 0) -> dict:
    """A lit wavy grid of 2 x 24^2 triangles, with `unused` positions no triangle names."""
    p, t = grid_mesh(24, size=3.0)
    p[:, 2] = 0.25 * np.sin(3 * p[:, 0]) * np.cos(2 * p[:, 1])
    p = np.vstack([p, np.tile([[5.0, 5.0, 5.0]], (unused, 1))])
    mesh = {"positions": p, "triangles": t}
    if normals:
        mesh["normals"] = np.tile([[0.0, 0.3, 1.0]], (len(p), 1))
    return {"width": 96, "height": 64, "ambient": 0.1, "camera": {"eye": [0, -3, 3]},
            "lights": [{"type": "point", "position": [2, -2, 4], "intensity": 1}],
            "objects": [{"mesh": mesh, "material": {"color": [0.3, 0.8, 0.4], "ks": 0.3, "ns": 16}}]}


def test_derived_normals_take_no_memory_of_their_own():
    derived, given = (zraster.render_result(surface(normals)) for normals in (False, True))
    assert derived.stats.triangles_rasterized == given.stats.triangles_rasterized > 0
    assert derived.stats.memory_geometry == given.stats.memory_geometry
    assert not np.array_equal(derived.image, given.image)  # the normals did differ


def test_a_mesh_with_more_positions_than_its_triangles_hold_draws_the_same_image():
    unused = 20_000  # their sums (24 B each) outgrow the room of the triangles' slots
    plain = zraster.render_result(surface(False))
    padded = zraster.render_result(surface(False, unused))
    np.testing.assert_array_equal(padded.image, plain.image)
    given = zraster.render_result(surface(True, unused))
    assert padded.stats.memory_geometry - given.stats.memory_geometry == 24 * (25 * 25 + unused)
