"""Generated C controller step and IK against the Python controller (exact QP backend) and
ccik.solve_ik; limits, fallbacks, independence of instances, sanitizers. Skipped without a C compiler."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

import ccik
from ccik import codegen
from ccik.codegen.build import SANITIZE, build, objects
from ccik.codegen.conventions import TEMPLATES
from ccik.compiled import compiler
from ccik.control import Reference, ResolvedRateController
from ccik.control.limits import project
from ccik.control.reference import so3_exp
from conftest import random_lengths, run_in_threads

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler (cc/gcc) on PATH: codegen needs one")
DT = 0.01


@pytest.fixture(scope="module", params=["octarm", "tdcr2"])
def setup(request, tmp_path_factory):
    robot = ccik.load_robot(request.param)
    model = ccik.make_model(robot, "allen")
    folder = tmp_path_factory.mktemp(f"{robot.name}_ctrl")
    codegen.generate(model, folder, what="fk,jacobian,ik,controller")
    return robot, model, folder, codegen.load(folder)


def feasible_lengths(robot, n, rng):
    """Random lengths within the limits that also satisfy each inextensible section's sum."""
    Q = random_lengths(robot, n, rng)
    L0 = robot.rest_lengths
    for i, s in enumerate(robot.sections):
        if not s.extensible:  # half-size deviations with zero mean stay inside symmetric limits
            d = 0.5 * (Q[:, 3 * i:3 * i + 3] - L0[3 * i])
            Q[:, 3 * i:3 * i + 3] = L0[3 * i] + d - d.mean(axis=1, keepdims=True)
    assert np.all((Q >= robot.feasible_length_bounds[:, 0]) & (Q <= robot.feasible_length_bounds[:, 1]))
    return Q


def states(robot, n, seed, outside=0.2):
    """Random lengths: mostly in the limits (sums satisfied), a fraction anywhere near them."""
    rng = np.random.default_rng(seed)
    Q = feasible_lengths(robot, n, rng)
    b = robot.feasible_length_bounds
    k = int(outside * n)
    span = b[:, 1] - b[:, 0]
    Q[:k] = b[:, 0] - 0.05 * span + rng.random((k, robot.n_actuators)) * 1.1 * span
    return Q, rng


def references(model, Q, rng, scale):
    """Position references near the current tip; every other one a pose reference."""
    out = []
    for i, q in enumerate(Q):
        T = model.fk(q, allow_outside_limits=True)  # some states are off the sums on purpose
        p = T[:3, 3] + scale * rng.standard_normal(3)
        R = so3_exp(0.2 * rng.standard_normal(3)) @ T[:3, :3] if i % 2 else None
        out.append((p, R))
    return out


_EXACT: dict = {}


def exact_step(py, q, ref):
    """Reference for the C step: the same two-stage QP (ccik.control.formulation) solved from
    Python by daqp (an independent QP solver), each answer KKT-checked by the backend
    (qp.kkt_residual), then the controller's own projection. None where daqp's answer fails
    its check."""
    ex = _EXACT.get(id(py.model))
    if ex is None:
        ex = _EXACT[id(py.model)] = ResolvedRateController(py.model, py.dt, solver="daqp")
    st = ex.step(q, ref)
    return st.q_next if st.ok else None


def kkt_distance_bound(qp, x):
    """Upper bound on |x − x*| for the strictly convex QP from x's KKT residual, independent of
    any QP solver. x must be feasible. With g_i = (H x + g)_i + ν_j (j the sum row of i), the
    residual is g_i on free coordinates, min(g_i, 0) at a lower bound, max(g_i, 0) at an upper
    one and 0 if lo_i = hi_i; ν is chosen exactly to minimise it (1-D convex piecewise quadratic
    per row). Then |x − x*| ≤ ρ / λ_min(H)."""
    lo, hi, S, t = qp.lo, qp.hi, qp.S, qp.t
    assert np.all(x >= lo) and np.all(x <= hi)
    if S.shape[0]:
        assert np.abs(S @ x - t).max() <= 1e-15
    r = qp.H @ x + qp.g
    at = 1e-15 * (1 + np.abs(lo) + np.abs(hi))  # at a bound up to rounding
    kind = np.where(lo == hi, 3, np.where(x <= lo + at, 1, np.where(x >= hi - at, 2, 0)))

    def resid(vals, kinds):
        return np.select([kinds == 0, kinds == 1, kinds == 2], [vals, np.minimum(vals, 0), np.maximum(vals, 0)], 0.0)

    total = resid(r, kind)
    for row in S:
        G = np.flatnonzero(row)
        rg, kg = r[G], kind[G]
        cands = list(-rg)
        knots = np.sort(-rg)
        edges = np.concatenate([[-np.inf], knots, [np.inf]])
        for a, b in zip(edges[:-1], edges[1:]):
            mid = 0.5 * (a + b) if np.isfinite(a + b) else (b - 1 if np.isfinite(b) else a + 1)
            on = resid(rg + mid, kg) != 0  # the terms that are quadratic on (a, b)
            if on.any():
                nu = -rg[on].mean()
                if a <= nu <= b:
                    cands.append(nu)
        best = min(cands, key=lambda nu: np.sum(resid(rg + nu, kg) ** 2))
        total[G] = resid(rg + best, kg)
    return np.linalg.norm(total) / np.linalg.eigvalsh(qp.H)[0]


@pytest.mark.slow
def test_controller_step_matches_python_exact_backend(setup):
    """1,000+ random states (a fifth outside the limits) and references, half of them poses: the
    generated C step equals the Python controller's default step to 1e-9 m (one algorithm,
    two bindings), and both equal the two-stage QP solved independently by daqp (Python
    backend, KKT-checked) to 1e-8 m; its stage 1 (the task) satisfies the independent KKT
    bound of kkt_distance_bound."""
    robot, model, folder, lib = setup
    py = ResolvedRateController(model, DT)
    ex = ResolvedRateController(model, DT, solver="daqp")
    task_only = ResolvedRateController(model, DT, solver="daqp", rest_weight=0.0)
    c = lib.controller_like(py)
    Q, rng = states(robot, 1100, seed=1)
    refs = references(model, Q, rng, scale=2 * py.limits.rate_hi.min())  # about the reach of one step
    worst, worst_ex, interior, compared = 0.0, 0.0, 0, 0
    for i, (q, (p, R)) in enumerate(zip(Q, refs)):
        ref = Reference(p, R)
        a = py.step(q, ref)
        b = c.step(q, p, orientation=R)
        assert a.ok and b.status == a.status  # "recovering" from states outside the limits, in both
        worst = max(worst, np.abs(a.q_next - b.q_next).max())
        e = ex.step(q, ref)
        if e.ok:
            worst_ex = max(worst_ex, np.abs(e.q_next - b.q_next).max())
            compared += 1
        if i % 10 == 0:  # stage 1 alone (no posture) is the task QP's exact optimum
            t = task_only.step(q, ref)
            assert kkt_distance_bound(task_only.qp(q, ref), t.dq) <= 1e-9
        np.testing.assert_allclose(b.error, a.error, atol=1e-12)
        if a.pressures is not None:  # the same map: p(q_next) [Pa]
            np.testing.assert_allclose(b.pressures, robot.pressures_from_lengths(b.q_next, allow_outside_limits=True), rtol=1e-12, atol=1e-6)
        L = py.limits  # the box at q (LimitSet's bounds; octarm's and tdcr2's rate boxes are static)
        lo, hi = np.clip(L.pos_lo - q, L.rate_lo, L.rate_hi), np.clip(L.pos_hi - q, L.rate_lo, L.rate_hi)
        interior += np.any((b.dq > lo + 1e-9) & (b.dq < hi - 1e-9))
    assert worst <= 1e-9, worst
    assert worst_ex <= 1e-8, worst_ex
    assert compared >= 0.9 * len(Q)
    assert interior > len(Q) // 4  # the comparison is not only about clipped (box-bound) steps


def test_controller_respects_limits_and_moves_back(setup):
    robot, model, folder, lib = setup
    c = lib.controller(DT)
    py = ResolvedRateController(model, DT)
    Q, rng = states(robot, 300, seed=2, outside=0.5)
    b = robot.feasible_length_bounds
    rate = np.minimum(py.limits.rate_hi, -py.limits.rate_lo)
    S, rhs = robot.sum_constraints()
    for q in Q:
        p = model.fk(q, allow_outside_limits=True)[:3, 3] + 0.2 * rng.standard_normal(3)  # far: limits become active
        s = c.step(q, p)
        inside = (q >= b[:, 0]) & (q <= b[:, 1])
        off_sum = bool(S.shape[0]) and np.abs(S @ q - rhs).max() > 1e-9
        far_out = np.any(q < b[:, 0] - 1e-9) or np.any(q > b[:, 1] + 1e-9) or off_sum
        assert s.status == ("recovering" if far_out else "solved"), (s.status, far_out)
        assert np.all(np.abs(s.dq) <= rate + 1e-15)
        qn = s.q_next
        assert np.all((qn[inside] >= b[inside, 0] - 1e-12) & (qn[inside] <= b[inside, 1] + 1e-12))
        below, above = q < b[:, 0], q > b[:, 1]
        assert np.all(qn[below] >= q[below]) and np.all(qn[above] <= q[above])  # never further out
        if S.shape[0] and inside.all():  # the sums move towards their value, never away
            assert np.all(np.abs(S @ qn - rhs) <= np.abs(S @ q - rhs) + 1e-15)


def test_two_controllers_are_independent(setup):
    robot, model, folder, lib = setup
    c1, c2, c3 = lib.controller(DT), lib.controller(DT), lib.controller(DT)
    q1 = q3 = robot.rest_lengths * 1.02
    q2 = robot.rest_lengths * 1.01
    p1 = model.fk(q1, allow_outside_limits=True)[:3, 3] + 0.01
    p2 = model.fk(q2, allow_outside_limits=True)[:3, 3] - 0.01
    for _ in range(20):  # c1 and c2 interleaved, c3 alone with c1's inputs
        q1 = c1.step(q1, p1).q_next
        q2 = c2.step(q2, p2).q_next
        q3 = c3.step(q3, p1).q_next
    assert np.array_equal(q1, q3)


def test_loaded_objects_shared_by_threads(setup):
    """Four threads sharing one loaded library, C controller and C IK: every result equals the
    same call made alone (each call holds the object's lock; without it the buffers interleave)."""
    robot, model, folder, lib = setup
    ctrl, ik = lib.controller(DT), lib.ik()
    rng = np.random.default_rng(12)
    Q = feasible_lengths(robot, 240, rng)
    P = [model.fk(q)[:3, 3] + 0.002 * rng.standard_normal(3) for q in Q]
    alone = [(lib.fk_jacobian(q), ctrl.step(q, p).q_next, ik.solve(p, q0=q).q) for q, p in zip(Q, P)]
    out = run_in_threads(lambda i: (lib.fk_jacobian(Q[i]), ctrl.step(Q[i], P[i]).q_next,
                                    ik.solve(P[i], q0=Q[i]).q), len(Q))
    for (TJ, qn, qik), (TJ0, qn0, qik0) in zip(out, alone):
        np.testing.assert_array_equal(TJ[0], TJ0[0])
        np.testing.assert_array_equal(TJ[1], TJ0[1])
        np.testing.assert_allclose(qn, qn0, rtol=0, atol=1e-12)  # warm starts differ, the optimum not
        np.testing.assert_array_equal(qik, qik0)


def test_controller_bad_input(setup):
    robot, model, folder, lib = setup
    c = lib.controller(DT)
    q = robot.rest_lengths.copy()
    p = model.fk(q)[:3, 3]
    for bad in (np.nan, np.inf, -1.0):
        q2 = q.copy()
        q2[1] = bad
        with pytest.raises(ValueError, match="bad input"):
            c.step(q2, p)
    with pytest.raises(ValueError, match="bad input"):
        c.step(q, [np.nan, 0, 0])
    c.config.damping = c.config.rest_weight = 0.0  # not strictly convex: refused, not solved
    with pytest.raises(ValueError, match="bad input"):
        c.step(q, p)
    with pytest.raises(ValueError, match="dt"):
        lib.controller(0.0)
    with pytest.raises(ValueError, match="dt"):
        lib.controller(1e-320)  # positive, but the gains K·dt/dt overflow
    c = lib.controller(DT)
    for R in (2 * np.eye(3), np.diag([1.0, 1.0, -1.0]), np.zeros((3, 3))):  # not rotations
        with pytest.raises(ValueError, match="bad input"):
            c.step(q, p, orientation=R)
    assert c.step(q, p, orientation=model.fk(q)[:3, :3]).status == "solved"


def test_controller_accepts_a_near_rotation_like_python(setup):
    """A reference orientation off SO(3) by 1e-3 (as Godage's FK) is re-orthonormalised in C as in
    Python (nearest rotation): the same step; 0.2 off is refused by both."""
    robot, model, folder, lib = setup
    py = ResolvedRateController(model, DT)
    c = lib.controller_like(py)
    Q, rng = states(robot, 20, seed=7, outside=0.0)
    for q in Q:
        T = model.fk(q)
        R = so3_exp(0.05 * rng.standard_normal(3)) @ T[:3, :3] + 1e-3 * rng.standard_normal((3, 3))
        p = T[:3, 3] + 1e-3 * rng.standard_normal(3)
        a, b = py.step(q, Reference(p, R)), c.step(q, p, orientation=R)
        assert b.status == a.status
        np.testing.assert_allclose(b.q_next, a.q_next, atol=1e-9)
    with pytest.raises(ValueError, match="bad input"):
        c.step(Q[0], p, orientation=R + 0.2 * np.eye(3))
    with pytest.raises(ValueError, match="rotation"):
        Reference(p, R + 0.2 * np.eye(3))


def test_ik_bad_input_is_reported_and_q_stays_within_limits(setup):
    robot, model, folder, lib = setup
    b = robot.feasible_length_bounds
    T = model.fk(feasible_lengths(robot, 1, np.random.default_rng(5))[0])
    p, R = T[:3, 3], T[:3, :3]
    cases = [dict(position=[np.nan, 0, 0]), dict(position=[np.inf, 0, 0]),
             dict(position=p, orientation=np.where(np.eye(3) > 0, np.nan, R)),
             dict(position=p, orientation=2 * R), dict(position=p, orientation=R @ np.diag([1.0, 1.0, -1.0])),
             dict(position=p, direction=[0.0, 0.0, 0.0]), dict(position=p, direction=[np.nan, 0, 1]),
             dict(position=p, orientation=R, weight=0.0), dict(position=p, direction=R[:, 2], weight=-1.0),
             dict(position=p, q0=np.full(robot.n_actuators, np.nan))]
    for case in cases:
        r = lib.ik().solve(**case)
        assert r.status == "bad_input", case
        assert np.all(np.isfinite(r.q)) and np.all(r.q >= b[:, 0]) and np.all(r.q <= b[:, 1]), case
    for field, value in (("max_iter", 0), ("posture_max_iter", -1), ("tol_position", 0.0),
                         ("tol_orientation", np.nan), ("lambda0", np.nan), ("posture_weight", -1.0),
                         ("polish_tol", np.inf)):
        ik = lib.ik()
        setattr(ik.options, field, value)
        assert ik.solve(p).status == "bad_input", field
    ik = lib.ik()  # a non-unit direction is normalised, as ccik.ik.PointingTarget does
    assert ik.solve(p, direction=3 * R[:, 2]).success


def test_frozen_actuator_is_held(setup):
    robot, model, folder, lib = setup
    c = lib.controller(DT)
    q = robot.rest_lengths * 1.03
    k = c.config
    k.rate_lo[0], k.rate_hi[0] = 0.0, 0.0  # allowed
    s = c.step(q, model.fk(q, allow_outside_limits=True)[:3, 3] + 0.01)
    assert s.status in ("solved", "recovering") and s.dq[0] == 0.0  # tdcr2: 1.03·rest is off its sums


@pytest.mark.slow
def test_ik_matches_python_numpy_solver_on_1000_targets(setup):
    """The generated C IK against ccik's numpy LM (an independent implementation of the same
    algorithm: numpy linear algebra and QP, CasADi-compiled FK): 400 position, 300 pose and 300
    pointing targets at the tips of random in-limit configurations, one start from the rest
    lengths. Same outcome, q within 1e-8 m, and the same iteration count when converged (a run
    that stalls at a local minimum ends with steps whose cost change is rounding noise, so its
    count may differ by a few; its q may not)."""
    from ccik.ik import PointingTarget

    robot, model, folder, lib = setup
    ik = lib.ik()
    Q = feasible_lengths(robot, 1000, np.random.default_rng(3))
    worst, converged = 0.0, 0
    for k, qt in enumerate(Q):
        T = model.fk(qt)
        if k < 400:
            target, c_target = T[:3, 3], {}
        elif k < 700:
            target, c_target = T, {"orientation": T[:3, :3]}
        else:
            target, c_target = PointingTarget(T[:3, 3], T[:3, 2]), {"direction": T[:3, 2]}
        a = ccik.solve_ik(model, target, restarts=0, backend="numpy")
        b = ik.solve(T[:3, 3], **c_target)
        assert b.success == a.success, k
        if b.success:
            assert b.iterations == a.iterations, k
        worst = max(worst, np.abs(a.q - b.q).max())
        converged += b.success
        if b.success:
            assert np.linalg.norm(model.fk(b.q)[:3, 3] - T[:3, 3]) <= 1e-6
    assert worst <= 1e-8, worst
    assert converged >= 0.95 * len(Q)


@pytest.mark.slow
def test_sanitized_controller_and_ik_agree(setup):
    """An -fsanitize=address,undefined build of the controller and IK, on 1,000 records, runs
    cleanly and agrees with the plain build to 1e-12 and with the independent Python references
    to 1e-8: the exact-QP controller step (where daqp solves it) and the numpy LM."""
    robot, model, folder, lib = setup
    probe = subprocess.run([compiler(), "-fsanitize=address,undefined", "-x", "c", "-", "-o", str(folder / ".build" / "probe")],
                           input="int main(void){return 0;}", capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip("compiler cannot build with -fsanitize=address,undefined")
    exe = build(folder, "exe", extra_flags=SANITIZE + ("-O1",), main=(TEMPLATES / "harness_ctrl.c.in").read_text(),
                name="harness_ctrl")
    Q, rng = states(robot, 1000, seed=4)
    py = ResolvedRateController(model, DT, solver="daqp")
    refs = references(model, Q, rng, scale=2 * py.limits.rate_hi.min())
    n = robot.n_actuators
    recs, plain, independent = [], [], []
    for i, (q, (p, R)) in enumerate(zip(Q, refs)):
        if i % 4 == 3:  # IK from the rest lengths to a reachable target
            pt = model.fk(feasible_lengths(robot, 1, rng)[0])[:3, 3]
            recs.append(np.concatenate([[1, DT], robot.rest_lengths, pt, [0], np.zeros(9)]))
            plain.append(lib.ik().solve(pt).q)
            independent.append(ccik.solve_ik(model, pt, restarts=0, backend="numpy").q)
        else:
            recs.append(np.concatenate([[0, DT], q, p, [R is not None], (R if R is not None else np.eye(3)).ravel()]))
            plain.append(lib.controller(DT).step(q, p, orientation=R).q_next)
            independent.append(exact_step(py, q, Reference(p, R)))
    proc = subprocess.run([str(exe)], input=np.array(recs).tobytes(), capture_output=True, timeout=300)
    assert proc.returncode == 0 and proc.stderr == b"", proc.stderr.decode()[-2000:]
    out = np.frombuffer(proc.stdout, dtype=float).reshape(len(recs), 1 + n)
    assert np.abs(out[:, 1:] - np.array(plain)).max() <= 1e-12
    compared = [k for k, x in enumerate(independent) if x is not None]
    assert len(compared) >= 0.7 * len(recs)
    assert np.abs(out[compared, 1:] - np.array([independent[k] for k in compared])).max() <= 1e-8


@pytest.mark.slow
def test_no_allocator_no_writable_globals_in_controller_and_ik(setup):
    import shutil

    robot, model, folder, lib = setup
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("nm not found")
    for obj in objects(folder):
        lines = subprocess.run([nm, str(obj)], capture_output=True, text=True, check=True).stdout.splitlines()
        undefined = {ln.split()[-1] for ln in lines if ln.split()[-2] == "U"}
        assert not undefined & {"malloc", "calloc", "realloc", "free"}, (obj.name, undefined)
        assert not [ln for ln in lines if ln.split()[-2] in "DdBbC"], obj.name


@pytest.mark.slow
def test_full_folder_builds_with_its_own_makefile_and_tracks(setup, tmp_path):
    """The folder with every part, copied without ccik's build cache, built by its Makefile
    (strict flags) and its example run: every status 0, and after the first second the tip
    within 2 % of the distance it travels per second of the moving reference."""
    import re
    import shutil

    if shutil.which("make") is None:
        pytest.skip("make not found")
    robot, model, folder, lib = setup
    copy = tmp_path / "clean"
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns(".build"))
    proc = subprocess.run(["make", "-C", str(copy)], capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr
    assert "-Werror" in proc.stdout and "-pedantic" in proc.stdout
    run = subprocess.run([str(copy / "example")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    assert set(re.findall(r"status (\d+)", run.stdout)) == {"0"}
    speed = float(re.search(r"circle radius \S+ m at (\S+) m/s", run.stdout).group(1))
    assert float(re.search(r"max tip error after 1 s: (\S+) m", run.stdout).group(1)) <= 0.02 * speed * 1.0


@pytest.mark.slow
def test_folder_with_ik_builds_in_float_and_its_python_ik_binding_says_double_only(setup, tmp_path):
    import shutil

    robot, model, folder, lib = setup
    flib = codegen.load(folder, real="float")  # the kinematics and the IK compile in float
    q = robot.rest_lengths.copy()
    assert np.abs(flib.fk(q) - model.fk(q)).max() <= 1e-5
    with pytest.raises(ValueError, match="binding of the generated IK is double precision only"):
        flib.ik()
    if shutil.which("make") is None:
        pytest.skip("make not found")
    copy = tmp_path / "clean"
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns(".build"))
    proc = subprocess.run(["make", "-C", str(copy), "CPPFLAGS=-DCCIK_REAL=float"], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_header_states_this_robots_iteration_bounds(setup):
    """The QP step bound printed in ccik.h is the one the compiled code uses."""
    import ctypes

    robot, model, folder, lib = setup
    m_eq = sum(not s.extensible for s in robot.sections)
    f = lib.lib.ccik_qp_default_max_iter
    f.argtypes, f.restype = [ctypes.c_int] * 3, ctypes.c_int
    bound = f(robot.n_actuators, m_eq, 0)
    header = (folder / "ccik.h").read_text()
    assert f"one QP of at most {bound} active-set steps" in header
    assert f"then if needed one QP of at most {bound} steps" in header or m_eq


def test_controller_refuses_nonlinear_actuators(tmp_path):
    from ccik.actuators import PolynomialActuator

    act = PolynomialActuator((1e-6, 1e-12), (0.0, 6e5))
    sec = ccik.Section(0.3, 0.03, actuator=act)
    model = ccik.make_model(ccik.Robot([sec], name="poly"), "allen")
    with pytest.raises(ValueError, match="affine"):
        codegen.generate(model, tmp_path / "a", what="controller")


@pytest.mark.slow
def test_float_controller_on_a_tendon_arm_is_not_recovering_inside_its_limits(tmp_path):
    """Single precision on tdcr2 (inextensible sums): a state on its sums, within the limits,
    is not reported outside (a 1e-9 m test is below float resolution for a 0.12 m sum)."""
    robot = ccik.load_robot("tdcr2")
    model = ccik.make_model(robot, "allen")
    codegen.generate(model, tmp_path, what="controller", precision="float")
    c = codegen.load(tmp_path).controller(DT)
    rng = np.random.default_rng(2)
    Q = feasible_lengths(robot, 200, rng)
    statuses = [c.step(q, model.fk(q)[:3, 3] + 1e-4 * rng.standard_normal(3)).status for q in Q]
    assert "recovering" not in statuses
    assert statuses.count("solved") >= 0.95 * len(Q)
    far = Q[0].copy()
    far[0] += 1e-5  # 10 µm off a sum: outside in float too
    assert c.step(far, model.fk(Q[0])[:3, 3]).status == "recovering"


@pytest.mark.slow
def test_float_controller_keeps_the_limits(tmp_path):
    """Single precision: the step stays within every limit (to float rounding). Its QP optimum is
    not resolved as in double with the default damping (documented in ccik_controller.h)."""
    robot = ccik.load_robot("octarm")
    model = ccik.make_model(robot, "allen")
    codegen.generate(model, tmp_path, what="controller", precision="float")
    c = codegen.load(tmp_path).controller(DT)
    py = ResolvedRateController(model, DT)
    rate = np.minimum(py.limits.rate_hi, -py.limits.rate_lo)
    b = robot.feasible_length_bounds
    Q, rng = states(robot, 300, seed=7, outside=0.0)
    solved = 0
    for q in Q:
        s = c.step(q, model.fk(q)[:3, 3] + 0.05 * rng.standard_normal(3))
        solved += s.status == "solved"
        assert np.all(np.abs(s.dq) <= rate * (1 + 1e-6))
        assert np.all((s.q_next >= b[:, 0] - 1e-6) & (s.q_next <= b[:, 1] + 1e-6))
    assert solved >= 0.95 * len(Q)


@pytest.mark.slow
def test_model_error_falls_back_to_hold_or_move_back(octarm, tmp_path):
    """Jones's Jacobian does not exist at equal lengths: status model_error, δq = projection of 0."""
    model = ccik.make_model(octarm, "jones")
    codegen.generate(model, tmp_path, what="controller")
    c = codegen.load(tmp_path).controller(DT)
    q = octarm.rest_lengths.copy()
    s = c.step(q, [0.0, 0.0, 0.8])
    assert s.status == "model_error" and np.all(s.dq == 0) and np.all(np.isnan(s.error))
    q_out = q.copy()
    q_out[0] -= 0.01  # below its limit, other actuators straight (still singular for section 2, 3)
    s = c.step(q_out, [0.0, 0.0, 0.8])
    assert s.status == "model_error" and s.dq[0] > 0 and np.all(s.dq[1:] == 0)


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["float", "double"])
def test_folder_builds_without_its_makefile_in_one_precision(tmp_path, precision):
    """`cc -O2 -I. ccik_model.c ccik_qp.c ccik_rr.c ccik_controller.c main.c -lm` (no
    Makefile, no -DCCIK_REAL) builds a --float folder entirely in float (one ccik_real.h for the
    whole folder) and its example tracks: no step infeasible or bad, and the float header and
    the QP agree on sizeof(ccik_real)."""
    robot = ccik.load_robot("octarm")
    model = ccik.make_model(robot, "allen")
    codegen.generate(model, tmp_path, what="fk,jacobian,controller", precision=precision)
    check = tmp_path / "check.c"
    check.write_text('#include <stdio.h>\n#include "ccik.h"\n'
                     'int main(void) { printf("%u\\n", (unsigned)sizeof(ccik_real)); return 0; }\n')
    cc = compiler()
    exe = tmp_path / "ex"
    r = subprocess.run([cc, "-O2", "-std=c99", "-I.", "ccik_model.c", "ccik_qp.c", "ccik_rr.c", "ccik_controller.c", "main.c",
                        "-o", str(exe), "-lm"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r2 = subprocess.run([cc, "-std=c99", "-I.", "check.c", "-o", "check"], cwd=tmp_path, capture_output=True, text=True)
    assert r2.returncode == 0, r2.stderr
    size = int(subprocess.run([str(tmp_path / "check")], capture_output=True, text=True).stdout)
    assert size == (4 if precision == "float" else 8)
    out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60).stdout
    statuses = [int(line.split("status")[1].split()[0]) for line in out.splitlines() if "status" in line]
    assert statuses and all(s in (0, 1) for s in statuses), out[-2000:]
    assert "bad input" not in out
    worst = float(out.split("max tip error after 1 s:")[1].split("m;")[0])
    assert worst < (1e-3 if precision == "float" else 1e-4)
