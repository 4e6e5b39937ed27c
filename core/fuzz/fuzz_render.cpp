// libFuzzer target: any bytes are scanned as JSON text (rows, base64 strings and a list
// of primitives) and decoded as base64, then become a small scene, a primitive and a batch of colors. The core must answer each
// with a status: never a crash, a hang or undefined behaviour (the fuzz build runs
// under ASan and UBSan).
#include "zraster.h"

#include <cstdint>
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

// Whether arrays[i] has the slots of an earlier array of the same text (a repeat).
bool repeats_earlier(const uint8_t *data, const std::vector<zr_json_rows> &arrays, uint64_t i) {
    const zr_json_rows &a = arrays[i];
    for (uint64_t j = 0; j < i; ++j) {
        const zr_json_rows &b = arrays[j];
        if (b.first == a.first && b.rows == a.rows && b.integers == a.integers && b.end - b.begin == a.end - a.begin &&
            std::memcmp(data + a.begin, data + b.begin, a.end - a.begin) == 0)
            return true;
    }
    return false;
}

// The arrays found lie in the text, in order, apart, and their values in the buffer,
// apart too, but for a repeat of an earlier one's text, which may have its slots; one
// worker finds what three find.
void scan_json(const uint8_t *data, size_t size) {
    std::vector<zr_json_rows> arrays(8), alone(8);
    std::vector<uint64_t> values(size / 2 + 1), values_alone(size / 2 + 1);
    uint64_t n = 0, n_alone = 0;
    if (zr_json_find_rows(reinterpret_cast<const char *>(data), size, 1, arrays.data(), arrays.size(), &n,
                          values.data(), values.size(), 3, nullptr) != ZR_OK || n > arrays.size() ||
        zr_json_find_rows(reinterpret_cast<const char *>(data), size, 1, alone.data(), alone.size(), &n_alone,
                          values_alone.data(), values_alone.size(), 1, nullptr) != ZR_OK || n_alone != n)
        __builtin_trap();
    uint64_t end = 0, slots = 0;
    for (uint64_t i = 0; i < n; ++i) {
        const zr_json_rows &a = arrays[i], &b = alone[i];
        const bool again = a.first < slots;
        if (a.begin < end || a.end > size || a.end < a.begin + 7 || data[a.begin] != '[' || data[a.end - 1] != ']' ||
            (again && !repeats_earlier(data, arrays, i)) || a.rows == 0 || a.first + 3 * a.rows > values.size())
            __builtin_trap();
        if (a.begin != b.begin || a.end != b.end || a.rows != b.rows || a.integers != b.integers ||
            a.first > a.begin / 2 || std::memcmp(&values[a.first], &values_alone[b.first], 24 * a.rows))
            __builtin_trap();
        end = a.end;
        if (!again) slots = a.first + 3 * a.rows;
    }
    std::vector<zr_json_span> spans(size / 2 + 1);
    uint64_t n_spans = 0, after = 0;
    if (zr_json_find_base64(reinterpret_cast<const char *>(data), size, 1, spans.data(), spans.size(), &n_spans,
                            nullptr) != ZR_OK || n_spans > spans.size())
        __builtin_trap();
    for (uint64_t i = 0; i < n_spans; ++i) {  // in order, apart, quoted, with no backslash inside
        const zr_json_span &s = spans[i];
        if (s.begin < after || s.end > size || s.end < s.begin + 3 || data[s.begin] != '"' || data[s.end - 1] != '"' ||
            std::memchr(data + s.begin + 1, '\\', s.end - s.begin - 2))
            __builtin_trap();
        after = s.end;
    }
    // Each span is its own first, or has an earlier first with the same bytes.
    std::vector<uint64_t> first(n_spans);
    if (zr_json_first_alike(reinterpret_cast<const char *>(data), size, spans.data(), n_spans, first.data(),
                            nullptr) != ZR_OK)
        __builtin_trap();
    for (uint64_t i = 0; i < n_spans; ++i) {
        const zr_json_span &s = spans[i], &f = spans[first[i]];
        if (first[i] > i || first[first[i]] != first[i] || f.end - f.begin != s.end - s.begin ||
            std::memcmp(data + s.begin, data + f.begin, s.end - s.begin))
            __builtin_trap();
    }
    // Decoded at once, each string gives what decoding it alone gives.
    std::vector<uint64_t> offsets(n_spans), decoded(n_spans);
    uint64_t room = 0;
    for (uint64_t i = 0; i < n_spans; ++i) offsets[i] = room, room += (spans[i].end - spans[i].begin - 2) / 4 * 3;
    std::vector<uint8_t> out(room + 1);
    if (zr_base64_decode_spans(reinterpret_cast<const char *>(data), size, spans.data(), n_spans, out.data(), room,
                               offsets.data(), decoded.data(), 2, nullptr) != ZR_OK)
        __builtin_trap();
    for (uint64_t i = 0; i < n_spans; ++i) {
        std::vector<uint8_t> alone(room + 1);
        uint64_t n_alone = 0;
        const bool ok = zr_base64_decode(reinterpret_cast<const char *>(data) + spans[i].begin + 1,
                                         spans[i].end - spans[i].begin - 2, alone.data(), alone.size(), &n_alone,
                                         nullptr) == ZR_OK;
        if (ok != (decoded[i] != UINT64_MAX) || (ok && (decoded[i] != n_alone ||
                                                        std::memcmp(alone.data(), out.data() + offsets[i], n_alone))))
            __builtin_trap();
    }
    std::vector<uint8_t> bytes(size / 4 * 3 + 1);
    uint64_t written = 0;
    int32_t status = zr_base64_decode(reinterpret_cast<const char *>(data), size, bytes.data(), bytes.size(),
                                      &written, nullptr);
    if ((status != ZR_OK && status != ZR_INVALID) || written > size / 4 * 3) __builtin_trap();
}

// A list of primitives read is a bracketed part of the text, each object a known type
// with only the 14 fields, integer bits among the given ones; with less room, none is read.
void read_primitives(const uint8_t *data, size_t size) {
    const char *text = reinterpret_cast<const char *>(data);
    std::vector<zr_json_primitive> objects(size / 30 + 1);
    zr_json_span list{7, 7};
    uint64_t n = 0;
    if (zr_json_read_primitives(text, size, &list, objects.data(), objects.size(), &n, nullptr) != ZR_OK)
        __builtin_trap();
    if (list.begin == list.end) {
        if (n != 0 || list.begin != 0) __builtin_trap();
        return;
    }
    if (list.end > size || list.end - list.begin < 2 || text[list.begin] != '[' || text[list.end - 1] != ']' ||
        n > objects.size())
        __builtin_trap();
    for (uint64_t i = 0; i < n; ++i) {
        const zr_json_primitive &o = objects[i];
        if (o.type < ZR_CUBE || o.type > ZR_PLANE || o.given >> 14 || (o.integers & ~o.given)) __builtin_trap();
    }
    if (n > 0) {
        zr_json_span again;
        uint64_t fewer = 9;
        if (zr_json_read_primitives(text, size, &again, objects.data(), n - 1, &fewer, nullptr) != ZR_OK ||
            fewer != 0 || again.end != 0)
            __builtin_trap();
    }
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
    scan_json(data, size);
    read_primitives(data, size);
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
