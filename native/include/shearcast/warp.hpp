// SPDX-License-Identifier: BSD-3-Clause
// The 2D warp of the shear-warp factorization (Lacroute & Levoy 1994 §3, "warp the
// intermediate image"; Lacroute's thesis §2.3 for the perspective case).
//
// Frames. The intermediate image has pixels (X, Y) with samples at integer coordinates
// (pixel X is the ray composited through X, not an area starting at X). The final image has
// pixel centres at (px, py) integer. A 3x3 homography G maps output pixel centres to the
// intermediate image:  (X, Y, h) = G (px, py, 1),  sample at (X / h, Y / h).  For parallel
// projection G is affine (last row 0 0 1); for perspective it is a general projective map.
//
// Resampling. Bilinear reconstruction of the premultiplied RGBA intermediate image on its
// sample grid [0, w - 1] x [0, h - 1] (the projection of the volume's box; zero outside, with
// no fade-out band beyond the edge samples). When the intermediate image is larger than the output (minification, e.g. a
// 512^3 volume rendered to 256^2) one bilinear tap per pixel aliases; the warp then averages
// n_x x n_y bilinear taps spread uniformly over the pixel's footprint (area sampling with a
// box prefilter, Heckbert 1989 §3.3), n = ceil(footprint length in intermediate pixels) per
// output axis, measured from the Jacobian of G at the image corners and centre.
#pragma once

#include <array>
#include <cstdint>

#include "shearcast/compose.hpp"

namespace shearcast {

struct Homography {
    std::array<std::array<double, 3>, 3> m{};

    // Intermediate coordinates of output point (px, py); false where the point maps to or
    // behind the horizon (h <= 0, perspective only).
    inline bool apply(double px, double py, double& x, double& y) const {
        const double h = m[2][0] * px + m[2][1] * py + m[2][2];
        if (!(h > 0.0)) return false;
        x = (m[0][0] * px + m[0][1] * py + m[0][2]) / h;
        y = (m[1][0] * px + m[1][1] * py + m[1][2]) / h;
        return true;
    }
};

// Number of prefilter taps per output axis for warping with G into a width x height image
// (1 when the warp magnifies), capped at `max_taps`.
void warp_taps(const Homography& out_to_src, int width, int height, int max_taps, int& taps_x,
               int& taps_y);

// Warp the premultiplied RGBA `src` (src_h x src_w x 4) into `dst` (dst_h x dst_w x 4).
// `prefilter` false forces one tap (plain bilinear, VolPack's warp). Rows are shared out
// with parallel_for; every pixel is computed independently (bit-identical for any thread
// count).
void warp_image(const float* src, int src_w, int src_h, const Homography& out_to_src, float* dst,
                int dst_w, int dst_h, bool prefilter, int threads);

// The same warp composed to 8 bits as it goes: `dst` (dst_h x dst_w x 4 bytes) is
// compose_rgba8 of warp_image's float image, byte for byte, without that image. Each output
// row is resampled into a per-worker float row and composed by `compositor`; pixels the warp
// never reaches (outside the projection of the volume's box) are its background word.
void warp_image_rgba8(const float* src, int src_w, int src_h, const Homography& out_to_src,
                      const Compositor& compositor, std::uint8_t* dst, int dst_w, int dst_h,
                      bool prefilter, int threads);

}  // namespace shearcast
