"""The controller's two-stage QP (ccik.control.formulation) against independent references:
the posture never biases the task (20 seeded random circles far from rest), every backend's
step is within 1e-9 m of the exact optimum (certified by an independent KKT bound) on tdcr2, a
4-section tendon arm and 20 random robots with sum rows, and the failure paths of the issue."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

import ccik
from ccik.control import Reference, ResolvedRateController, Trajectory, track
from ccik.compiled import compiler
from ccik.control.tracking import check_reach
from conftest import run_in_threads

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler: no compiled controller step")
DT = 0.01
DEBUG = False


# --- robots -----------------------------------------------------------------------------------
def tendon_arm(n_sections=4, seed=None):
    """A tendon arm built in code: inextensible sections (sum rows), length-controlled."""
    rng = np.random.default_rng(seed)
    secs = []
    for i in range(n_sections):
        L0 = 0.04 if seed is None else rng.uniform(0.02, 0.1)
        d = 0.005 if seed is None else rng.uniform(0.002, 0.2 * L0)
        ext = False if seed is None else bool(rng.random() < 0.3)
        span = 0.125 * L0 if seed is None else rng.uniform(0.05, 0.2) * L0
        secs.append(ccik.Section(rest_length=L0, radius=d, offset=(i * np.pi / 3) if seed is None else rng.uniform(0, 2 * np.pi),
                                 extensible=ext, length_limits=(L0 - span, L0 + span),
                                 length_rate_limit=0.25 * L0 if seed is None else rng.uniform(0.05, 0.5) * L0))
    if seed is not None and all(s.extensible for s in secs):
        secs[0] = ccik.Section(rest_length=secs[0].rest_length, radius=secs[0].radius, extensible=False,
                               length_limits=secs[0].length_limits, length_rate_limit=secs[0].length_rate_limit)
    return ccik.Robot(sections=tuple(secs), name=f"tendon{n_sections}" + ("" if seed is None else f"_r{seed}"))


def feasible_state(robot, rng, spread=0.8):
    """Random q inside the limits with every inextensible sum exact."""
    b = robot.feasible_length_bounds
    mid, half = b.mean(axis=1), 0.5 * (b[:, 1] - b[:, 0])
    q = mid + spread * half * rng.uniform(-1, 1, robot.n_actuators)
    for i, s in enumerate(robot.sections):
        if not s.extensible:
            g = slice(3 * i, 3 * i + 3)
            q[g] = s.rest_length + 0.5 * (q[g] - q[g].mean())  # sum = 3 L0 and still inside
    return q


# --- an independent exact solution -------------------------------------------------------------
def exact_on_active_set(H, g, lo, hi, A, b, x):
    """The exact optimum x* of min ½xᵀHx + gᵀx, lo ≤ x ≤ hi, A x = b, computed in 40-digit
    arithmetic (mpmath) on the active set that x exhibits: the bounds x sits on are fixed, the
    KKT system of the rest is solved exactly, and x* is accepted only if it is feasible and
    every multiplier of a fixed bound has the right sign (then it IS the optimum of the convex
    QP, whoever guessed the active set). A bound counts as one x sits on within 1e-9 of the box
    width (where iterative solvers stop). Returns x* (float), or None if that test fails."""
    import mpmath as mp

    mp.mp.dps = 40
    n = x.size
    near = 1e-9 * np.where(np.isfinite(hi - lo), hi - lo, 1.0)  # an iterative solver stops that close
    at_lo = x <= lo + near
    at_hi = (x >= hi - near) & ~at_lo
    fixed = at_lo | at_hi
    F = np.flatnonzero(~fixed)
    xc = np.where(at_lo, lo, np.where(at_hi, hi, 0.0))
    A = np.zeros((0, n)) if A is None else A
    b = np.zeros(0) if b is None else b
    # drop equality rows dependent on the others (e.g. a zero task row), by rank on the free part
    rows = []
    for i in range(A.shape[0]):
        cand = rows + [i]
        if np.linalg.matrix_rank(A[cand][:, F], tol=1e-10 * max(1.0, np.abs(A).max())) == len(cand):
            rows.append(i)
    Ar, br = A[rows], b[rows]
    nf, m = F.size, len(rows)
    K = mp.zeros(nf + m, nf + m)
    rhs = mp.zeros(nf + m, 1)
    for i, fi in enumerate(F):
        for j, fj in enumerate(F):
            K[i, j] = mp.mpf(H[fi, fj])
        for k in range(m):
            K[i, nf + k] = K[nf + k, i] = mp.mpf(Ar[k, fi])
        rhs[i] = -mp.mpf(g[fi]) - mp.fsum(mp.mpf(H[fi, c]) * mp.mpf(xc[c]) for c in np.flatnonzero(fixed))
    for k in range(m):
        rhs[nf + k] = mp.mpf(br[k]) - mp.fsum(mp.mpf(Ar[k, c]) * mp.mpf(xc[c]) for c in np.flatnonzero(fixed))
    sol = mp.lu_solve(K, rhs) if nf + m else mp.zeros(0, 1)
    xs = [mp.mpf(v) for v in xc]
    for i, fi in enumerate(F):
        xs[fi] = sol[i]
    out = np.array([float(v) for v in xs])
    if np.any(out < lo - 1e-15 * (1 + np.abs(lo))) or np.any(out > hi + 1e-15 * (1 + np.abs(hi))):
        return None
    # Multipliers: any ν (every row) with (Hx + g)_F + A_Fᵀν = 0 and the right signs on the fixed
    # bounds proves optimality; a small LP (the rows may be dependent on the free part).
    from scipy.optimize import linprog

    r = np.array([float(mp.fsum(mp.mpf(H[i, j]) * xs[j] for j in range(n)) + mp.mpf(g[i])) for i in range(n)])
    sc = np.abs(r).max() + 1e-300
    r = r / sc
    if A.shape[0] == 0:
        ok = np.all(np.abs(r[~fixed]) <= 1e-9) and np.all(r[at_lo] >= -1e-9) and np.all(r[at_hi] <= 1e-9)
        return out if ok else None
    An = A / np.maximum(np.abs(A).max(axis=1, keepdims=True), 1e-300)
    A_ub = np.vstack([-An[:, at_lo].T, An[:, at_hi].T])
    b_ub = np.concatenate([r[at_lo] + 1e-9, -r[at_hi] + 1e-9])
    res = linprog(np.zeros(A.shape[0]), A_ub=A_ub if A_ub.size else None, b_ub=b_ub if A_ub.size else None,
                  A_eq=An[:, F].T if F.size else None, b_eq=-r[F] if F.size else None,
                  bounds=[(None, None)] * A.shape[0], method="highs")
    return out if res.status == 0 else None


def independent_rows(A, scale, tol):
    """Indices of the rows of A (in order) whose component orthogonal to the rows kept before
    them has norm > tol, each row taken as A_r∘scale / ‖A_r∘scale‖ (the scaled problem's rows)."""
    basis, keep = [], []
    for i, row in enumerate(A):
        r = row * scale
        r = r / np.linalg.norm(r)
        for b in basis:
            r = r - (r @ b) * b
        if np.linalg.norm(r) > tol:
            basis.append(r / np.linalg.norm(r))
            keep.append(i)
    return keep


def stage_errors(ctrl_task, ctrl_full, q, ref, only_solved=False):
    """|dq1 − dq1*| and |dq − dq2*| [m] for the task-only controller (rest_weight 0: stage 1)
    and the full controller (stage 2, against the task motion of the exact dq1*), with the exact
    solutions of exact_on_active_set; and |J_t (dq − dq1)| (the posture's effect on the tip).
    only_solved: None unless both steps are "solved" (the others make no claim to be exact)."""
    s1, s2 = ctrl_task.step(q, ref), ctrl_full.step(q, ref)
    if only_solved and not (s1.status == s2.status == "solved"):
        return None
    qp = ctrl_task.qp(q, ref)  # stage-1 data at q, in metres (build_qp)
    A = qp.S if qp.S.shape[0] else None
    x1 = exact_on_active_set(qp.H, qp.g, qp.lo, qp.hi, A, qp.t, s1.dq)
    assert x1 is not None, "stage 1: the active set of the step is not optimal"
    w = ctrl_full.tuning
    A2 = np.vstack([qp.S, qp.Jt])
    t2 = np.concatenate([qp.t, qp.Jt @ x1])
    # The posture stage holds the task rows that are independent of the sums (and of each other)
    # by more than 1e-6 in scaled, normalised form (formulation: nearly implied rows are dropped;
    # the tip motion they carry is < 1e-6 of the step). Which rows: found here independently.
    keep = independent_rows(A2, ctrl_full.scale, 1e-6)
    A2, t2 = A2[keep], t2[keep]
    H2 = np.eye(q.size) * (w.rest_weight + w.damping)
    g2 = w.rest_weight * w.posture_gain * ctrl_full.dt * (q - w.q_rest)  # formulation: μ·K_r·dt·(q − q_rest)
    x2 = exact_on_active_set(H2, g2, qp.lo, qp.hi, A2, t2, s2.dq)
    assert x2 is not None, "stage 2: the active set of the step is not optimal"
    return s1, s2, np.abs(s1.dq - x1).max(), np.abs(s2.dq - x2).max(), np.abs(qp.Jt @ (s2.dq - s1.dq)).max()


ROBOTS = ["tdcr2", "tendon4"] + [f"random{k}" for k in range(20)]


def _robot(name):
    if name == "tdcr2":
        return ccik.load_robot("tdcr2")
    if name == "tendon4":
        return tendon_arm(4)
    return tendon_arm(int(np.random.default_rng(int(name[6:])).integers(1, 4)), seed=int(name[6:]))


@pytest.mark.parametrize("solver", [pytest.param("ccik", marks=needs_cc), "daqp", "osqp"])
@pytest.mark.slow
def test_steps_are_exact_on_robots_with_sum_rows(solver):
    """tdcr2, a 4-section tendon arm and 20 random robots with sum rows: every well-posed step
    (state inside the limits, sums exact) is `solved` (OSQP, an iterative solver: at least 98 %),
    and both stages of every solved step are within 1e-9 m of the exact optimum
    (exact_on_active_set, 40 digits); the posture stage keeps the task motion."""
    worst1 = worst2 = worst_m = 0.0
    steps = unsolved = 0
    for name in ROBOTS:
        robot = _robot(name)
        model = ccik.make_model(robot, "allen")
        task = ResolvedRateController(model, DT, solver=solver, rest_weight=0.0)
        full = ResolvedRateController(model, DT, solver=solver)
        rng = np.random.default_rng(zlib.crc32(name.encode()))
        for k in range(12 if name.startswith("random") else 40):
            q = feasible_state(robot, rng)
            T = model.fk(q)
            reach = 3 * float(np.min(task.limits.rate_hi))
            p = T[:3, 3] + rng.normal(scale=[0.2 * reach, reach, 20 * reach][k % 3], size=3)  # incl. out of reach
            ref = Reference(p, velocity=rng.normal(scale=0.01, size=3))
            out = stage_errors(task, full, q, ref, only_solved=solver == "osqp")
            steps += 1
            if out is None:
                unsolved += 1
                continue
            s1, s2, b1, b2, mism = out
            assert s1.status == "solved" and s2.status == "solved", (name, k, s1.status, s2.status)
            worst1, worst2, worst_m = max(worst1, b1), max(worst2, b2), max(worst_m, mism)
    assert unsolved <= 0.02 * steps, (unsolved, steps)
    assert worst1 <= 1e-9, worst1
    assert worst2 <= 1e-9, worst2
    assert worst_m <= 1e-12, worst_m  # [m]: the posture does not move the tip
    assert steps >= 320


@needs_cc
def test_default_and_daqp_agree_on_random_robots():
    """The compiled default and the Python daqp path (same scaled problem, other solver)."""
    for name in ROBOTS[:8]:
        robot = _robot(name)
        model = ccik.make_model(robot, "allen")
        a, b = ResolvedRateController(model, DT), ResolvedRateController(model, DT, solver="daqp")
        rng = np.random.default_rng(3)
        for k in range(10):
            q = feasible_state(robot, rng)
            p = model.fk(q)[:3, 3] + rng.normal(scale=0.003, size=3)
            x, y = a.step(q, p), b.step(q, p)
            assert x.status == y.status == "solved"
            assert np.abs(x.dq - y.dq).max() <= 1e-9


@pytest.mark.slow
def test_daqp_solves_every_step_of_the_octarm_circle(octarm):
    """Along the bundled circle (states of an exact run), daqp's step is `solved` on every step
    and equals the compiled default to 1e-9 m. On one step daqp stops ~2e-10 m off the stage-1
    optimum (cond(H) ~1e9 with the damping); its active set, solved exactly (qp.polish), is the
    optimum, which the KKT check then certifies."""
    model = ccik.make_model(octarm, "allen")
    traj = ccik.load_trajectory("circle")
    rec = track(model, traj, ResolvedRateController(model, traj.dt), settle=True)
    exact = ResolvedRateController(model, traj.dt, solver="daqp")
    default = ResolvedRateController(model, traj.dt)
    for q, t in zip(rec.q[:-1], rec.t):
        ref = traj.reference(t)
        a, b = default.step(q, ref), exact.step(q, ref)
        assert a.status == b.status == "solved", (t, a.status, b.status)
        assert np.abs(a.dq - b.dq).max() <= 1e-9, t


def test_polish_finds_the_exact_optimum_from_a_nearby_point():
    """Random strictly convex QPs with box, equality and inequality rows: from the solver's
    optimum perturbed by 1e-8 (an inexact answer), polish returns a point that the independent
    40-digit solve (exact_on_active_set) confirms to 1e-12."""
    from scipy.optimize import minimize

    from ccik.control.qp import KKT_TOL, kkt_residual, polish

    rng = np.random.default_rng(4)
    checked = 0
    for _ in range(40):
        n = 6
        L = rng.normal(size=(n, n))
        P = L @ L.T + 1e-3 * np.eye(n)
        P /= np.max(np.diag(P))
        c = rng.normal(size=n)
        lb, ub = -np.ones(n), np.ones(n)
        A = rng.normal(size=(1, n))
        A /= np.linalg.norm(A)
        b = np.array([0.1])
        res = minimize(lambda x: 0.5 * x @ P @ x + c @ x, np.zeros(n), jac=lambda x: P @ x + c,
                       bounds=list(zip(lb, ub)), constraints=[{"type": "eq", "fun": lambda x: A @ x - b, "jac": lambda x: A}],
                       method="SLSQP", options={"ftol": 1e-15, "maxiter": 500})
        if not res.success:
            continue
        near = np.clip(res.x + 1e-8 * rng.normal(size=n), lb, ub)
        x = polish(P, c, lb, ub, A, b, None, None, None, near)
        assert x is not None
        assert kkt_residual(P, c, lb, ub, A, b, None, None, None, x) <= KKT_TOL
        ref = exact_on_active_set(P, c, lb, ub, A, b, x)
        assert ref is not None and np.abs(x - ref).max() <= 1e-12
        checked += 1
    assert checked >= 30


# --- no task bias from the posture: 20 seeded circles far from rest -------------------------------
def random_circles(model, n, seed):
    """n reachable circles: radius 2–5 cm, speed 2–5 cm/s, random tilt, centre at the tip of a
    random state spread over the workspace (most far from rest); reachability checked by IK."""
    robot = model.robot
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = feasible_state(robot, rng, spread=0.85)
        centre = model.fk(q)[:3, 3]
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        start = np.cross(axis, rng.normal(size=3))
        start /= np.linalg.norm(start)
        tr = Trajectory(f"c{len(out)}", "circle", 2.5, dict(center=centre.tolist(), radius=float(rng.uniform(0.02, 0.05)),
                                                             axis=axis.tolist(), start_direction=start.tolist(),
                                                             speed=float(rng.uniform(0.02, 0.05))), ramp=0.5, dt=DT)
        if not check_reach(model, tr, points=8, tol=1e-5):
            out.append((tr, float(np.abs(q - robot.rest_lengths).max())))
    return out


@pytest.mark.slow
@needs_cc
def test_posture_does_not_bias_tracking_on_random_circles():
    """Default settings, model = plant, dt = 10 ms: RMS tip error ≤ 10 µm after a 1 s transient on
    each of 20 seeded random reachable circles (many far from rest), zero limit violations, every
    step solved; the old single weighted QP shows the bias on the same circles."""
    model = ccik.make_model(ccik.load_robot("octarm"), "allen")
    circles = random_circles(model, 20, seed=11)
    assert sum(d > 0.05 for _, d in circles) >= 10  # far from rest: > 5 cm of actuator stroke
    worst_weighted = 0.0
    for i, (tr, _) in enumerate(circles):
        res = track(model, tr, ResolvedRateController(model, DT), check_reachable=False)
        s = res.summary(1.0)
        assert s["rms_error_m"] <= 10e-6, (i, s["rms_error_m"])
        assert s["violation_count"] == 0 and res.ok
        assert set(res.statuses) <= {"solved"}, s["statuses"]
        if i < 4:
            old = track(model, tr, ResolvedRateController(model, DT, secondary="weighted"), check_reachable=False)
            worst_weighted = max(worst_weighted, old.summary(1.0)["rms_error_m"])
    assert worst_weighted > 5 * 10e-6  # the bias the lexicographic stage removes


# --- failure paths ------------------------------------------------------------------------------
@pytest.mark.parametrize("solver", [pytest.param("ccik", marks=needs_cc), "daqp", "osqp"])
def test_huge_finite_inputs_give_a_status_not_an_exception(tdcr2, solver):
    model = ccik.make_model(tdcr2, "allen")
    c = ResolvedRateController(model, DT, solver=solver)
    q = tdcr2.rest_lengths.copy()
    for p in ([1.4e154, 0, 0], [1e300, -1e300, 1e300], [0, 0, 1e-300]):
        st = c.step(q, p)
        assert st.status in ("solved", "inaccurate", "max_iter", "error", "infeasible")
        assert np.all(np.isfinite(st.q_next))
        S, b = tdcr2.sum_constraints()
        assert np.abs(S @ st.q_next - b).max() <= 1e-12
    st = c.step(q * 1e150, [0, 0, 0.08])  # lengths far outside any range: the model fails
    assert st.status in ("model_error", "recovering", "error") and np.all(np.isfinite(st.q_next))


def test_huge_rate_limit_does_not_raise(tdcr2):
    import dataclasses

    secs = [dataclasses.replace(s, length_rate_limit=1e10) for s in tdcr2.sections]
    robot = dataclasses.replace(tdcr2, sections=secs)
    model = ccik.make_model(robot, "allen")
    for solver in ("osqp", "daqp") + (("ccik",) if compiler() else ()):
        c = ResolvedRateController(model, DT, solver=solver)
        st = c.step(robot.rest_lengths, model.fk(robot.rest_lengths)[:3, 3] + [0.001, 0, 0])
        assert st.status in ("solved", "inaccurate", "max_iter")


@pytest.mark.parametrize("solver", [pytest.param("ccik", marks=needs_cc), "daqp", "osqp"])
def test_start_off_a_user_row_moves_back_at_the_rate_limits(octarm, solver):
    """A state 3.5 rate steps off a user row (a mixed-sign row on three muscles) recovers: every
    step `recovering` moves the row's value by its full reach over the rate box, towards the
    row, until it is met; then steps are `solved` and keep it."""
    from ccik.control.limits import LinearConstraint

    model = ccik.make_model(octarm, "allen")
    q0 = octarm.rest_lengths * 1.05
    C = np.zeros((1, 9))
    C[0, [0, 4, 8]] = [1.0, -0.5, 2.0]
    probe = ResolvedRateController(model, DT, solver=solver)
    reach = float(np.abs(C[0]) @ probe.limits.rate_hi)  # the most C δq can change in one step
    row = LinearConstraint(C, [float(C[0] @ q0) + 3.5 * reach], [np.inf])
    c = ResolvedRateController(model, DT, solver=solver, constraints=[row])
    x, ref = q0.copy(), model.fk(q0)[:3, 3]
    gaps = []
    for _ in range(8):
        st = c.step(x, ref)
        gaps.append(float(row.lower[0] - C[0] @ x))
        assert st.status in ("recovering", "solved"), st.status
        assert (st.status == "recovering") == (gaps[-1] > 1e-9)
        x = st.q_next
    assert gaps[0] == pytest.approx(3.5 * reach, rel=1e-12)
    assert np.diff(gaps)[:3] == pytest.approx([-reach] * 3, rel=1e-9)  # the full reach per step
    assert gaps[4] <= 1e-9 and float(C[0] @ x) >= row.lower[0] - 1e-9


@pytest.mark.parametrize("solver, where", [pytest.param("ccik", 0, marks=needs_cc), ("daqp", 0), ("osqp", 0),
                                           pytest.param("ccik", 1, marks=needs_cc), ("daqp", 1), ("osqp", 1)])
def test_start_off_a_sum_moves_back_within_the_rate_limits(tdcr2, solver, where):
    """Every step off a sum is `recovering` (on every backend: the Python ones once called a
    step `inaccurate` or `infeasible` here), at the full rate, then `solved` on the sum."""
    model = ccik.make_model(tdcr2, "allen")
    c = ResolvedRateController(model, DT, solver=solver)
    S, b = tdcr2.sum_constraints()
    q = tdcr2.rest_lengths.copy()
    if where:  # both sections off, in opposite senses
        q[0] += 0.003
        q[4] -= 0.003
    else:
        q[:3] += 0.001  # section 1's sum 3 mm too long (rate: 0.1 mm per step per actuator)
    p = model.fk(tdcr2.rest_lengths)[:3, 3]
    rate = tdcr2.length_rate_limits * DT
    gaps = []
    for k in range(15):
        st = c.step(q, p)
        gap = np.abs(S @ st.q_next - b).max()
        assert np.all(np.abs(st.dq) <= rate + 1e-15)
        if np.abs(S @ q - b).max() > 1e-9:
            assert st.status == "recovering"
        gaps.append(gap)
        q = st.q_next
    assert gaps[0] == pytest.approx(0.003 - 3 * rate[0], abs=1e-12)  # back at the full rate
    assert gaps[-1] <= 1e-12 and st.status == "solved"


@needs_cc
def test_one_controller_shared_by_threads(octarm):
    """Four threads on one controller: no crash, every step within the limits, and each step's
    result equals a single-threaded step from the same state (the lock serialises them)."""
    model = ccik.make_model(octarm, "allen")
    c = ResolvedRateController(model, DT)
    ref_ctrl = ResolvedRateController(model, DT)
    rng = np.random.default_rng(5)
    work = [(feasible_state(octarm, rng), None) for _ in range(200)]
    work = [(q, model.fk(q)[:3, 3] + rng.normal(scale=0.003, size=3)) for q, _ in work]
    out = run_in_threads(lambda i: c.step(*work[i]), len(work))
    b = octarm.feasible_length_bounds
    for (q, p), st in zip(work, out):
        assert np.all(st.q_next >= b[:, 0] - 1e-12) and np.all(st.q_next <= b[:, 1] + 1e-12)
        assert np.abs(st.dq - ref_ctrl.step(q, p).dq).max() <= 1e-12


def test_orientation_error_is_none_for_position_references(octarm):
    model = ccik.make_model(octarm, "allen")
    for solver in ("daqp",) + (("ccik",) if compiler() else ()):
        c = ResolvedRateController(model, DT, solver=solver)
        q = octarm.rest_lengths
        assert c.step(q, [0, 0, 0.8]).orientation_error is None
        T = model.fk(q)
        assert c.step(q, T).orientation_error == pytest.approx(0.0, abs=1e-12)


def test_no_compiler_falls_back_to_osqp_with_one_warning(octarm, monkeypatch):
    import warnings

    from ccik.control import controller as ctl

    monkeypatch.setattr("ccik.control.controller.compiler", lambda: None)
    monkeypatch.setattr("ccik.control.stages.compiler", lambda: None)
    monkeypatch.setattr(ctl, "_warned_no_compiler", [])
    model = ccik.make_model(octarm, "allen")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        a = ResolvedRateController(model, DT)
        b = ResolvedRateController(model, DT)
    assert a.solver == b.solver == "osqp"
    assert sum("no C compiler" in str(x.message) for x in w) == 1
    assert a.step(octarm.rest_lengths, model.fk(octarm.rest_lengths)[:3, 3]).ok


@pytest.mark.slow
@pytest.mark.parametrize("solver", [pytest.param("ccik", marks=needs_cc), "daqp"])
def test_tdcr2_reference_outside_the_workspace_is_solved(tdcr2, solver):
    """A reference the 80 mm arm cannot reach, held for 300 steps: every step `solved` (the QP is
    well posed: the task is a least-squares cost), the tip ends at the closest reachable point
    it converges to, every sum exact, and each step equals the exact two-stage optimum."""
    model = ccik.make_model(tdcr2, "allen")
    c = ResolvedRateController(model, DT, solver=solver)
    task = ResolvedRateController(model, DT, solver=solver, rest_weight=0.0)
    S, b = tdcr2.sum_constraints()
    q = tdcr2.rest_lengths.copy()
    ref = Reference([0.1, 0.0, 0.05])
    for k in range(300):
        st = c.step(q, ref)
        assert st.status == "solved", (k, st.status)
        assert np.abs(S @ st.q_next - b).max() <= 1e-12
        if k % 50 == 0:
            _, _, e1, e2, mism = stage_errors(task, c, q, ref)
            assert e1 <= 1e-9 and e2 <= 1e-9 and mism <= 1e-12
        q = st.q_next
    assert np.linalg.norm(model.fk(q)[:3, 3] - ref.position) > 0.03  # out of reach indeed


# Two tdcr2 cases a stranger found (states from a random sweep): a step after another, which a
# warm start from the previous active set took 4.6e-5 m off the optimum while "solved"; and a
# posture stage whose task rows are nearly dependent on the sums (σ_min 2e-9), 1.1e-6 m off.
_Q116 = [0.03871650747728263, 0.04264963851525328, 0.0386338540074641, 0.0395462017151819, 0.039573656993478035,
         0.040880141291340065]
_R116 = [0.01055440308072457, -0.022868494198957093, 0.07478296996033901]
_Q117 = [0.03701112743916548, 0.04471013629243192, 0.038278736268402586, 0.039432740520322945, 0.039014987560446315,
         0.04155227191923074]
_R117 = [0.027443589625469143, -0.04145972742438269, 0.06521817208544856]
_Q193 = [0.03905568641067225, 0.042669520476780624, 0.03827479311254713, 0.03942701847862249, 0.039686371390582134,
         0.040886610130795385]
_R193 = [0.01083749104853133, -0.02528671111851154, 0.07493866101139735]


@needs_cc
def test_tdcr2_steps_after_steps_and_near_dependent_posture_rows_are_exact(tdcr2):
    model = ccik.make_model(tdcr2, "allen")
    task = ResolvedRateController(model, DT, rest_weight=0.0)
    full = ResolvedRateController(model, DT)
    for ctrl in (task, full):
        ctrl.step(np.array(_Q116), np.array(_R116))  # the previous step (its active set)
    _, _, b1, b2, _ = stage_errors(task, full, np.array(_Q117), np.array(_R117))
    assert b1 <= 1e-9 and b2 <= 1e-9, (b1, b2)
    _, _, b1, b2, mism = stage_errors(task, full, np.array(_Q193), np.array(_R193))
    assert b1 <= 1e-9 and b2 <= 1e-9 and mism <= 1e-12, (b1, b2, mism)
