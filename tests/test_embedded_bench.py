"""`ccik bench embedded`: the bare-metal Cortex-M4F harness under qemu. Skipped with the reason
when arm-none-eabi-gcc or qemu-system-arm is missing (Debian packages gcc-arm-none-eabi,
libnewlib-arm-none-eabi, qemu-system-arm)."""

from __future__ import annotations

import types

import pytest

import ccik
from ccik.bench import BENCHMARKS, embedded


def test_embedded_is_a_registered_benchmark():
    assert "embedded" in BENCHMARKS


def test_bench_skips_with_the_missing_tools_named(monkeypatch, capsys):
    monkeypatch.setattr(embedded.shutil, "which", lambda name: None)
    result = embedded.run(types.SimpleNamespace(robot=None))
    out = capsys.readouterr().out
    assert "skipped" in result and "arm-none-eabi-gcc" in out and "qemu-system-arm" in out


@pytest.mark.slow
@pytest.mark.skipif(embedded.missing_tools() is not None, reason=str(embedded.missing_tools()))
def test_float_fk_measured_bare_metal_without_software_double(tdcr2, tmp_path):
    rows = embedded.measure(ccik.make_model(tdcr2, "allen"), "float", entries=("fk", "fk_jacobian"), work=tmp_path)
    assert [r.entry for r in rows] == ["fk", "fk_jacobian"]
    for r in rows:
        # 1 instruction = 1 ns (-icount shift=0), SysTick at mps2-an386's 25 MHz: 40 per tick.
        assert 39.5 < r.instructions_per_tick < 40.5
        assert r.status == 0 and not r.soft_double
        assert 0 < r.stack_bytes < 4096 and r.text_bytes > 0 and r.instructions > 50
    fk, fkj = rows
    assert fkj.instructions > fk.instructions and fkj.text_bytes > fk.text_bytes


@pytest.mark.slow
@pytest.mark.skipif(embedded.missing_tools() is not None, reason=str(embedded.missing_tools()))
def test_float_ik_on_an_m4f_is_cheap_converges_and_uses_no_software_double(octarm, tmp_path):
    (row,) = embedded.measure(ccik.make_model(octarm, "allen"), "float", entries=("ik_solve_position",),
                              work=tmp_path)
    assert row.status == 0 and not row.soft_double
    assert row.position_error is not None and row.position_error <= 1e-4
    assert row.instructions <= 300_000


@pytest.mark.slow
@pytest.mark.skipif(embedded.missing_tools() is not None, reason=str(embedded.missing_tools()))
def test_float_ik_converges_on_random_reachable_targets(octarm, tmp_path):
    model = ccik.make_model(octarm, "allen")
    sets = []
    embedded.measure(model, "float", entries=("ik_solve_position",), work=tmp_path, ik_sets=sets)
    (s,) = sets
    targets = embedded.ik_set_targets(model)
    # The targets are tips of in-limit configurations by the double model: exactly reachable.
    assert s.targets == len(targets) == embedded.IK_SET_SIZE
    assert s.converged == s.targets and s.max_position_error <= 1e-5
    assert s.median_instructions <= 300_000 and s.worst_stack_bytes < 4096
