// libFuzzer target: any bytes are read as a scene's JSON text (with buffers and a mesh
// file), then become a small scene, a primitive and a batch of colors. The core must answer each
// with a status: never a crash, a hang or undefined behaviour (the fuzz build runs
// under ASan and UBSan).
#include "zraster.h"

#include <cstdint>
#include <cstdio>
#include <cstring>
#include <vector>

namespace {

struct Input {
    const uint8_t *p;
    size_t n;

    uint8_t byte() {
        if (n == 0) return 0;
        --n;
        return *p++;
    }
    uint32_t u32() {
        uint32_t v = 0;
        for (int i = 0; i < 4; ++i) v = v << 8 | byte();
        return v;
    }
    double raw() {
        uint64_t bits = 0;
        for (int i = 0; i < 8; ++i) bits = bits << 8 | byte();
        double d;
        std::memcpy(&d, &bits, sizeof d);
        return d;
    }
    // Mostly small values; one in eight any double at all (NaN, inf, 1e308, subnormals).
    double number() {
        uint8_t mode = byte();
        if (mode < 32) return raw();
        return double(int8_t(byte())) / 16.0 * double(1 + (mode & 7));
    }
    void vec(double *v, double base0 = 0, double base1 = 0, double base2 = 0) {
        v[0] = base0 + number(), v[1] = base1 + number(), v[2] = base2 + number();
    }
};

struct Mesh {
    std::vector<double> positions, normals;
    std::vector<uint32_t> triangles;
};

// The file reader's answer: a tetrahedron, or a refusal for a name starting with "x".
const double kFilePositions[] = {0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1};
const int64_t kFileTriangles[] = {0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3};

int32_t read_file(void *, const char *name, uint64_t, zr_mesh_file *mesh, zr_error *err) {
    if (name[0] == 'x') {
        std::snprintf(err->message, sizeof err->message, "refused");
        return ZR_INVALID;
    }
    *mesh = zr_mesh_file{kFilePositions, nullptr, kFileTriangles, 4, 4, ZR_FLOAT64, ZR_INT64};
    return ZR_OK;
}

// The bytes as a scene text, with two buffers lent (their own bytes): the reader answers
// with a document or a message naming a place, and a document's scene renders or is refused.
void read_scene(const uint8_t *data, size_t size) {
    std::vector<uint8_t> lent(data, data + size);
    lent.resize((size + 7) / 8 * 8);
    const zr_buffer buffers[2] = {{lent.data(), lent.size() / 24 * 24}, {lent.data(), lent.size() / 12 * 12}};
    zr_read_input in{};
    in.text = reinterpret_cast<const char *>(data);
    in.length = size;
    in.buffers = buffers;
    in.n_buffers = 2;
    in.read_file = read_file;
    in.limits = zr_limits{64, 64 * 64 * 4, 20000, 64, 64 * 64 * 4 * 16};
    zr_document *doc = nullptr;
    zr_error err{};
    const int32_t status = zr_read(&in, &doc, &err);
    if ((status == ZR_OK) != (doc != nullptr) || (status != ZR_OK && !err.message[0])) __builtin_trap();
    if (!doc) return;
    zr_scene s = *zr_document_scene(doc);
    s.threads = 1;
    std::vector<uint8_t> rgb(3 * size_t(s.width) * size_t(s.height));
    zr_target target{rgb.data(), nullptr, nullptr, nullptr, nullptr};
    const int32_t rendered = zr_render(&s, &target, nullptr, &err);
    if (rendered != ZR_OK && rendered != ZR_INVALID) __builtin_trap();
    zr_document_free(doc);
}

// on_rows must see every row once, top to bottom.
struct RowsSeen {
    int32_t next = 0;
};

int32_t see_rows(void *user, int32_t begin, int32_t end) {
    RowsSeen &r = *static_cast<RowsSeen *>(user);
    if (begin != r.next || end <= begin) __builtin_trap();
    r.next = end;
    return 0;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    read_scene(data, size);
    Input in{data, size};
    zr_scene s;
    std::memset(&s, 0, sizeof s);
    s.width = 1 + in.byte() % 40;
    s.height = 1 + in.byte() % 40;
    const int32_t samples[4] = {1, 4, 16, 3};
    s.samples = samples[in.byte() % 4];
    s.cull = in.byte() % 4, s.shading = in.byte() % 4, s.specular = in.byte() % 3;
    s.encoding = in.byte() % 3, s.depth_mode = in.byte() % 3;
    in.vec(s.background);
    in.vec(s.ambient);
    zr_camera &c = s.camera;
    c.projection = in.byte() % 3;
    in.vec(c.eye, 0, 0, 5);
    in.vec(c.target);
    in.vec(c.up, 0, 1, 0);
    c.fov_y_deg = 45 + in.number();
    c.ortho_height = 2 + in.number();
    c.near_plane = in.byte() < 200 ? 0.1 : in.number();
    c.far_plane = in.byte() < 200 ? 100 : in.number();

    std::vector<zr_light> lights(in.byte() % 4);
    for (zr_light &l : lights) {
        std::memset(&l, 0, sizeof l);
        l.type = in.byte() % 4;
        l.samples[0] = in.byte() % 5, l.samples[1] = in.byte() % 5;
        in.vec(l.position, 1, 2, 3);
        in.vec(l.direction);
        in.vec(l.u);
        in.vec(l.v);
        in.vec(l.intensity, 1, 1, 1);
    }
    s.lights = lights.data(), s.n_lights = lights.size();

    std::vector<Mesh> meshes(in.byte() % 3);
    std::vector<zr_object> objects(meshes.size());
    for (size_t k = 0; k < meshes.size(); ++k) {
        Mesh &m = meshes[k];
        size_t np = in.byte() % 12, nt = in.byte() % 12;
        for (size_t i = 0; i < 3 * np; ++i) m.positions.push_back(in.number());
        for (size_t i = 0; i < 3 * nt; ++i)
            m.triangles.push_back(in.byte() < 240 ? uint32_t(in.byte() % (np + 1)) : in.u32());
        bool with_normals = in.byte() & 1;
        if (with_normals)
            for (size_t i = 0; i < 3 * np; ++i) m.normals.push_back(in.number());
        zr_object &o = objects[k];
        std::memset(&o, 0, sizeof o);
        o.positions = m.positions.data(), o.n_positions = np;
        o.triangles = m.triangles.data(), o.n_triangles = nt;
        o.normals = with_normals ? m.normals.data() : nullptr;
        for (int i = 0; i < 16; ++i) o.matrix[i] = (i % 5 == 0 ? 1.0 : 0.0) + (in.byte() < 32 ? in.number() : 0);
        in.vec(o.material.color, 1, 1, 1);
        o.material.ka = in.number(), o.material.kd = in.number();
        o.material.ks = in.number(), o.material.ns = in.number();
    }
    s.objects = objects.data(), s.n_objects = objects.size();

    size_t pixels = size_t(s.width) * size_t(s.height);
    std::vector<uint8_t> rgb(3 * pixels);
    std::vector<float> linear(3 * pixels);
    std::vector<double> depth(pixels);
    RowsSeen rows;
    zr_target target = {rgb.data(), in.byte() & 1 ? linear.data() : nullptr, in.byte() & 1 ? depth.data() : nullptr,
                        in.byte() & 1 ? see_rows : nullptr, &rows};
    zr_stats stats;
    zr_error err;
    if (zr_render(&s, &target, &stats, &err) == ZR_OK && target.on_rows && rows.next != s.height) __builtin_trap();

    double params[3] = {in.number(), double(in.byte()), double(in.byte())};
    uint64_t np = 0, nt = 0;
    if (zr_primitive_mesh(in.byte() % 5, params, nullptr, nullptr, nullptr, &np, &nt, &err) == ZR_OK &&
        np < 20000) {
        std::vector<double> p(3 * np), n(3 * np);
        std::vector<uint32_t> t(3 * nt);
        zr_primitive_mesh(in.byte() % 4, params, p.data(), n.data(), t.data(), &np, &nt, &err);
    }

    int32_t src = in.byte() % 14 - 1, dst = in.byte() % 14 - 1;
    size_t colors = in.byte() % 8;
    std::vector<double> values(4 * colors), out(4 * colors);
    for (double &v : values) v = in.number();
    zr_convert(src, dst, values.data(), colors, out.data(), &err);
    return 0;
}
