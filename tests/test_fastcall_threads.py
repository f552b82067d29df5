"""Threads sharing one Model: every evaluation path gives the serial results."""

import gc
import sys
import threading
import weakref

import numpy as np
import pytest

import ccik
from ccik.model import Model

from test_compiled import needs_cc, run_python


def _configs(model, count, seed=1):
    rng = np.random.default_rng(seed)  # within the limits (fk refuses lengths outside them)
    lo, hi = model.robot.feasible_length_bounds.T
    return [lo + (hi - lo) * rng.uniform(size=model.n_actuators) for _ in range(count)]


def _threaded_mismatches(call, inputs, serial, threads=4, reps=6):
    bad = []
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as possible, to expose shared buffers
    barrier = threading.Barrier(threads)

    def work():
        barrier.wait()
        count = 0
        for _ in range(reps):
            for x, ref in zip(inputs, serial):
                out = call(x)
                out = out if isinstance(out, tuple) else (out,)
                count += not all(np.array_equal(a, b) for a, b in zip(out, ref))
        bad.append(count)

    try:
        ts = [threading.Thread(target=work) for _ in range(threads)]
        for t in ts:
            t.start()
        for t in ts:
            t.join()
    finally:
        sys.setswitchinterval(old)
    return sum(bad)


PATHS = {
    "fast float64 array": lambda m: (m.fk_jacobian, lambda q: q),
    "checked, Python list": lambda m: (m.fk_jacobian, lambda q: list(q)),
    "checked fk, Python list": lambda m: (m.fk, lambda q: list(q)),
    "ctypes (as CCIK_NO_FASTCALL)": lambda m: (m._fk_jacobian_checked, lambda q: q),
}


@pytest.mark.parametrize("path", list(PATHS))
def test_threads_sharing_a_model_match_serial_results(octarm, path):
    model = ccik.make_model(octarm, "allen")
    call, convert = PATHS[path](model)
    qs = _configs(model, 60)
    inputs = [convert(q) for q in qs]
    serial = [(lambda o: o if isinstance(o, tuple) else (o,))(call(x)) for x in inputs]
    # the serial reference itself against the fallback of an independent model
    other = ccik.make_model(octarm, "allen")
    for q, ref in zip(qs, serial):
        assert np.allclose(ref[0], other.fk(q.copy()), rtol=0, atol=1e-12)
    assert _threaded_mismatches(call, inputs, serial) == 0


def test_threads_sharing_a_virtual_machine_model(octarm):
    model = Model(octarm, ccik.make_model(octarm, "allen").kind, compiled=False)
    qs = _configs(model, 30)
    serial = [model.fk_jacobian(q) for q in qs]
    assert _threaded_mismatches(model.fk_jacobian, qs, serial, reps=3) == 0


@pytest.mark.slow
@needs_cc
def test_threads_on_the_ctypes_path_in_a_process_without_fastcall(tmp_path):
    proc = run_python("""
        import sys, threading, numpy as np, ccik
        sys.setswitchinterval(1e-6)
        m = ccik.make_model(ccik.load_robot("octarm"), "allen")
        assert m.backend == "compiled", m.backend
        rng = np.random.default_rng(1)
        lo, hi = m.robot.feasible_length_bounds.T  # within the limits
        qs = [lo + (hi - lo) * rng.uniform(size=9) for _ in range(100)]
        serial = [m.fk_jacobian(q) for q in qs]
        bad = []
        def work():
            bad.append(sum(not (np.array_equal(T, s[0]) and np.array_equal(J, s[1]))
                           for _ in range(5) for q, s in zip(qs, serial) for T, J in [m.fk_jacobian(q)]))
        ts = [threading.Thread(target=work) for _ in range(4)]
        [t.start() for t in ts]; [t.join() for t in ts]
        print("mismatches", sum(bad))
    """, {"CCIK_NO_FASTCALL": "1"}, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["mismatches", "0"]


@pytest.mark.slow
@needs_cc
def test_fk_of_a_model_that_is_gone_still_evaluates_or_raises_cleanly(tmp_path):
    proc = run_python("""
        import gc, numpy as np, ccik
        r = ccik.load_robot("octarm")
        print(repr(float(ccik.make_model(r, "allen").fk([0.3] * 9)[2, 3])))
        try:
            ccik.make_model(r, "allen").fk([0.3] * 8)
        except ValueError as e:
            print("ValueError", "actuator_lengths" in str(e))
        fk = ccik.make_model(r, "allen").fk
        fkj = ccik.make_model(r, "allen").fk_jacobian
        gc.collect()
        print(repr(float(fk(list(r.rest_lengths))[2, 3])), repr(float(fkj(list(r.rest_lengths))[1].sum())))
        print(ccik.make_model(r, "allen").backend)
    """, {}, tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    ref = ccik.make_model(ccik.load_robot("octarm"), "allen")
    assert float(lines[0]) == float(ref.fk(np.full(9, 0.3))[2, 3])
    assert lines[1] == "ValueError True"
    a, b = map(float, lines[2].split())
    T, J = ref.fk_jacobian(ref.robot.rest_lengths)
    assert a == float(T[2, 3]) and b == float(J.sum())
    assert lines[3] == "compiled+fastcall"


@pytest.mark.slow
def test_dropped_models_are_collected(octarm):
    model = ccik.make_model(octarm, "allen")
    probe = weakref.ref(model)
    del model
    gc.collect()
    assert probe() is None  # the model ↔ evaluator cycle does not leak
