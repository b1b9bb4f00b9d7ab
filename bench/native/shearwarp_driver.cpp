// SPDX-License-Identifier: BSD-3-Clause
// The shear-warp's frames alone (no Python in the timed loop), on the volume and the views
// dump_shearwarp_volume.py wrote (bench_volpack.py's sweep): after the encodings are built,
// median and min ms per frame of render_rgba8 for each image size and a checksum of the
// images (equal checksums: identical images), for timing one build against another and for
// perf (see bench/native/run.sh).
//   shearwarp_driver BASE [threads=0] [repeats=5] [size=0: both] [ramp=opaque|translucent]
// FLUSH=MB writes that many MB of other memory before each frame (untimed), so each frame
// starts with the caches another contender's frame leaves, as in bench_volpack.py's sweep.
// IDLE_US=N sleeps N us before each frame (untimed; the pool's threads fall asleep after
// 100 us), and PREWAKE_US=M then wakes them with prewake_pool() and spins M us before the
// frame, as Renderer.render's Python does.
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "shearcast/parallel.hpp"
#include "shearcast/shear_warp.hpp"
using namespace shearcast;
static Affine3 aff(const double* m) {
    Affine3 a;
    for (int r = 0; r < 3; ++r) { for (int c = 0; c < 3; ++c) a.linear.m[r][c] = m[4 * r + c]; a.offset[r] = m[4 * r + 3]; }
    return a;
}
int main(int argc, char** argv) {
    if (argc < 2) { fprintf(stderr, "usage: shearwarp_driver BASE [threads] [repeats] [size] [ramp]\n"); return 2; }
    const std::string base = argv[1];
    const int threads = argc > 2 ? atoi(argv[2]) : 0, reps = argc > 3 ? atoi(argv[3]) : 5;
    const int only = argc > 4 ? atoi(argv[4]) : 0;
    const std::string ramp = argc > 5 ? argv[5] : "opaque";
    std::ifstream meta(base + ".meta");
    int nx, ny, nz; double vs; meta >> nx >> ny >> nz >> vs;
    double m[16]; for (double& x : m) meta >> x;
    int entries = 0; double qmax = 0, ref = 0;
    for (const char* r : {"opaque", "translucent"}) { meta >> entries >> qmax >> ref; if (ramp == r) break; }
    std::vector<uint16_t> q((size_t)nx * ny * nz);
    { FILE* f = fopen((base + ".q").c_str(), "rb"); if (!f || fread(q.data(), 2, q.size(), f) != q.size()) return 1; fclose(f); }
    std::vector<float> rgba((size_t)entries * 4);
    { FILE* f = fopen((base + "." + ramp + ".tf").c_str(), "rb"); if (!f || fread(rgba.data(), 4, rgba.size(), f) != rgba.size()) return 1; fclose(f); }
    VolumeGrid g; g.data = q.data(); g.nx = nx; g.ny = ny; g.nz = nz;
    ShearWarp sw(g, aff(m), vs, threads);
    sw.set_transfer(TransferTable(rgba.data(), entries, qmax, ref));
    sw.set_classification(Classification::pre);
    sw.prepare(Mode::composite, threads);
    struct V { int size; ViewSpec v; RenderParams p; };
    std::vector<V> views;
    std::ifstream vf(base + ".views");
    std::string line;
    while (std::getline(vf, line)) {
        if (line.empty()) continue;
        std::istringstream s(line); V v; double ps, e[16], lt[6]; float ka, kd, ks, n;
        s >> v.size >> ps; for (double& x : e) s >> x; for (double& x : lt) s >> x; s >> ka >> kd >> ks >> n;
        if (only && v.size != only) continue;
        v.v.index_to_eye = aff(e); v.v.projection = Projection::parallel; v.v.pixel_size = ps; v.v.width = v.v.height = v.size;
        v.p.threads = threads; v.p.max_ray_opacity = 0.95;
        v.p.lighting.ambient = ka; v.p.lighting.diffuse = kd; v.p.lighting.specular = ks; v.p.lighting.shininess = n;
        v.p.lighting.to_light = {lt[0], lt[1], lt[2]}; v.p.lighting.to_viewer = {lt[3], lt[4], lt[5]};
        views.push_back(v);
    }
    if (views.empty()) { fprintf(stderr, "no views in %s.views\n", base.c_str()); return 1; }
    const int idle_us = std::getenv("IDLE_US") ? atoi(std::getenv("IDLE_US")) : 0;
    const int prewake_us = std::getenv("PREWAKE_US") ? atoi(std::getenv("PREWAKE_US")) : -1;
    const char* flush_env = std::getenv("FLUSH");
    std::vector<std::uint8_t> other(flush_env ? (size_t)(atof(flush_env) * 1048576.0) : 0, 1);
    for (int size : {256, 512}) {
        std::vector<double> ts; std::uint64_t sum = 0;
        std::vector<std::uint8_t> img((size_t)size * size * 4);
        for (int r = 0; r < reps; ++r) for (auto& v : views) if (v.size == size) {
            for (size_t i = 0; i < other.size(); i += 64) other[i] = static_cast<std::uint8_t>(other[i] + 1);
            if (idle_us > 0) std::this_thread::sleep_for(std::chrono::microseconds(idle_us));
            if (prewake_us >= 0) {
                prewake_pool();
                const auto until = std::chrono::steady_clock::now() + std::chrono::microseconds(prewake_us);
                while (std::chrono::steady_clock::now() < until) {
                }
            }
            const auto a = std::chrono::steady_clock::now();
            sw.render_rgba8(v.v, v.p, img.data());
            ts.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - a).count());
            if (r == 0) for (size_t i = 0; i < img.size(); ++i) sum = sum * 1099511628211ull + img[i];
        }
        if (ts.empty()) continue;
        std::sort(ts.begin(), ts.end());
        printf("%s %dx%dx%d -> %d^2: median %.3f ms  min %.3f  checksum %016llx\n", ramp.c_str(), nx, ny, nz, size,
               ts[ts.size() / 2], ts[0], (unsigned long long)sum);
    }
}
