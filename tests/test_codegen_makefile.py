"""The generated Makefile rebuilds everything when the compiler or a flag changes (its
.build_flags record), checked with real make runs: a float folder switched to double with
`make CPPFLAGS=-DCCIK_REAL=double` recompiles every object, and its example (main.c, compiled
double) then runs against a double library."""

from __future__ import annotations

import shutil
import subprocess

import pytest

import ccik
from ccik.compiled import compiler

needs_make = pytest.mark.skipif(compiler() is None or shutil.which("make") is None, reason="no C compiler or make")


def _make(folder, *args):
    proc = subprocess.run(["make", "-C", str(folder), *args], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return proc.stdout


def _compiled(out: str) -> set[str]:
    """The sources a make run compiled (its `-c X.c` commands)."""
    words = out.split()
    return {words[i + 1] for i, w in enumerate(words[:-1]) if w == "-c"}


@pytest.fixture(scope="module")
def allen():
    return ccik.make_model(ccik.load_robot("octarm"), "allen")


@needs_make
@pytest.mark.slow
def test_a_precision_switch_rebuilds_every_object(allen, tmp_path):
    gen = ccik.codegen.generate(allen, tmp_path / "f", what="controller", precision="float")
    assert _compiled(_make(gen.out_dir, "lib")) == set(gen.sources)
    assert _compiled(_make(gen.out_dir, "lib")) == set()  # nothing changed: nothing rebuilt
    assert _compiled(_make(gen.out_dir, "CPPFLAGS=-DCCIK_REAL=double", "lib")) == set(gen.sources)
    assert _compiled(_make(gen.out_dir, "CPPFLAGS=-DCCIK_REAL=double", "lib")) == set()
    assert _compiled(_make(gen.out_dir, "CFLAGS=-O1 -DUSER='1'", "lib")) == set(gen.sources)  # a quoted flag too
    assert _compiled(_make(gen.out_dir, "CFLAGS=-O1 -DUSER='1'", "lib")) == set()


@needs_make
@pytest.mark.slow
def test_example_after_a_precision_switch_links_a_library_of_its_precision(allen, tmp_path):
    """Float build, then main.c touched and the build switched to double: the example runs
    (exit 0), which it cannot with double main.c on a float library."""
    gen = ccik.codegen.generate(allen, tmp_path / "f", what="controller", precision="float")
    _make(gen.out_dir)
    (gen.out_dir / "main.c").touch()
    out = _make(gen.out_dir, "CPPFLAGS=-DCCIK_REAL=double")
    assert _compiled(out) == set(gen.sources) and "main.c" in out
    run = subprocess.run([str(gen.out_dir / "example")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout[-1000:]


@needs_make
@pytest.mark.slow
def test_build_flags_record_is_removed_on_regeneration_and_by_clean(allen, tmp_path):
    gen = ccik.codegen.generate(allen, tmp_path / "g")
    _make(gen.out_dir, "lib")
    assert (gen.out_dir / ".build_flags").read_text().startswith("ccik-build-flags: ")
    again = ccik.codegen.generate(allen, tmp_path / "g", precision="float")
    assert ".build_flags" in again.removed
    _make(gen.out_dir, "lib")
    _make(gen.out_dir, "clean")
    assert not (gen.out_dir / ".build_flags").exists()


def test_a_user_file_named_build_flags_is_foreign(allen, tmp_path):
    gen = ccik.codegen.generate(allen, tmp_path / "h")
    (gen.out_dir / ".build_flags").write_text("my notes\n")
    with pytest.raises(ccik.codegen.FolderNotOwnedError, match=r"\.build_flags"):
        ccik.codegen.generate(allen, tmp_path / "h")
    assert (gen.out_dir / ".build_flags").read_text() == "my notes\n"
