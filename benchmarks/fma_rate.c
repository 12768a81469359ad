/* This CPU's rate of 4-wide double FMA instructions on one core: 12 independent chains, enough
 * to hide the FMA latency, so the loop runs at the issue rate (benchmarks/bench_spectral.py,
 * table 5: the floor of spreading and filtering).  Prints FMA instructions per second. */
#include <immintrin.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

int main(int argc, char **argv) {
    long n = argc > 1 ? atol(argv[1]) : 50000000L;
    __m256d a[12];
    for (int q = 0; q < 12; q++) a[q] = _mm256_set1_pd(1e-3 * q);
    const __m256d x = _mm256_set1_pd(0.999999), y = _mm256_set1_pd(1e-9);
    double best = 1e30;
    for (int rep = 0; rep < 3; rep++) {
        double t0 = now();
        for (long i = 0; i < n; i++) {
            for (int q = 0; q < 12; q++) a[q] = _mm256_fmadd_pd(a[q], x, y);
            /* keep the chains in registers and the loop from being folded away */
            __asm__ volatile("" : "+x"(a[0]), "+x"(a[1]), "+x"(a[2]), "+x"(a[3]), "+x"(a[4]), "+x"(a[5]),
                             "+x"(a[6]), "+x"(a[7]), "+x"(a[8]), "+x"(a[9]), "+x"(a[10]), "+x"(a[11]));
        }
        double t = now() - t0;
        if (t < best) best = t;
    }
    double s = 0.0, o[4];
    for (int q = 0; q < 12; q++) { _mm256_storeu_pd(o, a[q]); s += o[0]; }
    printf("%.6e %g\n", 12.0 * n / best, s);
    return 0;
}
