/* The row kernels of spectral_simd.c for one element type: included there once for double (4 lanes
 * per AVX2 vector) and once for float (8 lanes), so that both precisions run the same terms in
 * the same order.  The including file defines:
 *   ROW_T, ROW_NAME(x)  the element type and the name of function x for it;
 *   ROW_ACC             the type of the filter's 12 running sums (a vector of ROW_T with AVX2);
 *   with AVX2: V (the vector), V_LANES, V_STEP (0, 1, .., V_LANES-1), V_SET1, V_ZERO, V_LOAD,
 *   V_STORE, V_ADD, V_FMA, V_MASKLOAD and V_INSIDE(pos, lo, hi) (the integer mask lo <= pos < hi).
 *
 * spread_row: col[t] += a ezm[t] (t in [k0,k1)) + b ezd[t] + c ezz[t] (t in [d0,d1)) for the 3
 * components col, col + stride, col + 2 stride, with col = base + zoff.  terms is a constant at
 * every call, so each term set gets its own loop.
 *
 * filter_row: adds one row's terms to a particle's 12 filter sums: V_q += gm sum u_q ezm over
 * [k0,k1), A_q0 += gx sum u_q ezd, A_q1 += gy sum u_q ezd over [d0,d1), A_q2 += gd sum u_q ezz
 * over [d0,d1) (acc[0..2] = V, acc[3 + 3q + j] = A_qj); dip = 0 (a row outside the dipole ball)
 * skips the A terms.  With AVX2 the sums stay V_LANES wide across rows.
 *
 * Rows are cut into blocks of V_LANES points aligned in the buffer (32 bytes), from the first
 * block of the row's range to its last, every block masked: the trip count and the branches are
 * the same for every row of a particle's range length, and a mispredicted branch costs more than
 * a masked block.  The window position t of a block may start below 0; masked loads never touch
 * masked lanes.  The file undefines its parameters at its end.
 */

#ifdef __AVX2__
/* The first block of V_LANES buffer points (aligned) of a row whose range starts at window
 * position lo, and into pos the window positions of its lanes. */
static inline i64 ROW_NAME(first_block)(i64 zoff, i64 lo, V *pos) {
    i64 g = (zoff + lo) & ~(i64)(V_LANES - 1);
    *pos = V_ADD(V_SET1((ROW_T)(g - zoff)), V_STEP);
    return g;
}
#endif

static inline __attribute__((always_inline)) void ROW_NAME(spread_row)(
    ROW_T *restrict base, i64 zoff, i64 stride, const ROW_T *ezm, const ROW_T *ezd, const ROW_T *ezz, i64 k0, i64 k1,
    i64 d0, i64 d1, const double *a, const double *b, const double *c, const int terms) {
    i64 lo = terms == TERMS_DIP ? d0 : k0, hi = terms == TERMS_DIP ? d1 : k1; /* [d0,d1) lies in [k0,k1) */
    if (hi <= lo) return;
#ifdef __AVX2__
    V a0, a1, a2, b0, b1, b2, c0, c1, c2;
    if (terms & TERMS_MONO) { a0 = V_SET1((ROW_T)a[0]); a1 = V_SET1((ROW_T)a[1]); a2 = V_SET1((ROW_T)a[2]); }
    if (terms & TERMS_DIP) {
        b0 = V_SET1((ROW_T)b[0]); b1 = V_SET1((ROW_T)b[1]); b2 = V_SET1((ROW_T)b[2]);
        c0 = V_SET1((ROW_T)c[0]); c1 = V_SET1((ROW_T)c[1]); c2 = V_SET1((ROW_T)c[2]);
    }
    V lo_m = V_SET1((ROW_T)k0), hi_m = V_SET1((ROW_T)k1);
    V lo_d = V_SET1((ROW_T)d0), hi_d = V_SET1((ROW_T)d1);
    V pos;
    i64 g = ROW_NAME(first_block)(zoff, lo, &pos);
    const V width = V_SET1((ROW_T)V_LANES);
    for (; g < zoff + hi; g += V_LANES, pos = V_ADD(pos, width)) {
        i64 t = g - zoff;
        ROW_T *p0 = base + g, *p1 = p0 + stride, *p2 = p1 + stride;
        V f0 = V_LOAD(p0), f1 = V_LOAD(p1), f2 = V_LOAD(p2);
        if (terms & TERMS_MONO) {
            V u = V_MASKLOAD(ezm + t, V_INSIDE(pos, lo_m, hi_m));
            f0 = V_FMA(a0, u, f0); f1 = V_FMA(a1, u, f1); f2 = V_FMA(a2, u, f2);
        }
        if (terms & TERMS_DIP) {
            __m256i in = V_INSIDE(pos, lo_d, hi_d);
            V v = V_MASKLOAD(ezd + t, in), w = V_MASKLOAD(ezz + t, in);
            f0 = V_FMA(b0, v, V_FMA(c0, w, f0));
            f1 = V_FMA(b1, v, V_FMA(c1, w, f1));
            f2 = V_FMA(b2, v, V_FMA(c2, w, f2));
        }
        V_STORE(p0, f0); V_STORE(p1, f1); V_STORE(p2, f2);
    }
#else
    ROW_T *col = base + zoff;
    for (i64 t = lo; t < hi; t++) {
        ROW_T u = ((terms & TERMS_MONO) && t >= k0 && t < k1) ? ezm[t] : (ROW_T)0;
        int in = (terms & TERMS_DIP) && t >= d0 && t < d1;
        ROW_T v = in ? ezd[t] : (ROW_T)0, w = in ? ezz[t] : (ROW_T)0;
        for (int q = 0; q < 3; q++)
            col[t + q * stride] += ((terms & TERMS_MONO) ? (ROW_T)a[q] * u : (ROW_T)0) +
                                   ((terms & TERMS_DIP) ? (ROW_T)b[q] * v + (ROW_T)c[q] * w : (ROW_T)0);
    }
#endif
}

static inline __attribute__((always_inline)) void ROW_NAME(filter_row)(
    const ROW_T *restrict base, i64 zoff, i64 stride, const ROW_T *ezm, const ROW_T *ezd, const ROW_T *ezz, i64 k0,
    i64 k1, i64 d0, i64 d1, ROW_T gm, ROW_T gx, ROW_T gy, ROW_T gd, ROW_ACC *acc, const int dip) {
    i64 lo = k0 < d0 ? k0 : d0, hi = k1 > d1 ? k1 : d1;
    if (hi <= lo) return;
#ifdef __AVX2__
    V m0 = V_ZERO, m1 = m0, m2 = m0, s0 = m0, s1 = m0, s2 = m0, z0 = m0, z1 = m0, z2 = m0;
    V lo_m = V_SET1((ROW_T)k0), hi_m = V_SET1((ROW_T)k1);
    V lo_d = V_SET1((ROW_T)d0), hi_d = V_SET1((ROW_T)d1);
    V pos;
    i64 g = ROW_NAME(first_block)(zoff, lo, &pos);
    const V width = V_SET1((ROW_T)V_LANES);
    for (; g < zoff + hi; g += V_LANES, pos = V_ADD(pos, width)) {
        i64 t = g - zoff;
        const ROW_T *p0 = base + g;
        V u0 = V_LOAD(p0), u1 = V_LOAD(p0 + stride), u2 = V_LOAD(p0 + 2 * stride);
        V e = V_MASKLOAD(ezm + t, V_INSIDE(pos, lo_m, hi_m));
        m0 = V_FMA(u0, e, m0); m1 = V_FMA(u1, e, m1); m2 = V_FMA(u2, e, m2);
        if (dip) {
            __m256i in_d = V_INSIDE(pos, lo_d, hi_d);
            V v = V_MASKLOAD(ezd + t, in_d), w = V_MASKLOAD(ezz + t, in_d);
            s0 = V_FMA(u0, v, s0); s1 = V_FMA(u1, v, s1); s2 = V_FMA(u2, v, s2);
            z0 = V_FMA(u0, w, z0); z1 = V_FMA(u1, w, z1); z2 = V_FMA(u2, w, z2);
        }
    }
    V wm = V_SET1(gm), wx = V_SET1(gx), wy = V_SET1(gy), wd = V_SET1(gd);
    V ms[3] = {m0, m1, m2}, ss[3] = {s0, s1, s2}, zs[3] = {z0, z1, z2};
    for (int q = 0; q < 3; q++) {
        acc[q] = V_FMA(wm, ms[q], acc[q]);
        if (!dip) continue;
        acc[3 + 3 * q] = V_FMA(wx, ss[q], acc[3 + 3 * q]);
        acc[4 + 3 * q] = V_FMA(wy, ss[q], acc[4 + 3 * q]);
        acc[5 + 3 * q] = V_FMA(wd, zs[q], acc[5 + 3 * q]);
    }
#else
    const ROW_T *col = base + zoff;
    ROW_T m[3] = {0}, sd[3] = {0}, sz[3] = {0};
    for (i64 t = lo; t < hi; t++) {
        ROW_T e = (t >= k0 && t < k1) ? ezm[t] : (ROW_T)0;
        int in = t >= d0 && t < d1;
        ROW_T v = in ? ezd[t] : (ROW_T)0, w = in ? ezz[t] : (ROW_T)0;
        for (int q = 0; q < 3; q++) {
            ROW_T u = col[t + q * stride];
            m[q] += u * e; sd[q] += u * v; sz[q] += u * w;
        }
    }
    for (int q = 0; q < 3; q++) {
        acc[q] += gm * m[q];
        if (!dip) continue;
        acc[3 + 3 * q] += gx * sd[q];
        acc[4 + 3 * q] += gy * sd[q];
        acc[5 + 3 * q] += gd * sz[q];
    }
#endif
}

#undef ROW_T
#undef ROW_NAME
#undef ROW_ACC
#undef V
#undef V_LANES
#undef V_STEP
#undef V_SET1
#undef V_ZERO
#undef V_LOAD
#undef V_STORE
#undef V_ADD
#undef V_FMA
#undef V_MASKLOAD
#undef V_INSIDE
