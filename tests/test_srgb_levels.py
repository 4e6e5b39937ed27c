"""The stored sRGB level of every intensity is the scene format's: floor(255 * srgb(clamp(I)) + 1/2)
with the curve 12.92 I or 1.055 I^(1/2.4) - 0.055, computed here with libm's pow as the
formula reads. The core decides levels by the 255 boundaries in linear light between them;
the intensities that could go either way are the doubles around those boundaries, so each
one's neighbourhood is checked double by double, through the pixels of a real render."""

from __future__ import annotations

import math
import random
import struct

import numpy as np
import pytest

import zraster

NEIGHBOURS = 48  # doubles checked on each side of each boundary


def level_by_formula(c: float) -> int:
    c = min(1.0, max(0.0, c))
    c = 12.92 * c if c <= 0.0031308 else 1.055 * math.pow(c, 1 / 2.4) - 0.055
    return int(255 * c + 0.5)


def bits(c: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", c))[0]


def from_bits(b: int) -> float:
    return struct.unpack("<d", struct.pack("<Q", b))[0]


def boundary(level: int) -> float:
    """The smallest double of [0, 1] the formula gives `level`, bisected over the doubles' bits."""
    low, high = 0, bits(1.0)
    while low < high:
        mid = (low + high) // 2
        if level_by_formula(from_bits(mid)) >= level:
            high = mid
        else:
            low = mid + 1
    return from_bits(low)


BOUNDARIES = [boundary(level) for level in range(1, 256)]


def pixel_levels(values: list[float], samples: int = 1, ambient: float = 1.0) -> np.ndarray:
    """The sRGB levels a render stores for intensities, three to a pixel: each pixel is its own
    square of an orthographic view, lit by ambient light alone (ka 1), so that its intensity is
    its material's color times the ambient, to the bit."""
    values = values + [0.0] * (-len(values) % 3)
    colors = np.asarray(values).reshape(-1, 3)
    width = 128
    height = -(-len(colors) // width)
    square = {"positions": [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], "triangles": [[0, 1, 2], [0, 2, 3]]}
    objects = [{"mesh": "pixel", "transform": {"translate": [i % width - width / 2, height / 2 - i // width - 1, 0]},
                "material": {"color": [float(c) for c in color], "ka": 1.0, "kd": 0.0, "ks": 0.0}}
               for i, color in enumerate(colors)]
    doc = {"width": width, "height": height, "ambient": ambient, "meshes": {"pixel": square}, "objects": objects,
           "camera": {"projection": "orthographic", "ortho_height": height, "eye": [0, 0, 5]},
           "render": {"samples": samples, "encoding": "srgb"}}
    image = zraster.render(doc)
    return image.reshape(-1, 3)[: len(colors)].ravel()[: len(values)]


def around_boundaries(neighbours: int) -> list[float]:
    out = []
    for c in BOUNDARIES:
        b = bits(c)
        out += [from_bits(b + k) for k in range(-neighbours, neighbours)]
    return out


def test_boundaries_rise_and_sit_where_the_inverse_curve_puts_them():
    assert BOUNDARIES == sorted(set(BOUNDARIES))
    for level, c in enumerate(BOUNDARIES, start=1):
        y = (level - 0.5) / 255
        expected = y / 12.92 if y <= 0.04045 else ((y + 0.055) / 1.055) ** 2.4
        assert c == pytest.approx(expected, rel=1e-9)


def test_every_double_around_every_boundary_gets_the_formulas_level():
    values = around_boundaries(NEIGHBOURS)
    got = pixel_levels(values)
    expected = [level_by_formula(c) for c in values]
    wrong = [(c, int(g), e) for c, g, e in zip(values, got, expected) if g != e]
    assert not wrong, wrong[:5]
    # the neighbourhoods are where levels change: each holds its boundary's two levels
    assert {(e - 1) % 256 for e in expected[NEIGHBOURS::2 * NEIGHBOURS]} == set(range(255))


def test_random_and_edge_intensities_get_the_formulas_level():
    rng = random.Random(31)
    values = [rng.random() for _ in range(6000)]
    values += [rng.random() * 2 ** -rng.randint(0, 30) for _ in range(6000)]  # small ones too, on a log scale
    values += [0.0, 1.0, 2.0, 1e300, 2 ** -14, math.nextafter(2 ** -14, 0), math.nextafter(2 ** -14, 1), 5e-324,
               0.0031308, math.nextafter(0.0031308, 1), math.nextafter(1.0, 0)]
    values += [k / 128 * 2.0 ** -e for e in range(1, 15) for k in range(64, 129)]  # the buckets' edges
    got = pixel_levels(values)
    assert [int(g) for g in got] == [level_by_formula(c) for c in values]


def test_resolved_samples_get_the_level_of_their_mean():
    # four samples of c sum as ((c + c) + c) + c and are scaled by 1/4, as the resolve does
    values = around_boundaries(8)
    got = pixel_levels(values, samples=4)
    assert [int(g) for g in got] == [level_by_formula((((c + c) + c) + c) * 0.25) for c in values]


def test_background_gets_the_formulas_level():
    for c in BOUNDARIES[::17] + [math.nextafter(b, 0) for b in BOUNDARIES[::17]]:
        image = zraster.render({"width": 1, "height": 1, "background": [c, c, c], "render": {"encoding": "srgb"}})
        assert int(image[0, 0, 0]) == level_by_formula(c), c
