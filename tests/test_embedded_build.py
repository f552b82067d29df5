"""Generated C folders in a firmware build: the source list links as is, prefixed folders share one
program, strict warnings are clean, and the Makefile cross-builds. Tools that are missing (a C
compiler, clang, arm-none-eabi-gcc) skip their tests with the reason."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

import ccik
from ccik import codegen
from ccik.compiled import compiler

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler (cc/gcc) on PATH: codegen needs one")

# (robot, what, precision): the folders an embedded user builds.
FOLDERS = {
    "octarm-double": ("octarm", "fk,jacobian,ik,controller", "double"),
    "octarm-float": ("octarm", "fk,jacobian,ik,controller", "float"),
    "tdcr2-double": ("tdcr2", "fk,jacobian,ik,controller", "double"),
    "tdcr2-float": ("tdcr2", "fk,jacobian,ik,controller", "float"),
    # four routed tendons per section: the general equality rows in the IK and the controller
    "tdcr4-double": ("tdcr4", "fk,jacobian,ik,controller", "double"),
    "tdcr4-float": ("tdcr4", "fk,jacobian,ik,controller", "float"),
}


@pytest.fixture(scope="module")
def folders(octarm, tdcr2, tmp_path_factory):
    robots = {"octarm": octarm, "tdcr2": tdcr2, "tdcr4": ccik.load_robot("tdcr4")}
    out = {}
    for key, (robot, what, precision) in FOLDERS.items():
        path = tmp_path_factory.mktemp(key)
        codegen.generate(ccik.make_model(robots[robot], "allen"), path, what=what, precision=precision)
        out[key] = path
    return out


def _run(cmd, cwd):
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, shell=isinstance(cmd, str))
    assert proc.returncode == 0, f"{cmd} in {cwd} failed:\n{proc.stderr[-3000:]}"
    return proc


def _c_files(folder: Path, with_main: bool = True) -> list[str]:
    return sorted(p.name for p in folder.glob("*.c") if with_main or p.name != "main.c")


@pytest.mark.slow
@pytest.mark.parametrize("key", sorted(FOLDERS))
def test_every_c_file_compiles_once_and_links(folders, key):
    folder = folders[key]
    for name in _c_files(folder):
        text = (folder / name).read_text()
        assert not re.search(r'#\s*include\s*"[^"]*\.c"', text), f"{name} includes a .c file"
    cc = compiler()
    _run(f"{cc} -std=c99 -O2 *.c -lm -o prog", folder)           # the README's one-liner
    assert subprocess.run([str(folder / "prog")], capture_output=True, timeout=60).returncode == 0
    # Without main.c: a library whose every reference is resolved (libm aside).
    _run([cc, "-std=c99", "-O2", "-fPIC", "-shared", "-Wl,--no-undefined", *_c_files(folder, False),
          "-lm", "-o", "libtest.so"], folder)


# --- name prefix ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def prefixed(octarm, tdcr2, tmp_path_factory):
    """octarm and tdcr2 folders with the IK and controller, prefixed octarm_ and tdcr2_."""
    out = {}
    for name, robot in (("octarm", octarm), ("tdcr2", tdcr2)):
        path = tmp_path_factory.mktemp(f"prefix_{name}")
        codegen.generate(ccik.make_model(robot, "allen"), path, what="fk,jacobian,ik,controller", prefix=name)
        out[name] = path
    return out


@pytest.mark.slow
def test_two_prefixed_folders_link_into_one_program_matching_python(prefixed, octarm, tdcr2, tmp_path):
    import numpy as np

    from conftest import random_lengths

    rng = np.random.default_rng(7)
    q = {"octarm": random_lengths(octarm, 1, rng)[0], "tdcr2": random_lengths(tdcr2, 1, rng)[0]}
    lines = ['#include <stdio.h>', '#include "octarm.h"', '#include "tdcr2.h"', "int main(void) {"]
    for name in ("octarm", "tdcr2"):
        vals = ", ".join(repr(float(v)) for v in q[name])
        lines += [f"  {{ static const {name}_real q[{name.upper()}_NQ] = {{{vals}}}; {name}_real T[16]; int k;",
                  f"    if ({name}_fk(q, T) != 0) return 1;",
                  '    for (k = 0; k < 16; ++k) printf("%.17g\\n", T[k]); }']
    lines += ["  return 0;", "}"]
    (tmp_path / "main.c").write_text("\n".join(lines) + "\n")
    sources = [str(p) for name in prefixed for p in sorted(prefixed[name].glob(f"{name}-*.c"))]
    cc = compiler()
    _run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-I", str(prefixed["octarm"]),
          "-I", str(prefixed["tdcr2"]), "main.c", *sources, "-lm", "-o", "both"], tmp_path)
    out = np.array(_run([str(tmp_path / "both")], tmp_path).stdout.split(), dtype=float)
    for k, (name, robot) in enumerate((("octarm", octarm), ("tdcr2", tdcr2))):
        T_py = ccik.make_model(robot, "allen").fk(q[name], allow_outside_limits=True)
        np.testing.assert_allclose(out[16 * k:16 * (k + 1)].reshape(4, 4), T_py, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_prefixed_folder_exports_only_prefixed_symbols(prefixed):
    cc, nm = compiler(), shutil.which("nm")
    if nm is None:
        pytest.skip("no nm on PATH")
    folder = prefixed["tdcr2"]
    names = sorted(p.name for p in folder.iterdir())
    assert "tdcr2.h" in names and not [n for n in names if n.startswith("ccik") and n != "ccik_codegen.json"]
    for src in _c_files(folder, with_main=False):
        _run([cc, "-std=c99", "-O2", "-c", src, "-o", src[:-2] + ".o"], folder)
        syms = _run([nm, "-g", "--defined-only", "-P", src[:-2] + ".o"], folder).stdout.split("\n")
        exported = [s.split()[0] for s in syms if s.strip()]
        assert exported and all(s.startswith("tdcr2_") for s in exported), (src, exported)
    header = (folder / "tdcr2.h").read_text()
    assert "#define TDCR2_NQ 6" in header and "tdcr2_real" in header and not re.search(r"\bccik_|\bCCIK_", header)


@pytest.mark.slow
def test_prefixed_folder_loads_and_matches_python(prefixed, tdcr2):
    import numpy as np

    q = tdcr2.rest_lengths + np.tile([0.001, -0.0005, -0.0005], 2)  # bent, length sums kept
    lib = codegen.load(prefixed["tdcr2"])
    np.testing.assert_allclose(lib.fk(q), ccik.make_model(tdcr2, "allen").fk(q), atol=1e-12, rtol=0)


@pytest.mark.parametrize("bad", ["", "1arm", "arm-1", "_arm", "arm_", "a__b", "int", "x" * 25, 3])
def test_generate_rejects_a_prefix_that_is_not_a_c_identifier(octarm, tmp_path, bad):
    with pytest.raises(ValueError, match="prefix must be a C identifier"):
        codegen.generate(ccik.make_model(octarm, "allen"), tmp_path / "out", prefix=bad)
    assert not (tmp_path / "out").exists()


# --- strict warnings -----------------------------------------------------------------------

STRICT = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wsign-conversion",
          "-Wdouble-promotion", "-Wshadow", "-Werror"]


@pytest.mark.slow
@pytest.mark.parametrize("cc_name", ["gcc", "clang"])
@pytest.mark.parametrize("key", sorted(FOLDERS))
def test_every_file_is_clean_under_strict_warnings(folders, key, cc_name):
    cc = shutil.which(cc_name)
    if cc is None:
        pytest.skip(f"{cc_name} not on PATH (Debian package: {cc_name})")
    folder = folders[key]
    for src in _c_files(folder):  # main.c included: users copy it
        _run([cc, *STRICT, "-c", src, "-o", "strict.o"], folder)


# --- Cortex-M cross build ------------------------------------------------------------------

ARM_CC = shutil.which("arm-none-eabi-gcc")
M4F = "-mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16"
needs_arm = pytest.mark.skipif(ARM_CC is None, reason="arm-none-eabi-gcc not on PATH (Debian packages: "
                                                       "gcc-arm-none-eabi libnewlib-arm-none-eabi)")


def _undefined(obj: Path) -> set[str]:
    nm = shutil.which("arm-none-eabi-nm") or "nm"
    out = subprocess.run([nm, "-u", "-P", str(obj)], capture_output=True, text=True, check=True).stdout
    return {line.split()[0] for line in out.splitlines() if line.strip()}


@pytest.mark.slow
@needs_arm
@pytest.mark.parametrize("key", ["octarm-float", "tdcr2-float", "tdcr4-float"])
def test_float_folder_and_its_example_call_no_software_double_on_an_m4f(folders, key):
    folder = folders[key]
    for src in _c_files(folder):
        obj = folder / (src[:-2] + ".arm.o")
        _run([ARM_CC, *STRICT, "-Os", *M4F.split(), "-c", src, "-o", obj.name], folder)
        soft = sorted(s for s in _undefined(obj) if s.startswith("__aeabi_d") or s in
                      {"sqrt", "sin", "cos", "atan2", "pow", "exp", "log", "__aeabi_f2d", "__aeabi_d2f"})
        assert not soft, f"{src} calls double precision: {soft}"


def _copy(folder: Path, dest: Path) -> Path:
    shutil.copytree(folder, dest, ignore=shutil.ignore_patterns(".build", "*.o", "*.so", "prog", "strict.o"))
    return dest


@pytest.mark.slow
@needs_arm
@pytest.mark.skipif(shutil.which("make") is None, reason="no make on PATH")
def test_makefile_cross_builds_the_library_with_the_toolchains_ar(folders, tmp_path):
    folder = _copy(folders["octarm-float"], tmp_path / "m4")
    arch = f"ARCH_FLAGS={M4F}"
    proc = _run(["make", "CC=arm-none-eabi-gcc", arch, "CFLAGS=-Os", "lib"], folder)
    assert "-Wconversion" in proc.stdout and "-mfpu=fpv4-sp-d16" in proc.stdout  # warnings kept beside ARCH_FLAGS
    assert "arm-none-eabi-ar rcs" in proc.stdout and not (folder / "example").exists()
    head = subprocess.run(["arm-none-eabi-objdump", "-f", "ccik_model.o"], cwd=folder, capture_output=True,
                          text=True).stdout
    assert "arm" in head
    # make AR=... wins over the derived one.
    _run(["make", "clean"], folder)
    bad = subprocess.run(["make", "CC=arm-none-eabi-gcc", arch, "AR=false", "lib"], cwd=folder,
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "false rcs" in bad.stdout


@pytest.mark.skipif(shutil.which("make") is None or shutil.which("sed") is None, reason="no make or sed on PATH")
@pytest.mark.parametrize("cc,tools,ar", [
    ("arm-none-eabi-gcc-12", ["arm-none-eabi-ar"], "arm-none-eabi-ar"),
    ("arm-none-eabi-gcc", ["arm-none-eabi-ar"], "arm-none-eabi-ar"),
    ("gcc-12", ["gcc-ar-12"], "gcc-ar-12"),
    ("clang-17", ["llvm-ar-17"], "llvm-ar-17"),
    ("clang", ["llvm-ar"], "llvm-ar"),
    ("BIN/riscv64-unknown-elf-gcc-13.2", ["riscv64-unknown-elf-ar"], "BIN/riscv64-unknown-elf-ar"),
    ("clang-99", [], "ar"),            # no matching archiver on PATH: the host's
    ("cc", ["llvm-ar"], "ar"),
])
def test_makefile_takes_the_archiver_of_a_versioned_compiler(tmp_path, cc, tools, ar):
    """AR follows CC's tool chain, versioned names included, when that archiver exists."""
    folder = tmp_path / "gen"
    codegen.generate(ccik.make_model(ccik.load_robot("tdcr2"), "allen"), folder, what="fk")
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in tools:  # stand-ins: make -n only looks them up
        (bin_dir / tool).write_text("#!/bin/sh\nexit 0\n")
        (bin_dir / tool).chmod(0o755)
    env = {"PATH": f"{bin_dir}:/usr/bin:/bin", "HOME": str(tmp_path)}
    cc = cc.replace("BIN", str(bin_dir))
    proc = subprocess.run(["make", "-n", f"CC={cc}", "lib"], cwd=folder, capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    line = next(x for x in proc.stdout.splitlines() if " rcs " in x)
    assert line.split()[0] == ar.replace("BIN", str(bin_dir)), line


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("make") is None, reason="no make on PATH")
def test_makefile_host_build_keeps_the_warnings_when_cflags_is_set(folders, tmp_path):
    folder = _copy(folders["tdcr2-double"], tmp_path / "host")
    proc = _run(["make", "CFLAGS=-O1", "run"], folder)
    assert "-Werror" in proc.stdout and "-Wsign-conversion" in proc.stdout and "-O1" in proc.stdout
    assert "max tip error after 1 s" in proc.stdout


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("cmake") is None, reason="no cmake on PATH")
def test_cmake_exports_a_library_target_that_a_program_links(prefixed, tmp_path):
    lib_dir = prefixed["octarm"]
    app = tmp_path / "app"
    app.mkdir()
    (app / "CMakeLists.txt").write_text(
        "cmake_minimum_required(VERSION 3.13)\nproject(app C)\n"
        f'add_subdirectory("{lib_dir.as_posix()}" octarm_build)\n'
        "add_executable(app app.c)\ntarget_link_libraries(app PRIVATE octarm::octarm)\n")
    (app / "app.c").write_text('#include "octarm.h"\nint main(void) { octarm_real T[16];\n'
                               "  return octarm_fk(octarm_rest_lengths, T) != 0; }\n")
    _run(["cmake", "-S", ".", "-B", "build", "-DOCTARM_STRICT_WARNINGS=ON"], app)
    _run(["cmake", "--build", "build"], app)
    assert subprocess.run([str(app / "build" / "app")], timeout=30).returncode == 0


# --- float IK ------------------------------------------------------------------------------

@pytest.mark.slow
def test_float_ik_reaches_position_targets_within_1e4_m(octarm, tmp_path):
    """The IK in single precision (API in ccik_real): targets are tips of random in-limit
    configurations (double Python FK); the solution's tip, by the double Python FK, is checked."""
    import numpy as np

    from conftest import random_lengths

    model = ccik.make_model(octarm, "allen")
    folder = tmp_path / "ikf"
    codegen.generate(model, folder, what="fk,jacobian,ik", precision="float")
    header = (folder / "ccik.h").read_text()
    assert "int ccik_ik_solve_position(const ccik_real p[3]" in header
    rng = np.random.default_rng(3)
    Q = random_lengths(octarm, 8, rng, margin=0.002)
    P = np.array([model.fk(q)[:3, 3] for q in Q])
    rows = ",\n".join("{" + ", ".join(f"(ccik_real){float(v)!r}" for v in p) + "}" for p in P)
    (folder / "ikmain.c").write_text(
        '#include <stdio.h>\n#include "ccik.h"\n'
        f"static const ccik_real P[{len(P)}][3] = {{{rows}}};\n"
        "int main(void) { static ccik_ik_workspace ws; ccik_ik_info info; ccik_real q[CCIK_NQ]; int i, k;\n"
        f"  for (i = 0; i < {len(P)}; ++i) {{ int rc = ccik_ik_solve_position(P[i], NULL, q, &info, &ws);\n"
        '    printf("%d", rc); for (k = 0; k < CCIK_NQ; ++k) printf(" %.9g", (double)q[k]); printf("\\n"); }\n'
        "  return 0; }\n")
    srcs = [s for s in _c_files(folder) if s != "main.c"]
    _run([compiler(), *STRICT, "-I.", *srcs, "-lm", "-o", "ikf"], folder)
    out = _run([str(folder / "ikf")], folder).stdout.splitlines()
    assert len(out) == len(P)
    for line, p in zip(out, P):
        rc, *q = line.split()
        assert rc == "0", line
        q = np.array(q, dtype=float)
        lo, hi = octarm.feasible_length_bounds.T
        assert np.all(q >= lo - 1e-6) and np.all(q <= hi + 1e-6)
        assert np.linalg.norm(model.fk(q, allow_outside_limits=True)[:3, 3] - p) <= 1e-4


@pytest.mark.slow
def test_float_controller_step_stays_within_the_documented_bounds_of_double(octarm, tmp_path):
    """The README's float accuracy of ccik_controller_step, against the same C step in double
    (octarm, 60 random in-limit q rounded to float, targets 2 mm away): position steps q_next
    within 1e-5 m and the tip within 1e-5 m; steps with an orientation reference q_next within
    2e-3 m, the tip within 1e-4 m."""
    import numpy as np

    from conftest import random_lengths

    model = ccik.make_model(octarm, "allen")
    codegen.generate(model, tmp_path, what="fk,jacobian,controller")
    cd = codegen.load(tmp_path, real="double").controller(0.01)
    cf = codegen.load(tmp_path, real="float").controller(0.01)
    rng = np.random.default_rng(1)
    worst = {"position": [0.0, 0.0], "pose": [0.0, 0.0]}
    for q in random_lengths(octarm, 60, rng, margin=0.003):
        q = q.astype(np.float32).astype(float)
        T = model.fk(q)
        p = T[:3, 3] + rng.normal(0, 2e-3, 3)
        for kind, kw in (("position", {}), ("pose", {"orientation": T[:3, :3]})):
            sd, sf = cd.step(q, p, **kw), cf.step(q, p, **kw)
            assert sd.status == sf.status == "solved"
            qd, qf = np.asarray(sd.q_next, float), np.asarray(sf.q_next, float)
            tip = np.linalg.norm(model.fk(qd, allow_outside_limits=True)[:3, 3]
                                 - model.fk(qf, allow_outside_limits=True)[:3, 3])
            worst[kind] = [max(worst[kind][0], np.abs(qd - qf).max()), max(worst[kind][1], tip)]
    assert worst["position"][0] <= 1e-5 and worst["position"][1] <= 1e-5, worst
    assert worst["pose"][0] <= 2e-3 and worst["pose"][1] <= 1e-4, worst
