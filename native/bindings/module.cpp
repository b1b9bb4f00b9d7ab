// SPDX-License-Identifier: BSD-3-Clause
// shearcast._native: one binding file per native family, registered here.
#include <pybind11/pybind11.h>

namespace py = pybind11;

void bind_errors(py::module_& m);
void bind_stats(py::module_& m);
void bind_quantize(py::module_& m);
void bind_core(py::module_& m);
void bind_raycast(py::module_& m);
void bind_shear_warp(py::module_& m);

PYBIND11_MODULE(_native, m) {
    m.doc() = "shearcast's native core (C++17): statistics, classification and renderers.";
    bind_errors(m);
    bind_stats(m);
    bind_quantize(m);
    bind_core(m);
    bind_raycast(m);
    bind_shear_warp(m);
}
