// Color stage: the lecture's color models (XYZ, RGB, YIQ, CMY) and their
// neighbours, converted in double precision through linear RGB or CIE XYZ.
#include "parallel.hpp"
#include "pipeline.hpp"
#include "status.hpp"

#include <algorithm>
#include <cmath>
#include <string>

namespace zr {

namespace {

struct Cmf {
    double nm, x, y, z;
};

// CIE 1931 2-degree colour-matching functions, 1 nm, generated from core/data.
constexpr Cmf kCmf[] = {
#include "cie1931_cmf.inc"
};
constexpr int kCmfCount = int(sizeof kCmf / sizeof kCmf[0]);

constexpr double kWhiteX = 0.3127, kWhiteY = 0.3290;  // D65 chromaticity
constexpr double kEpsilon = 216.0 / 24389.0, kKappa = 24389.0 / 27.0;

struct Models {
    dmat3 rgb_to_xyz, xyz_to_rgb, rgb_to_yiq_milli, yiq_to_rgb;
    dvec3 white;  // XYZ of rgb (1, 1, 1)
};

dmat3 from_rows(dvec3 a, dvec3 b, dvec3 c) { return glm::transpose(dmat3(a, b, c)); }

// RGB->XYZ from the sRGB primaries and D65, scaled so that RGB white is D65.
Models make_models() {
    auto column = [](double x, double y) { return dvec3(x / y, 1.0, (1 - x - y) / y); };
    dmat3 primaries(column(0.64, 0.33), column(0.30, 0.60), column(0.15, 0.06));
    dvec3 scale = glm::inverse(primaries) * column(kWhiteX, kWhiteY);
    Models m;
    m.rgb_to_xyz = dmat3(primaries[0] * scale.x, primaries[1] * scale.y, primaries[2] * scale.z);
    m.xyz_to_rgb = glm::inverse(m.rgb_to_xyz);
    // NTSC (FCC 1953) in thousandths: integer weights make white exactly (1, 0, 0).
    m.rgb_to_yiq_milli = from_rows(dvec3(299, 587, 114), dvec3(596, -274, -322), dvec3(211, -523, 312));
    m.yiq_to_rgb = glm::inverse(m.rgb_to_yiq_milli) * 1000.0;
    m.white = m.rgb_to_xyz * dvec3(1.0);
    return m;
}

[[noreturn]] void fail_row(uint64_t row, const std::string &why) {
    throw Invalid("values[" + std::to_string(row) + "]: " + why);
}

// Python's x % 1.0, bit for bit, so hue agrees with colorsys.
double py_mod1(double x) {
    double m = std::fmod(x, 1.0);
    if (m != 0) {
        if (m < 0) m += 1.0;
    } else {
        m = 0.0;
    }
    return m;
}

double wrap_hue(double h) {
    h = py_mod1(h);
    return h >= 1.0 ? 0.0 : h;  // -1e-17 % 1.0 is 1.0 in floating point
}

// ---- the sRGB transfer curve, extended oddly beyond [0, 1] --------------
double srgb_encode(double c) {
    double a = std::fabs(c);
    double e = a <= 0.0031308 ? 12.92 * a : 1.055 * std::pow(a, 1 / 2.4) - 0.055;
    return std::copysign(e, c);
}

double srgb_decode(double c) {
    double a = std::fabs(c);
    double d = a <= 0.04045 ? a / 12.92 : std::pow((a + 0.055) / 1.055, 2.4);
    return std::copysign(d, c);
}

// ---- HSV and HLS exactly as Python's colorsys ----------------------------
double colorsys_hue(double r, double g, double b, double maxc, double rangec) {
    double rc = (maxc - r) / rangec, gc = (maxc - g) / rangec, bc = (maxc - b) / rangec;
    double h = r == maxc ? bc - gc : g == maxc ? 2.0 + rc - bc : 4.0 + gc - rc;
    return wrap_hue(h / 6.0);
}

dvec3 rgb_to_hsv(dvec3 c) {
    double maxc = std::max({c.r, c.g, c.b}), minc = std::min({c.r, c.g, c.b});
    if (minc == maxc) return dvec3(0, 0, maxc);
    double rangec = maxc - minc;
    return dvec3(colorsys_hue(c.r, c.g, c.b, maxc, rangec), rangec / maxc, maxc);
}

dvec3 hsv_to_rgb(dvec3 c) {
    double h = c.x, s = c.y, v = c.z;
    if (s == 0.0) return dvec3(v);
    double i = std::trunc(h * 6.0), f = h * 6.0 - i;
    double p = v * (1.0 - s), q = v * (1.0 - s * f), t = v * (1.0 - s * (1.0 - f));
    switch (int(std::fmod(std::fmod(i, 6.0) + 6.0, 6.0))) {
        case 0: return dvec3(v, t, p);
        case 1: return dvec3(q, v, p);
        case 2: return dvec3(p, v, t);
        case 3: return dvec3(p, q, v);
        case 4: return dvec3(t, p, v);
        default: return dvec3(v, p, q);
    }
}

dvec3 rgb_to_hls(dvec3 c) {
    double maxc = std::max({c.r, c.g, c.b}), minc = std::min({c.r, c.g, c.b});
    double sumc = maxc + minc, rangec = maxc - minc, l = sumc / 2.0;
    if (minc == maxc) return dvec3(0, l, 0);
    double s = l <= 0.5 ? rangec / sumc : rangec / (2.0 - maxc - minc);
    return dvec3(colorsys_hue(c.r, c.g, c.b, maxc, rangec), l, s);
}

double hls_channel(double m1, double m2, double hue) {
    hue = py_mod1(hue);
    if (hue < 1.0 / 6.0) return m1 + (m2 - m1) * hue * 6.0;
    if (hue < 0.5) return m2;
    if (hue < 2.0 / 3.0) return m1 + (m2 - m1) * (2.0 / 3.0 - hue) * 6.0;
    return m1;
}

dvec3 hls_to_rgb(dvec3 c) {
    double h = c.x, l = c.y, s = c.z;
    if (s == 0.0) return dvec3(l);
    double m2 = l <= 0.5 ? l * (1.0 + s) : l + s - l * s, m1 = 2.0 * l - m2;
    return dvec3(hls_channel(m1, m2, h + 1.0 / 3.0), hls_channel(m1, m2, h),
                 hls_channel(m1, m2, h - 1.0 / 3.0));
}

// ---- CIE L*a*b* relative to the XYZ of RGB white -------------------------
double lab_f(double t) { return t > kEpsilon ? std::cbrt(t) : (kKappa * t + 16.0) / 116.0; }

dvec3 xyz_to_lab(dvec3 xyz, dvec3 white) {
    double fx = lab_f(xyz.x / white.x), fy = lab_f(xyz.y / white.y), fz = lab_f(xyz.z / white.z);
    return dvec3(116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz));
}

dvec3 lab_to_xyz(dvec3 lab, dvec3 white) {
    double fy = (lab.x + 16.0) / 116.0, fx = fy + lab.y / 500.0, fz = fy - lab.z / 200.0;
    auto inverse_f = [](double f) {
        double f3 = f * f * f;
        return f3 > kEpsilon ? f3 : (116.0 * f - 16.0) / kKappa;
    };
    double yr = lab.x > kKappa * kEpsilon ? fy * fy * fy : lab.x / kKappa;
    return dvec3(inverse_f(fx) * white.x, yr * white.y, inverse_f(fz) * white.z);
}

// ---- properties of light: monochromatic sources, dominant wavelength -----
dvec3 wavelength_to_xyz(double nm, uint64_t row) {
    if (!(nm >= kCmf[0].nm && nm <= kCmf[kCmfCount - 1].nm))
        fail_row(row, "wavelength " + std::to_string(nm) + " nm outside 360 .. 830");
    int k = std::min(int(nm - kCmf[0].nm), kCmfCount - 2);
    double f = nm - kCmf[k].nm;
    const Cmf &a = kCmf[k], &b = kCmf[k + 1];
    return dvec3(a.x + f * (b.x - a.x), a.y + f * (b.y - a.y), a.z + f * (b.z - a.z));
}

glm::dvec2 chromaticity(const Cmf &c) {
    double s = c.x + c.y + c.z;
    return glm::dvec2(c.x / s, c.y / s);
}

struct Crossing {
    double t = -1;    // the boundary point is white + t * direction
    double nm = 0;    // on the spectral locus; 0 on the purple line
};

// Where the ray from white along d leaves the region bounded by the spectral
// locus (the table, linearly interpolated in XYZ) and the purple line. From
// about 699 nm on, Z is 0 and the table's chromaticities wander by 1e-8 along
// x + y = 1, so a ray can meet several segments at one point: take the
// outermost point and, of the wavelengths there, the shortest.
Crossing leave_locus(glm::dvec2 d, bool spectral_only) {
    const glm::dvec2 white(kWhiteX, kWhiteY);
    Crossing best;
    double best_nm = 1e9;
    for (int k = 0; k < kCmfCount; ++k) {
        bool purple = k == kCmfCount - 1;
        if (purple && spectral_only) break;
        const Cmf &a = kCmf[k], &b = purple ? kCmf[0] : kCmf[k + 1];
        glm::dvec2 p = chromaticity(a), e = chromaticity(b) - p, r = p - white;
        double det = e.x * d.y - e.y * d.x;  // solves white + t d = p + s e
        if (det == 0) continue;
        double t = (e.x * r.y - e.y * r.x) / det, s = (d.x * r.y - d.y * r.x) / det;
        if (!(t > 0 && s >= 0 && s <= 1)) continue;
        double nm = 0;
        if (!purple) {  // s is along the chord in xy; undo the projective map to XYZ
            double sa = a.x + a.y + a.z, sb = b.x + b.y + b.z;
            nm = a.nm + s * sa / (sb - s * (sb - sa));
        }
        bool outer = t > best.t * (1 + 1e-9);
        bool tie = !outer && t >= best.t * (1 - 1e-9);
        if (outer || (tie && !purple && nm < best_nm)) {
            best.t = t;
            best.nm = nm;
            best_nm = purple ? 1e9 : nm;
        }
    }
    return best;
}

dvec3 xyz_to_dominant(dvec3 xyz) {
    double sum = xyz.x + xyz.y + xyz.z;
    if (sum == 0) return dvec3(0, 0, xyz.y);
    glm::dvec2 d(xyz.x / sum - kWhiteX, xyz.y / sum - kWhiteY);
    if (glm::length(d) <= 1e-12) return dvec3(0, 0, xyz.y);  // white: no hue
    Crossing c = leave_locus(d, false);
    if (c.t <= 0) return dvec3(0, 0, xyz.y);
    if (c.nm == 0) {  // purple side: the complementary wavelength, negated
        Crossing opposite = leave_locus(-d, true);
        return dvec3(-opposite.nm, 1.0 / c.t, xyz.y);
    }
    return dvec3(c.nm, 1.0 / c.t, xyz.y);
}

// ---- the two hubs --------------------------------------------------------
bool in_xyz_family(int32_t s) {
    return s == ZR_XYZ || s == ZR_XYY || s == ZR_LAB || s == ZR_WAVELENGTH || s == ZR_DOMINANT;
}

dvec3 to_hub(int32_t s, const double *v, const Models &m, uint64_t row) {
    dvec3 c(v[0], s == ZR_WAVELENGTH ? 0 : v[1], s == ZR_WAVELENGTH ? 0 : v[2]);
    switch (s) {
        case ZR_RGB: case ZR_XYZ: return c;
        case ZR_SRGB: return dvec3(srgb_decode(c.x), srgb_decode(c.y), srgb_decode(c.z));
        case ZR_YIQ: return m.yiq_to_rgb * c;
        case ZR_CMY: return dvec3(1.0) - c;
        case ZR_CMYK: {
            double k = v[3];
            return dvec3((1 - c.x) * (1 - k), (1 - c.y) * (1 - k), (1 - c.z) * (1 - k));
        }
        case ZR_HSV:
            // colorsys takes int(6 H): a hue this large has no sector (Python raises OverflowError).
            if (!std::isfinite(6.0 * c.x)) fail_row(row, "hue H is too large: 6 H is not finite");
            return hsv_to_rgb(c);
        case ZR_HLS: return hls_to_rgb(c);
        case ZR_LAB: return lab_to_xyz(c, m.white);
        case ZR_XYY:
            if (c.y == 0) {
                if (c.z == 0) return dvec3(0);
                fail_row(row, "xyY with y = 0 and Y != 0 has no XYZ");
            }
            return dvec3(c.x * c.z / c.y, c.z, (1 - c.x - c.y) * c.z / c.y);
        default: return wavelength_to_xyz(c.x, row);
    }
}

void from_hub(int32_t s, dvec3 c, const Models &m, double *out) {
    dvec3 r;
    switch (s) {
        case ZR_RGB: case ZR_XYZ: r = c; break;
        case ZR_SRGB: r = dvec3(srgb_encode(c.x), srgb_encode(c.y), srgb_encode(c.z)); break;
        case ZR_YIQ: r = (m.rgb_to_yiq_milli * c) / 1000.0; break;
        case ZR_CMY: r = dvec3(1.0) - c; break;
        case ZR_CMYK: {
            double k = 1 - std::max({c.r, c.g, c.b});
            if (k == 1) {
                r = dvec3(0);
            } else {
                r = (dvec3(1.0) - c - dvec3(k)) / (1 - k);
            }
            out[3] = k;
            break;
        }
        case ZR_HSV: r = rgb_to_hsv(c); break;
        case ZR_HLS: r = rgb_to_hls(c); break;
        case ZR_LAB: r = xyz_to_lab(c, m.white); break;
        case ZR_XYY: {
            double sum = c.x + c.y + c.z;
            r = sum == 0 ? dvec3(kWhiteX, kWhiteY, c.y) : dvec3(c.x / sum, c.y / sum, c.y);
            break;
        }
        default: r = xyz_to_dominant(c); break;
    }
    out[0] = r.x, out[1] = r.y, out[2] = r.z;
}

}  // namespace

}  // namespace zr

extern "C" int32_t zr_space_components(int32_t space) {
    if (space < 0 || space >= ZR_SPACE_COUNT) return 0;
    if (space == ZR_CMYK) return 4;
    return space == ZR_WAVELENGTH ? 1 : 3;
}

extern "C" int32_t zr_convert(int32_t src, int32_t dst, const double *in, uint64_t n,
                              double *out, zr_error *err) {
    using namespace zr;
    return guarded(err, [&] {
        int ns = zr_space_components(src), nd = zr_space_components(dst);
        if (ns == 0) throw Invalid("from: unknown color space " + std::to_string(src));
        if (nd == 0) throw Invalid("to: unknown color space " + std::to_string(dst));
        if (src == ZR_DOMINANT) throw Invalid("from: dominant is a target only");
        if (dst == ZR_WAVELENGTH) throw Invalid("to: wavelength is a source only");
        if (n > 0 && (!in || !out)) throw Invalid("values: NULL");
        if (in == out && (ns != 3 || nd != 3))
            throw Invalid("in and out may be the same buffer only for 3-component spaces");
        const Models m = make_models();
        const bool from_xyz = in_xyz_family(src), to_xyz = in_xyz_family(dst);
        // Rows are independent: large batches are shared out among the cores, and the
        // first bad row is the one reported (parallel_for rethrows the first failing piece's).
        parallel_for(worker_count(0), size_t(n), 65536, [&](size_t begin, size_t end) {
            double row_out[4];
            for (size_t i = begin; i < end; ++i) {
                const double *v = in + i * ns;
                for (int c = 0; c < ns; ++c)
                    if (!std::isfinite(v[c])) fail_row(i, "NaN or infinity");
                dvec3 hub = to_hub(src, v, m, i);
                if (from_xyz && !to_xyz) hub = m.xyz_to_rgb * hub;
                if (!from_xyz && to_xyz) hub = m.rgb_to_xyz * hub;
                from_hub(dst, hub, m, row_out);
                for (int c = 0; c < nd; ++c)
                    if (!std::isfinite(row_out[c])) fail_row(i, "this color has no finite value in the target space");
                std::copy(row_out, row_out + nd, out + i * nd);
            }
        });
    });
}
