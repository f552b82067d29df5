"""Output folders of `ccik codegen`: ccik writes only into folders it owns.

A folder is ccik's when it is missing, empty, or holds the manifest (`ccik_codegen.json`) that a
previous `generate` wrote. The manifest lists every file ccik wrote with its SHA-256, so a later
run can tell its own files from the user's:

- a file listed in the manifest, unchanged since, is replaced (or removed when the new build no
  longer has it: no stale `ccik_controller.c` after `--what fk`);
- build products of the folder's own Makefile and of `ccik.codegen.load` (`*.o` of the listed
  sources, `libccik.a`, `example`, `.build/`) are removed, since they belong to the old sources;
- anything else (a file ccik did not write, or one of its files edited since) is foreign: the
  run is refused before anything is written, with one line naming the foreign files, unless
  `force=True`, which overwrites what collides and leaves the rest alone.

Manifests written before the file list existed are recognised by their `generator` key; the
names ccik could have written are then taken as its own.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

from ..errors import CcikError

MANIFEST = "ccik_codegen.json"
BUILD_DIR = ".build"
TMP_SUFFIX = ".ccik-tmp"  # a file being written (left only by an interrupted run)
# Products of the generated Makefile besides the objects (SOURCES:.c=.o).
MAKE_PRODUCTS = ("libccik.a", "example")
# Every name an older ccik (manifest without "files") could have written.
LEGACY_NAMES = frozenset({
    "ccik.h", "ccik_model.c", "ccik_qp.h", "ccik_qp.c", "ccik_ik.h", "ccik_ik.c", "ccik_ik_robot.c",
    "ccik_controller.h", "ccik_controller.c", "main.c", "Makefile", "README.md", MANIFEST,
})


class FolderNotOwnedError(CcikError, ValueError):
    """The output folder holds files ccik did not write (or that were edited since)."""


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _read_manifest(folder: Path) -> dict | None:
    """The folder's ccik manifest, or None if there is none (or it is not ccik's)."""
    path = folder / MANIFEST
    if not path.is_file():
        return None
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(manifest, dict) or manifest.get("generator") != "ccik.codegen":
        return None
    return manifest


def _owned(manifest: dict | None, present: set[str]) -> dict[str, str | None]:
    """name → recorded SHA-256 (None: a legacy manifest, no hash) of the files ccik wrote."""
    if manifest is None:
        return {}
    files = manifest.get("files")
    if isinstance(files, dict) and all(isinstance(k, str) and isinstance(v, str) for k, v in files.items()):
        return {**files, MANIFEST: None}
    return {name: None for name in LEGACY_NAMES & present}


def _build_products(manifest: dict | None, new_sources) -> set[str]:
    sources = list(new_sources)
    if manifest is not None and isinstance(manifest.get("sources"), list):
        sources += [s for s in manifest["sources"] if isinstance(s, str)]
    return {s[:-2] + ".o" for s in sources if s.endswith(".c")} | set(MAKE_PRODUCTS) | {BUILD_DIR}


def check_out_dir(out_dir) -> Path:
    """out_dir as a Path; ValueError for an empty name or a path that is not a folder."""
    if out_dir is None or (isinstance(out_dir, str) and not out_dir.strip()):
        raise ValueError("out_dir must name a folder, got an empty string (use '.' explicitly for the "
                         "current folder)")
    if not isinstance(out_dir, (str, os.PathLike)):
        raise ValueError(f"out_dir must be a path, got {type(out_dir).__name__}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"out_dir {out} exists and is not a folder")
    return out


def plan(out: Path, files: dict[str, bytes], sources, force: bool = False) -> tuple[list[str], list[str]]:
    """Check that ccik may write `files` into `out`: (stale own files, build products) to remove.
    Raises FolderNotOwnedError naming the foreign files, unless force."""
    if not out.exists():
        return [], []
    entries = {p.name: p for p in out.iterdir()}
    if not entries:
        return [], []
    manifest = _read_manifest(out)
    owned = _owned(manifest, set(entries))
    products = _build_products(manifest, sources)
    foreign, edited, stale, remove = [], [], [], []
    for name, path in sorted(entries.items()):
        if name in owned:
            recorded = owned[name]
            if recorded is not None and (not path.is_file() or sha256(path.read_bytes()) != recorded):
                edited.append(name)
            elif name not in files and name != MANIFEST:
                stale.append(name)
        elif manifest is not None and (name in products or name.endswith(TMP_SUFFIX)):
            remove.append(name)
        else:
            foreign.append(name)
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
        raise FolderNotOwnedError(f"refusing to write into {out}: {why}. Use an empty or new folder, "
                                  "or --force (force=True) to overwrite")
    return stale, remove


def write(out: Path, files: dict[str, bytes], stale, remove) -> list[str]:
    """Write `files` (name → bytes) into out, each atomically, and remove `stale` own files and
    old build products. Returns the names removed."""
    out.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        tmp = out / f".{name}{TMP_SUFFIX}"
        tmp.write_bytes(data)
        os.replace(tmp, out / name)
    removed = []
    for name in list(stale) + list(remove):
        path = out / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():
            path.unlink()
        else:
            continue
        removed.append(name)
    return removed
