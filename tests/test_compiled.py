"""ccik/compiled.py and Model's per-call path: the fast extension, the fallbacks, the cache."""

import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import ccik
from ccik.bench import LABEL_WIDTH, format_row, header
from ccik.compiled import cache_dir, compiler
from ccik.model import Model

needs_cc = pytest.mark.skipif(compiler() is None, reason="needs a C compiler")


def run_python(code: str, env_extra: dict, cwd) -> subprocess.CompletedProcess:
    env = {**os.environ, **env_extra}
    script = cwd / "script.py"
    script.write_text(textwrap.dedent(code))
    return subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=300, cwd=cwd)


@needs_cc
def test_fast_path_equals_the_checked_path_bit_for_bit(octarm, tdcr2):
    rng = np.random.default_rng(41)
    for robot in (octarm, tdcr2):
        for name in ccik.MODEL_NAMES:
            model = ccik.make_model(robot, name)
            assert model.backend == "compiled+fastcall"
            from ccik.batch.workspace import sample_actuator_space

            for q in sample_actuator_space(robot, 20, seed=int(rng.integers(1000)), method="uniform"):
                T, J = model.fk_jacobian(q)
                T2, J2 = model._fk_jacobian_checked(q)
                assert np.array_equal(T, T2) and np.array_equal(J, J2) and np.array_equal(model.fk(q), T2)
                assert T.flags.owndata and J.shape == (6, robot.n_actuators)
                T[0, 0] = 99.0  # fresh arrays each call
                assert model.fk(q)[0, 0] != 99.0


@needs_cc
def test_fast_path_keeps_every_input_check(allen):
    q = allen.robot.rest_lengths * 1.05
    ref = allen._fk_jacobian_checked(q)
    for same in (list(q), tuple(q), q.astype(">f8"), np.repeat(q, 2)[::2], q.astype(np.float32).astype(float)):
        out = allen.fk_jacobian(same)
        assert np.allclose(out[0], ref[0]) and np.allclose(out[1], ref[1])
    for bad, match in ((-q, r"actuator_lengths\[0\]"), (np.where(np.arange(9) == 4, np.nan, q), r"\[4\]"),
                       (q[:8], "shape"), (np.array(["0.3"] * 9), "real|number"),
                       (q.astype(complex), "real|complex"), ("abc", "shape|number|real")):
        with pytest.raises(ValueError, match=match):
            allen.fk_jacobian(bad)
        with pytest.raises(ValueError, match=match):
            allen.fk(bad)
    # whatever the input validation decides (bools, ints, 0-d, nested lists), both paths decide alike
    for odd in (np.ones(9, dtype=bool), np.full(9, 1, dtype=np.int64), [[v] for v in q], np.float64(0.3), None):
        outcomes = []
        for fn in (allen.fk_jacobian, allen._fk_jacobian_checked):
            try:
                outcomes.append(("value", np.concatenate([a.ravel() for a in fn(odd)])))
            except (ValueError, TypeError) as exc:
                outcomes.append((type(exc).__name__, str(exc)))
        assert outcomes[0][0] == outcomes[1][0]
        if outcomes[0][0] == "value":
            assert np.array_equal(outcomes[0][1], outcomes[1][1])
        else:
            assert outcomes[0][1] == outcomes[1][1]


@needs_cc
def test_off_sum_lengths_take_the_checked_path(tdcr2):
    # whatever the checked path decides for lengths off an inextensible sum, the fast path agrees
    model = ccik.make_model(tdcr2, "allen")
    q = tdcr2.rest_lengths.copy()
    q[0] += 1e-4
    try:
        ref = ("value", model._fk_checked(q))
    except ValueError as exc:
        ref = ("error", str(exc))
    try:
        got = ("value", model.fk(q))
    except ValueError as exc:
        got = ("error", str(exc))
    assert got[0] == ref[0]
    if got[0] == "value":
        assert np.array_equal(got[1], ref[1])
    else:
        assert got[1] == ref[1]


def test_virtual_machine_fallback_agrees_and_checks(octarm):
    from ccik.batch.workspace import sample_actuator_space

    for name in ccik.MODEL_NAMES:
        compiled = ccik.make_model(octarm, name)
        vm = Model(octarm, compiled.kind, compiled=False)
        assert vm.backend == "casadi-vm"
        for q in sample_actuator_space(octarm, 5, seed=42, method="uniform"):
            T, J = vm.fk_jacobian(q)
            T2, J2 = compiled.fk_jacobian(q)
            assert np.allclose(T, T2, atol=1e-14) and np.allclose(J, J2, atol=1e-12)
            assert np.allclose(vm.fk(q), T2, atol=1e-14)
        with pytest.raises(ValueError, match=r"actuator_lengths\[2\]"):
            vm.fk(np.where(np.arange(9) == 2, np.inf, octarm.rest_lengths))
    jones = Model(octarm, ccik.make_model(octarm, "jones").kind, compiled=False)
    with pytest.raises(ccik.SingularConfigurationError):
        jones.jacobian(octarm.rest_lengths)


@needs_cc
def test_no_compiler_warning_once_without_internal_source(tmp_path):
    proc = run_python("""
        import ccik
        robot = ccik.load_robot("octarm")
        a = ccik.make_model(robot, "allen")
        b = ccik.make_model(robot, "jones")
        print(a.backend, a.fk(robot.rest_lengths)[2, 3])
    """, {"CCIK_NO_COMPILE": "1"}, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[0] == "casadi-vm"
    assert proc.stderr.count("RuntimeWarning") == 1
    # the factor is `ccik bench fk`'s (README quotes it once); the warning says where to measure it
    assert "virtual machine" in proc.stderr and "slower per call" in proc.stderr and "ccik bench fk" in proc.stderr
    assert "compiled.py" not in proc.stderr and "warnings.warn" not in proc.stderr
    assert "script.py" in proc.stderr  # attributed to the user's line


@needs_cc
@pytest.mark.slow
def test_truncated_kernel_is_rebuilt_with_one_warning(tmp_path):
    cache = tmp_path / "cache"
    shutil.copytree(cache_dir(), cache, ignore=shutil.ignore_patterns("tmp*"))
    code = """
        import numpy as np, ccik
        robot = ccik.load_robot("octarm")
        m = ccik.make_model(robot, "allen")
        print(repr(float(m.fk(robot.rest_lengths * 1.1)[2, 3])), m.backend)
    """
    first = run_python(code, {"CCIK_CACHE_DIR": str(cache)}, tmp_path)
    assert first.returncode == 0, first.stderr
    damaged = [p for p in cache.glob("ccik_allen_3s_*.so")]
    assert damaged
    for p in damaged:
        p.write_bytes(p.read_bytes()[:100])
    again = run_python(code, {"CCIK_CACHE_DIR": str(cache)}, tmp_path)
    assert again.returncode == 0, again.stderr
    assert again.stdout == first.stdout
    assert again.stderr.count("could not be verified") == 1 and "rebuilt" in again.stderr
    third = run_python(code, {"CCIK_CACHE_DIR": str(cache)}, tmp_path)
    assert third.returncode == 0 and "could not be verified" not in third.stderr


LIBRARY_KINDS = ("ccik_allen_3s_", "ccik_fastcall_", "ccik_batch_")


@needs_cc
@pytest.mark.parametrize("keep", [1000, 4000, 20000])
@pytest.mark.slow
def test_truncated_libraries_of_every_kind_are_rebuilt_without_a_crash(tmp_path, keep):
    """A library cut short (full disk, killed copy) must never be mapped: loading it in-process can
    kill Python with SIGBUS. Each kind is truncated, a fresh process must succeed with one warning each."""
    cache = tmp_path / "cache"
    code = """
        import numpy as np, ccik
        from ccik import batch
        robot = ccik.load_robot("octarm")
        m = ccik.make_model(robot, "allen")
        q = robot.rest_lengths * 1.05
        T, J = m.fk_jacobian(q)
        r = batch.solve_ik(m, T[None, :3, 3], progress=False, workers=1)
        print(m.backend, repr(float(m.fk(q)[2, 3])), repr(float(J.sum())), r.status_names[0])
    """
    first = run_python(code, {"CCIK_CACHE_DIR": str(cache)}, tmp_path)
    assert first.returncode == 0, first.stderr
    assert first.stdout.split()[0] == "compiled+fastcall"
    truncated = []
    for prefix in LIBRARY_KINDS:
        (lib,) = cache.glob(prefix + "*.so")
        data = lib.read_bytes()
        lib.write_bytes(data[:keep if keep < len(data) else len(data) // 2])
        truncated.append(lib)
    again = run_python(code, {"CCIK_CACHE_DIR": str(cache)}, tmp_path)
    assert again.returncode == 0, (again.returncode, again.stderr)  # -7 would be SIGBUS
    assert again.stdout == first.stdout
    assert again.stderr.count("could not be verified") == len(LIBRARY_KINDS), again.stderr
    for lib in truncated:
        assert again.stderr.count(str(lib)) == 1
    third = run_python(code, {"CCIK_CACHE_DIR": str(cache)}, tmp_path)
    assert third.returncode == 0 and "could not be verified" not in third.stderr and third.stdout == first.stdout


@needs_cc
def test_library_with_same_size_but_other_bytes_or_no_record_is_rebuilt(tmp_path, monkeypatch):
    import ctypes

    from ccik.compiled import _damaged, build_shared_library

    cache = tmp_path / "cache"
    source = "int ccik_answer(void) { return 42; }\n"
    monkeypatch.setenv("CCIK_CACHE_DIR", str(cache))
    lib = build_shared_library(source, "ccik_probe")
    sidecar = lib.with_name(lib.name + ".sha256.json")
    assert sidecar.exists()
    flipped = bytearray(lib.read_bytes())
    flipped[len(flipped) // 2] ^= 0xFF
    lib.write_bytes(bytes(flipped))
    with pytest.warns(RuntimeWarning, match="SHA-256 differs"):
        assert build_shared_library(source, "ccik_probe") == lib
    assert lib.read_bytes() != bytes(flipped) and _damaged(lib) is None
    assert ctypes.CDLL(str(lib)).ccik_answer() == 42
    # a cache written by an older ccik has no record: rebuilt, quietly (nothing was damaged)
    sidecar.unlink()
    # a new file, not a write into the one this process has mapped (that would corrupt its pages)
    (tmp_path / "older.so").write_bytes(bytes(flipped))
    os.replace(tmp_path / "older.so", lib)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        build_shared_library(source, "ccik_probe")
    assert sidecar.exists() and _damaged(lib) is None and lib.read_bytes() != bytes(flipped)


@pytest.mark.slow
@needs_cc
def test_fastcall_can_be_switched_off(tmp_path):
    code = """
        import ccik
        robot = ccik.load_robot("octarm")
        m = ccik.make_model(robot, "allen")
        print(m.backend, repr(m.fk_jacobian(robot.rest_lengths * 1.1)[1].sum()))
    """
    on = run_python(code, {}, tmp_path)
    off = run_python(code, {"CCIK_NO_FASTCALL": "1"}, tmp_path)
    assert on.stdout.split()[0] == "compiled+fastcall" and off.stdout.split()[0] == "compiled"
    assert on.stdout.split()[1] == off.stdout.split()[1]


def test_bench_rows_stay_aligned_for_long_labels():
    stats = {"median": 1e-6, "p5": 1e-6, "p95": 2e-6, "p99": 3e-6}
    head = header()
    col = head.index("median") + len("median")
    short = format_row("short", stats)
    long = format_row("x" * (LABEL_WIDTH + 20), stats, baseline=stats)
    number_line = long.splitlines()[-1]
    assert short.index("1.000") + len("1.000") == col
    assert number_line.index("1.000") + len("1.000") == col


@needs_cc
def test_fast_methods_pass_other_calls_to_the_checked_path(octarm, monkeypatch):
    # options given to fk / fk_jacobian (for example by the input validation) reach the checked path
    seen = []
    monkeypatch.setattr(Model, "_fk_checked", lambda self, q, **kw: seen.append(kw) or "checked")
    allen = ccik.make_model(octarm, "allen")  # binds its fallbacks at construction
    q = allen.robot.rest_lengths * 1.05
    # a flag the C path does not read as exactly True or False
    assert allen.fk(q, allow_outside_limits=1) == "checked" and seen == [{"allow_outside_limits": 1}]
    assert isinstance(allen.fk(q), np.ndarray)  # the plain call stays on the fast path
    assert isinstance(allen.fk(q, allow_outside_limits=True), np.ndarray)  # and so does an exact bool
    assert allen.fk(q * 2) == "checked" and len(seen) == 2  # outside the limits: the checked path decides
    with pytest.raises(TypeError):
        allen.fk()


@needs_cc
def test_a_verified_driver_library_loads_without_its_core_object(tmp_path, monkeypatch):
    """The stage driver's libraries link one cached object (the solver and driver C): it is
    compiled only when a library has to be, so deleting it (a cache that cannot be written, or
    cleaned) leaves a built controller loadable; a library built later compiles it again."""
    from ccik.control import ResolvedRateController

    monkeypatch.setenv("CCIK_CACHE_DIR", str(tmp_path))
    model = ccik.make_model(ccik.load_robot("tdcr2"), "allen")
    q = model.robot.rest_lengths.copy()
    target = model.fk(q)[:3, 3] + np.array([0.002, 0.0, 0.0])
    first = ResolvedRateController(model, 0.01).step(q, target)
    (obj,) = tmp_path.glob("ccik_stages_core_*.o")
    obj.unlink()
    (tmp_path / (obj.name + ".sha256.json")).unlink()
    again = ResolvedRateController(model, 0.01).step(q, target)
    assert np.array_equal(again.q_next, first.q_next) and again.status == first.status == "solved"
    assert not list(tmp_path.glob("ccik_stages_core_*.o"))  # the verified library was enough
    ResolvedRateController(model, 0.01, rest_weight=0.0, tasks=None)  # same structure: nothing to build
    other = ResolvedRateController(ccik.make_model(ccik.load_robot("octarm"), "allen"), 0.01)
    assert other.step(other.robot.rest_lengths * 1.01, other.model.fk(other.robot.rest_lengths * 1.01)[:3, 3]).ok
    assert [p.name for p in tmp_path.glob("ccik_stages_core_*.o")] == [obj.name]  # built again, same key
