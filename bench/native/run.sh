#!/usr/bin/env bash
# SPDX-License-Identifier: BSD-3-Clause
# Build and run the C++-level benchmarks of the core (no Python in the timed loop), the
# commands behind the per-step figures in docs/benchmarks.md ("Ray casting vs VTK") and
# docs/architecture.md ("Threads"):
#
#   bench/native/run.sh                 # ray caster on CT 512x512x28, one thread, every 3rd view
#   bench/native/run.sh pool            # parallel_for latency, two threads vs one
#   CALLGRIND=1 bench/native/run.sh     # the same ray-caster run under callgrind (3 views)
#   NOSHADE=1 / GO=1 / MODE=mip|minip bench/native/run.sh
#                                       # unshaded, a gradient-opacity table, MIP or MinIP
#   bench/native/run.sh encode [N]      # shear-warp preprocessing of bench_volpack.py's
#                                       # N^2 x (N*84/128) volume (N = 128, 256, 512: default)
#   bench/native/run.sh shearwarp [N]   # shear-warp frames of bench_volpack.py's sweep on that
#                                       # volume (N = 128: default); THREADS, REPEATS, SIZE, RAMP
#
# Built at -O3 with the default flags (no -march) against native/src into build/bench-native;
# the inputs come from dump_raycast_views.py (the views and transfer function of
# bench_raycast.py). Pin with taskset for stable timings on a shared machine.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=build/bench-native
mkdir -p "$out"
CXX=${CXX:-g++}
if [ "${1:-raycast}" = pool ]; then
    "$CXX" -O3 -std=c++17 -Inative/include bench/native/pool_latency.cpp native/src/parallel.cpp \
        -o "$out/pool_latency" -lpthread
    exec "$out/pool_latency"
fi
if [ "${1:-raycast}" = encode ]; then
    n=${2:-512}
    "$CXX" -O3 -g -DNDEBUG -std=c++17 -Inative/include bench/native/encode_driver.cpp native/src/*.cpp \
        -o "$out/encode_driver" -lpthread
    [ -f "$out/brain$n.q" ] || .venv-dev/bin/python bench/native/dump_shearwarp_volume.py "$out" "$n"
    exec "$out/encode_driver" "$out/brain$n" "${THREADS:-0}" "${REPEATS:-3}"
fi
if [ "${1:-raycast}" = shearwarp ]; then
    n=${2:-128}
    "$CXX" -O3 -g -DNDEBUG -std=c++17 -Inative/include bench/native/shearwarp_driver.cpp native/src/*.cpp \
        -o "$out/shearwarp_driver" -lpthread
    [ -f "$out/brain$n.views" ] || .venv-dev/bin/python bench/native/dump_shearwarp_volume.py "$out" "$n"
    exec "$out/shearwarp_driver" "$out/brain$n" "${THREADS:-0}" "${REPEATS:-5}" "${SIZE:-0}" "${RAMP:-opaque}"
fi
"$CXX" -O3 -g -DNDEBUG -std=c++17 -Inative/include bench/native/raycast_driver.cpp native/src/*.cpp \
    -o "$out/raycast_driver" -lpthread
[ -f "$out/ct28.q" ] || .venv-dev/bin/python bench/native/dump_raycast_views.py "$out" 28
if [ -n "${CALLGRIND:-}" ]; then
    exec valgrind --tool=callgrind --callgrind-out-file="$out/callgrind.out" \
        "$out/raycast_driver" "$out/ct28" 1 1 256 12
fi
exec "$out/raycast_driver" "$out/ct28" 1 1 0 3
