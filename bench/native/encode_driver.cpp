// SPDX-License-Identifier: BSD-3-Clause
// The shear-warp's view-independent preprocessing alone, on a volume dump_shearwarp_volume.py
// wrote: construction (gradients and quantized normals), then per ramp the classification and
// all three classified encodings (ShearWarp::prepare), in ms, with the encodings' bytes and a
// checksum of their decoded contents (equal checksums: identical encodings), for timing one
// build against another and for perf (see bench/native/run.sh).
//   encode_driver BASE [threads=0] [repeats=3]
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>
#include <ctime>
#include <vector>
#include "shearcast/shear_warp.hpp"
using namespace shearcast;
// Process CPU time (all threads), ms: robust to other processes sharing the cores.
static double cpu_ms() {
    timespec t; clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
    return t.tv_sec * 1e3 + t.tv_nsec * 1e-6;
}
static double ms_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}
int main(int argc, char** argv) {
    if (argc < 2) { fprintf(stderr, "usage: encode_driver BASE [threads] [repeats]\n"); return 2; }
    const std::string base = argv[1];
    const int threads = argc > 2 ? atoi(argv[2]) : 0, reps = argc > 3 ? atoi(argv[3]) : 3;
    std::ifstream meta(base + ".meta");
    int nx, ny, nz; double vs; meta >> nx >> ny >> nz >> vs;
    double m[16]; for (double& x : m) meta >> x;  // 4x4, last row 0 0 0 1
    Affine3 a;
    for (int r = 0; r < 3; ++r) { for (int c = 0; c < 3; ++c) a.linear.m[r][c] = m[4 * r + c]; a.offset[r] = m[4 * r + 3]; }
    std::vector<uint16_t> q((size_t)nx * ny * nz);
    { FILE* f = fopen((base + ".q").c_str(), "rb"); if (!f || fread(q.data(), 2, q.size(), f) != q.size()) return 1; fclose(f); }
    VolumeGrid g; g.data = q.data(); g.nx = nx; g.ny = ny; g.nz = nz;
    const bool check = !getenv("NOCHECK");
    for (const char* ramp : {"opaque", "translucent"}) {
        int entries; double qmax, ref; meta >> entries >> qmax >> ref;
        std::vector<float> rgba((size_t)entries * 4);
        { FILE* f = fopen((base + "." + ramp + ".tf").c_str(), "rb"); if (!f || fread(rgba.data(), 4, rgba.size(), f) != rgba.size()) return 1; fclose(f); }
        const TransferTable table(rgba.data(), entries, qmax, ref);
        std::vector<double> tc, te, cc, ce;
        std::size_t bytes = 0; std::uint64_t sum = 0;
        for (int r = 0; r < reps; ++r) {
            auto t0 = std::chrono::steady_clock::now();
            double c0 = cpu_ms();
            ShearWarp sw(g, a, vs, threads);
            tc.push_back(ms_since(t0));
            cc.push_back(cpu_ms() - c0);
            sw.set_transfer(table);
            t0 = std::chrono::steady_clock::now();
            c0 = cpu_ms();
            sw.prepare(Mode::composite, threads);
            te.push_back(ms_since(t0));
            ce.push_back(cpu_ms() - c0);
            if (r == 0) {
                for (int ax = 0; ax < 3; ++ax) bytes += sw.encoding_bytes(ax);
                if (check) for (int ax = 0; ax < 3; ++ax) {
                    const std::vector<ClassifiedVoxel> d = sw.decode_classified(ax);
                    std::uint64_t h = 1469598103934665603ull;
                    for (const ClassifiedVoxel& v : d) {
                        std::uint64_t w; static_assert(sizeof(v) == 8, "");
                        std::memcpy(&w, &v, 8); h = (h ^ w) * 1099511628211ull;
                    }
                    sum += h * (ax + 1);
                }
            }
        }
        for (auto* v : {&tc, &te, &cc, &ce}) std::sort(v->begin(), v->end());
        printf("%s %dx%dx%d: construct median %.1f ms (min %.1f), classify+encode median %.1f ms (min %.1f), cpu %.1f + %.1f ms, %.1f MB, checksum %016llx\n",
               ramp, nx, ny, nz, tc[tc.size() / 2], tc[0], te[te.size() / 2], te[0], cc[cc.size() / 2], ce[ce.size() / 2], bytes / 1e6,
               (unsigned long long)sum);
    }
}
