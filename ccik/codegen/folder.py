"""Output folders of `ccik codegen`: ccik writes only into folders it owns.

A folder is ccik's when it is missing, empty, or holds the manifest (`ccik_codegen.json`) that a
previous `generate` wrote. The manifest lists every file ccik wrote with its SHA-256, so a later
run can tell its own files from the user's:

- a file listed in the manifest, unchanged since, is replaced (or removed when the new build no
  longer has it: no stale `ccik_controller.c` after `--what fk`);
- build products of the folder's own Makefile and of `ccik.codegen.load` are removed, since they
  belong to the old sources, but only real ones: `*.o` of the listed sources and `example` when
  they are regular object / executable files (also `<prefix>_tasks.so`, which
  `ccik.codegen.tasks.build_task_controller` builds), `libccik.a` when it is an `ar` archive,
  `.build_flags` when it is the Makefile's one-line record of the flags, and `.build/`
  when it is a real folder carrying the marker `load` writes and holding only what `load` builds;
- anything else (a file ccik did not write, one of its files edited since, a folder or link under
  a product's name) is foreign: the run is refused before anything is written, with one line
  naming the foreign files, unless `force=True`, which overwrites files that collide and leaves
  the rest alone. Nothing foreign is ever deleted, and a folder where ccik must write a file is
  refused even with force (checked before writing anything).

A manifest must be a JSON object with `"generator": "ccik.codegen"` and a `"files"` table of
name → SHA-256; anything else (a malformed `files`) makes the folder foreign. Manifests of older
ccik versions (no `files` key, but ccik's `sources`, `robot`, `model` and `what` keys) are
recognised; their generated sources are taken as ccik's, but the files users edit (Makefile,
main.c, README.md) are treated as foreign, since such a manifest has no hashes to tell.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
from pathlib import Path

from ..errors import CcikError
from ..outputs import TEMP_PREFIX, atomic_write_bytes, atomic_write_text

MANIFEST = "ccik_codegen.json"
BUILD_DIR = ".build"
# a file being written, as ccik.outputs names it (left only by an interrupted run)
_TEMP_FILE = re.compile(re.escape(TEMP_PREFIX) + r"[a-z0-9_]{8}\.tmp")
# Products of the generated Makefile besides the objects (SOURCES:.c=.o).
MAKE_PRODUCTS = ("libccik.a", "example", ".build_flags")  # libccik.a: lib<prefix>.a in a prefixed folder
BUILD_FLAGS_MARK = b"ccik-build-flags: "  # the first bytes of the Makefile's .build_flags
# Every generated source an older ccik (manifest without "files") could have written. Its
# Makefile, main.c and README.md are not included: users edit those, and without hashes an edit
# cannot be told from ccik's text.
LEGACY_NAMES = frozenset({
    "ccik.h", "ccik_model.c", "ccik_qp.h", "ccik_qp.c", "ccik_ik.h", "ccik_ik.c", "ccik_ik_robot.c",
    "ccik_controller.h", "ccik_controller.c", MANIFEST,
})
LEGACY_USER_EDITABLE = ("Makefile", "main.c", "README.md")
# ccik.codegen.load writes this file into every .build folder it creates.
BUILD_MARKER = "CCIK_BUILD"
_OBJECT_MAGIC = (b"\x7fELF", b"\xcf\xfa\xed\xfe", b"\xce\xfa\xed\xfe", b"\xfe\xed\xfa\xcf", b"\xfe\xed\xfa\xce",
                 b"MZ", b"\x64\x86", b"\x4c\x01", b"\xaa\x64")  # ELF, Mach-O, PE/COFF objects


class FolderNotOwnedError(CcikError, ValueError):
    """The output folder holds files ccik did not write (or that were edited since)."""


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _read_manifest(folder: Path) -> dict | None:
    """The folder's ccik manifest, or None if there is none (or it is not a well-formed ccik one)."""
    path = folder / MANIFEST
    if not path.is_file() or path.is_symlink():
        return None
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(manifest, dict) or manifest.get("generator") not in ("ccik.codegen", "ccik.codegen.tasks"):
        return None
    if "files" in manifest:
        files = manifest["files"]
        ok = isinstance(files, dict) and all(
            isinstance(k, str) and k and "/" not in k and isinstance(v, str) and len(v) == 64 for k, v in files.items())
        return manifest if ok else None
    return manifest if _is_legacy(manifest) else None


def _is_legacy(manifest: dict) -> bool:
    """A manifest as older ccik versions wrote it: no file table, but ccik's other keys."""
    sources = manifest.get("sources")
    return (isinstance(sources, list) and bool(sources) and all(isinstance(x, str) for x in sources)
            and isinstance(manifest.get("robot"), str) and isinstance(manifest.get("model"), str)
            and isinstance(manifest.get("what"), list))


def _owned(manifest: dict | None, present: set[str]) -> dict[str, str | None]:
    """name → recorded SHA-256 (None: a legacy manifest, no hash) of the files ccik wrote."""
    if manifest is None:
        return {}
    if "files" in manifest:
        return {**manifest["files"], MANIFEST: None}
    return {name: None for name in LEGACY_NAMES & present}


def _build_products(manifest: dict | None, new_sources, prefix: str = "ccik") -> set[str]:
    sources = list(new_sources)
    libs = {f"lib{prefix}.a", f"{prefix}_tasks.so"}  # the latter: ccik.codegen.tasks.build_task_controller
    if manifest is not None and isinstance(manifest.get("sources"), list):
        sources += [s for s in manifest["sources"] if isinstance(s, str)]
    if manifest is not None and isinstance(manifest.get("prefix"), str):
        libs |= {f"lib{manifest['prefix']}.a", f"{manifest['prefix']}_tasks.so"}
    return {s[:-2] + ".o" for s in sources if s.endswith(".c")} | set(MAKE_PRODUCTS) | libs | {BUILD_DIR}


def _starts_with(path: Path, magics) -> bool:
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError:
        return False
    return any(head.startswith(m) for m in magics)


def _regular(path: Path) -> bool:
    return path.is_file() and not path.is_symlink()


def _own_build_dir(path: Path) -> bool:
    """A .build folder that ccik.codegen.load created (its marker) holding only what load builds:
    lib<name>_<hash>.so, <name>_<hash> executables, obj/*.o."""
    if not path.is_dir() or path.is_symlink() or not _regular(path / BUILD_MARKER):
        return False
    for entry in path.iterdir():
        if entry.name == BUILD_MARKER:
            continue
        if entry.name == "obj" and entry.is_dir() and not entry.is_symlink():
            if not all(_regular(o) and o.suffix == ".o" for o in entry.iterdir()):
                return False
        elif not (_regular(entry) and "_" in entry.name):
            return False
    return True


def is_build_product(path: Path) -> bool:
    """path (named like a product of ccik's Makefile or load) really is one, not a user's file."""
    name = path.name
    if name == BUILD_DIR:
        return _own_build_dir(path)
    if not _regular(path):
        return False  # a folder or link under a product's name is the user's
    if name.startswith("lib") and name.endswith(".a"):
        return _starts_with(path, (b"!<arch>\n", b"!<thin>\n"))
    if name == ".build_flags":
        return path.stat().st_size < 65536 and path.read_bytes().startswith(BUILD_FLAGS_MARK)
    if name == "example" or name.endswith(".o") or name.endswith("_tasks.so"):
        return _starts_with(path, _OBJECT_MAGIC)
    return False


def mark_build_dir(build_dir: Path) -> None:
    """Create build_dir (a folder's .build) if missing, with the marker that lets a later
    `generate` remove it as ccik's. An existing .build without the marker is left unmarked."""
    fresh = not build_dir.exists()
    build_dir.mkdir(exist_ok=True)
    if fresh:
        atomic_write_text(build_dir / BUILD_MARKER, "created by ccik.codegen.load; ccik codegen may delete this folder\n")


def check_out_dir(out_dir) -> Path:
    """out_dir as a Path; ValueError for an empty name, a symbolic link (to a folder or not), or a
    path that is not a folder."""
    if out_dir is None or (isinstance(out_dir, str) and not out_dir.strip()):
        raise ValueError("out_dir must name a folder, got an empty string (use '.' explicitly for the "
                         "current folder)")
    if not isinstance(out_dir, (str, os.PathLike)):
        raise ValueError(f"out_dir must be a path, got {type(out_dir).__name__}")
    out = Path(out_dir)
    if out.is_symlink():  # ccik never writes through a link, even one to a folder
        target = os.readlink(out)
        to = f"a missing folder ({target})" if not out.exists() else f"{target}"
        raise ValueError(f"out_dir (--out) {out} is a symbolic link to {to}; ccik does not write through links: "
                         "give the folder itself, or a new name")
    if out.exists() and not out.is_dir():
        raise ValueError(f"out_dir {out} exists and is not a folder")
    if not out.exists():
        parent = out.absolute().parent
        while not parent.exists() and not parent.is_symlink() and parent != parent.parent:
            parent = parent.parent
        if not parent.is_dir():
            raise ValueError(f"out_dir {out} cannot be created: {parent} is not a folder")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise ValueError(f"out_dir {out} cannot be created: no permission to write in {parent}")
    return out


def plan(out: Path, files: dict[str, bytes], sources, force: bool = False,
         prefix: str = "ccik") -> tuple[list[str], list[str]]:
    """Check that ccik may write `files` into `out`: (stale own files, build products) to remove.
    Raises FolderNotOwnedError naming the foreign files, unless force."""
    if not out.exists():
        return [], []
    entries = {p.name: p for p in out.iterdir()}
    if not entries:
        return [], []
    manifest = _read_manifest(out)
    owned = _owned(manifest, set(entries))
    products = _build_products(manifest, sources, prefix)
    foreign, edited, stale, remove = [], [], [], []
    legacy = manifest is not None and "files" not in manifest
    for name, path in sorted(entries.items()):
        if name in owned:
            recorded = owned[name]
            if not _regular(path) or (recorded is not None and sha256(path.read_bytes()) != recorded):
                edited.append(name)
            elif name not in files and name != MANIFEST:
                stale.append(name)
        elif manifest is not None and name in products and is_build_product(path):
            remove.append(name)
        elif manifest is not None and _TEMP_FILE.fullmatch(name) and _regular(path):
            remove.append(name)
        else:
            foreign.append(name)
    blocked = [name for name in files if name in entries and not entries[name].is_symlink()
               and not entries[name].is_file()]
    if blocked:  # even with force: a folder at a file's name is never deleted, and cannot be replaced
        raise FolderNotOwnedError(f"refusing to write into {out}: {', '.join(blocked)} "
                                  f"{'is a folder' if len(blocked) == 1 else 'are folders'} (or not regular files) "
                                  "where ccik writes a file; move or rename "
                                  f"{'it' if len(blocked) == 1 else 'them'} (--force never deletes a folder)")
    if (foreign or edited) and not force:
        if manifest is None:
            why = f"it was not generated by ccik (no readable {MANIFEST}) and holds {', '.join(foreign)}"
        else:
            what = []
            if foreign:
                what.append(f"files ccik did not write: {', '.join(foreign)}")
            if edited:
                what.append(f"files edited since ccik wrote them: {', '.join(edited)}")
            why = "it holds " + "; ".join(what)
            if legacy and any(n in foreign for n in LEGACY_USER_EDITABLE):
                why += (f" ({MANIFEST} is from an older ccik and has no file hashes, so "
                        f"{', '.join(LEGACY_USER_EDITABLE)} count as yours)")
        raise FolderNotOwnedError(f"refusing to write into {out}: {why}. Use an empty or new folder, "
                                  "or --force (force=True) to overwrite")
    return stale, remove


def write(out: Path, files: dict[str, bytes], stale, remove) -> list[str]:
    """Write `files` (name → bytes) into out, each atomically (the manifest last, so an
    interrupted run leaves the previous manifest), and remove `stale` own files and old build
    products. Returns the names removed."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"out_dir {out} cannot be created: {exc.strerror or exc}") from None
    order = [n for n in files if n != MANIFEST] + ([MANIFEST] if MANIFEST in files else [])
    for name in order:  # each a new file renamed into place: a link at its name is replaced
        atomic_write_bytes(out / name, files[name])
    removed = []
    for name in list(stale) + list(remove):
        path = out / name
        if path.is_dir() and not path.is_symlink():
            if name != BUILD_DIR or not _own_build_dir(path):
                continue  # only ccik's own, marked .build folder is ever removed
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():
            path.unlink()
        else:
            continue
        removed.append(name)
    return removed
