// SPDX-License-Identifier: BSD-3-Clause
// shearcast._native.RayCaster: the ray caster (raycast.hpp) behind the renderer interface of
// docs/architecture.md. The caster reads the numpy array in place; the Python object keeps
// the array alive (and must not be written to while the caster exists: its min-max blocks
// describe the data as it was at construction).
#include "shearcast/raycast.hpp"

#include "common.hpp"

namespace py = pybind11;
using namespace shearcast;
using namespace shearcast::bindings;

void bind_raycast(py::module_& m) {
    py::class_<RayCaster> cls(m, "RayCaster",
                          "CPU ray caster over a quantized uint16 volume (z, y, x).");
    cls.def(py::init(&make_renderer<RayCaster>),
             py::arg("q").noconvert(), py::arg("index_to_world").noconvert(),
             py::arg("value_scale"), py::arg("threads") = 0, py::keep_alive<1, 2>(),
             "q: uint16 (nz, ny, nx), C-contiguous (kept alive, read in place); "
             "index_to_world: float64 (4, 4) mapping (i, j, k, 1) to patient mm; value_scale: "
             "value units per quantized step.")
        .def("set_transfer", &RayCaster::set_transfer, py::arg("table"),
             py::call_guard<py::gil_scoped_release>(),
             "Use a copy of `table` for the following frames.");
    def_frames(cls, "each image tile composed as soon as its rays are done")
        .def(
            "render_pixel",
            [](RayCaster& self, const ViewSpec& view, const RenderParams& params, int px, int py) {
                float rgba[4];
                {
                    py::gil_scoped_release release;
                    self.render_pixel(view, params, px, py, rgba);
                }
                return py::make_tuple(rgba[0], rgba[1], rgba[2], rgba[3]);
            },
            py::arg("view"), py::arg("params"), py::arg("x"), py::arg("y"),
            "Render one pixel exactly as render() would (premultiplied RGBA tuple).")
        .def(
            "prepare_gradients",
            [](RayCaster& self, int threads) {
                py::gil_scoped_release release;
                self.prepare_gradients(threads);
            },
            py::arg("threads") = 0, "Compute the gradient field now instead of at first use.")
        .def_property_readonly("memory_bytes", &RayCaster::memory_bytes)
        .def_property_readonly("gradient_bytes", &RayCaster::gradient_bytes)
        .def("__repr__", [](const RayCaster& self) {
            const VolumeGrid& g = self.grid();
            return "RayCaster(" + std::to_string(g.nz) + "x" + std::to_string(g.ny) + "x" +
                   std::to_string(g.nx) + ", memory_bytes=" + std::to_string(self.memory_bytes()) +
                   ")";
        });
}
