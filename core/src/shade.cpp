// Shade stage: the illumination model (ambient + Lambert diffuse + Phong or
// Blinn specular, summed over the lights), the shading modes, and the resolve
// of samples into encoded pixels.
#include "pipeline.hpp"

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <cmath>
#include <limits>

namespace zr {

std::vector<PointLight> expand_lights(const zr_scene &scene) {
    const zr_light *lights = scene.lights;
    const uint64_t n = scene.n_lights;
    std::vector<PointLight> out;
    uint64_t points = 0;  // sized once: an area light may be a grid of millions
    for (uint64_t i = 0; i < n; ++i)
        points += lights[i].type == ZR_DIRECTIONAL || lights[i].type == ZR_POINT
                      ? 1 : uint64_t(std::max(0, lights[i].samples[0])) * uint64_t(std::max(0, lights[i].samples[1]));
    out.reserve(points);
    for (uint64_t i = 0; i < n; ++i) {
        const zr_light &l = lights[i];
        dvec3 intensity(l.intensity[0], l.intensity[1], l.intensity[2]);
        dvec3 position(l.position[0], l.position[1], l.position[2]);
        if (l.type == ZR_DIRECTIONAL) {
            dvec3 d(l.direction[0], l.direction[1], l.direction[2]);
            out.push_back({true, dvec3(0), safe_normalize(-d), intensity});
        } else if (l.type == ZR_POINT) {
            out.push_back({false, position, dvec3(0), intensity});
        } else {
            // The lecture's distributed source: a regular grid of nu x nv point lights.
            int nu = l.samples[0], nv = l.samples[1];
            dvec3 u(l.u[0], l.u[1], l.u[2]), v(l.v[0], l.v[1], l.v[2]);
            dvec3 share = intensity / double(nu * nv);
            for (int a = 0; a < nu; ++a) {
                check_cancel(scene);  // a grid's row of points at a time: up to 4096 of them
                for (int b = 0; b < nv; ++b) {
                    double su = (a + 0.5) / nu - 0.5, sv = (b + 0.5) / nv - 0.5;
                    out.push_back({false, position + su * u + sv * v, dvec3(0), share});
                }
            }
        }
    }
    return out;
}

namespace {

// x^ns for x in [0, 1], 0^0 = 1. Shininess is almost always a whole number: then
// squaring costs a few multiplications where std::pow costs a quarter of a frame.
double specular_power(double x, double ns) {
    if (!(x > 0)) return ns == 0 ? 1.0 : 0.0;
    if (ns <= 4096 && ns == std::floor(ns)) {
        double r = 1, b = x;
        for (unsigned e = unsigned(ns); e; e >>= 1, b *= b)
            if (e & 1) r *= b;
        return r;
    }
    return std::pow(x, ns);
}

}  // namespace

dvec3 illuminate(const Frame &f, const zr_material &m, dvec3 P, dvec3 N, LightingCount &count) {
    count.evaluations++;
    if (f.lights.size() > kLightBatch) check_cancel(f.scene);  // many lights: a point may take long
    const dvec3 C(m.color[0], m.color[1], m.color[2]);
    const dvec3 V = f.camera.ortho ? f.camera.to_eye : safe_normalize(f.camera.eye - P);
    const bool blinn = f.scene.specular == ZR_SPEC_BLINN;
    dvec3 I = m.ka * f.ambient * C;
    for (const PointLight &light : f.lights) {
        dvec3 L = light.directional ? light.to_light : safe_normalize(light.position - P);
        double n_dot_l = glm::dot(N, L);
        if (!(n_dot_l > 0)) continue;  // unlit side, zero normal, or light at the point
        if (!(m.ks > 0)) {
            I += light.intensity * (m.kd * C * n_dot_l);
            continue;
        }
        count.specular++;
        double s;
        if (blinn) {
            dvec3 H = safe_normalize(L + V);  // the halfway vector
            s = specular_power(glm::dot(N, H), m.ns);
        } else {
            dvec3 R = 2 * n_dot_l * N - L;  // the mirror direction
            s = specular_power(glm::dot(R, V), m.ns);
        }
        I += light.intensity * (m.kd * C * n_dot_l + m.ks * s);
    }
    return I;
}

namespace {

// Weights of a sample that only the snapped triangle covers (within half a subpixel of an
// edge), of a triangle that is a line unsnapped, or whose weights overflowed: the unsnapped
// weights clamped to the triangle, else the snapped triangle's, which covers the sample.
__attribute__((noinline)) void outside_weights(const Frame &f, const Vertex *v[3], const VertexRest *rest[3],
                                               int64_t k, int64_t r, double w[3]) {
    double sum = 0;
    for (int i = 0; i < 3; ++i) w[i] = w[i] > 0 ? w[i] : 0.0, sum += w[i];  // NaN too
    if (sum > 0 && std::isfinite(sum)) {
        for (int i = 0; i < 3; ++i) w[i] /= sum;
        return;
    }
    const int64_t px = k * f.step + f.step / 2, py = r * f.step + f.step / 2;
    const Vertex *a[3] = {v[1], v[2], v[0]}, *b[3] = {v[2], v[0], v[1]};
    double E[3], perspective = 0, affine = 0;
    for (int i = 0; i < 3; ++i) {  // each >= 0 at a covered sample, their sum twice the area
        E[i] = double((int64_t(b[i]->X) - a[i]->X) * (py - a[i]->Y) - (int64_t(b[i]->Y) - a[i]->Y) * (px - a[i]->X));
        perspective += E[i] * rest[i]->inv_w, affine += E[i];
    }
    const bool weighable = perspective > 0 && std::isfinite(perspective);  // else 1/w spans too much
    for (int i = 0; i < 3; ++i) w[i] = weighable ? E[i] * rest[i]->inv_w / perspective : E[i] / affine;
}

// Perspective-correct weights of the owner triangle at sample (k, r), from the unsnapped
// window positions, as the depth plane: snapping decides which samples a triangle covers,
// not how they are shaded. Inlined: called, its weights went through memory, and a 400k
// frame took ~3% longer.
ZR_INLINE void sample_weights(const Frame &f, const Vertex *v[3], const VertexRest *rest[3], int64_t k, int64_t r,
                              double w[3]) {
    // The sample's centre, (k + 1/2) / n px, in eighths of a pixel: exact, and no division.
    const int to_eighths = 2 - f.n_shift;
    const double px = double((2 * k + 1) << to_eighths) * 0.125, py = double((2 * r + 1) << to_eighths) * 0.125;
    const Vertex *a[3] = {v[1], v[2], v[0]}, *b[3] = {v[2], v[0], v[1]};
    double sum = 0;
    for (int i = 0; i < 3; ++i) {
        const double E = (b[i]->x - a[i]->x) * (py - a[i]->y) - (b[i]->y - a[i]->y) * (px - a[i]->x);
        w[i] = E * rest[i]->inv_w;
        sum += w[i];
    }
    const double inverse = 1.0 / sum;  // one division, not three; the reference too scales by the reciprocal
    for (int i = 0; i < 3; ++i) w[i] *= inverse;
    if (!((w[0] >= 0) & (w[1] >= 0) & (w[2] >= 0) & (inverse != 0))) outside_weights(f, v, rest, k, r, w);  // 0: overflowed
}

dvec3 shade_sample(const Frame &f, uint32_t t, int64_t k, int64_t r, LightingCount &count) {
    const Triangle &tri = f.triangles[t];
    const Vertex *v[3] = {&f.vertices[tri.v[0]], &f.vertices[tri.v[1]], &f.vertices[tri.v[2]]};
    const VertexRest *rest[3] = {&f.rest[tri.v[0]], &f.rest[tri.v[1]], &f.rest[tri.v[2]]};
    if (f.scene.debug_faces) {
        dvec3 n = safe_normalize(glm::cross(rest[1]->world - rest[0]->world, rest[2]->world - rest[0]->world));
        dvec3 to_eye = f.camera.ortho ? f.camera.to_eye : safe_normalize(f.camera.eye - rest[0]->world);
        double shade = 0.35 + 0.65 * std::fabs(glm::dot(n, to_eye));
        return shade * (tri.culled ? dvec3(0.9, 0.15, 0.1) : dvec3(0.15, 0.8, 0.25));
    }
    if (f.scene.shading == ZR_SHADE_FLAT) return f.flat_color[t];
    double w[3];
    sample_weights(f, v, rest, k, r, w);
    if (f.scene.shading == ZR_SHADE_GOURAUD) {
        int side = tri.back ? 1 : 0;
        return w[0] * f.vertex_color[tri.v[0]].side[side] + w[1] * f.vertex_color[tri.v[1]].side[side] +
               w[2] * f.vertex_color[tri.v[2]].side[side];
    }
    dvec3 P = w[0] * rest[0]->world + w[1] * rest[1]->world + w[2] * rest[2]->world;
    dvec3 N = safe_normalize(w[0] * rest[0]->normal + w[1] * rest[1]->normal + w[2] * rest[2]->normal);
    return illuminate(f, f.scene.objects[tri.object].material, P, tri.back ? -N : N, count);
}

double srgb_encode(double c) {
    return c <= 0.0031308 ? 12.92 * c : 1.055 * std::pow(c, 1 / 2.4) - 0.055;
}

ZR_INLINE double clamp_unit(double c) { return std::min(1.0, std::max(0.0, c)); }  // NaN -> 0

// The stored sRGB level of c by the curve itself: a pow per channel. Only SrgbLevels calls it.
uint8_t srgb_level_by_curve(double c) {
    return uint8_t(int(255 * srgb_encode(clamp_unit(c)) + 0.5));  // floor: the value is positive
}

// The sRGB levels without a pow (a pow per channel was most of a 4-sample frame's resolve):
// the smallest intensities of levels 1..255, found once by bisecting srgb_level_by_curve over
// the doubles, give its level to every intensity, as the curve's levels rise monotonically
// (tests/test_srgb_levels.py checks them around each boundary). A bucket of the clamped
// intensity's exponent and top 7 mantissa bits holds at most one of them: a level is a lookup
// and one compare.
class SrgbLevels {
public:
    SrgbLevels() {
        first_[0] = 0;
        for (int level = 1; level < 256; ++level) first_[level] = smallest_of(level);
        first_[256] = std::numeric_limits<double>::infinity();
        int level = 0;
        for (uint64_t b = 0; b < kBuckets; ++b) {
            const double low = from_bits(kLowest + (b << kBucketShift));
            while (level < 255 && first_[level + 1] <= low) ++level;
            start_[b] = uint8_t(level);
        }
    }

    ZR_INLINE uint8_t operator()(double c) const {
        c = clamp_unit(c);
        uint64_t bits;
        std::memcpy(&bits, &c, sizeof bits);
        if (bits < kLowest) return 0;  // below the first level's smallest intensity
        const unsigned level = start_[(bits - kLowest) >> kBucketShift];
        return uint8_t(level + (c >= first_[level + 1]));
    }

private:
    static constexpr uint64_t kLowest = uint64_t(1023 - 14) << 52;  // 2^-14 < level 1's ~1.5e-4
    static constexpr int kBucketShift = 52 - 7;
    static constexpr uint64_t kBuckets = (((uint64_t(1023) << 52) - kLowest) >> kBucketShift) + 1;  // to 1.0

    static double from_bits(uint64_t bits) {
        double c;
        std::memcpy(&c, &bits, sizeof c);
        return c;
    }

    // Non-negative doubles are ordered as their bits: bisect those of [0, 1].
    static double smallest_of(int level) {
        uint64_t low = 0, high = uint64_t(1023) << 52;
        while (low < high) {
            const uint64_t mid = low + (high - low) / 2;
            if (srgb_level_by_curve(from_bits(mid)) >= level) high = mid;
            else low = mid + 1;
        }
        return from_bits(low);
    }

    double first_[257];
    uint8_t start_[kBuckets];
};

// A constant of the encoding, built on first use (thread-safe), shared by every render.
const SrgbLevels &srgb_levels() {
    static const SrgbLevels levels;
    return levels;
}

uint8_t quantize(double c, bool srgb) {
    if (srgb) return srgb_levels()(c);
    return uint8_t(int(255 * clamp_unit(c) + 0.5));  // floor: the value is positive; no libm call
}

}  // namespace

namespace {

// `count` pixels from `first` on, from their mean intensities: channel after channel,
// so the linear case compiles to vector instructions.
ZR_INLINE void store_pixels_body(const Frame &f, const zr_target &target, size_t first, const dvec3 *mean,
                                 size_t count) {
    const double *in = &mean[0].x;  // dvec3 is three packed doubles
    uint8_t *out = target.rgb8 + 3 * first;
    const size_t n = 3 * count;
    if (f.scene.encoding == ZR_ENCODE_SRGB) {
        const SrgbLevels &level = srgb_levels();
        for (size_t j = 0; j < n; ++j) out[j] = level(in[j]);
    } else {
        for (size_t j = 0; j < n; ++j) out[j] = uint8_t(int(255 * std::min(1.0, std::max(0.0, in[j])) + 0.5));
    }
    if (target.linear)
        for (size_t j = 0; j < n; ++j) target.linear[3 * first + j] = float(in[j]);
}

// One copy per instruction set, as the lighting (a tenth of a large triangle's frame on SSE2).
void store_pixels_baseline(const Frame &f, const zr_target &target, size_t first, const dvec3 *mean, size_t count) {
    store_pixels_body(f, target, first, mean, count);
}
#if defined(__x86_64__)
__attribute__((target("avx2"))) void store_pixels_avx2(const Frame &f, const zr_target &target, size_t first,
                                                       const dvec3 *mean, size_t count) {
    store_pixels_body(f, target, first, mean, count);
}
__attribute__((target("avx512f"))) void store_pixels_avx512(const Frame &f, const zr_target &target, size_t first,
                                                           const dvec3 *mean, size_t count) {
    store_pixels_body(f, target, first, mean, count);
}
#endif

void store_pixels(const Frame &f, const zr_target &target, size_t first, const dvec3 *mean, size_t count) {
#if defined(__x86_64__)
    if (f.simd == ZR_SIMD_AVX512) return store_pixels_avx512(f, target, first, mean, count);
    if (f.simd == ZR_SIMD_AVX2) return store_pixels_avx2(f, target, first, mean, count);
#endif
    store_pixels_baseline(f, target, first, mean, count);
}

}  // namespace

namespace {

constexpr int kLanes = kLightBatch;  // points lit together: the lighting loops run across them
constexpr int kLaneVector = 4;       // doubles in an AVX2 vector; kLanes is a multiple of it
static_assert(kLanes % kLaneVector == 0, "whole vectors of lanes");
// Samples of a run of one triangle gathered together: an AVX2 vector of doubles, in GCC's
// vector types, whose operations are IEEE's per lane (a run of 3 costs what a sample did).
constexpr int kRunBlock = 4;
typedef double Doubles __attribute__((vector_size(kRunBlock * sizeof(double))));
typedef int64_t Longs __attribute__((vector_size(kRunBlock * sizeof(int64_t))));
ZR_INLINE void store_lanes(double *to, const Doubles &x) { std::memcpy(to, &x, sizeof x); }

// Points to light (Phong samples, Gouraud vertices, flat faces), each with its material,
// as structure of arrays so that the lighting loops compile to vector instructions; lane i
// ends up as intensity (r, g, b)[i].
struct Lanes {
    int n = 0;
    bool unit_normals = false;  // normalized already: normalizing again could move a bit
    bool one_material = true;  // every lane's material equals lane 0's (same_material)
    static constexpr int kRoom = kLanes + kRunBlock - 1;  // gather_run's last block may pass kLanes
    int32_t k[kRoom];  // the sample's column
    const zr_material *material[kRoom];
    double px[kRoom], py[kRoom], pz[kRoom];  // world position
    double nx[kRoom], ny[kRoom], nz[kRoom];  // interpolated normal, flipped on a back face
    double r[kLanes], g[kLanes], b[kLanes];
};

// x where c holds, else -0: a + only_if(c, x) is c ? a + x : a to the bit (a + -0 is a, even
// for a = -0, which + 0 would not leave), but is summed in every lane. Picked in integer
// bits, so that GCC does not turn it back into that select, whose lit-only update became
// masked loads and stores, slow on AMD cores (a 400k frame ~4% slower).
ZR_INLINE double only_if(bool c, double x) {
    uint64_t bits;
    std::memcpy(&bits, &x, sizeof bits);
    const uint64_t keep = uint64_t(0) - uint64_t(c), sign = uint64_t(1) << 63;
    bits = (bits & keep) | (sign & ~keep);
    std::memcpy(&x, &bits, sizeof x);
    return x;
}

// x^ns per lane, as specular_power.
ZR_INLINE void power_lanes(int n, double *x, double ns) {
    if (ns <= 4096 && ns == std::floor(ns)) {
        double result[kLanes], base[kLanes];
        for (int i = 0; i < n; ++i) result[i] = 1, base[i] = x[i];
        for (unsigned e = unsigned(ns); e; e >>= 1) {
            if (e & 1)
                for (int i = 0; i < n; ++i) result[i] *= base[i];
            for (int i = 0; i < n; ++i) base[i] *= base[i];
        }
        const double at_zero = ns == 0 ? 1.0 : 0.0;
        for (int i = 0; i < n; ++i) x[i] = x[i] > 0 ? result[i] : at_zero;
        return;
    }
    for (int i = 0; i < n; ++i) x[i] = specular_power(x[i], ns);
}

// Each lane's material, as illuminate() uses it.
struct LaneMaterials {
    bool one_ns = true;  // every lane's shininess is lane 0's: one exponent for all
    bool any_specular = false;
    double kdC[3][kLanes], ambient[3][kLanes], ks[kLanes], ns[kLanes];
    // For power_lanes_each, once for all the lights: whether every lane's shininess is a
    // whole number to at most 4096, then each as an exponent, their bits and x^ns at x = 0.
    bool whole_ns = true;
    unsigned e[kLanes], e_bits = 0;
    double at_zero[kLanes];
};

// x^ns per lane, each with its own ns: as power_lanes, the whole exponents' squarings run to
// the largest one, a lane multiplying by 1 (exact) where its exponent has no such bit.
ZR_INLINE void power_lanes_each(int n, double *x, const LaneMaterials &m) {
    if (!m.whole_ns) {
        for (int i = 0; i < n; ++i) x[i] = specular_power(x[i], m.ns[i]);
        return;
    }
    double result[kLanes], base[kLanes];
    for (int i = 0; i < n; ++i) result[i] = 1, base[i] = x[i];
    for (unsigned bit = 1; bit <= m.e_bits; bit <<= 1) {
        for (int i = 0; i < n; ++i) result[i] *= (m.e[i] & bit) ? base[i] : 1.0;
        for (int i = 0; i < n; ++i) base[i] *= base[i];
    }
    for (int i = 0; i < n; ++i) x[i] = x[i] > 0 ? result[i] : m.at_zero[i];
}

// Fills the lanes from s.n up to a whole vector with copies of lane 0 and returns that
// width: a loop's scalar remainder costs a lane what a vector costs four, and a row's run
// of samples may be short (unpadded, the 400k frame's shading took ~3% longer).
ZR_INLINE int pad_lanes(Lanes &s) {
    const int width = (s.n + kLaneVector - 1) / kLaneVector * kLaneVector;
    for (int i = s.n; i < width; ++i) {
        s.px[i] = s.px[0], s.py[i] = s.py[0], s.pz[i] = s.pz[0];
        s.nx[i] = s.nx[0], s.ny[i] = s.ny[0], s.nz[i] = s.nz[0];
        s.material[i] = s.material[0];
    }
    return width;
}

// One material (kOne): lane 0's values stand for every lane's.
template <bool kOne>
ZR_INLINE void gather_materials(const Frame &f, const Lanes &s, int n, LaneMaterials &m) {
    for (int i = 0; i < (kOne ? 1 : n); ++i) {
        const zr_material &mi = *s.material[i];
        m.one_ns = m.one_ns && mi.ns == s.material[0]->ns;
        m.any_specular = m.any_specular || mi.ks > 0;
        const double C[3] = {mi.color[0], mi.color[1], mi.color[2]};
        m.kdC[0][i] = mi.kd * C[0], m.kdC[1][i] = mi.kd * C[1], m.kdC[2][i] = mi.kd * C[2];
        m.ambient[0][i] = mi.ka * f.ambient.r * C[0];
        m.ambient[1][i] = mi.ka * f.ambient.g * C[1];
        m.ambient[2][i] = mi.ka * f.ambient.b * C[2];
        m.ks[i] = mi.ks, m.ns[i] = mi.ns;
    }
    if (kOne) return;
    for (int i = 0; i < n; ++i) {
        m.whole_ns = m.whole_ns && m.ns[i] <= 4096 && m.ns[i] == std::floor(m.ns[i]);
        m.e[i] = m.whole_ns ? unsigned(m.ns[i]) : 0;
        m.e_bits |= m.e[i];
        m.at_zero[i] = m.ns[i] == 0 ? 1.0 : 0.0;
    }
}

// illuminate() across the lanes, the same operations in the same order per lane; lanes
// are independent, so the copies padding the last vector change none of the others. Lanes
// of one material (kOne) read its values as constants: per lane, a scene of one material
// shaded ~40% slower with 8 lights. A lane without specular (ks 0) among others adds +0
// where illuminate() adds nothing: the same bits, as kd C (N.L) of a lit lane is not -0.
template <bool kOne>
ZR_INLINE void light_lanes_body(const Frame &f, Lanes &s, LightingCount &count) {
    const int filled = s.n, n = pad_lanes(s);  // n: the loops' width
    const bool blinn = f.scene.specular == ZR_SPEC_BLINN;
    LaneMaterials m;
    gather_materials<kOne>(f, s, n, m);
    const int at = kOne ? 0 : 1;  // lane i's values are at index at * i
    double vx[kLanes], vy[kLanes], vz[kLanes], lx[kLanes], ly[kLanes], lz[kLanes], ndl[kLanes], x[kLanes];
    if (!s.unit_normals) normalize_lanes(n, s.nx, s.ny, s.nz);
    if (f.camera.ortho) {
        for (int i = 0; i < n; ++i) vx[i] = f.camera.to_eye.x, vy[i] = f.camera.to_eye.y, vz[i] = f.camera.to_eye.z;
    } else {
        for (int i = 0; i < n; ++i)
            vx[i] = f.camera.eye.x - s.px[i], vy[i] = f.camera.eye.y - s.py[i], vz[i] = f.camera.eye.z - s.pz[i];
        normalize_lanes(n, vx, vy, vz);
    }
    for (int i = 0; i < n; ++i) s.r[i] = m.ambient[0][at * i], s.g[i] = m.ambient[1][at * i], s.b[i] = m.ambient[2][at * i];
    count.evaluations += uint64_t(filled);
    for (const PointLight &light : f.lights) {
        if (light.directional) {
            for (int i = 0; i < n; ++i) lx[i] = light.to_light.x, ly[i] = light.to_light.y, lz[i] = light.to_light.z;
        } else {
            for (int i = 0; i < n; ++i)
                lx[i] = light.position.x - s.px[i], ly[i] = light.position.y - s.py[i], lz[i] = light.position.z - s.pz[i];
            normalize_lanes(n, lx, ly, lz);
        }
        for (int i = 0; i < n; ++i) ndl[i] = s.nx[i] * lx[i] + s.ny[i] * ly[i] + s.nz[i] * lz[i];
        const double I[3] = {light.intensity.r, light.intensity.g, light.intensity.b};
        if (!m.any_specular) {
            for (int i = 0; i < n; ++i) {
                const bool lit = ndl[i] > 0;  // unlit side, zero normal, or light at the point
                s.r[i] += only_if(lit, I[0] * (m.kdC[0][at * i] * ndl[i]));
                s.g[i] += only_if(lit, I[1] * (m.kdC[1][at * i] * ndl[i]));
                s.b[i] += only_if(lit, I[2] * (m.kdC[2][at * i] * ndl[i]));
            }
            continue;
        }
        if (blinn) {  // the halfway vector
            double hx[kLanes], hy[kLanes], hz[kLanes];
            for (int i = 0; i < n; ++i) hx[i] = lx[i] + vx[i], hy[i] = ly[i] + vy[i], hz[i] = lz[i] + vz[i];
            normalize_lanes(n, hx, hy, hz);
            for (int i = 0; i < n; ++i) x[i] = s.nx[i] * hx[i] + s.ny[i] * hy[i] + s.nz[i] * hz[i];
        } else {  // the mirror direction
            for (int i = 0; i < n; ++i) {
                double t = 2 * ndl[i];
                double rx = t * s.nx[i] - lx[i], ry = t * s.ny[i] - ly[i], rz = t * s.nz[i] - lz[i];
                x[i] = rx * vx[i] + ry * vy[i] + rz * vz[i];
            }
        }
        if (kOne || m.one_ns) power_lanes(n, x, m.ns[0]);
        else power_lanes_each(n, x, m);
        uint64_t lit_lanes = 0;
        for (int i = 0; i < filled; ++i) lit_lanes += (ndl[i] > 0) & (m.ks[at * i] > 0);
        for (int i = 0; i < n; ++i) {
            const bool lit = ndl[i] > 0;
            const double spec = kOne ? m.ks[0] * x[i] : m.ks[i] > 0 ? m.ks[i] * x[i] : 0.0;
            s.r[i] += only_if(lit, I[0] * (m.kdC[0][at * i] * ndl[i] + spec));
            s.g[i] += only_if(lit, I[1] * (m.kdC[1][at * i] * ndl[i] + spec));
            s.b[i] += only_if(lit, I[2] * (m.kdC[2][at * i] * ndl[i] + spec));
        }
        count.specular += lit_lanes;
    }
}

// One copy per instruction set, picked per render (zr_scene.simd). No FMA anywhere
// (-ffp-contract=off), and IEEE add, multiply, divide and sqrt are exact per lane, so
// every copy gives the same bits.
void light_lanes_baseline(const Frame &f, Lanes &s, LightingCount &count) {
    if (s.one_material) light_lanes_body<true>(f, s, count);
    else light_lanes_body<false>(f, s, count);
}
#if defined(__x86_64__)
__attribute__((target("avx2"))) void light_lanes_avx2(const Frame &f, Lanes &s, LightingCount &count) {
    if (s.one_material) light_lanes_body<true>(f, s, count);
    else light_lanes_body<false>(f, s, count);
}
__attribute__((target("avx512f"))) void light_lanes_avx512(const Frame &f, Lanes &s, LightingCount &count) {
    if (s.one_material) light_lanes_body<true>(f, s, count);
    else light_lanes_body<false>(f, s, count);
}
#endif

void light_lanes(const Frame &f, Lanes &s, LightingCount &count) {
    check_cancel(f.scene);  // one relaxed load per batch: with many lights a batch is the long step
#if defined(__x86_64__)
    if (f.simd == ZR_SIMD_AVX512) return light_lanes_avx512(f, s, count);
    if (f.simd == ZR_SIMD_AVX2) return light_lanes_avx2(f, s, count);
#endif
    light_lanes_baseline(f, s, count);
}

}  // namespace

void LightQueue::add(const zr_material &m, dvec3 position, dvec3 normal, dvec3 *to) {
    if (n_ == kLightBatch || (n_ > 0 && &m != material_ && !same_material(m, *material_))) flush();
    material_ = &m;
    position_[n_] = position, normal_[n_] = normal, out_[n_++] = to;
}

void LightQueue::flush() {
    if (n_ == 0) return;
    Lanes s;
    s.n = n_;
    s.unit_normals = unit_normals_;
    for (int i = 0; i < n_; ++i) {
        s.px[i] = position_[i].x, s.py[i] = position_[i].y, s.pz[i] = position_[i].z;
        s.nx[i] = normal_[i].x, s.ny[i] = normal_[i].y, s.nz[i] = normal_[i].z;
        s.material[i] = material_;
    }
    light_lanes(f_, s, count_);
    for (int i = 0; i < n_; ++i) *out_[i] = dvec3(s.r[i], s.g[i], s.b[i]);
    n_ = 0;
}

namespace {

// Samples k0 .. k0 + count - 1 of row r, which triangle t owns, into lanes s.n on: their
// world positions and normals by sample_weights and shade_sample's interpolation, the same
// operations in the same order per lane, a block of lanes at a time (one sample at a time,
// each waits on its own division). The lanes of the last
// block past the run are computed too, into the room after kLanes, and then overwritten.
ZR_INLINE void gather_run(const Frame &f, uint32_t t, int64_t k0, int count, int64_t r, Lanes &s) {
    const Triangle &tri = f.triangles[t];
    const Vertex *v[3] = {&f.vertices[tri.v[0]], &f.vertices[tri.v[1]], &f.vertices[tri.v[2]]};
    const VertexRest *rest[3] = {&f.rest[tri.v[0]], &f.rest[tri.v[1]], &f.rest[tri.v[2]]};
    const zr_material &m = f.scene.objects[tri.object].material;
    if (s.n > 0 && &m != s.material[s.n - 1]) s.one_material = s.one_material && same_material(m, *s.material[0]);
    // Sample centres in eighths of a pixel as in sample_weights: (2k + 1) 2^e / 8, here
    // (2 k0 + 1 + 2j) 2^e / 8, the same value (whole numbers and powers of two: exact).
    const int to_eighths = 2 - f.n_shift;
    const double scale = double(1 << to_eighths) * 0.125, first = double(2 * k0 + 1);
    const double py = double((2 * r + 1) << to_eighths) * 0.125;
    const Vertex *a[3] = {v[1], v[2], v[0]}, *b[3] = {v[2], v[0], v[1]};
    double rise[3], run[3], ax[3];  // edge i at x: rise[i] - run[i] (x - ax[i])
    for (int i = 0; i < 3; ++i)
        rise[i] = (b[i]->x - a[i]->x) * (py - a[i]->y), run[i] = b[i]->y - a[i]->y, ax[i] = a[i]->x;
    const double iw[3] = {rest[0]->inv_w, rest[1]->inv_w, rest[2]->inv_w};
    const dvec3 W[3] = {rest[0]->world, rest[1]->world, rest[2]->world};
    const dvec3 N[3] = {rest[0]->normal, rest[1]->normal, rest[2]->normal};
    const bool back = tri.back;  // flipped: exact, as normalizing commutes with the sign
    const Doubles two_q = {0, 2, 4, 6};  // 2 q in lane q
    for (int j0 = 0; j0 < count; j0 += kRunBlock) {
        const Doubles px = (first + 2.0 * double(j0) + two_q) * scale;
        Doubles w[3], sum = {};
        for (int i = 0; i < 3; ++i) {
            w[i] = (rise[i] - run[i] * (px - ax[i])) * iw[i];
            sum += w[i];
        }
        const Doubles inverse = 1.0 / sum;
        for (int i = 0; i < 3; ++i) w[i] *= inverse;
        const Longs inside = (w[0] >= 0) & (w[1] >= 0) & (w[2] >= 0) & (inverse != 0);
        for (int q = 0; q < std::min(kRunBlock, count - j0); ++q) {
            if (inside[q]) continue;  // rare
            double wq[3] = {w[0][q], w[1][q], w[2][q]};
            outside_weights(f, v, rest, k0 + j0 + q, r, wq);
            for (int i = 0; i < 3; ++i) w[i][q] = wq[i];
        }
        const int at = s.n + j0;
        store_lanes(s.px + at, w[0] * W[0].x + w[1] * W[1].x + w[2] * W[2].x);
        store_lanes(s.py + at, w[0] * W[0].y + w[1] * W[1].y + w[2] * W[2].y);
        store_lanes(s.pz + at, w[0] * W[0].z + w[1] * W[1].z + w[2] * W[2].z);
        Doubles nx = w[0] * N[0].x + w[1] * N[1].x + w[2] * N[2].x;
        Doubles ny = w[0] * N[0].y + w[1] * N[1].y + w[2] * N[2].y;
        Doubles nz = w[0] * N[0].z + w[1] * N[1].z + w[2] * N[2].z;
        if (back) nx = -nx, ny = -ny, nz = -nz;
        store_lanes(s.nx + at, nx), store_lanes(s.ny + at, ny), store_lanes(s.nz + at, nz);
        for (int q = 0; q < kRunBlock; ++q) s.k[at + q] = int32_t(k0 + j0 + q), s.material[at + q] = &m;
    }
    s.n += count;
}

void flush_lanes(const Frame &f, Lanes &s, dvec3 *row, LightingCount &count) {
    if (s.n == 0) return;
    light_lanes(f, s, count);
    for (int i = 0; i < s.n; ++i) row[s.k[i]] = dvec3(s.r[i], s.g[i], s.b[i]);
    s.n = 0;
    s.one_material = true;
}

// One row of samples into `row`: its shading where a triangle is, else the background
// (left unwritten with one sample per pixel: store_row writes its code itself); Phong
// samples are lit in lanes, whatever their objects' materials (a lane holds its own: one
// material at a time, 100 materials on 10k tiles broke the lanes into runs of ~10), and
// gathered a run of one triangle's samples at a time.
ZR_INLINE void shade_row_body(const Frame &f, Band &b, int64_t r, const uint32_t *owner, dvec3 *row) {
    const bool lanes = f.scene.shading == ZR_SHADE_PHONG && !f.scene.debug_faces;
    Lanes s;
    for (int64_t k = 0; k < f.sw;) {
        const uint32_t t = owner[k];
        int64_t end = k + 1;
        while (end < f.sw && owner[end] == t) ++end;
        if (t == kNoTriangle) {  // a run of background at once (per sample, the look-ahead cost a 400k frame ~4%)
            if (f.n > 1) std::fill(row + k, row + end, f.background);
            for (int64_t j = end; j < std::min<int64_t>(f.sw, end + int64_t(kAheadCorners)); ++j)  // what it skipped
                if (owner[j] != kNoTriangle) prefetch_corners(f, f.triangles[owner[j]].v, 0, true);
            k = end;
            continue;
        }
        const int64_t ahead_t = end - 1 + int64_t(kAhead), ahead_v = end - 1 + int64_t(kAheadCorners);
        if (ahead_t < f.sw && owner[ahead_t] != kNoTriangle) __builtin_prefetch(&f.triangles[owner[ahead_t]]);
        if (ahead_v < f.sw && owner[ahead_v] != kNoTriangle) prefetch_corners(f, f.triangles[owner[ahead_v]].v, 0, true);
        b.samples_shaded += uint64_t(end - k);
        if (!lanes) {
            for (; k < end; ++k) row[k] = shade_sample(f, t, k, r, b.lighting);
            continue;
        }
        while (k < end) {
            if (s.n == kLanes) flush_lanes(f, s, row, b.lighting);
            const int count = int(std::min<int64_t>(end - k, kLanes - s.n));
            gather_run(f, t, k, count, r, s);
            k += count;
        }
    }
    flush_lanes(f, s, row, b.lighting);
}

// One copy per instruction set, as light_lanes; the same bits from each.
void shade_row_baseline(const Frame &f, Band &b, int64_t r, const uint32_t *owner, dvec3 *row) {
    shade_row_body(f, b, r, owner, row);
}
#if defined(__x86_64__)
__attribute__((target("avx2"))) void shade_row_avx2(const Frame &f, Band &b, int64_t r, const uint32_t *owner,
                                                     dvec3 *row) {
    shade_row_body(f, b, r, owner, row);
}
__attribute__((target("avx512f"))) void shade_row_avx512(const Frame &f, Band &b, int64_t r, const uint32_t *owner,
                                                         dvec3 *row) {
    shade_row_body(f, b, r, owner, row);
}
#endif

void shade_row(const Frame &f, Band &b, int64_t r, const uint32_t *owner, dvec3 *row) {
#if defined(__x86_64__)
    if (f.simd == ZR_SIMD_AVX512) return shade_row_avx512(f, b, r, owner, row);
    if (f.simd == ZR_SIMD_AVX2) return shade_row_avx2(f, b, r, owner, row);
#endif
    shade_row_baseline(f, b, r, owner, row);
}

// `count` copies of the three channels `pixel` from `out` on: the first pixel, then the run
// filled so far copied after itself, doubling (a copy of three bytes per pixel made the 400k
// frame, three quarters background, ~1% slower).
template <class T>
void fill_pixels(T *out, const T pixel[3], size_t count) {
    if (count == 0) return;
    std::memcpy(out, pixel, 3 * sizeof(T));
    for (size_t done = 1; done < count;) {
        const size_t n = std::min(done, count - done);
        std::memcpy(out + 3 * done, out, 3 * n * sizeof(T));
        done += n;
    }
}

// The background's encoded pixel, and its linear value.
struct Background {
    uint8_t code[3];
    float linear[3];
};

Background background(const Frame &f) {
    const bool srgb = f.scene.encoding == ZR_ENCODE_SRGB;
    return {{quantize(f.background.r, srgb), quantize(f.background.g, srgb), quantize(f.background.b, srgb)},
            {float(f.background.r), float(f.background.g), float(f.background.b)}};
}

// `count` background pixels from `first` on.
void fill_background(const Background &bg, const zr_target &target, size_t first, size_t count) {
    fill_pixels(target.rgb8 + 3 * first, bg.code, count);
    if (target.linear) fill_pixels(target.linear + 3 * first, bg.linear, count);
}

// One sample per pixel: the row's shaded runs from `color`, its empty runs as the
// background's code, written once, not quantized pixel by pixel.
void store_row(const Frame &f, const Background &bg, const zr_target &target, size_t first, const dvec3 *color,
               const uint32_t *owner) {
    const size_t width = size_t(f.width);
    for (size_t k = 0; k < width;) {
        const bool empty = owner[k] == kNoTriangle;
        size_t end = k + 1;
        while (end < width && (owner[end] == kNoTriangle) == empty) ++end;
        if (empty) fill_background(bg, target, first + k, end - k);
        else store_pixels(f, target, first + k, color + k, end - k);
        k = end;
    }
}

}  // namespace

// Deferred: only the sample's nearest triangle is lit, once, whatever the overdraw.
// With one sample per pixel the sample is the pixel: stored at once, no sum is kept.
void shade_band(const Frame &f, Band &b, const zr_target &target) {
    const bool direct = f.n == 1;
    const Background bg = background(f);
    if (direct) b.pixel_sum.clear();
    else b.pixel_sum.assign(size_t(b.rows) * size_t(f.width), dvec3(0));
    b.row_color.resize(size_t(f.sw));
    const int64_t first = int64_t(b.row0) * f.n;
    for (int64_t r = 0; r < int64_t(b.rows) * f.n; ++r) {
        check_cancel(f.scene);
        const uint32_t *owner = &b.owner[size_t(r) * size_t(f.sw)];
        shade_row(f, b, first + r, owner, b.row_color.data());
        if (direct) {
            store_row(f, bg, target, size_t(b.row0 + r) * size_t(f.width), b.row_color.data(), owner);
            continue;
        }
        size_t pixel_row = size_t(r >> f.n_shift) * size_t(f.width);
        for (int64_t k = 0; k < f.sw; ++k) b.pixel_sum[pixel_row + size_t(k >> f.n_shift)] += b.row_color[size_t(k)];
    }
}

namespace {

// Back from the depth buffer's value to the distance along the view direction.
double eye_depth(const Frame &f, double q) {
    if (!(q >= 0)) return std::numeric_limits<double>::infinity();
    return f.camera.ortho ? f.camera.far_plane - q : 1.0 / (q + 1.0 / f.camera.far_plane);
}

}  // namespace

// A band no triangle touches is the lecture's refresh buffer at its initial value.
void clear_band(const Frame &f, const Band &b, const zr_target &target) {
    const size_t width = size_t(f.width), first = size_t(b.row0) * width, count = size_t(b.rows) * width;
    fill_background(background(f), target, first, width);  // the first row; the others are copies
    for (size_t row = 1; row < size_t(b.rows); ++row) {
        std::memcpy(target.rgb8 + 3 * (first + row * width), target.rgb8 + 3 * first, 3 * width);
        if (target.linear)
            std::memcpy(target.linear + 3 * (first + row * width), target.linear + 3 * first, 3 * width * sizeof(float));
    }
    if (target.depth) std::fill(target.depth + first, target.depth + first + count, std::numeric_limits<double>::infinity());
}

void resolve_band(const Frame &f, Band &b, const zr_target &target) {
    const double inv = 1.0 / double(f.n * f.n);
    const size_t first = size_t(b.row0) * size_t(f.width);
    for (int j = 0; j < b.rows && !b.pixel_sum.empty(); ++j) {  // empty: stored as shaded
        check_cancel(f.scene);
        const size_t row = size_t(j) * size_t(f.width);
        for (int i = 0; i < f.width; ++i) b.row_color[size_t(i)] = b.pixel_sum[row + size_t(i)] * inv;
        store_pixels(f, target, first + row, b.row_color.data(), size_t(f.width));
    }
    if (!target.depth) return;
    for (int j = 0; j < b.rows; ++j) {
        check_cancel(f.scene);
        for (int i = 0; i < f.width; ++i) {
            double nearest = -std::numeric_limits<double>::infinity();
            for (int y = 0; y < f.n; ++y)
                for (int x = 0; x < f.n; ++x)
                    nearest = std::max(nearest, b.depth[size_t(j * f.n + y) * size_t(f.sw) + size_t(i * f.n + x)]);
            target.depth[first + size_t(j) * size_t(f.width) + size_t(i)] = eye_depth(f, nearest);
        }
    }
}

}  // namespace zr
