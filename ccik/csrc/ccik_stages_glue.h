/*
 * ccik_stages_glue.h -- binds one assembly's CasADi-generated Functions to the stage driver
 * (ccik_stages.h). Included once, after the generated C, with these macros defined by
 * ccik.control.stages.glue_source (the sizes CasADi reports for the Functions):
 *   CCIK_ST_F, CCIK_ST_M            the assembled Function and the margin Function
 *   CCIK_ST_F_ARG/_RES/_IW/_W       sz_arg, sz_res, sz_iw, sz_w of CCIK_ST_F (and CCIK_ST_M_...)
 *   CCIK_ST_N_OUT                   CCIK_ST_F's outputs
 *   CCIK_ST_N, CCIK_ST_NS           actuators, stages
 *   CCIK_ST_M_STAGE                 the stages' task rows, as an initializer list {m_0, m_1, ...}
 *   CCIK_ST_N_E, CCIK_ST_M_EQ       task error size, sum rows
 *   CCIK_ST_M_U, CCIK_ST_M_H        user rows, configuration-dependent rows
 * Entry points: ccik_st_work_size, ccik_st_iwork_size, ccik_st_step (and ccik_st_call: the same with
 * its arguments in one struct), ccik_st_margins, and ccik_st_control: a resolved-rate controller's
 * whole step (the rate box of nonlinear actuator maps, the tip task's reference, the stages,
 * q+ and its pressures), the call ccik_fastcall's Stepper makes.
 */
static const int ccik_st_m_stage[CCIK_ST_NS] = CCIK_ST_M_STAGE;

static int ccik_st_eval(const ccik_real *q, const ccik_real *p_task, const ccik_real *p_lim, ccik_real dt,
                        ccik_real *const *out)
{
    const casadi_real *arg[CCIK_ST_F_ARG];
    casadi_real *res[CCIK_ST_F_RES];
    casadi_int iw[CCIK_ST_F_IW + 1];
    casadi_real w[CCIK_ST_F_W + 1];
    casadi_real d = dt;
    int i;
    arg[0] = q, arg[1] = p_task, arg[2] = p_lim, arg[3] = &d;
    for (i = 0; i < CCIK_ST_N_OUT; ++i) res[i] = out[i];
    return CCIK_ST_F(arg, res, iw, w, 0);
}

static int ccik_st_margin(const ccik_real *q, const ccik_real *p_lim, ccik_real *h)
{
    const casadi_real *arg[CCIK_ST_M_ARG];
    casadi_real *res[CCIK_ST_M_RES];
    casadi_int iw[CCIK_ST_M_IW + 1];
    casadi_real w[CCIK_ST_M_W + 1];
    arg[0] = q, arg[1] = p_lim, res[0] = h;
    return CCIK_ST_M(arg, res, iw, w, 0);
}

/* config: tikhonov, tighten_rounds, max_iter, scale (n), S (m_eq x n, row-major) */
static void ccik_st_problem(const ccik_real *config, ccik_stages_problem *pb)
{
    pb->n = CCIK_ST_N, pb->n_stages = CCIK_ST_NS, pb->m_stage = ccik_st_m_stage, pb->n_e = CCIK_ST_N_E;
    pb->m_eq = CCIK_ST_M_EQ, pb->m_u = CCIK_ST_M_U, pb->m_h = CCIK_ST_M_H;
    pb->tikhonov = config[0], pb->tighten_rounds = (int)config[1], pb->max_iter = (int)config[2];
    pb->scale = config + 3, pb->S = config + 3 + CCIK_ST_N;
    pb->eval = ccik_st_eval, pb->margin = ccik_st_margin;
}

size_t ccik_st_work_size(void)
{
    ccik_stages_problem pb;
    ccik_real c[3] = {0, 0, 0};
    ccik_st_problem(c, &pb);
    return ccik_stages_work_size(&pb);
}

size_t ccik_st_iwork_size(void)
{
    ccik_stages_problem pb;
    ccik_real c[3] = {0, 0, 0};
    ccik_st_problem(c, &pb);
    return ccik_stages_iwork_size(&pb);
}

/* info: status, iterations, solved, has_margin, margin, alpha, resolves, outside */
int ccik_st_step(const ccik_real *config, const ccik_real *q, const ccik_real *p_task, const ccik_real *p_lim,
                 ccik_real dt, ccik_real *dq, ccik_real *e, int *active, ccik_real *info, ccik_real *work, int *iwork)
{
    ccik_stages_problem pb;
    ccik_stages_info in;
    int st;
    ccik_st_problem(config, &pb);
    st = ccik_stages_step(&pb, q, p_task, p_lim, dt, dq, e, active, &in, work, iwork);
    info[0] = in.status, info[1] = in.iterations, info[2] = in.solved, info[3] = in.has_margin;
    info[4] = in.margin, info[5] = in.alpha, info[6] = in.resolves, info[7] = in.outside;
    return st;
}

/* The step's arguments in one struct (one pointer through a foreign-function interface), and
 * the solved stages' active entries listed: hits[k] = 2 * (flat index into active) + (upper
 * side), n_hits of them (at most n_stages * (n + m_u + m_h)). */
typedef struct {
    const ccik_real *config, *q, *p_task, *p_lim;
    ccik_real dt;
    ccik_real *dq, *e;
    int *active;
    ccik_real *info;
    ccik_real *work;
    int *iwork, *hits, *n_hits;
    ccik_real *box; /* lb (n), ub (n) of the step (the function's), or NULL */
} ccik_st_args;

int ccik_st_call(const ccik_st_args *a)
{
    const int width = CCIK_ST_N + CCIK_ST_M_U + CCIK_ST_M_H;
    int st = ccik_st_step(a->config, a->q, a->p_task, a->p_lim, a->dt, a->dq, a->e, a->active, a->info, a->work,
                          a->iwork);
    int i, m = 0, solved = (int)a->info[2];
    for (i = 0; i < solved * width; ++i)
        if (a->active[i]) a->hits[m++] = 2 * i + (a->active[i] > 0);
    *a->n_hits = m;
    if (a->box) { /* lb, ub: outputs 3 n_stages + 1 and + 2, right after e in the work (st_carve) */
        size_t off = (size_t)CCIK_ST_N_E;
        int k;
        for (k = 0; k < CCIK_ST_NS; ++k)
            off += (size_t)CCIK_ST_N * (size_t)CCIK_ST_N + (size_t)CCIK_ST_N + (size_t)ccik_st_m_stage[k] * (size_t)CCIK_ST_N;
        memcpy(a->box, a->work + off, sizeof(ccik_real) * 2 * (size_t)CCIK_ST_N);
    }
    return st;
}

/* A resolved-rate controller's step around ccik_st_call. ref: p (3), v (3), R (9, row-major),
 * w (3): the tip task's target and feed-forward, copied into p_task at `tip` (TipPosition:
 * p, v; TipPose: p, R, v, w). maps (may be NULL): the actuator maps, for the rate box at q
 * (dyn_rate) and the pressures of q+ (pressures). out: q+ (n), dq (n), pressures (n), the tip
 * task's error (6; zeros past its size); info: status (ccik_stages_status; -1: q not finite and
 * positive), flags (1: q outside a limit by > outside_tol, 2: a later stage not applied),
 * iterations, 0. */
typedef struct {
    ccik_st_args *st;
    const ccik_real *ref;
    ccik_real *out;
    int *info;
    int tip, tip_size, tip_err; /* offsets of the tip task's target in p_task and of its error in e */
    const ccik_actuator_maps *maps;
    int dyn_rate, pressures;
    ccik_real outside_tol;
} ccik_st_ctrl;

int ccik_st_control(const ccik_st_ctrl *c, int has_orientation, int use_meas)
{
    const int n = CCIK_ST_N;
    ccik_st_args *a = c->st;
    ccik_real *p = (ccik_real *)a->p_task + c->tip, *qn = c->out, *dq = c->out + n, *pr = c->out + 2 * n;
    ccik_real *err = c->out + 3 * n;
    const ccik_real *q = a->q, *ref = c->ref;
    int i, st;
    if (use_meas || (has_orientation ? c->tip_size != 6 : c->tip_size != 3)) {
        c->info[0] = -2; /* not this assembly's reference kind: the caller's other path */
        return -2;
    }
    for (i = 0; i < n; ++i)
        if (!(q[i] > 0) || q[i] - q[i] != 0) { c->info[0] = -1; return -1; }
    if (c->dyn_rate) ccik_map_rate_box(c->maps, q, (ccik_real *)a->p_lim, (ccik_real *)a->p_lim + n);
    for (i = 0; i < 3; ++i) p[i] = ref[i];
    if (has_orientation) {
        for (i = 0; i < 9; ++i) p[3 + i] = ref[6 + i];
        for (i = 0; i < 3; ++i) p[12 + i] = ref[3 + i], p[15 + i] = ref[15 + i];
    } else {
        for (i = 0; i < 3; ++i) p[3 + i] = ref[3 + i];
    }
    st = ccik_st_call(a);
    for (i = 0; i < n; ++i) qn[i] = q[i] + a->dq[i], dq[i] = a->dq[i];
    if (c->pressures)
        for (i = 0; i < n; ++i) pr[i] = ccik_map_pressure(c->maps, i, qn[i]);
    for (i = 0; i < 6; ++i) err[i] = i < c->tip_size ? a->e[c->tip_err + i] : 0;
    c->info[0] = st;
    c->info[1] = (a->info[7] > c->outside_tol || a->info[7] != a->info[7] ? 1 : 0) |
                 ((int)a->info[2] < CCIK_ST_NS ? 2 : 0);
    c->info[2] = (int)a->info[1];
    c->info[3] = 0;
    return st;
}

int ccik_st_margins(const ccik_real *q, const ccik_real *p_lim, ccik_real *h) { return ccik_st_margin(q, p_lim, h); }
