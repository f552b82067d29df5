"""Generated C (ccik.codegen): FK and Jacobian against the Python models, sanitizers, symbols,
single precision, and the folder's own Makefile. Skipped without a C compiler."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

import ccik
from ccik import codegen
from ccik.codegen.build import SANITIZE, build, objects
from ccik.compiled import compiler
from conftest import arc_lengths, random_lengths

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler (cc/gcc) on PATH: codegen needs one")

from ccik.codegen.conventions import TEMPLATES
from ccik.codegen.generate import FLOAT_TOLERANCE

FLOAT_T_TOL, FLOAT_J_TOL = FLOAT_TOLERANCE["T"], FLOAT_TOLERANCE["J"]


@pytest.fixture(scope="module")
def folder(allen, tmp_path_factory):
    out = tmp_path_factory.mktemp("octarm_allen")
    codegen.generate(allen, out)
    return out


@pytest.fixture(scope="module")
def lib(folder):
    return codegen.load(folder)


def configurations(robot, n, seed):
    """Random in-limit lengths, plus some slightly outside the limits and near-straight ones
    (both branches of the series/closed-form switch)."""
    rng = np.random.default_rng(seed)
    Q = random_lengths(robot, n, rng)
    b = robot.feasible_length_bounds
    Q[: n // 10] = b[:, 0] - 0.02 + rng.random((n // 10, robot.n_actuators)) * (b[:, 1] - b[:, 0] + 0.04)
    k = n // 10
    Q[k: 2 * k] = robot.rest_lengths * (1 + 0.05 * rng.random((k, 1))) + 1e-6 * rng.standard_normal((k, robot.n_actuators))
    return Q


def casadi_vm(model, Q):
    """Reference: CasADi's virtual machine on the parametric expressions (not any compiled code)."""
    f = model.symbolic.fk_jacobian.map(Q.shape[0])
    T, J = f(Q.T, np.tile(model.geometry[:, None], (1, Q.shape[0])))
    return np.array(T).T.reshape(-1, 4, 4), np.array(J).T.reshape(-1, 6, model.n_actuators)


def test_fk_jacobian_match_python_on_1000_inputs(allen, lib):
    Q = configurations(allen.robot, 1200, seed=1)
    T_ref, J_ref = casadi_vm(allen, Q)
    for q, Tr, Jr in zip(Q, T_ref, J_ref):
        T, J = lib.fk_jacobian(q)
        assert np.abs(T - Tr).max() <= 1e-12
        assert np.abs(J - Jr).max() <= 1e-12
        # and against the toolkit's own fast path
        T2, J2 = allen.fk_jacobian(q, allow_outside_limits=True)  # some rows are outside on purpose
        assert np.abs(T - T2).max() <= 1e-12 and np.abs(J - J2).max() <= 1e-12
    assert np.array_equal(lib.fk(Q[0]), lib.fk_jacobian(Q[0])[0])
    assert np.array_equal(lib.jacobian(Q[0]), lib.fk_jacobian(Q[0])[1])


def test_generated_fk_reproduces_exact_arc(octarm, lib):
    """Independent of the models: a single-section bend built from the exact-arc length formula."""
    s, theta, beta = 0.33, 0.9, 0.4
    d = octarm.sections[0].radius
    q = octarm.rest_lengths.copy()
    q[:3] = arc_lengths(s, theta, beta, d)
    T = lib.fk(q)
    # Section 1 is the exact arc; sections 2 and 3 are straight (rest length) along its tip z.
    axis = np.array([-np.sin(beta), np.cos(beta), 0.0])
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R1 = np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K
    p1 = s / theta * np.array([(1 - np.cos(theta)) * np.cos(beta), (1 - np.cos(theta)) * np.sin(beta), np.sin(theta)])
    rest = octarm.sections[1].rest_length + octarm.sections[2].rest_length
    np.testing.assert_allclose(T[:3, :3], R1, atol=1e-13)
    np.testing.assert_allclose(T[:3, 3], p1 + rest * R1[:, 2], atol=1e-13)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["jones", "godage", "walker_frazelle"])
def test_other_models_generate_and_match(octarm, name, tmp_path):
    model = ccik.make_model(octarm, name)
    codegen.generate(model, tmp_path)
    g = codegen.load(tmp_path)
    Q = random_lengths(octarm, 200, np.random.default_rng(2))
    T_ref, J_ref = casadi_vm(model, Q)
    for q, Tr, Jr in zip(Q, T_ref, J_ref):
        T, J = g.fk_jacobian(q)
        assert np.abs(T - Tr).max() <= 1e-12 and np.abs(J - Jr).max() <= 1e-12


def test_two_section_tendon_robot(tdcr2, tmp_path):
    model = ccik.make_model(tdcr2, "allen")
    codegen.generate(model, tmp_path)
    g = codegen.load(tmp_path)
    for q in random_lengths(tdcr2, 100, np.random.default_rng(3)):
        T, J = g.fk_jacobian(q)
        T0, J0 = model.fk_jacobian(q, allow_outside_limits=True)  # the same function off the sums too
        assert np.abs(T - T0).max() <= 1e-12 and np.abs(J - J0).max() <= 1e-12


def test_bad_lengths_give_specific_errors(lib, octarm):
    q = octarm.rest_lengths.copy()
    for bad in (np.nan, np.inf, -0.1, 0.0):
        q2 = q.copy()
        q2[4] = bad
        with pytest.raises(ValueError, match=r"actuator_lengths\[4\]"):
            lib.fk_jacobian(q2)
        with pytest.raises(ValueError, match=r"actuator_lengths\[4\]"):
            lib.fk(q2)
    with pytest.raises(ValueError, match="shape"):
        lib.fk(q[:5])


@pytest.mark.slow
def test_jones_singular_jacobian_is_reported(octarm, tmp_path):
    """Jones's published Jacobian does not exist at equal lengths: the C reports it (rc < 0)."""
    codegen.generate(ccik.make_model(octarm, "jones"), tmp_path)
    g = codegen.load(tmp_path)
    with pytest.raises(ValueError, match="non-finite"):
        g.jacobian(octarm.rest_lengths)


def _harness(folder, flags=(), real=None):
    src = (TEMPLATES / "harness_fk.c.in").read_text()
    return build(folder, "exe", extra_flags=flags, main=src, real=real, name="harness")


def _run_harness(exe, Q, n):
    proc = subprocess.run([str(exe)], input=np.ascontiguousarray(Q, dtype=float).tobytes(),
                          capture_output=True, timeout=60)
    assert proc.returncode == 0, proc.stderr.decode()[-2000:]
    assert proc.stderr == b"", proc.stderr.decode()[-2000:]
    out = np.frombuffer(proc.stdout, dtype=float).reshape(len(Q), 17 + 6 * n)
    return out[:, 0], out[:, 1:17].reshape(-1, 4, 4), out[:, 17:].reshape(-1, 6, n)


@pytest.mark.slow
def test_sanitizer_build_runs_the_comparison_cleanly(allen, folder):
    probe = subprocess.run([compiler(), "-fsanitize=address,undefined", "-x", "c", "-", "-o", str(folder / ".build" / "probe")],
                           input="int main(void){return 0;}", capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f"compiler cannot build with -fsanitize=address,undefined: {probe.stderr.strip()[:200]}")
    exe = _harness(folder, SANITIZE + ("-O1",))
    Q = configurations(allen.robot, 1000, seed=4)
    Q[7, 2] = np.nan  # error paths run under the sanitizers too
    Q[8, 0] = -1.0
    rc, T, J = _run_harness(exe, Q, allen.n_actuators)
    assert rc[7] == 3 and rc[8] == 1
    ok = np.ones(len(Q), bool)
    ok[[7, 8]] = False
    assert np.all(rc[ok] == 0)
    T_ref, J_ref = casadi_vm(allen, Q[ok])
    assert np.abs(T[ok] - T_ref).max() <= 1e-12
    assert np.abs(J[ok] - J_ref).max() <= 1e-12


ALLOCATORS = {"malloc", "calloc", "realloc", "free", "aligned_alloc", "posix_memalign", "memalign", "valloc"}


def _nm(obj):
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("nm not found")
    return subprocess.run([nm, str(obj)], capture_output=True, text=True, check=True).stdout.splitlines()


def test_objects_reference_no_allocator_and_hold_no_mutable_globals(folder):
    for obj in objects(folder):
        lines = _nm(obj)
        undefined = {line.split()[-1] for line in lines if line.split()[-2] == "U"}
        assert not undefined & ALLOCATORS, (obj.name, undefined & ALLOCATORS)
        assert undefined <= {"sin", "cos", "sincos", "sqrt", "fmax", "fmin", "atan2", "asin", "acos", "atan",
                             "pow", "fabs", "floor", "ceil", "exp", "log", "sinf", "cosf", "sqrtf", "fmaxf"}, undefined
        # writable data (D/d: initialised, B/b: zero-initialised, C: common) would be hidden state
        writable = [line for line in lines if line.split()[-2] in "DdBbC"]
        assert not writable, (obj.name, writable)


def test_float_build_within_documented_tolerance(allen, folder):
    g = codegen.load(folder, real="float")
    assert g.dtype == np.float32
    Q = configurations(allen.robot, 1000, seed=5)
    T_ref, J_ref = casadi_vm(allen, Q)
    worst_T = worst_J = 0.0
    for q, Tr, Jr in zip(Q, T_ref, J_ref):
        T, J = g.fk_jacobian(q)
        worst_T = max(worst_T, np.abs(T - Tr).max())
        worst_J = max(worst_J, np.abs(J - Jr).max() / np.abs(Jr).max())
    assert worst_T <= FLOAT_T_TOL and worst_J <= FLOAT_J_TOL
    assert worst_T > 1e-9  # really single precision, not a double build


def test_float_cli_folder_builds_with_its_makefile(allen, tmp_path):
    from ccik.cli import main

    out = tmp_path / "f"
    assert main(["codegen", "--robot", "octarm", "--model", "allen", "--out", str(out), "--float"]) == 0
    assert "#define CCIK_REAL float" in (out / "ccik_real.h").read_text()  # one definition for the folder
    assert "#define CCIK_REAL" not in (out / "ccik.h").read_text()
    _make_and_run(out)


def _make_and_run(out):
    if shutil.which("make") is None:
        pytest.skip("make not found")
    proc = subprocess.run(["make", "-C", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "-Werror" in proc.stdout and "-pedantic" in proc.stdout
    run = subprocess.run([str(out / "example")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    return run.stdout


def test_folder_builds_with_its_own_makefile_and_example_runs(folder, tmp_path):
    copy = tmp_path / "clean"
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns(".build"))
    out = _make_and_run(copy)
    assert "tip" in out


def test_generate_rejects_bad_arguments(allen, tmp_path):
    with pytest.raises(ValueError, match="what"):
        codegen.generate(allen, tmp_path, what="fk,warp")
    with pytest.raises(ValueError, match="precision"):
        codegen.generate(allen, tmp_path, precision="half")
    with pytest.raises(ValueError, match="model"):
        codegen.generate("allen", tmp_path)
    with pytest.raises(ValueError, match="not a ccik codegen folder"):
        codegen.load(tmp_path / "nothing")


def test_constants_are_folded(allen):
    fk, fkj = codegen.baked_functions(allen)
    # the geometry is not an input any more, and folding removes work relative to the parametric form
    assert fk.n_in() == 1 and fkj.n_in() == 1
    assert fkj.n_instructions() < allen.symbolic.fk_jacobian.n_instructions()


@pytest.mark.slow
def test_bench_harness_reports_every_measurement_and_its_baseline_agrees(allen, tmp_path):
    """`ccik bench codegen`'s C harness, small: every measurement is reported with positive
    times, and CasADi's own C of the same Function (the baseline) gives the same T and J."""
    from ccik.bench.codegen import BASELINE, run_c_harness

    out = tmp_path / "gen"
    codegen.generate(allen, out, what=("fk", "jacobian", "controller", "ik"))
    c = run_c_harness(out, ("fk", "jacobian", "controller", "ik"), 50, model=allen)
    for name in ("fk_jacobian", BASELINE, "fk", "controller_step", "ik_solve_position"):
        assert 0 < c[name]["p5"] <= c[name]["median"] <= c[name]["p99"], name
    assert c["ik_converged"][0] == c["ik_converged"][1]
    assert c["baseline_max_abs_diff"] <= 1e-12


def test_bench_reports_the_middle_of_its_runs_whole():
    from ccik.bench.codegen import middle_run

    runs = [{"fk_jacobian": {"median": m}, "fk": {"median": f}, "ik_converged": (k, 3)}
            for m, f, k in ((300.0, 1.0, 1), (150.0, 2.0, 2), (200.0, 3.0, 3))]
    out = middle_run(runs)
    assert out["fk_jacobian"] == {"median": 200.0, "run_medians": [300.0, 150.0, 200.0]}
    assert out["fk"]["median"] == 3.0 and out["ik_converged"] == (3, 3)  # every row from that run


@pytest.mark.parametrize("model_name", ["walker_frazelle", "jones"])
@pytest.mark.slow
def test_generated_ik_default_start_is_not_singular(octarm, model_name, tmp_path):
    """Singular-when-straight models: load(dir).ik().solve(p) starts just off straight (the
    straight rest start would always return singular_start), and bad shapes are ValueErrors."""
    model = ccik.make_model(octarm, model_name)
    codegen.generate(model, tmp_path, what="fk,jacobian,ik")
    ik = codegen.load(tmp_path).ik()
    q_true = octarm.rest_lengths + np.tile([0.03, -0.01, -0.02], 3)
    p = model.fk(q_true, allow_outside_limits=True)[:3, 3]  # below rest (octarm's lower limit) on purpose
    r = ik.solve(p)
    assert r.status == "converged", r.status
    assert np.linalg.norm(model.fk(r.q)[:3, 3] - p) <= 1e-6  # re-measured with the Python model
    b = octarm.feasible_length_bounds
    assert np.all(r.q >= b[:, 0] - 1e-12) and np.all(r.q <= b[:, 1] + 1e-12)
    for bad in ([0.1, 0.2], np.zeros((3, 3)), ["0.1", "0", "0.7"]):
        with pytest.raises(ValueError, match="position"):
            ik.solve(bad)
    assert ik.solve([np.nan, 0, 0.7]).status == "bad_input"  # non-finite: C's documented status
    with pytest.raises(ValueError, match="q0"):
        ik.solve(p, q0=np.zeros(4))
    with pytest.raises(ValueError, match="orientation"):
        ik.solve(p, orientation=np.eye(4))
