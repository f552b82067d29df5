/*
 * ccik_batch.h -- the restart loop of solve_ik over many targets (ccik_batch.c): its inputs,
 * outputs and entry point.  See ccik_batch.c for the rules of the loop.
 */
#ifndef CCIK_BATCH_H
#define CCIK_BATCH_H

#include "ccik_ik.h"

typedef int (*ccik_ik_solve_fn)(const ccik_ik_problem *, const ccik_ik_target *, const ccik_ik_options *,
                                const double *, double *, ccik_ik_info *, double *, int *);

typedef struct {
    long n_targets;
    int kind;                 /* ccik_ik_kind, the same for all targets */
    const double *p;          /* n_targets x 3 */
    const double *R;          /* n_targets x 9 (POSE) or NULL */
    const double *z;          /* n_targets x 3 (POINTING, unit) or NULL */
    const double *q0;         /* first starts: row k at q0 + k * q0_stride (stride 0: one for all) */
    long q0_stride;
    const double *q_rest;     /* posture: row k at q_rest + k * q_rest_stride */
    long q_rest_stride;
    int n_starts;             /* 1 + restarts */
    const double *starts;     /* (n_starts - 1) x n: starts after the first */
    const double *weights;    /* n_starts: orientation weight of each run [m/rad] */
    double nominal_weight;    /* [m/rad], for ranking runs */
    double time_limit;        /* s per target; <= 0 or inf: none */
} ccik_batch_targets;

typedef struct {
    double *q;                /* n_targets x n: best run's q (not yet clipped) */
    int *status;              /* n_targets: best run's ccik_ik_status */
    int *iterations;          /* n_targets: summed over runs */
    int *attempts;            /* n_targets: runs made */
    int *singular;            /* n_targets: runs with status SINGULAR_START */
    int *time_limited;        /* n_targets: 1 when the time limit stopped the restarts */
    double *position_error;   /* n_targets [m] */
    double *orientation_error;/* n_targets [rad] (NaN for positions) */
} ccik_batch_results;

/* Solves targets [begin, end) of `tg` into `out` with `solve` (normally &ccik_ik_solve).  `qrun`
 * is n doubles of scratch.  Returns the number of converged targets. */
long ccik_batch_ik_solve(ccik_ik_solve_fn solve, const ccik_ik_problem *pb, const ccik_batch_targets *tg,
                         const ccik_ik_options *opt, long begin, long end, const ccik_batch_results *out,
                         double *work, int *iwork, double *qrun);

#endif /* CCIK_BATCH_H */
