// Raster + depth stage: coverage of the sample grid by exact integer edge
// functions with the top-left rule, and the depth buffer (larger = nearer).
#include "parallel.hpp"
#include "pipeline.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace zr {

namespace {

// Sample steps are powers of two (2^bits / n subpixels): an arithmetic shift is floor division.
int64_t floor_shift(int64_t a, int shift) { return a >> shift; }
int64_t ceil_shift(int64_t a, int shift) { return -((-a) >> shift); }

// Edge a->b of a triangle wound so that its interior has E > 0 (window y down):
// E(p) = dx*(p.y - a.y) - dy*(p.x - a.x).
struct Edge {
    int64_t step_x, step_y;  // change of E per sample to the right / per sample row down
    int64_t at_origin;       // E at sample (0, 0)
    int64_t bias;            // 0 on a top or left edge (E = 0 is covered), else -1
};

// E(p) of edge a->b at the point (px, py), in subpixels.
int64_t edge_function(const Vertex &a, const Vertex &b, int64_t px, int64_t py) {
    int64_t dx = int64_t(b.X) - a.X, dy = int64_t(b.Y) - a.Y;  // within kSubpixelLimit, 2^31 apart may be
    return dx * (py - a.Y) - dy * (px - a.X);
}

// 0 on a top or left edge (E = 0 is covered), else -1.
int64_t top_left_bias(const Vertex &a, const Vertex &b) {
    int64_t dx = int64_t(b.X) - a.X, dy = int64_t(b.Y) - a.Y;
    bool top = dy == 0 && dx > 0;  // horizontal, the triangle below it
    bool left = dy < 0;            // the triangle to its right
    return (top || left) ? 0 : -1;
}

Edge make_edge(const Vertex &a, const Vertex &b, int64_t step, int64_t offset) {
    int64_t dx = int64_t(b.X) - a.X, dy = int64_t(b.Y) - a.Y;
    Edge e;
    e.step_x = -dy * step;
    e.step_y = dx * step;
    e.at_origin = edge_function(a, b, offset, offset);
    e.bias = top_left_bias(a, b);
    return e;
}

// The plane A x + B y + C q + D = 0 through the three unsnapped vertices, as q(x, y).
DepthPlane depth_plane(const Vertex &a, const Vertex &b, const Vertex &c) {
    double ux = b.x - a.x, uy = b.y - a.y, vx = c.x - a.x, vy = c.y - a.y;
    double uq = b.depth - a.depth, vq = c.depth - a.depth;
    double C = ux * vy - uy * vx;
    if (C != 0 && std::isfinite(C)) return {a.depth, (uq * vy - uy * vq) / C, (ux * vq - uq * vx) / C};  // -A/C, -B/C
    // Unsnapped it is a line: one depth for the few samples snapping gave it.
    return {(a.depth + b.depth + c.depth) / 3, 0, 0};
}

// Rows [r_lo, r_hi] of triangle t into the band's buffers (band-relative rows).
void raster_rows(const Frame &f, Band &b, uint32_t t, int64_t r_lo, int64_t r_hi) {
    const Triangle &tri = f.triangles[t];
    const Vertex *v[3] = {&f.vertices[tri.v[0]], &f.vertices[tri.v[1]], &f.vertices[tri.v[2]]};
    const int64_t step = f.step, offset = step / 2;
    const int64_t k0 = tri.k0, k1 = tri.k1, band_r0 = int64_t(b.row0) * f.n;

    // A box of one sample (half the triangles of a mesh finer than the grid): its coverage
    // first, from the edge functions at that sample alone, and the edges' steps and the
    // depth plane's divisions only if it is covered.
    if (k0 == k1 && r_lo == r_hi) {
        const int64_t px = k0 * step + offset, py = r_lo * step + offset;
        for (int i = 0; i < 3; ++i) {
            const Vertex &from = *v[(i + 1) % 3], &to = *v[(i + 2) % 3];  // edge i, as e[i] below
            if (edge_function(from, to, px, py) + top_left_bias(from, to) < 0) return;
        }
    }
    // Edge i is opposite vertex i, so E_i / area is vertex i's barycentric weight.
    const Edge e[3] = {make_edge(*v[1], *v[2], step, offset), make_edge(*v[2], *v[0], step, offset),
                       make_edge(*v[0], *v[1], step, offset)};
    const DepthPlane q = depth_plane(*v[0], *v[1], *v[2]);
    // The depth plane per sample step: -A/C and -B/C, and its value at a sample.
    const double pitch = 1.0 / f.n, dq_dx = q.dq_dx * pitch, dq_dy = q.dq_dy * pitch;
    const double x0 = v[0]->x, y0 = v[0]->y;
    auto plane = [&](int64_t k, double row) { return q.q0 + q.dq_dx * ((double(k) + 0.5) * pitch - x0) + row; };
    const bool incremental = f.scene.depth_mode == ZR_DEPTH_INCREMENTAL, depth_test = f.depth_test;
    double *const depth_at = b.depth.empty() ? nullptr : b.depth.data();  // null unless tested or kept
    uint32_t *const owner = b.owner.data();
    uint64_t tested = 0, passed = 0;  // counted here, not in the band: kept in registers

    bool have_start = false;  // incremental: depth at the previous row's first covered sample
    int64_t start_k = 0, start_r = 0;
    double start_q = 0;
    for (int64_t r = r_lo; r <= r_hi; ++r) {
        int64_t E[3];
        for (int i = 0; i < 3; ++i) E[i] = e[i].at_origin + e[i].step_y * r + e[i].step_x * k0;
        bool in_span = false;
        double depth = 0;
        size_t row = size_t(r - band_r0) * size_t(f.sw);
        const double row_q = q.dq_dy * ((double(r) + 0.5) * pitch - y0);  // plane()'s row term
        for (int64_t k = k0; k <= k1; ++k) {
            if (((E[0] + e[0].bias) | (E[1] + e[1].bias) | (E[2] + e[2].bias)) >= 0) {
                if (!incremental) {
                    depth = plane(k, row_q);
                } else if (in_span) {
                    depth += dq_dx;  // z' = z - A/C, as dq_dx = -A/C
                } else {
                    // First sample of the span: down the edge, z' = z - (A dx + B dy)/C.
                    depth = have_start ? start_q + dq_dx * double(k - start_k) + dq_dy * double(r - start_r)
                                       : plane(k, row_q);
                    have_start = true;
                    start_k = k, start_r = r, start_q = depth;
                }
                in_span = true;
                size_t s = row + size_t(k);
                if (!depth_test) {  // no two visible faces overlap: only the far plane decides
                    if (depth >= 0) {
                        if (depth_at) depth_at[s] = depth;
                        owner[s] = t;
                        passed++;
                    }
                } else {
                    tested++;
                    if (depth >= 0 && depth > depth_at[s]) {  // strict: ties keep the earlier triangle
                        depth_at[s] = depth;
                        owner[s] = t;
                        passed++;
                    }
                }
            } else if (in_span) {
                break;  // a convex triangle covers one run per row
            }
            for (int i = 0; i < 3; ++i) E[i] += e[i].step_x;
        }
    }
    b.fragments_tested += tested;
    b.fragments_passed += passed;
}

}  // namespace

uint32_t setup_triangle(const Frame &f, Triangle &tri, Share &share) {
    const int64_t offset = f.step / 2;
    tri.k0 = 0, tri.k1 = -1, tri.r0 = 0, tri.r1 = -1;
    const Vertex *v[3] = {&f.vertices[tri.v[0]], &f.vertices[tri.v[1]], &f.vertices[tri.v[2]]};
    int64_t area = (int64_t(v[1]->X) - v[0]->X) * (int64_t(v[2]->Y) - v[0]->Y) -
                   (int64_t(v[1]->Y) - v[0]->Y) * (int64_t(v[2]->X) - v[0]->X);
    if (area == 0) return kNoBands;  // collapsed onto a line by snapping: covers no sample
    if (area < 0) {
        std::swap(tri.v[1], tri.v[2]);
        std::swap(v[1], v[2]);
    }
    int64_t lo_x = std::min({v[0]->X, v[1]->X, v[2]->X}), hi_x = std::max({v[0]->X, v[1]->X, v[2]->X});
    int64_t lo_y = std::min({v[0]->Y, v[1]->Y, v[2]->Y}), hi_y = std::max({v[0]->Y, v[1]->Y, v[2]->Y});
    const int shift = f.subpixel_bits - f.n_shift;  // log2(step)
    int64_t k0 = std::max<int64_t>(0, ceil_shift(lo_x - offset, shift));
    int64_t k1 = std::min<int64_t>(f.sw - 1, floor_shift(hi_x - offset, shift));
    int64_t r0 = std::max<int64_t>(0, ceil_shift(lo_y - offset, shift));
    int64_t r1 = std::min<int64_t>(f.sh - 1, floor_shift(hi_y - offset, shift));
    if (k0 > k1 || r0 > r1) return kNoBands;
    tri.k0 = int32_t(k0), tri.k1 = int32_t(k1), tri.r0 = int32_t(r0), tri.r1 = int32_t(r1);
    const uint32_t first = uint32_t(r0 >> f.band_shift), last = uint32_t(r1 >> f.band_shift);
    for (uint32_t band = first; band <= last; ++band) share.bands[band]++;
    return first | last << 16;
}

// Each band's list, in scene order: every share fills its part of each band's list. It
// reads the 4-byte band spans, not the 32-byte triangles: at 1M triangles, 4 MB, not 32.
void bin_triangles(Frame &f) {
    const size_t bands = f.bin_start.size() - 1;
    std::vector<uint64_t> cursor(f.shares.size() * bands);  // cursor[share * bands + band]
    uint64_t at = 0;
    for (size_t band = 0; band < bands; ++band) {
        f.bin_start[band] = at;
        for (size_t s = 0; s < f.shares.size(); ++s) cursor[s * bands + band] = at, at += f.shares[s].bands[band];
    }
    f.bin_start[bands] = at;
    f.bin.resize(at);
    auto add = [&](uint64_t *share_cursor, uint32_t t) {
        const uint32_t span = f.band_span[t];
        for (uint32_t band = span & 0xffff; band <= span >> 16; ++band) f.bin[share_cursor[band]++] = t;
    };
    parallel_for(f.threads, f.shares.size(), 1, [&](size_t s0, size_t s1) {
        for (size_t s = s0; s < s1; ++s) {
            // The share's cursors are copied to this worker's stack and advanced there:
            // advanced in the shared array, two workers binned no faster than one (1M
            // triangles: ~2.4 ms either way; ~1.4 ms on two workers now).
            uint64_t mine[kMaxBands];
            std::copy(&cursor[s * bands], &cursor[s * bands] + bands, mine);
            uint32_t slot = uint32_t(f.shares[s].begin);  // the slots as cull_and_clip filled them
            for (uint64_t t = f.shares[s].begin; t < f.shares[s].end; ++t) {
                const uint8_t k = f.kind[t];
                if (k & kKeep) add(mine, slot);
                if (k & kClip)  // its fan, in fan order
                    for (uint32_t i = 0; i < f.triangles[slot].v[1]; ++i) add(mine, f.triangles[slot].v[0] + i);
                slot += (k & (kKeep | kClip)) != 0;
            }
        }
    });
}

void raster_band(const Frame &f, Band &b, bool keep_depth) {
    const size_t samples = size_t(b.rows) * size_t(f.n) * size_t(f.sw);
    if (f.depth_test || keep_depth) b.depth.assign(samples, -std::numeric_limits<double>::infinity());
    else b.depth.clear();
    b.owner.assign(samples, kNoTriangle);
    const int64_t first = int64_t(b.row0) * f.n, last = int64_t(b.row0 + b.rows) * f.n - 1;
    const size_t band = size_t(b.row0 / f.band_rows);
    for (uint64_t i = f.bin_start[band]; i < f.bin_start[band + 1]; ++i) {
        if (i % 4096 == 4095) check_cancel(f.scene);
        if (i + kAhead < f.bin_start[band + 1]) __builtin_prefetch(&f.triangles[f.bin[i + kAhead]]);
        if (i + kAheadCorners < f.bin_start[band + 1]) prefetch_corners(f, f.triangles[f.bin[i + kAheadCorners]].v, 0, false);
        const uint32_t t = f.bin[i];
        const Triangle &tri = f.triangles[t];
        raster_rows(f, b, t, std::max<int64_t>(tri.r0, first), std::min<int64_t>(tri.r1, last));
    }
}

}  // namespace zr
