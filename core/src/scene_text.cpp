// Reading scenes: the arrays of rows of three numbers in a scene's JSON text, parsed by
// one worker per part of the text, so that the binding's JSON parser sees only the rest
// (zr_json_find_rows);
// and the base64 strings of the scene format's binary arrays, found (zr_json_find_base64),
// matched with their repeats (zr_json_first_alike) and decoded (zr_base64_decode_spans,
// zr_base64_decode).
#include "parallel.hpp"
#include "status.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cstring>
#include <string>
#include <string_view>
#include <unordered_map>
#include <utility>
#include <vector>
#if defined(__x86_64__)
#include <immintrin.h>
#endif

namespace zr {

namespace {

bool is_space(char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r'; }
bool is_digit(char c) { return c >= '0' && c <= '9'; }

const char *skip_space(const char *p, const char *end) {
    while (p < end && is_space(*p)) ++p;
    return p;
}

// Past the digits at p, eight at a time while they last: a coordinate's 17 take two
// steps and a byte, not 17. A byte is a digit (0x30..0x39) when its high nibble is 3 and
// adding 6 leaves it 3.
const char *skip_digits(const char *p, const char *end) {
    constexpr uint64_t high = 0xF0F0F0F0F0F0F0F0u, six = 0x0606060606060606u, threes = 0x3333333333333333u;
    for (uint64_t v; end - p >= 8; p += 8) {
        std::memcpy(&v, p, 8);
        if (((v & high) | (((v + six) & high) >> 4)) != threes) break;
    }
    while (p < end && is_digit(*p)) ++p;
    return p;
}

// The end of the JSON number at p, -?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?, or
// nullptr when none starts there; integer: it has no fraction and no exponent. Inlined:
// called, it made the rows' parse ~3% slower.
[[gnu::always_inline]] inline const char *number_end(const char *p, const char *end, bool &integer) {
    const char *q = p;
    if (q < end && *q == '-') ++q;
    if (q == end || !is_digit(*q)) return nullptr;
    if (*q == '0') ++q;
    else q = skip_digits(q, end);
    integer = true;
    if (q < end && *q == '.') {
        integer = false;
        if (++q == end || !is_digit(*q)) return nullptr;
        q = skip_digits(q, end);
    }
    if (q < end && (*q == 'e' || *q == 'E')) {
        integer = false;
        if (++q < end && (*q == '+' || *q == '-')) ++q;
        if (q == end || !is_digit(*q)) return nullptr;
        while (q < end && is_digit(*q)) ++q;
    }
    return q;
}

// A position in JSON text, taking the character expected next after any whitespace.
struct TextCursor {
    const char *p_, *end_;

    bool take(char c) {
        p_ = skip_space(p_, end_);
        if (p_ == end_ || *p_ != c) return false;
        ++p_;
        return true;
    }
};

// One array's rows into the value slots; false (nothing kept) when it is not exactly
// [[n, n, n], ...] of numbers that Python's json gives as int64 or double.
class RowsParser : TextCursor {
  public:
    RowsParser(const char *text, const char *end, uint64_t *slot, uint64_t capacity)
        : TextCursor{text, end}, slot_(slot), capacity_(capacity) {}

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
    bool number() {
        p_ = skip_space(p_, end_);
        const char *start = p_;
        bool integer = true;
        const char *q = number_end(p_, end_, integer);
        if (!q) return false;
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

// Texts of 1 KiB or more found before (an array's, a string's), each as the index its
// caller keeps, looked up by their first 16 bytes: a shorter one costs about as much to
// parse as to compare, and a table of them could outgrow the text. The text at p is an
// earlier one when it begins with all of that one's bytes: both are whole arrays (or
// strings, quotes included), and a whole array cannot begin another. At most 4 are kept
// per 16 bytes, so a text of many arrays alike in their beginnings costs each at most 4
// comparisons, none past the first byte where the two differ.
class SeenTexts {
  public:
    static constexpr uint64_t kMinBytes = 1024, kKeyBytes = 16;

    // The index of the earlier text that the `room` bytes at p begin with, or -1.
    int64_t find(const char *p, uint64_t room) const {
        if (room < kMinBytes) return -1;
        const auto bucket = buckets_.find(key(p));
        if (bucket == buckets_.end()) return -1;
        for (const Seen &seen : bucket->second.seen)
            if (seen.length && seen.length <= room && std::memcmp(p, seen.text, seen.length) == 0)
                return int64_t(seen.index);
        return -1;
    }

    void add(const char *p, uint64_t length, uint64_t index) {
        if (length < kMinBytes) return;
        Bucket &bucket = buckets_[key(p)];
        bucket.seen[bucket.next++ % bucket.seen.size()] = {p, length, index};
    }

  private:
    struct Seen {
        const char *text = nullptr;
        uint64_t length = 0, index = 0;
    };
    struct Bucket {
        std::array<Seen, 4> seen;
        size_t next = 0;
    };
    using Key = std::pair<uint64_t, uint64_t>;
    struct KeyHash {
        size_t operator()(const Key &k) const { return size_t(k.first * 0x9E3779B97F4A7C15u ^ k.second); }
    };
    static Key key(const char *p) {
        static_assert(sizeof(Key) == kKeyBytes, "two 8-byte words");
        Key k;
        std::memcpy(&k.first, p, 8), std::memcpy(&k.second, p + 8, 8);
        return k;
    }
    std::unordered_map<Key, Bucket, KeyHash> buckets_;
};

// Where each of `parts` near-equal parts of the text begins, moved past the string it
// falls in, if any: a scan started there is in the state a scan from the start would
// be in, but for the array it may be inside, which holds no "[[" for the scan to find.
std::vector<const char *> part_starts(const char *text, const char *end, int parts) {
    std::vector<const char *> starts{text};
    const char *p = text;  // outside any string
    for (int k = 1; k < parts; ++k) {
        const char *cut = std::max(starts.back(), text + (end - text) * k / parts);
        while (const char *open = static_cast<const char *>(std::memchr(p, '"', size_t(cut - p)))) {
            const char *close = closing_quote(open, end);
            p = close ? close + 1 : end;  // unterminated: nothing more is found
            if (p > cut) cut = p;
        }
        starts.push_back(p = cut);
    }
    starts.push_back(end);
    return starts;
}

// The arrays that begin in [from, until), scanning on past until to finish the last
// one. A worker's values start at slot b / 2, b where its first candidate begins, and
// pack from there (so few pages are touched): an array of r rows takes at least 8r + 1
// characters for its 3r values, so the next free slot never passes begin / 2 of the
// next array, whichever worker finds it, and length / 2 slots hold them all. An array
// whose text this worker found before is not parsed again: it shares those slots.
void find_rows(const char *text, const char *from, const char *until, const char *end, uint64_t min_rows,
               uint64_t *slots, uint64_t max_values, std::vector<zr_json_rows> &found) {
    const char *p = from;
    uint64_t next = UINT64_MAX;  // the next free slot, from the first candidate on
    SeenTexts seen;
    while (p < until) {
        if (*p == '"') {
            p = skip_string(p, end);
            continue;
        }
        if (*p != '[') {
            ++p;
            continue;
        }
        const char *q = skip_space(p + 1, end);  // only [[ opens a candidate: an array of arrays
        if (q == end || *q != '[') {
            ++p;
            continue;
        }
        const int64_t same = seen.find(p, uint64_t(end - p));
        if (same >= 0) {  // a mesh's array again (each instance of it has one): its values are there
            zr_json_rows again = found[size_t(same)];
            const uint64_t length = again.end - again.begin;
            again.begin = uint64_t(p - text), again.end = again.begin + length;
            found.push_back(again);
            p += length;
            continue;
        }
        if (next == UINT64_MAX) next = uint64_t(p - text) / 2;
        const uint64_t first = std::min(next, max_values);
        RowsParser rows(p, end, slots + first, max_values - first);
        uint64_t n = 0;
        bool integers = false;
        if (rows.parse(n, integers) && n >= min_rows) {
            found.push_back({uint64_t(p - text), uint64_t(rows.position() - text), n, first, integers ? 1 : 0});
            seen.add(p, uint64_t(rows.position() - p), found.size() - 1);
            next = first + 3 * n;
            p = rows.position();
        } else {
            p = q;  // not one: look inside it (a list of such arrays, say)
        }
    }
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

extern "C" int32_t zr_json_first_alike(const char *text, uint64_t length, const zr_json_span *spans,
                                       uint64_t n_spans, uint64_t *first, zr_error *err) {
    return zr::guarded(err, [&] {
        if ((length && !text) || (n_spans && (!spans || !first))) throw zr::Invalid("text, spans, first: NULL");
        zr::SeenTexts seen;
        for (uint64_t i = 0; i < n_spans; ++i) {
            const zr_json_span &s = spans[i];
            if (s.begin > s.end || s.end > length)
                throw zr::Invalid("spans[" + std::to_string(i) + "]: not a part of the text");
            const int64_t same = seen.find(text + s.begin, s.end - s.begin);
            if (same >= 0 && spans[same].end - spans[same].begin == s.end - s.begin) {
                first[i] = first[same];
                continue;
            }
            first[i] = i;
            seen.add(text + s.begin, s.end - s.begin, i);
        }
    });
}

extern "C" int32_t zr_json_find_rows(const char *text, uint64_t length, uint64_t min_rows,
                                     zr_json_rows *arrays, uint64_t max_arrays, uint64_t *n_arrays,
                                     void *values, uint64_t max_values, int32_t threads, zr_error *err) {
    return zr::guarded(err, [&] {
        if (!n_arrays || (length && !text) || (max_arrays && !arrays) || (max_values && !values))
            throw zr::Invalid("text, arrays, n_arrays, values: NULL");
        if (threads < 0 || threads > 256) throw zr::Invalid("threads: must be 0 (one per core) .. 256");
        *n_arrays = 0;
        const char *end = text + length;
        // One part per MiB at most by default: a thread is not worth less.
        const int parts = threads > 0 ? threads : int(std::min<uint64_t>(zr::worker_count(0), length / (1 << 20) + 1));
        const std::vector<const char *> starts = zr::part_starts(text, end, parts);
        std::vector<std::vector<zr_json_rows>> found(starts.size() - 1);
        zr::parallel_for(int(found.size()), found.size(), 1, [&](size_t begin, size_t stop) {
            for (size_t k = begin; k < stop; ++k)
                zr::find_rows(text, starts[k], starts[k + 1], end, min_rows, static_cast<uint64_t *>(values),
                              max_values, found[k]);
        });
        for (const std::vector<zr_json_rows> &part : found)
            for (const zr_json_rows &a : part)
                if (*n_arrays < max_arrays) arrays[(*n_arrays)++] = a;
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

// Groups of 4 characters to 3 bytes, with no padding among them; false if a character
// is outside the alphabet. Every group has no branch of its own.
bool decode_groups(const unsigned char *p, uint64_t groups, uint8_t *out) {
    uint32_t outside = 0;
    for (uint64_t g = 0; g < groups; ++g, p += 4, out += 3) {
        const uint32_t a = kBase64[p[0]], b = kBase64[p[1]], c = kBase64[p[2]], d = kBase64[p[3]];
        outside |= a | b | c | d;  // 64: a byte outside the alphabet
        const uint32_t group = a << 18 | b << 12 | c << 6 | d;
        out[0] = uint8_t(group >> 16), out[1] = uint8_t(group >> 8), out[2] = uint8_t(group);
    }
    return !(outside & 64);
}

#if defined(__x86_64__)
// The same, 16 characters to 12 bytes at a time (1.6x the table's speed here): each
// character's value is its byte plus the offset of the one range (A-Z, a-z, 0-9, '+',
// '/') it falls in; pshufb then packs the 6-bit values. Bytes >= 0x80 are negative as
// signed and fall in no range.
__attribute__((target("ssse3"))) bool decode_groups_ssse3(const unsigned char *p, uint64_t groups, uint8_t *out) {
    auto in = [](__m128i c, char lo, char hi) {
        return _mm_and_si128(_mm_cmpgt_epi8(c, _mm_set1_epi8(char(lo - 1))),
                             _mm_cmplt_epi8(c, _mm_set1_epi8(char(hi + 1))));
    };
    const __m128i pack = _mm_setr_epi8(2, 1, 0, 6, 5, 4, 10, 9, 8, 14, 13, 12, -1, -1, -1, -1);
    __m128i valid = _mm_set1_epi8(-1);
    uint64_t g = 0;
    for (; g + 4 <= groups; g += 4, p += 16, out += 12) {
        const __m128i c = _mm_loadu_si128(reinterpret_cast<const __m128i *>(p));
        const __m128i upper = in(c, 'A', 'Z'), lower = in(c, 'a', 'z'), digit = in(c, '0', '9');
        const __m128i plus = _mm_cmpeq_epi8(c, _mm_set1_epi8('+')), slash = _mm_cmpeq_epi8(c, _mm_set1_epi8('/'));
        __m128i offset = _mm_and_si128(upper, _mm_set1_epi8(-'A'));
        offset = _mm_or_si128(offset, _mm_and_si128(lower, _mm_set1_epi8(26 - 'a')));
        offset = _mm_or_si128(offset, _mm_and_si128(digit, _mm_set1_epi8(52 - '0')));
        offset = _mm_or_si128(offset, _mm_and_si128(plus, _mm_set1_epi8(62 - '+')));
        offset = _mm_or_si128(offset, _mm_and_si128(slash, _mm_set1_epi8(63 - '/')));
        const __m128i any = _mm_or_si128(_mm_or_si128(upper, lower), _mm_or_si128(digit, _mm_or_si128(plus, slash)));
        valid = _mm_and_si128(valid, any);
        const __m128i value = _mm_add_epi8(c, offset);
        // a << 6 | b in each 16 bits, then (a b) << 12 | (c d) in each 32: a 24-bit group
        const __m128i pairs = _mm_maddubs_epi16(value, _mm_set1_epi32(0x01400140));
        const __m128i group = _mm_madd_epi16(pairs, _mm_set1_epi32(0x00011000));
        const __m128i bytes = _mm_shuffle_epi8(group, pack);  // each group's 3 bytes, high first
        _mm_storel_epi64(reinterpret_cast<__m128i *>(out), bytes);
        const int32_t last = _mm_cvtsi128_si32(_mm_srli_si128(bytes, 8));
        std::memcpy(out + 8, &last, 4);
    }
    return _mm_movemask_epi8(valid) == 0xFFFF && decode_groups(p, groups - g, out);
}
#endif

bool decode_body(const unsigned char *p, uint64_t groups, uint8_t *out) {
#if defined(__x86_64__)
    if (__builtin_cpu_supports("ssse3")) return decode_groups_ssse3(p, groups, out);
#endif
    return decode_groups(p, groups, out);
}

// The '=' that pad the end of base64 text of this length: 0, 1 or 2.
uint64_t padding(const unsigned char *p, uint64_t length) {
    return length == 0 ? 0 : (p[length - 1] == '=') + (length > 1 && p[length - 1] == '=' && p[length - 2] == '=');
}

// The bytes of the last group (p: its 4 characters), where '=' may pad; false if a
// character is outside the alphabet or is a '=' before the padding.
bool decode_last_group(const unsigned char *p, uint64_t pad, uint8_t *out) {
    uint32_t v[4];
    for (int k = 0; k < 4; ++k) {
        v[k] = kBase64[p[k]];
        if (v[k] == 64 && !(p[k] == '=' && k >= 4 - int(pad))) return false;
        if (v[k] == 64) v[k] = 0;
    }
    const uint32_t group = v[0] << 18 | v[1] << 12 | v[2] << 6 | v[3];
    const uint8_t bytes[3] = {uint8_t(group >> 16), uint8_t(group >> 8), uint8_t(group)};
    std::memcpy(out, bytes, size_t(3 - pad));
    return true;
}

// One string's characters to decode (a multiple of 4) and where its bytes go.
struct Piece {
    const unsigned char *chars;
    uint64_t length;
    uint8_t *out;
};

// A run of whole groups of one piece, decoded by one worker: a piece is cut into such
// runs so that the workers share even a single long string.
struct Run {
    size_t piece;
    uint64_t first_group, end_group;  // groups [first_group, end_group) of the piece
    bool last;                        // the piece's last group (and padding) too
};
constexpr uint64_t kRunGroups = 1 << 14;  // 64 KiB of text

// Decodes the pieces on up to `workers` threads; false for each one that is not canonical.
std::vector<uint8_t> decode_pieces(const std::vector<Piece> &pieces, int workers) {
    std::vector<Run> runs;
    for (size_t i = 0; i < pieces.size(); ++i) {
        if (pieces[i].length == 0) continue;
        const uint64_t body = pieces[i].length / 4 - 1;
        uint64_t g = 0;
        do {
            const uint64_t end_group = std::min(g + kRunGroups, body);
            runs.push_back({i, g, end_group, end_group == body});
            g = end_group;
        } while (g < body);
    }
    std::vector<uint8_t> refused(runs.size(), 0);  // one flag per run: no two workers write one
    parallel_for(workers, runs.size(), 1, [&](size_t begin, size_t end) {
        for (size_t r = begin; r < end; ++r) {
            const Run &run = runs[r];
            const Piece &piece = pieces[run.piece];
            bool ok = decode_body(piece.chars + 4 * run.first_group, run.end_group - run.first_group,
                                  piece.out + 3 * run.first_group);
            if (run.last)
                ok = ok && decode_last_group(piece.chars + 4 * run.end_group, padding(piece.chars, piece.length),
                                             piece.out + 3 * run.end_group);
            refused[r] = !ok;
        }
    });
    std::vector<uint8_t> ok(pieces.size(), 1);
    for (size_t r = 0; r < runs.size(); ++r)
        if (refused[r]) ok[runs[r].piece] = 0;
    return ok;
}

}  // namespace

}  // namespace zr

extern "C" int32_t zr_base64_decode(const char *text, uint64_t length, uint8_t *out, uint64_t capacity,
                                    uint64_t *written, zr_error *err) {
    return zr::guarded(err, [&] {
        if (!written || (length && (!text || !out))) throw zr::Invalid("text, out, written: NULL");
        *written = 0;
        if (length % 4) throw zr::Invalid("base64: length not a multiple of 4");
        const unsigned char *p = reinterpret_cast<const unsigned char *>(text);
        const uint64_t bytes = length / 4 * 3 - zr::padding(p, length);
        if (bytes > capacity) throw zr::Invalid("base64: out too small");
        if (!zr::decode_pieces({{p, length, out}}, zr::worker_count(0))[0]) throw zr::Invalid("base64: not base64");
        *written = bytes;
    });
}

extern "C" int32_t zr_base64_decode_spans(const char *text, uint64_t length, const zr_json_span *spans,
                                          uint64_t n_spans, uint8_t *out, uint64_t capacity, const uint64_t *offsets,
                                          uint64_t *written, int32_t threads, zr_error *err) {
    return zr::guarded(err, [&] {
        if ((length && !text) || (n_spans && (!spans || !offsets || !written)) || (capacity && !out))
            throw zr::Invalid("text, spans, out, offsets, written: NULL");
        if (threads < 0 || threads > 256) throw zr::Invalid("threads: must be 0 (one per core) .. 256");
        const unsigned char *p = reinterpret_cast<const unsigned char *>(text);
        std::vector<zr::Piece> pieces;
        std::vector<uint64_t> piece_span;
        uint64_t free_from = 0;
        for (uint64_t i = 0; i < n_spans; ++i) {
            const zr_json_span &s = spans[i];
            if (s.begin > s.end || s.end > length || s.end - s.begin < 2)
                throw zr::Invalid("spans[" + std::to_string(i) + "]: not a string of the text");
            const uint64_t inside = s.end - s.begin - 2;
            if (offsets[i] < free_from || offsets[i] > capacity || inside / 4 * 3 > capacity - offsets[i])
                throw zr::Invalid("offsets[" + std::to_string(i) + "]: overlaps the string before or runs past out");
            free_from = offsets[i] + inside / 4 * 3;
            written[i] = inside % 4 ? UINT64_MAX : inside / 4 * 3 - zr::padding(p + s.begin + 1, inside);
            if (inside % 4 == 0) pieces.push_back({p + s.begin + 1, inside, out + offsets[i]}), piece_span.push_back(i);
        }
        const std::vector<uint8_t> ok = zr::decode_pieces(pieces, zr::worker_count(threads));
        for (size_t k = 0; k < pieces.size(); ++k)
            if (!ok[k]) written[piece_span[k]] = UINT64_MAX;
    });
}

namespace zr {

namespace {

// A scene's "objects" list of primitives, read by zr_json_read_primitives: recursive
// descent over exactly the grammar its header comment gives, false at anything else.
class PrimitiveListReader : TextCursor {
  public:
    PrimitiveListReader(const char *text, const char *end) : TextCursor{text, end} {}

    // The top-level object, up to its "objects" list (read into out) and past the rest of
    // its members, skipped: json checks them, and they hold no second "objects".
    bool read(zr_json_span &list, zr_json_primitive *out, uint64_t capacity, uint64_t &n) {
        const char *text = p_;
        bool found = false;
        if (!take('{')) return false;
        if (take('}')) return false;
        do {
            std::string_view name;
            if (!key(name)) return false;
            if (name != "objects") {
                if (!skip_value()) return false;
                continue;
            }
            if (found) return false;
            found = true;
            p_ = skip_space(p_, end_);
            list.begin = uint64_t(p_ - text);
            if (!objects(out, capacity, n)) return false;
            list.end = uint64_t(p_ - text);
        } while (take(','));
        return found && take('}');
    }

  private:
    // Fields of zr_json_primitive in the order of its `given` bits.
    enum Field { kSize, kRadius, kSegments, kRings, kBase, kHeight, kTranslate, kRotate, kScale, kColor,
                 kKa, kKd, kKs, kNs };

    bool objects(zr_json_primitive *out, uint64_t capacity, uint64_t &n) {
        n = 0;
        if (!take('[')) return false;
        if (take(']')) return true;
        do {
            if (n == capacity) return false;
            out[n] = zr_json_primitive{};
            if (!object(out[n++])) return false;
        } while (take(','));
        return take(']');
    }

    bool object(zr_json_primitive &o) {
        bool primitive = false, transform = false, material = false;
        auto part = [&](bool &seen, auto &&read) {
            if (seen) return false;
            seen = true;
            return read();
        };
        return members([&](std::string_view name) {
            if (name == "primitive") return part(primitive, [&] { return primitive_part(o); });
            if (name == "transform") return part(transform, [&] { return transform_part(o); });
            if (name == "material") return part(material, [&] { return material_part(o); });
            return false;
        }) && primitive;
    }

    bool primitive_part(zr_json_primitive &o) {
        bool typed = false;
        return members([&](std::string_view name) {
            if (name == "type") {
                std::string_view type;
                if (typed || !string(type)) return false;
                typed = true;
                o.type = type == "cube" ? ZR_CUBE : type == "sphere" ? ZR_SPHERE : type == "pyramid" ? ZR_PYRAMID
                         : type == "plane" ? ZR_PLANE : -1;
                return o.type >= 0;
            }
            if (name == "size") return field(o, kSize, &o.size, 1);
            if (name == "radius") return field(o, kRadius, &o.radius, 1);
            if (name == "segments") return field(o, kSegments, &o.segments, 1);
            if (name == "rings") return field(o, kRings, &o.rings, 1);
            if (name == "base") return field(o, kBase, &o.base, 1);
            if (name == "height") return field(o, kHeight, &o.height, 1);
            return false;
        }) && typed;
    }

    bool transform_part(zr_json_primitive &o) {
        return members([&](std::string_view name) {
            if (name == "translate") return field(o, kTranslate, o.translate, 3);
            if (name == "rotate_deg") return field(o, kRotate, o.rotate_deg, 3);
            if (name == "scale") {
                p_ = skip_space(p_, end_);
                if (p_ < end_ && *p_ == '[') return field(o, kScale, o.scale, 3);
                if (!field(o, kScale, o.scale, 1)) return false;
                o.scale[1] = o.scale[2] = o.scale[0];
                return true;
            }
            return false;
        });
    }

    bool material_part(zr_json_primitive &o) {
        return members([&](std::string_view name) {
            if (name == "color") return field(o, kColor, o.color, 3);
            if (name == "ka") return field(o, kKa, &o.ka, 1);
            if (name == "kd") return field(o, kKd, &o.kd, 1);
            if (name == "ks") return field(o, kKs, &o.ks, 1);
            if (name == "ns") return field(o, kNs, &o.ns, 1);
            return false;
        });
    }

    // A field of one number, or of three in brackets, given once.
    bool field(zr_json_primitive &o, Field k, double *v, int count) {
        const uint32_t bit = 1u << k;
        if (o.given & bit) return false;
        o.given |= bit;
        bool integers = true;
        if (count == 1) {
            if (!number(v[0], integers)) return false;
        } else {
            if (!take('[')) return false;
            for (int i = 0; i < count; ++i)
                if ((i > 0 && !take(',')) || !number(v[i], integers)) return false;
            if (!take(']')) return false;
        }
        if (integers) o.integers |= bit;
        return true;
    }

    // An object's members, each name given to member, which reads its value; {} has none.
    template <class Member>
    bool members(Member &&member) {
        if (!take('{')) return false;
        if (take('}')) return true;
        do {
            std::string_view name;
            if (!key(name) || !member(name)) return false;
        } while (take(','));
        return take('}');
    }

    // A number as Python's json gives it, made a double; integers becomes false for a
    // fraction or an exponent.
    bool number(double &v, bool &integers) {
        p_ = skip_space(p_, end_);
        bool integer = true;
        const char *q = number_end(p_, end_, integer);
        if (!q) return false;
        if (integer) {
            int64_t i;
            const auto r = std::from_chars(p_, q, i);
            if (r.ec != std::errc() || r.ptr != q) return false;  // beyond int64: Python's own
            v = double(i);  // rounded to nearest even, as Python's float(int)
        } else {
            integers = false;
            const auto r = std::from_chars(p_, q, v);
            if (r.ec != std::errc() || r.ptr != q) return false;  // overflow or underflow: Python's float
        }
        p_ = q;
        return true;
    }

    // A string with no escape in it (no backslash): its characters.
    bool string(std::string_view &s) {
        if (!take('"')) return false;
        const char *close = static_cast<const char *>(std::memchr(p_, '"', size_t(end_ - p_)));
        if (!close || std::memchr(p_, '\\', size_t(close - p_))) return false;
        s = std::string_view(p_, size_t(close - p_));
        p_ = close + 1;
        return true;
    }

    bool key(std::string_view &name) { return string(name) && take(':'); }

    // Past a value of the top-level object other than "objects": a string, a scalar, or
    // brackets matched outside strings.
    bool skip_value() {
        p_ = skip_space(p_, end_);
        if (p_ == end_) return false;
        if (*p_ == '"') {
            const char *close = closing_quote(p_, end_);
            if (!close) return false;
            p_ = close + 1;
            return true;
        }
        if (*p_ != '[' && *p_ != '{') {
            while (p_ < end_ && *p_ != ',' && *p_ != '}' && *p_ != ']' && !is_space(*p_)) ++p_;
            return true;
        }
        for (uint64_t depth = 0; p_ < end_;) {
            const char c = *p_;
            if (c == '"') {
                const char *close = closing_quote(p_, end_);
                if (!close) return false;
                p_ = close + 1;
                continue;
            }
            ++p_;
            if (c == '[' || c == '{') ++depth;
            else if ((c == ']' || c == '}') && --depth == 0) return true;
        }
        return false;
    }

};

}  // namespace

}  // namespace zr

extern "C" int32_t zr_json_read_primitives(const char *text, uint64_t length, zr_json_span *list,
                                           zr_json_primitive *objects, uint64_t max_objects, uint64_t *n_objects,
                                           zr_error *err) {
    return zr::guarded(err, [&] {
        if (!list || !n_objects || (length && !text) || (max_objects && !objects))
            throw zr::Invalid("text, list, objects, n_objects: NULL");
        zr_json_span found{0, 0};
        uint64_t n = 0;
        if (zr::PrimitiveListReader(text, text + length).read(found, objects, max_objects, n)) {
            *list = found, *n_objects = n;
        } else {
            *list = {0, 0}, *n_objects = 0;
        }
    });
}
