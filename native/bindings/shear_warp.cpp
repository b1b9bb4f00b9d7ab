// SPDX-License-Identifier: BSD-3-Clause
// shearcast._native.ShearWarp: the shear-warp renderer (shear_warp.hpp) behind the renderer
// interface of docs/architecture.md. The renderer reads the numpy array in place; the Python
// object keeps the array alive (it must not be written to while the renderer exists: the
// gradients and encodings describe the data as it was).
#include "shearcast/shear_warp.hpp"

#include <pybind11/stl.h>

#include <array>
#include <cmath>

#include "common.hpp"
#include "shearcast/compose.hpp"
#include "shearcast/warp.hpp"

namespace py = pybind11;
using namespace shearcast;
using namespace shearcast::bindings;

namespace {

// A classified volume (volume order) as a dict of numpy arrays shaped like the volume.
py::dict classified_dict(const std::vector<ClassifiedVoxel>& v, const VolumeGrid& g) {
    const py::ssize_t nz = g.nz, ny = g.ny, nx = g.nx;
    py::array_t<std::uint16_t> alpha({nz, ny, nx}), normal({nz, ny, nx});
    py::array_t<std::uint8_t> rgb({nz, ny, nx, py::ssize_t{3}}), gmag({nz, ny, nx});
    std::uint16_t* pa = alpha.mutable_data();
    std::uint16_t* pn = normal.mutable_data();
    std::uint8_t* pc = rgb.mutable_data();
    std::uint8_t* pg = gmag.mutable_data();
    for (std::size_t n = 0; n < v.size(); ++n) {
        pa[n] = v[n].alpha;
        pn[n] = v[n].normal;
        pc[3 * n] = v[n].r;
        pc[3 * n + 1] = v[n].g;
        pc[3 * n + 2] = v[n].b;
        pg[n] = v[n].gmag;
    }
    py::dict d;
    d["alpha"] = alpha;
    d["normal"] = normal;
    d["rgb"] = rgb;
    d["gmag"] = gmag;
    return d;
}

py::array_t<std::uint16_t> volume_array(const std::vector<std::uint16_t>& v, const VolumeGrid& g) {
    py::array_t<std::uint16_t> out({py::ssize_t{g.nz}, py::ssize_t{g.ny}, py::ssize_t{g.nx}});
    std::copy(v.begin(), v.end(), out.mutable_data());
    return out;
}

bool value_kind(const std::string& mode) {
    if (mode == "mip") return true;
    if (mode == "minip") return false;
    throw ParameterError("mode must be one of mip, minip; got '" + mode + "'");
}

// The warp's inputs from Python, checked: a premultiplied float32 (h, w, 4) source, a
// finite 3x3 homography from output pixel centres to the source's sample grid, an output
// size within the views' limits.
struct WarpArgs {
    const float* src;
    int src_w, src_h;
    Homography g;
    int dst_w, dst_h;
};

WarpArgs warp_args(const py::array& src, const py::array& out_to_src,
                   const std::array<int, 2>& size, int threads) {
    if (threads < 0) throw ParameterError("threads must be >= 0 (0: all cores)");
    const CArray<float> img = require_array<float>(src, "src", {-1, -1, 4});
    const CArray<double> m = require_array<double>(out_to_src, "out_to_src", {3, 3});
    WarpArgs a{img.data(), static_cast<int>(img.shape(1)), static_cast<int>(img.shape(0)), {},
               size[0], size[1]};
    if (a.src_w < 1 || a.src_h < 1) throw ParameterError("src must not be empty");
    if (a.src_w > kMaxImageSide || a.src_h > kMaxImageSide || a.dst_w < 1 || a.dst_h < 1 ||
        a.dst_w > kMaxImageSide || a.dst_h > kMaxImageSide) {
        throw ParameterError("warp sizes must be within 1..16384 pixels per side");
    }
    for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) {
            a.g.m[r][c] = m.data()[3 * r + c];
            if (!std::isfinite(a.g.m[r][c])) throw ParameterError("out_to_src must be finite");
        }
    }
    return a;
}

}  // namespace

void bind_shear_warp(py::module_& m) {
    py::class_<ShearWarp> cls(m, "ShearWarp",
                          "Shear-warp renderer (Lacroute & Levoy 1994) over a quantized uint16 "
                          "volume (z, y, x).");
    cls.def(py::init(&make_renderer<ShearWarp>),
             py::arg("q").noconvert(), py::arg("index_to_world").noconvert(),
             py::arg("value_scale"), py::arg("threads") = 0, py::keep_alive<1, 2>(),
             "q: uint16 (nz, ny, nx), C-contiguous (kept alive, read in place); "
             "index_to_world: float64 (4, 4) mapping (i, j, k, 1) to patient mm; value_scale: "
             "value units per quantized step. Computes the gradients.")
        .def(
            "set_transfer",
            [](ShearWarp& self, const TransferTable& table) {
                py::gil_scoped_release release;
                self.set_transfer(table);
            },
            py::arg("table"),
            "Use a copy of `table`; the encodings are rebuilt lazily by the next frames.")
        .def(
            "prepare",
            [](ShearWarp& self, const std::string& mode, int threads) {
                const Mode md = parse_mode(mode);
                py::gil_scoped_release release;
                self.prepare(md, threads);
            },
            py::arg("mode") = "composite", py::arg("threads") = 0,
            "Build the three encodings of `mode` now instead of at first use.");
    def_frames(cls, "the compositing fused into the warp")
        .def_property("supersample", &ShearWarp::supersample, &ShearWarp::set_supersample,
                      "Intermediate pixels per voxel on both in-slice axes (1: classic; 0, the "
                      "default: automatic, per view and axis).")
        .def_property(
            "classification",
            [](const ShearWarp& self) { return std::string(classification_name(self.classification())); },
            [](ShearWarp& self, const std::string& name) {
                self.set_classification(parse_classification(name));
            },
            "'pre' (classified voxels, one sample per slice), 'post' (interpolated sample planes "
            "classified per sample, Sweeney & Mueller 2002) or 'auto' (the default: post when "
            "the largest spacing is >= 2.5x the smallest).")
        .def_property("slice_samples", &ShearWarp::slice_samples, &ShearWarp::set_slice_samples,
                      "Post-classification sample planes per slice distance, 1..4; 0 (the "
                      "default) = automatic per view: planes no further apart than the "
                      "smallest spacing, 2..4.")
        .def_property_readonly("post_classified", &ShearWarp::post_classified,
                               "Whether frames are post-classified now (resolves 'auto').")
        .def_property_readonly("anisotropy", &ShearWarp::anisotropy,
                               "Largest spacing over smallest (the 'auto' rule's measure).")
        .def_property("prefilter", &ShearWarp::prefilter, &ShearWarp::set_prefilter,
                      "Area-sampling prefilter in the warp when the intermediate image is "
                      "larger than the output (default True).")
        .def_property_readonly("memory_bytes", &ShearWarp::memory_bytes,
                               "Bytes of gradients, encodings and masks.")
        .def_property_readonly(
            "encoding_bytes",
            [](const ShearWarp& self) {
                return py::make_tuple(self.encoding_bytes(0), self.encoding_bytes(1),
                                      self.encoding_bytes(2));
            },
            "Bytes of the encodings per principal axis (x, y, z); 0 where not built.")
        .def_property_readonly("gradient_ms", &ShearWarp::gradient_ms)
        .def_property_readonly("encode_ms", &ShearWarp::encode_ms,
                               "Milliseconds spent encoding since the last set_transfer.")
        .def_property_readonly("last_encode_ms", &ShearWarp::last_encode_ms,
                               "Milliseconds of the last render spent building encodings.")
        .def(
            "decode",
            [](ShearWarp& self, int axis) {
                std::vector<ClassifiedVoxel> v;
                {
                    py::gil_scoped_release release;
                    v = self.decode_classified(axis);
                }
                return classified_dict(v, self.grid());
            },
            py::arg("axis"),
            "The classified volume the run-length encoding of `axis` (0 = x, 1 = y, 2 = z) "
            "represents: dict of alpha (uint16, * 65535), normal (uint16), rgb (uint8, "
            "(..., 3)) and gmag (uint8), shaped like the volume.")
        .def(
            "classified",
            [](ShearWarp& self) {
                std::vector<ClassifiedVoxel> v;
                {
                    py::gil_scoped_release release;
                    v = self.classify_dense_volume();
                }
                return classified_dict(v, self.grid());
            },
            "The same classification computed densely, without run-length encoding.")
        .def(
            "decode_values",
            [](ShearWarp& self, int axis, const std::string& mode, int fill) {
                const bool max = value_kind(mode);
                if (fill < 0 || fill > 65535) throw ParameterError("fill must be in 0..65535");
                std::vector<std::uint16_t> v;
                {
                    py::gil_scoped_release release;
                    v = self.decode_values(axis, max, static_cast<std::uint16_t>(fill));
                }
                return volume_array(v, self.grid());
            },
            py::arg("axis"), py::arg("mode") = "mip", py::arg("fill") = 0,
            "The values stored by the mip/minip encoding of `axis`; missing voxels = fill.")
        .def(
            "value_mask",
            [](ShearWarp& self, const std::string& mode) {
                const bool max = value_kind(mode);
                std::vector<std::uint8_t> v;
                {
                    py::gil_scoped_release release;
                    v = self.value_mask(max);
                }
                const VolumeGrid& g = self.grid();
                py::array_t<std::uint8_t> out({py::ssize_t{g.nz}, py::ssize_t{g.ny}, py::ssize_t{g.nx}});
                std::copy(v.begin(), v.end(), out.mutable_data());
                return out;
            },
            py::arg("mode") = "mip", "Which voxels the mip/minip encodings store (uint8 0/1).")
        .def(
            "factorization",
            [](const ShearWarp& self, const ViewSpec& view) {
                const ShearWarpFactorization f = self.factorization(view);
                py::dict d;
                d["axis"] = f.frame.axis;
                d["permutation"] = py::make_tuple(f.frame.axes[0], f.frame.axes[1], f.frame.axes[2]);
                d["forward"] = f.forward;
                d["shear"] = py::make_tuple(f.shear_u, f.shear_v);
                d["intermediate_size"] = py::make_tuple(f.width, f.height);
                d["sample_distance"] = f.sample_distance;
                d["supersample"] = py::make_tuple(f.supersample_u, f.supersample_v);
                d["classification"] = self.post_classified() ? "post" : "pre";
                d["slice_samples"] = self.slice_samples_for(f);
                py::array_t<double> warp({py::ssize_t{3}, py::ssize_t{3}});
                for (int r = 0; r < 3; ++r) {
                    for (int c = 0; c < 3; ++c) warp.mutable_data()[3 * r + c] = f.out_to_intermediate.m[r][c];
                }
                d["warp"] = warp;
                return d;
            },
            py::arg("view"),
            "The factorization of `view` (principal axis, shear, sizes; 'warp': the 3x3 map "
            "from output pixel centres to the intermediate image).");

    // The warp alone (warp.hpp), so tests can hold it against an independent reference.
    m.def(
        "warp_image",
        [](const py::array& src, const py::array& out_to_src, const std::array<int, 2>& size,
           bool prefilter, int threads) {
            const WarpArgs a = warp_args(src, out_to_src, size, threads);
            py::array_t<float> out({py::ssize_t{a.dst_h}, py::ssize_t{a.dst_w}, py::ssize_t{4}});
            float* dst = out.mutable_data();
            {
                py::gil_scoped_release release;
                warp_image(a.src, a.src_w, a.src_h, a.g, dst, a.dst_w, a.dst_h, prefilter, threads);
            }
            return out;
        },
        py::arg("src").noconvert(), py::arg("out_to_src").noconvert(), py::arg("size"),
        py::arg("prefilter") = true, py::arg("threads") = 1,
        "Warp a premultiplied float32 (h, w, 4) image to size (width, height) with the 3x3 "
        "homography from output pixel centres to the source: the shear-warp's warp.");
    m.def(
        "warp_image_rgba8",
        [](const py::array& src, const py::array& out_to_src, const std::array<int, 2>& size,
           const std::array<float, 4>& background, bool prefilter, int threads) {
            const WarpArgs a = warp_args(src, out_to_src, size, threads);
            const Compositor compositor(background);
            py::array_t<std::uint8_t> out({py::ssize_t{a.dst_h}, py::ssize_t{a.dst_w}, py::ssize_t{4}});
            std::uint8_t* dst = out.mutable_data();
            {
                py::gil_scoped_release release;
                warp_image_rgba8(a.src, a.src_w, a.src_h, a.g, compositor, dst, a.dst_w, a.dst_h,
                                 prefilter, threads);
            }
            return out;
        },
        py::arg("src").noconvert(), py::arg("out_to_src").noconvert(), py::arg("size"),
        py::arg("background"), py::arg("prefilter") = true, py::arg("threads") = 1,
        "warp_image composed over `background` (straight RGBA in 0..1) to uint8 RGBA, the "
        "compositing fused into the warp as in ShearWarp.render_rgba8.");
}
