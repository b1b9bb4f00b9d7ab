// SPDX-License-Identifier: BSD-3-Clause
// Helpers shared by the binding files. Bindings only convert, check shapes, release the
// GIL and translate errors; algorithm code lives in native/src.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <initializer_list>
#include <string>

#include "shearcast/error.hpp"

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

// Dispatch a generic lambda on the dtype of a volume array: fn(static_cast<const T*>(...),
// T{}) for every supported scalar type. Throws VolumeError for any other dtype.
template <typename Fn>
decltype(auto) dispatch_dtype(const py::array& a, Fn&& fn) {
    const py::dtype dt = a.dtype();
    if (dt.is(py::dtype::of<std::uint8_t>())) return fn(std::uint8_t{});
    if (dt.is(py::dtype::of<std::int8_t>())) return fn(std::int8_t{});
    if (dt.is(py::dtype::of<std::uint16_t>())) return fn(std::uint16_t{});
    if (dt.is(py::dtype::of<std::int16_t>())) return fn(std::int16_t{});
    if (dt.is(py::dtype::of<std::int32_t>())) return fn(std::int32_t{});
    if (dt.is(py::dtype::of<std::uint32_t>())) return fn(std::uint32_t{});
    if (dt.is(py::dtype::of<float>())) return fn(float{});
    if (dt.is(py::dtype::of<double>())) return fn(double{});
    throw VolumeError("unsupported volume dtype " + std::string(py::str(dt)));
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

}  // namespace shearcast::bindings
