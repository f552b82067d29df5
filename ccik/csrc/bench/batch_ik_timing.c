/* `ccik bench batch`'s harness around the generated C IK (ccik codegen --what ik): built in the
 * generated folder (ccik/bench/batch.py). */
/* Times ccik_ik_solve_position over the targets of a file (N x 3 doubles): CPU and wall time. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "ccik.h"

static double seconds(clockid_t clock)
{
  struct timespec t;
  clock_gettime(clock, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(int argc, char **argv)
{
  static ccik_ik_workspace ws;
  double q[CCIK_NQ], sink = 0.0, c0, w0, *P;
  ccik_ik_info info;
  long n, k, converged = 0;
  FILE *f;
  if (argc != 3) return 2;
  n = atol(argv[2]);
  P = malloc(sizeof(double) * 3 * (size_t)(n > 0 ? n : 1));
  f = fopen(argv[1], "rb");
  if (!P || !f || fread(P, sizeof(double), 3 * (size_t)n, f) != 3 * (size_t)n) return 3;
  fclose(f);
  c0 = seconds(CLOCK_PROCESS_CPUTIME_ID);
  w0 = seconds(CLOCK_MONOTONIC);
  for (k = 0; k < n; ++k) {
    converged += ccik_ik_solve_position(P + 3 * k, NULL, q, &info, &ws) == CCIK_IK_CONVERGED;
    sink += q[0];
  }
  printf("%.9f %.9f %ld %g\n", seconds(CLOCK_PROCESS_CPUTIME_ID) - c0, seconds(CLOCK_MONOTONIC) - w0, converged,
         sink);
  free(P);
  return 0;
}
