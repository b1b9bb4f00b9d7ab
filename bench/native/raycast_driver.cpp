// SPDX-License-Identifier: BSD-3-Clause
// The ray caster alone, on the views dump_raycast_views.py wrote: median and min ms per frame
// for each image size and an image checksum (equal checksums: identical images), for timing
// one build against another and for callgrind/perf (see bench/native/run.sh).
//   raycast_driver BASE [threads=1] [repeats=1] [size=0: both] [every=1: every view]
// NOSHADE=1 in the environment renders unshaded; LANES=0|1|8|16 sets the packet width
// (set_packet_lanes: chosen per frame, one ray at a time, AVX2 packets, AVX-512 packets where
// the CPU has them); LANES=A,B renders each view with width A, then B, and prints the median of each and
// of the per-view ratios B / A (an A/B in one process, so slow drifts of the host cancel;
// the checksum is then width B's, which the native packet test compares with width A's).
// FLUSH=MB writes that many MB of other memory before each frame (untimed), as the other
// contender's frames in bench_raycast.py's sweep evict the caches.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>
#include "shearcast/raycast.hpp"
using namespace shearcast;
static Affine3 aff(const double* m) { Affine3 a; for (int r=0;r<3;++r){for(int c=0;c<3;++c)a.linear.m[r][c]=m[4*r+c]; a.offset[r]=m[4*r+3];} return a; }
int main(int argc, char** argv) {
    int widths[2] = {0, 0};  // LANES=A,B: the two widths to alternate
    bool ab = false;
    if (const char* lanes = getenv("LANES")) {
        if (const char* comma = strchr(lanes, ',')) ab = true, widths[0] = atoi(lanes), widths[1] = atoi(comma + 1);
        else set_packet_lanes(atoi(lanes));
    }
    std::string base = argv[1]; int threads = argc > 2 ? atoi(argv[2]) : 1; int reps = argc > 3 ? atoi(argv[3]) : 1;
    int only = argc > 4 ? atoi(argv[4]) : 0;  // 0 both sizes, else that size
    int stride = argc > 5 ? atoi(argv[5]) : 1;
    std::ifstream meta(base + ".meta");
    int nx, ny, nz; double vs; meta >> nx >> ny >> nz >> vs;
    double m[16]; for (double& x : m) meta >> x;
    int entries; double qmax, ref; meta >> entries >> qmax >> ref;
    std::vector<uint16_t> q((size_t)nx*ny*nz); { FILE* f=fopen((base+".q").c_str(),"rb"); fread(q.data(),2,q.size(),f); fclose(f);}
    std::vector<float> rgba((size_t)entries*4); { FILE* f=fopen((base+".tf").c_str(),"rb"); fread(rgba.data(),4,rgba.size(),f); fclose(f);}
    VolumeGrid g; g.data=q.data(); g.nx=nx; g.ny=ny; g.nz=nz;
    auto t0 = std::chrono::steady_clock::now();
    RayCaster rc(g, aff(m), vs, threads);
    TransferTable table(rgba.data(), entries, qmax, ref);
    if (getenv("GO")) {  // a gradient-opacity table: flat regions faint, edges full
        const float factors[3] = {0.1f, 1.0f, 1.0f};
        table.set_gradient_opacity(factors, 3, 200.0);
    }
    rc.set_transfer(table);
    rc.prepare_gradients(threads);
    auto t1 = std::chrono::steady_clock::now();
    fprintf(stderr, "construct+gradients %.1f ms\n", std::chrono::duration<double,std::milli>(t1-t0).count());
    struct V { int size; ViewSpec v; RenderParams p; };
    std::vector<V> views; std::string line; std::getline(meta, line);
    int idx = 0;
    while (std::getline(meta, line)) {
        if (line.empty()) continue;
        std::istringstream s(line); V v; double ps, step, e[16], lt[6]; float ka,kd,ks,n;
        s >> v.size >> ps >> step; for (double& x: e) s >> x; for (double& x: lt) s >> x; s >> ka >> kd >> ks >> n;
        if ((only && v.size != only) || (idx++ % stride)) continue;
        v.v.index_to_eye = aff(e); v.v.projection = Projection::parallel; v.v.pixel_size = ps; v.v.width = v.v.height = v.size;
        v.p.step = step; v.p.threads = threads; v.p.lighting.ambient=ka; v.p.lighting.diffuse=kd; v.p.lighting.specular=ks; v.p.lighting.shininess=n;
        v.p.lighting.to_light = {lt[0],lt[1],lt[2]}; v.p.lighting.to_viewer = {lt[3],lt[4],lt[5]};
        if (getenv("NOSHADE")) v.p.lighting.enabled = false;
        if (const char* mode = getenv("MODE")) {
            const std::string m = mode;
            if (m != "mip" && m != "minip") { fprintf(stderr, "MODE must be mip or minip\n"); return 2; }
            v.p.mode = m == "mip" ? Mode::mip : Mode::minip;
        }
        views.push_back(v);
    }
    const char* flush_env = getenv("FLUSH");
    std::vector<unsigned char> other(flush_env ? (size_t)(atof(flush_env) * 1048576.0) : 0, 1);
    auto median = [](std::vector<double> x) { std::sort(x.begin(), x.end()); return x[x.size() / 2]; };
    for (int size : {256, 512}) {
        std::vector<double> ts, tb, ratio; double sum = 0;
        std::vector<float> img((size_t)size*size*4);
        for (int r = 0; r < reps; ++r) for (auto& v : views) if (v.size == size) {
            double t[2] = {0, 0};
            for (int w = 0; w < (ab ? 2 : 1); ++w) {
                if (ab) set_packet_lanes(widths[w]);
                for (size_t i = 0; i < other.size(); i += 64) other[i] = (unsigned char)(other[i] + 1);
                auto a = std::chrono::steady_clock::now();
                rc.render(v.v, v.p, img.data());
                t[w] = std::chrono::duration<double,std::milli>(std::chrono::steady_clock::now()-a).count();
            }
            ts.push_back(t[0]);
            if (ab) tb.push_back(t[1]), ratio.push_back(t[1] / t[0]);
            if (r == 0) for (size_t i = 0; i < img.size(); ++i) sum += img[i] * (1 + (i % 7));
        }
        if (ts.empty()) continue;
        if (ab) {
            printf("%d^2: lanes %d median %.2f ms, lanes %d median %.2f ms, per-view ratio median %.3f  checksum %.6f\n",
                   size, widths[0], median(ts), widths[1], median(tb), median(ratio), sum);
            continue;
        }
        std::sort(ts.begin(), ts.end());
        printf("%d^2: median %.2f ms  min %.2f  checksum %.6f\n", size, ts[ts.size()/2], ts[0], sum);
    }
}
