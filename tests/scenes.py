"""Scene builders shared by the tests."""

from __future__ import annotations

import copy

import numpy as np


def grid_mesh(n: int, size: float = 1.6):
    """An n x n grid of quads (shared vertices) in the z = 0 plane, facing +z."""
    xs = np.linspace(-size / 2, size / 2, n + 1)
    X, Y = np.meshgrid(xs, xs)
    positions = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    tris = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            b, c, d = a + 1, a + n + 2, a + n + 1
            tris += [[a, b, c], [a, c, d]]
    return positions, np.array(tris, dtype=np.uint32)


def emissive(color):
    """A material that shows exactly `color` under ambient 1 and no lights."""
    return {"color": list(color), "ka": 1, "kd": 0, "ks": 0}


def flat_scene(objects, width=64, height=64, **extra):
    """Orthographic, face-on, ambient 1, no lights: every covered pixel shows its color."""
    doc = {"width": width, "height": height, "ambient": 1,
           "camera": {"projection": "orthographic", "eye": [0, 0, 5], "ortho_height": 2},
           "objects": objects}
    doc.update(copy.deepcopy(extra))
    return doc


def quad(z=0.0, half=1.0, color=(1, 1, 1), material=None):
    """Two triangles covering [-half, half]^2 at depth z, facing +z."""
    return {"mesh": {"positions": [[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]],
                     "triangles": [[0, 1, 2], [0, 2, 3]]},
            "material": material or emissive(color)}


def lit_spheres(width=96, height=72):
    """A small lit scene with the contract's example features."""
    return {
        "width": width, "height": height, "background": [0.05, 0.05, 0.08],
        "camera": {"eye": [0, 1.5, 5], "target": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": 45},
        "ambient": [0.2, 0.2, 0.2],
        "lights": [{"type": "point", "position": [4, 6, 5], "intensity": [1, 1, 1]},
                   {"type": "directional", "direction": [-1, -1, -0.5], "intensity": 0.4}],
        "objects": [
            {"primitive": {"type": "sphere", "radius": 1, "segments": 24, "rings": 12},
             "transform": {"translate": [-1.1, 0, 0]},
             "material": {"color": [0.9, 0.2, 0.2], "ka": 0.3, "kd": 0.7, "ks": 0.5, "ns": 64}},
            {"primitive": {"type": "sphere", "radius": 0.8, "segments": 24, "rings": 12},
             "transform": {"translate": [0.9, 0.1, -0.6]},
             "material": {"color": [0.2, 0.4, 0.9]}},
        ],
    }
