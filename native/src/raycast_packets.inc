// SPDX-License-Identifier: BSD-3-Clause
// The packet marches of raycast.cpp, written once over a lane type V and included once per
// instruction set (namespaces lanes8 and lanes16 there), each time inside that set's
// `#pragma GCC target` region, so that every function here, the inlined helpers included,
// is compiled for it (V: 8 lanes of AVX2, or 16 of AVX-512 with masks in mask registers).
// V provides N (the lanes), the float, int and mask vector types F, I and M, and the
// operations below; each is the one instruction of its set for the scalar operation, so
// every lane does the float operations of the single-ray march in the same order and the
// images are bit-identical to it for either set. Not a header: raycast.cpp only.

// lerp() of the lanes, a + t (b - a).
SHEARCAST_HOT V::F lerp(V::F a, V::F b, V::F t) { return V::add(a, V::mul(t, V::sub(b, a))); }

// Trilinear interpolation of the lanes' corners c[8] (x fastest) by the fractions: the
// operations of Sampler::value_gradient(_avx2), lane by lane.
SHEARCAST_HOT V::F trilinear(const V::F c[8], V::F fx, V::F fy, V::F fz) {
    const V::F y0z0 = lerp(c[0], c[1], fx), y1z0 = lerp(c[2], c[3], fx);
    const V::F y0z1 = lerp(c[4], c[5], fx), y1z1 = lerp(c[6], c[7], fx);
    const V::F z0 = lerp(y0z0, y1z0, fy), z1 = lerp(y0z1, y1z1, fy);
    return lerp(z0, z1, fz);
}

// u . v, as ((u0 v0 + u1 v1) + u2 v2).
SHEARCAST_HOT V::F dot(const V::F u[3], const V::F v[3]) {
    return V::add(V::add(V::mul(u[0], v[0]), V::mul(u[1], v[1])), V::mul(u[2], v[2]));
}

// decode_packed_gradient of the lanes' records: the same float operations in the same order
// (the fold as copysign, 1 - |y| being positive; level 0 as length 0).
SHEARCAST_HOT void decode_packed(V::I w, V::F g[3]) {
    const V::F one = V::set(1.0f);
    const V::F sign = V::as_float(V::seti(static_cast<int>(0x80000000u)));
    const V::I d = V::iand(V::template srli<12>(w), V::seti(0x3FFF));
    const V::I ix = V::iand(d, V::seti(127));
    const V::I iy = V::template srli<7>(d);
    const V::I centre = V::seti(63);
    const V::F step = V::set(kPackedDirectionStep);
    const V::F px = V::mul(V::cvt(V::isub(ix, centre)), step);
    const V::F py = V::mul(V::cvt(V::isub(iy, centre)), step);
    const V::F ax = V::andnot(sign, px), ay = V::andnot(sign, py);
    const V::F pz = V::sub(V::sub(one, ax), ay);
    const V::M fold = V::lt(pz, V::zero());
    const V::F fx = V::bor(V::sub(one, ay), V::band(px, sign));
    const V::F fy = V::bor(V::sub(one, ax), V::band(py, sign));
    // packed_length: kEighthOctave[(k + 1) & 7] * 2^((k + 1) / 8 - 8), 0 for k = 0.
    const V::I k = V::template srli<26>(w);
    const V::I k1 = V::iadd(k, V::seti(1));
    const V::F pow2 = V::as_float(
        V::template slli<23>(V::iadd(V::template srli<3>(k1), V::seti(127 - 8))));
    const V::F eighths = V::eighth_octave(V::iand(k1, V::seti(7)));
    const V::M flat = V::ieq(k, V::izero());
    const V::F len = V::maskz(V::mnot(flat), V::mul(eighths, pow2));
    g[0] = V::mul(V::blend(fold, px, fx), len);
    g[1] = V::mul(V::blend(fold, py, fy), len);
    g[2] = V::mul(pz, len);
}

// What every packet march reads per step, as vectors: the lanes' rays and steps (from
// PacketLanes) and the frame's sampler and block grid.
struct PacketGeometry {
    V::I off, begin, end;  // PacketLanes' steps
    V::F o[3], d[3];       // the lanes' rays
    V::F top[3];           // Sampler::top: the last cell along each axis
    V::F inv_block[3], last_block[3];
    V::I sy, sz, bx, by;  // the volume's strides, the block grid's width and height
};

SHEARCAST_HOT void packet_geometry(const Frame& f, const PacketLanes<V::N>& p, PacketGeometry& g) {
    g.off = V::loadi(p.off);
    g.begin = V::loadi(p.begin);
    g.end = V::loadi(p.end);
    for (int a = 0; a < 3; ++a) {
        g.o[a] = V::load(p.o[a]);
        g.d[a] = V::load(p.d[a]);
        g.top[a] = V::set(f.sampler.top[a]);
        g.inv_block[a] = V::set(f.inv_block[a]);
        g.last_block[a] = V::set(f.last_block[a]);
    }
    g.sy = V::seti(static_cast<int>(f.sampler.sy));
    g.sz = V::seti(static_cast<int>(f.sampler.sz));
    g.bx = V::seti(f.bx);
    g.by = V::seti(f.by);
}

// The lanes among `live` in their steps at step k (begin <= k < end).
SHEARCAST_HOT V::M active_at(const PacketGeometry& g, V::M live, V::I k) {
    return V::mand(live, V::mandnot(V::igt(g.begin, k), V::igt(g.end, k)));
}

// Each lane's sample position o + t d at step k (Sampler::cell(ray, s)), t = k - off the
// lane's own sample index.
SHEARCAST_HOT void position(const PacketGeometry& g, V::I k, V::F pos[3]) {
    const V::F t = V::cvt(V::isub(k, g.off));
    for (int a = 0; a < 3; ++a) pos[a] = V::add(g.o[a], V::mul(t, g.d[a]));
}

// The block of each lane's position (block_of): its coordinates into b[3], its index.
SHEARCAST_HOT V::I block_at(const PacketGeometry& g, const V::F pos[3], V::I b[3]) {
    for (int a = 0; a < 3; ++a) {
        const V::F scaled = V::mul(V::max(pos[a], V::zero()), g.inv_block[a]);
        b[a] = V::cvtt(V::min(scaled, g.last_block[a]));
    }
    return V::iadd(V::imul(V::iadd(V::imul(b[2], g.by), b[1]), g.bx), b[0]);
}

// Each lane's trilinear cell (Sampler::cell): the base index, and the fractions into frac[3]
// unless null.
SHEARCAST_HOT V::I cell_at(const PacketGeometry& g, const V::F pos[3], V::F frac[3]) {
    V::I idx[3];
    for (int a = 0; a < 3; ++a) {
        idx[a] = V::cvtt(V::min(V::max(pos[a], V::zero()), g.top[a]));
        if (frac != nullptr) frac[a] = V::sub(pos[a], V::cvt(idx[a]));
    }
    return V::iadd(idx[0], V::iadd(V::imul(idx[1], g.sy), V::imul(idx[2], g.sz)));
}

// Composite: the packet's rays marched in lockstep ("Packets" in raycast.hpp).
template <bool Shade, bool GradOpacity, bool Packed, bool Skip>
__attribute__((flatten)) void march_composite(const Frame& f, const PacketLanes<V::N>& p,
                                              float out[V::N][4]) {
    constexpr int N = V::N;
    const V::F zero = V::zero(), one = V::set(1.0f);
    const V::I izero = V::izero();
    PacketGeometry g;
    packet_geometry(f, p, g);
    const Sampler& sm = f.sampler;
    const int corner[8] = {0,
                           static_cast<int>(sm.ox),
                           static_cast<int>(sm.oy),
                           static_cast<int>(sm.oy + sm.ox),
                           static_cast<int>(sm.oz),
                           static_cast<int>(sm.oz + sm.ox),
                           static_cast<int>(sm.oz + sm.oy),
                           static_cast<int>(sm.oz + sm.oy + sm.ox)};
    V::I corner_v[8];
    for (int n = 0; n < 8; ++n) corner_v[n] = V::seti(corner[n]);
    const TransferTable& table = *f.corrected;
    const float* rgba = table.rgba();
    const V::F index_scale = V::set(table.index_scale());
    const V::F transparent_below = V::set(f.transparent_below);
    const V::F last_entry = V::set(static_cast<float>(table.entries() - 1));
    const V::I last_segment = V::seti(table.entries() - 2);
    const ShadingSetup& sh = f.shading;
    const bool shade = Shade && sh.enabled;
    const V::F gscale[3] = {V::set(f.gradient_scale[1]), V::set(f.gradient_scale[2]),
                            V::set(f.gradient_scale[3])};
    const V::F l[3] = {V::set(sh.l[0]), V::set(sh.l[1]), V::set(sh.l[2])};
    const V::F h[3] = {V::set(sh.h[0]), V::set(sh.h[1]), V::set(sh.h[2])};
    const V::F ka = V::set(sh.ka), kd = V::set(sh.kd);
    const V::F spec_scale = V::set(sh.specular_scale);
    const V::I spec_last = V::seti(shade ? static_cast<int>(sh.specular.size()) - 2 : 0);
    const float* spec_table = shade ? sh.specular.data() : nullptr;
    const V::F max_opacity = V::set(f.max_ray_opacity);
    // Gradient opacity (TransferTable::gradient_factor): its table and scale.
    const std::vector<float>& go_table = table.gradient_factors();
    const int go_n = GradOpacity ? static_cast<int>(go_table.size()) : 2;
    const V::F go_scale = V::set(GradOpacity ? table.gradient_lookup_scale() : 0.0f);
    const V::F go_last_entry = V::set(static_cast<float>(go_n - 1));
    const V::I go_last_segment = V::seti(go_n - 2);
    const V::F go_top = V::set(GradOpacity ? go_table[go_n - 1] : 1.0f);
    const float* go_data = GradOpacity ? go_table.data() : nullptr;
    // Shaded frames read the packed records (4 bytes a voxel) when Packed, otherwise (and
    // with gradient opacity) the (q, gx, gy, gz) records (8 bytes).
    constexpr bool kPacked = Packed && Shade && !GradOpacity;
    const int* records = kPacked ? reinterpret_cast<const int*>(f.vp)
                                 : reinterpret_cast<const int*>(f.vg);
    constexpr int kRecordScale = kPacked ? 4 : 8;  // bytes per record
    const V::I value_mask = V::seti(kPacked ? 0xFFF : 0xFFFF);
    const int* values = reinterpret_cast<const int*>(sm.q);
    const V::I low16 = V::seti(0xFFFF);

    V::F c[3] = {zero, zero, zero}, acc = zero;
    // Lanes still marching: a ray and not yet opaque.
    V::M live = V::igt(g.end, g.begin);
    for (int k = p.first_step; k < p.last_step; ++k) {
        const V::I kv = V::seti(k);
        const V::M active = active_at(g, live, kv);
        if (V::none(active)) {
            if (V::none(live)) break;
            continue;
        }
        V::F pos[3];
        position(g, kv, pos);
        V::M sample = active;
        if constexpr (Skip) {
            // The block of each lane's sample (block_of) and its distance to a visible block.
            V::I b[3];
            const V::I block = block_at(g, pos, b);
            const V::I dist = V::iand(V::template gather<1>(f.distance, block, active), V::seti(0xFF));
            sample = V::mand(active, V::ieq(dist, izero));
            if (V::none(sample)) {
                // No lane samples: the lanes are all in blocks that are not visible. Jump to
                // the nearest of their cube exits when all are far from visible blocks.
                const V::M near = V::mandnot(V::igt(dist, V::seti(1)), active);
                if (V::none(near)) {
                    const V::F radius = V::cvt(V::isub(dist, V::seti(1)));
                    V::F exit = V::set(std::numeric_limits<float>::infinity());
                    for (int a = 0; a < 3; ++a) {
                        const V::F farc = V::add(V::cvt(b[a]), V::mul(V::load(p.sign[a]), radius));
                        const V::F bound = V::sub(V::mul(farc, V::set(static_cast<float>(f.block[a]))),
                                                  V::load(p.origin[a]));
                        exit = V::min(exit, V::mul(bound, V::load(p.inv_d[a])));
                    }
                    // Per active lane, the first sample past its exit, as a step; the nearest.
                    // (A live lane that has not started yet caps the jump at its first step.)
                    alignas(64) float e[N];
                    V::store(e, exit);
                    const unsigned act = V::bits(active), alive = V::bits(live);
                    int next = p.last_step;
                    for (int i = 0; i < N; ++i) {
                        if ((act >> i) & 1u) {
                            const int m = k - p.off[i], lane_end = p.end[i] - p.off[i];
                            next = std::min(next, BlockWalk::end_at(e[i], m + 1, lane_end) + p.off[i]);
                        } else if (((alive >> i) & 1u) && p.begin[i] > k) {
                            next = std::min(next, p.begin[i]);
                        }
                    }
                    k = next - 1;
                }
                continue;
            }
        }
        // Prefetch the cells kPacketPrefetch steps ahead for every lane (marching waits on
        // memory; in steps where no lane samples, the lanes are in empty space and skip on).
        {
            V::F pa[3];
            position(g, V::iadd(kv, V::seti(kPacketPrefetch)), pa);
            alignas(64) int ahead[N];
            V::storei(ahead, cell_at(g, pa, nullptr));
            const char* at = Shade ? reinterpret_cast<const char*>(records)
                                   : reinterpret_cast<const char*>(values);
            constexpr std::ptrdiff_t kSize = Shade ? kRecordScale : 2;  // bytes per voxel read
            for (int i = 0; i < N; ++i) {
                const char* c0 = at + ahead[i] * kSize;
                __builtin_prefetch(c0);
                __builtin_prefetch(c0 + kSize * corner[2]);
                __builtin_prefetch(c0 + kSize * corner[4]);
                __builtin_prefetch(c0 + kSize * corner[6]);
            }
        }
        // The cells (Sampler::cell).
        V::F frac[3];
        const V::I base = cell_at(g, pos, frac);
        // The value at the eight corners (and the x gradient, from the same words).
        V::F q[8];
        V::I lo_words[8];
        if constexpr (Shade) {
            for (int n = 0; n < 8; ++n) {
                lo_words[n] = V::template gather<kRecordScale>(records, V::iadd(base, corner_v[n]), sample);
                q[n] = V::cvt(V::iand(lo_words[n], value_mask));
            }
        } else {
            // Corner pairs along x from the volume: one 32-bit word each (x0 low, x1 high).
            for (int n = 0; n < 8; n += 2) {
                const V::I w = V::template gather<2>(values, V::iadd(base, corner_v[n]), sample);
                q[n] = V::cvt(V::iand(w, low16));
                q[n + 1] = V::cvt(V::template srli<16>(w));
            }
        }
        const V::F v = trilinear(q, frac[0], frac[1], frac[2]);
        // Classification (CompositeRay::add, TransferTable::segment / alpha_at).
        const V::F x = V::mul(v, index_scale);
        V::M keep = V::mandnot(V::lt(x, transparent_below), sample);
        if (V::none(keep)) continue;
        const V::F xc = V::min(last_entry, V::max(zero, x));
        const V::I e = V::imin(V::cvtt(xc), last_segment);
        const V::F fe = V::sub(xc, V::cvt(e));
        const V::I e4 = V::template slli<2>(e);
        V::F alpha = lerp(V::gatherf(rgba + 3, e4, keep), V::gatherf(rgba + 7, e4, keep), fe);
        keep = V::mand(keep, V::nle(alpha, zero));
        if (V::none(keep)) continue;
        V::F gr[3] = {zero, zero, zero};
        if constexpr (kPacked) {
            // The gradient (Sampler::value_packed): the corners decoded from the words already
            // read, interpolated and scaled as the exact records' gradients.
            V::F gc[3][8];
            for (int n = 0; n < 8; ++n) {
                V::F dn[3];
                decode_packed(lo_words[n], dn);
                gc[0][n] = dn[0], gc[1][n] = dn[1], gc[2][n] = dn[2];
            }
            for (int a = 0; a < 3; ++a) gr[a] = V::mul(trilinear(gc[a], frac[0], frac[1], frac[2]), gscale[a]);
        } else if (GradOpacity || shade) {
            // The gradient (x from the records' first words, y and z from their second).
            V::F gx[8], gy[8], gz[8];
            for (int n = 0; n < 8; ++n) {
                const V::I at = V::iadd(base, corner_v[n]);
                if constexpr (!Shade) lo_words[n] = V::template gather<8>(records, at, keep);
                const V::I hi = V::template gather<8>(records + 1, at, keep);
                gx[n] = V::cvt(V::template srai<16>(lo_words[n]));
                gy[n] = V::cvt(V::template srai<16>(V::template slli<16>(hi)));
                gz[n] = V::cvt(V::template srai<16>(hi));
            }
            gr[0] = V::mul(trilinear(gx, frac[0], frac[1], frac[2]), gscale[0]);
            gr[1] = V::mul(trilinear(gy, frac[0], frac[1], frac[2]), gscale[1]);
            gr[2] = V::mul(trilinear(gz, frac[0], frac[1], frac[2]), gscale[2]);
        }
        if constexpr (GradOpacity) {
            // alpha *= TransferTable::gradient_factor(|g|).
            const V::F mag = V::sqrt(dot(gr, gr));
            const V::F gxc = V::min(go_last_entry, V::max(zero, V::mul(mag, go_scale)));
            const V::I ge = V::cvtt(gxc);
            const V::M at_end = V::igt(ge, go_last_segment);
            const V::I ge2 = V::imin(ge, go_last_segment);
            const V::F gf = V::sub(gxc, V::cvt(ge2));
            const V::F factor = V::blend(
                at_end, lerp(V::gatherf(go_data, ge2, keep), V::gatherf(go_data + 1, ge2, keep), gf), go_top);
            alpha = V::mul(alpha, factor);
            keep = V::mand(keep, V::nle(alpha, zero));
            if (V::none(keep)) continue;
        }
        const V::M vis = keep;
        V::F rgb[3];
        for (int ch = 0; ch < 3; ++ch) {
            rgb[ch] = lerp(V::gatherf(rgba + ch, e4, vis), V::gatherf(rgba + ch + 4, e4, vis), fe);
        }
        if (shade) {
            // ShadingSetup::shade.
            const V::F len2 = dot(gr, gr);
            const V::M lit = V::mand(V::gt(len2, V::set(1e-12f)), vis);
            const V::F inv = V::div(one, V::sqrt(len2));
            const V::F ndotl = V::abs(V::mul(dot(gr, l), inv));
            const V::F ndoth = V::abs(V::mul(dot(gr, h), inv));
            const V::F diffuse = V::blend(lit, kd, V::mul(kd, ndotl));
            // ShadingSetup::specular_of.
            const V::F s = V::mul(V::min(one, ndoth), spec_scale);
            const V::I se = V::imin(V::cvtt(s), spec_last);
            const V::F st = V::sub(s, V::cvt(se));
            const V::F s0 = V::gatherf(spec_table, se, lit), s1 = V::gatherf(spec_table + 1, se, lit);
            const V::F spec = V::maskz(lit, lerp(s0, s1, st));
            const V::F kk = V::add(ka, diffuse);
            for (int ch = 0; ch < 3; ++ch) rgb[ch] = V::add(V::mul(rgb[ch], kk), spec);
        }
        // Front-to-back "over" for the lanes that took a visible sample.
        const V::F w = V::mul(V::sub(one, acc), alpha);
        for (int ch = 0; ch < 3; ++ch) c[ch] = V::blend(vis, c[ch], V::add(c[ch], V::mul(w, rgb[ch])));
        acc = V::blend(vis, acc, V::add(acc, w));
        const V::M opaque = V::mand(V::ge(acc, max_opacity), vis);
        live = V::mandnot(opaque, live);
        if (V::none(live)) break;
    }
    alignas(64) float lanes[4][N];
    V::store(lanes[0], c[0]);
    V::store(lanes[1], c[1]);
    V::store(lanes[2], c[2]);
    V::store(lanes[3], acc);
    for (int i = 0; i < N; ++i) {
        for (int ch = 0; ch < 4; ++ch) out[i][ch] = lanes[ch][i];
    }
}

// MIP (Max) or MinIP in packets: each lane keeps its running extremum, a step samples the
// lanes whose block can still change it (ExtremumRay::skip, per sample) and takes the
// extremum with the interpolated value as ExtremumRay::add does; the projection is
// classified per lane at the end (classify_projection), so images equal the single-ray
// march's bit for bit.
template <bool Max, bool Skip>
__attribute__((flatten)) void march_extremum(const Frame& f, const PacketLanes<V::N>& p,
                                             float out[V::N][4]) {
    constexpr int N = V::N;
    const V::I izero = V::izero();
    PacketGeometry g;
    packet_geometry(f, p, g);
    const Sampler& sm = f.sampler;
    // Corner pairs along x (x0 low, x1 high), as in Sampler::value().
    const V::I pair[4] = {izero, V::seti(static_cast<int>(sm.oy)), V::seti(static_cast<int>(sm.oz)),
                          V::seti(static_cast<int>(sm.oz + sm.oy))};
    const int* values = reinterpret_cast<const int*>(sm.q);
    // The block bounds (uint16) gathered as 32-bit words (the arrays are padded by one).
    const int* bounds = reinterpret_cast<const int*>(Max ? f.block_max : f.block_min);
    const V::M live = V::igt(g.end, g.begin);
    V::F best = V::set(Max ? -std::numeric_limits<float>::infinity()
                           : std::numeric_limits<float>::infinity());
    for (int k = p.first_step; k < p.last_step; ++k) {
        const V::I kv = V::seti(k);
        const V::M active = active_at(g, live, kv);
        if (V::none(active)) continue;
        V::F pos[3];
        position(g, kv, pos);
        V::M sample = active;
        if constexpr (Skip) {
            V::I b[3];
            const V::I block = block_at(g, pos, b);
            const V::F bound = V::cvt(V::iand(V::template gather<2>(bounds, block, active), V::seti(0xFFFF)));
            // ExtremumRay::skip: the block cannot beat the running extremum.
            sample = V::mandnot(Max ? V::le(bound, best) : V::ge(bound, best), active);
            if (V::none(sample)) continue;
        }
        V::F frac[3];
        const V::I base = cell_at(g, pos, frac);
        V::F q[8];
        for (int n = 0; n < 4; ++n) {
            const V::I w = V::template gather<2>(values, V::iadd(base, pair[n]), sample);
            q[2 * n] = V::cvt(V::iand(w, V::seti(0xFFFF)));
            q[2 * n + 1] = V::cvt(V::template srli<16>(w));
        }
        const V::F v = trilinear(q, frac[0], frac[1], frac[2]);
        // best = std::max(best, v) (std::min): v where v beats best.
        const V::F better = Max ? V::max(v, best) : V::min(v, best);
        best = V::blend(sample, best, better);
    }
    alignas(64) float lanes[N];
    V::store(lanes, best);
    const unsigned hit = V::bits(live);
    for (int i = 0; i < N; ++i) {
        if ((hit >> i) & 1u) {
            classify_projection(f, lanes[i], out[i]);
        } else {
            out[i][0] = out[i][1] = out[i][2] = out[i][3] = 0.0f;
        }
    }
}

// The packet march of a state (PacketState: composite or extremum).
template <typename State, bool Skip>
void march_state(const Frame& f, const PacketLanes<V::N>& p, float out[V::N][4]) {
    using PS = PacketState<State>;
    if constexpr (PS::kExtremum) {
        march_extremum<PS::kMax, Skip>(f, p, out);
    } else {
        march_composite<PS::kShade, PS::kGradOpacity, PS::kPacked, Skip>(f, p, out);
    }
}
