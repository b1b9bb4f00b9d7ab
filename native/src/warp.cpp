// SPDX-License-Identifier: BSD-3-Clause
#include "shearcast/warp.hpp"

#include <algorithm>
#include <cmath>

#include "shearcast/parallel.hpp"

namespace shearcast {

namespace {

// One premultiplied RGBA pixel as a 4-float vector (GCC/Clang vector extension).
typedef float Rgba __attribute__((vector_size(16)));

inline Rgba load(const float* p) {
    Rgba v;
    __builtin_memcpy(&v, p, sizeof v);
    return v;
}

// Taps may fall this far (intermediate pixels) outside the sample grid and still count.
constexpr float kGridEdge = 1e-3f;

// Bilinear tap of a premultiplied RGBA image, added to `out`. Only taps on the image's sample
// grid [0, w - 1] x [0, h - 1] count: that is the projection of the volume's box, and a tap
// beyond it would blend the edge samples with zero, drawing a fading band up to one
// intermediate pixel (one voxel: 5 mm for thick CT slices) outside the volume.
inline void bilinear(const float* src, int w, int h, float x, float y, Rgba& out) {
    if (!(x >= -kGridEdge && y >= -kGridEdge && x <= w - 1 + kGridEdge && y <= h - 1 + kGridEdge)) {
        return;
    }
    // x + 1 > 0 here, so truncation is floor (no libm call without SSE4.1).
    const int x0 = static_cast<int>(x + 1.0f) - 1, y0 = static_cast<int>(y + 1.0f) - 1;
    const float fx = x - static_cast<float>(x0), fy = y - static_cast<float>(y0);
    const float wts[4] = {(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy};
    if (x0 >= 0 && y0 >= 0 && x0 + 1 < w && y0 + 1 < h) {
        // Interior: all four neighbours exist.
        const float* p = src + 4 * (static_cast<std::size_t>(y0) * w + x0);
        const float* q = p + 4 * static_cast<std::size_t>(w);
        out += wts[0] * load(p) + wts[1] * load(p + 4) + wts[2] * load(q) + wts[3] * load(q + 4);
        return;
    }
    for (int c = 0; c < 4; ++c) {
        const int xx = x0 + (c & 1), yy = y0 + (c >> 1);
        if (xx < 0 || yy < 0 || xx >= w || yy >= h) continue;
        out += wts[c] * load(src + 4 * (static_cast<std::size_t>(yy) * w + xx));
    }
}

}  // namespace

void warp_taps(const Homography& g, int width, int height, int max_taps, int& taps_x,
               int& taps_y) {
    // Footprint of one output pixel: the columns of the Jacobian of G, by central differences
    // at the corners and the centre (the largest wins; G is smooth).
    double lx = 0.0, ly = 0.0;
    const double pts[5][2] = {{0, 0}, {width - 1.0, 0}, {0, height - 1.0},
                              {width - 1.0, height - 1.0}, {0.5 * width, 0.5 * height}};
    for (const auto& p : pts) {
        double x0, y0, x1, y1, x2, y2;
        if (!g.apply(p[0], p[1], x0, y0) || !g.apply(p[0] + 1.0, p[1], x1, y1) ||
            !g.apply(p[0], p[1] + 1.0, x2, y2)) {
            continue;
        }
        lx = std::max(lx, std::hypot(x1 - x0, y1 - y0));
        ly = std::max(ly, std::hypot(x2 - x0, y2 - y0));
    }
    taps_x = std::min(max_taps, std::max(1, static_cast<int>(std::ceil(lx - 1e-6))));
    taps_y = std::min(max_taps, std::max(1, static_cast<int>(std::ceil(ly - 1e-6))));
}

void warp_image(const float* src, int src_w, int src_h, const Homography& g, float* dst,
                int dst_w, int dst_h, bool prefilter, int threads) {
    int tx = 1, ty = 1;
    if (prefilter) warp_taps(g, dst_w, dst_h, 8, tx, ty);
    const float norm = 1.0f / static_cast<float>(tx * ty);
    const bool affine = g.m[2][0] == 0.0 && g.m[2][1] == 0.0 && g.m[2][2] == 1.0;
    parallel_for(dst_h, threads, [&](long row, int) {
        const int py = static_cast<int>(row);
        Rgba* out = reinterpret_cast<Rgba*>(dst + 4 * static_cast<std::size_t>(py) * dst_w);
        std::fill(out, out + dst_w, Rgba{});
        // Taps at the centres of a tx x ty grid over the pixel [px - .5, px + .5]^2.
        for (int sy = 0; sy < ty; ++sy) {
            const double oy = py + (sy + 0.5) / ty - 0.5;
            for (int sx = 0; sx < tx; ++sx) {
                const double ox = (sx + 0.5) / tx - 0.5;
                if (affine) {
                    // Parallel projection: the source point moves by a constant step per pixel.
                    const double x0 = g.m[0][0] * ox + g.m[0][1] * oy + g.m[0][2];
                    const double y0 = g.m[1][0] * ox + g.m[1][1] * oy + g.m[1][2];
                    // Only the pixels whose tap falls within (-1, w) x (-1, h) can be non-zero
                    // (a conservative range: bilinear() checks the exact grid).
                    double lo = 0.0, hi = dst_w;
                    const double bounds[2][3] = {{x0, g.m[0][0], static_cast<double>(src_w)},
                                                 {y0, g.m[1][0], static_cast<double>(src_h)}};
                    for (const auto& bd : bounds) {
                        if (bd[1] == 0.0) {
                            if (!(bd[0] > -1.0 && bd[0] < bd[2])) hi = lo;
                        } else {
                            const double t0 = (-1.0 - bd[0]) / bd[1], t1 = (bd[2] - bd[0]) / bd[1];
                            lo = std::max(lo, std::min(t0, t1));
                            hi = std::min(hi, std::max(t0, t1));
                        }
                    }
                    const int p0 = std::max(0, static_cast<int>(std::floor(lo)));
                    const int p1 = std::min(dst_w, static_cast<int>(std::ceil(hi)) + 1);
                    for (int px = p0; px < p1; ++px) {
                        bilinear(src, src_w, src_h, static_cast<float>(x0 + px * g.m[0][0]),
                                 static_cast<float>(y0 + px * g.m[1][0]), out[px]);
                    }
                } else {
                    for (int px = 0; px < dst_w; ++px) {
                        double x, y;
                        if (g.apply(px + ox, oy, x, y)) {
                            bilinear(src, src_w, src_h, static_cast<float>(x),
                                     static_cast<float>(y), out[px]);
                        }
                    }
                }
            }
        }
        if (tx * ty > 1) {
            for (int n = 0; n < dst_w; ++n) out[n] *= norm;
        }
    });
}

}  // namespace shearcast
