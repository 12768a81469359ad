/* The row table of a truncation level: the z ranges of a particle's window rows inside a ball.
 *
 * The same computation, operation for operation, as spectral_kernels.fill_rows / level_rows (the
 * numba reference, which also builds the configuration's own table), so that a level built here is
 * bitwise the table numba builds and both kernel sets see the same support.  A rigidity iteration
 * builds up to four levels per configuration; in numba each took 5-10 ms at 4000 spheres on two
 * threads, a sixth of a fused single-precision solve.  The dipole range is computed even where the
 * two balls coincide (numba copies it there; the integers are the same): a level's own dipole ball
 * is always the smaller one.
 */

#ifndef FCM_STENCIL_ROWS_H
#define FCM_STENCIL_ROWS_H

#include <math.h>
#include <stdint.h>

/* Window positions [*k0, *k1) of a z row at squared in-plane distance r2 inside a ball of squared
 * radius radius2, for a particle at height yz whose window starts at grid index loz and holds mz
 * points (empty: *k1 <= *k0). */
static inline void z_range(double yz, double r2, double radius2, double hz, int64_t loz, int64_t mz, int64_t *k0,
                           int64_t *k1) {
    if (r2 > radius2) {
        *k0 = *k1 = 0;
        return;
    }
    double s = sqrt(radius2 - r2);
    int64_t lo = (int64_t)ceil((yz - s) / hz) - loz, hi = (int64_t)floor((yz + s) / hz) - loz + 1;
    *k0 = lo > 0 ? lo : 0;
    *k1 = hi < mz ? hi : mz;
}

/* [*lo, *hi): the first m displacements d with |d| <= cut (empty: lo = hi). */
static inline void inside_ball(const double *d, int64_t m, double cut, int64_t *lo, int64_t *hi) {
    int64_t a0 = m, a1 = 0;
    for (int64_t a = 0; a < m; a++)
        if (d[a] * d[a] <= cut * cut) {
            if (a < a0) a0 = a;
            a1 = a + 1;
        }
    *lo = a0;
    *hi = a1 > a0 ? a1 : a0;
}

/* The entries (k0, k1, d0, d1) of a row as the table holds them: d0, d1 clipped into [k0, k1). */
static inline void row_entries(int64_t k0, int64_t k1, int64_t d0, int64_t d1, int64_t *v) {
    if (d1 <= d0) d0 = d1 = k0;
    int64_t lo = d0 > k0 ? d0 : k0, hi = d1 < k1 ? d1 : k1;
    v[0] = k0;
    v[1] = k1;
    v[2] = lo;
    v[3] = hi > lo ? hi : lo;
}

static inline void store_row(void *rows, int row_bytes, int64_t at, const int64_t *v) {
    for (int q = 0; q < 4; q++) {
        if (row_bytes == 1) ((uint8_t *)rows)[at + q] = (uint8_t)v[q];
        else ((uint16_t *)rows)[at + q] = (uint16_t)v[q];
    }
}

#ifdef __AVX2__
#include <immintrin.h>

/* z_range of four rows at once, in doubles: the same IEEE operations (sqrt, division, ceil, floor
 * are correctly rounded), so the same integers; empty rows give 0, 0. */
static inline void z_range4(__m256d yz, __m256d r2, __m256d radius2, __m256d hz, __m256d loz, __m256d mz, __m256d *k0,
                            __m256d *k1) {
    __m256d out = _mm256_cmp_pd(r2, radius2, _CMP_GT_OQ);
    __m256d s = _mm256_sqrt_pd(_mm256_andnot_pd(out, _mm256_sub_pd(radius2, r2)));
    __m256d lo = _mm256_round_pd(_mm256_div_pd(_mm256_sub_pd(yz, s), hz), _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC);
    __m256d hi = _mm256_round_pd(_mm256_div_pd(_mm256_add_pd(yz, s), hz), _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
    lo = _mm256_max_pd(_mm256_sub_pd(lo, loz), _mm256_setzero_pd());
    hi = _mm256_min_pd(_mm256_add_pd(_mm256_sub_pd(hi, loz), _mm256_set1_pd(1.0)), mz);
    *k0 = _mm256_andnot_pd(out, lo);
    *k1 = _mm256_andnot_pd(out, hi);
}
#endif

/* rows of particle p (M x M x 4 entries of row_bytes bytes, ROW_K0, K1, D0, D1) for the window
 * rows [a0, a1) x [b0, b1): the z ranges inside the ball of radius cut and inside the ball of
 * radius cut_d (clipped to the first).  dx, dy: the particle's x and y displacements. */
static void fill_level_rows(void *rows, int row_bytes, int64_t m, const double *dx, const double *dy, double yz,
                            int64_t loz, int64_t mz, double cut, double cut_d, double hz, int64_t a0, int64_t a1,
                            int64_t b0, int64_t b1) {
    double rc2 = cut * cut, rd2 = cut_d * cut_d;
    for (int64_t a = a0; a < a1; a++) {
#ifdef __AVX2__
        const __m256d x2 = _mm256_set1_pd(dx[a] * dx[a]), vyz = _mm256_set1_pd(yz), vhz = _mm256_set1_pd(hz);
        const __m256d vloz = _mm256_set1_pd((double)loz), vmz = _mm256_set1_pd((double)mz);
        const __m256d vrc2 = _mm256_set1_pd(rc2), vrd2 = _mm256_set1_pd(rd2);
        for (int64_t b = b0; b < b1; b += 4) {
            int n = b1 - b < 4 ? (int)(b1 - b) : 4; /* the last block's lanes beyond b1 are not read or stored */
            __m256i in = _mm256_cmpgt_epi64(_mm256_set1_epi64x(n), _mm256_setr_epi64x(0, 1, 2, 3));
            __m256d y = _mm256_maskload_pd(dy + b, in), r2 = _mm256_add_pd(x2, _mm256_mul_pd(y, y));
            __m256d k[4];
            z_range4(vyz, r2, vrc2, vhz, vloz, vmz, &k[0], &k[1]);
            z_range4(vyz, r2, vrd2, vhz, vloz, vmz, &k[2], &k[3]);
            double e[4][4];
            for (int q = 0; q < 4; q++) _mm256_storeu_pd(e[q], k[q]);
            for (int j = 0; j < n; j++) {
                int64_t v[4];
                row_entries((int64_t)e[0][j], (int64_t)e[1][j], (int64_t)e[2][j], (int64_t)e[3][j], v);
                store_row(rows, row_bytes, 4 * (a * m + b + j), v);
            }
        }
#else
        for (int64_t b = b0; b < b1; b++) {
            double r2 = dx[a] * dx[a] + dy[b] * dy[b];
            int64_t k0, k1, d0, d1, v[4];
            z_range(yz, r2, rc2, hz, loz, mz, &k0, &k1);
            z_range(yz, r2, rd2, hz, loz, mz, &d0, &d1);
            row_entries(k0, k1, d0, d1, v);
            store_row(rows, row_bytes, 4 * (a * m + b), v);
        }
#endif
    }
}

#endif /* FCM_STENCIL_ROWS_H */
