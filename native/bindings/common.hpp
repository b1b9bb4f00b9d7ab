// SPDX-License-Identifier: BSD-3-Clause
// Helpers shared by the binding files. Bindings only convert, check shapes, release the
// GIL and translate errors; algorithm code lives in native/src.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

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

}  // namespace shearcast::bindings
