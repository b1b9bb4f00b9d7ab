// SPDX-License-Identifier: BSD-3-Clause
// Unit tests of the shear-warp renderer (plain asserts; run under ASan + UBSan by
// `make sanitize`): the run-length encoding decodes to the classified volume exactly,
// thread-count determinism, the analytic transmittance of axis-aligned and oblique slabs,
// typed errors for bad parameters.
#undef NDEBUG
#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstdio>
#include <vector>

#include "shearcast/error.hpp"
#include "shearcast/rle.hpp"
#include "shearcast/shear_warp.hpp"

using namespace shearcast;

namespace {

// Eye rows for a camera rotated by azimuth `az` about z and elevation `el` about x (degrees),
// centred on the volume, parallel projection with `pixel` mm per pixel.
ViewSpec make_view(const VolumeGrid& g, const Affine3& affine, double az, double el, int size,
                   double pixel, bool perspective = false) {
    const double a = az * M_PI / 180.0, e = el * M_PI / 180.0;
    Mat3 rz = Mat3::identity(), rx = Mat3::identity(), base;
    rz.m[0][0] = std::cos(a), rz.m[0][1] = -std::sin(a), rz.m[1][0] = std::sin(a), rz.m[1][1] = std::cos(a);
    rx.m[1][1] = std::cos(e), rx.m[1][2] = -std::sin(e), rx.m[2][1] = std::sin(e), rx.m[2][2] = std::cos(e);
    base.m[0][0] = 1.0, base.m[1][2] = -1.0, base.m[2][1] = 1.0;  // anterior view
    const Mat3 r = rx * base * rz;
    const Vec3 centre = affine.apply({0.5 * (g.nx - 1), 0.5 * (g.ny - 1), 0.5 * (g.nz - 1)});
    Affine3 world_to_eye;
    world_to_eye.linear = r;
    world_to_eye.offset = -1.0 * (r * centre);
    ViewSpec v;
    v.width = v.height = size;
    v.pixel_size = pixel;
    if (perspective) {
        v.projection = Projection::perspective;
        v.focal = size;
        world_to_eye.offset.z += 3.0 * size * pixel;
    }
    v.index_to_eye = world_to_eye * affine;
    return v;
}

TransferTable ramp_table(double q_max, float lo, float hi, float alpha_max) {
    std::vector<float> rgba(4 * 256);
    for (int e = 0; e < 256; ++e) {
        const float x = e / 255.0f;
        rgba[4 * e + 0] = x;
        rgba[4 * e + 1] = 0.5f;
        rgba[4 * e + 2] = 1.0f - x;
        rgba[4 * e + 3] = alpha_max * std::min(1.0f, std::max(0.0f, (x - lo) / (hi - lo)));
    }
    return TransferTable(rgba.data(), 256, q_max, 1.0);
}

void test_round_trip() {
    const int nx = 23, ny = 17, nz = 11;
    std::vector<std::uint16_t> q(static_cast<std::size_t>(nx) * ny * nz);
    for (int k = 0; k < nz; ++k)
        for (int j = 0; j < ny; ++j)
            for (int i = 0; i < nx; ++i) {
                const double r = std::hypot(std::hypot(i - 11.0, j - 8.0), (k - 5.0) * 1.7);
                q[(static_cast<std::size_t>(k) * ny + j) * nx + i] =
                    static_cast<std::uint16_t>(std::max(0.0, 1000.0 - 90.0 * r) + ((i * 7 + j * 3 + k) % 5) * 20);
            }
    const VolumeGrid g{q.data(), nx, ny, nz};
    Affine3 affine;
    affine.linear.m[0][0] = 0.8, affine.linear.m[1][1] = 0.9, affine.linear.m[2][2] = 2.5;
    affine.linear.m[1][2] = 0.3;  // an uncorrected tilt
    ShearWarp sw(g, affine, 1.0, 2);
    TransferTable t = ramp_table(1100.0, 0.3f, 0.7f, 0.8f);
    const float factors[3] = {0.2f, 1.0f, 1.0f};
    t.set_gradient_opacity(factors, 3, 200.0);
    sw.set_transfer(t);
    const std::vector<ClassifiedVoxel> dense = sw.classify_dense_volume();
    std::size_t stored = 0;
    for (const auto& v : dense) stored += v.alpha != 0;
    assert(stored > 0 && stored < dense.size());
    for (int axis = 0; axis < 3; ++axis) {
        const std::vector<ClassifiedVoxel> decoded = sw.decode_classified(axis);
        assert(decoded.size() == dense.size());
        for (std::size_t n = 0; n < dense.size(); ++n) assert(decoded[n] == dense[n]);
        assert(sw.encoding_bytes(axis) > 0);
    }
    // Without gradient opacity the renderer keeps compact records (value, normal): decoded,
    // they are the dense classification too, and the encodings take about half the memory.
    {
        const std::size_t classified_bytes = sw.encoding_bytes(0) + sw.encoding_bytes(2);
        TransferTable plain = ramp_table(1100.0, 0.3f, 0.7f, 0.8f);
        sw.set_transfer(plain);
        const std::vector<ClassifiedVoxel> plain_dense = sw.classify_dense_volume();
        for (int axis = 0; axis < 3; ++axis) {
            const std::vector<ClassifiedVoxel> decoded = sw.decode_classified(axis);
            for (std::size_t n = 0; n < plain_dense.size(); ++n) assert(decoded[n] == plain_dense[n]);
        }
        std::size_t plain_stored = 0;
        for (const auto& v : plain_dense) plain_stored += v.alpha != 0;
        assert(plain_stored >= stored);  // the gradient factors only removed opacity
        assert(sw.encoding_bytes(0) + sw.encoding_bytes(2) < classified_bytes * plain_stored / stored);
        // The records themselves: each voxel's own value and normal, in the volume's order.
        const NormalField normals = compute_normals(g, affine.linear, 1.0, 1);
        std::uint16_t q_top = 0;
        for (std::uint16_t v : q) q_top = std::max(q_top, v);
        const Classifier plain_classifier(plain, normals, q_top);
        const CompactRle z = encode_compact(g, plain_classifier, 2);
        assert(z.stored == plain_stored);
        std::size_t n = 0, checked = 0;
        for (int k = 0; k < nz; ++k) {
            const auto& slice = z.slices[static_cast<std::size_t>(k)];
            for (int j = 0; j < ny; ++j) {
                const std::uint16_t* runs = slice.row_run_data[static_cast<std::size_t>(j)];
                const CompactVoxel* rec = slice.row_voxel_data[static_cast<std::size_t>(j)];
                int i = 0;
                for (int p = 0; p < slice.row_pairs(static_cast<std::size_t>(j)); p += 2) {
                    i += runs[p];
                    for (int c = 0; c < runs[p + 1]; ++c, ++i, ++rec, ++checked) {
                        n = (static_cast<std::size_t>(k) * ny + j) * nx + i;
                        assert(rec->q == q[n] && rec->normal == normals.normal[n]);
                        assert(plain_dense[n].alpha != 0);
                    }
                }
            }
        }
        assert(checked == plain_stored);
        // With gradient opacity a voxel's opacity is not its value's: no compact records.
        const Classifier graded(t, normals, q_top);
        bool threw = false;
        try {
            encode_compact(g, graded, 1);
        } catch (const RenderError&) {
            threw = true;
        }
        assert(threw);
        sw.set_transfer(t);
    }
    // Row hulls: per voxel scanline the first stored voxel and one past the last, from the
    // dense classification (0, 0 for a row that stores none).
    {
        const NormalField normals = compute_normals(g, affine.linear, 1.0, 1);
        // The field's vector lanes give what the scalar formulas give for every voxel: the
        // index encode_normal() computes and the rounded, clamped magnitude.
        {
            const GradientSetup setup = gradient_setup(g, affine.linear, 1.0, 1);
            const float inv_scale = 1.0f / normals.magnitude_scale;
            std::size_t checked = 0;
            for_each_gradient(g, setup.m, 1, [&](int, std::size_t first, const float* gx,
                                                 const float* gy, const float* gz) {
                for (int i = 0; i < nx; ++i, ++checked) {
                    const float len = std::sqrt(gx[i] * gx[i] + gy[i] * gy[i] + gz[i] * gz[i]);
                    const float m = len * inv_scale + 0.5f;
                    assert(normals.normal[first + i] == encode_normal(gx[i], gy[i], gz[i]));
                    assert(normals.magnitude[first + i] ==
                           static_cast<std::uint16_t>(m > 65535.0f ? 65535.0f : m));
                }
            });
            assert(checked == q.size());
        }
        std::uint16_t q_top = 0;
        for (std::uint16_t v : q) q_top = std::max(q_top, v);
        const Classifier classifier(t, normals, q_top);
        auto z = std::make_shared<const ClassifiedRle>(encode_classified(g, classifier, 2));
        for (int axis = 0; axis < 3; ++axis) {
            const ClassifiedRle rle = axis == 2 ? encode_classified(g, classifier, 1)
                                                : derive_encoding(z, axis, 2);
            assert(rle.stored == stored);
            // The y encoding borrows z's rows: its own structures are the row tables only.
            if (axis == 1) assert(rle.base == z && rle.bytes() < z->bytes() / 2);
            const AxisFrame expect = AxisFrame::of(g, axis);
            for (int a = 0; a < 3; ++a) {
                assert(rle.frame.axes[a] == expect.axes[a] && rle.frame.n[a] == expect.n[a]);
            }
            const AxisFrame& f = rle.frame;
            for (int w = 0; w < f.n[2]; ++w) {
                const auto& slice = rle.slices[static_cast<std::size_t>(w)];
                assert(slice.row_hull.size() == 2 * static_cast<std::size_t>(f.n[1]));
                for (int v = 0; v < f.n[1]; ++v) {
                    int lo = -1, hi = 0;
                    for (int u = 0; u < f.n[0]; ++u) {
                        int idx[3];
                        idx[f.axes[0]] = u, idx[f.axes[1]] = v, idx[f.axes[2]] = w;
                        const std::size_t n = (static_cast<std::size_t>(idx[2]) * ny + idx[1]) * nx + idx[0];
                        if (dense[n].alpha != 0) {
                            if (lo < 0) lo = u;
                            hi = u + 1;
                        }
                    }
                    if (lo < 0) lo = 0;
                    assert(slice.row_hull[2 * static_cast<std::size_t>(v)] == lo);
                    assert(slice.row_hull[2 * static_cast<std::size_t>(v) + 1] == hi);
                }
            }
        }
    }
    // Value encodings hold the true value of every voxel they store, and store every voxel
    // within one voxel (3x3x3) of a hot one.
    for (int max = 0; max < 2; ++max) {
        const std::vector<std::uint8_t> mask = sw.value_mask(max != 0);
        for (int axis = 0; axis < 3; ++axis) {
            const std::vector<std::uint16_t> vals = sw.decode_values(axis, max != 0, 65535);
            for (std::size_t n = 0; n < q.size(); ++n) {
                assert(vals[n] == (mask[n] ? q[n] : 65535));
            }
        }
    }
    // Normal quantization: decoding a cell centre and encoding it again gives the cell.
    for (int n = 0; n < kZeroNormal; n += 37) {
        float d[3];
        decode_normal(n, d);
        assert(encode_normal(d[0], d[1], d[2]) == n);
    }
    assert(encode_normal(0.0f, 0.0f, 0.0f) == kZeroNormal);
    std::printf("round trip: %zu of %zu voxels stored\n", stored, dense.size());
}

// Cell runs (post-classification): for every kind and axis, the runs are exactly the cells a
// brute-force test over each cell's 8 corners calls visible (rle.hpp's rules), also on a
// volume with an axis of one voxel and with a table whose visible band is narrow.
void test_cell_runs() {
    const int shapes[2][3] = {{23, 17, 11}, {9, 1, 6}};
    for (const auto& shape : shapes) {
        const int nx = shape[0], ny = shape[1], nz = shape[2];
        std::vector<std::uint16_t> q(static_cast<std::size_t>(nx) * ny * nz);
        for (std::size_t n = 0; n < q.size(); ++n) q[n] = static_cast<std::uint16_t>((n * 2654435761u >> 7) % 1101);
        const std::uint16_t q_top = *std::max_element(q.begin(), q.end());
        const VolumeGrid g{q.data(), nx, ny, nz};
        for (const TransferTable& t : {ramp_table(1100.0, 0.3f, 0.7f, 0.8f), ramp_table(1100.0, 0.95f, 0.97f, 1.0f)}) {
            const VisibleRange range = visible_range(t);
            for (CellKind kind : {CellKind::composite, CellKind::mip, CellKind::minip}) {
                const CellRuns z = encode_cells(g, t, kind, q_top, 2);
                std::size_t expected_visible = 0;
                for (int axis = 0; axis < 3; ++axis) {
                    const CellRuns cells = axis == 2 ? encode_cells(g, t, kind, q_top, 1)
                                                     : derive_cells(z, g, axis, 2);
                    const AxisFrame expect = AxisFrame::of(g, axis);
                    int nc[3];
                    for (int a = 0; a < 3; ++a) {
                        assert(cells.frame.axes[a] == expect.axes[a] && cells.frame.n[a] == expect.n[a]);
                        nc[a] = std::max(expect.n[a] - 1, 1);
                        assert(cells.nc[a] == nc[a]);
                    }
                    assert(cells.slabs.size() == static_cast<std::size_t>(nc[2]));
                    std::size_t visible = 0;
                    for (int w = 0; w < nc[2]; ++w) {
                        const CellSlab& slab = cells.slabs[static_cast<std::size_t>(w)];
                        for (int v = 0; v < nc[1]; ++v) {
                            std::vector<char> on(static_cast<std::size_t>(nc[0]), 0);
                            for (std::uint32_t p = slab.row_runs[v]; p < slab.row_runs[v + 1u]; p += 2) {
                                assert(slab.runs[p] < slab.runs[p + 1u] && slab.runs[p + 1u] <= nc[0]);
                                for (int u = slab.runs[p]; u < slab.runs[p + 1u]; ++u) on[u] = 1;
                            }
                            for (int u = 0; u < nc[0]; ++u) {
                                int c[3];
                                c[expect.axes[0]] = u, c[expect.axes[1]] = v, c[expect.axes[2]] = w;
                                std::uint16_t lo = 65535, hi = 0;
                                for (int corner = 0; corner < 8; ++corner) {
                                    const int i = std::min(c[0] + (corner & 1), nx - 1);
                                    const int j = std::min(c[1] + (corner >> 1 & 1), ny - 1);
                                    const int k = std::min(c[2] + (corner >> 2), nz - 1);
                                    const std::uint16_t val = g.at(i, j, k);
                                    lo = std::min(lo, val), hi = std::max(hi, val);
                                }
                                const bool want = kind == CellKind::composite ? t.any_visible(lo, hi)
                                                  : kind == CellKind::mip     ? range.any && hi >= range.lo
                                                                              : range.any && lo <= range.hi;
                                assert(on[static_cast<std::size_t>(u)] == want);
                                visible += want;
                            }
                        }
                    }
                    assert(cells.visible == visible);
                    if (axis == 0) expected_visible = visible;
                    assert(visible == expected_visible);
                }
            }
        }
    }
}

void test_threads_and_slab() {
    // A slab of constant value between k = 4 and k = 11 in a 32^3 volume.
    const int n = 32;
    std::vector<std::uint16_t> q(static_cast<std::size_t>(n) * n * n, 0);
    for (int k = 4; k <= 11; ++k)
        for (int j = 0; j < n; ++j)
            for (int i = 0; i < n; ++i) q[(static_cast<std::size_t>(k) * n + j) * n + i] = 100;
    const VolumeGrid g{q.data(), n, n, n};
    Affine3 affine;  // 1 mm isotropic
    ShearWarp sw(g, affine, 1.0, 1);
    std::vector<float> rgba(4 * 2);
    rgba[0] = rgba[1] = rgba[2] = 1.0f, rgba[3] = 0.0f;
    rgba[4] = rgba[5] = rgba[6] = 1.0f, rgba[7] = 0.1f;
    sw.set_transfer(TransferTable(rgba.data(), 2, 100.0, 1.0));
    RenderParams p;
    p.lighting.enabled = false;
    p.max_ray_opacity = 1.0;

    // Looking along +z: the rays cross the slab's 8 voxel centres (7 mm between the first and
    // the last sample, 8 samples at 1 mm): alpha = 1 - 0.9^8. The view (elevation -90 looks
    // down the k axis).
    for (double el : {-90.0, 90.0}) {
        const ViewSpec v = make_view(g, affine, 0.0, el, 16, 1.0);
        std::vector<float> img(4 * 16 * 16);
        sw.render(v, p, img.data());
        const float a = img[4 * (8 * 16 + 8) + 3];
        std::printf("slab along z (elevation %g): alpha %.6f, expected %.6f\n", el, a,
                    1.0 - std::pow(0.9, 8));
        assert(std::fabs(a - (1.0 - std::pow(0.9, 8))) < 2e-3);
    }
    // Oblique: 30 degrees off the slab normal the path through each voxel layer is 1/cos(30)
    // mm; the opacity correction makes the transmittance 0.9^(8 / cos 30).
    {
        const ViewSpec v = make_view(g, affine, 0.0, -60.0, 16, 1.0);
        std::vector<float> img(4 * 16 * 16);
        sw.render(v, p, img.data());
        const float a = img[4 * (8 * 16 + 8) + 3];
        const double expected = 1.0 - std::pow(0.9, 8.0 / std::cos(M_PI / 6));
        std::printf("oblique slab: alpha %.6f, expected %.6f\n", a, expected);
        assert(std::fabs(a - expected) < 5e-3);
    }

    // Thread determinism: 1, 2 and 5 threads give bit-identical images, every mode, both
    // projections.
    sw.set_transfer(ramp_table(100.0, 0.2f, 0.9f, 0.3f));
    for (Mode mode : {Mode::composite, Mode::mip, Mode::minip}) {
        for (bool persp : {false, true}) {
            const ViewSpec v = make_view(g, affine, 33.0, 21.0, 40, 1.3, persp);
            std::vector<float> ref(4 * 40 * 40), img(4 * 40 * 40);
            p.mode = mode;
            p.lighting.enabled = true;
            p.max_ray_opacity = 0.95;
            p.threads = 1;
            sw.render(v, p, ref.data());
            for (int t : {2, 5}) {
                p.threads = t;
                sw.render(v, p, img.data());
                for (std::size_t k = 0; k < img.size(); ++k) assert(img[k] == ref[k]);
            }
        }
    }
    std::printf("threads: deterministic\n");
}

template <typename E, typename Fn>
void expect_throw(Fn&& fn, const char* what) {
    try {
        fn();
    } catch (const E&) {
        return;
    }
    std::printf("expected an exception: %s\n", what);
    assert(false);
}

void test_errors() {
    std::vector<std::uint16_t> q(8 * 8 * 8, 10);
    const VolumeGrid g{q.data(), 8, 8, 8};
    Affine3 affine;
    expect_throw<ParameterError>([&] { ShearWarp(g, affine, 0.0); }, "value_scale 0");
    Affine3 singular;
    singular.linear.m[2][2] = 0.0;
    expect_throw<VolumeError>([&] { ShearWarp(g, singular, 1.0); }, "singular affine");
    expect_throw<VolumeError>([&] { ShearWarp(VolumeGrid{nullptr, 8, 8, 8}, affine, 1.0); },
                              "null data");
    ShearWarp sw(g, affine, 1.0);
    std::vector<float> img(4 * 16 * 16);
    ViewSpec v = make_view(g, affine, 10.0, 10.0, 16, 1.0);
    RenderParams p;
    expect_throw<RenderError>([&] { sw.render(v, p, img.data()); }, "no transfer table");
    sw.set_transfer(ramp_table(10.0, 0.0f, 1.0f, 0.5f));
    sw.render(v, p, img.data());
    p.mode = Mode::average;
    expect_throw<ParameterError>([&] { sw.render(v, p, img.data()); }, "mode average");
    p.mode = Mode::isosurface;
    expect_throw<ParameterError>([&] { sw.render(v, p, img.data()); }, "mode isosurface");
    p.mode = Mode::composite;
    p.max_ray_opacity = 0.0;
    expect_throw<ParameterError>([&] { sw.render(v, p, img.data()); }, "max_ray_opacity 0");
    p.max_ray_opacity = 0.95;
    expect_throw<ParameterError>([&] { sw.set_supersample(-1.0); }, "supersample -1");
    expect_throw<ParameterError>([&] { sw.set_supersample(std::nan("")); }, "supersample NaN");
    v.width = 0;
    expect_throw<ParameterError>([&] { sw.render(v, p, img.data()); }, "width 0");
    v = make_view(g, affine, 10.0, 10.0, 16, 1.0, true);
    v.index_to_eye.offset = {0.0, 0.0, 0.0};  // the eye at the volume's centre
    v.index_to_eye.offset = -1.0 * (v.index_to_eye.linear * Vec3{3.5, 3.5, 3.5});
    expect_throw<ParameterError>([&] { sw.render(v, p, img.data()); }, "eye inside the volume");
    expect_throw<ParameterError>([&] { sw.decode_classified(3); }, "axis 3");
    std::printf("errors: typed\n");
}

}  // namespace

int main() {
    test_round_trip();
    test_cell_runs();
    test_threads_and_slab();
    test_errors();
    std::printf("test_shear_warp: ok\n");
    return 0;
}
