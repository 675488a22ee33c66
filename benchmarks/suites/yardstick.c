/* The yardstick of the project's performance targets: the least work any explicit scheme of
   this model does per step, the interior five-point biharmonic stencil of eq. (21a) with the
   rotating-frame terms on N nodes, no joint or tip treatment. benchmarks/suites/test_speed.py
   compiles it (gcc -O3 -march=native) and times it in the same run as the solvers, so that
   targets are ratios measured on one machine at one time. */
#include <stdio.h>
#include <stdlib.h>
#include <math.h>
#include <time.h>
int main(int argc, char **argv) {
    int N = argc > 1 ? atoi(argv[1]) : 36;
    long S = argc > 2 ? atol(argv[2]) : 62832;
    double k = argc > 3 ? atof(argv[3]) : 5e-6;
    double L = 1.0, h = L / N, a2 = 0.7e11 * 0.5208e-6 / 7.15;
    double c = a2 * k * k / (h * h * h * h);
    double *vm = calloc(N + 5, sizeof *vm), *v = calloc(N + 5, sizeof *v), *vp = calloc(N + 5, sizeof *vp);
    struct timespec t0, t1; clock_gettime(CLOCK_MONOTONIC, &t0);
    for (long j = 0; j < S; j++) {
        double th = 100.0 * j * k, H = 0.59997, r = 0.01 * H;
        double x1 = sqrt(r*r + H*H + 2*r*H*cos(th));
        double pd = r * 100.0 * (H*cos(th) + r) / (x1*x1);
        double pdd = r*H*1e4*(r*r - H*H)*sin(th)/(x1*x1*x1*x1);
        for (int i = 2; i <= N; i++) {
            double x = (i - 2) * h;
            vp[i] = 2*v[i] - vm[i] - k*k*x*pdd + k*k*v[i]*pd*pd
                  - c*(v[i+2] - 4*v[i+1] + 6*v[i] - 4*v[i-1] + v[i-2]);
        }
        double *t = vm; vm = v; v = vp; vp = t;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double s = (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec);
    printf("N=%d steps=%ld seconds=%.6f ns_per_step=%.1f checksum=%g\n", N, S, s, 1e9*s/S, v[N/2]);
    return 0;
}
