// Transform stage: camera and model matrices, vertices to world and clip space.
#include "parallel.hpp"
#include "pipeline.hpp"

#include <glm/gtc/matrix_transform.hpp>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

namespace zr {

dvec3 safe_normalize_scaled(dvec3 v) {
    double m = std::max({std::fabs(v.x), std::fabs(v.y), std::fabs(v.z)});
    if (!(m > 0) || !std::isfinite(m)) return dvec3(0);
    v /= m;  // scale first so the length neither overflows nor underflows
    return v / std::sqrt(glm::dot(v, v));
}

Camera make_camera(const zr_camera &c, int width, int height) {
    Camera cam;
    dvec3 eye(c.eye[0], c.eye[1], c.eye[2]);
    dvec3 target(c.target[0], c.target[1], c.target[2]);
    dvec3 up(c.up[0], c.up[1], c.up[2]);
    dvec3 forward = target - eye;
    if (forward == dvec3(0)) throw Invalid("camera: eye equals target");
    if (glm::cross(up, forward) == dvec3(0))
        throw Invalid("camera.up: parallel to the view direction (or zero)");
    double aspect = double(width) / double(height);
    cam.eye = eye;
    cam.to_eye = safe_normalize(eye - target);
    cam.ortho = c.projection == ZR_ORTHOGRAPHIC;
    cam.near_plane = c.near_plane;
    cam.far_plane = c.far_plane;
    cam.view = glm::lookAt(eye, target, up);
    if (cam.ortho) {
        double h = c.ortho_height / 2, w = h * aspect;
        cam.proj = glm::ortho(-w, w, -h, h, c.near_plane, c.far_plane);
    } else {
        cam.proj = glm::perspective(glm::radians(c.fov_y_deg), aspect, c.near_plane, c.far_plane);
    }
    cam.view_proj = cam.proj * cam.view;
    return cam;
}

dmat4 model_matrix(const double m[16]) {
    dmat4 out;  // glm is column-major: out[col][row]
    for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) out[c][r] = m[4 * r + c];
    return out;
}

dmat3 normal_matrix(const dmat4 &model) {
    return glm::transpose(glm::inverse(dmat3(model)));  // check_object made sure it has one
}

namespace {

// An object's bounds in object space.
struct Box {
    dvec3 lo, hi;
};

Box box_of(const double *p, uint64_t begin, uint64_t end) {
    Box b{dvec3(p[3 * begin], p[3 * begin + 1], p[3 * begin + 2]), {}};
    b.hi = b.lo;
    for (uint64_t i = begin + 1; i < end; ++i) {
        dvec3 q(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
        b.lo = glm::min(b.lo, q);
        b.hi = glm::max(b.hi, q);
    }
    return b;
}

// A big object's bounds, its positions shared out: min and max are exact, so the box is
// the same for any split.
Box shared_box_of(int threads, const zr_object &o) {
    std::vector<Box> part(size_t(threads) * kPiecesPerWorker);
    const uint64_t n = o.n_positions;
    parallel_for(threads, part.size(), 1, [&](size_t c0, size_t c1) {
        for (size_t c = c0; c < c1; ++c) part[c] = box_of(o.positions, n * c / part.size(), n * (c + 1) / part.size());
    });
    Box b = part[0];
    for (const Box &q : part) b.lo = glm::min(b.lo, q.lo), b.hi = glm::max(b.hi, q.hi);
    return b;
}

// A plane of the view volume that all eight corners of the box lie beyond.
bool box_outside(const dmat4 &to_clip, const Box &b) {
    unsigned all = 0x3f;
    for (int i = 0; i < 8; ++i) {
        dvec3 p((i & 1) ? b.hi.x : b.lo.x, (i & 2) ? b.hi.y : b.lo.y, (i & 4) ? b.hi.z : b.lo.z);
        dvec4 c = to_clip * dvec4(p, 1);
        unsigned out = (c.x > c.w) | (c.x < -c.w) << 1 | (c.y > c.w) << 2 |
                       (c.y < -c.w) << 3 | (c.z > c.w) << 4 | (c.z < -c.w) << 5;
        all &= out;
    }
    return all != 0;
}

// Area-weighted vertex normals, the sum of the adjacent faces' cross products, into
// n[i] (packed, not in the vertices: the sums stay in cache). Each worker owns a range of
// vertices and adds the faces of its vertices in face order, skipping the blocks of faces
// whose index range misses its own: the same bits for any number of workers. A face is
// crossed where it is added, not kept (a 1M-triangle mesh would keep 24 MB): only faces
// on the border of two ranges are crossed twice.
void face_weighted_normals(Frame &f, const zr_object &o, dvec3 *n) {
    constexpr uint64_t kBlock = 4096;
    const double *p = o.positions;
    const uint64_t blocks = (o.n_triangles + kBlock - 1) / kBlock;
    std::vector<std::pair<uint32_t, uint32_t>> range(blocks);  // lowest and highest index in a block
    parallel_for(f.threads, blocks, 16, [&](size_t b0, size_t b1) {
        for (size_t b = b0; b < b1; ++b) {
            uint32_t lo = UINT32_MAX, hi = 0;
            for (uint64_t i = 3 * b * kBlock; i < 3 * std::min(o.n_triangles, (b + 1) * kBlock); ++i)
                lo = std::min(lo, o.triangles[i]), hi = std::max(hi, o.triangles[i]);
            range[b] = {lo, hi};
        }
    });
    auto corner = [p](uint32_t i) { return dvec3(p[3 * i], p[3 * i + 1], p[3 * i + 2]); };
    // One piece per worker: a piece reads every block of faces that touches its range, all
    // of them when the indices are scattered.
    const size_t per_worker = (o.n_positions + size_t(f.threads) - 1) / size_t(f.threads);
    parallel_for(f.threads, o.n_positions, std::max<size_t>(65536, per_worker), [&](size_t begin, size_t end) {
        std::fill(n + begin, n + end, dvec3(0));
        auto mine = [&](uint32_t v) { return v >= begin && v < end; };
        for (uint64_t b = 0; b < blocks; ++b) {
            if (range[b].second < begin || range[b].first >= end) continue;
            for (uint64_t t = b * kBlock; t < std::min(o.n_triangles, (b + 1) * kBlock); ++t) {
                const uint32_t *tri = o.triangles + 3 * t;
                if (!mine(tri[0]) && !mine(tri[1]) && !mine(tri[2])) continue;
                const dvec3 a = corner(tri[0]), face = glm::cross(corner(tri[1]) - a, corner(tri[2]) - a);
                for (int k = 0; k < 3; ++k)
                    if (mine(tri[k])) n[tri[k]] += face;
            }
        }
    });
}

void transform_vertex(const Frame &f, const Placed &at, const zr_object &o, size_t i, const dvec3 *derived,
                      Vertex &v) {
    dvec3 p(o.positions[3 * i], o.positions[3 * i + 1], o.positions[3 * i + 2]);
    v.world = dvec3(at.model * dvec4(p, 1));
    const dvec4 clip = f.camera.view_proj * dvec4(v.world, 1);
    v.set_clip(clip);
    dvec3 n = o.normals ? dvec3(o.normals[3 * i], o.normals[3 * i + 1], o.normals[3 * i + 2]) : derived[i];
    v.normal = safe_normalize(at.normal_to_world * n);
    v.code = uint8_t(outcode(clip, f.guard));
    v.x = v.y = v.inv_w = v.depth = 0;
    v.X = v.Y = 0;
    v.representable = false;
    if (!(v.code & (kNear | kGuard))) project_vertex(f, v);  // only these are ever projected
}

// A vertex array bigger than the caches is written once and read again only by the cull
// pass: streaming stores skip reading each line in before overwriting it (half the traffic).
// Not into memory just allocated: the kernel zeroes each new page through the cache as it
// faults it in, so plain stores hit, where streaming ones would write the page out twice
// (a cold 400k-triangle render: transform ~10.4 ms streaming, ~8.8 ms not).
void store_vertex(Vertex &dst, const Vertex &src, bool stream) {
#if defined(__SSE2__)
    if (stream) {
        const __m128i *from = reinterpret_cast<const __m128i *>(&src);
        __m128i *to = reinterpret_cast<__m128i *>(&dst);
        for (size_t k = 0; k < sizeof(Vertex) / sizeof(__m128i); ++k) _mm_stream_si128(to + k, _mm_load_si128(from + k));
        return;
    }
#endif
    dst = src;
}

}  // namespace

void transform_objects(Frame &f) {
    // Which objects lie outside, a pass over all positions: the workers share out the
    // small objects, and each big one's positions.
    auto big = [&](const zr_object &o) { return worth_threads(f.threads, o.n_positions) > 1; };
    uint64_t positions = 0;
    for (uint64_t i = 0; i < f.scene.n_objects; ++i) positions += f.scene.objects[i].n_positions;
    std::vector<uint8_t> outside(f.scene.n_objects);
    auto test = [&](size_t i, const Box &b) {
        outside[i] = box_outside(f.camera.view_proj * model_matrix(f.scene.objects[i].matrix), b);
    };
    parallel_for(worth_threads(f.threads, positions), f.scene.n_objects, 1, [&](size_t begin, size_t end) {
        for (size_t i = begin; i < end; ++i) {
            const zr_object &o = f.scene.objects[i];
            if (o.n_positions == 0) outside[i] = 1;
            else if (!big(o)) test(i, box_of(o.positions, 0, o.n_positions));
        }
    });
    for (uint64_t i = 0; i < f.scene.n_objects; ++i)
        if (big(f.scene.objects[i])) test(i, shared_box_of(f.threads, f.scene.objects[i]));
    uint64_t vertices = 0, triangles = 0;
    for (uint64_t i = 0; i < f.scene.n_objects; ++i) {
        const zr_object &o = f.scene.objects[i];
        f.stats.triangles_in += o.n_triangles;
        dmat4 model = model_matrix(o.matrix);
        dmat3 normal_to_world = normal_matrix(model);
        if (outside[i]) {
            f.stats.objects_outside++;
            f.stats.triangles_outside += o.n_triangles;
            continue;
        }
        f.placed.push_back({uint32_t(i), uint32_t(vertices), triangles, model, normal_to_world});
        vertices += o.n_positions;
        triangles += o.n_triangles;
    }
    const bool fresh = f.vertices.capacity() < vertices;  // not lent by a workspace that had room
    f.vertices.resize(vertices);
    f.derived_normal.clear();
    for (const Placed &at : f.placed) {
        const zr_object &o = f.scene.objects[at.object];
        if (o.normals) continue;
        f.derived_normal.resize(vertices);
        face_weighted_normals(f, o, f.derived_normal.data() + at.first_vertex);
    }
    // Vertices are independent: the workers share them out across objects.
    const bool stream = !fresh && f.vertices.size() * sizeof(Vertex) > (size_t(16) << 20);
    parallel_for(f.threads, f.vertices.size(), 16384, [&](size_t begin, size_t end) {
        check_cancel(f.scene);
        if (begin == end) return;  // no objects placed: nothing to look up
        if (fresh) populate(&f.vertices[begin], (end - begin) * sizeof(Vertex));  // each worker its own piece
        PlacedCursor<uint32_t> objects(f.placed, &Placed::first_vertex, begin);
        Vertex v;
        for (size_t i = begin; i < end; ++i) {
            const Placed &at = objects(i);
            const zr_object &o = f.scene.objects[at.object];
            const dvec3 *derived = o.normals ? nullptr : f.derived_normal.data() + at.first_vertex;
            transform_vertex(f, at, o, i - at.first_vertex, derived, v);
            store_vertex(f.vertices[i], v, stream);
        }
#if defined(__SSE2__)
        _mm_sfence();  // streamed stores are weakly ordered: done before the workers join
#endif
    });
}

}  // namespace zr
