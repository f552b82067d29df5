/*
 * ccik_qp.h -- small dense strictly convex QP solver for embedded/generated code.
 *
 *   minimize    1/2 x'H x + g'x
 *   subject to  lb   <= x      <= ub     (bounds; +-INFINITY allowed, lb[i] == ub[i] fixes x[i])
 *               A_eq x == b_eq           (m_eq rows)
 *               c_lo <= C x    <= c_hi   (m_in rows; +-INFINITY allowed, c_lo == c_hi is an equality)
 *
 * H must be symmetric positive definite (callers add a Tikhonov term).  The API is units-free:
 * no scaling is applied, so pass reasonably scaled data (the tolerances below are absolute plus
 * relative to |bound|).
 *
 * METHOD.  Goldfarb-Idnani dual active-set method (the algorithm of quadprog) with these choices:
 *   - Why a dual active-set method rather than ADMM (OSQP) or an interior point: for 9-20
 *     variables it returns the exact solution (active set and multipliers, KKT residuals at
 *     rounding level) after a handful of O(n^2) steps, has nothing to tune, needs no feasible
 *     starting point (it starts from the unconstrained minimizer, which is dual feasible),
 *     detects infeasibility by a Farkas certificate, and accepts a starting active set.  Its
 *     work is bounded and deterministic: at most max_iter steps, no allocation.
 *   - H = L L' (Cholesky) once.  The method keeps J = L^-T Q and an upper triangular R with
 *     L^-1 N_A = Q1 R (N_A: normals of the active constraints), updated in O(n^2) per step, so
 *     nothing is ever refactorized.
 *   - Each bound is a constraint with normal +-e_i: its data cost O(n) (a row of J), not
 *     O(n^2).  A two-sided row is one constraint, active at one side or not at all.
 *   - Adding a constraint applies one Householder reflection to J (one sqrt; the primal step
 *     then comes for free as a column of J); dropping one uses Givens rotations on R.
 *   - Equalities (A_eq rows, lb == ub, c_lo == c_hi) are added first and never dropped.  A row
 *     dependent on the equalities already active is skipped if consistent, else INFEASIBLE.
 *   - The most violated constraint (violation divided by the row 2-norm) enters next.  For a
 *     violated constraint dependent on the active set, consistency is decided from the data
 *     (b_c versus the combination of active right-hand sides), not from the rounded iterate:
 *     consistent means it is implied (skipped), otherwise the standard dual step or, if no
 *     multiplier can decrease, INFEASIBLE.
 *   - At convergence, iterative refinement on the KKT system of the final active set (same
 *     factors; 1 pass, 2-3 if the first correction is large) brings stationarity and active
 *     constraint residuals to rounding level; then feasibility and multiplier signs are
 *     re-checked and the iteration resumes if needed.
 *   - Warm start (ccik_qp_solve_ex with warm != 0): the given working set is first tried
 *     directly -- bounds in it are fixed, its rows held with equality, and the remaining
 *     equality-constrained QP in the free variables is solved by a Cholesky factorization of
 *     H_FF and a QR factorization of the constraint rows (plus refinement).  If the result
 *     passes every optimality test it is returned (info->iter = 0) at a fraction of the cost
 *     of a cold solve; otherwise the dual method runs from the working set.  This is what
 *     makes sequences of nearly identical QPs (LM iterations, controller steps) cheap.
 *
 * ARRAYS are dense, row-major (C order):
 *   H     n x n.  Only the lower triangle H[i*n + j], j <= i, is read.
 *   g     n              (NULL means 0)
 *   lb,ub n              (NULL means -INFINITY / +INFINITY for all entries)
 *   A_eq  m_eq x n, b_eq m_eq   (b_eq NULL means 0; A_eq may be NULL only if m_eq == 0)
 *   C     m_in x n, c_lo, c_hi m_in  (NULL means -INFINITY / +INFINITY; C NULL only if m_in == 0)
 *   x     n, output (its input value is ignored).  Must not alias any input.
 * Constraint index used by `y` and internally: bounds 0..n-1, equalities n..n+m_eq-1, general
 * rows n+m_eq..n+m_eq+m_in-1.
 *
 * WORKSPACE.  No memory is allocated and there is no global mutable state: the solver is
 * reentrant as long as each concurrent call has its own workspace.  The caller supplies
 *   work : ccik_qp_work_size(n, m_eq, m_in)  ccik_real elements (or CCIK_QP_WORK_SIZE, usable
 *          in constant expressions for static/stack arrays in generated code),
 *   iwork: ccik_qp_iwork_size(n, m_eq, m_in) int elements (CCIK_QP_IWORK_SIZE).
 * Two typed buffers instead of one raw byte buffer keep the code within C's aliasing rules.
 *
 * STATUS (return value and info->status):
 *   CCIK_QP_SOLVED      x is the optimum (to rounding); y and active describe it.
 *   CCIK_QP_MAX_ITER    max_iter steps were taken.  x minimizes the objective on the current
 *                       working set (it is dual feasible) but may violate constraints.
 *   CCIK_QP_INFEASIBLE  no x satisfies the constraints: lb > ub, c_lo > c_hi, a bound of
 *                       +-INFINITY on the wrong side, inconsistent equalities, or a violated
 *                       constraint implied infeasible by the active set (Farkas certificate).
 *   CCIK_QP_NOT_CONVEX  the Cholesky factorization of H failed (H not numerically positive
 *                       definite: a pivot <= n*eps*H_jj).
 *   CCIK_QP_BAD_INPUT   NaN anywhere, +-INFINITY in H, g, A_eq, b_eq or C, n < 1, negative
 *                       m_eq/m_in, or a required pointer is NULL.
 * For NOT_CONVEX, BAD_INPUT and INFEASIBLE found before iterating, x (and y) are zero-filled
 * and `active` is left unchanged.
 *
 * ACCURACY.  On SOLVED: stationarity and active-constraint residuals are at rounding level
 * (typically 1e-16 relative, 1e-12 or better unless H is very ill-conditioned); inactive
 * constraints are satisfied to CCIK_QP_TOL_PRIMAL; multipliers have the right sign exactly
 * (rounding-level wrong-sign values are set to 0).
 *
 * PRECISION.  ccik_real comes from ccik_real.h: double unless compiled with -DCCIK_REAL=float
 *             (or long double), or unless a generated folder's ccik_real.h says otherwise.
 * Tolerances follow the precision and can be overridden at compile time:
 *   CCIK_QP_TOL_PRIMAL  constraint a'x >= b counts as violated when b - a'x > tol*(|a| + |b|)
 *                       (|a| = 1 for bounds).  Default 1e-12 (double), 1e-5 (float).
 *   CCIK_QP_TOL_DEP     a constraint is linearly dependent on the active set when the part of
 *                       H^-1/2 a outside the active span is below tol times its norm.
 *                       Default 1e-10 (double), 3e-4 (float).
 * In float, keep H reasonably conditioned (cond(H) up to ~1e5): the factorization fails
 * (NOT_CONVEX) or results degrade beyond that.
 * Do not compile with -ffast-math: NaN/Inf detection relies on IEEE comparisons.
 *
 * The implementation uses only static functions and macros prefixed qp_/QP_ (undefined at the
 * end of ccik_qp.c), so it can be concatenated with other sources into one translation unit.
 */
#ifndef CCIK_QP_H
#define CCIK_QP_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

#include "ccik_real.h" /* ccik_real: CCIK_REAL, one definition for the whole folder */

enum ccik_qp_status {
    CCIK_QP_SOLVED = 0,
    CCIK_QP_MAX_ITER = 1,
    CCIK_QP_INFEASIBLE = 2,
    CCIK_QP_NOT_CONVEX = 3,
    CCIK_QP_BAD_INPUT = 4
};

/* Values of the `active` array (one per bound, then one per general row). */
enum ccik_qp_active {
    CCIK_QP_AT_LOWER = -1,
    CCIK_QP_INACTIVE = 0,
    CCIK_QP_AT_UPPER = 1,
    CCIK_QP_FIXED = 2 /* lb == ub or c_lo == c_hi: an equality (output only) */
};

typedef struct {
    int status;   /* same as the return value */
    int iter;     /* dual active-set steps taken (constraint additions and deletions) */
    int n_active; /* constraints active at exit, equalities included */
    int n_dep_eq; /* equality rows skipped as dependent on the others (and consistent) */
} ccik_qp_info;

/* Workspace sizes (elements, not bytes). */
#define CCIK_QP_WORK_SIZE(n, m_eq, m_in) \
    ((size_t)2 * (size_t)(n) * (size_t)(n) + (size_t)9 * (size_t)(n) + (size_t)(m_in) + (size_t)1)
#define CCIK_QP_IWORK_SIZE(n, m_eq, m_in) \
    ((size_t)2 * (size_t)(n) + (size_t)2 * ((size_t)(m_eq) + (size_t)(m_in)) + (size_t)1)

size_t ccik_qp_work_size(int n, int m_eq, int m_in);
size_t ccik_qp_iwork_size(int n, int m_eq, int m_in);

/* Default step limit used when max_iter <= 0. */
int ccik_qp_default_max_iter(int n, int m_eq, int m_in);

/* Cold-start solve.  Returns an ccik_qp_status; info may be NULL. */
int ccik_qp_solve(int n, int m_eq, int m_in,
                  const ccik_real *H, const ccik_real *g,
                  const ccik_real *lb, const ccik_real *ub,
                  const ccik_real *A_eq, const ccik_real *b_eq,
                  const ccik_real *C, const ccik_real *c_lo, const ccik_real *c_hi,
                  ccik_real *x, ccik_qp_info *info,
                  ccik_real *work, int *iwork, int max_iter);

/*
 * Solve with multipliers, active set and optional warm start.
 *   y      (may be NULL) n + m_eq + m_in multipliers, indexed like the constraints, such that
 *              H x + g + y[0..n) + A_eq' y[n..n+m_eq) + C' y[n+m_eq..] = 0,
 *          y <= 0 at a lower bound / c_lo, y >= 0 at an upper bound / c_hi, 0 if inactive,
 *          free for equalities (the sign convention of OSQP and qpsolvers).
 *   active (may be NULL) n + m_in entries, ccik_qp_active values: bounds first, then general
 *          rows.  Written on exit (when the solver got as far as iterating).
 *   warm   if nonzero and active != NULL, active is read on entry as the initial working set
 *          (AT_LOWER/AT_UPPER entries are tried, others ignored; dependent or dual-infeasible
 *          entries are discarded).  Typical use: pass the array returned by the previous solve
 *          of a nearly identical problem.  Any content is safe; only speed depends on it.
 */
int ccik_qp_solve_ex(int n, int m_eq, int m_in,
                     const ccik_real *H, const ccik_real *g,
                     const ccik_real *lb, const ccik_real *ub,
                     const ccik_real *A_eq, const ccik_real *b_eq,
                     const ccik_real *C, const ccik_real *c_lo, const ccik_real *c_hi,
                     ccik_real *x, ccik_qp_info *info,
                     ccik_real *work, int *iwork, int max_iter,
                     ccik_real *y, int *active, int warm);

#ifdef __cplusplus
}
#endif

#endif /* CCIK_QP_H */
