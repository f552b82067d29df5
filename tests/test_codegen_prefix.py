"""`ccik codegen --prefix`: every text of a prefixed folder carries the prefix, prefixes that would
collide with the C library, the build tools or another folder are refused, and folders whose
prefixes nest (`arm`, `arm_ik`) share one program."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest

import ccik
from ccik import codegen
from ccik.cli import main as cli_main
from ccik.codegen.conventions import COLLIDING_SEGMENTS, check_prefix
from ccik.compiled import compiler

ALL = "fk,jacobian,ik,controller"
# a name of the default prefix left in a prefixed folder's text (the manifest's own name aside)
_UNPREFIXED = re.compile(r"ccik_(?!codegen\.json)|CCIK_|\bccik\.h\b|libccik|ccik::|`ccik`")


@pytest.fixture(scope="module")
def allen(octarm):
    return ccik.make_model(octarm, "allen")


@pytest.mark.parametrize("precision", ["double", "float"])
def test_every_text_of_a_prefixed_folder_uses_the_prefix(allen, tmp_path, precision):
    codegen.generate(allen, tmp_path, what=ALL, precision=precision, prefix="arm")
    left = {p.name: sorted(set(_UNPREFIXED.findall(p.read_text()))) for p in tmp_path.iterdir()
            if p.name != "ccik_codegen.json"}
    assert not {k: v for k, v in left.items() if v}, left
    make = (tmp_path / "Makefile").read_text()
    real = (tmp_path / "arm-real.h").read_text()
    assert "#ifndef ARM_REAL" in real
    if precision == "float":  # the Makefile's precision flag is the macro the header reads
        assert "CPPFLAGS += -DARM_REAL=float" in make
    assert "-DARM_REAL=" in (tmp_path / "README.md").read_text()


@pytest.mark.parametrize("bad", ["m", "c", "math", "errno", "assert", "stdio", "stdlib", "string", "time",
                                 "all", "clean", "help", "install", "test", "lib",
                                 "CCIK", "Ccik", "Arm", "ccik_ik", "arm_fk", "bool",
                                 "strarm", "memo", "isarm", "tool"])
def test_prefixes_that_collide_are_refused_before_anything_is_written(allen, tmp_path, bad):
    with pytest.raises(ValueError, match=r"^prefix "):
        codegen.generate(allen, tmp_path / "out", prefix=bad)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("bad,why", [
    ("rdimon", "librdimon.a"), ("rdimon_nano", "librdimon_nano.a"), ("c_nano", "libc_nano.a"),
    ("ieeefp", "newlib's <ieeefp.h>"), ("reent", "newlib's <reent.h>"), ("main", "STM32Cube"),
    ("arm_math", "CMSIS-DSP's arm_math.h"), ("freertos", "FreeRTOS.h"),
])
def test_prefixes_shadowing_firmware_libraries_and_headers_are_refused_with_the_reason(bad, why):
    """Names an arm-none-eabi (newlib) or STM32Cube/CMSIS build already has: the lists are the
    files of Debian's libnewlib-arm-none-eabi and the headers those projects hold."""
    with pytest.raises(ValueError, match=r"^prefix ") as err:
        check_prefix(bad)
    assert why in str(err.value)


@pytest.mark.parametrize("bad,header", [("bool", "<stdbool.h>"), ("true", "<stdbool.h>"), ("complex", "<complex.h>"),
                                        ("imaginary", "<complex.h>"), ("noreturn", "<stdnoreturn.h>")])
def test_header_macros_are_refused_as_macros_not_as_keywords(bad, header):
    with pytest.raises(ValueError) as err:
        check_prefix(bad)
    msg = str(err.value)
    assert "macro" in msg and header in msg and "not a C keyword" not in msg, msg


@pytest.mark.parametrize("keyword", ["int", "while", "restrict", "inline"])
def test_c_keywords_are_refused_as_keywords(keyword):
    with pytest.raises(ValueError, match="not a C keyword"):
        check_prefix(keyword)


def test_cli_names_the_prefix_option_when_refusing(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli_main(["codegen", "--robot", "octarm", "--out", "gen", "--prefix", "m"]) != 0
    err = capsys.readouterr().err
    assert "--prefix 'm'" in err and "libm.a" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "gen").exists()


def test_colliding_segments_are_those_of_a_full_folder(allen, tmp_path):
    """A segment X of a prefix Q_X collides with folder Q when Q exports both ccik_X_Y and ccik_Y
    (identifiers) or CCIK_X_Y and CCIK_Y (macros, header guards included)."""
    codegen.generate(allen, tmp_path, what=ALL)
    text = "".join(p.read_text() for p in tmp_path.iterdir() if p.suffix in (".c", ".h"))
    found = set()
    for head in ("ccik_", "CCIK_"):
        rest = {m[len(head):] for m in re.findall(rf"\b{head}\w+", text)}
        for name in rest:
            stem, _, tail = name.partition("_")
            if tail in rest:
                found.add(stem.lower())
    assert found == set(COLLIDING_SEGMENTS)


@pytest.mark.slow
@pytest.mark.skipif(compiler() is None, reason="no C compiler (cc/gcc) on PATH")
def test_folders_arm_and_arm_ik_share_one_program_and_one_translation_unit(allen, octarm, tmp_path):
    folders = {}
    for prefix in ("arm", "arm_ik"):
        folders[prefix] = tmp_path / prefix
        codegen.generate(allen, folders[prefix], what=ALL, prefix=prefix)
    names = [set(p.name for p in f.iterdir()) - {"Makefile", "README.md", "CMakeLists.txt", "main.c",
                                                  "ccik_codegen.json"} for f in folders.values()]
    assert not names[0] & names[1]
    rng = np.random.default_rng(3)
    b = octarm.feasible_length_bounds
    q = b[:, 0] + rng.random(octarm.n_actuators) * (b[:, 1] - b[:, 0])
    vals = ", ".join(repr(float(v)) for v in q)
    lines = ['#include <stdio.h>', '#include "arm.h"', '#include "arm_ik.h"', "int main(void) {"]
    for p in ("arm", "arm_ik"):
        lines += [f"  {{ static const {p}_real q[{p.upper()}_NQ] = {{{vals}}}; {p}_real T[16]; int k;",
                  f"    if ({p}_fk(q, T) != 0) return 1;",
                  '    for (k = 0; k < 16; ++k) printf("%.17g\\n", T[k]); }']
    lines += [f"  return (int)sizeof(arm_ik_ik_workspace) > 0 && ARM_NQ == ARM_IK_NQ ? 0 : 2;", "}"]
    (tmp_path / "main.c").write_text("\n".join(lines) + "\n")
    sources = [str(s) for f in folders.values() for s in sorted(f.glob("*-*.c"))]
    cc = compiler()
    proc = subprocess.run([cc, "-std=c99", "-O1", "-Wall", "-Wextra", "-Werror", "-I", str(folders["arm"]), "-I",
                           str(folders["arm_ik"]), "main.c", *sources, "-lm", "-o", "both"], cwd=tmp_path,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = subprocess.run([str(tmp_path / "both")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0
    out = np.array(run.stdout.split(), dtype=float).reshape(2, 4, 4)
    T = allen.fk(q)
    np.testing.assert_allclose(out[0], T, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out[1], T, rtol=0, atol=1e-12)
