// SPDX-License-Identifier: BSD-3-Clause
// Helpers shared by the binding files. Bindings only convert, check shapes, release the
// GIL and translate errors; algorithm code lives in native/src.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cmath>
#include <initializer_list>
#include <memory>
#include <string>

#include "shearcast/error.hpp"
#include "shearcast/math.hpp"
#include "shearcast/render_params.hpp"
#include "shearcast/view.hpp"
#include "shearcast/volume.hpp"

namespace shearcast::bindings {

namespace py = pybind11;

// Exact-dtype, C-contiguous array argument (use with py::arg(...).noconvert()).
template <typename T>
using CArray = py::array_t<T, py::array::c_style>;

// Throw ParameterError unless `a` has `ndim` dimensions.
template <typename T>
void require_ndim(const CArray<T>& a, int ndim, const char* name) {
    if (a.ndim() != ndim) {
        throw ParameterError(std::string(name) + " must be " + std::to_string(ndim) +
                             "-dimensional, got " + std::to_string(a.ndim()) + " dimensions");
    }
}

// fn(T{}) for the first of Ts whose dtype equals the array's (equivalent dtypes match:
// numpy's long long arrays are int64 too; another byte order does not); VolumeError with
// `unsupported` otherwise.
template <typename T, typename... Rest, typename Fn>
decltype(auto) dispatch_dtype_of(const py::dtype& dt, const std::string& unsupported, Fn&& fn) {
    if (dt.equal(py::dtype::of<T>())) return fn(T{});
    if constexpr (sizeof...(Rest) == 0) {
        throw VolumeError(unsupported);
    } else {
        return dispatch_dtype_of<Rest...>(dt, unsupported, fn);
    }
}

// Dispatch a generic lambda on the dtype of a volume array: fn(T{}) for every scalar type
// the statistics take. Throws VolumeError for any other dtype.
template <typename Fn>
decltype(auto) dispatch_dtype(const py::array& a, Fn&& fn) {
    const py::dtype dt = a.dtype();
    return dispatch_dtype_of<std::uint8_t, std::int8_t, std::uint16_t, std::int16_t, std::int32_t,
                             std::uint32_t, float, double>(
        dt, "unsupported volume dtype " + std::string(py::str(dt)), fn);
}

// Throw VolumeError unless `a` is C-contiguous.
inline void require_c_contiguous(const py::array& a, const char* name) {
    if (!(a.flags() & py::array::c_style)) {
        throw VolumeError(std::string(name) + " must be C-contiguous (use numpy.ascontiguousarray)");
    }
}


// Check an array argument (taken with py::arg(...).noconvert()) for the exact dtype T, C
// order and a shape (-1 matches any extent), and return it as a typed view (no copy). Throws
// ParameterError (or E) naming the argument, so a wrong dtype is never silently converted.
template <typename T, typename E = ParameterError>
CArray<T> require_array(const py::array& a, const char* name,
                        std::initializer_list<py::ssize_t> shape) {
    const py::dtype want = py::dtype::of<T>();
    auto shape_str = [&]() {
        std::string s = "(";
        std::size_t n = 0;
        for (py::ssize_t e : shape) {
            s += (n++ ? ", " : "") + (e < 0 ? std::string("n") : std::to_string(e));
        }
        return s + (n == 1 ? ",)" : ")");
    };
    if (!a.dtype().equal(want)) {
        throw E(std::string(name) + " must have dtype " + std::string(py::str(want)) + ", got " +
                std::string(py::str(a.dtype())) + " (convert it explicitly with astype)");
    }
    bool ok = a.ndim() == static_cast<py::ssize_t>(shape.size());
    py::ssize_t d = 0;
    for (py::ssize_t e : shape) {
        if (!ok) break;
        ok = e < 0 || a.shape(d) == e;
        ++d;
    }
    if (!ok) {
        std::string got = "(";
        for (py::ssize_t i = 0; i < a.ndim(); ++i) got += (i ? ", " : "") + std::to_string(a.shape(i));
        got += a.ndim() == 1 ? ",)" : ")";
        throw E(std::string(name) + " must have shape " + shape_str() + ", got " + got);
    }
    if (!(a.flags() & py::array::c_style)) {
        throw E(std::string(name) + " must be C-contiguous (use numpy.ascontiguousarray)");
    }
    return CArray<T>::ensure(a);
}

// The constructor every native renderer shares (docs/architecture.md): checks
// q (uint16 (nz, ny, nx), C order, taken with .noconvert()) and index_to_world (float64
// (4, 4), finite, affine), then builds Renderer(grid, affine, value_scale, threads) with the
// GIL released. The grid points into q's buffer (the binding keeps q alive).
template <typename Renderer>
std::unique_ptr<Renderer> make_renderer(const py::array& q, const py::array& index_to_world,
                                        double value_scale, int threads) {
    const CArray<std::uint16_t> vol = require_array<std::uint16_t, VolumeError>(q, "q", {-1, -1, -1});
    const CArray<double> a = require_array<double>(index_to_world, "index_to_world", {4, 4});
    const double* d = a.data();
    for (int n = 0; n < 16; ++n) {
        if (!std::isfinite(d[n])) throw VolumeError("index_to_world must be finite");
    }
    if (d[12] != 0.0 || d[13] != 0.0 || d[14] != 0.0 || d[15] != 1.0) {
        throw VolumeError("index_to_world must be affine (last row 0, 0, 0, 1)");
    }
    if (vol.shape(0) > (1 << 15) || vol.shape(1) > (1 << 15) || vol.shape(2) > (1 << 15)) {
        throw VolumeError("volume dimensions must be <= 32768 per axis");
    }
    VolumeGrid grid;
    grid.data = vol.data();
    grid.nz = static_cast<int>(vol.shape(0));
    grid.ny = static_cast<int>(vol.shape(1));
    grid.nx = static_cast<int>(vol.shape(2));
    const Affine3 affine = Affine3::from_rows(d);
    py::gil_scoped_release release;
    return std::make_unique<Renderer>(grid, affine, value_scale, threads);
}

// One frame of a native renderer: float32 (height, width, 4) premultiplied RGBA, rendered
// with the GIL released.
template <typename Renderer>
py::array_t<float> render_frame(Renderer& self, const ViewSpec& view, const RenderParams& params) {
    view.validate();
    py::array_t<float> out(
        {static_cast<py::ssize_t>(view.height), static_cast<py::ssize_t>(view.width), py::ssize_t{4}});
    float* dst = out.mutable_data();
    {
        py::gil_scoped_release release;
        self.render(view, params, dst);
    }
    return out;
}

// The same frame composed over params.background: uint8 (height, width, 4) straight RGBA, byte
// for byte compose_rgba8 of render_frame's floats (the renderer composes as it renders).
template <typename Renderer>
py::array_t<std::uint8_t> render_frame_rgba8(Renderer& self, const ViewSpec& view,
                                             const RenderParams& params) {
    view.validate();
    py::array_t<std::uint8_t> out(
        {static_cast<py::ssize_t>(view.height), static_cast<py::ssize_t>(view.width), py::ssize_t{4}});
    std::uint8_t* dst = out.mutable_data();
    {
        py::gil_scoped_release release;
        self.render_rgba8(view, params, dst);
    }
    return out;
}

// The same frame written into `out`, a writeable C-contiguous uint8 (height, width, 4) array
// (ParameterError naming what is wrong otherwise); returns nothing (the caller has `out`).
template <typename Renderer>
void render_frame_rgba8_into(Renderer& self, const ViewSpec& view, const RenderParams& params,
                             const py::array& out) {
    view.validate();
    CArray<std::uint8_t> dst = require_array<std::uint8_t>(
        out, "out", {static_cast<py::ssize_t>(view.height), static_cast<py::ssize_t>(view.width), 4});
    if (!dst.writeable()) throw ParameterError("out must be writeable");
    std::uint8_t* data = dst.mutable_data();
    py::gil_scoped_release release;
    self.render_rgba8(view, params, data);
}

// The frame methods every native renderer class has, bound once for all: render (floats),
// render_rgba8 (composed: `composes` says how this renderer fuses it) and render_rgba8_into.
template <typename Renderer>
py::class_<Renderer>& def_frames(py::class_<Renderer>& cls, const char* composes) {
    // One docstring per renderer class, alive as long as the module (bound once).
    static const std::string rgba8_doc =
        std::string("Render one frame composed over params.background: uint8 (height, width, 4) "
                    "straight RGBA, byte for byte compose_rgba8(render(view, params), "
                    "background), ") +
        composes + ".";
    cls.def("render", &render_frame<Renderer>, py::arg("view"), py::arg("params"),
            "Render one frame: float32 (height, width, 4) premultiplied RGBA.")
        .def("render_rgba8", &render_frame_rgba8<Renderer>, py::arg("view"), py::arg("params"),
             rgba8_doc.c_str())
        .def("render_rgba8_into", &render_frame_rgba8_into<Renderer>, py::arg("view"),
             py::arg("params"), py::arg("out").noconvert(),
             "render_rgba8 into `out`: a writeable C-contiguous uint8 (height, width, 4) array.");
    return cls;
}

}  // namespace shearcast::bindings
