// The scene format's primitives as meshes in object space, counter-clockwise
// seen from outside: cube and pyramid with flat normals, a UV sphere with
// analytic ones, and a plane facing +y.
#include "pipeline.hpp"
#include "status.hpp"

#include <cmath>
#include <string>

namespace zr {

namespace {

struct Mesh {
    std::vector<dvec3> positions, normals;
    std::vector<uint32_t> triangles;

    uint32_t add(dvec3 p, dvec3 n) {
        positions.push_back(p);
        normals.push_back(n);
        return uint32_t(positions.size() - 1);
    }
    void triangle(uint32_t a, uint32_t b, uint32_t c) { triangles.insert(triangles.end(), {a, b, c}); }
};

// A square of edge 2h centered at c in the plane spanned by u and v, u x v its normal.
void square(Mesh &m, dvec3 c, dvec3 u, dvec3 v, double h) {
    dvec3 n = glm::cross(u, v);
    uint32_t a = m.add(c - h * u - h * v, n), b = m.add(c + h * u - h * v, n);
    uint32_t d = m.add(c + h * u + h * v, n), e = m.add(c - h * u + h * v, n);
    m.triangle(a, b, d);
    m.triangle(a, d, e);
}

Mesh cube(double size) {
    Mesh m;
    double h = size / 2;
    const dvec3 X(1, 0, 0), Y(0, 1, 0), Z(0, 0, 1);
    square(m, h * X, Y, Z, h);
    square(m, -h * X, Z, Y, h);
    square(m, h * Y, Z, X, h);
    square(m, -h * Y, X, Z, h);
    square(m, h * Z, X, Y, h);
    square(m, -h * Z, Y, X, h);
    return m;
}

Mesh plane(double size) {
    Mesh m;
    square(m, dvec3(0), dvec3(0, 0, 1), dvec3(1, 0, 0), size / 2);
    return m;
}

Mesh pyramid(double base, double height) {
    Mesh m;
    double h = base / 2;
    square(m, dvec3(0), dvec3(1, 0, 0), dvec3(0, 0, 1), h);  // the base, facing -y
    const dvec3 apex(0, height, 0);
    const dvec3 corner[4] = {{-h, 0, h}, {h, 0, h}, {h, 0, -h}, {-h, 0, -h}};
    for (int i = 0; i < 4; ++i) {
        dvec3 p = corner[i], q = corner[(i + 1) % 4];
        dvec3 n = safe_normalize(glm::cross(q - p, apex - p));
        m.triangle(m.add(p, n), m.add(q, n), m.add(apex, n));
    }
    return m;
}

// Rings of vertices from the +y pole to the -y pole; the poles are single
// vertices and the seam is shared, so the sphere is closed without cracks.
Mesh sphere(double radius, int segments, int rings) {
    Mesh m;
    const double pi = std::acos(-1.0);
    uint32_t top = m.add(dvec3(0, radius, 0), dvec3(0, 1, 0));
    for (int i = 1; i < rings; ++i) {
        double theta = pi * i / rings;
        for (int j = 0; j < segments; ++j) {
            double phi = 2 * pi * j / segments;
            dvec3 n(std::sin(theta) * std::cos(phi), std::cos(theta), -std::sin(theta) * std::sin(phi));
            m.add(radius * n, n);
        }
    }
    uint32_t bottom = m.add(dvec3(0, -radius, 0), dvec3(0, -1, 0));
    auto at = [&](int ring, int j) { return uint32_t(1 + (ring - 1) * segments + j % segments); };
    for (int j = 0; j < segments; ++j) {
        m.triangle(top, at(1, j), at(1, j + 1));
        for (int i = 1; i + 1 < rings; ++i) {
            m.triangle(at(i, j), at(i + 1, j), at(i + 1, j + 1));
            m.triangle(at(i, j), at(i + 1, j + 1), at(i, j + 1));
        }
        m.triangle(at(rings - 1, j), bottom, at(rings - 1, j + 1));
    }
    return m;
}

void require(bool ok, const std::string &message) {
    if (!ok) throw Invalid(message);
}

bool positive(double x) { return x > 0 && std::isfinite(x); }

Mesh build(int32_t kind, const double p[3]) {
    require(p != nullptr, "params: NULL");
    switch (kind) {
        case ZR_CUBE:
            require(positive(p[0]), "cube.size: must be > 0");
            return cube(p[0]);
        case ZR_PLANE:
            require(positive(p[0]), "plane.size: must be > 0");
            return plane(p[0]);
        case ZR_PYRAMID:
            require(positive(p[0]), "pyramid.base: must be > 0");
            require(positive(p[1]), "pyramid.height: must be > 0");
            return pyramid(p[0], p[1]);
        case ZR_SPHERE:
            require(positive(p[0]), "sphere.radius: must be > 0");
            require(p[1] >= 3 && p[1] <= 4096 && p[1] == std::floor(p[1]),
                    "sphere.segments: must be an integer 3 .. 4096");
            require(p[2] >= 2 && p[2] <= 4096 && p[2] == std::floor(p[2]),
                    "sphere.rings: must be an integer 2 .. 4096");
            return sphere(p[0], int(p[1]), int(p[2]));
        default:
            throw Invalid("primitive: unknown kind " + std::to_string(kind));
    }
}

}  // namespace

}  // namespace zr

extern "C" int32_t zr_primitive_mesh(int32_t kind, const double params[3], double *positions,
                                     double *normals, uint32_t *triangles, uint64_t *n_positions,
                                     uint64_t *n_triangles, zr_error *err) {
    return zr::guarded(err, [&] {
        if (!n_positions || !n_triangles) throw zr::Invalid("n_positions, n_triangles: NULL");
        zr::Mesh m = zr::build(kind, params);
        uint64_t np = m.positions.size(), nt = m.triangles.size() / 3;
        bool fill = positions || normals || triangles;
        if (fill) {
            if (!positions || !normals || !triangles)
                throw zr::Invalid("positions, normals, triangles: give all three or none");
            if (*n_positions < np || *n_triangles < nt)
                throw zr::Invalid("buffers smaller than the counts of the first call");
            for (uint64_t i = 0; i < np; ++i)
                for (int c = 0; c < 3; ++c) {
                    positions[3 * i + c] = m.positions[i][c];
                    normals[3 * i + c] = m.normals[i][c];
                }
            for (size_t i = 0; i < m.triangles.size(); ++i) triangles[i] = m.triangles[i];
        }
        *n_positions = np;
        *n_triangles = nt;
    });
}
