/* Spreading and filtering of the spectral FCM (eqs 2-9, 2-11, 2-13, 2-14) over grid tiles, with
 * AVX2 vectors along the grid's z rows.
 *
 * The same computation as spectral_kernels.spread / spectral_kernels.filter (the numba
 * reference, used where this file cannot be compiled), on the same stencil arrays
 * (spectral_stencils.Stencils):
 *
 *   spread:  f(x) = sum_p F_p Delta_p(x) + (gs_p . (x - Y_p)) Delta'_p(x),   gs = -G / sigma'^2
 *   filter:  V_p = w sum_x u(x) Delta_p(x),  A_p,ij = w sum_x u_i(x) (x_j - Y_p,j) Delta'_p(x)
 *
 * with Delta the truncated separable Gaussians.  A particle's window is M (a multiple of 4)
 * grid points along each axis; for each (x, y) row of it the table rows[p, a, b] gives the
 * window positions [k0, k1) inside the monopole sphere and [d0, d1) inside the dipole ball.
 *
 * Why it is organised this way:
 *  - A thread works on one tile (tx x ty grid columns, all of z) at a time, in a private buffer
 *    that holds the tile with M ghost points below and above z: a row never wraps, the buffer
 *    stays in the core's cache, and the grid is written (spread) or read (filter) once per pass.
 *    The ghosts are folded onto (spread) or copied from (filter) their periodic images.
 *  - A row is cut into blocks of 4 doubles (8 floats in a single-precision solve: the same row
 *    kernels for both types, spectral_rows.h) aligned in the buffer (32-byte loads and stores);
 *    the Gaussian z profiles of every block are read with masked loads limited to the row's
 *    ranges (no branch per block), so the masked lanes add exact zeros and the support is exactly
 *    that of the numba kernels.  The filter keeps its sums vector-wide across a particle's rows.
 *  - A single-precision solve on a power-of-two z extent transforms the tile's columns along z
 *    in the tile (column_fft.h): the spread writes half spectra, the filter reads them.
 *  - Each grid point receives its terms in the tiles' particle order and each particle's filter
 *    sums are added tile by tile in a fixed order, so results do not depend on the thread count.
 *
 * Measured (benchmarks/bench_spectral.py, 4000 spheres on 128^3, 6 sigma, one core, both kernel
 * sets in one run): spreading F + G 0.126 -> 0.037 s and filtering 0.120 -> 0.039 s against the
 * numba kernels; the FMAs run at 51-62% of this CPU's peak rate (docs/spectral.md, table 5).
 */

#include <stdint.h>
#include <stdlib.h>
#include <omp.h>
#include <string.h>

#ifdef __AVX2__
#include <immintrin.h>
#endif

#include "column_fft.h"
#include "plane_fft.h"
#include "stencil_rows.h"

typedef int64_t i64;

/* Version of this file's interface; the Python loader checks it. */
int fcm_native_version(void) { return 12; }

/* Read-only inputs shared by spread and filter; all arrays C-contiguous, particles in kernel order. */
typedef struct {
    i64 nx, ny, nz;          /* grid */
    i64 n, m;                /* particles, window width (multiple of 4) */
    i64 tx, ty, ntiles;      /* tile columns along x and y; number of tiles */
    const i64 *tile_start;   /* (ntiles+1,) CSR offsets into tile_particles */
    const i64 *tile_particles;
    const i64 *start;        /* (N,3) first unwrapped index of each axis window */
    const i64 *count;        /* (N,3) window lengths (<= m) */
    const i64 *index;        /* (3,N,m) wrapped grid indices */
    const double *disp;      /* (3,N,m) displacements x - Y */
    const double *mono;      /* (3,N,m) 1D factors of width sigma */
    const double *dip;       /* (3,N,m) 1D factors of width sigma' */
    const double *dipz;      /* (N,m) dip[2] * disp[2] */
    const double *norm_m;    /* (N,) */
    const double *norm_d;    /* (N,) */
    const void *rows;        /* (N,m,m,4) z ranges of each row (ROW_*), uint8 or int16 */
    const i64 *span;         /* (N,2,2) window positions [lo, hi) along x and y holding rows */
    const float *zprof32;    /* (3,N,m) mono[2], dip[2], dipz in float, for the single-precision kernels */
    i64 row_bytes;           /* 1 (uint8) or 2 (int16) */
} Stencil;

#define AT3(a, s, ax, p) ((a) + ((ax) * (s)->n + (p)) * (s)->m)

/* Tile bounds [x0, x1) x [y0, y1) of tile t. */
static void tile_bounds(const Stencil *s, i64 t, i64 *x0, i64 *x1, i64 *y0, i64 *y1) {
    i64 nty = (s->ny + s->ty - 1) / s->ty;
    *x0 = (t / nty) * s->tx;
    *y0 = (t % nty) * s->ty;
    *x1 = *x0 + s->tx < s->nx ? *x0 + s->tx : s->nx;
    *y1 = *y0 + s->ty < s->ny ? *y0 + s->ty : s->ny;
}

/* Points of a buffer column of doubles or (f32) floats: nz plus m ghosts on each side, rounded up
 * to whole 32-byte blocks (4 doubles, 8 floats) so that every column starts on a 32-byte boundary
 * (grid z = buffer z - m). */
static inline i64 column_length(const Stencil *s, int f32) {
    i64 b = f32 ? 7 : 3;
    return (s->nz + 2 * s->m + b) & ~b;
}

/* Offset in a tile buffer of grid column (i, j) of the tile at (x0, y0). */
static inline i64 column_at(i64 i, i64 j, i64 x0, i64 y0, i64 ty, i64 nzb) { return ((i - x0) * ty + (j - y0)) * nzb; }

enum { ROW_K0 = 0, ROW_K1 = 1, ROW_D0 = 2, ROW_D1 = 3 };

/* The z ranges of row (ia, ib) of particle p from the table rows (N,m,m,4) of 1- or 2-byte entries. */
static inline void row_of(const void *rows, i64 row_bytes, i64 m, i64 p, i64 ia, i64 ib, i64 *k0, i64 *k1, i64 *d0,
                          i64 *d1) {
    i64 at = ((p * m + ia) * m + ib) * 4;
    if (row_bytes == 1) {
        const uint8_t *r = (const uint8_t *)rows + at;
        *k0 = r[ROW_K0]; *k1 = r[ROW_K1]; *d0 = r[ROW_D0]; *d1 = r[ROW_D1];
    } else {
        const int16_t *r = (const int16_t *)rows + at;
        *k0 = r[ROW_K0]; *k1 = r[ROW_K1]; *d0 = r[ROW_D0]; *d1 = r[ROW_D1];
    }
}

/* ------------------------------------------------------------------------------------------ */
/* One row: blocks of 4 doubles or 8 floats covering [lo, hi) (spectral_rows.h)                */
/* ------------------------------------------------------------------------------------------ */

/* Terms a spread adds: the monopole a ezm on [k0, k1), the dipole b ezd + c ezz on [d0, d1). */
enum { TERMS_MONO = 1, TERMS_DIP = 2, TERMS_BOTH = 3 };

/* A filter's 12 running sums: with AVX2 4 doubles wide across a particle's rows, reduced once
 * per particle and tile by filter_sums.  A single-precision solve (spectral.FLOAT_SUMS_ERROR)
 * may sum its rows in float (sacc_t, 8 wide), flushed into the double sums once per x slab of the
 * window (flush_slab), so that no float sum runs over more than one slab's rows. */
#ifdef __AVX2__
typedef __m256d acc_t;
typedef __m256 sacc_t;
#else
typedef double acc_t;
typedef float sacc_t;
#endif

/* spread_row, filter_row: the double rows */
#define ROW_T double
#define ROW_NAME(x) x
#define ROW_ACC acc_t
#ifdef __AVX2__
#define V __m256d
#define V_LANES 4
#define V_STEP _mm256_set_pd(3.0, 2.0, 1.0, 0.0)
#define V_SET1 _mm256_set1_pd
#define V_ZERO _mm256_setzero_pd()
#define V_LOAD _mm256_load_pd
#define V_STORE _mm256_store_pd
#define V_ADD _mm256_add_pd
#define V_FMA _mm256_fmadd_pd
#define V_MASKLOAD _mm256_maskload_pd
#define V_INSIDE(p, lo, hi) \
    _mm256_castpd_si256(_mm256_and_pd(_mm256_cmp_pd(p, lo, _CMP_GE_OQ), _mm256_cmp_pd(p, hi, _CMP_LT_OQ)))
#endif
#include "spectral_rows.h"

/* spread_row_f32, filter_row_f32: the float rows of single-precision solves, 8 lanes per vector */
#define ROW_T float
#define ROW_NAME(x) x##_f32
#define ROW_ACC sacc_t
#ifdef __AVX2__
#define V __m256
#define V_LANES 8
#define V_STEP _mm256_set_ps(7.f, 6.f, 5.f, 4.f, 3.f, 2.f, 1.f, 0.f)
#define V_SET1 _mm256_set1_ps
#define V_ZERO _mm256_setzero_ps()
#define V_LOAD _mm256_load_ps
#define V_STORE _mm256_store_ps
#define V_ADD _mm256_add_ps
#define V_FMA _mm256_fmadd_ps
#define V_MASKLOAD _mm256_maskload_ps
#define V_INSIDE(p, lo, hi) \
    _mm256_castps_si256(_mm256_and_ps(_mm256_cmp_ps(p, lo, _CMP_GE_OQ), _mm256_cmp_ps(p, hi, _CMP_LT_OQ)))
#endif
#include "spectral_rows.h"

/* out[0..11] = the reduced filter sums acc. */
static inline void filter_sums(const acc_t *acc, double *out) {
    for (int q = 0; q < 12; q++) {
#ifdef __AVX2__
        __m128d h = _mm_add_pd(_mm256_castpd256_pd128(acc[q]), _mm256_extractf128_pd(acc[q], 1));
        out[q] = _mm_cvtsd_f64(_mm_add_sd(h, _mm_unpackhi_pd(h, h)));
#else
        out[q] = acc[q];
#endif
    }
}

/* acc += sacc (widened to double), and sacc = 0. */
static inline void flush_slab(sacc_t *sacc, acc_t *acc) {
    for (int q = 0; q < 12; q++) {
#ifdef __AVX2__
        __m256d lo = _mm256_cvtps_pd(_mm256_castps256_ps128(sacc[q])), hi = _mm256_cvtps_pd(_mm256_extractf128_ps(sacc[q], 1));
        acc[q] = _mm256_add_pd(acc[q], _mm256_add_pd(lo, hi));
        sacc[q] = _mm256_setzero_ps();
#else
        acc[q] += (double)sacc[q];
        sacc[q] = 0.f;
#endif
    }
}

/* ------------------------------------------------------------------------------------------ */
/* Tiles                                                                                       */
/* ------------------------------------------------------------------------------------------ */

/* Window positions of particle p in its span along axis ax (0: x, 1: y) whose grid index lies
 * in [lo, hi): ia with index[ax, p, ia] in range; returns how many, in increasing ia order, into out. */
static i64 in_tile(const Stencil *s, int ax, i64 p, i64 lo, i64 hi, i64 *out) {
    const i64 *idx = AT3(s->index, s, ax, p);
    i64 k = 0;
    for (i64 a = s->span[4 * p + 2 * ax]; a < s->span[4 * p + 2 * ax + 1]; a++)
        if (idx[a] >= lo && idx[a] < hi) out[k++] = a;
    return k;
}

/* A particle's stencil as a tile sees it: its z profiles (double and float), per-axis factors and
 * indices, the buffer offset of its window's first z position, and its window positions inside the tile. */
typedef struct {
    const double *ezm, *ezd, *ezz;       /* z profiles: monopole, dipole, dipole * (z - Y_z) */
    const float *fzm, *fzd, *fzz;        /* the same in float */
    const double *mx, *my, *qx, *qy;     /* x and y factors: monopole, dipole */
    const double *sx, *sy;               /* x and y displacements */
    const i64 *ix, *iy;                  /* wrapped grid indices along x and y */
    i64 zoff, na, nb;                    /* buffer z of window position 0; in-tile x and y counts */
} ParticleView;

static inline ParticleView particle_view(const Stencil *s, i64 p, i64 x0, i64 x1, i64 y0, i64 y1, i64 *ia_list,
                                         i64 *ib_list) {
    const float *zf = s->zprof32 + p * s->m;
    i64 nm = s->n * s->m;
    ParticleView v = {
        AT3(s->mono, s, 2, p), AT3(s->dip, s, 2, p), s->dipz + p * s->m, zf, zf + nm, zf + 2 * nm,
        AT3(s->mono, s, 0, p), AT3(s->mono, s, 1, p), AT3(s->dip, s, 0, p), AT3(s->dip, s, 1, p),
        AT3(s->disp, s, 0, p), AT3(s->disp, s, 1, p),
        AT3(s->index, s, 0, p), AT3(s->index, s, 1, p),
        s->start[3 * p + 2] + s->m, in_tile(s, 0, p, x0, x1, ia_list), in_tile(s, 1, p, y0, y1, ib_list)};
    return v;
}

/* Buffer stride between components (in doubles or, f32, floats): the tile's columns plus a pad, so
 * that the three component streams of a row do not sit a multiple of 4 KiB apart (loads would wait
 * on unrelated stores). */
static i64 component_stride(const Stencil *s, int f32) {
    i64 size = f32 ? 4 : 8, line = 64 / size;
    i64 n = s->tx * s->ty * column_length(s, f32);
    n = (n + line - 1) & ~(line - 1); /* whole 64-byte lines */
    i64 bytes = (n * size) % 4096;
    return n + (bytes < 512 || bytes > 3584 ? 576 / size : 0);
}

/* The particles of tile t add their rows to buf (3 components at stride apart), doubles or (f32)
 * floats; terms and f32 are constants at every call, so each combination gets its own loops. */
static inline __attribute__((always_inline)) void spread_particles(
    const Stencil *s, i64 t, const double *force, const double *gs, void *restrict buf, i64 *ia_list,
    i64 *ib_list, i64 x0, i64 x1, i64 y0, i64 y1, i64 stride, const int terms, const int f32) {
    const int use_f = terms & TERMS_MONO, use_g = terms & TERMS_DIP;
    /* locals, not loads through s: stores to the buffer could otherwise alias them */
    const i64 m = s->m, nzb = column_length(s, f32), ty = s->ty, row_bytes = s->row_bytes;
    const void *rows = s->rows;
    for (i64 q = s->tile_start[t]; q < s->tile_start[t + 1]; q++) {
        i64 p = s->tile_particles[q];
        double cm = use_f ? s->norm_m[p] : 0.0, cd = use_g ? s->norm_d[p] : 0.0;
        const ParticleView pv = particle_view(s, p, x0, x1, y0, y1, ia_list, ib_list);
        double F[3], G[9];
        for (int k = 0; k < 3; k++) F[k] = force[3 * p + k];
        for (int k = 0; k < 9; k++) G[k] = gs[9 * p + k];
        for (i64 u = 0; u < pv.na; u++) {
            i64 ia = ia_list[u];
            double gmx = cm * pv.mx[ia], gdx = cd * pv.qx[ia], dx = pv.sx[ia];
            double bx[3] = {G[0] * dx, G[3] * dx, G[6] * dx};
            i64 slab = (pv.ix[ia] - x0) * ty * nzb;
            for (i64 v = 0; v < pv.nb; v++) {
                i64 ib = ib_list[v];
                i64 k0, k1, d0, d1;
                row_of(rows, row_bytes, m, p, ia, ib, &k0, &k1, &d0, &d1);
                if (k1 <= k0 || (d1 <= d0 && !use_f)) continue;
                double gm = gmx * pv.my[ib], gd = gdx * pv.qy[ib], dy = pv.sy[ib];
                double a[3] = {F[0] * gm, F[1] * gm, F[2] * gm}, b[3], c[3];
                for (int k = 0; k < 3; k++) {
                    b[k] = (bx[k] + G[3 * k + 1] * dy) * gd;
                    c[k] = G[3 * k + 2] * gd;
                }
                i64 at = slab + (pv.iy[ib] - y0) * nzb;
                if (f32)
                    spread_row_f32((float *)buf + at, pv.zoff, stride, pv.fzm, pv.fzd, pv.fzz, k0, k1, d0, d1, a, b,
                                   c, terms);
                else
                    spread_row((double *)buf + at, pv.zoff, stride, pv.ezm, pv.ezd, pv.ezz, k0, k1, d0, d1, a, b, c,
                               terms);
            }
        }
    }
}

/* Column helpers of both element types T: fold_column adds a spread column's ghosts onto their
 * periodic images and writes its nz points to dst (if not NULL); fill_ghosts copies a column's
 * ghosts from its nz points, and load_column reads those from src + at, a grid of doubles or
 * (src_f32) floats, first.  col: m ghosts, nz points, m ghosts; m may exceed nz. */
#define COLUMN_HELPERS(T, SUFFIX)                                                                   \
    static void fold_column##SUFFIX(T *col, T *dst, i64 nz, i64 m) {                               \
        if (m <= nz)                                                                                \
            for (i64 z = 0; z < m; z++) {                                                           \
                col[z + nz] += col[z];                                                              \
                col[m + z] += col[nz + m + z];                                                      \
            }                                                                                       \
        else /* windows wider than the grid along z: ghosts may lie more than nz away */           \
            for (i64 z = 0; z < m; z++) {                                                           \
                col[m + ((z - m) % nz + nz) % nz] += col[z];                                        \
                col[m + z % nz] += col[nz + m + z];                                                 \
            }                                                                                       \
        if (dst) memcpy(dst, col + m, sizeof(T) * nz);                                              \
    }                                                                                               \
    static void fill_ghosts##SUFFIX(T *col, i64 nz, i64 m) {                                        \
        const T *c = col + m;                                                                       \
        if (m <= nz) {                                                                              \
            memcpy(col, c + nz - m, sizeof(T) * m);                                                 \
            memcpy(col + nz + m, c, sizeof(T) * m);                                                 \
        } else                                                                                      \
            for (i64 z = 0; z < m; z++) {                                                           \
                col[z] = c[((z - m) % nz + nz) % nz];                                               \
                col[nz + m + z] = c[z % nz];                                                        \
            }                                                                                       \
    }                                                                                               \
    static void load_column##SUFFIX(T *col, const void *src, i64 at, int src_f32, i64 nz, i64 m) { \
        if (src_f32)                                                                                \
            for (i64 z = 0; z < nz; z++) col[m + z] = (T)((const float *)src)[at + z];             \
        else                                                                                        \
            for (i64 z = 0; z < nz; z++) col[m + z] = (T)((const double *)src)[at + z];            \
        fill_ghosts##SUFFIX(col, nz, m);                                                            \
    }
COLUMN_HELPERS(double, _f64)
COLUMN_HELPERS(float, _f32)

/* ------------------------------------------------------------------------------------------ */
/* The z transforms fused into the tiles (column_fft.h): half spectra along z in, or out       */
/* ------------------------------------------------------------------------------------------ */

/* A thread's share of the fused transforms: the plan (shared) and its vectors of scratch. */
typedef struct {
    const ColumnFFT *plan; /* NULL: not fused */
    void *work;            /* 4M + 2 vectors of 8 floats */
} ZPass;

/* Whether the fused solve takes grids of nz points along z (this build has AVX2, nz a power of two >= 16). */
int fcm_fused_supported(i64 nz) {
#ifdef __AVX2__
    return column_fft_supported(nz);
#else
    (void)nz;
    return 0;
#endif
}

#ifdef __AVX2__
/* The 8 buffer columns (i, j..j+8) of component k, in a buffer of floats or (f64) doubles (lanes
 * past y1 repeat column j), and their places in a half-spectrum grid hz (3,nx,ny,nz/2+1) of
 * interleaved complex floats. */
static int column_group(const Stencil *s, void *buf, int f64, float *hz, int k, i64 i, i64 j, i64 x0, i64 y0, i64 y1,
                        void **col, float **spec) {
    i64 nzb = column_length(s, !f64), stride = component_stride(s, !f64), nzh = s->nz / 2 + 1;
    int lanes = y1 - j < 8 ? (int)(y1 - j) : 8;
    for (int c = 0; c < 8; c++) {
        i64 jc = j + (c < lanes ? c : 0), at = column_at(i, jc, x0, y0, s->ty, nzb) + k * stride + s->m;
        col[c] = f64 ? (void *)((double *)buf + at) : (void *)((float *)buf + at);
        spec[c] = hz + 2 * (((k * s->nx + i) * s->ny + jc) * nzh);
    }
    return lanes;
}

/* hz at the tile's columns = the z half spectra of its folded buffer columns. */
static void tile_to_spectra(const Stencil *s, const ZPass *z, float *buf, float *hz, i64 x0, i64 x1, i64 y0, i64 y1) {
    i64 m = z->plan->half;
    __m256 *re = z->work, *im = re + m, *xr = im + m, *xi = xr + m + 1;
    void *col[8];
    float *spec[8];
    for (int k = 0; k < 3; k++)
        for (i64 i = x0; i < x1; i++)
            for (i64 j = y0; j < y1; j += 8) {
                int lanes = column_group(s, buf, 0, hz, k, i, j, x0, y0, y1, col, spec);
                rfft8(z->plan, (const float *const *)col, re, im, xr, xi);
                store_spectra8(z->plan, xr, xi, spec, lanes);
            }
}

/* The tile's buffer columns of floats or (f64) doubles, with their ghosts, = the inverse z transforms
 * of hz at its columns. */
static void spectra_to_tile(const Stencil *s, const ZPass *z, const float *hz, void *buf, int f64, i64 x0, i64 x1,
                            i64 y0, i64 y1) {
    i64 m = z->plan->half;
    __m256 *re = z->work, *im = re + m, *xr = im + m, *xi = xr + m + 1;
    void *col[8];
    float *spec[8];
    for (int k = 0; k < 3; k++)
        for (i64 i = x0; i < x1; i++)
            for (i64 j = y0; j < y1; j += 8) {
                int lanes = column_group(s, buf, f64, (float *)hz, k, i, j, x0, y0, y1, col, spec);
                irfft8(z->plan, (const float *const *)spec, col, lanes, f64, re, im, xr, xi);
                for (int c = 0; c < lanes; c++) {
                    if (f64) fill_ghosts_f64((double *)col[c] - s->m, s->nz, s->m);
                    else fill_ghosts_f32((float *)col[c] - s->m, s->nz, s->m);
                }
            }
}
#endif

/* Tile t of f (3,nx,ny,nz), doubles or (f32) floats, summed in the same precision in buf; fused (z->plan,
 * f32 only): f is the grid of z half spectra (3,nx,ny,nz/2+1) instead. */
static inline __attribute__((always_inline)) void spread_tile(const Stencil *s, i64 t, const double *force,
                                                              const double *gs, int use_f, int use_g, void *buf,
                                                              i64 *ia_list, i64 *ib_list, void *f, const ZPass *z,
                                                              const int f32) {
    i64 x0, x1, y0, y1, nz = s->nz, nzb = column_length(s, f32), ty = s->ty, stride = component_stride(s, f32);
    tile_bounds(s, t, &x0, &x1, &y0, &y1);
    memset(buf, 0, (f32 ? sizeof(float) : sizeof(double)) * 3 * stride);
    if (use_f && use_g)
        spread_particles(s, t, force, gs, buf, ia_list, ib_list, x0, x1, y0, y1, stride, TERMS_BOTH, f32);
    else if (use_g)
        spread_particles(s, t, force, gs, buf, ia_list, ib_list, x0, x1, y0, y1, stride, TERMS_DIP, f32);
    else
        spread_particles(s, t, force, gs, buf, ia_list, ib_list, x0, x1, y0, y1, stride, TERMS_MONO, f32);
    i64 nxyz = s->nx * s->ny * nz;
    int fused = f32 && z->plan;
    for (int k = 0; k < 3; k++)
        for (i64 i = x0; i < x1; i++)
            for (i64 j = y0; j < y1; j++) {
                i64 col = column_at(i, j, x0, y0, ty, nzb) + k * stride, at = k * nxyz + (i * s->ny + j) * nz;
                if (f32) fold_column_f32((float *)buf + col, fused ? NULL : (float *)f + at, nz, s->m);
                else fold_column_f64((double *)buf + col, (double *)f + at, nz, s->m);
            }
#ifdef __AVX2__
    if (fused) tile_to_spectra(s, z, buf, f, x0, x1, y0, y1);
#endif
}

/* The 12 filter sums of tile t's particles into part, from u (3,nx,ny,nz) of doubles or (u_f32)
 * floats.  With f32 (a float grid) each x slab's rows are summed in float and added to the
 * particle's double sums; without, everything is summed in double.  Fused (z->plan): u is the grid
 * of z half spectra (3,nx,ny,nz/2+1) of complex floats instead. */
static inline __attribute__((always_inline)) void filter_tile(const Stencil *s, i64 t, const void *u, int u_f32,
                                                              double weight, void *restrict buf, i64 *ia_list,
                                                              i64 *ib_list, double *part, const ZPass *z,
                                                              const int f32) {
    i64 x0, x1, y0, y1, m = s->m, nz = s->nz, nzb = column_length(s, f32), ty = s->ty, row_bytes = s->row_bytes;
    const void *rows = s->rows;
    tile_bounds(s, t, &x0, &x1, &y0, &y1);
    i64 stride = component_stride(s, f32), nxyz = s->nx * s->ny * nz;
#ifdef __AVX2__
    if (z->plan) spectra_to_tile(s, z, u, buf, !f32, x0, x1, y0, y1);
    else
#else
    (void)z;
#endif
    for (int k = 0; k < 3; k++)
        for (i64 i = x0; i < x1; i++)
            for (i64 j = y0; j < y1; j++) {
                i64 col = column_at(i, j, x0, y0, ty, nzb) + k * stride, at = k * nxyz + (i * s->ny + j) * nz;
                if (f32) load_column_f32((float *)buf + col, u, at, 1, nz, m);
                else load_column_f64((double *)buf + col, u, at, u_f32, nz, m);
            }
    for (i64 q = s->tile_start[t]; q < s->tile_start[t + 1]; q++) {
        i64 p = s->tile_particles[q];
        double cm = weight * s->norm_m[p], cd = weight * s->norm_d[p];
        const ParticleView pv = particle_view(s, p, x0, x1, y0, y1, ia_list, ib_list);
        acc_t acc[12];
        sacc_t sacc[12];
        memset(acc, 0, sizeof acc);
        memset(sacc, 0, sizeof sacc);
        for (i64 u = 0; u < pv.na; u++) {
            i64 ia = ia_list[u];
            double gmx = cm * pv.mx[ia], gdx = cd * pv.qx[ia], dx = pv.sx[ia];
            i64 slab = (pv.ix[ia] - x0) * ty * nzb;
            for (i64 v = 0; v < pv.nb; v++) {
                i64 ib = ib_list[v];
                i64 k0, k1, d0, d1;
                row_of(rows, row_bytes, m, p, ia, ib, &k0, &k1, &d0, &d1);
                if (k1 <= k0) continue;
                double gm = gmx * pv.my[ib], gd = gdx * pv.qy[ib];
                i64 at = slab + (pv.iy[ib] - y0) * nzb;
                float gx = (float)(gd * dx), gy = (float)(gd * pv.sy[ib]);
                const float *bf = (const float *)buf + at;
                const double *bd = (const double *)buf + at;
                /* rows outside the dipole ball (a level's is smaller than its monopole sphere) add no A terms */
                if (f32 && d1 > d0)
                    filter_row_f32(bf, pv.zoff, stride, pv.fzm, pv.fzd, pv.fzz, k0, k1, d0, d1, gm, gx, gy, gd, sacc, 1);
                else if (f32)
                    filter_row_f32(bf, pv.zoff, stride, pv.fzm, pv.fzd, pv.fzz, k0, k1, d0, d1, gm, gx, gy, gd, sacc, 0);
                else if (d1 > d0)
                    filter_row(bd, pv.zoff, stride, pv.ezm, pv.ezd, pv.ezz, k0, k1, d0, d1, gm, gd * dx, gd * pv.sy[ib],
                               gd, acc, 1);
                else
                    filter_row(bd, pv.zoff, stride, pv.ezm, pv.ezd, pv.ezz, k0, k1, d0, d1, gm, gd * dx, gd * pv.sy[ib],
                               gd, acc, 0);
            }
            if (f32) flush_slab(sacc, acc);
        }
        filter_sums(acc, part + 12 * q);
    }
}

/* Doubles of one thread's tile buffer (3 components at component_stride apart; the float layout
 * needs fewer bytes). */
i64 fcm_scratch_doubles(const Stencil *s) { return 3 * component_stride(s, 0) + 8; }

/* The calling thread's tile buffer (64-byte aligned) and index lists in the scratch arrays. */
typedef struct { double *buf; i64 *ia, *ib; } Workspace;

static Workspace workspace(const Stencil *s, double *scratch, i64 *ilist) {
    int me = omp_get_thread_num();
    uintptr_t a = (uintptr_t)(scratch + me * fcm_scratch_doubles(s));
    Workspace w = {(double *)((a + 63) & ~(uintptr_t)63), ilist + 2 * s->m * me, ilist + 2 * s->m * me + s->m};
    return w;
}

/* The fused transforms' plan for a call (fused: f32 and fcm_fused_supported(nz)); plan->n = 0 if not
 * fused.  Returns 0 when memory runs out. */
static int zplan(const Stencil *s, int fused, ColumnFFT *plan) {
    plan->n = 0;
    return !fused || column_fft_init(plan, s->nz);
}

/* The calling thread's ZPass (its scratch vectors allocated here; free them with zpass_free). */
static ZPass zpass(const ColumnFFT *plan) {
    ZPass z = {NULL, NULL};
    if (plan->n) {
        z.work = aligned_alloc(32, 32 * (size_t)(4 * (plan->half + 1)));
        if (z.work) z.plan = plan;
    }
    return z;
}

static void zpass_free(ZPass *z) { free(z->work); }

/* f (3,nx,ny,nz) = the force density of eq 2-9, doubles or (f32) floats, summed in that precision;
 * fused (f32 only, fcm_fused_supported(nz)): f is its z half spectra (3,nx,ny,nz/2+1) of complex floats.
 * scratch: threads x fcm_scratch_doubles doubles; ilist: threads x 2m integers.  Returns 0 (and
 * writes nothing) if the fused transforms' memory could not be allocated. */
int fcm_spread(const Stencil *s, const double *force, const double *gs, int use_f, int use_g, void *f, int f32,
               int fused, double *scratch, i64 *ilist, int threads) {
    ColumnFFT plan;
    int ok = zplan(s, f32 && fused, &plan);
    if (ok) {
        #pragma omp parallel num_threads(threads) reduction(&& : ok)
        {
            Workspace w = workspace(s, scratch, ilist);
            ZPass z = zpass(&plan);
            ok = !plan.n || z.plan;
            #pragma omp for schedule(dynamic, 1)
            for (i64 t = 0; t < s->ntiles; t++) {
                if (!ok) continue;
                if (f32) spread_tile(s, t, force, gs, use_f, use_g, w.buf, w.ia, w.ib, f, &z, 1);
                else spread_tile(s, t, force, gs, use_f, use_g, w.buf, w.ia, w.ib, f, &z, 0);
            }
            zpass_free(&z);
        }
    }
    if (plan.n) column_fft_free(&plan);
    return ok;
}

/* vel (N,3), amom (N,3,3): the filtered moments of u (3,nx,ny,nz), doubles or (f32) floats, summed
 * in double or (float_sums, a float grid only) each slab's rows in float; fused (f32 only,
 * fcm_fused_supported(nz)): u is its z half spectra (3,nx,ny,nz/2+1) of complex floats, transformed
 * back tile by tile.  part (E,12) per-tile sums; particle_start/particle_entries: each particle's
 * entries of tile_particles, in a fixed order.  Returns 0 if the fused transforms' memory could not
 * be allocated. */
int fcm_filter(const Stencil *s, const i64 *particle_start, const i64 *particle_entries, double weight,
               const void *u, int f32, int float_sums, int fused, double *part, double *vel, double *amom,
               double *scratch, i64 *ilist, int threads) {
    ColumnFFT plan;
    int ok = zplan(s, f32 && fused, &plan);
    if (!ok) return 0;
    #pragma omp parallel num_threads(threads) reduction(&& : ok)
    {
        Workspace w = workspace(s, scratch, ilist);
        ZPass z = zpass(&plan);
        ok = !plan.n || z.plan;
        #pragma omp for schedule(dynamic, 1)
        for (i64 t = 0; t < s->ntiles; t++) {
            if (!ok) continue;
            if (f32 && float_sums) filter_tile(s, t, u, 1, weight, w.buf, w.ia, w.ib, part, &z, 1);
            else filter_tile(s, t, u, f32, weight, w.buf, w.ia, w.ib, part, &z, 0);
        }
        zpass_free(&z);
        #pragma omp for
        for (i64 p = 0; p < s->n; p++) {
            double acc[12] = {0};
            for (i64 r = particle_start[p]; r < particle_start[p + 1]; r++)
                for (int k = 0; k < 12; k++) acc[k] += part[12 * particle_entries[r] + k];
            for (int k = 0; k < 3; k++) vel[3 * p + k] = acc[k];
            for (int k = 0; k < 9; k++) amom[9 * p + k] = acc[3 + k];
        }
    }
    if (plan.n) column_fft_free(&plan);
    return ok;
}

/* xh (ncol, n/2+1) complex floats = the real FFTs of the columns x (ncol, n), or (inverse) x = the
 * unnormalised inverse of xh: the fused solve's z transforms on their own, for tests and timings.
 * n: fcm_fused_supported.  Returns 0 where they are not supported or memory runs out. */
int fcm_column_fft(i64 ncol, i64 n, float *x, float *xh, int inverse, int threads) {
#ifdef __AVX2__
    if (!column_fft_supported(n)) return 0;
    ColumnFFT plan;
    if (!column_fft_init(&plan, n)) return 0;
    int ok = 1;
    #pragma omp parallel num_threads(threads) reduction(&& : ok)
    {
        ZPass z = zpass(&plan);
        ok = z.plan != NULL;
        i64 m = plan.half, nh = m + 1;
        __m256 *re = z.work, *im = re + m, *xr = im + m, *xi = xr + m + 1;
        #pragma omp for schedule(static)
        for (i64 g = 0; g < ncol; g += 8) {
            if (!ok) continue;
            int lanes = ncol - g < 8 ? (int)(ncol - g) : 8;
            float *col[8], *spec[8];
            for (int c = 0; c < 8; c++) {
                i64 at = g + (c < lanes ? c : 0);
                col[c] = x + at * n;
                spec[c] = xh + 2 * at * nh;
            }
            if (inverse) irfft8(&plan, (const float *const *)spec, (void *const *)col, lanes, 0, re, im, xr, xi);
            else {
                rfft8(&plan, (const float *const *)col, re, im, xr, xi);
                store_spectra8(&plan, xr, xi, spec, lanes);
            }
        }
        zpass_free(&z);
    }
    column_fft_free(&plan);
    return ok;
#else
    (void)ncol; (void)n; (void)x; (void)xh; (void)inverse; (void)threads;
    return 0;
#endif
}

/* The x and y passes of a fused solve on its z spectra fh (3,nx,ny,nzh) of complex floats, in place
 * (plane_fft.h): stage 0 the forward y transforms, 1 the forward x transforms, the projection with
 * kx (nx), ky (ny), kz (nzh), inv_k2 (nx,ny,nzh) and inv_mu, and the inverse x transforms, 2 the
 * inverse y transforms; unnormalised.  nx, ny: fcm_plane_supported.  Returns 0 where they are not
 * supported or memory runs out. */
int fcm_plane_fft(float *fh, i64 nx, i64 ny, i64 nzh, const float *kx, const float *ky, const float *kz,
                  const float *inv_k2, float inv_mu, int stage, int threads) {
#ifdef __AVX2__
    if (!plane_fft_supported(nx) || !plane_fft_supported(ny) || stage < 0 || stage > 2) return 0;
    ColumnFFT plan;
    if (!plane_fft_init(&plan, stage == 1 ? nx : ny)) return 0;
    int ok = 1;
    #pragma omp parallel num_threads(threads) reduction(&& : ok)
    {
        __m256 *work = aligned_alloc(32, 32 * (size_t)(stage == 1 ? 6 * nx : 2 * ny));
        ok = work != NULL;
        if (stage == 1) {
            #pragma omp for schedule(static)
            for (i64 y = 0; y < ny; y++)
                if (ok) x_project(fh, y, nx, ny, nzh, &plan, kx, ky, kz, inv_k2, inv_mu, work);
        } else {
            #pragma omp for schedule(static)
            for (i64 slab = 0; slab < 3 * nx; slab++)
                if (ok) y_pass(fh, slab, ny, nzh, &plan, stage == 0 ? -1 : 1, work, work + ny);
        }
        free(work);
    }
    column_fft_free(&plan);
    return ok;
#else
    (void)fh; (void)nx; (void)ny; (void)nzh; (void)kx; (void)ky; (void)kz; (void)inv_k2; (void)inv_mu;
    (void)stage; (void)threads;
    return 0;
#endif
}

int fcm_plane_supported(i64 n) {
#ifdef __AVX2__
    return plane_fft_supported(n);
#else
    (void)n;
    return 0;
#endif
}

/* The row table rows (N,m,m,4) (zeroed by the caller) and spans span (N,2,2) of a truncation level:
 * the balls cut (N,), cut_d (N,) <= cut in the windows of s, as spectral_kernels.level_rows computes
 * them (stencil_rows.h); pos (N,3) the particles in kernel order, hz the z spacing. */
void fcm_level_rows(const Stencil *s, const double *pos, const double *cut, const double *cut_d, double hz,
                    void *rows, i64 *span, int threads) {
    const i64 m = s->m, entry = 4 * m * m * s->row_bytes;
    #pragma omp parallel for num_threads(threads) schedule(static)
    for (i64 p = 0; p < s->n; p++) {
        const double *dx = AT3(s->disp, s, 0, p), *dy = AT3(s->disp, s, 1, p);
        i64 a0, a1, b0, b1;
        inside_ball(dx, s->count[3 * p], cut[p], &a0, &a1);
        inside_ball(dy, s->count[3 * p + 1], cut[p], &b0, &b1);
        fill_level_rows((char *)rows + p * entry, (int)s->row_bytes, m, dx, dy, pos[3 * p + 2], s->start[3 * p + 2],
                        s->count[3 * p + 2], cut[p], cut_d[p], hz, a0, a1, b0, b1);
        i64 *sp = span + 4 * p;
        sp[0] = a0; sp[1] = a1; sp[2] = b0; sp[3] = b1;
    }
}
