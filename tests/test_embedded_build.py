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

# (robot, what, precision): the folders an embedded user builds. The IK is double only.
FOLDERS = {
    "octarm-double": ("octarm", "fk,jacobian,ik,controller", "double"),
    "octarm-float": ("octarm", "fk,jacobian,controller", "float"),
    "tdcr2-double": ("tdcr2", "fk,jacobian,ik,controller", "double"),
    "tdcr2-float": ("tdcr2", "fk,jacobian,controller", "float"),
}


@pytest.fixture(scope="module")
def folders(octarm, tdcr2, tmp_path_factory):
    robots = {"octarm": octarm, "tdcr2": tdcr2}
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
