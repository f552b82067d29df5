/* `ccik bench qp`'s timing program: ccik_qp_solve (cold) or ccik_qp_solve_ex (warm sequence) over
 * a file of problems, per-solve and batch timings on CLOCK_MONOTONIC. Built with csrc/ccik_qp.c
 * (ccik/bench/qp.py). */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "ccik_qp.h"

/* problems file: int N, n, m_eq; then per problem H (n*n), g, lb, ub (n), A (m_eq*n), b (m_eq).
 * argv: problems reps mode(0 cold, 1 warm sequence) out_times out_x */
static double now_ns(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}
static int cmp(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}
int main(int argc, char **argv) {
  FILE *f;
  int hdr[3], N, n, me, reps, mode, i, r, k, per, fails = 0;
  double *data, *times, *xs, t0, t1, overhead, tot = 0, sink = 0;
  if (argc < 6) return 2;
  f = fopen(argv[1], "rb");
  reps = atoi(argv[2]);
  mode = atoi(argv[3]);
  if (!f || fread(hdr, sizeof(int), 3, f) != 3) return 3;
  N = hdr[0]; n = hdr[1]; me = hdr[2];
  per = n * n + 3 * n + me * n + me;
  data = malloc(sizeof(double) * (size_t)per * (size_t)N);
  if (fread(data, sizeof(double), (size_t)per * (size_t)N, f) != (size_t)per * (size_t)N) return 4;
  fclose(f);
  times = malloc(sizeof(double) * (size_t)N * (size_t)reps);
  xs = malloc(sizeof(double) * (size_t)N * (size_t)n);
  {
    ccik_real work[4096]; /* generous, on the stack */
    int iwork[1024], act[64], info_it = 0;
    ccik_real x[64];
    ccik_qp_info info;
    if (ccik_qp_work_size(n, me, 0) > 4096 || ccik_qp_iwork_size(n, me, 0) > 1024) return 5;
    /* timer overhead */
    t0 = now_ns();
    for (i = 0; i < 100000; ++i) { t1 = now_ns(); sink += t1; }
    overhead = (now_ns() - t0) / 100000.0;
    memset(act, 0, sizeof act);
    for (r = 0; r < reps; ++r) {
      for (i = 0; i < N; ++i) {
        const double *p = data + (size_t)per * (size_t)i;
        const double *H = p, *g = H + n * n, *lb = g + n, *ub = lb + n, *A = ub + n, *b = A + me * n;
        int st;
        double a, c;
        a = now_ns();
        if (mode == 1)
          st = ccik_qp_solve_ex(n, me, 0, H, g, lb, ub, A, b, NULL, NULL, NULL, x, &info, work, iwork, 0,
                                NULL, act, 1);
        else
          st = ccik_qp_solve(n, me, 0, H, g, lb, ub, A, b, NULL, NULL, NULL, x, &info, work, iwork, 0);
        c = now_ns();
        times[(size_t)r * N + i] = c - a;
        tot += c - a;
        info_it += info.iter;
        if (st != CCIK_QP_SOLVED) fails++;
        if (r == 0) for (k = 0; k < n; ++k) xs[(size_t)i * n + k] = x[k];
      }
      if (mode == 1) memset(act, 0, sizeof act);
    }
    /* batch timing without per-solve timer calls */
    t0 = now_ns();
    for (r = 0; r < reps; ++r)
      for (i = 0; i < N; ++i) {
        const double *p = data + (size_t)per * (size_t)i;
        const double *H = p, *g = H + n * n, *lb = g + n, *ub = lb + n, *A = ub + n, *b = A + me * n;
        if (mode == 1)
          ccik_qp_solve_ex(n, me, 0, H, g, lb, ub, A, b, NULL, NULL, NULL, x, &info, work, iwork, 0, NULL, act, 1);
        else
          ccik_qp_solve(n, me, 0, H, g, lb, ub, A, b, NULL, NULL, NULL, x, &info, work, iwork, 0);
        sink += x[0];
      }
    t1 = now_ns();
    qsort(times, (size_t)N * (size_t)reps, sizeof(double), cmp);
    printf("median_ns %.1f\np99_ns %.1f\nmean_ns %.1f\nbatch_mean_ns %.1f\ntimer_overhead_ns %.1f\n"
           "mean_iter %.3f\nfails %d\nsink %g\n",
           times[(size_t)N * reps / 2], times[(size_t)((double)N * reps * 0.99)], tot / ((double)N * reps),
           (t1 - t0) / ((double)N * reps), overhead, (double)info_it / ((double)N * reps), fails, sink * 0);
  }
  f = fopen(argv[5], "wb");
  fwrite(xs, sizeof(double), (size_t)N * (size_t)n, f);
  fclose(f);
  f = fopen(argv[4], "wb");
  fwrite(times, sizeof(double), (size_t)N * (size_t)reps, f);
  fclose(f);
  return 0;
}
