// Reading a scene: the scene format's JSON text, and the buffers it names, checked and
// built into the core's zr_scene. This is the one place where the contract's rules meet a
// document; HTTP bodies, the CLI and Python (texts, paths and dicts alike) all come here.
// The text is parsed with simdjson's On-Demand API, straight into the scene's arrays.
#include "checks.hpp"
#include "status.hpp"
#include "workspace.hpp"

#include <simdjson.h>

#include <charconv>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <memory_resource>
#include <string>
#include <string_view>
#include <unordered_map>
#include <utility>
#include <vector>

struct zr_document {
    zr_scene scene{};
    zr_read_stats stats{};
    std::vector<zr_light> lights;
    std::vector<zr_object> objects;
    std::vector<std::unique_ptr<double[]>> vectors;   // arrays the reader filled
    std::vector<std::unique_ptr<uint32_t[]>> indices;
};

namespace zr {

// What a workspace keeps of a read: the parser's buffers and a padded copy of the text.
struct ReaderMemory {
    simdjson::ondemand::parser parser;
    std::unique_ptr<char[]> text;
    size_t capacity = 0;
};

void FreeReaderMemory::operator()(ReaderMemory *memory) const { delete memory; }

namespace {

namespace od = simdjson::ondemand;
using simdjson::error_code;

// ---- where a value is, spelled out only for a message

struct Path {
    const Path *parent = nullptr;
    std::string_view key;  // a field's name, or
    int64_t index = -1;    // an element's index

    Path field(std::string_view k) const { return Path{this, k, -1}; }
    Path at(uint64_t i) const { return Path{this, {}, int64_t(i)}; }
    std::string str() const {
        std::string s = parent ? parent->str() : std::string();
        if (index >= 0) return s + "[" + std::to_string(index) + "]";
        if (s.empty()) return std::string(key);
        return key.empty() ? s : s + "." + std::string(key);
    }
};

[[noreturn]] void fail(const Path &p, const std::string &message) {
    std::string at = p.str();
    throw Invalid((at.empty() ? "scene" : at) + ": " + message);
}

[[noreturn]] void too_large(const Path &p, const std::string &message) {
    throw TooLarge(p.str() + ": " + message);
}

std::string in_quotes(std::string_view s) {
    constexpr size_t kShown = 48;
    return "'" + std::string(s.substr(0, kShown)) + (s.size() > kShown ? "...'" : "'");
}

// Python's repr of a float (shortest round trip; exponent form below 1e-4 and from 1e16),
// so a message shows a number as the document's author would write it.
std::string float_repr(double x) {
    if (std::isnan(x)) return "nan";
    if (std::isinf(x)) return x > 0 ? "inf" : "-inf";
    char buf[40];
    auto end = std::to_chars(buf, buf + sizeof buf, x, std::chars_format::scientific).ptr;
    std::string_view s(buf, size_t(end - buf));
    const bool negative = s[0] == '-';
    if (negative) s.remove_prefix(1);
    const size_t e = s.find('e');
    std::string digits(s.substr(0, e));
    if (digits.size() > 1) digits.erase(1, 1);  // the point
    const int exponent = std::atoi(std::string(s.substr(e + 1)).c_str());
    std::string out = negative ? "-" : "";
    if (exponent >= -4 && exponent < 16) {
        if (exponent < 0) return out + "0." + std::string(size_t(-exponent - 1), '0') + digits;
        if (digits.size() <= size_t(exponent) + 1) digits.append(size_t(exponent) + 1 - digits.size(), '0');
        std::string fraction = digits.substr(size_t(exponent) + 1);
        return out + digits.substr(0, size_t(exponent) + 1) + "." + (fraction.empty() ? "0" : fraction);
    }
    char exp[16];
    std::snprintf(exp, sizeof exp, "e%c%02d", exponent < 0 ? '-' : '+', std::abs(exponent));
    return out + digits.substr(0, 1) + (digits.size() > 1 ? "." + digits.substr(1) : "") + exp;
}

std::string g(double x) {
    char buf[40];
    std::snprintf(buf, sizeof buf, "%g", x);
    return buf;
}

// ---- numbers as JSON writes them

// A JSON number literal: the double nearest it, and whether it is an integer literal.
struct Number {
    double value = 0;
    bool integer = false;  // written without fraction or exponent
    bool exact = false;    // an integer within int64: `whole` holds it
    bool finite = true;    // false: beyond the range of a double
    int64_t whole = 0;
    std::string_view token;

    std::string shown() const {
        if (exact) return std::to_string(whole);
        if (integer) return token.size() > 40 ? std::string(token.substr(0, 40)) + "..." : std::string(token);
        return finite ? float_repr(value) : std::string(token);
    }
};

bool is_json_number(std::string_view t) {
    size_t i = 0, n = t.size();
    auto digits = [&] {
        size_t start = i;
        while (i < n && t[i] >= '0' && t[i] <= '9') ++i;
        return i > start;
    };
    if (i < n && t[i] == '-') ++i;
    if (i < n && t[i] == '0') ++i;
    else if (!digits()) return false;
    if (i < n && t[i] == '.' && (++i, !digits())) return false;
    if (i < n && (t[i] == 'e' || t[i] == 'E')) {
        ++i;
        if (i < n && (t[i] == '+' || t[i] == '-')) ++i;
        if (!digits()) return false;
    }
    return i == n;
}

// Whether a literal that no double holds exactly is beyond the range (else it underflows to 0).
bool overflows(std::string_view t) {
    size_t i = t[0] == '-' ? 1 : 0;
    long lead = 0;  // the literal's decimal exponent, to the digit
    bool seen = false;
    for (; i < t.size() && t[i] != 'e' && t[i] != 'E'; ++i) {
        if (t[i] == '.') break;
        if (t[i] != '0' || seen) seen = true, ++lead;
    }
    if (!seen) {  // 0.000ddd
        for (++i; i < t.size() && t[i] == '0'; ++i) --lead;
    }
    size_t e = t.find_first_of("eE");
    long exponent = 0;
    if (e != std::string_view::npos) {
        std::string_view x = t.substr(e + 1);
        bool minus = !x.empty() && x[0] == '-';
        if (!x.empty() && (x[0] == '-' || x[0] == '+')) x.remove_prefix(1);
        for (char c : x) exponent = std::min(exponent * 10 + (c - '0'), 100000L);
        if (minus) exponent = -exponent;
    }
    return lead + exponent > 0;
}

std::string_view trimmed(std::string_view t) {
    while (!t.empty() && (t.back() == ' ' || t.back() == '\t' || t.back() == '\n' || t.back() == '\r')) t.remove_suffix(1);
    return t;
}

const char *kind_name(od::json_type t) {
    switch (t) {
        case od::json_type::array: return "a list";
        case od::json_type::object: return "an object";
        case od::json_type::number: return "a number";
        case od::json_type::string: return "a string";
        case od::json_type::boolean: return "a boolean";
        default: return "null";
    }
}

// ---- small values, held until their neighbours say what they must be

// A value of a part of the scene that is not a big array: camera, lights, transforms,
// materials, primitives. Lists keep their first few items and their count; objects their
// fields (to a few levels), so the checks can run in the format's order, whatever the text's.
struct Small {
    enum Kind : uint8_t { kAbsent, kNull, kFalse, kTrue, kNumber, kString, kList, kObject } kind = kAbsent;
    Number number;
    std::string_view text;
    std::pmr::vector<Small> items;  // kList: the first kMaxItems
    uint64_t count = 0;             // kList: all of them
    std::pmr::vector<std::pair<std::string_view, Small>> fields;  // kObject, in the text's order

    Small() = default;
    explicit Small(std::pmr::memory_resource *arena) : items(arena), fields(arena) {}

    bool given() const { return kind != kAbsent; }
    const Small &get(std::string_view key) const {
        static const Small absent;
        for (const auto &f : fields)
            if (f.first == key) return f.second;
        return absent;
    }
    std::string kind_name() const {
        switch (kind) {
            case kAbsent:
            case kNull: return "null";
            case kFalse: return "false";
            case kTrue: return "true";
            case kNumber: return "a number";
            case kString: return "a string";
            case kList: return "a list";
            case kObject: return "an object";
        }
        return "null";
    }
    // As a message quotes it: a string in quotes, a number as written, else its kind.
    std::string shown() const {
        if (kind == kString) return in_quotes(text);
        if (kind == kNumber) return number.shown();
        if (kind == kList && count == items.size()) {
            std::string s = "[";
            for (size_t i = 0; i < items.size(); ++i) s += (i ? ", " : "") + items[i].shown();
            return s + "]";
        }
        return kind_name();
    }
};

constexpr size_t kMaxItems = 16;
constexpr int kMaxDepth = 3;

// The check of one small value, in the scene format's words.
struct Bounds {
    bool has_minimum = false, has_above = false, has_below = false;
    double minimum = 0, above = 0, below = 0;
};
constexpr Bounds kAny{};
constexpr Bounds kNonNegative{true, false, false, 0, 0, 0};
constexpr Bounds kPositive{false, true, false, 0, 0, 0};

double number(const Small &s, const Path &p, Bounds b = kAny) {
    if (s.kind != Small::kNumber) fail(p, "expected a number, got " + s.kind_name());
    if (!s.number.finite)
        fail(p, s.number.integer ? "an integer too large for a double" : "NaN or infinity is not allowed");
    const double x = s.number.value;
    if (b.has_minimum && x < b.minimum) fail(p, "must be >= " + g(b.minimum) + ", got " + g(x));
    if (b.has_above && !(x > b.above)) fail(p, "must be > " + g(b.above) + ", got " + g(x));
    if (b.has_below && !(x < b.below)) fail(p, "must be < " + g(b.below) + ", got " + g(x));
    return x;
}

int64_t integer(const Small &s, const Path &p, int64_t lo, int64_t hi) {
    if (s.kind != Small::kNumber || !s.number.integer)
        fail(p, "expected an integer, got " + (s.kind == Small::kNumber ? s.number.shown() : s.kind_name()));
    if (!s.number.exact || s.number.whole < lo || s.number.whole > hi)
        fail(p, "must be " + std::to_string(lo) + " .. " + std::to_string(hi) + ", got " + s.number.shown());
    return s.number.whole;
}

void vec3(const Small &s, const Path &p, double out[3], Bounds b = kAny) {
    if (s.kind != Small::kList) fail(p, "expected 3 numbers, got " + s.kind_name());
    if (s.count != 3) fail(p, "expected 3 numbers, got " + std::to_string(s.count));
    for (int i = 0; i < 3; ++i) out[i] = number(s.items[size_t(i)], p.at(uint64_t(i)), b);
}

// RGB: three numbers >= 0, or (scalar) one number for all three.
void rgb(const Small &s, const Path &p, double out[3], bool scalar, double maximum = INFINITY) {
    if (scalar && s.kind != Small::kList)
        out[0] = out[1] = out[2] = number(s, p, kNonNegative);
    else
        vec3(s, p, out, kNonNegative);
    if (out[0] > maximum || out[1] > maximum || out[2] > maximum)
        fail(p, "each channel must be in [0, " + g(maximum) + "]");
}

template <size_t N>
int choice(const Small &s, const Path &p, const char *const (&options)[N]) {
    std::string names;
    for (size_t i = 0; i < N; ++i) {
        if (s.kind == Small::kString && s.text == options[i]) return int(i);
        names += (i ? ", " : "") + std::string(options[i]);
    }
    fail(p, "expected one of " + names + ", got " + (s.kind == Small::kString ? in_quotes(s.text) : s.kind_name()));
}

template <size_t N>
bool known(std::string_view key, const char *const (&allowed)[N]) {
    for (const char *name : allowed)
        if (key == name) return true;
    return false;
}

template <size_t N>
[[noreturn]] void unknown(const Path &p, std::string_view key, const char *const (&allowed)[N]) {
    std::string names;
    for (const char *name : allowed) names += (names.empty() ? "" : ", ") + std::string(name);
    fail(p.field(key), "unknown field (known: " + names + ")");
}

// Every field of s is one of allowed.
template <size_t N>
void only(const Small &s, const Path &p, const char *const (&allowed)[N]) {
    for (const auto &f : s.fields)
        if (!known(f.first, allowed)) unknown(p, f.first, allowed);
}

const char *const kSceneFields[] = {"width", "height", "background", "camera", "ambient",
                                    "lights", "objects", "render", "meshes"};
const char *const kCameraFields[] = {"projection", "eye", "target", "up", "fov_y_deg", "ortho_height", "near", "far"};
const char *const kProjections[] = {"perspective", "orthographic"};
const char *const kLightTypes[] = {"point", "directional", "area"};
const char *const kPointFields[] = {"type", "position", "intensity"};
const char *const kDirectionalFields[] = {"type", "direction", "intensity"};
const char *const kAreaFields[] = {"type", "position", "u", "v", "samples", "intensity"};
const char *const kObjectFields[] = {"mesh", "primitive", "transform", "material"};
const char *const kMeshFields[] = {"positions", "triangles", "normals"};
const char *const kBinaryFields[] = {"dtype", "shape", "base64", "buffer"};
const char *const kVectorTypes[] = {"float32", "float64", "uint32", "int32", "uint64", "int64"};  // as zr_dtype
const char *const kIndexTypes[] = {"uint32", "int32", "uint64", "int64"};
const char *const kPrimitiveTypes[] = {"cube", "sphere", "pyramid", "plane"};
const char *const kTransformFields[] = {"matrix", "translate", "rotate_deg", "scale"};
const char *const kMaterialFields[] = {"color", "ka", "kd", "ks", "ns"};
const char *const kRenderFields[] = {"cull", "shading", "specular", "samples", "encoding", "depth"};
const char *const kCulls[] = {"back", "front", "none"};
const char *const kShadings[] = {"phong", "gouraud", "flat"};
const char *const kSpeculars[] = {"blinn", "phong"};
const char *const kEncodings[] = {"linear", "srgb"};
const char *const kDepths[] = {"plane", "incremental"};
const char *const kMeshFileTypes[] = {"obj", "stl", "ply", "glb"};

// ---- base64, as RFC 4648 writes it: the alphabet, padding only at the end, no whitespace

struct Base64Alphabet {
    uint8_t value[256];
    constexpr Base64Alphabet() : value() {
        const char *letters = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        for (int i = 0; i < 256; ++i) value[i] = 0xff;
        for (int i = 0; i < 64; ++i) value[uint8_t(letters[i])] = uint8_t(i);
    }
};
constexpr Base64Alphabet kBase64;

// The decoded size of canonical base64, or -1 for any other text.
int64_t base64_size(std::string_view s) {
    if (s.size() % 4) return -1;
    size_t pad = 0;
    while (pad < 2 && pad < s.size() && s[s.size() - 1 - pad] == '=') ++pad;
    return int64_t(s.size() / 4 * 3 - pad);
}

// Decodes text that base64_size accepted into out (or, out NULL, only checks it); false if
// a character is outside the alphabet.
bool base64_decode(std::string_view s, uint8_t *out) {
    if (!out) {
        uint8_t bad = 0;
        for (size_t i = 0; i < s.size() - (s.size() / 4 * 3 - size_t(base64_size(s))); ++i) bad |= kBase64.value[uint8_t(s[i])];
        return !(bad & 0x80);
    }
    const size_t n = s.size();
    const size_t padding = n >= 1 && s[n - 1] == '=' ? (n >= 2 && s[n - 2] == '=' ? 2 : 1) : 0;
    const uint8_t *in = reinterpret_cast<const uint8_t *>(s.data());
    uint32_t bad = 0;
    const size_t full = n / 4 - (padding ? 1 : 0);
    for (size_t q = 0; q < full; ++q, in += 4, out += 3) {
        uint32_t a = kBase64.value[in[0]], b = kBase64.value[in[1]], c = kBase64.value[in[2]], d = kBase64.value[in[3]];
        bad |= a | b | c | d;
        uint32_t v = a << 18 | b << 12 | c << 6 | d;
        out[0] = uint8_t(v >> 16), out[1] = uint8_t(v >> 8), out[2] = uint8_t(v);
    }
    if (bad & 0x80) return false;
    if (padding) {
        uint32_t a = kBase64.value[in[0]], b = kBase64.value[in[1]];
        uint32_t c = padding == 2 ? 0 : kBase64.value[in[2]];
        if ((a | b | c) & 0x80) return false;
        uint32_t v = a << 18 | b << 12 | c << 6;
        out[0] = uint8_t(v >> 16);
        if (padding == 1) out[1] = uint8_t(v >> 8);
    }
    return true;
}

// ---- the arrays of a mesh

size_t item_size(int32_t dtype) { return dtype == ZR_FLOAT32 || dtype == ZR_UINT32 || dtype == ZR_INT32 ? 4 : 8; }
const char *dtype_name(int32_t dtype) {
    static const char *const names[] = {"float32", "float64", "uint32", "int32", "uint64", "int64"};
    return names[dtype];
}

// The first row holding a value that is not finite, or `rows`.
uint64_t first_nonfinite_row(const double *v, uint64_t rows) {
    constexpr uint64_t kChunk = 4096;
    for (uint64_t begin = 0; begin < rows; begin += kChunk) {
        const uint64_t end = std::min(rows, begin + kChunk);
        if (!finite(v + 3 * begin, 3 * (end - begin)))
            for (uint64_t r = begin; r < end; ++r)
                if (!finite(v + 3 * r, 3)) return r;
    }
    return rows;
}

// Triangle indices as the reader holds them until the positions are known: any index that
// no uint32 holds is kept aside, for the message that it is out of range.
struct Indices {
    const uint32_t *data = nullptr;
    uint64_t rows = 0;
    uint64_t huge_row = UINT64_MAX;  // the first row with an index of 2^32 or more
    std::string huge;                // that index, as written
};

struct Mesh {
    const double *positions = nullptr, *normals = nullptr;
    const uint32_t *triangles = nullptr;
    uint64_t n_positions = 0, n_triangles = 0;
};

class Reader {
  public:
    Reader(const zr_read_input &in, zr_document &doc) : in_(in), doc_(doc) {}

    void read();

  private:
    const zr_read_input &in_;
    zr_document &doc_;
    simdjson::padded_string_view text_;
    od::document json_;
    const char *base_ = nullptr;

    uint64_t triangles_ = 0;  // drawn, each placement counted
    std::unordered_map<std::string, Mesh> named_, files_;
    struct Placement {
        size_t object;
        std::string name;
    };
    std::vector<Placement> placements_;  // objects naming an entry of "meshes"
    struct Primitive {
        int32_t kind;
        double params[3];
        Mesh mesh;
    };
    std::vector<Primitive> primitives_;  // each kind and size built once

    // -- the text
    [[noreturn]] void syntax(error_code e);
    template <class T>
    T take(simdjson::simdjson_result<T> &&r) {
        T v;
        error_code e = std::move(r).get(v);
        if (e) syntax(e);
        return v;
    }
    od::json_type type_of(od::value &v) { return take(v.type()); }
    Number read_number(od::value &v);
    // Small values live in `arena`: an object's in scratch_ (a few vectors each: allocated
    // one by one, they cost more than reading them), those of the scene's top level on the heap.
    Small capture(od::value v, const Path &p, int depth, std::pmr::memory_resource *arena);
    void capture_into(Small &s, od::value v, const Path &p, int depth);  // s's arena holds its parts
    std::pmr::memory_resource *top() const { return std::pmr::new_delete_resource(); }
    alignas(std::max_align_t) unsigned char scratch_buffer_[1 << 14];
    // Emptied as each object starts: nothing read into it outlives the object being read.
    std::pmr::monotonic_buffer_resource scratch_{scratch_buffer_, sizeof scratch_buffer_};
    void check_cancel() {
        if (in_.cancel && __atomic_load_n(in_.cancel, __ATOMIC_RELAXED)) throw Cancelled();
    }

    // -- arrays
    template <class T>
    T *own(uint64_t n, std::vector<std::unique_ptr<T[]>> &list) {
        list.emplace_back(new T[std::max<uint64_t>(1, n)]);
        return list.back().get();
    }
    uint64_t remaining(bool placed) const;
    [[noreturn]] void refuse_triangles(const Path &p) const;
    const double *read_vectors(od::value v, const Path &p, uint64_t &rows);
    Indices read_indices(od::value v, const Path &p, uint64_t max_rows);
    template <class Element>
    void each_of_rows(od::array a, const Path &p, const char *what, Element element);
    const double *list_of_vectors(od::array a, const Path &p, uint64_t &rows);
    Indices list_of_indices(od::array a, const Path &p, uint64_t max_rows);
    const void *binary(od::value v, const Path &p, bool indices, int32_t &dtype, uint64_t &rows, uint64_t max_rows);
    const double *vectors_from(const void *data, int32_t dtype, uint64_t rows, const Path &p);
    Indices indices_from(const void *data, int32_t dtype, uint64_t rows, const Path &p);
    void check_indices(const Indices &t, uint64_t n_positions, const Path &p) const;

    // -- the document's parts
    Mesh read_mesh(od::value v, const Path &p, bool placed);
    Mesh mesh_file(const Small &name, const Path &p);
    void read_object(od::value v, const Path &p);
    void read_meshes(od::value v, const Path &p);
    void read_light(const Small &s, const Path &p);
    void read_camera(const Small &s);
    void read_render(const Small &s);
    Mesh primitive(const Small &s, const Path &p, double &radius);
    void transform(const Small &s, const Path &p, double m[16]);
    void matrix(const Small &s, const Path &p, double m[16]);
    void material(const Small &s, const Path &p, zr_material &m);
    void count_triangles(uint64_t n, const Path &p);
    void place_named_meshes();
    void check_limits();
};

[[noreturn]] void Reader::syntax(error_code e) {
    if (e == simdjson::UTF8_ERROR) {
        const uint8_t *s = reinterpret_cast<const uint8_t *>(in_.text);
        uint64_t i = 0;
        while (i < in_.length) {  // the first byte that does not start a well-formed sequence
            uint8_t c = s[i];
            int extra = c < 0x80 ? 0 : (c >> 5) == 6 ? 1 : (c >> 4) == 14 ? 2 : (c >> 3) == 30 ? 3 : -1;
            bool ok = extra >= 0 && i + uint64_t(extra) < in_.length;
            for (int k = 1; ok && k <= extra; ++k) ok = (s[i + uint64_t(k)] >> 6) == 2;
            if (!ok) break;
            i += uint64_t(extra) + 1;
        }
        throw Invalid("scene: not UTF-8 (at byte " + std::to_string(i) + ")");
    }
    if (e == simdjson::DEPTH_ERROR) throw Invalid("scene: JSON nested too deeply");
    const char *at = nullptr;
    uint64_t offset = in_.length;
    if (base_ && !json_.current_location().get(at) && at >= base_ && at <= base_ + in_.length)
        offset = uint64_t(at - base_);
    std::string_view rest(in_.text + offset, in_.length - offset);
    for (const char *word : {"NaN", "Infinity", "-Infinity"})
        if (rest.substr(0, std::strlen(word)) == word)
            throw Invalid(std::string("scene: ") + word + " is not a number in JSON");
    uint64_t line = 1, column = 1;
    for (uint64_t i = 0; i < offset; ++i) {
        if (in_.text[i] == '\n') ++line, column = 1;
        else if ((uint8_t(in_.text[i]) & 0xc0) != 0x80) ++column;  // a character, not a byte
    }
    const char *what = e == simdjson::EMPTY ? "no value"
                     : e == simdjson::TRAILING_CONTENT ? "extra data after the scene"
                     : e == simdjson::INCOMPLETE_ARRAY_OR_OBJECT || offset >= in_.length ? "unexpected end of text"
                     : e == simdjson::NUMBER_ERROR ? "not a number"
                     : e == simdjson::STRING_ERROR || e == simdjson::UNCLOSED_STRING ? "bad string"
                     : e == simdjson::T_ATOM_ERROR || e == simdjson::F_ATOM_ERROR || e == simdjson::N_ATOM_ERROR
                         ? "unknown word"
                         : "unexpected character";
    throw Invalid("scene: invalid JSON at line " + std::to_string(line) + " column " + std::to_string(column) + ": " + what);
}

bool is_integer_literal(std::string_view t) { return t.find_first_of(".eE") == std::string_view::npos; }

// simdjson's get_double, which rounds any literal right (its get_number does not, for a long
// mantissa with an exponent); "-0" is the integer 0, as Python's json has it.
Number Reader::read_number(od::value &v) {
    Number n;
    n.token = trimmed(v.raw_json_token());
    n.integer = is_integer_literal(n.token);
    if (n.integer && !v.get_int64().get(n.whole)) {
        n.exact = true;
        n.value = double(n.whole);
        return n;
    }
    error_code e = v.get_double().get(n.value);
    if (!e) return n;
    if (e != simdjson::NUMBER_ERROR || !is_json_number(n.token)) syntax(e);
    // Beyond a double's range, or a literal simdjson leaves: as the shortest correctly rounded reading.
    auto r = std::from_chars(n.token.data(), n.token.data() + n.token.size(), n.value);
    if (r.ec == std::errc::result_out_of_range) {
        if (overflows(n.token)) n.finite = false;
        else n.value = n.token[0] == '-' && !n.integer ? -0.0 : 0.0;
    }
    return n;
}

Small Reader::capture(od::value v, const Path &p, int depth, std::pmr::memory_resource *arena) {
    Small s(arena);
    capture_into(s, v, p, depth);
    return s;
}

// Built where it is kept, not returned and moved: moving it into its parent costs more than reading it.
void Reader::capture_into(Small &s, od::value v, const Path &p, int depth) {
    switch (type_of(v)) {
        case od::json_type::array: {
            s.kind = Small::kList;
            s.items.reserve(4);  // a vector, a matrix's row: grown from one, a list of 3 moves its items twice
            for (auto item : take(v.get_array())) {
                od::value x = take(std::move(item));
                if (depth < kMaxDepth && s.items.size() < kMaxItems)
                    capture_into(s.items.emplace_back(s.items.get_allocator().resource()), x, p.at(s.count), depth + 1);
                ++s.count;
            }
            break;
        }
        case od::json_type::object: {
            s.kind = Small::kObject;
            if (depth >= kMaxDepth) break;  // no part of a scene nests so deep: an error follows
            s.fields.reserve(4);
            for (auto f : take(v.get_object())) {
                od::field field = take(std::move(f));
                std::string_view key = take(field.unescaped_key());
                for (const auto &seen : s.fields)
                    if (seen.first == key) fail(p, "duplicate key " + in_quotes(key));
                auto &kept = s.fields.emplace_back(std::piecewise_construct, std::forward_as_tuple(key),
                                                   std::forward_as_tuple(s.fields.get_allocator().resource()));
                capture_into(kept.second, field.value(), p.field(key), depth + 1);
            }
            break;
        }
        case od::json_type::number:
            s.kind = Small::kNumber;
            s.number = read_number(v);
            break;
        case od::json_type::string:
            s.kind = Small::kString;
            s.text = take(v.get_string());
            break;
        case od::json_type::boolean:
            s.kind = take(v.get_bool()) ? Small::kTrue : Small::kFalse;
            break;
        default:
            if (!take(v.is_null())) syntax(simdjson::N_ATOM_ERROR);
            s.kind = Small::kNull;
    }
}

// ---- arrays

// The triangles a mesh may have: max_triangles counts each placement of a mesh, and a mesh
// of "meshes" is placed later.
uint64_t Reader::remaining(bool placed) const {
    const uint64_t cap = in_.limits.max_triangles;
    return !cap ? UINT64_MAX : placed ? cap - std::min(cap, triangles_) : cap;
}

void Reader::refuse_triangles(const Path &p) const {
    too_large(p, "the scene exceeds the limit of " + std::to_string(in_.limits.max_triangles) + " triangles");
}

const double *Reader::read_vectors(od::value v, const Path &p, uint64_t &rows) {
    od::json_type t = type_of(v);
    if (t == od::json_type::array) return list_of_vectors(take(v.get_array()), p, rows);
    if (t != od::json_type::object)
        fail(p, std::string("expected a list of [x, y, z] rows or a binary array, got ") + kind_name(t));
    int32_t dtype;
    const void *data = binary(v, p, false, dtype, rows, UINT64_MAX);
    return vectors_from(data, dtype, rows, p);
}

Indices Reader::read_indices(od::value v, const Path &p, uint64_t max_rows) {
    od::json_type t = type_of(v);
    if (t == od::json_type::array) return list_of_indices(take(v.get_array()), p, max_rows);
    if (t != od::json_type::object)
        fail(p, std::string("expected a list of [i, j, k] rows or a binary array, got ") + kind_name(t));
    int32_t dtype;
    uint64_t rows;
    const void *data = binary(v, p, true, dtype, rows, max_rows);
    return indices_from(data, dtype, rows, p);
}

// The reading of a row's element, inlined into the row loop (a call per number costs ~40%).
#define ZR_INLINE_LAMBDA __attribute__((always_inline))

// element(value, row, column) for each of a list of rows of 3 (`what`: numbers or indices).
template <class Element>
void Reader::each_of_rows(od::array a, const Path &p, const char *what, Element element) {
    uint64_t r = 0;
    for (auto item : a) {
        od::value row = take(std::move(item));
        const od::json_type t = type_of(row);
        if (t != od::json_type::array) fail(p.at(r), std::string("every row must be 3 ") + what + ", got " + kind_name(t));
        uint64_t c = 0;
        for (auto x : take(row.get_array())) {
            if (c < 3) {
                od::value v = take(std::move(x));
                element(v, r, c);
            }
            ++c;
        }
        if (c != 3) fail(p.at(r), std::string("every row must be 3 ") + what + ", got " + std::to_string(c));
        ++r;
    }
    doc_.stats.values_parsed += 3 * r;
}

const double *Reader::list_of_vectors(od::array a, const Path &p, uint64_t &rows) {
    check_cancel();
    rows = take(a.count_elements());
    double *out = own(3 * rows, doc_.vectors);
    each_of_rows(a, p, "numbers", [&](od::value &x, uint64_t r, uint64_t c) ZR_INLINE_LAMBDA {
        double value;
        if (!x.get_double().get(value)) {  // the usual case
            if (value == 0 && std::signbit(value) && is_integer_literal(trimmed(x.raw_json_token()))) value = 0;
            out[3 * r + c] = value;
            return;
        }
        const od::json_type t = type_of(x);
        if (t != od::json_type::number) fail(p.at(r).at(c), std::string("expected a number, got ") + kind_name(t));
        const Number big = read_number(x);
        if (!big.finite) fail(p.at(r), "NaN or infinity is not allowed");
        out[3 * r + c] = big.value;
    });
    return out;
}

Indices Reader::list_of_indices(od::array a, const Path &p, uint64_t max_rows) {
    check_cancel();
    Indices t;
    t.rows = take(a.count_elements());
    if (t.rows > max_rows) refuse_triangles(p);
    uint32_t *out = own(3 * t.rows, doc_.indices);
    t.data = out;
    each_of_rows(a, p, "indices", [&](od::value &x, uint64_t r, uint64_t c) ZR_INLINE_LAMBDA {
        int64_t i;
        if (!x.get_int64().get(i) && i >= 0 && i <= int64_t(UINT32_MAX)) {
            out[3 * r + c] = uint32_t(i);
            return;
        }
        const od::json_type type = type_of(x);
        if (type != od::json_type::number) fail(p.at(r).at(c), std::string("expected an index, got ") + kind_name(type));
        const Number n = read_number(x);
        if (!n.integer) fail(p.at(r).at(c), "expected an integer index, got " + n.shown());
        if (n.exact ? n.whole < 0 : n.token[0] == '-') fail(p.at(r), "index " + n.shown() + " is negative");
        out[3 * r + c] = UINT32_MAX;  // out of range whatever the positions: said once they are known
        if (t.huge_row == UINT64_MAX) t.huge_row = r, t.huge = n.shown();
    });
    return t;
}

// {"dtype", "shape": [N, 3], "base64"} or {"dtype", "shape", "buffer": K}: the bytes and their type.
const void *Reader::binary(od::value v, const Path &p, bool indices, int32_t &dtype, uint64_t &rows, uint64_t max_rows) {
    Small s(&scratch_);
    s.kind = Small::kObject;
    std::string_view base64;
    bool has_base64 = false;
    for (auto f : take(v.get_object())) {
        od::field field = take(std::move(f));
        std::string_view key = take(field.unescaped_key());
        for (const auto &seen : s.fields)
            if (seen.first == key) fail(p, "duplicate key " + in_quotes(key));
        od::value x = field.value();
        if (key == "base64" && type_of(x) == od::json_type::string) {
            // Read where it is: base64 has nothing to unescape, so only a string with a
            // backslash is copied out.
            std::string_view raw = trimmed(x.raw_json_token());
            if (raw.size() >= 2 && raw.back() == '"' && !std::memchr(raw.data() + 1, '\\', raw.size() - 2))
                base64 = raw.substr(1, raw.size() - 2);
            else
                base64 = take(x.get_string());
            has_base64 = true;
            Small marker;
            marker.kind = Small::kString;
            s.fields.emplace_back(key, marker);
        } else {
            s.fields.emplace_back(key, capture(x, p.field(key), 1, &scratch_));
        }
    }
    only(s, p, kBinaryFields);
    for (const char *key : {"dtype", "shape"})
        if (!s.get(key).given()) fail(p.field(key), "required in a binary array");
    const Small &buffer = s.get("buffer");
    if (!has_base64 && !buffer.given()) fail(p.field("base64"), "required in a binary array");
    if (has_base64 && buffer.given()) fail(p, "base64 cannot be combined with buffer");
    dtype = indices ? ZR_UINT32 + choice(s.get("dtype"), p.field("dtype"), kIndexTypes)
                    : choice(s.get("dtype"), p.field("dtype"), kVectorTypes);
    const Small &shape = s.get("shape");
    if (shape.kind != Small::kList || shape.count != 2 || shape.items[0].kind != Small::kNumber ||
        !shape.items[0].number.exact || shape.items[0].number.whole < 0 || shape.items[1].kind != Small::kNumber ||
        !shape.items[1].number.exact || shape.items[1].number.whole != 3)
        fail(p.field("shape"), "expected [N, 3] with N >= 0, got " + shape.shown());
    rows = uint64_t(shape.items[0].number.whole);
    if (rows > max_rows) refuse_triangles(p);
    const uint64_t need = rows * 3 * item_size(dtype);
    if (rows > (uint64_t(1) << 40)) fail(p.field("shape"), "more than 2^40 rows");
    if (buffer.given()) {
        const Path at = p.field("buffer");
        const uint64_t k = uint64_t(integer(buffer, at, 0, INT64_MAX));
        if (k >= in_.n_buffers) fail(at, "no buffer " + std::to_string(k) + " (the scene was given " + std::to_string(in_.n_buffers) + ")");
        const zr_buffer &b = in_.buffers[k];
        if (b.size != need)
            fail(at, std::to_string(b.size) + " bytes, but " + std::to_string(rows) + " x 3 " + dtype_name(dtype) +
                         " need " + std::to_string(need));
        return b.data;
    }
    const int64_t size = base64_size(base64);
    const Path at = p.field("base64");
    if (size < 0) fail(at, "not valid base64");
    if (uint64_t(size) != need && !base64_decode(base64, nullptr)) fail(at, "not valid base64");
    if (uint64_t(size) != need)
        fail(at, std::to_string(size) + " bytes, but " + std::to_string(rows) + " x 3 " + dtype_name(dtype) + " need " +
                     std::to_string(need));
    // Decoded into the scene's own array where its type is the core's, else into bytes for now.
    uint8_t *out;
    if (dtype == ZR_FLOAT64) out = reinterpret_cast<uint8_t *>(own(3 * rows, doc_.vectors));
    else if (dtype == ZR_UINT32) out = reinterpret_cast<uint8_t *>(own(3 * rows, doc_.indices));
    else out = reinterpret_cast<uint8_t *>(own((need + 7) / 8, doc_.vectors));
    if (!base64_decode(base64, out)) fail(at, "not valid base64");
    doc_.stats.bytes_decoded += need;
    return out;
}

// One value of an array in native byte order, as a double.
double as_double(const uint8_t *at, int32_t dtype) {
    switch (dtype) {
        case ZR_FLOAT32: { float x; std::memcpy(&x, at, 4); return double(x); }
        case ZR_UINT32: { uint32_t x; std::memcpy(&x, at, 4); return double(x); }
        case ZR_INT32: { int32_t x; std::memcpy(&x, at, 4); return double(x); }
        case ZR_UINT64: { uint64_t x; std::memcpy(&x, at, 8); return double(x); }
        case ZR_INT64: { int64_t x; std::memcpy(&x, at, 8); return double(x); }
        default: { double x; std::memcpy(&x, at, 8); return x; }
    }
}

template <class T>
bool aligned(const void *p) { return reinterpret_cast<uintptr_t>(p) % alignof(T) == 0; }

bool owned_by(const void *p, const std::vector<std::unique_ptr<double[]>> &a) { return !a.empty() && a.back().get() == p; }
bool owned_by(const void *p, const std::vector<std::unique_ptr<uint32_t[]>> &a) { return !a.empty() && a.back().get() == p; }

// Positions or normals as doubles: in place where they are doubles already, else converted.
const double *Reader::vectors_from(const void *data, int32_t dtype, uint64_t rows, const Path &p) {
    const double *v;
    if (dtype == ZR_FLOAT64 && aligned<double>(data)) {
        v = static_cast<const double *>(data);
        if (!owned_by(data, doc_.vectors)) doc_.stats.buffers_borrowed++;
    } else {
        double *out = own(3 * rows, doc_.vectors);
        const uint8_t *bytes = static_cast<const uint8_t *>(data);
        const size_t size = item_size(dtype);
        for (uint64_t i = 0; i < 3 * rows; ++i) out[i] = as_double(bytes + size * i, dtype);
        v = out;
    }
    const uint64_t bad = first_nonfinite_row(v, rows);
    if (bad < rows) fail(p.at(bad), "NaN or infinity is not allowed");
    return v;
}

Indices Reader::indices_from(const void *data, int32_t dtype, uint64_t rows, const Path &p) {
    Indices t;
    t.rows = rows;
    if (dtype == ZR_UINT32 && aligned<uint32_t>(data)) {
        t.data = static_cast<const uint32_t *>(data);
        if (!owned_by(data, doc_.indices)) doc_.stats.buffers_borrowed++;
        return t;
    }
    uint32_t *out = own(3 * rows, doc_.indices);
    const uint8_t *bytes = static_cast<const uint8_t *>(data);
    for (uint64_t i = 0; i < 3 * rows; ++i) {
        int64_t value;
        bool huge = false;
        if (dtype == ZR_UINT32 || dtype == ZR_INT32) {
            uint32_t u;
            std::memcpy(&u, bytes + 4 * i, 4);
            value = dtype == ZR_INT32 ? int64_t(int32_t(u)) : int64_t(u);
        } else {
            uint64_t u;
            std::memcpy(&u, bytes + 8 * i, 8);
            huge = dtype == ZR_UINT64 && u > uint64_t(INT64_MAX);
            value = int64_t(u);
        }
        if (!huge && value < 0) fail(p.at(i / 3), "index " + std::to_string(value) + " is negative");
        if (huge || value > int64_t(UINT32_MAX)) {
            out[i] = UINT32_MAX;
            if (t.huge_row == UINT64_MAX)
                t.huge_row = i / 3, t.huge = huge ? std::to_string(uint64_t(value)) : std::to_string(value);
        } else {
            out[i] = uint32_t(value);
        }
    }
    t.data = out;
    return t;
}

void Reader::check_indices(const Indices &t, uint64_t n_positions, const Path &p) const {
    if (all_below(t.data, 3 * t.rows, n_positions)) return;
    for (uint64_t r = 0; r < t.rows; ++r) {
        const uint32_t *row = t.data + 3 * r;
        const uint32_t top = std::max({row[0], row[1], row[2]});
        if (top >= n_positions)
            fail(p.at(r), "index " + (r == t.huge_row ? t.huge : std::to_string(top)) + " out of range (" +
                              std::to_string(n_positions) + " positions)");
    }
}

// ---- meshes

Mesh Reader::read_mesh(od::value v, const Path &p, bool placed) {
    od::json_type type = type_of(v);
    if (type != od::json_type::object) fail(p, std::string("expected an object, got ") + kind_name(type));
    Mesh m;
    Indices triangles;
    uint64_t n_normals = 0;
    Small file(&scratch_);
    std::string_view other;  // a field beside "file"
    uint32_t seen = 0;
    for (auto f : take(v.get_object())) {
        od::field field = take(std::move(f));
        std::string_view key = take(field.unescaped_key());
        const uint32_t bit = key == "positions" ? 1 : key == "triangles" ? 2 : key == "normals" ? 4 : key == "file" ? 8 : 0;
        if (!bit) unknown(p, key, kMeshFields);
        if (seen & bit) fail(p, "duplicate key " + in_quotes(key));
        seen |= bit;
        if (bit != 8 && other.empty()) other = key;
        od::value x = field.value();
        const Path at = p.field(key);
        if (bit == 1) {
            m.positions = read_vectors(x, at, m.n_positions);
        } else if (bit == 2) {
            triangles = read_indices(x, at, remaining(placed));
        } else if (bit == 4) {
            if (type_of(x) != od::json_type::null) m.normals = read_vectors(x, at, n_normals);  // null: none
        } else {
            file = capture(x, at, 1, &scratch_);
        }
    }
    if (file.given()) {
        if (!other.empty()) fail(p.field(other), "unknown field (known: file)");
        return mesh_file(file, p.field("file"));
    }
    for (const char *key : {"positions", "triangles"})
        if (!(seen & (key[0] == 'p' ? 1 : 2))) fail(p.field(key), "required");
    if (m.n_positions >= (uint64_t(1) << 31)) fail(p.field("positions"), "more than 2^31 positions");
    if (m.normals && n_normals != m.n_positions)
        fail(p.field("normals"), std::to_string(n_normals) + " normals for " + std::to_string(m.n_positions) + " positions");
    check_indices(triangles, m.n_positions, p.field("triangles"));
    m.triangles = triangles.data;
    m.n_triangles = triangles.rows;
    if (placed) count_triangles(m.n_triangles, p.field("triangles"));
    doc_.stats.meshes_read++;
    return m;
}

Mesh Reader::mesh_file(const Small &name, const Path &p) {
    std::string names;
    for (const char *t : kMeshFileTypes) names += std::string(names.empty() ? "." : ", .") + t;
    const size_t dot = name.kind == Small::kString ? name.text.rfind('.') : std::string_view::npos;
    if (dot == std::string_view::npos) fail(p, "expected a file name ending in " + names);
    std::string ext(name.text.substr(dot + 1));
    for (char &c : ext) c = char(std::tolower(uint8_t(c)));
    bool known = false;
    for (const char *t : kMeshFileTypes) known |= ext == t;
    if (!known) fail(p, in_quotes(name.text) + " is not one of " + names);
    std::string key(name.text);
    auto found = files_.find(key);
    if (found != files_.end()) return found->second;
    if (!in_.read_file) fail(p, "no mesh file " + in_quotes(name.text) + " was given (this reader takes no files)");
    zr_mesh_file file{};
    zr_error err{};
    const uint64_t cap = in_.limits.max_triangles;
    const int32_t status = in_.read_file(in_.user, key.c_str(), cap ? cap - std::min(cap, triangles_) : UINT64_MAX, &file, &err);
    err.message[sizeof err.message - 1] = 0;
    if (status == ZR_TOO_LARGE) too_large(p, err.message);
    if (status == ZR_CANCELLED) throw Cancelled();
    if (status != ZR_OK) fail(p, err.message);
    if (file.vector_dtype < ZR_FLOAT32 || file.vector_dtype > ZR_INT64) fail(p, "the file reader gave positions of an unknown type");
    if (file.index_dtype < ZR_UINT32 || file.index_dtype > ZR_INT64) fail(p, "the file reader gave triangles of an unknown type");
    if (file.n_triangles == 0) fail(p, "cannot read " + in_quotes(name.text) + " as " + ext + ": it holds no triangles");
    Mesh m;
    m.n_positions = file.n_positions;
    if (m.n_positions >= (uint64_t(1) << 31)) fail(p, "more than 2^31 positions");
    m.positions = vectors_from(file.positions, file.vector_dtype, file.n_positions, p.field("positions"));
    if (file.normals) m.normals = vectors_from(file.normals, file.vector_dtype, file.n_positions, p.field("normals"));
    Indices t = indices_from(file.triangles, file.index_dtype, file.n_triangles, p.field("triangles"));
    check_indices(t, m.n_positions, p.field("triangles"));
    m.triangles = t.data;
    m.n_triangles = t.rows;
    doc_.stats.files_read++;
    doc_.stats.meshes_read++;
    return files_[key] = m;
}

void Reader::read_meshes(od::value v, const Path &p) {
    od::json_type type = type_of(v);
    if (type != od::json_type::object) fail(p, std::string("expected an object, got ") + kind_name(type));
    for (auto f : take(v.get_object())) {
        od::field field = take(std::move(f));
        std::string_view key = take(field.unescaped_key());
        std::string name(key);
        if (named_.count(name)) fail(p, "duplicate key " + in_quotes(key));
        scratch_.release();  // as for an object: no small value of the last mesh is alive
        named_[name] = read_mesh(field.value(), p.field(key), false);
        check_cancel();
    }
}

// ---- objects

void Reader::count_triangles(uint64_t n, const Path &p) {
    if (n > remaining(true)) refuse_triangles(p);
    triangles_ += n;
}

// What `primitive` builds: the mesh, and for a sphere its radius (its mesh is the unit
// sphere, shared by every radius).
Mesh Reader::primitive(const Small &s, const Path &p, double &radius) {
    if (s.kind != Small::kObject) fail(p, "expected an object, got " + s.kind_name());
    const int kind = choice(s.get("type"), p.field("type"), kPrimitiveTypes);
    double params[3] = {0, 0, 0};
    uint64_t triangles = 0;
    auto positive = [&](const char *name, double fallback) {
        const Small &x = s.get(name);
        return x.given() ? number(x, p.field(name), kPositive) : fallback;
    };
    switch (kind) {
        case ZR_CUBE:
        case ZR_PLANE: {
            static const char *const fields[] = {"type", "size"};
            only(s, p, fields);
            params[0] = positive("size", 2.0);
            triangles = kind == ZR_CUBE ? 12 : 2;
            break;
        }
        case ZR_PYRAMID: {
            static const char *const fields[] = {"type", "base", "height"};
            only(s, p, fields);
            params[0] = positive("base", 2.0);
            params[1] = positive("height", 2.0);
            triangles = 6;
            break;
        }
        default: {
            static const char *const fields[] = {"type", "radius", "segments", "rings"};
            only(s, p, fields);
            params[0] = positive("radius", 1.0);
            const Small &segments = s.get("segments"), &rings = s.get("rings");
            params[1] = segments.given() ? double(integer(segments, p.field("segments"), 3, 4096)) : 32;
            params[2] = rings.given() ? double(integer(rings, p.field("rings"), 2, 4096)) : 16;
            triangles = 2 * uint64_t(params[1]) * (uint64_t(params[2]) - 1);
        }
    }
    count_triangles(triangles, p);
    radius = 0;
    if (kind == ZR_SPHERE) radius = params[0], params[0] = 1.0;
    for (const Primitive &built : primitives_)
        if (built.kind == kind && std::memcmp(built.params, params, sizeof params) == 0) return built.mesh;
    zr_error err{};
    Mesh m;
    if (zr_primitive_mesh(kind, params, nullptr, nullptr, nullptr, &m.n_positions, &m.n_triangles, &err))
        throw Invalid(err.message);
    double *positions = own(3 * m.n_positions, doc_.vectors), *normals = own(3 * m.n_positions, doc_.vectors);
    uint32_t *indices = own(3 * m.n_triangles, doc_.indices);
    if (zr_primitive_mesh(kind, params, positions, normals, indices, &m.n_positions, &m.n_triangles, &err))
        throw Invalid(err.message);
    m.positions = positions, m.normals = normals, m.triangles = indices;
    Primitive built{kind, {params[0], params[1], params[2]}, m};
    primitives_.push_back(built);
    return m;
}

double det3(const double m[16]) {
    return m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) + m[2] * (m[4] * m[9] - m[5] * m[8]);
}

void mul3(const double a[3][3], const double b[3][3], double out[3][3]) {
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) out[i][j] = 0.0 + a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
}

// T * Rz * Ry * Rx * S, rotations by the right-hand rule, as 4 rows.
void compose_trs(const double t[3], const double degrees[3], const double s[3], double m[16]) {
    double r[3][3] = {{s[0], 0, 0}, {0, s[1], 0}, {0, 0, s[2]}};
    if (degrees[0] != 0 || degrees[1] != 0 || degrees[2] != 0) {
        const double to_radians = 3.141592653589793 / 180.0;
        const double x = degrees[0] * to_radians, y = degrees[1] * to_radians, z = degrees[2] * to_radians;
        const double cx = std::cos(x), sx = std::sin(x), cy = std::cos(y), sy = std::sin(y), cz = std::cos(z), sz = std::sin(z);
        const double rx[3][3] = {{1, 0, 0}, {0, cx, -sx}, {0, sx, cx}};
        const double ry[3][3] = {{cy, 0, sy}, {0, 1, 0}, {-sy, 0, cy}};
        const double rz[3][3] = {{cz, -sz, 0}, {sz, cz, 0}, {0, 0, 1}};
        const double scale[3][3] = {{s[0], 0, 0}, {0, s[1], 0}, {0, 0, s[2]}};
        double zy[3][3], zyx[3][3];
        mul3(rz, ry, zy);
        mul3(zy, rx, zyx);
        mul3(zyx, scale, r);
    }
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) m[4 * i + j] = r[i][j];
        m[4 * i + 3] = t[i];
    }
    m[12] = m[13] = m[14] = 0, m[15] = 1;
}

void Reader::matrix(const Small &s, const Path &p, double m[16]) {
    if (s.kind != Small::kList || s.count != 4) fail(p, "expected 4 rows of 4 numbers");
    for (uint64_t r = 0; r < 4; ++r) {
        const Small &row = s.items[r];
        if (row.kind != Small::kList || row.count != 4) fail(p.at(r), "expected 4 numbers");
        for (uint64_t c = 0; c < 4; ++c) m[4 * r + c] = number(row.items[c], p.at(r).at(c));
    }
    if (m[12] != 0 || m[13] != 0 || m[14] != 0 || m[15] != 1) fail(p.at(3), "an affine matrix has the last row [0, 0, 0, 1]");
    const double det = det3(m);
    if (!(det != 0) || !std::isfinite(det)) fail(p, "singular matrix (normals need its inverse)");
}

void Reader::transform(const Small &s, const Path &p, double m[16]) {
    static const double identity[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    if (!s.given()) return (void)std::memcpy(m, identity, sizeof identity);
    if (s.kind == Small::kList) return matrix(s, p, m);
    if (s.kind != Small::kObject) fail(p, "expected an object, got " + s.kind_name());
    only(s, p, kTransformFields);
    if (s.get("matrix").given()) {
        if (s.fields.size() > 1) fail(p, "matrix cannot be combined with translate, rotate_deg or scale");
        return matrix(s.get("matrix"), p.field("matrix"), m);
    }
    double t[3] = {0, 0, 0}, degrees[3] = {0, 0, 0}, scale[3] = {1, 1, 1};
    if (s.get("translate").given()) vec3(s.get("translate"), p.field("translate"), t);
    if (s.get("rotate_deg").given()) vec3(s.get("rotate_deg"), p.field("rotate_deg"), degrees);
    const Small &sc = s.get("scale");
    if (sc.given()) {
        if (sc.kind == Small::kList) vec3(sc, p.field("scale"), scale);
        else scale[0] = scale[1] = scale[2] = number(sc, p.field("scale"));
        if (scale[0] == 0 || scale[1] == 0 || scale[2] == 0) fail(p.field("scale"), "must not be zero");
    }
    compose_trs(t, degrees, scale, m);
}

void Reader::material(const Small &s, const Path &p, zr_material &m) {
    m = zr_material{{1, 1, 1}, 0.1, 0.7, 0.2, 32};
    if (!s.given()) return;
    if (s.kind != Small::kObject) fail(p, "expected an object, got " + s.kind_name());
    only(s, p, kMaterialFields);
    if (s.get("color").given()) rgb(s.get("color"), p.field("color"), m.color, false);
    double *coefficients[] = {&m.ka, &m.kd, &m.ks, &m.ns};
    const char *names[] = {"ka", "kd", "ks", "ns"};
    for (int i = 0; i < 4; ++i)
        if (s.get(names[i]).given()) *coefficients[i] = number(s.get(names[i]), p.field(names[i]), kNonNegative);
}

void Reader::read_object(od::value v, const Path &p) {
    od::json_type type = type_of(v);
    if (type != od::json_type::object) fail(p, std::string("expected an object, got ") + kind_name(type));
    scratch_.release();
    Mesh mesh;
    std::string name;
    bool has_mesh = false, named = false;
    Small primitive_part(&scratch_), transform_part(&scratch_), material_part(&scratch_);
    for (auto f : take(v.get_object())) {
        od::field field = take(std::move(f));
        std::string_view key = take(field.unescaped_key());
        od::value x = field.value();
        const Path at = p.field(key);
        Small *part = key == "primitive" ? &primitive_part : key == "transform" ? &transform_part
                    : key == "material" ? &material_part : nullptr;
        if (key == "mesh") {
            if (has_mesh) fail(p, "duplicate key 'mesh'");
            has_mesh = true;
            if (type_of(x) == od::json_type::string) {
                named = true;
                name = std::string(take(x.get_string()));
            } else {
                mesh = read_mesh(x, at, true);
            }
        } else if (part) {
            if (part->given()) fail(p, "duplicate key " + in_quotes(key));
            *part = capture(x, at, 0, &scratch_);
        } else {
            unknown(p, key, kObjectFields);
        }
    }
    if (has_mesh == primitive_part.given()) fail(p, "needs exactly one of mesh or primitive");
    zr_object o{};
    double radius = 0;
    if (primitive_part.given()) {
        mesh = primitive(primitive_part, p.field("primitive"), radius);
        o.convex = 1;
    }
    transform(transform_part, p.field("transform"), o.matrix);
    if (radius != 0) {  // a sphere: its radius in the matrix, or, where that matrix would not invert, its positions
        double folded[16];
        std::memcpy(folded, o.matrix, sizeof folded);
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) folded[4 * i + j] *= radius;
        const double det = std::fabs(det3(folded));
        if (det > 1e-290 && det < 1e290) {
            std::memcpy(o.matrix, folded, sizeof folded);
        } else {
            double *scaled = own(3 * mesh.n_positions, doc_.vectors);
            for (uint64_t i = 0; i < 3 * mesh.n_positions; ++i) scaled[i] = radius * mesh.normals[i];
            mesh.positions = scaled;
        }
    }
    const double det = det3(o.matrix);  // a scale of 1e-150 makes a matrix whose determinant underflows
    if (!(det != 0) || !std::isfinite(det))
        fail(p.field("transform"), "the model matrix is singular in doubles (determinant " + g(det) + "); normals need its inverse");
    material(material_part, p.field("material"), o.material);
    o.positions = mesh.positions, o.normals = mesh.normals, o.triangles = mesh.triangles;
    o.n_positions = mesh.n_positions, o.n_triangles = mesh.n_triangles;
    if (named) placements_.push_back({doc_.objects.size(), name});
    doc_.objects.push_back(o);
}

void Reader::place_named_meshes() {
    for (const Placement &placed : placements_) {
        const Path root, objects = root.field("objects"), object = objects.at(placed.object), at = object.field("mesh");
        auto found = named_.find(placed.name);
        if (found == named_.end()) fail(at, "no mesh named " + in_quotes(placed.name) + " in meshes");
        const Mesh &m = found->second;
        count_triangles(m.n_triangles, at);
        zr_object &o = doc_.objects[placed.object];
        o.positions = m.positions, o.normals = m.normals, o.triangles = m.triangles;
        o.n_positions = m.n_positions, o.n_triangles = m.n_triangles;
    }
}

// ---- lights, camera, render options

void Reader::read_light(const Small &s, const Path &p) {
    if (s.kind != Small::kObject) fail(p, "expected an object, got " + s.kind_name());
    zr_light l{};
    l.type = choice(s.get("type"), p.field("type"), kLightTypes);
    l.samples[0] = l.samples[1] = 4;
    auto required = [&](std::initializer_list<const char *> keys) {
        for (const char *key : keys)
            if (!s.get(key).given()) fail(p.field(key), std::string("required for a ") + kLightTypes[l.type] + " light");
    };
    if (l.type == ZR_POINT) only(s, p, kPointFields), required({"position"});
    else if (l.type == ZR_DIRECTIONAL) only(s, p, kDirectionalFields), required({"direction"});
    else only(s, p, kAreaFields), required({"position", "u"});
    const Small &intensity = s.get("intensity");
    if (intensity.given()) rgb(intensity, p.field("intensity"), l.intensity, true);
    else l.intensity[0] = l.intensity[1] = l.intensity[2] = 1;
    if (l.type == ZR_POINT) {
        vec3(s.get("position"), p.field("position"), l.position);
    } else if (l.type == ZR_DIRECTIONAL) {
        vec3(s.get("direction"), p.field("direction"), l.direction);
        if (l.direction[0] == 0 && l.direction[1] == 0 && l.direction[2] == 0)
            fail(p.field("direction"), "must not be [0, 0, 0]");
    } else {
        const Small &samples = s.get("samples");
        if (samples.given()) {
            if (samples.kind != Small::kList || samples.count != 2) fail(p.field("samples"), "expected [nu, nv]");
            l.samples[0] = int32_t(integer(samples.items[0], p.field("samples").at(0), 1, 1024));
            l.samples[1] = int32_t(integer(samples.items[1], p.field("samples").at(1), 1, 1024));
        }
        vec3(s.get("position"), p.field("position"), l.position);
        vec3(s.get("u"), p.field("u"), l.u);
        if (s.get("v").given()) vec3(s.get("v"), p.field("v"), l.v);
    }
    doc_.lights.push_back(l);
}

void Reader::read_camera(const Small &s) {
    const Path root, p = root.field("camera");
    zr_camera &c = doc_.scene.camera;
    if (!s.given()) return;
    if (s.kind != Small::kObject) fail(p, "expected an object, got " + s.kind_name());
    only(s, p, kCameraFields);
    if (s.get("projection").given()) c.projection = choice(s.get("projection"), p.field("projection"), kProjections);
    if (s.get("eye").given()) vec3(s.get("eye"), p.field("eye"), c.eye);
    if (s.get("target").given()) vec3(s.get("target"), p.field("target"), c.target);
    if (s.get("up").given()) vec3(s.get("up"), p.field("up"), c.up);
    const Bounds fov{false, true, true, 0, 0, 180};
    if (s.get("fov_y_deg").given()) c.fov_y_deg = number(s.get("fov_y_deg"), p.field("fov_y_deg"), fov);
    if (s.get("ortho_height").given()) c.ortho_height = number(s.get("ortho_height"), p.field("ortho_height"), kPositive);
    if (s.get("near").given()) c.near_plane = number(s.get("near"), p.field("near"), kPositive);
    if (s.get("far").given()) c.far_plane = number(s.get("far"), p.field("far"), kPositive);
}

void check_view(const zr_camera &c) {
    const Path root, p = root.field("camera");
    if (!(c.far_plane > c.near_plane))
        fail(p.field("far"), "must be > near (" + g(c.near_plane) + "), got " + g(c.far_plane));
    const double f[3] = {c.target[0] - c.eye[0], c.target[1] - c.eye[1], c.target[2] - c.eye[2]};
    if (f[0] == 0 && f[1] == 0 && f[2] == 0) fail(p.field("target"), "equals eye; the view direction is undefined");
    const double x = c.up[1] * f[2] - c.up[2] * f[1], y = c.up[2] * f[0] - c.up[0] * f[2], z = c.up[0] * f[1] - c.up[1] * f[0];
    if (x == 0 && y == 0 && z == 0) fail(p.field("up"), "parallel to the view direction (or zero)");
}

void Reader::read_render(const Small &s) {
    const Path root, p = root.field("render");
    zr_scene &sc = doc_.scene;
    sc.samples = 1;
    if (!s.given()) return;
    if (s.kind != Small::kObject) fail(p, "expected an object, got " + s.kind_name());
    only(s, p, kRenderFields);
    const Small &samples = s.get("samples");
    if (samples.given()) {
        const bool ok = samples.kind == Small::kNumber && samples.number.exact &&
                        (samples.number.whole == 1 || samples.number.whole == 4 || samples.number.whole == 16);
        if (!ok) fail(p.field("samples"), "expected 1, 4 or 16, got " + samples.shown());
        sc.samples = int32_t(samples.number.whole);
    }
    if (s.get("cull").given()) sc.cull = choice(s.get("cull"), p.field("cull"), kCulls);
    if (s.get("shading").given()) sc.shading = choice(s.get("shading"), p.field("shading"), kShadings);
    if (s.get("specular").given()) sc.specular = choice(s.get("specular"), p.field("specular"), kSpeculars);
    if (s.get("encoding").given()) sc.encoding = choice(s.get("encoding"), p.field("encoding"), kEncodings);
    if (s.get("depth").given()) sc.depth_mode = choice(s.get("depth"), p.field("depth"), kDepths);
}

// What the scene declares it will cost, against the caller's limits, before any of it is spent.
void Reader::check_limits() {
    const zr_limits &l = in_.limits;
    const zr_scene &s = doc_.scene;
    const uint64_t w = uint64_t(s.width), h = uint64_t(s.height), n = uint64_t(s.samples);
    const Path root;
    if (l.max_side && (w > l.max_side || h > l.max_side))
        too_large(root.field(w > l.max_side ? "width" : "height"),
                  std::to_string(std::max(w, h)) + " exceeds the limit of " + std::to_string(l.max_side) + " pixels");
    if (l.max_samples && w * h * n > l.max_samples)
        too_large(root.field("width"), std::to_string(w) + " x " + std::to_string(h) + " pixels x " + std::to_string(n) +
                                           " samples exceeds the limit of " + std::to_string(l.max_samples) + " samples");
    uint64_t points = 0;
    for (const zr_light &light : doc_.lights) points += uint64_t(light.samples[0]) * uint64_t(light.samples[1]) * (light.type == ZR_AREA) + (light.type != ZR_AREA);
    if (l.max_light_points && points > l.max_light_points)
        too_large(root.field("lights"), "the lights expand to " + std::to_string(points) + " point lights, over the limit of " +
                                            std::to_string(l.max_light_points));
    if (l.max_lit_samples && points * w * h * n > l.max_lit_samples)
        too_large(root.field("lights"), std::to_string(points) + " point lights x " + std::to_string(w * h * n) +
                                            " samples exceeds the limit of " + std::to_string(l.max_lit_samples) + " lit samples");
}

// The workspace's reader memory for one read, given back as the read ends however it ends;
// a fresh one without a workspace, or past what the workspace keeps.
class ReaderLease {
  public:
    explicit ReaderLease(zr_workspace *ws) : ws_(ws) {
        if (ws_ && ws_->busy.exchange(true)) {
            ws_ = nullptr;
            throw Invalid("workspace: in use by another call");
        }
        if (ws_ && ws_->reader) memory_ = std::move(ws_->reader);
        else memory_.reset(new ReaderMemory);
    }
    ~ReaderLease() {
        if (!ws_) return;
        // the parser holds about 5 bytes (indexes, strings) per byte of the text it was sized for
        if (memory_->capacity + memory_->parser.capacity() * 5 <= ws_->max_bytes) ws_->reader = std::move(memory_);
        ws_->busy = false;
    }
    ReaderLease(const ReaderLease &) = delete;
    ReaderLease &operator=(const ReaderLease &) = delete;
    ReaderMemory &operator*() { return *memory_; }

  private:
    zr_workspace *ws_;
    std::unique_ptr<ReaderMemory, FreeReaderMemory> memory_;
};

void Reader::read() {
    ReaderLease lease(in_.workspace);
    ReaderMemory &memory = *lease;
    // simdjson reads a few bytes past the text: a text without that room is read from a copy.
    if (in_.capacity >= in_.length + simdjson::SIMDJSON_PADDING) {
        text_ = simdjson::padded_string_view(in_.text, in_.length, in_.capacity);
    } else {
        const size_t need = size_t(in_.length) + simdjson::SIMDJSON_PADDING;
        if (memory.capacity < need) memory.text.reset(new char[need]), memory.capacity = need;
        std::memcpy(memory.text.get(), in_.text, in_.length);
        std::memset(memory.text.get() + in_.length, 0, simdjson::SIMDJSON_PADDING);
        text_ = simdjson::padded_string_view(memory.text.get(), in_.length, memory.capacity);
    }
    base_ = text_.data();
    {
        error_code e = memory.parser.iterate(text_).get(json_);
        if (e) base_ = nullptr, syntax(e);
    }
    zr_scene &s = doc_.scene;
    s.width = s.height = 512;
    s.camera = zr_camera{ZR_PERSPECTIVE, {0, 0, 5}, {0, 0, 0}, {0, 1, 0}, 45, 2, 0.1, 100};
    s.samples = 1;
    const Path root;
    od::json_type type = take(json_.type());
    if (type != od::json_type::object) fail(root, std::string("expected an object, got ") + kind_name(type));
    Small render;
    uint32_t seen = 0;
    for (auto f : take(json_.get_object())) {
        od::field field = take(std::move(f));
        std::string_view key = take(field.unescaped_key());
        uint32_t bit = 0;
        for (size_t i = 0; i < sizeof kSceneFields / sizeof *kSceneFields; ++i)
            if (key == kSceneFields[i]) bit = 1u << i;
        if (!bit) unknown(root, key, kSceneFields);
        if (seen & bit) fail(root, "duplicate key " + in_quotes(key));
        seen |= bit;
        const Path at = root.field(key);
        od::value x = field.value();
        if (key == "lights" || key == "objects") {
            type = type_of(x);
            if (type != od::json_type::array) fail(at, std::string("expected a list, got ") + kind_name(type));
            uint64_t i = 0;
            for (auto item : take(x.get_array())) {
                od::value element = take(std::move(item));
                if (key == "lights") {
                    read_light(capture(element, at.at(i), 0, top()), at.at(i));
                } else {
                    if (i % 1024 == 0) check_cancel();
                    read_object(element, at.at(i));
                }
                ++i;
            }
        } else if (key == "meshes") {
            read_meshes(x, at);
        } else {
            Small value = capture(x, at, 0, top());
            if (key == "width") s.width = int32_t(integer(value, at, 1, ZR_MAX_IMAGE_SIDE));
            else if (key == "height") s.height = int32_t(integer(value, at, 1, ZR_MAX_IMAGE_SIDE));
            else if (key == "background") rgb(value, at, s.background, false, 1);
            else if (key == "ambient") rgb(value, at, s.ambient, true);
            else if (key == "camera") read_camera(value);
            else render = std::move(value);
        }
    }
    const char *rest = nullptr;
    if (!json_.current_location().get(rest)) syntax(simdjson::TRAILING_CONTENT);  // no error: not at the end
    read_render(render);
    check_view(s.camera);
    if (doc_.objects.size() >= (uint64_t(1) << 30)) fail(root.field("objects"), "more than 2^30 objects");
    place_named_meshes();
    check_limits();
    s.lights = doc_.lights.data();
    s.n_lights = doc_.lights.size();
    s.objects = doc_.objects.data();
    s.n_objects = doc_.objects.size();
}

}  // namespace

}  // namespace zr

extern "C" int32_t zr_read(const zr_read_input *input, zr_document **out, zr_error *err) {
    return zr::guarded(err, [&] {
        if (!input || !out) throw zr::Invalid("input, out: NULL");
        *out = nullptr;
        if (!input->text && input->length) throw zr::Invalid("text: NULL");
        if (input->n_buffers && !input->buffers) throw zr::Invalid("buffers: NULL");
        std::unique_ptr<zr_document> doc(new zr_document);
        zr::Reader(*input, *doc).read();
        *out = doc.release();
    });
}

extern "C" const zr_scene *zr_document_scene(const zr_document *doc) { return doc ? &doc->scene : nullptr; }

extern "C" const zr_read_stats *zr_document_stats(const zr_document *doc) { return doc ? &doc->stats : nullptr; }

extern "C" void zr_document_free(zr_document *doc) { delete doc; }
