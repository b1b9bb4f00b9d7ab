// SPDX-License-Identifier: BSD-3-Clause
// Ray caster against analytic answers: slab transmittance, axis-aligned MIP/MinIP, clipping,
// isosurface and average; skipping and thread count never change an image; bad parameters
// throw typed errors.
#include "shearcast/raycast.hpp"

#include <algorithm>

#include <cmath>
#include <cstdio>
#include <cstdint>
#include <cstring>
#include <vector>

#include "check.hpp"
#include "shearcast/error.hpp"
#include "shearcast/simd.hpp"

using namespace shearcast;

namespace {

struct Volume {
    int nx, ny, nz;
    std::vector<std::uint16_t> q;
    Volume(int x, int y, int z, std::uint16_t v = 0)
        : nx(x), ny(y), nz(z), q(static_cast<std::size_t>(x) * y * z, v) {}
    std::uint16_t& at(int i, int j, int k) { return q[(static_cast<std::size_t>(k) * ny + j) * nx + i]; }
    VolumeGrid grid() const { return {q.data(), nx, ny, nz}; }
};

Affine3 scaling(double dx, double dy, double dz) {
    Affine3 a;
    a.linear.m[0][0] = dx;
    a.linear.m[1][1] = dy;
    a.linear.m[2][2] = dz;
    return a;
}

// A table of `n` entries over [0, q_max] from a function of the entry's q.
template <typename Fn>
TransferTable table(int n, double q_max, double ref, Fn&& rgba_of_q) {
    std::vector<float> t(4 * static_cast<std::size_t>(n));
    for (int e = 0; e < n; ++e) rgba_of_q(e * q_max / (n - 1), &t[4 * e]);
    return TransferTable(t.data(), n, q_max, ref);
}

TransferTable constant_table(float a, double q_max = 200.0, double ref = 1.0) {
    return table(2, q_max, ref, [&](double, float* o) { o[0] = 0.5f, o[1] = 0.25f, o[2] = 1.0f, o[3] = a; });
}

// Parallel view along +k with pixel (px, py) on the centre of voxel column (i, j) = (px, py).
ViewSpec view_along_k(const Volume& v, double dx = 1, double dy = 1, double dz = 1) {
    ViewSpec s;
    s.width = v.nx;
    s.height = v.ny;
    s.pixel_size = dx;
    s.index_to_eye = scaling(dx, dy, dz);
    s.index_to_eye.offset = {-dx * (0.5 * v.nx - 0.5), -dy * (0.5 * v.ny - 0.5), 0.0};
    return s;
}

// Parallel view along +i: eye x = j, eye y = k, pixel (px, py) on voxel row (j, k).
ViewSpec view_along_i(const Volume& v) {
    ViewSpec s;
    s.width = v.ny;
    s.height = v.nz;
    s.pixel_size = 1.0;
    Affine3 a;
    a.linear = Mat3{};
    a.linear.m[0][1] = 1.0;
    a.linear.m[1][2] = 1.0;
    a.linear.m[2][0] = 1.0;
    a.offset = {-(0.5 * v.ny - 0.5), -(0.5 * v.nz - 0.5), 0.0};
    s.index_to_eye = a;
    return s;
}

// Parallel view along +axis `a` (0: i, 1: j, 2: k) with eye x, y on the axes a + 1, a + 2
// (cyclic, so the frame stays right-handed) and pixel centres on voxel centres. The eye plane
// sits at index `phase` along a, so samples lie at phase + m * step.
ViewSpec view_along(const Volume& v, int a, double phase = 0.0) {
    const int n[3] = {v.nx, v.ny, v.nz};
    const int u = (a + 1) % 3, w = (a + 2) % 3;
    ViewSpec s;
    s.width = n[u];
    s.height = n[w];
    s.pixel_size = 1.0;
    s.index_to_eye.linear = Mat3{};
    s.index_to_eye.linear.m[0][u] = 1.0;
    s.index_to_eye.linear.m[1][w] = 1.0;
    s.index_to_eye.linear.m[2][a] = 1.0;
    s.index_to_eye.offset = {-(0.5 * n[u] - 0.5), -(0.5 * n[w] - 0.5), -phase};
    return s;
}

// An oblique view of the volume's centre, rotated by (yaw, pitch), parallel or perspective.
ViewSpec oblique_view(const Volume& v, double yaw, double pitch, bool perspective, int size) {
    const double cy = std::cos(yaw), sy = std::sin(yaw), cp = std::cos(pitch), sp = std::sin(pitch);
    Mat3 ry = Mat3::identity(), rx = Mat3::identity();
    ry.m[0][0] = cy, ry.m[0][2] = sy, ry.m[2][0] = -sy, ry.m[2][2] = cy;
    rx.m[1][1] = cp, rx.m[1][2] = -sp, rx.m[2][1] = sp, rx.m[2][2] = cp;
    const Mat3 r = rx * ry;
    const Vec3 c{0.5 * (v.nx - 1), 0.5 * (v.ny - 1), 0.5 * (v.nz - 1)};
    const double radius = length(c);
    ViewSpec s;
    s.width = s.height = size;
    s.index_to_eye.linear = r;
    s.index_to_eye.offset = Vec3{0, 0, 3 * radius} - r * c;
    s.projection = perspective ? Projection::perspective : Projection::parallel;
    s.pixel_size = 2.0 * radius / size;
    s.focal = 0.5 * size / std::tan(0.5 * 0.6);
    return s;
}

RenderParams unshaded(Mode mode = Mode::composite) {
    RenderParams p;
    p.mode = mode;
    p.lighting.enabled = false;
    p.max_ray_opacity = 1.0;
    return p;
}

std::vector<float> render(RayCaster& rc, const ViewSpec& v, const RenderParams& p) {
    std::vector<float> img(4 * static_cast<std::size_t>(v.width) * v.height, -1.0f);
    rc.render(v, p, img.data());
    return img;
}

bool same(const std::vector<float>& a, const std::vector<float>& b) {
    return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

// Anisotropic spacing with an uncorrected tilt's shear.
Affine3 tilted_scaling() {
    Affine3 a = scaling(0.7, 1.1, 2.5);
    a.linear.m[0][2] = 0.4;
    return a;
}

// An n[0] x n[1] x n[2] volume of pseudo-random values masked by `mask`.
Volume random_volume(const int n[3], std::uint32_t& seed, std::uint16_t mask) {
    Volume v(n[0], n[1], n[2]);
    for (auto& x : v.q) {
        seed = seed * 1664525u + 1013904223u;
        x = static_cast<std::uint16_t>((seed >> 16) & mask);
    }
    return v;
}

// A smooth blob with some structure, for oblique views.
Volume blob(int n) {
    Volume v(n, n + 3, n - 5);
    for (int k = 0; k < v.nz; ++k)
        for (int j = 0; j < v.ny; ++j)
            for (int i = 0; i < v.nx; ++i) {
                const double x = (i - 0.5 * v.nx) / v.nx, y = (j - 0.4 * v.ny) / v.ny,
                             z = (k - 0.5 * v.nz) / v.nz;
                const double r = std::sqrt(x * x + y * y + z * z);
                double val = r < 0.4 ? 600 + 300 * std::sin(12 * x) * std::cos(9 * z) : 0;
                if (r < 0.15) val = 1500;
                v.at(i, j, k) = static_cast<std::uint16_t>(std::max(0.0, val));
            }
    return v;
}

void test_slab_transmittance() {
    // A uniform volume viewed head-on: every pixel sees nz samples of opacity a.
    Volume v(8, 6, 20, 100);
    RayCaster rc(v.grid(), scaling(1, 1, 1), 1.0);
    const float a = 0.1f;
    rc.set_transfer(constant_table(a));
    auto img = render(rc, view_along_k(v), unshaded());
    const double expect = 1.0 - std::pow(1.0 - a, 20);
    for (std::size_t p = 0; p < img.size() / 4; ++p) {
        CHECK_NEAR(img[4 * p + 3], expect, 1e-5);
        CHECK_NEAR(img[4 * p + 0], 0.5 * expect, 1e-5);  // premultiplied colour
    }
    // Half the step: 39 samples of corrected opacity, i.e. 19.5 reference lengths.
    RenderParams half = unshaded();
    half.step = 0.5;
    img = render(rc, view_along_k(v), half);
    CHECK_NEAR(img[3], 1.0 - std::pow(1.0 - a, 19.5), 1e-5);

    // Anisotropic: dz = 2 mm, reference 1 mm, step 1 mm -> samples every half slice.
    RayCaster aniso(v.grid(), scaling(1, 1, 2), 1.0);
    aniso.set_transfer(constant_table(a));
    img = render(aniso, view_along_k(v, 1, 1, 2), unshaded());
    CHECK_NEAR(img[4 * 7 + 3], 1.0 - std::pow(1.0 - a, 39), 1e-5);

    // A slab of L = 10 slices inside air, with a ramp table (exact at voxel centres).
    Volume s(9, 10, 24, 0);
    for (int k = 7; k < 17; ++k)
        for (int j = 0; j < s.ny; ++j)
            for (int i = 0; i < s.nx; ++i) s.at(i, j, k) = 100;
    RayCaster slab(s.grid(), scaling(1, 1, 1), 1.0);
    slab.set_transfer(table(2, 100.0, 1.0, [&](double q, float* o) {
        o[0] = o[1] = o[2] = 1.0f;
        o[3] = static_cast<float>(0.2 * q / 100.0);
    }));
    RenderParams p = unshaded();
    auto skip = render(slab, view_along_k(s), p);
    p.empty_space_skipping = false;
    auto full = render(slab, view_along_k(s), p);
    CHECK(same(skip, full));
    CHECK_NEAR(skip[4 * 20 + 3], 1.0 - std::pow(0.8, 10), 1e-5);
}

void test_one_voxel_slab() {
    // A single slice is a slab one voxel thick: the box along a one-voxel axis is
    // [-0.5, 0.5] (raycast.hpp), so head-on it has alpha 1 - (1 - a)^1, one reference length.
    const float a = 0.5f;
    for (int axis = 0; axis < 3; ++axis) {
        Volume v(axis == 0 ? 1 : 16, axis == 1 ? 1 : 16, axis == 2 ? 1 : 16, 100);
        RayCaster rc(v.grid(), scaling(1, 1, 1), 1.0);
        rc.set_transfer(constant_table(a));
        // Lattice phases that put exactly 1 / step samples inside: exactly one length.
        RenderParams p = unshaded();
        auto img = render(rc, view_along(v, axis, 0.0), p);
        CHECK_NEAR(img[4 * 40 + 3], a, 1e-6);
        CHECK_NEAR(img[4 * 40 + 0], 0.5 * a, 1e-6);
        p.step = 0.5;
        img = render(rc, view_along(v, axis, -0.25), p);
        CHECK_NEAR(img[4 * 40 + 3], a, 1e-6);
        // Any step and phase: the lattice covers the slab to within one step either way, and
        // every pixel sees the slab (the picture does not depend on skipping).
        for (double step : {1.0, 0.5, 0.37}) {
            for (double phase : {0.0, 0.1, 0.3, -0.45}) {
                p.step = step;
                p.empty_space_skipping = true;
                img = render(rc, view_along(v, axis, phase), p);
                p.empty_space_skipping = false;
                CHECK(same(img, render(rc, view_along(v, axis, phase), p)));
                const double lo = 1.0 - std::pow(1.0 - a, 1.0 - step);
                const double hi = 1.0 - std::pow(1.0 - a, 1.0 + step);
                for (std::size_t px = 0; px < img.size() / 4; ++px) {
                    CHECK(img[4 * px + 3] >= lo - 1e-6 && img[4 * px + 3] <= hi + 1e-6);
                }
            }
        }
        // MIP of a single slice is the slice.
        img = render(rc, view_along(v, axis), unshaded(Mode::mip));
        CHECK_NEAR(img[4 * 40 + 3], a, 1e-6);
    }
    // A single voxel, seen obliquely, is not empty either.
    Volume one(1, 1, 1, 100);
    RayCaster rc(one.grid(), scaling(1, 1, 1), 1.0);
    rc.set_transfer(constant_table(a));
    RenderParams p = unshaded();
    p.step = 0.1;
    ViewSpec view = oblique_view(Volume(3, 3, 3), 0.3, 0.2, false, 5);
    view.index_to_eye.offset = Vec3{0, 0, 3};
    view.pixel_size = 0.2;
    auto img = render(rc, view, p);
    CHECK(img[4 * 12 + 3] > 0.4f);
}

void test_projections_along_axes() {
    // MIP and MinIP of an axis-aligned parallel view equal the array's extremum along the
    // axis, classified afterwards (alpha = q / 1000 here).
    Volume v(13, 11, 9);
    std::uint32_t state = 12345;
    for (auto& x : v.q) {
        state = state * 1664525u + 1013904223u;
        x = static_cast<std::uint16_t>((state >> 8) % 1000);
    }
    RayCaster rc(v.grid(), scaling(1, 1, 1), 1.0);
    rc.set_transfer(table(1001, 1000.0, 1.0, [&](double q, float* o) {
        o[0] = static_cast<float>(q / 1000), o[1] = 0.5f, o[2] = 0.25f;
        o[3] = static_cast<float>(q / 1000);
    }));
    for (bool skipping : {true, false}) {
        for (Mode mode : {Mode::mip, Mode::minip}) {
            RenderParams p = unshaded(mode);
            p.empty_space_skipping = skipping;
            const bool mx = mode == Mode::mip;
            auto img = render(rc, view_along_k(v), p);
            for (int j = 0; j < v.ny; ++j)
                for (int i = 0; i < v.nx; ++i) {
                    int e = mx ? 0 : 65535;
                    for (int k = 0; k < v.nz; ++k) e = mx ? std::max<int>(e, v.at(i, j, k)) : std::min<int>(e, v.at(i, j, k));
                    const float* px = &img[4 * (j * v.nx + i)];
                    CHECK_NEAR(px[3], e / 1000.0, 1e-5);
                    CHECK_NEAR(px[0], (e / 1000.0) * (e / 1000.0), 1e-5);
                }
            img = render(rc, view_along_i(v), p);
            for (int k = 0; k < v.nz; ++k)
                for (int j = 0; j < v.ny; ++j) {
                    int e = mx ? 0 : 65535;
                    for (int i = 0; i < v.nx; ++i) e = mx ? std::max<int>(e, v.at(i, j, k)) : std::min<int>(e, v.at(i, j, k));
                    CHECK_NEAR(img[4 * (k * v.ny + j) + 3], e / 1000.0, 1e-5);
                }
        }
    }
    // Average: the mean along the axis, classified.
    auto img = render(rc, view_along_k(v), unshaded(Mode::average));
    double sum = 0;
    for (int k = 0; k < v.nz; ++k) sum += v.at(3, 4, 0 + k);
    CHECK_NEAR(img[4 * (4 * v.nx + 3) + 3], sum / v.nz / 1000.0, 1e-4);

    // A perspective ray from outside straight down the k axis of a uniform volume.
    Volume u(9, 9, 16, 100);
    RayCaster ru(u.grid(), scaling(1, 1, 1), 1.0);
    ru.set_transfer(constant_table(0.05f));
    ViewSpec persp;
    persp.projection = Projection::perspective;
    persp.width = persp.height = 3;
    persp.focal = 10.0;
    persp.index_to_eye.offset = {-4.0, -4.0, 5.0};  // the eye 5 mm before slice 0, on axis
    auto pimg = render(ru, persp, unshaded());
    CHECK_NEAR(pimg[4 * 4 + 3], 1.0 - std::pow(0.95, 16), 1e-5);
}

void test_clipping() {
    Volume v(8, 8, 20, 100);
    RayCaster rc(v.grid(), scaling(1, 1, 1), 1.0);
    const float a = 0.1f;
    rc.set_transfer(constant_table(a));
    RenderParams p = unshaded();
    p.clip_planes.push_back({0, 0, 1, -5});  // keep k >= 5: 15 samples
    auto img = render(rc, view_along_k(v), p);
    CHECK_NEAR(img[3], 1.0 - std::pow(1.0 - a, 15), 1e-5);
    p.clip_planes.push_back({0, 0, -1, 8});  // and k <= 8: 4 samples
    img = render(rc, view_along_k(v), p);
    CHECK_NEAR(img[3], 1.0 - std::pow(1.0 - a, 4), 1e-5);
    p.clip_planes = {{0, 0, 1, -100}};  // everything removed
    img = render(rc, view_along_k(v), p);
    CHECK(img[3] == 0.0f);
    p.clip_planes.clear();
    p.crop = {-1e30, 1e30, -1e30, 1e30, 2, 6};  // 5 samples
    img = render(rc, view_along_k(v), p);
    CHECK_NEAR(img[3], 1.0 - std::pow(1.0 - a, 5), 1e-5);
    p.crop = {3, 1, -1e30, 1e30, -1e30, 1e30};  // empty box
    img = render(rc, view_along_k(v), p);
    CHECK(img[0] == 0.0f && img[3] == 0.0f);
}

void test_isosurface() {
    // q = 10 k: the threshold 25 is crossed between slices 2 and 3.
    Volume v(6, 5, 10);
    for (int k = 0; k < v.nz; ++k)
        for (int j = 0; j < v.ny; ++j)
            for (int i = 0; i < v.nx; ++i) v.at(i, j, k) = static_cast<std::uint16_t>(10 * k);
    RayCaster rc(v.grid(), scaling(1, 1, 1), 1.0);
    rc.set_transfer(table(2, 100.0, 1.0, [&](double, float* o) { o[0] = 0.2f, o[1] = 0.4f, o[2] = 0.6f, o[3] = 0.0f; }));
    RenderParams p = unshaded(Mode::isosurface);
    p.iso_value = 25.0f;
    auto img = render(rc, view_along_k(v), p);
    CHECK_NEAR(img[0], 0.2, 1e-6);
    CHECK_NEAR(img[2], 0.6, 1e-6);
    CHECK(img[3] == 1.0f);
    p.iso_value = 95.0f;  // never reached
    img = render(rc, view_along_k(v), p);
    CHECK(img[3] == 0.0f);
    // Shaded: the gradient is along k, the default headlight along -z: ka + kd + ks.
    p.iso_value = 25.0f;
    p.lighting.enabled = true;
    p.lighting.to_light = {0, 0, -1};
    p.lighting.to_viewer = {0, 0, -1};
    img = render(rc, view_along_k(v), p);
    CHECK_NEAR(img[4 * 7 + 0], 0.2 * (0.2 + 0.7) + 0.3, 1e-4);
    RenderParams off = p;
    off.empty_space_skipping = false;
    CHECK(same(img, render(rc, view_along_k(v), off)));
}

void test_determinism_and_skipping() {
    // Any thread count and skipping on or off give bit-identical images.
    Volume v = blob(37);
    RayCaster rc(v.grid(), scaling(0.8, 0.8, 1.7), 2.0);
    TransferTable t = table(256, 1600.0, 0.8, [&](double q, float* o) {
        o[0] = static_cast<float>(q / 1600), o[1] = 0.7f, o[2] = static_cast<float>(1 - q / 1600);
        o[3] = q < 500 ? 0.0f : static_cast<float>(std::min(1.0, (q - 500) / 1000));
    });
    std::vector<float> gop = {0.2f, 1.0f, 1.0f};
    t.set_gradient_opacity(gop.data(), 3, 400.0);
    rc.set_transfer(t);
    for (bool persp : {false, true}) {
        const ViewSpec view = oblique_view(v, 0.7, -0.4, persp, 45);
        for (Mode mode : {Mode::composite, Mode::mip, Mode::minip, Mode::average, Mode::isosurface}) {
            RenderParams p;
            p.mode = mode;
            p.step = 0.6;
            p.iso_value = 700.0f;
            p.threads = 1;
            const auto ref = render(rc, view, p);
            for (int threads : {2, 3, 7}) {
                p.threads = threads;
                CHECK(same(ref, render(rc, view, p)));
            }
            p.empty_space_skipping = false;
            CHECK(same(ref, render(rc, view, p)));
            // The image is not trivially empty (MinIP is: every ray also crosses air).
            double alpha = 0;
            for (std::size_t n = 3; n < ref.size(); n += 4) alpha += ref[n];
            CHECK(mode == Mode::minip ? alpha == 0.0 : alpha > 1.0);
            // render_pixel reproduces one pixel.
            p.empty_space_skipping = true;
            float px[4];
            rc.render_pixel(view, p, 20, 23, px);
            CHECK(std::memcmp(px, &ref[4 * (23 * 45 + 20)], sizeof px) == 0);
        }
    }
    // The (q, gx, gy, gz) records of the gradient-opacity composite frames (8 bytes a voxel)
    // and the value-normal records of the shaded isosurfaces (4 bytes).
    CHECK(rc.gradient_bytes() == 12 * v.q.size());
    CHECK(rc.memory_bytes() > rc.gradient_bytes());
}

void test_visibility_cache_follows_the_table_mode_and_threshold() {
    // The block visibility is kept across frames: every change that alters it (a new table,
    // composite <-> isosurface, another iso value) must give the image a fresh caster gives.
    Volume v = blob(29);
    auto ramp = [](double lo) {
        return table(64, 1600.0, 1.0, [=](double q, float* o) {
            o[0] = o[1] = o[2] = 0.8f;
            o[3] = q < lo ? 0.0f : 0.3f;
        });
    };
    struct Step {
        double table_lo;  // which table
        Mode mode;
        float iso;
    };
    // Each step needs blocks the one before did not: a stale cache would lose them.
    const Step steps[] = {{1300, Mode::composite, 0},  {1300, Mode::isosurface, 1400},
                          {1300, Mode::isosurface, 700}, {1300, Mode::composite, 0},
                          {100, Mode::composite, 0},   {100, Mode::composite, 0},
                          {500, Mode::isosurface, 1400}, {500, Mode::composite, 0}};
    RayCaster kept(v.grid(), scaling(1, 1, 1), 1.0);
    const ViewSpec view = oblique_view(v, 0.4, 0.3, false, 31);
    double last_lo = -1;
    for (const Step& st : steps) {
        if (st.table_lo != last_lo) kept.set_transfer(ramp(st.table_lo));
        last_lo = st.table_lo;
        RenderParams p = unshaded(st.mode);
        p.iso_value = st.iso;
        RayCaster fresh(v.grid(), scaling(1, 1, 1), 1.0);
        fresh.set_transfer(ramp(st.table_lo));
        const auto want = render(fresh, view, p);
        CHECK(same(render(kept, view, p), want));
        p.empty_space_skipping = false;
        CHECK(same(render(kept, view, p), want));
    }
}

void test_bad_parameters() {
    Volume v(4, 4, 4, 10);
    CHECK_THROWS(VolumeError, RayCaster(VolumeGrid{nullptr, 4, 4, 4}, Affine3{}, 1.0));
    CHECK_THROWS(VolumeError, RayCaster(VolumeGrid{v.q.data(), 0, 4, 4}, Affine3{}, 1.0));
    CHECK_THROWS(VolumeError, RayCaster(v.grid(), scaling(1, 0, 1), 1.0));
    CHECK_THROWS(ParameterError, set_packet_lanes(4));
    CHECK_THROWS(ParameterError, set_packet_lanes(-1));
    CHECK_THROWS(ParameterError, RayCaster(v.grid(), Affine3{}, -1.0));
    CHECK_THROWS(ParameterError, RayCaster(v.grid(), Affine3{}, std::nan("")));

    RayCaster rc(v.grid(), Affine3{}, 1.0);
    std::vector<float> img(4 * 16);
    const ViewSpec good = view_along_k(v);
    CHECK_THROWS(RenderError, rc.render(good, RenderParams{}, img.data()));  // no table yet
    rc.set_transfer(constant_table(0.5f));
    rc.render(good, RenderParams{}, img.data());
    CHECK_THROWS(ParameterError, rc.render(good, RenderParams{}, nullptr));

    ViewSpec bad = good;
    bad.width = 0;
    CHECK_THROWS(ParameterError, rc.render(bad, RenderParams{}, img.data()));
    bad = good;
    bad.height = 100000;
    CHECK_THROWS(ParameterError, rc.render(bad, RenderParams{}, img.data()));
    bad = good;
    bad.index_to_eye.linear = Mat3{};
    CHECK_THROWS(ParameterError, rc.render(bad, RenderParams{}, img.data()));
    bad = good;
    bad.index_to_eye.offset.x = std::nan("");
    CHECK_THROWS(ParameterError, rc.render(bad, RenderParams{}, img.data()));
    bad = good;
    bad.pixel_size = 0;
    CHECK_THROWS(ParameterError, rc.render(bad, RenderParams{}, img.data()));
    bad = good;
    bad.projection = Projection::perspective;
    bad.focal = -1;
    CHECK_THROWS(ParameterError, rc.render(bad, RenderParams{}, img.data()));

    auto with = [&](auto change) {
        RenderParams p;
        change(p);
        rc.render(good, p, img.data());
    };
    CHECK_THROWS(ParameterError, with([](RenderParams& p) { p.step = 0; }));
    CHECK_THROWS(ParameterError, with([](RenderParams& p) { p.step = std::nan(""); }));
    CHECK_THROWS(ParameterError, with([](RenderParams& p) { p.step = 1e-12; }));
    CHECK_THROWS(ParameterError, with([](RenderParams& p) { p.max_ray_opacity = 0; }));
    CHECK_THROWS(ParameterError, with([](RenderParams& p) { p.max_ray_opacity = 1.5; }));
    CHECK_THROWS(ParameterError, with([](RenderParams& p) { p.background[1] = 2.0f; }));
    CHECK_THROWS(ParameterError, with([](RenderParams& p) { p.iso_value = INFINITY; }));
    CHECK_THROWS(ParameterError, with([](RenderParams& p) { p.crop[0] = std::nan(""); }));
    CHECK_THROWS(ParameterError, with([](RenderParams& p) { p.clip_planes = {{0, 0, 0, 1}}; }));
    CHECK_THROWS(ParameterError, with([](RenderParams& p) { p.lighting.ambient = -1; }));
    CHECK_THROWS(ParameterError, with([](RenderParams& p) { p.lighting.to_light = {0, 0, 0}; }));
    CHECK_THROWS(ParameterError, parse_mode("volume"));
    float px[4];
    CHECK_THROWS(ParameterError, rc.render_pixel(good, RenderParams{}, 4, 0, px));
    CHECK_THROWS(ParameterError, rc.set_transfer(TransferTable{}));
}

}  // namespace

void test_gradient_records() {
    // The ray caster's (q, gx, gy, gz) records hold the volume's value bits and exactly the
    // gradient field's components (the vectorized and scalar paths agree), and both match
    // central differences (one-sided at the borders) mapped by L^-T, to within a count.
    const int sizes[][3] = {{1, 1, 1}, {2, 3, 1}, {3, 1, 4}, {5, 4, 3}, {17, 6, 5}};
    const Affine3 a = tilted_scaling();
    std::uint32_t seed = 12345;
    for (const auto& n : sizes) {
        Volume v = random_volume(n, seed, 0xFFFF);  // the full uint16 range
        const GradientField g3 = compute_gradients(v.grid(), a.linear, 1.0, 2);
        const GradientField g4 = compute_gradients(v.grid(), a.linear, 1.0, 2, true);
        CHECK(g3.components == 3 && g4.components == 4);
        CHECK(g3.scale == g4.scale && g3.max_magnitude == g4.max_magnitude);
        const Mat3 m = a.linear.inverse().transposed();
        float largest = 0.0f;
        for (int k = 0; k < v.nz; ++k)
            for (int j = 0; j < v.ny; ++j)
                for (int i = 0; i < v.nx; ++i) {
                    const std::size_t idx = (static_cast<std::size_t>(k) * v.ny + j) * v.nx + i;
                    CHECK(static_cast<std::uint16_t>(g4.at(idx)[0]) == v.q[idx]);
                    auto diff = [&](int axis) {
                        int lo[3] = {i, j, k}, hi[3] = {i, j, k};
                        const int len = axis == 0 ? v.nx : (axis == 1 ? v.ny : v.nz);
                        lo[axis] = std::max(lo[axis] - 1, 0);
                        hi[axis] = std::min(hi[axis] + 1, len - 1);
                        const double span = hi[axis] - lo[axis];
                        if (span == 0) return 0.0;
                        return (double(v.at(hi[0], hi[1], hi[2])) - v.at(lo[0], lo[1], lo[2])) / span;
                    };
                    const double d[3] = {diff(0), diff(1), diff(2)};
                    for (int r = 0; r < 3; ++r) {
                        CHECK(g4.at(idx)[1 + r] == g3.at(idx)[r]);
                        const double ref = m.m[r][0] * d[0] + m.m[r][1] * d[1] + m.m[r][2] * d[2];
                        CHECK(std::fabs(g3.at(idx)[r] * g3.scale - ref) <= 1.01 * g3.scale);
                    }
                    const double len2 = std::pow(g3.at(idx)[0] * g3.scale, 2) +
                                        std::pow(g3.at(idx)[1] * g3.scale, 2) +
                                        std::pow(g3.at(idx)[2] * g3.scale, 2);
                    largest = std::max(largest, static_cast<float>(std::sqrt(len2)));
                }
        CHECK(std::fabs(g3.max_magnitude - largest) <= 2.0f * g3.scale + 1e-3f * largest);
    }
}

void test_packed_gradient_records() {
    // The packed records (gradient.hpp) hold the value's 12 bits, the direction code of the
    // scalar packed_direction_code and the gradient of compute_gradients to within the
    // encoding's steps (direction about 1.4 degrees apart,
    // length an eighth of an octave), the same for any thread count; axis-aligned gradients
    // keep their direction exactly; zero gradients decode to zero; values above 4095 are
    // refused, and a caster on such a volume shades from the 8-byte records instead.
    const int sizes[][3] = {{1, 1, 1}, {2, 3, 1}, {3, 1, 4}, {5, 4, 3}, {17, 6, 5}, {33, 9, 7}};
    const Affine3 a = tilted_scaling();
    std::uint32_t seed = 777;
    for (const auto& n : sizes) {
        Volume v = random_volume(n, seed, 0xFFF);  // 12-bit values
        if (n[0] == 17) std::fill(v.q.begin(), v.q.begin() + 40, std::uint16_t{100});  // flat
        const PackedGradientField p1 = compute_packed_gradients(v.grid(), a.linear, 1.0, 1);
        const PackedGradientField p3 = compute_packed_gradients(v.grid(), a.linear, 1.0, 3);
        CHECK(p1.bytes() == 4 * v.q.size() && p1.scale == p3.scale);
        CHECK(std::memcmp(p1.r.data(), p3.r.data(), p1.bytes()) == 0);
        // Every direction code is packed_direction_code of the voxel's float gradient (on
        // CPUs with AVX2 the records come from the eight-wide encoder: the same operations).
        const GradientSetup setup = gradient_setup(v.grid(), a.linear, 1.0, 1);
        for_each_gradient(v.grid(), setup.m, 1, [&](int, std::size_t first, const float* gx,
                                                   const float* gy, const float* gz) {
            for (int i = 0; i < v.nx; ++i) {
                const std::uint32_t w = p1.r[first + i];
                if ((w >> 26) == 0) continue;  // no gradient
                CHECK(((w >> 12) & 0x3FFFu) == packed_direction_code(gx[i], gy[i], gz[i]));
            }
        });
        const GradientField g = compute_gradients(v.grid(), a.linear, 1.0, 1);
        for (std::size_t idx = 0; idx < v.q.size(); ++idx) {
            const std::uint32_t w = p1.r[idx];
            CHECK((w & 0xFFFu) == v.q[idx]);
            float d[3];
            decode_packed_gradient(w, d);
            double e[3], len2 = 0.0, err2 = 0.0;
            for (int r = 0; r < 3; ++r) {
                e[r] = static_cast<double>(g.at(idx)[r]) * g.scale;
                len2 += e[r] * e[r];
            }
            if (len2 == 0.0 && g.max_magnitude > 0.0f) {
                // A flat neighbourhood (the int16 quantization keeps exact zeros).
                CHECK((w >> 26) == 0 && d[0] == 0.0f && d[1] == 0.0f && d[2] == 0.0f);
                continue;
            }
            // Above the clamped bottom level (2^-7.75 of the largest): within 1.4 degrees
            // and 2^(1/16) in length, plus the int16 reference's own rounding.
            if (std::sqrt(len2) < g.max_magnitude / 200.0) continue;
            for (int r = 0; r < 3; ++r) err2 += std::pow(d[r] * p1.scale - e[r], 2);
            CHECK(std::sqrt(err2) <= 0.07 * std::sqrt(len2) + 2.0 * g.scale);
        }
    }
    // A ramp along each axis (identity affine): the direction is the axis, exactly.
    for (int axis = 0; axis < 3; ++axis) {
        Volume v(6, 6, 6);
        for (int k = 0; k < 6; ++k)
            for (int j = 0; j < 6; ++j)
                for (int i = 0; i < 6; ++i) {
                    const int c[3] = {i, j, k};
                    v.at(i, j, k) = static_cast<std::uint16_t>(300 - 40 * c[axis]);
                }
        const PackedGradientField p = compute_packed_gradients(v.grid(), scaling(1, 1, 1).linear, 1.0, 2);
        float d[3];
        decode_packed_gradient(p.r[(2 * 6 + 3) * 6 + 2], d);
        for (int r = 0; r < 3; ++r) CHECK(r == axis ? d[r] * p.scale < -39.0f : d[r] == 0.0f);
        CHECK_NEAR(d[axis] * p.scale, -40.0, 40.0 * 0.045);
    }
    // Values above 4095: no packed records; shaded frames read the (q, gx, gy, gz) records.
    Volume wide = blob(21);
    for (auto& x : wide.q) x = static_cast<std::uint16_t>(x * 3);
    CHECK_THROWS(ParameterError, compute_packed_gradients(wide.grid(), scaling(1, 1, 1).linear, 1.0, 1));
    RayCaster rc(wide.grid(), scaling(1, 1, 1), 1.0);
    rc.set_transfer(table(64, 4500.0, 1.0, [](double q, float* o) {
        o[0] = o[1] = o[2] = 0.8f;
        o[3] = q > 2000 ? 0.5f : 0.0f;
    }));
    RenderParams shaded;
    const auto img = render(rc, oblique_view(wide, 0.4, 0.3, false, 24), shaded);
    double alpha = 0.0;
    for (std::size_t i = 3; i < img.size(); i += 4) alpha += img[i];
    CHECK(alpha > 1.0);
    CHECK(rc.gradient_bytes() == 8 * wide.q.size());
}

void test_ray_intervals_never_cut_a_visible_sample() {
    // Parallel frames start and end each ray at the interval of its boundary blocks. A few
    // single voxels and a solid box in air, seen from many directions, with steps above and
    // below a voxel, crop boxes and clip planes through the box (rays that start or end
    // inside visible blocks), anisotropic spacing, large and small images: skipping must
    // give the image of no skipping, bit for bit, with some pixels visible and some rays
    // missing everything.
    Volume v(29, 23, 17);
    for (int k = 9; k < 15; ++k)
        for (int j = 4; j < 12; ++j)
            for (int i = 6; i < 20; ++i) v.at(i, j, k) = 900;
    const int dots[][3] = {{0, 0, 0}, {28, 22, 16}, {3, 17, 2}, {4, 4, 4}, {15, 19, 8}, {27, 1, 13}};
    for (const auto& d : dots) v.at(d[0], d[1], d[2]) = 1200;
    for (const auto& spacing : {Vec3{1, 1, 1}, Vec3{0.6, 0.6, 2.5}}) {
        RayCaster rc(v.grid(), scaling(spacing.x, spacing.y, spacing.z), 1.0);
        rc.set_transfer(table(64, 1600.0, 1.0, [](double q, float* o) {
            o[0] = 0.9f, o[1] = 0.6f, o[2] = 0.3f;
            o[3] = q < 800 ? 0.0f : 0.3f;
        }));
        int visible = 0, empty = 0;
        for (int view_i = 0; view_i < 12; ++view_i) {
            // Odd views small in the image: boxes of twice as many blocks.
            const ViewSpec view = oblique_view(v, 0.55 * view_i, 0.9 * std::sin(1.3 * view_i), false,
                                               view_i % 2 ? 13 : 41);
            for (Mode mode : {Mode::composite, Mode::isosurface}) {
                for (int cut = 0; cut < 3; ++cut) {
                    RenderParams p = unshaded(mode);
                    p.lighting.enabled = view_i % 2 == 0;
                    p.iso_value = 1000.0f;
                    p.step = view_i % 3 == 0 ? 2.3 : (view_i % 3 == 1 ? 0.7 : 0.31);
                    p.threads = 1 + view_i % 3;
                    if (cut == 1) p.crop = {-1e30, 12.5, -1e30, 1e30, 10.2, 1e30};
                    if (cut == 2) p.clip_planes.push_back({0.3, -0.5, 0.8, -6.0});
                    const auto skip = render(rc, view, p);
                    p.empty_space_skipping = false;
                    CHECK(same(skip, render(rc, view, p)));
                    for (std::size_t n = 3; n < skip.size(); n += 4) (skip[n] > 0 ? visible : empty)++;
                }
            }
        }
        CHECK(visible > 500 && empty > 500);
    }
}

// set_packet_lanes for a scope (restored however the scope ends).
struct LanesGuard {
    int before;
    explicit LanesGuard(int lanes) : before(set_packet_lanes(lanes)) {}
    ~LanesGuard() { set_packet_lanes(before); }
    LanesGuard(const LanesGuard&) = delete;
    LanesGuard& operator=(const LanesGuard&) = delete;
};

void test_packets_equal_single_rays() {
    // Composite, MIP and MinIP frames march packets of 8 rays (4 x 2 pixels) on CPUs with
    // AVX2, or of 16 (4 x 4) on CPUs with AVX-512; render_pixel marches one ray alone. Both
    // packet widths, where the CPU has them, must agree with it bit for bit on every pixel
    // (the test says which widths it ran): shaded and unshaded, parallel and perspective, skipping on and off, steps above and
    // below a voxel, crop boxes and clip planes, early termination, image sizes that are not
    // multiples of the packet, anisotropic spacing, a one-voxel-thick axis, scattered voxels
    // in air seen from far (pixels blocks apart, so the packet's lanes skip apart), gradient
    // opacity, and values above 4095 (the packed records' limit: the 8-byte records).
    Volume v = blob(31);
    Volume thin(23, 1, 19);
    for (int k = 0; k < thin.nz; ++k)
        for (int i = 0; i < thin.nx; ++i) thin.at(i, 0, k) = static_cast<std::uint16_t>(40 * (i + k));
    Volume dots(41, 37, 33);
    for (int n = 0; n < 40; ++n) dots.at((n * 17) % 41, (n * 23 + 5) % 37, (n * 13 + 2) % 33) = 1500;
    Volume wide = blob(23);  // values above 4095: shaded from the 8-byte records
    for (auto& x : wide.q) x = static_cast<std::uint16_t>(x * 3);
    int visible = 0, checked = 0;
    for (int vol = 0; vol < 4; ++vol) {
        const Volume& data = vol == 0 ? v : (vol == 1 ? thin : (vol == 2 ? dots : wide));
        RayCaster rc(data.grid(), vol == 1 ? scaling(1.0, 2.0, 1.0) : scaling(0.7, 0.7, 1.9), 2.0);
        TransferTable t = table(128, 1600.0, 0.7, [&](double q, float* o) {
            o[0] = static_cast<float>(q / 1600), o[1] = 0.6f, o[2] = static_cast<float>(1 - q / 1600);
            o[3] = q < 450 ? 0.0f : static_cast<float>(std::min(0.8, (q - 450) / 900));
        });
        for (int view_i = 0; view_i < 16; ++view_i) {
            // Views 8..15: the same with gradient opacity (factors 0 to 1 over the low
            // magnitudes, so some samples lose all their alpha and some keep it).
            if (view_i % 8 == 0) {
                TransferTable tv = t;
                const std::vector<float> factors = {0.0f, 0.3f, 1.0f, 0.7f};
                if (view_i == 8) tv.set_gradient_opacity(factors.data(), 4, 300.0);
                rc.set_transfer(tv);
            }
            const int vi = view_i % 8;
            const bool persp = vi % 4 == 3;
            const int size = vol == 2 ? (vi % 2 ? 6 : 11) : (vi % 2 ? 19 : 34);
            const ViewSpec view = oblique_view(data, 0.8 * view_i, 0.7 * std::sin(1.1 * view_i),
                                               persp, size);
            RenderParams p;
            p.lighting.enabled = vi % 3 != 1;
            p.step = vi % 3 == 0 ? 0.45 : (vi % 3 == 1 ? 1.3 : 0.8);
            p.max_ray_opacity = vi % 2 ? 0.95f : 0.6f;
            p.empty_space_skipping = vi != 5;
            p.threads = 1 + vi % 2;
            if (vi == 2) p.crop = {-1e30, 15.5, -1e30, 1e30, 4.2, 1e30};
            if (vi == 4) p.clip_planes.push_back({0.3, -0.5, 0.8, -2.0});
            for (int m = 0; m < 6; ++m) {
                // Composite, MIP and MinIP with 16 lanes, then with 8.
                const Mode modes[3] = {Mode::composite, Mode::mip, Mode::minip};
                p.mode = modes[m % 3];
                const LanesGuard lanes(m < 3 ? 16 : 8);
                const auto image = render(rc, view, p);
                for (int y = 0; y < size; ++y) {
                    for (int x = 0; x < size; ++x) {
                        float px[4];
                        rc.render_pixel(view, p, x, y, px);
                        const float* got = &image[4 * (static_cast<std::size_t>(y) * size + x)];
                        CHECK(std::memcmp(px, got, sizeof px) == 0);
                        if (m == 0) {
                            visible += got[3] > 0.0f;
                            ++checked;
                        }
                    }
                }
            }
        }
    }
    CHECK(visible > checked / 10 && visible < checked);
    // Which packet widths this CPU (and build) marched: the test is only as wide as they are.
    bool eight = false, sixteen = false;
#if defined(SHEARCAST_PACKET_DISPATCH)
    eight = cpu_has_avx2();
#if defined(SHEARCAST_AVX512_DISPATCH)
    sixteen = cpu_has_avx512();
#endif
#endif
    std::printf("packets compared with render_pixel: 8 lanes %s, 16 lanes %s\n", eight ? "yes" : "no",
                sixteen ? "yes" : "no");
}

int main() {
    test_slab_transmittance();
    test_one_voxel_slab();
    test_projections_along_axes();
    test_clipping();
    test_isosurface();
    test_determinism_and_skipping();
    test_visibility_cache_follows_the_table_mode_and_threshold();
    test_bad_parameters();
    test_gradient_records();
    test_packed_gradient_records();
    test_ray_intervals_never_cut_a_visible_sample();
    test_packets_equal_single_rays();
    return TEST_MAIN_RESULT();
}
