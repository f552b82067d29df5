"""Output folders of ccik codegen: never destroy a user's file, never leave stale ones; the
generated README's IK snippet compiles and gives the documented result; examples/04's build
command works."""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys

import numpy as np
import pytest

import ccik
from ccik import codegen
from ccik.cli import main as cli_main
from ccik.codegen.folder import MANIFEST, FolderNotOwnedError, mark_build_dir
from ccik.compiled import compiler
from conftest import ROOT

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler")


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


def test_user_files_are_never_overwritten(allen, tmp_path):
    (tmp_path / "Makefile").write_text("all:\n\techo mine\n")
    (tmp_path / "README.md").write_text("my project\n")
    before = _snapshot(tmp_path)
    with pytest.raises(FolderNotOwnedError, match=r"Makefile.*README\.md|README\.md.*Makefile") as exc:
        codegen.generate(allen, tmp_path)
    assert "\n" not in str(exc.value) and "--force" in str(exc.value)
    assert _snapshot(tmp_path) == before  # nothing written, nothing removed


def test_force_overwrites_collisions_and_keeps_the_rest(allen, tmp_path):
    (tmp_path / "Makefile").write_text("mine\n")
    (tmp_path / "notes.txt").write_text("keep me\n")
    gen = codegen.generate(allen, tmp_path, force=True)
    assert (tmp_path / "notes.txt").read_text() == "keep me\n"
    assert "notes.txt" not in gen.files
    assert (tmp_path / "Makefile").read_text() != "mine\n"
    # notes.txt is still not ccik's: the next run without force refuses, naming it
    with pytest.raises(FolderNotOwnedError, match="notes.txt"):
        codegen.generate(allen, tmp_path)


def test_empty_out_dir_is_refused(allen, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "Makefile").write_text("project makefile\n")
    with pytest.raises(ValueError, match="out_dir"):
        codegen.generate(allen, "")
    assert cli_main(["codegen", "--robot", "octarm", "--out", ""]) != 0
    assert "--out" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["Makefile"]
    assert (tmp_path / "Makefile").read_text() == "project makefile\n"
    # "." is a folder the user named explicitly: still refused, it is not ccik's
    assert cli_main(["codegen", "--robot", "octarm", "--out", "."]) != 0
    assert (tmp_path / "Makefile").read_text() == "project makefile\n"


def test_regenerating_replaces_own_files_and_removes_stale_ones(allen, tmp_path, capsys):
    out = tmp_path / "gen"
    first = codegen.generate(allen, out, what="fk,jacobian,ik,controller")
    assert (out / "ccik_controller.c").exists() and (out / "ccik_ik.c").exists()
    # build products of the folder's Makefile and of load(), as a user would have them
    for name in ("ccik_model.o", "ccik_controller.o", "example"):
        (out / name).write_bytes(b"\x7fELF")
    (out / "libccik.a").write_bytes(b"!<arch>\n")
    mark_build_dir(out / ".build")  # as ccik.codegen.load creates it
    (out / ".build" / "libccik_x.so").write_bytes(b"")
    assert cli_main(["codegen", "--robot", "octarm", "--out", str(out), "--what", "fk"]) == 0
    printed = capsys.readouterr().out
    now = {p.name for p in out.iterdir()}
    expected = {"ccik.h", "ccik_real.h", "ccik_model.c", "main.c", "Makefile", "CMakeLists.txt", "README.md", MANIFEST}
    assert now == expected, now ^ expected
    wrote = re.search(r"^wrote [^:]+: (.*)$", printed, re.M).group(1).split(", ")
    assert set(wrote) == expected  # only ccik's own files, no .o / libccik.a / user files
    assert set(first.files) > expected
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["what"] == ["fk", "jacobian"]
    assert set(manifest["files"]) == expected - {MANIFEST}


def test_a_ccik_file_edited_by_the_user_is_not_overwritten(allen, tmp_path):
    codegen.generate(allen, tmp_path)
    main_c = tmp_path / "main.c"
    main_c.write_text(main_c.read_text() + "\n/* my change */\n")
    edited = main_c.read_text()
    with pytest.raises(FolderNotOwnedError, match="edited.*main.c"):
        codegen.generate(allen, tmp_path)
    assert main_c.read_text() == edited
    codegen.generate(allen, tmp_path, force=True)
    assert "my change" not in main_c.read_text()


def test_folder_from_an_older_manifest_is_recognised(allen, tmp_path):
    codegen.generate(allen, tmp_path, what="fk,jacobian,controller")
    manifest = json.loads((tmp_path / MANIFEST).read_text())
    del manifest["files"]  # as written before the file list existed
    (tmp_path / MANIFEST).write_text(json.dumps(manifest))
    for newer in ("ccik_real.h", "ccik_rr.c", "ccik_rr.h"):  # files that ccik of that time did not write
        (tmp_path / newer).unlink()
    # without hashes, the files users edit are protected: refused, naming them, nothing changed
    before = _snapshot(tmp_path)
    with pytest.raises(FolderNotOwnedError, match="older ccik.*Makefile") as exc:
        codegen.generate(allen, tmp_path, what="fk")
    assert "main.c" in str(exc.value) and "README.md" in str(exc.value) and "\n" not in str(exc.value)
    assert _snapshot(tmp_path) == before
    gen = codegen.generate(allen, tmp_path, what="fk", force=True)
    assert not (tmp_path / "ccik_controller.c").exists()
    assert "ccik_controller.c" in gen.removed


def test_out_dir_that_is_a_file_is_refused(allen, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ValueError, match="not a folder"):
        codegen.generate(allen, f)
    assert f.read_text() == "x"


# --- the generated README's IK snippet (item 14) -------------------------------------------

def _ik_snippet(readme: str) -> str:
    section = readme.split("## Inverse kinematics", 1)[1].split("\n## ", 1)[0]
    blocks, current = [], []
    for line in section.splitlines():
        if line.startswith("    "):
            current.append(line[4:])
        elif current and line.strip():
            blocks.append("\n".join(current))
            current = []
    if current:
        blocks.append("\n".join(current))
    return blocks[0]


HARNESS = """#include <stdio.h>
#include "ccik.h"
int main(void) {
%s
    printf("rc %%d\\n", rc);
    for (int i = 0; i < 3; ++i) printf("p %%.17g\\n", p[i]);
    for (int i = 0; i < CCIK_NQ; ++i) printf("q %%.17g\\n", q[i]);
    return 0;
}
"""


@needs_cc
@pytest.mark.parametrize("robot_name,model_name", [("octarm", "allen"), ("tdcr2", "jones")])
@pytest.mark.slow
def test_readme_ik_snippet_compiles_and_reaches_its_target(robot_name, model_name, tmp_path):
    robot = ccik.load_robot(robot_name)
    model = ccik.make_model(robot, model_name)
    gen = codegen.generate(model, tmp_path / "gen", what="ik")
    snippet = _ik_snippet((gen.out_dir / "README.md").read_text())
    assert "ccik_ik_solve_position" in snippet
    main = tmp_path / "snippet.c"
    main.write_text(HARNESS % snippet)
    sources = [str(gen.out_dir / s) for s in gen.sources]
    exe = tmp_path / "snippet"
    cc = subprocess.run([compiler(), "-std=c99", "-O1", "-Wall", "-Werror", "-I", str(gen.out_dir), str(main),
                         *sources, "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert cc.returncode == 0, cc.stderr[-2000:]
    out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60).stdout
    rc = int(re.search(r"^rc (-?\d+)$", out, re.M).group(1))
    p = np.array([float(v) for v in re.findall(r"^p (\S+)$", out, re.M)])
    q = np.array([float(v) for v in re.findall(r"^q (\S+)$", out, re.M)])
    assert rc == 0  # the README: "rc is 0 and info.position_error is below 1e-6 m"
    # independent check: the Python model's FK at the C solution
    assert np.linalg.norm(model.fk(q)[:3, 3] - p) < 1e-6
    b = robot.feasible_length_bounds
    assert np.all(q >= b[:, 0] - 1e-12) and np.all(q <= b[:, 1] + 1e-12)
    A, rhs = robot.sum_constraints()
    if A.shape[0]:
        assert np.max(np.abs(A @ q - rhs)) < 1e-12
    # and the Python binding of the same folder gives the same answer
    if model_name == "allen":
        r = codegen.load(gen.out_dir).ik().solve(p)
        assert r.success and np.linalg.norm(model.fk(r.q)[:3, 3] - p) < 1e-6


# --- examples/04 (item 16) ----------------------------------------------------------------

@needs_cc
@pytest.mark.skipif(subprocess.run(["which", "make"], capture_output=True).returncode != 0, reason="no make")
@pytest.mark.slow
def test_example_04_prints_a_build_command_that_works(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "CCIK_EXAMPLE_OUT": str(tmp_path / "with space")}
    run = subprocess.run([sys.executable, str(ROOT / "examples" / "04_embedded_codegen.py")], cwd=ROOT,
                         capture_output=True, text=True, env=env, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    command = re.search(r"^build it yourself: (.*)$", run.stdout, re.M).group(1)
    built = subprocess.run(command, shell=True, capture_output=True, text=True, timeout=300)
    assert built.returncode == 0, built.stderr[-2000:]
    assert "make" in shlex.split(command)[0]


def test_readme_names_flags_that_exist(capsys):
    readme = (ROOT / "README.md").read_text()
    for command, flag in (("codegen", "--force"), ("ik", "--q0")):
        assert f"`ccik {command} " in readme and flag in readme
        with pytest.raises(SystemExit) as exc:
            cli_main([command, "--help"])
        assert exc.value.code == 0
        assert flag in capsys.readouterr().out
    assert "ccik.ik.nearest_rotation" in readme
    from ccik.ik import nearest_rotation  # noqa: F401


# --- build products are removed only when they really are ccik's (tester items 3-5) ---------

def test_user_folders_named_like_build_products_are_never_deleted(allen, tmp_path):
    out = tmp_path / "gen"
    codegen.generate(allen, out)
    (out / "example").mkdir()
    (out / "example" / "data.csv").write_text("mine\n")
    (out / ".build").mkdir()  # not created by load(): no marker
    (out / ".build" / "notes").write_text("mine\n")
    (out / "libccik.a").write_text("not an archive\n")
    (out / "ccik_model.o").write_text("my text\n")
    for force in (False, True):
        if not force:
            with pytest.raises(FolderNotOwnedError, match="example"):
                codegen.generate(allen, out)
        else:
            codegen.generate(allen, out, force=True)
        assert (out / "example" / "data.csv").read_text() == "mine\n"
        assert (out / ".build" / "notes").read_text() == "mine\n"
        assert (out / "libccik.a").read_text() == "not an archive\n"
        assert (out / "ccik_model.o").read_text() == "my text\n"


def test_marked_build_folder_with_a_user_file_is_kept(allen, tmp_path):
    out = tmp_path / "gen"
    codegen.generate(allen, out)
    mark_build_dir(out / ".build")
    (out / ".build" / "libccik_0123.so").write_bytes(b"\x7fELF")
    (out / ".build" / "my notes.txt").write_text("mine\n")
    with pytest.raises(FolderNotOwnedError, match=r"\.build"):
        codegen.generate(allen, out)
    codegen.generate(allen, out, force=True)
    assert (out / ".build" / "my notes.txt").read_text() == "mine\n"


@needs_cc
def test_build_folder_of_load_is_removed_on_regeneration(allen, tmp_path):
    out = tmp_path / "gen"
    codegen.generate(allen, out)
    codegen.load(out)  # compiles into out/.build
    assert (out / ".build").is_dir()
    gen = codegen.generate(allen, out)
    assert ".build" in gen.removed and not (out / ".build").exists()


@pytest.mark.parametrize("files", ["missing", [], [1], None, "Makefile", ["Makefile"], {"Makefile": 3},
                                   {"Makefile": "x" * 64, "../up": "y" * 64}])
def test_malformed_manifest_is_foreign(allen, tmp_path, files):
    (tmp_path / "Makefile").write_text("mine\n")
    manifest = {"generator": "ccik.codegen"}
    if files != "missing":
        manifest["files"] = files
    (tmp_path / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(FolderNotOwnedError, match="Makefile"):
        codegen.generate(allen, tmp_path)
    assert (tmp_path / "Makefile").read_text() == "mine\n"


def test_force_with_a_folder_at_a_file_name_writes_nothing(allen, tmp_path):
    out = tmp_path / "gen"
    codegen.generate(allen, out, what="fk,jacobian")
    before = _snapshot(out)
    (out / "ccik_ik.c").mkdir()
    with pytest.raises(FolderNotOwnedError, match="ccik_ik.c.*folder"):
        codegen.generate(allen, out, what="fk,jacobian,ik", force=True)
    assert _snapshot(out) == before  # no partial write, manifest unchanged
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".ccik-tmp")) == []
    assert (out / "ccik_ik.c").is_dir()


@pytest.mark.parametrize("link", ["hard", "symbolic"])
def test_no_write_follows_a_link_at_any_name_in_the_folder(allen, tmp_path, link):
    """Links at a product's name or at any temporary name ccik could use: the linked file keeps
    its bytes, with and without force."""
    out = tmp_path / "gen"
    codegen.generate(allen, out, what="fk,jacobian")
    precious = tmp_path / "precious.txt"
    precious.write_text("precious\n")
    names = [".main.c.ccik-tmp", ".ccik-tmp-abcd1234.tmp", "main.c"]
    for name in names:
        (out / name).unlink(missing_ok=True)
        if link == "hard":
            (out / name).hardlink_to(precious)
        else:
            (out / name).symlink_to(precious)
    for force in (False, True):
        try:
            codegen.generate(allen, out, what="fk,jacobian", force=force)
        except FolderNotOwnedError:
            pass
        assert precious.read_text() == "precious\n"
    assert not (out / "main.c").is_symlink() and (out / "main.c").read_text() != "precious\n"


# --- CLI messages (tester items 6, 7, 13) ------------------------------------------------------

def test_printed_build_command_is_shell_quoted(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli_main(["codegen", "--robot", "octarm", "--out", "sp ace"]) == 0
    line = [x for x in capsys.readouterr().out.splitlines() if x.startswith("build and run")][0]
    cmd = shlex.split(line.split(": ", 1)[1])
    assert cmd == ["make", "-C", "sp ace", "run"]


@pytest.mark.parametrize("case", ["dangling", "file/sub", "/proc/nope"])
def test_bad_out_dirs_get_one_line_messages(tmp_path, capsys, monkeypatch, case):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "dangling").symlink_to("nowhere")
    (tmp_path / "file").write_text("x")
    assert cli_main(["codegen", "--robot", "octarm", "--out", case]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Errno" not in err and case in err, err
    assert (tmp_path / "file").read_text() == "x" and not (tmp_path / "nowhere").exists()


def test_build_without_make_says_so_before_writing(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PATH", str(tmp_path))  # no make here
    assert cli_main(["codegen", "--robot", "octarm", "--out", "gen", "--build"]) == 1
    err = capsys.readouterr().err
    assert "make" in err and "Errno" not in err and not (tmp_path / "gen").exists()


def test_what_names_the_bad_entry_and_accepts_any_case(allen, tmp_path):
    with pytest.raises(ValueError, match="'IKK'.*fk, jacobian, ik, controller"):
        codegen.generate(allen, tmp_path / "a", what="fk,fk,IKK")
    gen = codegen.generate(allen, tmp_path / "b", what="fk,fk,IK")
    assert gen.what == ("fk", "jacobian", "ik")


@pytest.mark.slow
@needs_cc
@pytest.mark.skipif(shutil.which("make") is None, reason="no make")
@pytest.mark.parametrize("robot_name", ["tdcr2", "octarm"])
def test_example_prints_pressures_only_for_pressure_robots(robot_name, tmp_path):
    robot = ccik.load_robot(robot_name)
    codegen.generate(ccik.make_model(robot, "allen"), tmp_path, what="fk,jacobian,controller")
    run = subprocess.run(["make", "-C", str(tmp_path), "run"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    last = [x for x in run.stdout.splitlines() if x.startswith("max tip error")][-1]
    if robot.has_pressure.any():
        lo, hi = map(float, re.search(r"pressures in \[(\S+), (\S+)\] Pa", last).groups())
        lim = robot.pressure_limits
        assert lim[:, 0].min() - 1e-6 <= lo <= hi <= lim[:, 1].max() + 1e-6 and hi > lo
    else:
        assert "Pa" not in last and "tendon" in last, last


@pytest.mark.slow
def test_no_compiler_warning_is_one_line_without_source(tmp_path):
    env = {**os.environ, "CCIK_NO_COMPILE": "1", "CCIK_CACHE_DIR": str(tmp_path / "cache")}
    for cmd in (["codegen", "--out", str(tmp_path / "gen")], ["ik", "--target", "0.1", "0", "0.7"]):
        out = subprocess.run([sys.executable, "-m", "ccik", *cmd], capture_output=True, text=True, env=env,
                             timeout=600)
        warning = [x for x in out.stderr.splitlines() if "no C compiler" in x]
        assert len(warning) == 1 and warning[0].startswith("ccik: warning: no C compiler"), out.stderr
        assert "return Model" not in out.stderr and ".py:" not in out.stderr, out.stderr


FLOAT_HARNESS = """#include <stdio.h>
#include "ccik.h"
int main(void) {
%s
    int i;
    printf("rc %%d\\n", rc);
    for (i = 0; i < 3; ++i) printf("p %%.9g\\n", (double)p[i]);
    for (i = 0; i < CCIK_NQ; ++i) printf("q %%.9g\\n", (double)q[i]);
    return 0;
}
"""


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("robot_name,model_name", [("octarm", "allen"), ("tdcr2", "jones")])
def test_float_readme_ik_snippet_is_clean_under_the_strict_warnings_and_reaches_its_target(robot_name, model_name,
                                                                                          tmp_path):
    from ccik.codegen.conventions import WARN_CFLAGS

    robot = ccik.load_robot(robot_name)
    model = ccik.make_model(robot, model_name)
    gen = codegen.generate(model, tmp_path / "gen", what="ik", precision="float")
    snippet = _ik_snippet((gen.out_dir / "README.md").read_text())
    main = tmp_path / "snippet.c"
    main.write_text(FLOAT_HARNESS % snippet)
    exe = tmp_path / "snippet"
    cc = subprocess.run([compiler(), *WARN_CFLAGS.split(), "-O1", "-I", str(gen.out_dir), str(main),
                         *[str(gen.out_dir / s) for s in gen.sources], "-o", str(exe), "-lm"],
                        capture_output=True, text=True)
    assert cc.returncode == 0, cc.stderr[-2000:]
    out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60).stdout
    assert int(re.search(r"^rc (-?\d+)$", out, re.M).group(1)) == 0
    p = np.array([float(v) for v in re.findall(r"^p (\S+)$", out, re.M)])
    q = np.array([float(v) for v in re.findall(r"^q (\S+)$", out, re.M)])
    assert np.linalg.norm(model.fk(q, allow_outside_limits=True)[:3, 3] - p) < 1e-4  # the README's float bound
