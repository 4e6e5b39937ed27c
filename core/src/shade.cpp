// Shade stage: the illumination model (ambient + Lambert diffuse + Phong or
// Blinn specular, summed over the lights), the shading modes, and the resolve
// of samples into encoded pixels.
#include "pipeline.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace zr {

std::vector<PointLight> expand_lights(const zr_light *lights, uint64_t n) {
    std::vector<PointLight> out;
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
            for (int a = 0; a < nu; ++a)
                for (int b = 0; b < nv; ++b) {
                    double su = (a + 0.5) / nu - 0.5, sv = (b + 0.5) / nv - 0.5;
                    out.push_back({false, position + su * u + sv * v, dvec3(0), share});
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

dvec3 vertex_color(const Frame &f, const zr_material &m, Vertex &v, bool back, LightingCount &count) {
    int side = back ? 1 : 0;
    if (!(v.lit & (1u << side))) {
        v.color[side] = illuminate(f, m, v.world, back ? -v.normal : v.normal, count);
        v.lit |= uint8_t(1u << side);
    }
    return v.color[side];
}

namespace {

// Perspective-correct weights of the owner triangle at sample (k, r).
void sample_weights(const Frame &f, const Vertex *v[3], int64_t k, int64_t r, double w[3]) {
    const int64_t step = kSubpixel / f.n, offset = step / 2;
    const int64_t px = k * step + offset, py = r * step + offset;
    const Vertex *a[3] = {v[1], v[2], v[0]}, *b[3] = {v[2], v[0], v[1]};
    double sum = 0;
    for (int i = 0; i < 3; ++i) {
        int64_t E = (b[i]->X - a[i]->X) * (py - a[i]->Y) - (b[i]->Y - a[i]->Y) * (px - a[i]->X);
        w[i] = double(E) * v[i]->inv_w;
        sum += w[i];
    }
    for (int i = 0; i < 3; ++i) w[i] /= sum;
}

dvec3 shade_sample(const Frame &f, uint32_t t, int64_t k, int64_t r, LightingCount &count) {
    const Triangle &tri = f.triangles[t];
    const Vertex *v[3] = {&f.vertices[tri.v[0]], &f.vertices[tri.v[1]], &f.vertices[tri.v[2]]};
    if (f.scene.debug_faces) {
        dvec3 n = safe_normalize(glm::cross(v[1]->world - v[0]->world, v[2]->world - v[0]->world));
        dvec3 to_eye = f.camera.ortho ? f.camera.to_eye : safe_normalize(f.camera.eye - v[0]->world);
        double shade = 0.35 + 0.65 * std::fabs(glm::dot(n, to_eye));
        return shade * (tri.culled ? dvec3(0.9, 0.15, 0.1) : dvec3(0.15, 0.8, 0.25));
    }
    if (f.scene.shading == ZR_SHADE_FLAT) return f.flat_color[tri.face];
    double w[3];
    sample_weights(f, v, k, r, w);
    if (f.scene.shading == ZR_SHADE_GOURAUD) {
        int side = tri.back ? 1 : 0;
        return w[0] * v[0]->color[side] + w[1] * v[1]->color[side] + w[2] * v[2]->color[side];
    }
    dvec3 P = w[0] * v[0]->world + w[1] * v[1]->world + w[2] * v[2]->world;
    dvec3 N = safe_normalize(w[0] * v[0]->normal + w[1] * v[1]->normal + w[2] * v[2]->normal);
    return illuminate(f, f.scene.objects[tri.object].material, P, tri.back ? -N : N, count);
}

double srgb_encode(double c) {
    return c <= 0.0031308 ? 12.92 * c : 1.055 * std::pow(c, 1 / 2.4) - 0.055;
}

uint8_t quantize(double c, bool srgb) {
    c = std::min(1.0, std::max(0.0, c));
    if (srgb) c = srgb_encode(c);
    return uint8_t(std::floor(255 * c + 0.5));
}

}  // namespace

namespace {

void store_pixel(const Frame &f, const zr_target &target, size_t p, const dvec3 &mean) {
    const bool srgb = f.scene.encoding == ZR_ENCODE_SRGB;
    for (int c = 0; c < 3; ++c) {
        target.rgb8[3 * p + c] = quantize(mean[c], srgb);
        if (target.linear) target.linear[3 * p + c] = float(mean[c]);
    }
}

}  // namespace

// Deferred: only the sample's nearest triangle is lit, once, whatever the overdraw.
// With one sample per pixel the sample is the pixel: stored at once, no sum is kept.
void shade_band(const Frame &f, Band &b, const zr_target &target) {
    const bool direct = f.n == 1;
    if (direct) b.pixel_sum.clear();
    else b.pixel_sum.assign(size_t(b.rows) * size_t(f.width), dvec3(0));
    const int64_t first = int64_t(b.row0) * f.n;
    for (int64_t r = 0; r < int64_t(b.rows) * f.n; ++r)
        for (int64_t k = 0; k < f.sw; ++k) {
            uint32_t t = b.owner[size_t(r) * size_t(f.sw) + size_t(k)];
            dvec3 c = f.background;
            if (t != kNoTriangle) {
                c = shade_sample(f, t, k, first + r, b.lighting);
                b.samples_shaded++;
            }
            size_t pixel = size_t(r / f.n) * size_t(f.width) + size_t(k / f.n);
            if (direct) store_pixel(f, target, size_t(b.row0) * size_t(f.width) + pixel, c);
            else b.pixel_sum[pixel] += c;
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
    const bool srgb = f.scene.encoding == ZR_ENCODE_SRGB;
    const uint8_t code[3] = {quantize(f.background.r, srgb), quantize(f.background.g, srgb),
                             quantize(f.background.b, srgb)};
    const size_t first = size_t(b.row0) * size_t(f.width), count = size_t(b.rows) * size_t(f.width);
    for (size_t p = first; p < first + count; ++p)
        for (int c = 0; c < 3; ++c) {
            target.rgb8[3 * p + c] = code[c];
            if (target.linear) target.linear[3 * p + c] = float(f.background[c]);
        }
    if (target.depth) std::fill(target.depth + first, target.depth + first + count, std::numeric_limits<double>::infinity());
}

void resolve_band(const Frame &f, const Band &b, const zr_target &target) {
    const double inv = 1.0 / double(f.n * f.n);
    const size_t first = size_t(b.row0) * size_t(f.width);
    for (size_t p = 0; p < b.pixel_sum.size(); ++p) store_pixel(f, target, first + p, b.pixel_sum[p] * inv);
    if (!target.depth) return;
    for (int j = 0; j < b.rows; ++j)
        for (int i = 0; i < f.width; ++i) {
            double nearest = -std::numeric_limits<double>::infinity();
            for (int y = 0; y < f.n; ++y)
                for (int x = 0; x < f.n; ++x)
                    nearest = std::max(nearest, b.depth[size_t(j * f.n + y) * size_t(f.sw) + size_t(i * f.n + x)]);
            target.depth[first + size_t(j) * size_t(f.width) + size_t(i)] = eye_depth(f, nearest);
        }
}

}  // namespace zr
