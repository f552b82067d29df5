/* ccik kernels: input checks and batching around CasADi-generated FK + Jacobian functions.
 *
 * Not compiled alone: ccik/compiled.py writes the CasADi-generated functions first, then the
 * macros below, then this file, and builds one shared library per model kind:
 *   CCIK_NQ, CCIK_NG             actuator count, geometry vector length
 *   CCIK_KERNELS_FULL            ccik_fk, ccik_fk_jacobian and their batches; with
 *     CCIK_FK, CCIK_FJ           the generated FK and FK + Jacobian functions, and for each
 *     <name>_ARG/_RES/_IW/_W     its argument, result, integer and real work sizes
 *   CCIK_KERNELS_PARTIAL         ccik_fk_position_jacobian and ccik_jacobian_batch, with
 *     CCIK_FP, CCIK_JO           (position, Jacobian rows 0-2) and (Jacobian only) functions
 *   CCIK_KERNELS_BAKED           ccik_fk_position_jacobian_baked, the same with CCIK_FP a
 *                                function of q alone (one robot's geometry folded in)
 * Return codes: 0; 1 + i for a length q[i] not finite and positive; -(1 + j) for a non-finite
 * output entry j of the tip pose (row-major 4x4), -(1 + 16 + j) of the Jacobian (row-major).
 */
#include <math.h>

/* 0 if every length is finite and positive, else 1 + index of the first bad one. */
static int ccik_check_lengths(const casadi_real *q) {
  int i;
  for (i = 0; i < CCIK_NQ; ++i) if (!(q[i] > 0.0) || !isfinite(q[i])) return i + 1;
  return 0;
}

#ifdef CCIK_KERNELS_FULL
/* 0 if all finite, else -(1 + index of the first non-finite entry). */
static int ccik_check_output(const casadi_real *x, int n) {
  int i;
  for (i = 0; i < n; ++i) if (!isfinite(x[i])) return -(i + 1);
  return 0;
}

int ccik_fk(const casadi_real *q, const casadi_real *geometry, casadi_real *tip_pose) {
  const casadi_real *arg[CCIK_FK_ARG]; casadi_real *res[CCIK_FK_RES];
  casadi_int iw[CCIK_FK_IW + 1]; casadi_real w[CCIK_FK_W + 1];
  int bad = ccik_check_lengths(q);
  if (bad) return bad;
  arg[0] = q; arg[1] = geometry; res[0] = tip_pose;
  CCIK_FK(arg, res, iw, w, 0);
  return ccik_check_output(tip_pose, 16);
}

/* Returns -(1 + 16 + j) when Jacobian entry j (row-major) is not finite. */
int ccik_fk_jacobian(const casadi_real *q, const casadi_real *geometry, casadi_real *tip_pose,
                     casadi_real *jacobian) {
  const casadi_real *arg[CCIK_FJ_ARG]; casadi_real *res[CCIK_FJ_RES];
  casadi_int iw[CCIK_FJ_IW + 1]; casadi_real w[CCIK_FJ_W + 1];
  int bad = ccik_check_lengths(q);
  if (bad) return bad;
  arg[0] = q; arg[1] = geometry; res[0] = tip_pose; res[1] = jacobian;
  CCIK_FJ(arg, res, iw, w, 0);
  bad = ccik_check_output(tip_pose, 16);
  if (bad) return bad;
  bad = ccik_check_output(jacobian, 6 * CCIK_NQ);
  return bad ? bad - 16 : 0;
}

/* N configurations, row-major (N, NQ) -> (N, 16). Non-finite results are left for the caller. */
void ccik_fk_batch(long n, const casadi_real *q, const casadi_real *geometry, casadi_real *tip_pose) {
  const casadi_real *arg[CCIK_FK_ARG]; casadi_real *res[CCIK_FK_RES];
  casadi_int iw[CCIK_FK_IW + 1]; casadi_real w[CCIK_FK_W + 1];
  long k;
  arg[1] = geometry;
  for (k = 0; k < n; ++k) {
    arg[0] = q + k * CCIK_NQ; res[0] = tip_pose + 16 * k;
    CCIK_FK(arg, res, iw, w, 0);
  }
}

/* fk_batch with every check of ccik_fk: -1 when all N rows are fine, else the first bad row
 * (its inputs not finite and positive, or its pose not finite); rows after it are not computed. */
long ccik_fk_batch_checked(long n, const casadi_real *q, const casadi_real *geometry, casadi_real *tip_pose) {
  long k;
  for (k = 0; k < n; ++k)
    if (ccik_fk(q + k * CCIK_NQ, geometry, tip_pose + 16 * k)) return k;
  return -1;
}

/* N configurations -> tip poses (N, 16) and Jacobians (N, 6 NQ); rc[k] as ccik_fk_jacobian's. */
void ccik_fk_jacobian_batch(long n, const casadi_real *q, const casadi_real *geometry, casadi_real *tip_pose,
                            casadi_real *jacobian, int *rc) {
  long k;
  for (k = 0; k < n; ++k)
    rc[k] = ccik_fk_jacobian(q + k * CCIK_NQ, geometry, tip_pose + 16 * k, jacobian + 6 * CCIK_NQ * k);
}
#endif /* CCIK_KERNELS_FULL */

#if defined(CCIK_KERNELS_PARTIAL) || defined(CCIK_KERNELS_BAKED)
/* Parts of fk_jacobian, from the same CasADi expressions (CasADi keeps only the nodes an output
 * needs, so every entry is computed by the same operations as there). */

#ifdef CCIK_KERNELS_BAKED
/* one robot's geometry folded into the generated code as constants: the argument is ignored */
#define CCIK_FP_ENTRY ccik_fk_position_jacobian_baked
#else
#define CCIK_FP_ENTRY ccik_fk_position_jacobian
#endif

/* Tip position and rows 0-2 of the Jacobian: writes T[3], T[7], T[11] and J[0 .. 3 NQ) only, the
 * entries a position-target IK reads.  Return codes as ccik_fk_jacobian's (for those entries). */
int CCIK_FP_ENTRY(const casadi_real *q, const casadi_real *geometry, casadi_real *T, casadi_real *J) {
  const casadi_real *arg[CCIK_FP_ARG]; casadi_real *res[CCIK_FP_RES];
  casadi_int iw[CCIK_FP_IW + 1]; casadi_real w[CCIK_FP_W + 1];
  casadi_real p[3];
  int i, bad = ccik_check_lengths(q);
  if (bad) return bad;
  arg[0] = q; res[0] = p; res[1] = J;
#ifdef CCIK_KERNELS_BAKED
  (void)geometry;
#else
  arg[1] = geometry;
#endif
  CCIK_FP(arg, res, iw, w, 0);
  T[3] = p[0]; T[7] = p[1]; T[11] = p[2];
  for (i = 0; i < 3; ++i) if (!isfinite(p[i])) return -(1 + 4 * i + 3);
  for (i = 0; i < 3 * CCIK_NQ; ++i) if (!isfinite(J[i])) return -(1 + 16 + i);
  return 0;
}
#endif /* CCIK_KERNELS_PARTIAL || CCIK_KERNELS_BAKED */

#ifdef CCIK_KERNELS_PARTIAL
/* N configurations (N, NQ) -> Jacobians (N, 6 NQ) only; rc[k] as ccik_fk_jacobian's for row k
 * (0, 1 + index of a bad length, or -(1 + 16 + j) for a non-finite entry j). */
void ccik_jacobian_batch(long n, const casadi_real *q, const casadi_real *geometry, casadi_real *jacobian,
                         int *rc) {
  const casadi_real *arg[CCIK_JO_ARG]; casadi_real *res[CCIK_JO_RES];
  casadi_int iw[CCIK_JO_IW + 1]; casadi_real w[CCIK_JO_W + 1];
  long k;
  int i, bad;
  arg[1] = geometry;
  for (k = 0; k < n; ++k) {
    casadi_real *Jk = jacobian + 6 * CCIK_NQ * k;
    bad = ccik_check_lengths(q + k * CCIK_NQ);
    if (!bad) {
      arg[0] = q + k * CCIK_NQ; res[0] = Jk;
      CCIK_JO(arg, res, iw, w, 0);
      for (i = 0; i < 6 * CCIK_NQ; ++i) if (!isfinite(Jk[i])) { bad = -(1 + 16 + i); break; }
    }
    rc[k] = bad;
  }
}
#endif /* CCIK_KERNELS_PARTIAL */
