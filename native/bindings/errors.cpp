// SPDX-License-Identifier: BSD-3-Clause
// One translator maps each native error type to its class in shearcast.errors.
#include <pybind11/pybind11.h>

#include <new>

#include "shearcast/error.hpp"

namespace py = pybind11;

void bind_errors(py::module_& m) {
    (void)m;
    py::register_exception_translator([](std::exception_ptr p) {
        if (!p) return;
        auto raise = [](const char* name, const char* what) {
            py::object cls = py::module_::import("shearcast.errors").attr(name);
            PyErr_SetString(cls.ptr(), what);
        };
        try {
            std::rethrow_exception(p);
        } catch (const shearcast::ParameterError& e) {
            raise("ParameterError", e.what());
        } catch (const shearcast::VolumeError& e) {
            raise("VolumeError", e.what());
        } catch (const shearcast::MemoryBudgetError& e) {
            raise("MemoryBudgetError", e.what());
        } catch (const shearcast::RenderError& e) {
            raise("RenderError", e.what());
        } catch (const shearcast::Error& e) {
            raise("ShearcastError", e.what());
        } catch (const std::bad_alloc&) {
            raise("MemoryBudgetError", "out of memory in the native renderer");
        }
    });
}
