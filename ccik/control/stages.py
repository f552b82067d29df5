"""The generic lexicographic stage driver over assembled stage data (ccik.control.assemble).

The step runs in C (csrc/ccik_stages.c, one call): the Assembly Function generated as C by
CasADi, the driver and csrc/ccik_qp.c are compiled into one library per assembly (cached by the
source's hash). `StageController.step_reference` is the same algorithm in Python over the same
Function (the reference the tests compare with).

Per step: evaluate the assembled Function once at (q, task parameters, limit parameters, dt);
solve stage 0 with the exact dense QP (csrc/ccik_qp.c, through the default step's library); for
each later stage add the earlier stages' task rows as equalities J δq = J δq* (their optimal
values kept, so a later stage never biases an earlier one that was solved), solve again; project
the result onto the box and the sums (ccik.control.limits.project); then check the
configuration-dependent margins h(q⁺) and tighten the violated rows (re-solve), or shorten the
step, until h(q⁺) ≥ min(0, h(q)) on every row. Each stage's QP is the scaled problem every
backend of the default controller receives (ccik.control.qp.scaled_problem).
"""

from __future__ import annotations

import ctypes
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import SingularConfigurationError
from .assemble import Assembly, Evaluator, assemble
from .controller import ControlStep, norm3
from .formulation import QP
from .limits import project
from .qp import scaled_problem
from .reference import Reference, as_reference
from .tasks import TipPointing, TipPose, TipPosition

TIGHTEN_ROUNDS = 4  # re-solves with tightened configuration-dependent rows before the step is shortened
SHORTEN = (0.5, 0.25, 0.125, 0.0625, 0.0)  # fractions of the step tried when re-solves did not restore h ≥ 0


@dataclass(slots=True)
class TaskStep(ControlStep):
    """ControlStep of a controller built with tasks= or configuration-dependent constraints.

    error / position_error / orientation_error: of the tip task (the first Tip* task; NaN if none).
    task_errors: each task's error at q (in the order given). stages_solved: how many stages
    were solved and applied. limited: (stage, labels of the limits active at its optimum), for
    each stage where an inequality was active ("length bound a3", "rate limit a0", "row 1",
    "obstacle 2 section 1 segment 4"). margin: min over the configuration-dependent rows of
    h(q⁺) [m] (the certified clearance beyond min_distance), None without such rows.
    shortened: the fraction of the solved step commanded (1: the full step). resolves: the
    re-solves with tightened configuration-dependent rows (0: the first solve kept its margins)."""

    task_errors: list = field(default_factory=list)
    stages_solved: int = 0
    limited: list = field(default_factory=list)
    margin: float | None = None
    shortened: float = 1.0
    resolves: int = 0


GLUE = r"""
/* ---- glue: the assembled Function {f} (and {m}) bound to ccik_stages_problem ---- */
static const int ccik_st_m_stage[{ns}] = {{{m_stage}}};

static int ccik_st_eval(const ccik_real *q, const ccik_real *p_task, const ccik_real *p_lim, ccik_real dt,
                        ccik_real *const *out)
{{
    const casadi_real *arg[{f_arg}];
    casadi_real *res[{f_res}];
    casadi_int iw[{f_iw} + 1];
    casadi_real w[{f_w} + 1];
    casadi_real d = dt;
    int i;
    arg[0] = q, arg[1] = p_task, arg[2] = p_lim, arg[3] = &d;
    for (i = 0; i < {n_out}; ++i) res[i] = out[i];
    return {f}(arg, res, iw, w, 0);
}}

static int ccik_st_margin(const ccik_real *q, const ccik_real *p_lim, ccik_real *h)
{{
    const casadi_real *arg[{m_arg}];
    casadi_real *res[{m_res}];
    casadi_int iw[{m_iw} + 1];
    casadi_real w[{m_w} + 1];
    arg[0] = q, arg[1] = p_lim, res[0] = h;
    return {m}(arg, res, iw, w, 0);
}}

/* config: tikhonov, tighten_rounds, max_iter, scale (n), S (m_eq x n, row-major) */
static void ccik_st_problem(const ccik_real *config, ccik_stages_problem *pb)
{{
    pb->n = {n}, pb->n_stages = {ns}, pb->m_stage = ccik_st_m_stage, pb->n_e = {n_e};
    pb->m_eq = {m_eq}, pb->m_u = {m_u}, pb->m_h = {m_h};
    pb->tikhonov = config[0], pb->tighten_rounds = (int)config[1], pb->max_iter = (int)config[2];
    pb->scale = config + 3, pb->S = config + 3 + {n};
    pb->eval = ccik_st_eval, pb->margin = ccik_st_margin;
}}

size_t ccik_st_work_size(void) {{ ccik_stages_problem pb; ccik_real c[3] = {{0, 0, 0}}; ccik_st_problem(c, &pb); return ccik_stages_work_size(&pb); }}
size_t ccik_st_iwork_size(void) {{ ccik_stages_problem pb; ccik_real c[3] = {{0, 0, 0}}; ccik_st_problem(c, &pb); return ccik_stages_iwork_size(&pb); }}

/* info: status, iterations, solved, has_margin, margin, alpha, resolves */
int ccik_st_step(const ccik_real *config, const ccik_real *q, const ccik_real *p_task, const ccik_real *p_lim,
                 ccik_real dt, ccik_real *dq, ccik_real *e, int *active, ccik_real *info, ccik_real *work, int *iwork)
{{
    ccik_stages_problem pb;
    ccik_stages_info in;
    int st;
    ccik_st_problem(config, &pb);
    st = ccik_stages_step(&pb, q, p_task, p_lim, dt, dq, e, active, &in, work, iwork);
    info[0] = in.status, info[1] = in.iterations, info[2] = in.solved, info[3] = in.has_margin;
    info[4] = in.margin, info[5] = in.alpha, info[6] = in.resolves;
    return st;
}}

int ccik_st_margins(const ccik_real *q, const ccik_real *p_lim, ccik_real *h) {{ return ccik_st_margin(q, p_lim, h); }}
"""

STATUS = ("solved", "max_iter", "infeasible", "error", "model_error")


def csrc_text(names=("ccik_real.h", "ccik_qp.h", "ccik_qp.c", "ccik_stages.h", "ccik_stages.c")) -> str:
    """The driver's C files as one translation unit (their local #includes dropped)."""
    from ..compiled import CSRC

    parts = []
    for name in names:
        text = (CSRC / name).read_text()
        text = "\n".join(line for line in text.splitlines()
                         if not line.strip().startswith(('#include "ccik_real.h"', '#include "ccik_qp.h"',
                                                         '#include "ccik_stages.h"')))
        parts.append(f"/* ---- {name} ---- */\n{text}")
    return "\n".join(parts) + "\n"


def glue_source(a: Assembly, n: int, m_eq: int) -> str:
    """The lines binding the assembled Functions (generated by CasADi beside them) to the driver."""
    f, m = a.function, a.margin
    return GLUE.format(f=f.name(), m=m.name(), ns=len(a.stages), m_stage=", ".join(str(f.size1_out(3 * k + 2))
                                                                                  for k in range(len(a.stages))),
                       f_arg=f.sz_arg(), f_res=f.sz_res(), f_iw=f.sz_iw(), f_w=f.sz_w(), n_out=f.n_out(),
                       m_arg=m.sz_arg(), m_res=m.sz_res(), m_iw=m.sz_iw(), m_w=m.sz_w(), n=n,
                       n_e=f.size1_out(3 * len(a.stages)), m_eq=m_eq, m_u=a.n_user_rows, m_h=len(a.row_labels))


def driver_source(a: Assembly, n: int, m_eq: int) -> str:
    """One translation unit: the driver, ccik_qp.c, the CasADi C of the Assembly's Functions, the glue."""
    from ..compiled import casadi_source

    return csrc_text() + casadi_source([a.function, a.margin]) + glue_source(a, n, m_eq)


def load_driver(a: Assembly, n: int, m_eq: int) -> ctypes.CDLL:
    """The compiled driver for this assembly (built once, cached on disk by the source's hash)."""
    import os

    from ..compiled import build_shared_library, compiler

    if compiler() is None or os.environ.get("CCIK_NO_COMPILE"):
        raise ValueError("tasks= and configuration-dependent constraints need the compiled stage driver "
                         "(csrc/ccik_stages.c): no C compiler was found (or CCIK_NO_COMPILE is set)")
    lib = ctypes.CDLL(str(build_shared_library(driver_source(a, n, m_eq), "ccik_stages", ("-O1",))))
    lib.ccik_st_work_size.restype = lib.ccik_st_iwork_size.restype = ctypes.c_size_t
    lib.ccik_st_work_size.argtypes = lib.ccik_st_iwork_size.argtypes = []
    P = ctypes.c_void_p
    lib.ccik_st_step.argtypes = [P, P, P, P, ctypes.c_double, P, P, P, P, P, P]
    lib.ccik_st_step.restype = ctypes.c_int
    lib.ccik_st_margins.argtypes = [P, P, P]
    lib.ccik_st_margins.restype = ctypes.c_int
    return lib


class QPBinding:
    """ccik_qp_solve_ex of a library that holds csrc/ccik_qp.c, with buffers (the reference driver)."""

    def __init__(self, lib, n: int):
        self.f = lib.ccik_qp_solve_ex
        P, I = ctypes.c_void_p, ctypes.c_int
        self.f.argtypes = [I, I, I] + [P] * 10 + [P, P, P, I, P, P, I]
        self.f.restype = ctypes.c_int
        lib.ccik_qp_work_size.restype = lib.ccik_qp_iwork_size.restype = ctypes.c_size_t
        lib.ccik_qp_work_size.argtypes = lib.ccik_qp_iwork_size.argtypes = [I, I, I]
        self.lib, self.n = lib, n
        self.x = np.zeros(n)
        self.info = np.zeros(4, np.intc)
        self._sizes = None

    def solve(self, P, c, lb, ub, A, b, G, r_lo, r_hi):
        n = self.n
        me = 0 if A is None else A.shape[0]
        mi = 0 if G is None else G.shape[0]
        if self._sizes != (me, mi):
            self.work = np.zeros(self.lib.ccik_qp_work_size(n, me, mi))
            self.iwork = np.zeros(self.lib.ccik_qp_iwork_size(n, me, mi), np.intc)
            self.active = np.zeros(n + mi, np.intc)
            self._sizes = (me, mi)
        arrs = (P, c, lb, ub, A, b, G, r_lo, r_hi)
        ptr, keep = [], []
        for a in arrs:  # scaled_problem's arrays are new float64 arrays: contiguous already
            if a is None:
                ptr.append(None)
            else:
                if not (a.flags.c_contiguous and a.dtype == np.float64):
                    a = np.ascontiguousarray(a, dtype=float)
                    keep.append(a)
                ptr.append(a.ctypes.data)
        st = self.f(n, me, mi, *ptr, self.x.ctypes.data, self.info.ctypes.data, self.work.ctypes.data,
                    self.iwork.ctypes.data, 0, None, self.active.ctypes.data, 0)
        return self.x.copy(), int(st), int(self.info[1]), self.active.copy()


class StageController:
    """The step of ResolvedRateController(model, dt, tasks=[...], constraints=[...])."""

    def __init__(self, ctrl, tasks, climits, lib=None):
        self.ctrl, self.model, self.n = ctrl, ctrl.model, ctrl.n
        w = ctrl.weights
        self.tasks = list(tasks)
        self.climits = list(climits)
        self.assembly: Assembly = assemble(self.model, self.tasks, ctrl.limits, self.climits, w.damping, w.gain)
        self.tip = next((t for t in self.tasks if isinstance(t, (TipPosition, TipPose, TipPointing))), None)
        a, L, n = self.assembly, ctrl.limits, self.n
        self.lib = load_driver(a, n, L.S.shape[0])
        self._p_task, self._p_lim = np.zeros(a.n_task_params), np.zeros(a.n_limit_params)
        self._config = np.concatenate([[w.damping, TIGHTEN_ROUNDS, 0], ctrl.scale, L.S.ravel()]).astype(float)
        self._work = np.zeros(self.lib.ccik_st_work_size())
        self._iwork = np.zeros(self.lib.ccik_st_iwork_size(), np.intc)
        m_c = a.n_user_rows + len(a.row_labels)
        self._q, self._dq = np.zeros(n), np.zeros(n)
        self._e = np.zeros(sum(t.size for t in self.tasks))
        self._active = np.zeros((len(a.stages), n + m_c), np.intc)
        self._info = np.zeros(7)
        P = ctypes.c_void_p
        ptr = lambda x: P(x.ctypes.data)  # noqa: E731
        self._args = (ptr(self._config), ptr(self._q), ptr(self._p_task), ptr(self._p_lim), ctypes.c_double(ctrl.dt),
                      ptr(self._dq), ptr(self._e), ptr(self._active), ptr(self._info), ptr(self._work),
                      ptr(self._iwork))
        self._call = self.lib.ccik_st_step
        self._ref = None  # the Python reference driver's evaluators, built on first use
        self._box_tol = None
        self._pos_l = (L.pos_lo.tolist(), L.pos_hi.tolist())

    def _outside(self, q) -> bool:
        """ResolvedRateController._outside with the tolerances folded in once."""
        if self._box_tol is None:
            from .controller import OUTSIDE_TOL

            L = self.ctrl.limits
            self._box_tol = ((L.pos_lo - OUTSIDE_TOL).tolist(), (L.pos_hi + OUTSIDE_TOL).tolist())
            self._rows_too = bool(L.S.shape[0] or L.C.shape[0])
        lo, hi = self._box_tol
        for x, a, b in zip(q.tolist(), lo, hi):  # n ≈ 9: a Python loop beats two numpy reductions
            if x < a or x > b:
                return True
        return self.ctrl._outside(q) if self._rows_too else False

    def _margin(self, q, p_lim):
        """h(q; p_lim) (m_h,) [m], by the compiled margin function."""
        q = np.ascontiguousarray(q, dtype=float)
        p = np.ascontiguousarray(p_lim, dtype=float)
        h = np.zeros(len(self.assembly.row_labels))
        if h.shape[0]:
            self.lib.ccik_st_margins(q.ctypes.data, p.ctypes.data, h.ctypes.data)
        return h

    # --- parameters ------------------------------------------------------------------
    def _load_parameters(self, q):
        a, L = self.assembly, self.ctrl.limits
        for t, (s_target, s_ff) in zip(self.tasks, a.param_slices):
            self._p_task[s_target] = t.target
            self._p_task[s_ff] = t.feedforward
        box = L.delta_bounds(q).copy()
        lay = a.limit_param_layout
        self._p_lim[lay["lo"]], self._p_lim[lay["hi"]] = box[0], box[1]
        t = L.sum_targets(q, box) if L.S.shape[0] else L.b
        self._p_lim[lay["t"]] = t
        if L.C.shape[0]:
            self._p_lim[lay["r_lo"]], self._p_lim[lay["r_hi"]] = L.row_bounds(q, box)
        for j, lim in enumerate(self.climits):
            self._p_lim[lay[j]] = lim.parameters
        return box, t

    def task_parameters(self) -> np.ndarray:
        """The task parameters (every task's target and feed-forward, the layout of the generated
        C's p_task), a copy."""
        for t, (s_target, s_ff) in zip(self.tasks, self.assembly.param_slices):
            self._p_task[s_target] = t.target
            self._p_task[s_ff] = t.feedforward
        return self._p_task.copy()

    def limit_parameters(self, q=None) -> np.ndarray:
        """The limit parameters (the box, sums and rows at q when given, then each constraint's
        parameters: the layout of the generated C's p_lim), a copy."""
        self._load_parameters(self.ctrl.robot.rest_lengths if q is None else np.asarray(q, dtype=float))
        return self._p_lim.copy()

    def set_reference(self, reference) -> None:
        """The tip task's target from a position (3,), a pose (4, 4) or a Reference."""
        if self.tip is None:
            raise ValueError("step(q, reference): no tip task (TipPosition, TipPose or TipPointing) among tasks=; "
                             "call step(q) after setting the tasks' targets")
        if type(self.tip) is TipPosition:  # the common case without re-validating a Reference
            if isinstance(reference, Reference):
                self.tip.target, self.tip.feedforward = reference.position.copy(), reference.velocity.copy()
                return
            if type(reference) is np.ndarray and reference.shape == (3,):
                x, y, z = reference.tolist()
                if math.isfinite(x) and math.isfinite(y) and math.isfinite(z):
                    self.tip.target, self.tip.feedforward = reference.astype(float), np.zeros(3)
                    return
        ref = reference if isinstance(reference, Reference) else as_reference(reference)
        if isinstance(self.tip, TipPosition):
            self.tip.set_target(ref.position, ref.velocity)
        elif isinstance(self.tip, TipPose):
            if ref.orientation is None:
                raise ValueError("reference: the tip task is a TipPose, give a pose (4, 4) or a Reference with orientation")
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = ref.orientation, ref.position
            self.tip.set_target(T, ref.velocity, ref.angular_velocity)
        else:
            if ref.orientation is None:
                raise ValueError("reference: the tip task is a TipPointing, give a pose (4, 4) or a Reference with orientation")
            self.tip.set_target(ref.orientation[:, 2])

    # --- one step --------------------------------------------------------------------
    def step(self, q, reference=None, tip_pose=None) -> TaskStep:
        """One step from q [m]; with `reference` the tip task's target is set first (and kept);
        tip_pose: a measured tip pose (4, 4) for the tip task's error (track() with a plant)."""
        ctrl = self.ctrl
        q = ctrl._check_q(q)
        if reference is not None:
            self.set_reference(reference)
        if tip_pose is None:
            with ctrl._lock:
                return self._step(q)
        return self._step_measured(q, ctrl._check_pose(tip_pose))

    def _step_measured(self, q, T_meas) -> TaskStep:
        """The tip task's error from a measured tip pose: its target is moved by the model's
        offset, target' = target + (p_fk − p_meas) (and R_target·R_measᵀ·R_fk), so that
        e = target' − FK(q) is the measured error; the target is restored after the step."""
        tip = self.tip
        if tip is None:
            raise ValueError("tip_pose given, but no tip task (TipPosition, TipPose or TipPointing) among tasks=")
        try:
            T_fk = self.model.fk(q, allow_outside_limits=True)
        except (SingularConfigurationError, ValueError, ArithmeticError):
            T_fk = T_meas
        with self.ctrl._lock:  # the moved target is never seen by another thread's step
            saved = tip.target.copy()
            if isinstance(tip, TipPosition):
                tip.target = saved + (T_fk[:3, 3] - T_meas[:3, 3])
            elif isinstance(tip, TipPose):
                R = saved[3:].reshape(3, 3) @ T_meas[:3, :3].T @ T_fk[:3, :3]
                tip.target = np.concatenate([saved[:3] + (T_fk[:3, 3] - T_meas[:3, 3]), R.ravel()])
            else:
                tip.target = T_fk[:3, :3] @ T_meas[:3, :3].T @ saved
            try:
                return self._step(q)
            finally:
                tip.target = saved

    def _step(self, q) -> TaskStep:
        t0 = time.perf_counter()
        a, ctrl = self.assembly, self.ctrl
        box, _ = self._load_parameters(q)
        self._q[:] = q
        self._call(*self._args)
        info = self._info
        status, solved = STATUS[int(info[0])], int(info[2])
        dq = self._dq.copy()
        if status == "solved" and self._outside(q):
            status = "recovering"
        limited = []
        if solved:
            hits = np.flatnonzero(self._active[:solved]).tolist()  # few entries: the active set
            if hits:
                limited = self._labels_of(hits, q, box)
        e = self._e.copy()
        task_errors = [e[sl] for sl in a.task_slices]
        q_next = q + dq
        pressures = ctrl._pressure(q_next) if ctrl._pressure is not None else None
        err, pe, oe = self._tip_error(task_errors)
        margin = float(info[4]) if info[3] else None
        return TaskStep(q_next, dq, pressures, err, pe, oe, status, int(info[1]), time.perf_counter() - t0,
                        solved < len(a.stages), task_errors, solved, limited, margin, float(info[5]), int(info[6]))

    # --- the reference driver: the same algorithm in Python over the same Function ---------------
    def step_reference(self, q, reference=None) -> TaskStep:
        """The step by the Python reference driver (the assembled Function evaluated from Python,
        each stage solved by ccik_qp through ctypes); same results as `step` to rounding."""
        q = self.ctrl._check_q(q)
        if reference is not None:
            self.set_reference(reference)
        with self.ctrl._lock:
            return self._step_reference(q)

    def _reference(self):
        if self._ref is None:
            f = Evaluator(self.assembly.function)
            m = Evaluator(self.assembly.margin, compiled=f.backend == "compiled")
            f.inputs[3][:] = self.ctrl.dt
            self._ref = (f, m, QPBinding(self.lib, self.n))
        return self._ref

    def _margin_reference(self, q, p_lim):
        m = self._reference()[1]
        m.inputs[0][:] = q
        m.inputs[1][:] = p_lim
        m()
        return m.outputs[0].copy()

    def _evaluate(self, q):
        f = self._reference()[0]
        f.inputs[0][:] = q
        f.inputs[1][:] = self._p_task
        f.inputs[2][:] = self._p_lim
        f()
        return [f.output(i) for i in range(len(f.outputs))]  # views: valid until the next call

    def _step_reference(self, q) -> TaskStep:
        t0 = time.perf_counter()
        ctrl, a, n = self.ctrl, self.assembly, self.n
        L = ctrl.limits
        box, t_sum = self._load_parameters(q)
        try:
            out = self._evaluate(q)
            ok = math.isfinite(sum(float(o.sum()) for o in out[:3 * len(a.stages) + 1]))
        except (SingularConfigurationError, RuntimeError, ValueError):
            ok, out = False, None
        ns = len(a.stages)
        h = None
        if out is not None:
            e_all = out[3 * ns].ravel()
            lb, ub, b_eq, C, c_lo, c_hi, h = out[3 * ns + 1:]
            lb, ub, b_eq, c_lo, c_hi, h = (v.ravel() for v in (lb, ub, b_eq, c_lo, c_hi, h))
        task_errors = [e_all[s].copy() for s in a.task_slices] if out is not None else \
            [np.full(t.size, np.nan) for t in self.tasks]
        status, iters, solved, limited, dq = "model_error", 0, 0, [], np.zeros(n)
        alpha, margin, resolves = 1.0, None, 0
        if ok:
            m_h = h.shape[0]
            extra = np.zeros(m_h)  # tightening of the configuration-dependent rows' lower bounds
            for resolves in range(TIGHTEN_ROUNDS + 1):
                lo_now = c_lo.copy()
                if m_h:
                    lo_now[a.n_user_rows:] += extra
                dq_s, st, it, solved_k, limited_k = self._solve_stages(out, lb, ub, b_eq, C, lo_now, c_hi, q, box)
                iters += it
                if st != "solved":
                    if status != "solved":  # the first solve: no step
                        status, solved, limited = st, solved_k, limited_k
                    break  # a tightened re-solve failed: shorten the last solved step below
                status, solved, limited = st, solved_k, limited_k
                dq = project(dq_s, box, L.groups, t_sum) if L.groups else np.minimum(np.maximum(dq_s, box[0]), box[1])
                if not m_h:
                    break
                h_next = np.array(self._margin_reference(q + dq, self._p_lim)).ravel()
                need = np.minimum(h, 0.0)
                bad = h_next < need
                if not bad.any():
                    margin = float(h_next.min())
                    break
                # curvature ate into these rows: ask the linearised row for the deficit again
                # (1.5×, beyond the current step's value), then re-solve every stage
                rows_now = C[a.n_user_rows:] @ dq
                want = rows_now + 1.5 * (need - h_next) + 1e-9
                extra = np.where(bad, np.maximum(extra, want - c_lo[a.n_user_rows:]), extra)
            if status == "solved" and m_h and margin is None:
                # re-solves did not restore the margins: shorten the step (q + α·δq meets the box
                # and the sums for every α ∈ [0, 1]: they are convex and δq = 0 meets them)
                need = np.minimum(h, 0.0)
                for alpha in SHORTEN:
                    h_next = np.array(self._margin_reference(q + alpha * dq, self._p_lim)).ravel()
                    if np.all(h_next >= need):
                        margin = float(h_next.min())
                        break
                dq = alpha * dq
                if alpha == 0.0:
                    dq = self._hold(q, box, t_sum)
                    margin = float(np.array(self._margin_reference(q + dq, self._p_lim)).min())
        if status != "solved":
            dq = self._hold(q, box, t_sum)
            if status not in ("infeasible", "model_error", "max_iter"):
                status = "error"
            if h is not None and h.shape[0]:
                margin = float(np.array(self._margin_reference(q + dq, self._p_lim)).min())
        elif ctrl._outside(q):
            status = "recovering"
        q_next = q + dq
        pressures = ctrl._pressure(q_next) if ctrl._pressure is not None else None
        err, pe, oe = self._tip_error(task_errors)
        return TaskStep(q_next, dq, pressures, err, pe, oe, status, iters, time.perf_counter() - t0, solved < len(a.stages),
                        task_errors, solved, limited, margin, alpha, resolves)

    def _hold(self, q, box, t_sum):
        """The fallback step: δq = 0 projected onto the box and the sums (holds, or moves back
        towards the limits from outside them)."""
        L = self.ctrl.limits
        z = np.zeros(self.n)
        return project(z, box, L.groups, t_sum) if L.groups else np.minimum(np.maximum(z, box[0]), box[1])

    def _tip_error(self, task_errors):
        if self.tip is None:
            return np.full(3, np.nan), math.nan, None
        e = task_errors[self.tasks.index(self.tip)]
        pe = norm3(*e[:3].tolist())
        oe = norm3(*e[3:6].tolist()) if e.shape[0] == 6 else None
        return e, pe, oe

    def _solve_stages(self, out, lb, ub, b_eq, C, c_lo, c_hi, q, box):
        """Stages in order; returns (δq, status of stage 0, iterations, stages solved, limited)."""
        a, n, ctrl = self.assembly, self.n, self.ctrl
        L = ctrl.limits
        S_rows, t_rows = [L.S], [b_eq]
        dq_best, status0, iters, solved, limited = None, "error", 0, 0, []
        tik = ctrl.weights.damping
        for k in range(len(a.stages)):
            H, g, Jk = out[3 * k], out[3 * k + 1].ravel(), out[3 * k + 2]
            qp = QP(H, g, np.vstack([lb, ub]), np.vstack(S_rows), np.concatenate(t_rows), C, c_lo, c_hi,
                    np.zeros(0), None, tik)
            try:
                P, c, l, u, A, b, G, rl, rh = scaled_problem(qp, ctrl.scale)
            except FloatingPointError:
                break
            x, st, it, active = self._reference()[2].solve(P, c, l, u, A, b, G, rl, rh)
            iters += it
            if st != 0 or not np.all(np.isfinite(x)):
                if k == 0:
                    status0 = {1: "max_iter", 2: "infeasible"}.get(st, "error")
                break
            dq = x * ctrl.scale
            if k == 0:
                status0 = "solved"
            dq_best, solved = dq, k + 1
            labels = self._active_labels(active, q, box)
            if labels:
                limited.append((k, labels))
            S_rows.append(Jk)
            t_rows.append(Jk @ dq)
        return dq_best, status0, iters, solved, limited

    def _labels_of(self, hits, q, box):
        """(stage, labels) for the flat indices `hits` of the active array (stages × (n + m_c))."""
        width, n, a = self._active.shape[1], self.n, self.assembly
        nu, row_labels = a.n_user_rows, a.row_labels
        values = self._active.ravel()[hits].tolist()
        out, k_now, cur, qs, boxs = [], -1, None, None, None
        for h, v in zip(hits, values):
            k, j = divmod(h, width)
            if k != k_now:
                if cur is not None:
                    out.append((k_now, tuple(cur)))
                k_now, cur = k, []
            if j < n:
                if qs is None:
                    qs, boxs = q.tolist(), box.tolist()
                side = 0 if v < 0 else 1
                cur.append(("length bound" if boxs[side][j] == self._pos_l[side][j] - qs[j] else "rate limit") + f" a{j}")
            else:
                r = j - n
                cur.append(f"row {r}" if r < nu else row_labels[r - nu])
        out.append((k_now, tuple(cur)))
        return out

    def _active_labels(self, active, q, box):
        """Labels of the active entries of one stage's active set (bounds, then rows of C)."""
        n, a = self.n, self.assembly
        out = []
        qs = boxs = None
        nz = np.flatnonzero(active).tolist()
        for j in nz:
            if j >= n:
                break
            v = int(active[j])
            if v:
                if qs is None:
                    qs, boxs = q.tolist(), box.tolist()
                side = 0 if v < 0 else 1
                pos = self._pos_l[side][j] - qs[j]
                out.append(("length bound" if boxs[side][j] == pos else "rate limit") + f" a{j}")
        nu = a.n_user_rows
        for j in nz:
            if j >= n:
                r = j - n
                out.append(f"row {r}" if r < nu else a.row_labels[r - nu])
        return tuple(out)
