/* Real FFTs along z of 8 grid columns at once, in float, for the fused single-precision solve.
 *
 * A single-precision solve spends about a third of its transforms on the z pass: one read and one
 * write of the whole grid each way (spectral.py).  Done by the tile kernels while a tile's columns
 * are in cache, the pass costs its arithmetic only: spread_tile transforms its folded columns and
 * writes their half spectra, and filter_tile reads half spectra and transforms them back into its
 * buffer (pocketfft keeps the x and y passes).
 *
 * The transform of a real column x of even length N = 2M is that of the complex column
 * z_n = x_2n + i x_2n+1 of length M (radix 2, decimation in time), untangled into the half
 * spectrum X_k, k = 0..M; the inverse runs the same steps backwards.  The 8 lanes of a vector hold
 * 8 columns, so every butterfly is a plain vector operation; an 8 x 8 transpose turns 8 columns'
 * runs of z into lanes and back.  Conventions are pocketfft's: forward unnormalised,
 * X_k = sum_n x_n e^{-2 pi i k n / N}; the inverse is unnormalised too (N x) and ignores the
 * imaginary parts of X_0 and X_M.  Lengths: powers of two from 16 (column_fft_supported).
 */

#ifndef FCM_COLUMN_FFT_H
#define FCM_COLUMN_FFT_H

#include <math.h>
#include <stdint.h>
#include <stdlib.h>

/* Twiddles and bit reversal of one length; built per call of the kernels, per thread. */
typedef struct {
    int64_t n, half;      /* N and M = N/2 */
    float *cw, *sw;       /* cos, sin (2 pi k / N), k = 0..M */
    int32_t *rev;         /* bit reversal of 0..M-1 */
} ColumnFFT;

/* True for the lengths these transforms take: powers of two from 16. */
static inline int column_fft_supported(int64_t n) { return n >= 16 && (n & (n - 1)) == 0; }

static int column_fft_init(ColumnFFT *p, int64_t n) {
    p->n = n;
    p->half = n / 2;
    p->cw = malloc(sizeof(float) * (size_t)(p->half + 1));
    p->sw = malloc(sizeof(float) * (size_t)(p->half + 1));
    p->rev = malloc(sizeof(int32_t) * (size_t)p->half);
    if (!p->cw || !p->sw || !p->rev) return 0;
    for (int64_t k = 0; k <= p->half; k++) {
        double a = 6.283185307179586476925286766559 * (double)k / (double)n;
        p->cw[k] = 4 * k == n ? 0.0f : (float)cos(a); /* exact zeros at pi/2 and pi */
        p->sw[k] = 2 * k == n ? 0.0f : (float)sin(a);
    }
    int bits = 0;
    while ((INT64_C(1) << bits) < p->half) bits++;
    for (int64_t k = 0; k < p->half; k++) {
        int64_t r = 0;
        for (int b = 0; b < bits; b++) r |= ((k >> b) & 1) << (bits - 1 - b);
        p->rev[k] = (int32_t)r;
    }
    return 1;
}

static void column_fft_free(ColumnFFT *p) {
    free(p->cw);
    free(p->sw);
    free(p->rev);
}

#ifdef __AVX2__
#include <immintrin.h>

/* r[i][j] <- r[j][i] for an 8 x 8 block of floats. */
static inline void transpose8(__m256 *r) {
    __m256 t0 = _mm256_unpacklo_ps(r[0], r[1]), t1 = _mm256_unpackhi_ps(r[0], r[1]);
    __m256 t2 = _mm256_unpacklo_ps(r[2], r[3]), t3 = _mm256_unpackhi_ps(r[2], r[3]);
    __m256 t4 = _mm256_unpacklo_ps(r[4], r[5]), t5 = _mm256_unpackhi_ps(r[4], r[5]);
    __m256 t6 = _mm256_unpacklo_ps(r[6], r[7]), t7 = _mm256_unpackhi_ps(r[6], r[7]);
    __m256 u0 = _mm256_shuffle_ps(t0, t2, _MM_SHUFFLE(1, 0, 1, 0)), u1 = _mm256_shuffle_ps(t0, t2, _MM_SHUFFLE(3, 2, 3, 2));
    __m256 u2 = _mm256_shuffle_ps(t1, t3, _MM_SHUFFLE(1, 0, 1, 0)), u3 = _mm256_shuffle_ps(t1, t3, _MM_SHUFFLE(3, 2, 3, 2));
    __m256 u4 = _mm256_shuffle_ps(t4, t6, _MM_SHUFFLE(1, 0, 1, 0)), u5 = _mm256_shuffle_ps(t4, t6, _MM_SHUFFLE(3, 2, 3, 2));
    __m256 u6 = _mm256_shuffle_ps(t5, t7, _MM_SHUFFLE(1, 0, 1, 0)), u7 = _mm256_shuffle_ps(t5, t7, _MM_SHUFFLE(3, 2, 3, 2));
    r[0] = _mm256_permute2f128_ps(u0, u4, 0x20); r[1] = _mm256_permute2f128_ps(u1, u5, 0x20);
    r[2] = _mm256_permute2f128_ps(u2, u6, 0x20); r[3] = _mm256_permute2f128_ps(u3, u7, 0x20);
    r[4] = _mm256_permute2f128_ps(u0, u4, 0x31); r[5] = _mm256_permute2f128_ps(u1, u5, 0x31);
    r[6] = _mm256_permute2f128_ps(u2, u6, 0x31); r[7] = _mm256_permute2f128_ps(u3, u7, 0x31);
}

/* In place, M = p->half points in bit-reversed order in (re, im) -> their DFT in natural order;
 * sign -1 (forward) or +1, unnormalised. */
static void complex_fft8(const ColumnFFT *p, __m256 *re, __m256 *im, int sign) {
    int64_t m = p->half;
    for (int64_t len = 2; len <= m; len <<= 1) {
        int64_t half = len >> 1, step = p->n / len; /* W_len^k = W_N^(k N / len) */
        for (int64_t k = 0; k < half; k++) {
            __m256 wr = _mm256_set1_ps(p->cw[k * step]), wi = _mm256_set1_ps(sign * p->sw[k * step]);
            for (int64_t s = k; s < m; s += len) {
                __m256 br = re[s + half], bi = im[s + half];
                __m256 tr = _mm256_fmsub_ps(br, wr, _mm256_mul_ps(bi, wi));
                __m256 ti = _mm256_fmadd_ps(br, wi, _mm256_mul_ps(bi, wr));
                re[s + half] = _mm256_sub_ps(re[s], tr); im[s + half] = _mm256_sub_ps(im[s], ti);
                re[s] = _mm256_add_ps(re[s], tr); im[s] = _mm256_add_ps(im[s], ti);
            }
        }
    }
}

/* Half spectra (xr, xi: M + 1 vectors) of 8 real columns col[c][0..N).  re, im: M vectors of scratch. */
static void rfft8(const ColumnFFT *p, const float *const *col, __m256 *re, __m256 *im, __m256 *xr, __m256 *xi) {
    int64_t n = p->n, m = p->half;
    for (int64_t z = 0; z < n; z += 8) {
        __m256 r[8];
        for (int c = 0; c < 8; c++) r[c] = _mm256_loadu_ps(col[c] + z);
        transpose8(r); /* r[q]: point z + q of the 8 columns */
        for (int q = 0; q < 8; q += 2) {
            int32_t at = p->rev[(z + q) / 2];
            re[at] = r[q];
            im[at] = r[q + 1];
        }
    }
    complex_fft8(p, re, im, -1);
    const __m256 half = _mm256_set1_ps(0.5f);
    for (int64_t k = 0; k <= m / 2; k++) {
        int64_t j = k == 0 ? 0 : m - k; /* Z_M = Z_0 */
        __m256 er = _mm256_mul_ps(half, _mm256_add_ps(re[k], re[j])), ei = _mm256_mul_ps(half, _mm256_sub_ps(im[k], im[j]));
        __m256 or_ = _mm256_mul_ps(half, _mm256_add_ps(im[k], im[j])), oi = _mm256_mul_ps(half, _mm256_sub_ps(re[j], re[k]));
        __m256 c = _mm256_set1_ps(p->cw[k]), s = _mm256_set1_ps(p->sw[k]);
        __m256 wr = _mm256_fmadd_ps(c, or_, _mm256_mul_ps(s, oi)); /* W^k O, W^k = c - i s */
        __m256 wi = _mm256_fmsub_ps(c, oi, _mm256_mul_ps(s, or_));
        xr[k] = _mm256_add_ps(er, wr);
        xi[k] = _mm256_add_ps(ei, wi);
        xr[m - k] = _mm256_sub_ps(er, wr); /* X_(M-k) = conj(E - W^k O) */
        xi[m - k] = _mm256_sub_ps(wi, ei);
    }
}

/* out[c][0..2M+2) = the half spectrum (re, im interleaved) of column c, for the first `lanes` columns. */
static void store_spectra8(const ColumnFFT *p, const __m256 *xr, const __m256 *xi, float *const *out, int lanes) {
    int64_t m = p->half;
    for (int64_t k = 0; k < m; k += 4) {
        __m256 r[8] = {xr[k], xi[k], xr[k + 1], xi[k + 1], xr[k + 2], xi[k + 2], xr[k + 3], xi[k + 3]};
        transpose8(r); /* r[c]: X_k..X_k+3 of column c, interleaved */
        for (int c = 0; c < lanes; c++) _mm256_storeu_ps(out[c] + 2 * k, r[c]);
    }
    float lr[8], li[8];
    _mm256_storeu_ps(lr, xr[m]);
    _mm256_storeu_ps(li, xi[m]);
    for (int c = 0; c < lanes; c++) {
        out[c][2 * m] = lr[c];
        out[c][2 * m + 1] = li[c];
    }
}

/* Real columns col[c][0..N) (the first `lanes`), floats or (to_double) doubles, = the unnormalised
 * inverse of the half spectra in[c] (interleaved, M + 1 values); in[c] of the other lanes is read
 * but unused.  re, im: M vectors, xr, xi: M + 1 vectors of scratch. */
static void irfft8(const ColumnFFT *p, const float *const *in, void *const *col, int lanes, int to_double, __m256 *re,
                   __m256 *im, __m256 *xr, __m256 *xi) {
    int64_t n = p->n, m = p->half;
    for (int64_t k = 0; k < m; k += 4) {
        __m256 r[8];
        for (int c = 0; c < 8; c++) r[c] = _mm256_loadu_ps(in[c] + 2 * k);
        transpose8(r);
        for (int q = 0; q < 4; q++) {
            xr[k + q] = r[2 * q];
            xi[k + q] = r[2 * q + 1];
        }
    }
    float lr[8], li[8];
    for (int c = 0; c < 8; c++) {
        lr[c] = in[c][2 * m];
        li[c] = in[c][2 * m + 1];
    }
    xr[m] = _mm256_loadu_ps(lr);
    xi[m] = _mm256_setzero_ps();
    xi[0] = _mm256_setzero_ps();
    (void)li;
    /* Z'_k = A + i P, Z'_(M-k) = conj(A) + i conj(P): A = X_k + conj(X_(M-k)), P = W^-k (X_k - conj(X_(M-k))) */
    for (int64_t k = 0; k <= m / 2; k++) {
        int64_t j = m - k;
        __m256 ar = _mm256_add_ps(xr[k], xr[j]), ai = _mm256_sub_ps(xi[k], xi[j]);
        __m256 br = _mm256_sub_ps(xr[k], xr[j]), bi = _mm256_add_ps(xi[k], xi[j]);
        __m256 c = _mm256_set1_ps(p->cw[k]), s = _mm256_set1_ps(p->sw[k]);
        __m256 pr = _mm256_fmsub_ps(c, br, _mm256_mul_ps(s, bi)), pi = _mm256_fmadd_ps(c, bi, _mm256_mul_ps(s, br));
        re[p->rev[k]] = _mm256_sub_ps(ar, pi);
        im[p->rev[k]] = _mm256_add_ps(ai, pr);
        if (k > 0 && j != k) {
            re[p->rev[j]] = _mm256_add_ps(ar, pi);
            im[p->rev[j]] = _mm256_sub_ps(pr, ai);
        }
    }
    complex_fft8(p, re, im, 1);
    for (int64_t z = 0; z < n; z += 8) {
        __m256 r[8];
        for (int q = 0; q < 8; q += 2) {
            r[q] = re[(z + q) / 2];
            r[q + 1] = im[(z + q) / 2];
        }
        transpose8(r); /* r[c]: points z..z+8 of column c */
        for (int c = 0; c < lanes; c++) {
            if (to_double) {
                double *d = (double *)col[c] + z;
                _mm256_storeu_pd(d, _mm256_cvtps_pd(_mm256_castps256_ps128(r[c])));
                _mm256_storeu_pd(d + 4, _mm256_cvtps_pd(_mm256_extractf128_ps(r[c], 1)));
            } else
                _mm256_storeu_ps((float *)col[c] + z, r[c]);
        }
    }
}
#endif /* __AVX2__ */

#endif /* FCM_COLUMN_FFT_H */
