"""Output folders of the command line: ccik writes only where it cannot destroy a user's file.

A folder may be written when it is new, empty, or written by the same ccik command before. The
command leaves a stamp (STAMP, JSON) listing each file it wrote with its SHA-256; a later run
may replace or remove exactly those files, and only while they are unchanged. Anything else in
the folder is the user's: the run is refused before any work is done, with one line naming those
files, unless force=True, which writes beside them and replaces only the ones whose names the
run writes. Nothing of the user's is ever deleted. (`ccik codegen` has its own, richer manifest:
ccik.codegen.folder.)
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from .errors import CcikError

STAMP = ".ccik-outputs.json"


class FolderNotOwnedError(CcikError, ValueError):
    """The output folder holds files ccik did not write there (or that were edited since)."""


def _sha(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def _plain_name(k) -> bool:
    return isinstance(k, str) and "/" not in k and "\\" not in k and k not in ("", ".", "..")


def _stamp(folder: Path, command: str) -> tuple[dict[str, str], set[str]]:
    """({name: sha256} of the files `command` wrote into `folder` before, names of the folders
    it created there), empty if it wrote none."""
    path = folder / STAMP
    if not path.is_file() or path.is_symlink():
        return {}, set()
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}, set()
    if not isinstance(data, dict) or data.get("command") != command or not isinstance(data.get("files"), dict):
        return {}, set()
    files = {k: v for k, v in data["files"].items() if _plain_name(k) and isinstance(v, str)}
    dirs = data.get("folders", [])
    return files, {k for k in dirs if _plain_name(k)} if isinstance(dirs, list) else set()


class OutputFolder:
    """`with OutputFolder(path, "ccik compare", option="--out") as out:` ... write files in `out`.

    The constructor checks (and raises FolderNotOwnedError, or ValueError for a path that is a
    file) without creating anything, so call it before long work. Entering creates the folder
    and removes the files the previous run of the same command wrote (unchanged ones), so no
    stale output survives; leaving records what this run wrote (also after an error). Sub-folders
    the command created count as its own; what is inside them is the business of whatever wrote
    it (e.g. a codegen folder with its own manifest)."""

    def __init__(self, path, command: str, force: bool = False, option: str = "--out",
                 legacy: tuple[str, ...] = (), names: tuple[str, ...] = ()):
        """names: the files the run will write; any of them that is there as a folder or a
        symbolic link (which --force could not replace, or would write through) is refused now."""
        if str(path).strip() == "":
            raise ValueError(f"{option} is empty: give a folder name")
        self.path, self.command, self.force = Path(path), command, force
        if self.path.exists() and not self.path.is_dir():
            raise ValueError(f"{option} {self.path} is a file, not a folder")
        for name in names:
            p = self.path / name
            if p.is_symlink() or (p.exists() and not p.is_file()):
                what = "a symbolic link" if p.is_symlink() else "a folder" if p.is_dir() else "not a regular file"
                raise ValueError(f"{option} {self.path}: {name} there is {what}; {command} writes a file of that "
                                 "name (rename or remove it, or choose another folder)")
        self._ours: dict[str, str] = {}
        self._dirs: set[str] = set()
        self.foreign: list[str] = []
        if not self.path.is_dir():
            return
        self._ours, self._dirs = _stamp(self.path, command)
        # legacy: files an older ccik wrote here without a stamp (no hashes): taken as the command's.
        for name in legacy:
            if (self.path / name).is_file():
                self._ours.setdefault(name, "")
        foreign = []
        for p in sorted(self.path.iterdir()):
            if p.name == STAMP or (p.is_file() and not p.is_symlink() and p.name in self._ours
                                   and (self._ours[p.name] in ("", _sha(p)))):
                continue
            if p.is_dir() and not p.is_symlink() and p.name in self._dirs:
                continue
            foreign.append(p.name + ("/" if p.is_dir() else ""))
        self.foreign = foreign
        # a file written under a link's name would change whatever it points to (a hard link: a
        # file elsewhere too)
        links = sorted(p.name for p in self.path.iterdir()
                       if p.is_symlink() or (p.is_file() and p.name in foreign and p.stat().st_nlink > 1))
        if links and force:
            raise FolderNotOwnedError(
                f"{option} {self.path} holds links ({', '.join(links[:5])}: symbolic, or files with other hard "
                "links); --force does not write beside links: use a new or empty folder")
        if foreign and not force:
            shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
            raise FolderNotOwnedError(
                f"{option} {self.path} holds files {command} did not write there ({shown}); use a new or empty "
                "folder, or --force to write beside them (files with the names it writes are replaced)")

    def __enter__(self) -> Path:
        self.path.mkdir(parents=True, exist_ok=True)
        for name, digest in self._ours.items():
            target = self.path / name
            if target.is_file() and not target.is_symlink() and digest in ("", _sha(target)):
                target.unlink()
        self._before = {p.name: _sha(p) for p in self.path.iterdir() if p.is_file()}
        self._dirs_before = {p.name for p in self.path.iterdir() if p.is_dir()} - self._dirs
        return self.path

    def __exit__(self, *exc) -> None:
        written = {}
        for p in self.path.iterdir():
            if p.name == STAMP or not p.is_file() or p.is_symlink():
                continue
            digest = _sha(p)
            if digest is not None and self._before.get(p.name) != digest:
                written[p.name] = digest
        folders = sorted(p.name for p in self.path.iterdir()
                         if p.is_dir() and not p.is_symlink() and p.name not in self._dirs_before)
        (self.path / STAMP).write_text(json.dumps({"command": self.command, "files": written, "folders": folders},
                                                  indent=1) + "\n", encoding="utf-8")
