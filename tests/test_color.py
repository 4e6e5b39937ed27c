"""Color models against published values, colorsys, and round trips."""

from __future__ import annotations

import colorsys
import itertools
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import zraster
from zraster import convert

RNG = np.random.default_rng(20261213)
CUBE = RNG.random((300, 3))
CORNERS = np.array(list(itertools.product([0.0, 1.0], repeat=3)))


# ---- published values ------------------------------------------------------------

def test_srgb_to_xyz_matrix_is_iec_61966_2_1_to_four_decimals():
    # IEC 61966-2-1:1999, equation (F.7) as printed.
    printed = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
    derived = convert(np.eye(3), "rgb", "xyz").T  # columns are the primaries
    np.testing.assert_array_equal(derived.round(4), printed)


def test_xyz_of_white_and_primaries():
    np.testing.assert_allclose(convert([1, 1, 1], "rgb", "xyz"), [0.95045592705, 1, 1.08905775076], atol=1e-11)
    # Each primary's chromaticity is the sRGB one: R (0.64, 0.33), G (0.30, 0.60), B (0.15, 0.06).
    for rgb, xy in (([1, 0, 0], (0.64, 0.33)), ([0, 1, 0], (0.30, 0.60)), ([0, 0, 1], (0.15, 0.06))):
        np.testing.assert_allclose(convert(rgb, "rgb", "xyy")[:2], xy, atol=1e-12)
    np.testing.assert_allclose(convert([1, 1, 1], "rgb", "xyy"), [0.3127, 0.3290, 1.0], atol=1e-12)


@pytest.mark.parametrize("srgb,lab", [
    # Bruce Lindbloom's calculator, sRGB with D65; it uses the tabulated white
    # (0.95047, 1, 1.08883), so agreement is to about 0.01.
    ([1, 0, 0], [53.2408, 80.0925, 67.2032]),
    ([0, 1, 0], [87.7347, -86.1827, 83.1793]),
    ([0, 0, 1], [32.2970, 79.1875, -107.8602]),
    ([0.5, 0.5, 0.5], [53.3890, 0, 0]),
    ([1, 1, 1], [100, 0, 0]),
    ([0, 0, 0], [0, 0, 0]),
])
def test_lab_of_srgb_colors_matches_the_published_table(srgb, lab):
    np.testing.assert_allclose(convert(srgb, "srgb", "lab"), lab, atol=0.01)


def test_lab_of_white_is_exactly_100_0_0():
    assert convert([1, 1, 1], "rgb", "lab").tolist() == [100.0, 0.0, 0.0]


def test_yiq_of_white_and_red():
    assert convert([1, 1, 1], "rgb", "yiq").tolist() == [1.0, 0.0, 0.0]  # exactly, as an encoder must
    np.testing.assert_allclose(convert([1, 0, 0], "rgb", "yiq"), [0.299, 0.596, 0.211], atol=1e-12)


def test_yiq_inverse_is_exact_not_rounded():
    forward = np.array([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])
    rgb = convert(np.eye(3), "yiq", "rgb").T
    np.testing.assert_allclose(rgb @ forward, np.eye(3), atol=1e-14)


def test_srgb_curve_thresholds_and_odd_extension():
    np.testing.assert_allclose(convert([0.0031308, 0.5, 1.0], "rgb", "srgb"),
                               [0.0031308 * 12.92, 1.055 * 0.5 ** (1 / 2.4) - 0.055, 1.0], rtol=1e-15)
    np.testing.assert_allclose(convert([0.04045, 0.5, 2.0], "srgb", "rgb"),
                               [0.04045 / 12.92, ((0.5 + 0.055) / 1.055) ** 2.4, ((2 + 0.055) / 1.055) ** 2.4])
    np.testing.assert_allclose(convert([-0.5, -0.001, 2.0], "rgb", "srgb"),
                               -convert([0.5, 0.001, -2.0], "rgb", "srgb"), rtol=1e-15)


# ---- colorsys --------------------------------------------------------------------

def _wrapped(h):
    return 0.0 if h >= 1.0 else h


@pytest.mark.parametrize("space,forward,backward", [
    ("hsv", colorsys.rgb_to_hsv, colorsys.hsv_to_rgb),
    ("hls", colorsys.rgb_to_hls, colorsys.hls_to_rgb),
])
def test_hsv_and_hls_agree_with_colorsys(space, forward, backward):
    got = convert(CUBE, "rgb", space)
    want = np.array([forward(*c) for c in CUBE])
    want[:, 0] = [_wrapped(h) for h in want[:, 0]]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    params = RNG.random((300, 3))
    np.testing.assert_allclose(convert(params, space, "rgb"), [backward(*p) for p in params], rtol=0, atol=1e-15)


def test_hue_wraps_into_zero_one():
    color = [1.0, 0.0, 1.2e-16]
    assert colorsys.rgb_to_hsv(*color)[0] == 1.0  # what the contract's wrap rule is for
    assert convert(color, "rgb", "hsv")[0] == 0.0
    assert convert([0.3, 0.3, 0.3], "rgb", "hsv").tolist() == [0.0, 0.0, 0.3]  # grays: H = S = 0
    assert convert([0.3, 0.3, 0.3], "rgb", "hls").tolist() == [0.0, 0.3, 0.0]


# ---- properties of light ---------------------------------------------------------

def test_wavelength_555_is_the_peak_of_ybar():
    # CIE 1931 2-degree table at 555 nm, as printed: 0.5120501, 1.0000000, 0.005749999.
    np.testing.assert_array_equal(convert([555], "wavelength", "xyz"), [0.5120501, 1.0, 0.005749999])
    xyz = convert([[554.5]], "wavelength", "xyz")[0]  # linear between table entries
    np.testing.assert_allclose(xyz, (convert([554], "wavelength", "xyz") + convert([555], "wavelength", "xyz")) / 2)


def test_dominant_of_monochromatic_light_is_its_own_wavelength():
    lam = np.concatenate([np.arange(380.0, 700.0), RNG.uniform(380, 699, 200)])
    dom = convert(lam[:, None], "wavelength", "dominant")
    np.testing.assert_allclose(dom[:, 0], lam, atol=1e-6)
    np.testing.assert_allclose(dom[:, 1], 1.0, atol=1e-6)


def test_dominant_between_699_and_700_is_a_wavelength_of_the_same_chromaticity():
    # From 699 nm on the table has z = 0 and x, y move by 1e-8 back and forth along
    # x + y = 1: several wavelengths share one chromaticity, and the shortest is given.
    lam = np.linspace(699.0, 700.0, 11)
    dom = convert(lam[:, None], "wavelength", "dominant")
    back = convert(dom[:, :1], "wavelength", "xyy")[:, :2]
    np.testing.assert_allclose(back, convert(lam[:, None], "wavelength", "xyy")[:, :2], atol=1e-7)
    np.testing.assert_allclose(dom[:, 1], 1.0, atol=1e-6)


def test_dominant_of_white_gray_magenta_and_the_primaries():
    lam, purity, Y = convert([1, 1, 1], "rgb", "dominant")
    assert (lam, purity) == (0.0, 0.0) and Y == pytest.approx(1.0, abs=1e-15)
    assert convert([0.2, 0.2, 0.2], "rgb", "dominant")[1] == 0.0
    lam, purity, _ = convert([1, 0, 1], "rgb", "dominant")
    assert lam < 0  # purple: the complementary wavelength, negated
    green = convert([0, 1, 0], "rgb", "dominant")[0]
    assert 540 < -lam < 560 and abs(-lam - green) < 5  # magenta's complement is green
    assert 0 < purity < 1
    # sRGB primaries' dominant wavelengths, as commonly published: 611.3, 549.1, 464.3 nm.
    np.testing.assert_allclose(convert(np.eye(3), "rgb", "dominant")[:, 0], [611.3, 549.1, 464.3], atol=0.05)


def test_purity_is_the_distance_ratio_to_the_locus():
    # Halfway (in chromaticity) between white and 520 nm light has purity 1/2.
    locus = convert([520], "wavelength", "xyy")
    x, y = (np.array([0.3127, 0.3290]) + locus[:2]) / 2
    dom = convert([x, y, 0.4], "xyy", "dominant")
    np.testing.assert_allclose(dom, [520, 0.5, 0.4], atol=1e-9)


# ---- round trips and edges -------------------------------------------------------

ROUND_TRIP = ["rgb", "srgb", "xyz", "xyy", "yiq", "cmy", "cmyk", "hsv", "hls", "lab"]


@pytest.mark.parametrize("space", ROUND_TRIP)
def test_round_trip_through_every_space(space):
    colors = np.vstack([CUBE, CORNERS])
    back = convert(convert(colors, "rgb", space), space, "rgb")
    np.testing.assert_allclose(back, colors, rtol=0, atol=1e-9)


@pytest.mark.parametrize("space", ["srgb", "xyz", "xyy", "yiq", "cmy", "lab"])
def test_out_of_gamut_values_pass_through_the_linear_spaces(space):
    colors = np.array([[1.5, -0.2, 0.3], [-0.4, 2.0, 0.1], [3.0, 3.0, -1.0]])
    np.testing.assert_allclose(convert(convert(colors, "rgb", space), space, "rgb"), colors, atol=1e-9)


def test_cube_only_models_outside_the_cube_follow_their_formulas():
    outside = np.array([[1.2, 0.5, -0.1], [-0.3, -0.1, -0.2], [0.4, 1.5, 0.9]])
    # cmyk: invertible wherever max(R, G, B) != 0 ...
    np.testing.assert_allclose(convert(convert(outside, "rgb", "cmyk"), "cmyk", "rgb"), outside, atol=1e-12)
    # ... and every color with max 0 is K = 1, which comes back as black.
    assert convert([-0.2, 0.0, -0.1], "rgb", "cmyk").tolist() == [0.0, 0.0, 0.0, 1.0]
    assert convert([0, 0, 0], "rgb", "cmyk").tolist() == [0.0, 0.0, 0.0, 1.0]
    # hsv, hls: colorsys's formulas as written, hue wrapped.
    for space, f in (("hsv", colorsys.rgb_to_hsv), ("hls", colorsys.rgb_to_hls)):
        want = np.array([f(*c) for c in outside])
        want[:, 0] = [_wrapped(h) for h in want[:, 0]]
        np.testing.assert_allclose(convert(outside, "rgb", space), want, atol=1e-15)
    # Where colorsys divides by zero (hsv of max = 0 above min), there is no value.
    with pytest.raises(ValueError, match=r"values\[0\]: this color has no finite value"):
        convert([0.0, -0.5, -0.2], "rgb", "hsv")
    # colorsys cannot take int(6 H) of a hue near the largest double (OverflowError); nor do we.
    with pytest.raises(OverflowError):
        colorsys.hsv_to_rgb(1e308, 0.5, 0.5)
    with pytest.raises(ValueError, match=r"values\[1\]: hue H is too large: 6 H is not finite"):
        convert([[0.5, 0.5, 0.5], [1e308, 0.5, 0.5]], "hsv", "rgb")
    np.testing.assert_allclose(convert([2.9e307, 0.5, 0.5], "hsv", "rgb"), colorsys.hsv_to_rgb(2.9e307, 0.5, 0.5))


def test_xyy_edges():
    np.testing.assert_array_equal(convert([0, 0, 0], "xyz", "xyy"), [0.3127, 0.3290, 0.0])
    np.testing.assert_array_equal(convert([0.3, 0.0, 0.0], "xyy", "xyz"), [0, 0, 0])
    with pytest.raises(ValueError, match=r"values\[1\]: xyY with y = 0 and Y != 0"):
        convert([[0.3, 0.3, 0.5], [0.3, 0.0, 0.5]], "xyy", "xyz")


# ---- the Python surface ----------------------------------------------------------

def test_shapes_one_color_many_colors_and_empty():
    assert convert([1, 0, 0], "rgb", "cmyk").shape == (4,)
    assert convert([[1, 0, 0], [0, 1, 0]], "rgb", "cmyk").shape == (2, 4)
    assert convert([0.1, 0.2, 0.3, 0.4], "cmyk", "rgb").shape == (3,)
    assert convert(550, "wavelength", "xyz").shape == (3,)
    empty = convert([], "rgb", "yiq")
    assert empty.shape == (0, 3) and empty.dtype == np.float64
    assert convert(np.empty((0, 3)), "rgb", "lab").shape == (0, 3)
    assert convert(np.array([[1, 0, 0]], dtype=np.int64), "rgb", "yiq").dtype == np.float64


@pytest.mark.parametrize("args,message", [
    (([1, 0, 0], "rgb", "hsl"), "to: unknown color space 'hsl'; known: rgb, srgb, xyz, xyy, yiq, cmy, cmyk, hsv, hls, lab, wavelength, dominant"),
    (([1, 0, 0], "RGB", "yiq"), "from: unknown color space 'RGB'"),
    (([1, 0], "rgb", "yiq"), "values: a rgb color has 3 components, got 2"),
    (([[1, 0, 0, 1]], "rgb", "yiq"), "values: a rgb color has 3 components, got 4"),
    (([1, 0, 0], "cmyk", "rgb"), "values: a cmyk color has 4 components, got 3"),
    (([[1, 0, 0], [0, float("nan"), 0]], "rgb", "yiq"), r"values[1]: NaN or infinity"),
    (([[1, 0, 0], [0, 0, 0], [float("inf"), 0, 0]], "rgb", "yiq"), r"values[2]: NaN or infinity"),
    (([[1, 0, 0], [0, "x", 0]], "rgb", "yiq"), "values[1][1]: expected a number, got 'x'"),
    (([[1, 0, 0], [True, 0, 0]], "rgb", "yiq"), "values[1][0]: expected a number, got True"),
    (([[1, 0, 0], [0, 0]], "rgb", "yiq"), "values[1]: a rgb color has 3 components, got 2"),
    (([[]], "rgb", "yiq"), "values: a rgb color has 3 components, got 0"),
    (("red", "rgb", "yiq"), "values: expected a color or a list of colors, got str"),
    (([1, 0, 0], "dominant", "rgb"), "from: dominant is a target space only"),
    (([550], "rgb", "wavelength"), "to: wavelength is a source space only"),
    (([300], "wavelength", "xyz"), "values[0]: wavelength 300.000000 nm outside 360 .. 830"),
    ((np.array([[True, False, True]]), "rgb", "yiq"), "values: expected numbers, got an array of bool"),
])
def test_bad_input_raises_value_error_saying_what_and_where(args, message):
    with pytest.raises(ValueError) as e:
        convert(*args)
    assert message in str(e.value)


def test_contiguous_float64_input_reaches_the_core_without_a_copy(monkeypatch):
    seen = []
    real = zraster.color._core.ffi

    class Spy:
        def __getattr__(self, name):
            return getattr(real, name)

        def from_buffer(self, ctype, obj, **kw):
            seen.append(obj)
            return real.from_buffer(ctype, obj, **kw)

    monkeypatch.setattr(zraster.color._core, "ffi", Spy())
    colors = RNG.random((1000, 3))
    out = convert(colors, "rgb", "lab")
    assert seen[0] is colors
    assert out.shape == (1000, 3)


@settings(max_examples=int(os.environ.get("ZRASTER_STRESS_EXAMPLES", "25")) * 8, deadline=None,
          derandomize=os.environ.get("ZRASTER_STRESS_RANDOM") is None, suppress_health_check=list(HealthCheck))
@given(st.recursive(st.one_of(st.none(), st.booleans(), st.integers(), st.integers(min_value=10**300, max_value=10**400),
                              st.floats(), st.text(max_size=4)),
                    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=3), inner, max_size=3),
                    max_leaves=10),
       st.sampled_from(list(zraster.SPACES) + ["nope"]), st.sampled_from(list(zraster.SPACES) + ["nope"]))
def test_any_values_convert_or_are_a_value_error(values, src, dst):
    # what /convert answers 422 to; any other exception would be a 500
    try:
        out = convert(values, src, dst)
    except ValueError:
        return
    assert out.dtype == np.float64 and out.shape[-1] == zraster._core.lib.zr_space_components(zraster.SPACES[dst])
