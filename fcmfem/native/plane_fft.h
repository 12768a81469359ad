/* The x and y passes of a fused single-precision solve, with the projection between them, in float.
 *
 * With its z transforms in the tiles (column_fft.h), a fused solve still handed the x and y passes
 * to pocketfft and projected in a pass of its own: five reads and writes of the grid's z spectra
 * (3,nx,ny,nz/2+1) per solve.  Here it is three:
 *   stage 0  the y transforms, one (component, x) slab at a time (ny x nzh complex: in L2);
 *   stage 1  for one y at a time, the x transforms of the three components, the projection of
 *            eq 2-10, u_hat = (I - k k / k^2) f_hat / (mu k^2), and the inverse x transforms, so the
 *            projection reads the spectra while they are in registers and cache;
 *   stage 2  the inverse y transforms.
 * The transforms are the complex radix-2 FFTs of column_fft.h (complex_fft8) with the 8 lanes of a
 * vector holding 8 consecutive kz: a group's 8 interleaved complex floats are split into a vector
 * of real parts and one of imaginary parts (lanes in GROUP_ORDER, undone on the way back), so that
 * every butterfly is a plain vector operation on 8 independent transforms.  Conventions are
 * pocketfft's c2c: unnormalised both ways, forward sign -1.  Lengths: powers of two from 8
 * (plane_fft_supported); the last group of kz (nz/2 + 1 is odd) runs with its lanes padded by zeros.
 */

#ifndef FCM_PLANE_FFT_H
#define FCM_PLANE_FFT_H

#include <string.h>

#include "column_fft.h"

/* True for the x and y extents these passes take (complex lengths: powers of two from 8). */
static inline int plane_fft_supported(int64_t n) { return column_fft_supported(2 * n); }

#ifdef __AVX2__

/* A complex transform of length L is complex_fft8 of a ColumnFFT made for 2L (its half is L). */
static int plane_fft_init(ColumnFFT *p, int64_t n) { return column_fft_init(p, 2 * n); }

/* Lane q of a group's vectors holds kz0 + GROUP_ORDER[q]: the order split_group leaves them in. */
static inline __m256i group_order(void) { return _mm256_setr_epi32(0, 1, 4, 5, 2, 3, 6, 7); }

/* re, im = the real and imaginary parts of the `lanes` (<= 8) complex floats at p, interleaved
 * there; the lanes beyond read as zeros. */
static inline void split_group(const float *p, int lanes, __m256 *re, __m256 *im) {
    __m256 a, b;
    if (lanes == 8) {
        a = _mm256_loadu_ps(p);
        b = _mm256_loadu_ps(p + 8);
    } else {
        float t[16] = {0};
        memcpy(t, p, sizeof(float) * 2 * (size_t)lanes);
        a = _mm256_loadu_ps(t);
        b = _mm256_loadu_ps(t + 8);
    }
    *re = _mm256_shuffle_ps(a, b, _MM_SHUFFLE(2, 0, 2, 0));
    *im = _mm256_shuffle_ps(a, b, _MM_SHUFFLE(3, 1, 3, 1));
}

/* The inverse of split_group: the first `lanes` complex floats of (re, im) into p, interleaved. */
static inline void join_group(float *p, int lanes, __m256 re, __m256 im) {
    __m256 a = _mm256_unpacklo_ps(re, im), b = _mm256_unpackhi_ps(re, im);
    if (lanes == 8) {
        _mm256_storeu_ps(p, a);
        _mm256_storeu_ps(p + 8, b);
    } else {
        float t[16];
        _mm256_storeu_ps(t, a);
        _mm256_storeu_ps(t + 8, b);
        memcpy(p, t, sizeof(float) * 2 * (size_t)lanes);
    }
}

/* The `lanes` floats at p as a vector in the group's lane order (zeros beyond). */
static inline __m256 group_vector(const float *p, int lanes) {
    float t[8] = {0};
    memcpy(t, p, sizeof(float) * (size_t)lanes);
    return _mm256_permutevar8x32_ps(_mm256_loadu_ps(t), group_order());
}

/* Stage 0 (sign -1) or 2 (sign +1): the y transforms of slab (3 nx slabs: component c, index x) of
 * the spectra fh.  re, im: ny vectors of scratch each. */
static void y_pass(float *fh, int64_t slab, int64_t ny, int64_t nzh, const ColumnFFT *py, int sign, __m256 *re,
                   __m256 *im) {
    float *base = fh + 2 * slab * ny * nzh;
    for (int64_t k0 = 0; k0 < nzh; k0 += 8) {
        int lanes = nzh - k0 < 8 ? (int)(nzh - k0) : 8;
        for (int64_t y = 0; y < ny; y++) split_group(base + 2 * (y * nzh + k0), lanes, &re[py->rev[y]], &im[py->rev[y]]);
        complex_fft8(py, re, im, sign);
        for (int64_t y = 0; y < ny; y++) join_group(base + 2 * (y * nzh + k0), lanes, re[y], im[y]);
    }
}

/* The projected (a, b, c) of one mode group at wavenumbers (kx, ky, kz) with w = 1/k^2 (0 where the
 * mode is dropped): u = (f - k (k.f) w) mu^-1 w, in place on one part (real or imaginary). */
static inline void project_part(__m256 *a, __m256 *b, __m256 *c, __m256 kx, __m256 ky, __m256 kz, __m256 w,
                                __m256 s) {
    __m256 kf = _mm256_mul_ps(_mm256_fmadd_ps(kz, *c, _mm256_fmadd_ps(ky, *b, _mm256_mul_ps(kx, *a))), w);
    *a = _mm256_mul_ps(_mm256_fnmadd_ps(kx, kf, *a), s);
    *b = _mm256_mul_ps(_mm256_fnmadd_ps(ky, kf, *b), s);
    *c = _mm256_mul_ps(_mm256_fnmadd_ps(kz, kf, *c), s);
}

/* Stage 1 for plane y: the x transforms of the three components, the projection, and the inverse x
 * transforms.  kx (nx), ky (ny), kz (nzh): wavenumbers; inv_k2 (nx,ny,nzh); work: 6 nx vectors. */
static void x_project(float *fh, int64_t y, int64_t nx, int64_t ny, int64_t nzh, const ColumnFFT *px,
                      const float *kx, const float *ky, const float *kz, const float *inv_k2, float inv_mu,
                      __m256 *work) {
    __m256 *re[3] = {work, work + 2 * nx, work + 4 * nx}, *im[3] = {work + nx, work + 3 * nx, work + 5 * nx};
    const int32_t *rev = px->rev;
    const int64_t cs = 2 * nx * ny * nzh; /* floats per component */
    const __m256 kyv = _mm256_set1_ps(ky[y]), mu = _mm256_set1_ps(inv_mu);
    for (int64_t k0 = 0; k0 < nzh; k0 += 8) {
        int lanes = nzh - k0 < 8 ? (int)(nzh - k0) : 8;
        for (int c = 0; c < 3; c++) {
            for (int64_t x = 0; x < nx; x++)
                split_group(fh + c * cs + 2 * ((x * ny + y) * nzh + k0), lanes, &re[c][rev[x]], &im[c][rev[x]]);
            complex_fft8(px, re[c], im[c], -1);
        }
        const __m256 kzv = group_vector(kz + k0, lanes);
        for (int64_t x = 0; x < nx; x++) {
            __m256 w = group_vector(inv_k2 + (x * ny + y) * nzh + k0, lanes), kxv = _mm256_set1_ps(kx[x]);
            __m256 s = _mm256_mul_ps(mu, w);
            project_part(&re[0][x], &re[1][x], &re[2][x], kxv, kyv, kzv, w, s);
            project_part(&im[0][x], &im[1][x], &im[2][x], kxv, kyv, kzv, w, s);
        }
        /* the inverse transform takes its input in bit-reversed order (an involution: swaps) */
        for (int64_t x = 0; x < nx; x++) {
            int64_t r = rev[x];
            if (r <= x) continue;
            for (int c = 0; c < 3; c++) {
                __m256 t = re[c][x];
                re[c][x] = re[c][r];
                re[c][r] = t;
                t = im[c][x];
                im[c][x] = im[c][r];
                im[c][r] = t;
            }
        }
        for (int c = 0; c < 3; c++) {
            complex_fft8(px, re[c], im[c], 1);
            for (int64_t x = 0; x < nx; x++)
                join_group(fh + c * cs + 2 * ((x * ny + y) * nzh + k0), lanes, re[c][x], im[c][x]);
        }
    }
}

#endif /* __AVX2__ */

#endif /* FCM_PLANE_FFT_H */
