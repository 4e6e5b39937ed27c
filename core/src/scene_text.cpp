// Reading scenes: the arrays of rows of three numbers in a scene's JSON text, parsed
// in one pass, so that the binding's JSON parser sees only the rest (zr_json_find_rows);
// and the base64 strings of the scene format's binary arrays, found (zr_json_find_base64)
// and decoded (zr_base64_decode).
#include "status.hpp"

#include <array>
#include <charconv>
#include <cstring>

namespace zr {

namespace {

bool is_space(char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r'; }
bool is_digit(char c) { return c >= '0' && c <= '9'; }

// One array's rows into the value slots; false (nothing kept) when it is not exactly
// [[n, n, n], ...] of numbers that Python's json gives as int64 or double.
class RowsParser {
  public:
    RowsParser(const char *text, const char *end, uint64_t *slot, uint64_t capacity)
        : p_(text), end_(end), slot_(slot), capacity_(capacity) {}

    bool parse(uint64_t &rows, bool &integers) {
        if (!take('[')) return false;
        rows = 0;
        do {
            if (!take('[')) return false;
            for (int k = 0; k < 3; ++k)
                if ((k > 0 && !take(',')) || !number()) return false;
            if (!take(']')) return false;
            rows++;
        } while (take(','));
        integers = integers_;
        return take(']');
    }
    const char *position() const { return p_; }

  private:
    bool take(char c) {
        while (p_ < end_ && is_space(*p_)) ++p_;
        if (p_ == end_ || *p_ != c) return false;
        ++p_;
        return true;
    }

    // -?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?
    bool number() {
        while (p_ < end_ && is_space(*p_)) ++p_;
        const char *start = p_, *q = p_;
        if (q < end_ && *q == '-') ++q;
        if (q == end_ || !is_digit(*q)) return false;
        if (*q == '0') ++q;
        else while (q < end_ && is_digit(*q)) ++q;
        bool integer = true;
        if (q < end_ && *q == '.') {
            integer = false;
            if (++q == end_ || !is_digit(*q)) return false;
            while (q < end_ && is_digit(*q)) ++q;
        }
        if (q < end_ && (*q == 'e' || *q == 'E')) {
            integer = false;
            if (++q < end_ && (*q == '+' || *q == '-')) ++q;
            if (q == end_ || !is_digit(*q)) return false;
            while (q < end_ && is_digit(*q)) ++q;
        }
        if (count_ == capacity_) return false;
        p_ = q;
        if (integer) {
            int64_t i;
            auto r = std::from_chars(start, q, i);
            if (r.ec == std::errc() && r.ptr == q) {
                if (integers_) return store(i);
                return store(double(i));  // as numpy makes a mixed list: float(int), "-0" is +0.0
            }
            uint64_t u;  // numpy takes an int beyond int64 into a float array if it fits uint64
            auto ru = std::from_chars(start, q, u);
            if (integers_ || ru.ec != std::errc() || ru.ptr != q) return false;  // else Python's own
            return store(double(u));
        }
        if (integers_) to_doubles();
        double v;
        auto r = std::from_chars(start, q, v);
        if (r.ec != std::errc() || r.ptr != q) return false;  // overflow or underflow: Python's float
        return store(v);
    }

    template <class T>
    bool store(T v) {
        std::memcpy(&slot_[count_++], &v, sizeof v);
        return true;
    }

    // A non-integer after integers: the array is float64, as numpy makes a mixed list.
    void to_doubles() {
        integers_ = false;
        for (uint64_t i = 0; i < count_; ++i) {
            int64_t v;
            std::memcpy(&v, &slot_[i], sizeof v);
            double d = double(v);  // round to nearest even, as Python's float(int)
            std::memcpy(&slot_[i], &d, sizeof d);
        }
    }

    const char *p_, *end_;
    uint64_t *slot_, capacity_, count_ = 0;
    bool integers_ = true;
};

// The quote that closes the string opened at `open`, or nullptr when none does. memchr
// finds each candidate quote (base64 strings run to megabytes); a quote after an odd
// number of backslashes is escaped.
const char *closing_quote(const char *open, const char *end) {
    for (const char *p = open + 1; p < end;) {
        const char *quote = static_cast<const char *>(std::memchr(p, '"', size_t(end - p)));
        if (!quote) return nullptr;
        const char *b = quote;
        while (b > p && b[-1] == '\\') --b;
        if ((quote - b) % 2 == 0) return quote;
        p = quote + 1;
    }
    return nullptr;
}

// Past the string that starts at p (its opening quote); end when it is unterminated.
const char *skip_string(const char *p, const char *end) {
    const char *quote = closing_quote(p, end);
    return quote ? quote + 1 : end;
}

const char *skip_space(const char *p, const char *end) {
    while (p < end && is_space(*p)) ++p;
    return p;
}

}  // namespace

}  // namespace zr

extern "C" int32_t zr_json_find_base64(const char *text, uint64_t length, uint64_t min_length,
                                       zr_json_span *spans, uint64_t max_spans, uint64_t *n_spans, zr_error *err) {
    return zr::guarded(err, [&] {
        if (!n_spans || (length && !text) || (max_spans && !spans)) throw zr::Invalid("text, spans, n_spans: NULL");
        *n_spans = 0;
        const char *p = text, *end = text + length;
        while (*n_spans < max_spans) {
            const char *open = static_cast<const char *>(std::memchr(p, '"', size_t(end - p)));
            if (!open) return;
            const char *close = zr::closing_quote(open, end);
            if (!close) return;  // unterminated: json reports it
            p = close + 1;
            if (close - open != 7 || std::memcmp(open + 1, "base64", 6) != 0) continue;
            const char *colon = zr::skip_space(close + 1, end);
            if (colon == end || *colon != ':') continue;  // a string "base64", not a key
            const char *value = zr::skip_space(colon + 1, end);
            if (value == end || *value != '"') continue;  // its value is no string
            const char *value_close = zr::closing_quote(value, end);
            if (!value_close) return;
            p = value_close + 1;
            const uint64_t inside = uint64_t(value_close - value - 1);
            if (inside >= min_length && !std::memchr(value + 1, '\\', inside))
                spans[(*n_spans)++] = {uint64_t(value - text), uint64_t(p - text)};
        }
    });
}

extern "C" int32_t zr_json_find_rows(const char *text, uint64_t length, uint64_t min_rows,
                                     zr_json_rows *arrays, uint64_t max_arrays, uint64_t *n_arrays,
                                     void *values, uint64_t max_values, zr_error *err) {
    return zr::guarded(err, [&] {
        if (!n_arrays || (length && !text) || (max_arrays && !arrays) || (max_values && !values))
            throw zr::Invalid("text, arrays, n_arrays, values: NULL");
        *n_arrays = 0;
        uint64_t *slots = static_cast<uint64_t *>(values), used = 0;
        const char *p = text, *end = text + length;
        while (p < end && *n_arrays < max_arrays) {
            if (*p == '"') {
                p = zr::skip_string(p, end);
                continue;
            }
            if (*p != '[') {
                ++p;
                continue;
            }
            const char *q = p + 1;  // only [[ opens a candidate: an array of arrays
            while (q < end && zr::is_space(*q)) ++q;
            if (q == end || *q != '[') {
                ++p;
                continue;
            }
            zr::RowsParser rows(p, end, slots + used, max_values - used);
            uint64_t n = 0;
            bool integers = false;
            if (rows.parse(n, integers) && n >= min_rows) {
                arrays[*n_arrays] = {uint64_t(p - text), uint64_t(rows.position() - text), n, used, integers ? 1 : 0};
                ++*n_arrays;
                used += 3 * n;
                p = rows.position();
            } else {
                p = q;  // not one: look inside it (a list of such arrays, say)
            }
        }
    });
}

namespace zr {

namespace {

// The 6-bit value of each byte as a base64 character; 64 for any other byte.
constexpr std::array<uint8_t, 256> base64_values() {
    const char *alphabet = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    std::array<uint8_t, 256> value{};
    for (int c = 0; c < 256; ++c) value[size_t(c)] = 64;
    for (int i = 0; i < 64; ++i) value[uint8_t(alphabet[i])] = uint8_t(i);
    return value;
}
constexpr std::array<uint8_t, 256> kBase64 = base64_values();

}  // namespace

}  // namespace zr

extern "C" int32_t zr_base64_decode(const char *text, uint64_t length, uint8_t *out, uint64_t capacity,
                                    uint64_t *written, zr_error *err) {
    return zr::guarded(err, [&] {
        if (!written || (length && (!text || !out))) throw zr::Invalid("text, out, written: NULL");
        *written = 0;
        if (length % 4) throw zr::Invalid("base64: length not a multiple of 4");
        const unsigned char *p = reinterpret_cast<const unsigned char *>(text);
        uint64_t padding = length == 0 ? 0 : (p[length - 1] == '=') + (length > 1 && p[length - 1] == '=' && p[length - 2] == '=');
        uint64_t bytes = length / 4 * 3 - padding;
        if (bytes > capacity) throw zr::Invalid("base64: out too small");
        // Every group before the last has no padding: no branch per byte there.
        const uint64_t body = length == 0 ? 0 : length - 4;
        uint32_t outside = 0;
        uint64_t o = 0;
        for (uint64_t i = 0; i < body; i += 4, o += 3) {
            const uint32_t a = zr::kBase64[p[i]], b = zr::kBase64[p[i + 1]], c = zr::kBase64[p[i + 2]],
                           d = zr::kBase64[p[i + 3]];
            outside |= a | b | c | d;  // 64: a byte outside the alphabet
            const uint32_t group = a << 18 | b << 12 | c << 6 | d;
            out[o] = uint8_t(group >> 16), out[o + 1] = uint8_t(group >> 8), out[o + 2] = uint8_t(group);
        }
        if (outside & 64) throw zr::Invalid("base64: not base64");
        if (length) {  // the last group, where '=' may pad
            const uint64_t i = body;
            uint32_t v[4];
            for (int k = 0; k < 4; ++k) {
                v[k] = zr::kBase64[p[i + k]];
                if (v[k] == 64 && !(p[i + k] == '=' && k >= 4 - int(padding))) throw zr::Invalid("base64: not base64");
                if (v[k] == 64) v[k] = 0;
            }
            uint32_t group = v[0] << 18 | v[1] << 12 | v[2] << 6 | v[3];
            out[o++] = uint8_t(group >> 16);
            if (o < bytes) out[o++] = uint8_t(group >> 8);
            if (o < bytes) out[o++] = uint8_t(group);
        }
        *written = o;
    });
}
