"""Tasks + limits → each lexicographic stage's QP data, as ONE CasADi Function.

Decision variable δq [m] (q⁺ = q + δq), period dt [s]. For the tasks of stage k (same priority),
with e_i(q; p_i) their errors, J_i = ∂e_i/∂q (CasADi AD), W_i their weights, K_i their gains,
f_i their feed-forwards and v_i = sat(K_i e_i + f_i) their commanded error rates:

    stage k:  min ½ Σ_i ‖J_i δq + dt·v_i‖²_{W_i} + ½λ‖δq‖²
              ⇒ H_k = Σ J_iᵀ W_i J_i + λI,   g_k = dt·Σ J_iᵀ W_i v_i
    subject to (every stage)
              lo ≤ δq ≤ hi                          box
              S δq = t                              inextensible sums
              r_lo ≤ C δq ≤ r_hi                    user rows
              ∇h_j·δq ≥ −γ_j h_j                    configuration-dependent limits (velocity damper)
              J_i δq = J_i δq_m*  for every task i of every stage m < k (its optimal value kept)

with, from the LimitSet (position box [q_lo, q_hi], rate box [r_lo(q), r_hi(q)], S q⁺ = b,
c_lo ≤ C q⁺ ≤ c_hi):

    lo = clip(q_lo − q, r_lo, r_hi),  hi = clip(q_hi − q, r_lo, r_hi)
        (outside [q_lo, q_hi] the rate wins: the box lies on the side that moves back);
    t = clip(b − S q, S·lo, S·hi)  (the exact sum when reachable within the box, else the nearest);
    r_lo = min(c_lo − C q, reach_hi),  r_hi = max(c_hi − C q, reach_lo)  (reach of C δq over the box:
        a state off a row moves back at the rate limits instead of holding with an infeasible QP);
    sat(v): for the tasks with `saturate` (the tip and backbone-point tasks), per block b of the
        task (TipPose: position, orientation), v_b scaled down so that
        |dt·v_b| ≤ 10·Σ_j |J_b[:, j]|·max(|lo_j|, |hi_j|), ten times the largest block displacement
        a step in the box can make: a larger command saturates the step anyway, and the clip keeps
        a target 1e50 m away from overflowing the QP data.

The LimitSet's numbers (the boxes, b, the user rows) enter as limit parameters (the rate box
rewritten each step for q-dependent limits), so that one compiled Function serves every limit
set of the same structure; the formulas are symbolic here, once, and every consumer (the
compiled stage driver, its Python reference, the generated C) evaluates this one Function. The equality
rows of earlier stages are appended by the stage driver (ccik.control.stages), which solves each
stage with the exact dense QP (csrc/ccik_qp.c).

A configuration-dependent limit (`ConfigurationLimit`) gives h(q; p) = d(q; p) − δ(q; p) − d_min
≥ 0 where d is differentiable and δ ≥ 0 an inflation (e.g. the gap between sample points), held
constant over the step: its row is ∇d·δq ≥ −γ·h (the linearisation of h(q⁺) ≥ (1 − γ)·h). The
stage driver then checks the true h(q⁺) and tightens the rows where curvature ate into them.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..compiled import compiled_function
from .tasks import Chain, Task, _write


class ConfigurationLimit:
    """A limit h(q; p) ≥ 0 that depends on the configuration, evaluated every step.

    Subclasses set `n_parameters`, fill `self.parameters` (runtime values) and define
    `margins(chain, p) -> (d, inflation, labels)`: d (m,) a CasADi expression differentiated
    for the rows, inflation (m,) ≥ 0 not differentiated (held over the step), labels m strings
    naming each row ("obstacle 2 section 1"). h = d − inflation − min_distance.
    gain γ ∈ (0, 1]: the fraction of the remaining margin a step may use.
    Optionally `item_kinds()` states the rows as alike items (ObstacleAvoidance: one obstacle);
    the assembler then compiles one row function per kind, called once per item.
    """

    n_parameters: int = 0
    name: str = "limit"

    def __init__(self, min_distance: float = 0.0, gain: float = 0.5):
        from ..inputs import positive_number

        self.min_distance = positive_number(f"{type(self).__name__}.min_distance", min_distance, allow_zero=True,
                                            unit="m")
        g = positive_number(f"{type(self).__name__}.gain", gain)
        if g > 1:
            raise ValueError(f"{type(self).__name__}.gain must be in (0, 1] (the fraction of the margin one step "
                             f"may use), got {gain!r}")
        self.gain = g
        self.parameters = np.zeros(self.n_parameters)

    @property
    def parameters(self) -> np.ndarray:
        """The limit's runtime parameters (n_parameters,), e.g. obstacle positions [m]."""
        return self._parameters

    @parameters.setter
    def parameters(self, value) -> None:
        self._parameters = value
        _write(getattr(self, "_sinks", ()), value)

    def attach(self, view: np.ndarray) -> None:
        """Also write the parameters into this buffer (a controller's limit parameters) from now on."""
        import weakref

        self._sinks = [r for r in getattr(self, "_sinks", []) if r() is not None] + [weakref.ref(view)]
        view[...] = self._parameters

    def bind(self, chain: Chain) -> None:
        """Check the limit against the robot (called once, when the controller is built)."""

    def margins(self, chain: Chain, p: ca.SX):
        raise NotImplementedError


class PointChain(Chain):
    """The chain for configuration-dependent limits: each backbone point at a fixed fraction is a
    symbol Y_k standing for its expression y_k(q), so that a row's gradient is formed by the
    chain rule, ∂d/∂q = (∂d/∂Y)(∂y/∂q) + ∂d/∂q|_Y, with ∂d/∂Y by one reverse sweep over that
    row alone (a forward sweep per actuator over every row would cost several times more: each
    row reads only two points, but many rows read each point)."""

    def __init__(self, model, q: ca.SX, geometry: ca.SX | None = None):
        super().__init__(model, q, geometry)
        self._symbols, self._exprs, self._cache = [], [], {}

    def point(self, section: int, fraction) -> ca.SX:
        if isinstance(fraction, (ca.SX, ca.MX)):
            return super().point(section, fraction)
        key = (int(section), float(fraction))
        if key not in self._cache:
            self._cache[key] = ca.SX.sym(f"y{len(self._symbols)}", 3)
            self._symbols.append(self._cache[key])
            self._exprs.append(super().point(section, fraction))
        return self._cache[key]

    def jacobian(self, d: ca.SX) -> ca.SX:
        """∂d/∂q (m×n) of a column d of expressions in the point symbols, q and parameters,
        with the points substituted."""
        q, n = self.q, self.n_actuators
        if not self._symbols:
            return ca.jacobian(d, q)
        Y, y = ca.vertcat(*self._symbols), ca.vertcat(*self._exprs)
        Jy = ca.jacobian(y, q)
        rows = []
        for r in range(d.shape[0]):
            row = ca.gradient(d[r], Y).T @ Jy
            if ca.depends_on(d[r], q):
                row = row + ca.gradient(d[r], q).T
            rows.append(row)
        return self.substitute(ca.vertcat(*rows)) if rows else ca.SX.zeros(0, n)

    def substitute(self, x: ca.SX) -> ca.SX:
        """x with the point symbols replaced by their expressions in q."""
        if not self._symbols:
            return x
        return ca.substitute(x, ca.vertcat(*self._symbols), ca.vertcat(*self._exprs))


class ItemChain(Chain):
    """The chain seen by the row function of one item of a limit (ConfigurationLimit.item_kinds):
    backbone points at fixed fractions and the section transforms are symbols, inputs of that
    function, evaluated once per step for all items."""

    def __init__(self, model, q: ca.SX, geometry: ca.SX | None = None):
        super().__init__(model, q, geometry)
        self._symbols, self._exprs, self._cache = [], [], {}
        self._T = None

    def point(self, section: int, fraction) -> ca.SX:
        if isinstance(fraction, (ca.SX, ca.MX)):
            raise ValueError("an item limit reads backbone points at fixed fractions (numbers)")
        key = (int(section), float(fraction))
        if key not in self._cache:
            self._cache[key] = ca.SX.sym(f"y{len(self._symbols)}", 3)
            self._symbols.append(self._cache[key])
            self._exprs.append(Chain.point(self, section, fraction))
        return self._cache[key]

    def section_transforms(self) -> ca.SX:
        if self._T is None:
            self._T = ca.SX.sym("T", 4 * self.n_sections, 4)
        return self._T

    def tip_pose(self):
        raise ValueError("an item limit reads backbone points and section transforms only")

    def tangent(self, section, fraction):
        raise ValueError("an item limit reads backbone points and section transforms only")

    def symbols(self):
        """(Y, y(q)): the point symbols and their expressions, stacked."""
        if not self._symbols:
            return ca.SX.sym("Y", 0), ca.SX.zeros(0, 1)
        return ca.vertcat(*self._symbols), ca.vertcat(*self._exprs)

    def transforms(self):
        """(T symbol, its expression in q); zeros when no item read them."""
        return self.section_transforms(), Chain.section_transforms(self)


@dataclass
class Assembly:
    """The assembled Function and its layout.

    function: (q (n), task_params (per task: target, feed-forward, weight, gain), limit_params, dt) →
        for each stage k: H_k (n×n), g_k (n), J_k (m_k×n);
        then e (Σ task sizes), lb (n), ub (n), b_eq (m_eq), Cᵀ (n×m_c: C row-major), c_lo (m_c),
        c_hi (m_c), h (m_h), outside (2): how far q lies beyond a position bound, a sum or a
        user row [m] (≤ 0 inside), and the model check (NaN where the model is singular at q, else 0).
    limit_params: the LimitSet's numbers (LIMIT_DATA: rate box, position box [m], the sums' b,
        the user rows' bounds and C row-major), then each configuration-dependent limit's
        parameters (limit_param_layout).
    margin: (q, limit_params) → h (m_h), the configuration-dependent margins alone (the check).
    """

    function: ca.Function
    margin: ca.Function
    stages: list  # per stage, the tasks
    task_slices: list  # per task, slice of e
    param_slices: list  # per task, (slice of its target, slice of its feed-forward) in task_params
    n_task_params: int
    limit_param_layout: dict  # name → slice in limit_params
    n_limit_params: int
    row_labels: list  # labels of the configuration-dependent rows (after the user rows in C)
    n_user_rows: int
    n_eq: int
    tuning_slices: list  # per task, (slice of its weight, slice of its gain) in task_params
    default_gain: float  # [1/s]: the gain of the tasks without their own

    def tuning_values(self, task):
        """(weight, gain) (size,) each of a task of this assembly, as task_params hold them."""
        K = self.default_gain if task.gain is None else task.gain
        return np.asarray(task.weight, dtype=float), np.broadcast_to(np.asarray(K, dtype=float), (task.size,))


def _task_terms(tasks, chain, q):
    """The task parameters (per task its target, its feed-forward, then its weight and gain:
    runtime inputs, so that one compiled Function serves every tuning of the same tasks) and
    each task's error and Jacobian (its own, else CasADi AD)."""
    n = q.shape[0]
    slices, tuning, off = [], [], 0
    for t in tasks:
        a = slice(off, off + t.n_parameters)
        off += t.n_parameters
        b = slice(off, off + t.size)
        off += t.size
        slices.append((a, b))
        tuning.append((slice(off, off + t.size), slice(off + t.size, off + 2 * t.size)))
        off += 2 * t.size
    p_task = ca.SX.sym("task_params", off)
    errors, jacs = [], []
    for i, (t, (a, b)) in enumerate(zip(tasks, slices)):
        e = t.error(chain, p_task[a])
        if not isinstance(e, (ca.SX, ca.MX, ca.DM)) or e.shape != (t.size, 1):
            raise ValueError(f"tasks[{i}] ({type(t).__name__}).error must return a CasADi ({t.size}, 1) column, "
                             f"got {getattr(e, 'shape', type(e).__name__)}")
        errors.append(ca.SX(e))
        J = t.jacobian(chain, p_task[a])
        if J is not None and (not isinstance(J, (ca.SX, ca.MX, ca.DM)) or J.shape != (t.size, n)):
            raise ValueError(f"tasks[{i}] ({type(t).__name__}).jacobian must return a CasADi ({t.size}, {n}) "
                             f"matrix or None, got {getattr(J, 'shape', type(J).__name__)}")
        jacs.append(ca.jacobian(errors[-1], q) if J is None else ca.SX(J))
    return slices, tuning, p_task, errors, jacs


def _limit_layout(limits, climits, chain, n, geometry: ca.SX):
    """The limit parameters: the LimitSet's numbers (LIMIT_DATA), the model's geometry, then
    each configuration-dependent limit's own; returns (layout: name or limit index → slice, the
    symbol column)."""
    m_eq, m_u = limits.S.shape[0], limits.C.shape[0]
    layout, off = {}, 0
    for name, size in (("rate_lo", n), ("rate_hi", n), ("pos_lo", n), ("pos_hi", n), ("b", m_eq), ("c_lo", m_u),
                       ("c_hi", m_u), ("C", m_u * n)):
        layout[name] = slice(off, off + size)
        off += size
    head = ca.SX.sym("limit_data", off)
    layout["geometry"] = slice(off, off + geometry.shape[0])
    off += geometry.shape[0]
    for j, lim in enumerate(climits):
        if not isinstance(lim, ConfigurationLimit):
            raise ValueError(f"constraints: {type(lim).__name__} is neither a Limit nor a ConfigurationLimit")
        lim.bind(chain)
        layout[j] = slice(off, off + lim.n_parameters)
        off += lim.n_parameters
    tail = ca.SX.sym("limit_params", off - layout["geometry"].stop)
    return layout, ca.vertcat(head, geometry, tail)


def assemble(model, tasks: list[Task], limits, climits: list[ConfigurationLimit], damping: float,
             default_gain: float) -> Assembly:
    """Build the stage Function for `model`, `tasks`, the LimitSet `limits` and the
    configuration-dependent limits `climits`; damping λ [1/m²]; default_gain [1/s] for tasks
    without their own."""
    n = model.n_actuators
    q = ca.SX.sym("q", n)
    dt = ca.SX.sym("dt")
    geometry = ca.SX.sym("geometry", len(model.geometry))
    chain = Chain(model, q, geometry)
    for i, t in enumerate(tasks):
        if not isinstance(t, Task):
            raise ValueError(f"tasks[{i}] must be a ccik.control.tasks.Task, got {type(t).__name__}")
        if hasattr(t, "bind"):
            t.bind(chain)
    slices, tuning, p_task, errors, jacs = _task_terms(tasks, chain, q)
    layout, p_lim = _limit_layout(limits, climits, chain, n, geometry)
    m_eq, m_u = limits.S.shape[0], limits.C.shape[0]
    lb, ub, t_sum, r_lo_u, r_hi_u, viol = _limit_data(limits, q, {k: p_lim[layout[k]] for k in LIMIT_DATA})
    # A model whose formula is singular at q reports it by NaN columns of its own Jacobian (the
    # AD of the other tasks' errors may still be finite there, and wrong): its sum, checked by the
    # driver, makes such a step "model_error" whatever the tasks.
    check = ca.sum1(ca.sum2(chain.tip_jacobian())) if getattr(model, "singular_model", False) else ca.SX(0)
    viol = ca.vertcat(viol, check)
    priorities = sorted({t.priority for t in tasks})
    stages = [[i for i, t in enumerate(tasks) if t.priority == pr] for pr in priorities]
    outs, names = [], []
    for k, members in enumerate(stages):
        H = damping * ca.SX.eye(n)
        g = ca.SX.zeros(n)
        for i in members:
            t, (a, b), (sw, sk) = tasks[i], slices[i], tuning[i]
            K = p_task[sk]
            v = K * errors[i] + p_task[b]
            if t.saturate:
                v = _saturated(errors[i], p_task[b], K, jacs[i], t.blocks or (t.size,), lb, ub, dt)
            v = dt * v
            WJ = ca.diag(p_task[sw]) @ jacs[i]
            H += jacs[i].T @ WJ
            g += WJ.T @ v
        outs += [H, g, ca.vertcat(*[jacs[i] for i in members])]
        names += [f"H{k}", f"g{k}", f"J{k}"]
    lchain, ichain = PointChain(model, q, geometry), ItemChain(model, q, geometry)
    blocks, gam, labels = _limit_rows(climits, layout, p_lim, lchain, ichain)
    c_lo_tail = -ca.DM(gam) if gam else None
    e_outs = [ca.vertcat(*errors), lb, ub, t_sum]
    names += ["e", "lb", "ub", "b_eq", "C", "c_lo", "c_hi", "h", "outside"]
    C_user = ca.reshape(p_lim[layout["C"]], n, m_u).T if m_u else ca.SX.zeros(0, n)  # row-major parameters
    if not any(b[0] == "items" for b in blocks):
        h = ca.vertcat(*[b[1] for b in blocks]) if blocks else ca.SX.zeros(0, 1)
        Cd = ca.vertcat(*[b[2] for b in blocks]) if blocks else ca.SX.zeros(0, n)
        C = ca.vertcat(C_user, Cd) if m_u else Cd
        c_lo = ca.vertcat(r_lo_u, c_lo_tail * h) if gam else r_lo_u
        c_hi = ca.vertcat(r_hi_u, ca.DM.inf(len(gam))) if gam else r_hi_u
        outs += e_outs + [C.T, c_lo, c_hi, h, viol]  # Cᵀ: the rows of C contiguous (row-major C)
        # merge the repeated subexpressions (each backbone point inlines the model's chain)
        outs = ca.cse([ca.densify(o) for o in outs])
        f = ca.Function("ccik_stages", [q, p_task, p_lim, dt], outs, ["q", "task_params", "limit_params", "dt"], names)
        margin = ca.Function("ccik_margins", [q, p_lim], [ca.densify(h)], ["q", "limit_params"], ["h"])
    else:
        f, margin = _mapped(q, p_task, p_lim, dt, outs + e_outs + [r_lo_u, r_hi_u, viol], names, blocks, ichain,
                            m_u, layout["C"], c_lo_tail, len(gam))
    off_e, task_slices = 0, []
    for t in tasks:
        task_slices.append(slice(off_e, off_e + t.size))
        off_e += t.size
    return Assembly(f, margin, [[tasks[i] for i in s] for s in stages], task_slices, slices, p_task.shape[0],
                    layout, p_lim.shape[0], labels, m_u, m_eq, tuning, default_gain)



SATURATION_MARGIN = 10.0  # sat(v): |dt·v_b| ≤ this × the block's largest displacement over the box


LIMIT_DATA = ("rate_lo", "rate_hi", "pos_lo", "pos_hi", "b", "c_lo", "c_hi", "C")  # the limit parameters' head


def limit_data_values(limits, model) -> np.ndarray:
    """The head of the limit parameters for a LimitSet and the model (layout of assemble: the
    static rate box, the position box, the sums' b, the user rows' bounds and C row-major, then
    the model's geometry)."""
    return np.concatenate([limits.rate_lo, limits.rate_hi, limits.pos_lo, limits.pos_hi, limits.b, limits.c_lo,
                           limits.c_hi, limits.C.ravel(), np.asarray(model.geometry, dtype=float).ravel()]).astype(float)


def _limit_data(limits, q, P):
    """(lo, hi, t, r_lo, r_hi, outside) at q (module docstring) from the limit parameters P
    (LIMIT_DATA: the numbers are runtime inputs, so that one compiled Function serves every
    robot and limit set of the same structure; S, the sums' 0/1 pattern, is structure);
    outside [m]: how far q lies beyond the position box, a sum or a user row (≤ 0 inside)."""
    n = q.shape[0]
    pos_lo, pos_hi = P["pos_lo"], P["pos_hi"]
    lb = ca.fmin(ca.fmax(pos_lo - q, P["rate_lo"]), P["rate_hi"])
    ub = ca.fmin(ca.fmax(pos_hi - q, P["rate_lo"]), P["rate_hi"])
    S, m_u = limits.S, limits.C.shape[0]
    viol = [ca.mmax(ca.vertcat(pos_lo - q, q - pos_hi))]
    if S.shape[0]:
        Sd = ca.DM(S)
        d = P["b"] - Sd @ q
        t = ca.fmin(ca.fmax(d, Sd @ lb), Sd @ ub)
        viol.append(ca.mmax(ca.fabs(d)))
    else:
        t = ca.SX.zeros(0, 1)
    if m_u:
        C = ca.reshape(P["C"], n, m_u).T  # row-major in the parameters
        Cq = C @ q
        lo, hi = P["c_lo"] - Cq, P["c_hi"] - Cq
        a, b = C * ca.repmat(lb.T, m_u, 1), C * ca.repmat(ub.T, m_u, 1)
        reach_lo, reach_hi = ca.sum2(ca.fmin(a, b)), ca.sum2(ca.fmax(a, b))
        r_lo, r_hi = ca.fmin(lo, reach_hi), ca.fmax(hi, reach_lo)
        viol.append(ca.mmax(ca.vertcat(lo, -hi)))
    else:
        r_lo = r_hi = ca.SX.zeros(0, 1)
    return lb, ub, t, r_lo, r_hi, ca.mmax(ca.vertcat(*viol))


def _saturated(e, f, K, J, blocks, lb, ub, dt):
    """sat(K∘e + f) per block (module docstring), computed with the block's entries divided by
    their largest magnitude σ (a target 1e300 m away neither overflows nor loses the direction)."""
    out, r0 = [], 0
    reach = ca.fmax(ca.fabs(lb), ca.fabs(ub))
    for size in blocks:
        rows = slice(r0, r0 + size)
        eb, fb, Kb = e[rows], f[rows], K[rows]
        sig = ca.mmax(ca.fabs(ca.vertcat(fb, eb)))
        inv = 1.0 / ca.fmax(sig, 1e-300)
        w = fb * inv + Kb * (eb * inv)
        nw = ca.norm_2(w)
        Jb = J[rows, :]
        D = SATURATION_MARGIN * ca.dot(ca.sqrt(ca.sum1(Jb * Jb)).T, reach)
        v = ca.if_else(dt * nw > D * inv, w * (D / ca.fmax(dt * nw, 1e-300)), w * sig)
        out.append(ca.if_else(sig > 1e-30, v, fb + Kb * eb))
        r0 += size
    return ca.vertcat(*out)


def _limit_rows(climits, layout, p_lim, lchain, ichain):
    """Each configuration-dependent limit's rows: ("sx", h, C) from `margins` (generic), or
    ("items", [(count, size, start, p_item, d, inflation, min_distance)]) from `item_kinds`; with
    the gains and labels."""
    blocks, gam, labels = [], [], []
    for j, lim in enumerate(climits):
        kinds = lim.item_kinds() if hasattr(lim, "item_kinds") else None
        if kinds is None:
            d, infl, lab = lim.margins(lchain, p_lim[layout[j]])
            if d.shape[0] != len(lab) or infl.shape[0] != len(lab):
                raise ValueError(f"constraints[{j}] ({type(lim).__name__}).margins: d, inflation and labels differ "
                                 "in length")
            blocks.append(("sx", lchain.substitute(d - infl - lim.min_distance), lchain.jacobian(d)))
            gam += [lim.gain] * len(lab)
            labels += list(lab)
            continue
        parts, start = [], layout[j].start
        for count, size, rows_of_one, prefix in kinds:
            if count:
                p_item = ca.SX.sym("p_item", size)
                d, infl, suffixes = rows_of_one(ichain, p_item)
                if d.shape[0] != len(suffixes) or infl.shape[0] != len(suffixes):
                    raise ValueError(f"constraints[{j}] ({type(lim).__name__}).item_kinds: d, inflation and labels "
                                     "differ in length")
                parts.append((count, size, start, p_item, d, infl, lim.min_distance))
                labels += [f"{prefix(i)} {x}" for i in range(count) for x in suffixes]
                gam += [lim.gain] * (count * len(suffixes))
            start += count * size
        if parts:  # a limit without items (no obstacles) has no rows
            blocks.append(("items", parts))
    return blocks, gam, labels


def _mapped(q, p_task, p_lim, dt, base_outs, names, blocks, ichain, m_u, C_slice, c_lo_tail, m_h):
    """The Assembly's Functions when some limit has items (ObstacleAvoidance): the tasks, the box
    and the generic limits as one SX Function, and each item kind's rows as one small SX Function
    of (points Y, ∂Y/∂q, section transforms, the item's parameters) called once per item, so that
    the generated C calls one row function per obstacle instead of inlining every row (a row block costs the
    same either way, but the inlined code outgrows the caches: ~1 MB for 10 spheres on octarm)."""
    n = q.shape[0]
    Y, y = ichain.symbols()
    Jy = ca.jacobian(y, q)
    JY = ca.SX.sym("JY", Jy.sparsity())
    T_sym, T_expr = ichain.transforms()
    chain_symbols = ca.vertcat(Y, ca.vec(T_sym))
    chain_values = ca.vertcat(ca.densify(y), ca.vec(T_expr))
    fns, shared = [], []
    for kind in (b for b in blocks if b[0] == "items"):
        for count, size, start, p_item, d, infl, dmin in kind[1]:
            if ca.depends_on(d, T_sym):
                raise ValueError("an item limit's distance d may read the section transforms only for its inflation")
            rows = [JY.T @ ca.gradient(d[r], Y) for r in range(d.shape[0])]  # the rows' transposes
            C_rows = ca.densify(ca.horzcat(*rows))
            if ca.depends_on(infl, p_item):
                h = d - infl - dmin
                F = ca.Function(f"ccik_rows{len(fns)}", [Y, JY, T_sym, p_item], [h, C_rows])
                F0 = ca.Function(f"ccik_rowh{len(fns)}", [Y, T_sym, p_item], [h])
                fns.append((F, F0, count, size, start, None))
            else:
                # An inflation that reads no item parameter (the sagitta bound: the chords' own)
                # is the same for every item: evaluated once per step, an input of the row function.
                I = ca.SX.sym("inflation", infl.shape[0])
                h = d - I - dmin
                F = ca.Function(f"ccik_rows{len(fns)}", [Y, JY, p_item, I], [h, C_rows])
                F0 = ca.Function(f"ccik_rowh{len(fns)}", [Y, p_item, I], [h])
                fns.append((F, F0, count, size, start, len(shared)))
                shared.append(ca.densify(ca.substitute(infl, chain_symbols, chain_values)))
            # called once per item (not Function.map: it would repeat the shared inputs per item)
    sx_h = [b[1] for b in blocks if b[0] == "sx"]
    sx_C = [b[2] for b in blocks if b[0] == "sx"]
    base = ca.Function("ccik_stages_base", [q, p_task, p_lim, dt],
                       ca.cse([ca.densify(o) for o in base_outs + sx_h + sx_C] + shared + [Jy, ca.densify(y), T_expr]))
    base_h = ca.Function("ccik_margins_base", [q, p_lim],
                         ca.cse([ca.densify(o) for o in sx_h] + shared + [ca.densify(y), T_expr]))
    qm, ptm, plm, dtm = (ca.MX.sym(name, x.shape[0]) for name, x in (("q", q), ("task_params", p_task),
                                                                    ("limit_params", p_lim), ("dt", dt)))
    nb = len(base_outs)

    def rows(h_sx, C_sx, inflations, yv, Jv, Tv, with_C):
        hs, Cs, it_sx, it_fn = [], [], iter(range(len(h_sx))), iter(fns)
        for b in blocks:
            if b[0] == "sx":
                k = next(it_sx)
                hs.append(h_sx[k])
                if with_C:
                    Cs.append(C_sx[k].T)
                continue
            for _ in b[1]:
                F, F0, count, size, start, k_shared = next(it_fn)
                for i in range(count):
                    P = plm[start + i * size:start + (i + 1) * size]
                    last = (Tv, P) if k_shared is None else (P, inflations[k_shared])
                    if with_C:
                        hk, CkT = F(yv, Jv, *last)  # n × rows: Cᵀ of this item's rows
                        Cs.append(CkT)
                    else:
                        hk = F0(yv, *last)
                    hs.append(hk)
        return ca.vertcat(*hs), (ca.horzcat(*Cs) if with_C else None)

    bo = base(qm, ptm, plm, dtm)
    ns_h, n_sh = len(sx_h), len(shared)
    h, Cd = rows(bo[nb:nb + ns_h], bo[nb + ns_h:nb + 2 * ns_h], bo[nb + 2 * ns_h:nb + 2 * ns_h + n_sh],
                 bo[-2], bo[-3], bo[-1], True)
    CT = ca.horzcat(ca.reshape(plm[C_slice], n, m_u), Cd) if m_u else Cd  # Cᵀ (n × m_c): row-major C
    c_lo = ca.vertcat(bo[nb - 3], c_lo_tail * h)
    c_hi = ca.vertcat(bo[nb - 2], ca.DM.inf(m_h))
    outs = [ca.densify(o) for o in list(bo[:nb - 3]) + [CT, c_lo, c_hi, h, bo[nb - 1]]]
    f = ca.Function("ccik_stages", [qm, ptm, plm, dtm], outs, ["q", "task_params", "limit_params", "dt"], names)
    bm = base_h(qm, plm)
    h0, _ = rows(bm[:ns_h], None, bm[ns_h:ns_h + n_sh], bm[-2], None, bm[-1], False)
    margin = ca.Function("ccik_margins", [qm, plm], [ca.densify(h0)], ["q", "limit_params"], ["h"])
    return f, margin


class Evaluator:
    """Evaluates a CasADi Function on fixed numpy buffers (CasADi's FunctionBuffer: no DM
    conversion). compiled=True: the Function is first generated as C and compiled once
    (ccik.compiled.compiled_function, cached by the source's hash), or taken from `library`
    (a shared library that holds its C), else CasADi's VM.
    `inputs` are (n_i,) arrays to fill; `outputs` dense arrays, column-major as CasADi's."""

    def __init__(self, f: ca.Function, compiled: bool = True, library=None):
        self.backend = "casadi-vm"
        if compiled and library is not None:  # a library that already holds f's C (the stage driver's)
            f = ca.external(f.name(), str(library))
            self.backend = "compiled"
        elif compiled:
            built = compiled_function(f, ("-O1",))
            if built is not None:
                f, self.backend = built, "compiled"
        self.f = f
        self.inputs = [np.zeros(f.numel_in(i)) for i in range(f.n_in())]
        self.outputs = [np.zeros(f.numel_out(i)) for i in range(f.n_out())]
        self._buf, self._ev = f.buffer()
        for i, a in enumerate(self.inputs):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self.outputs):
            self._buf.set_res(i, memoryview(a))
        self._shapes = [f.size_out(i) for i in range(f.n_out())]

    def __call__(self) -> None:
        self._ev()

    def output(self, i: int) -> np.ndarray:
        """Output i with its shape (a view; matrices column-major as CasADi's)."""
        r, c = self._shapes[i]
        return self.outputs[i].reshape((r, c), order="F") if c > 1 else self.outputs[i]
