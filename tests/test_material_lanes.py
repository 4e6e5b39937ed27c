"""Samples of many materials are lit side by side in the same SIMD lanes: each sample's light
must be what its own material gives it, to the bit, whatever its neighbours' materials are."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import zraster
from bench import sweep

# No specular; a fractional, a zero and a large shininess; two whole ones differing by one bit.
MATERIALS = [{"color": [0.8, 0.3, 0.2], "ks": 0.0, "ns": 32},
             {"color": [0.2, 0.7, 0.9], "ka": 0.3, "kd": 0.5, "ks": 0.4, "ns": 7.5},
             {"color": [0.9, 0.9, 0.4], "ks": 0.6, "ns": 0},
             {"color": [0.5, 0.2, 0.8], "kd": 0.0, "ks": 0.5, "ns": 64},
             {"color": [0.3, 0.9, 0.3], "ks": 0.3, "ns": 65},
             {"color": [0.6, 0.6, 0.6], "ks": 0.2, "ns": 5000}]


def tiles(specular: str, samples: int) -> dict:
    doc = sweep.scene(replace(sweep.BASE, grid=(40, 24), lights=3, samples=samples), 160, 90)
    doc["lights"].append({"type": "directional", "direction": [0.3, -0.2, -1], "intensity": 0.5})
    doc["render"]["specular"] = specular
    return doc


def with_materials(doc: dict, pick) -> dict:
    return dict(doc, objects=[dict(o, material=pick(i)) for i, o in enumerate(doc["objects"])])


def simd_paths() -> list[str]:
    doc = {"width": 1, "height": 1}
    paths = []
    for simd in ("baseline", "avx2", "avx512"):
        try:
            zraster.render_result(doc, simd=simd)
            paths.append(simd)
        except zraster.SceneError:
            pass  # this CPU has no such instructions
    return paths


def pure_pixels(doc: dict, which: np.ndarray) -> np.ndarray:
    """Per pixel, the material index all its samples show, else -1: the tiles drawn in ambient
    light alone with colors (m/8, (m/8)^2), exact in binary, so that a pixel's means are
    (m/8, (m/8)^2) only if every sample is m's (a mean of squares is the square of the mean
    only for equal values). The background is none of them. Flat shading: its faces are lit
    apart from the samples' lanes, which are what is under test."""
    ids = with_materials(doc, lambda i: {"color": [which[i] / 8, (which[i] / 8) ** 2, 0.0], "ka": 1.0, "kd": 0.0,
                                         "ks": 0.0})
    ids.update(ambient=1.0, lights=[], background=[0.95, 0.95, 0.0], render=dict(doc["render"], shading="flat"))
    linear = zraster.render_result(ids, linear=True).linear
    out = np.full(linear.shape[:2], -1)
    for m in range(len(MATERIALS)):
        out[(linear[..., 0] == np.float32(m / 8)) & (linear[..., 1] == np.float32((m / 8) ** 2))] = m
    return out


@pytest.mark.parametrize("simd", simd_paths())
@pytest.mark.parametrize("specular, samples", [("blinn", 1), ("phong", 1), ("blinn", 4)])
def test_each_sample_is_lit_by_its_own_material_beside_others(simd, specular, samples):
    doc = tiles(specular, samples)
    which = np.random.default_rng(5).integers(len(MATERIALS), size=len(doc["objects"]))  # neighbours differ
    mixed = zraster.render_result(with_materials(doc, lambda i: MATERIALS[which[i]]), linear=True, simd=simd)
    pure = pure_pixels(doc, which)
    for m, material in enumerate(MATERIALS):
        alone = zraster.render_result(with_materials(doc, lambda i: material), linear=True, simd=simd)
        mine = pure == m
        assert mine.sum() > 100
        assert np.array_equal(mixed.linear[mine], alone.linear[mine]), material
        assert np.array_equal(mixed.image[mine], alone.image[mine]), material
    # specular evaluations are counted for the samples whose material has specular, and only those
    only_m = [zraster.render_result(with_materials(doc, lambda i, m=m: MATERIALS[m] if which[i] == m else
                                                   dict(MATERIALS[m], ks=0.0)), simd=simd).stats.specular_evaluations
              for m in range(len(MATERIALS))]
    assert only_m[0] == 0 and mixed.stats.specular_evaluations == sum(only_m)
