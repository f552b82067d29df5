"""Compiling a generated folder: a shared library for `load`, or an executable (tests, benchmarks).

Builds go to `<folder>/.build/`, named by a hash of the sources and flags, so repeated loads reuse
them and different flag sets (double, float, sanitizers) coexist.
"""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import subprocess
import tempfile
from pathlib import Path

from ..compiled import compiler
from .conventions import STRICT_CFLAGS
from .folder import MANIFEST, mark_build_dir

SANITIZE = ("-fsanitize=address,undefined", "-fno-omit-frame-pointer", "-fno-sanitize-recover=all", "-g")


def _manifest(folder: Path) -> dict:
    return json.loads((folder / MANIFEST).read_text())


def _sources(folder: Path) -> list[Path]:
    return [folder / s for s in _manifest(folder)["sources"]]


def prefix_of(folder) -> str:
    """The folder's name prefix (`ccik` unless generated with another)."""
    return str(_manifest(Path(folder)).get("prefix", "ccik"))


def _digest(paths, flags) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    h.update(" ".join(flags).encode())
    return h.hexdigest()[:16]


def _compile(cmd: list[str], what: str):
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling {what} failed ({shlex.join(cmd[:8])} ...):\n{proc.stderr[-3000:]}")


def require_compiler() -> str:
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set $CC or install cc/gcc)")
    return cc


def build(folder, kind: str = "shared", extra_flags=(), main: str | None = None, real: str | None = None,
          name: str = "ccik", extra_objects=()) -> Path:
    """Compile the folder's sources with the strict flags plus `extra_flags`.

    kind "shared": a .so for ctypes; "exe": an executable from the sources and `main` (C source
    text or a file name in the folder), linked with `extra_objects` (e.g. a benchmark baseline).
    real: "float"/"double" overrides CCIK_REAL (<PREFIX>_REAL in a prefixed folder).
    """
    folder = Path(folder)
    cc = require_compiler()
    flags = shlex.split(STRICT_CFLAGS) + list(extra_flags)
    if real is not None:
        flags.append(f"-D{prefix_of(folder).upper()}_REAL={real}")
    sources = _sources(folder)
    with tempfile.TemporaryDirectory() as tmp:
        extra_src = []
        if kind == "exe":
            if main is None:
                raise ValueError("main is required for kind='exe'")
            is_file = "\n" not in main and len(main) < 256 and (folder / main).is_file()
            main_path = folder / main if is_file else Path(tmp) / f"{name}_main.c"
            if not is_file:
                main_path.write_text(main)
            extra_src.append(main_path)
        extra_src += [Path(o) for o in extra_objects]
        digest = _digest(sources + extra_src, [cc, kind] + flags)
        out_dir = folder / ".build"
        mark_build_dir(out_dir)
        target = out_dir / (f"lib{name}_{digest}.so" if kind == "shared" else f"{name}_{digest}")
        if target.exists():
            return target
        tmp_target = Path(tmp) / target.name
        if kind == "shared":
            cmd = [cc, *flags, "-fPIC", "-shared", "-I", str(folder), *map(str, sources), "-o", str(tmp_target), "-lm"]
        else:
            cmd = [cc, *flags, "-I", str(folder), *map(str, sources + extra_src), "-o", str(tmp_target), "-lm"]
        _compile(cmd, f"{folder} ({kind})")
        os.replace(tmp_target, target)
    return target


def objects(folder, extra_flags=()) -> list[Path]:
    """Compile each source to an object file (for symbol checks); returns the .o paths."""
    folder = Path(folder)
    cc = require_compiler()
    flags = shlex.split(STRICT_CFLAGS) + list(extra_flags)
    mark_build_dir(folder / ".build")
    out_dir = folder / ".build" / "obj"
    out_dir.mkdir(exist_ok=True)
    result = []
    for src in _sources(folder):
        obj = out_dir / (src.stem + ".o")
        _compile([cc, *flags, "-c", "-I", str(folder), str(src), "-o", str(obj)], str(src))
        result.append(obj)
    return result
