"""Output files and folders: ccik writes only where it cannot destroy a user's file.

Every file is written as a new temporary file in the target's folder and renamed into place
(`atomic_write_bytes`, `atomic_write_text`, `save_figure`): a symbolic or hard link at the
target's name is replaced, never written through, and a reader never sees half a file.

A folder may be written when it is new, empty, or written by the same ccik command before. The
command keeps a stamp (STAMP, JSON) listing each file it wrote there with its SHA-256; a later
run may replace exactly those files, and only while they are unchanged. The files of earlier
runs stay (a run replaces only the files of the names it writes) and the stamp accumulates
them. Anything else in the folder is the user's: the run is refused before any work is done,
with one line naming those files, unless force=True, which writes beside them and replaces only
the ones whose names the run writes. Nothing of the user's is ever deleted. A run's files are
written into a private staging folder and moved into place together at the end: a run that
fails with an error or is interrupted (Ctrl-C) leaves the folder as it was. (`ccik codegen`
has its own, richer manifest: ccik.codegen.folder.)

A run that completes but fails its verdict (a tracking run that is not ok, a failed fit) sets
`failed = True` before leaving: each of its files whose name is held by a file of an earlier
successful run is written as `<stem>.failed<suffix>` instead (`circle.json` ->
`circle.failed.json`), so the good results stay; `kept` lists them. The stamp records which
files came from failed runs (its "failed" list); a later successful run replaces them.

Runs into one folder at the same time take turns: an exclusive lock (flock) on the folder is held
while a run clears leftovers, creates its staging folder, and while it moves its files into place
and updates the stamp (read, merge, write). A staging folder carries its process id in its name and
is cleared as a leftover only once that process has ended.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import shutil
import signal
import tempfile
import threading
from pathlib import Path

from .errors import CcikError

STAMP = ".ccik-outputs.json"
TEMP_PREFIX = ".ccik-tmp-"  # a file being written (left only by a killed process)
STAGING_PREFIX = ".ccik-staging-"  # a run's files before they are moved into place


class FolderNotOwnedError(CcikError, ValueError):
    """The output folder holds files ccik did not write there (or that were edited since)."""


_MODE: int | None = None


def _file_mode() -> int:
    """Permissions of a new file as open() would create it: 0o666 less the umask."""
    global _MODE
    if _MODE is None:
        mask = os.umask(0o022)
        os.umask(mask)
        _MODE = 0o666 & ~mask
    return _MODE


def _atomic(path, write, overwrite: bool) -> Path:
    path = Path(path)
    if path.is_dir() and not path.is_symlink():
        raise IsADirectoryError(f"{path} is a folder; give a file name")
    if not overwrite and (path.exists() or path.is_symlink()):
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
    parent = path.parent
    if not parent.is_dir():
        raise FileNotFoundError(f"{path}: the folder {parent} does not exist")
    fd, tmp = tempfile.mkstemp(dir=parent, prefix=TEMP_PREFIX, suffix=".tmp")
    try:
        if hasattr(os, "fchmod"):
            os.fchmod(fd, _file_mode())
        with os.fdopen(fd, "wb") as f:
            write(f)
        if overwrite:
            os.replace(tmp, path)
        else:
            try:  # a link fails if anything appeared at `path` meanwhile: never replaces it
                os.link(tmp, path)
            except FileExistsError:
                raise FileExistsError(f"{path} exists; pass overwrite=True to replace it") from None
            except OSError:  # a file system without hard links
                if path.exists() or path.is_symlink():
                    raise FileExistsError(f"{path} exists; pass overwrite=True to replace it") from None
                os.replace(tmp, path)
            else:
                os.unlink(tmp)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def atomic_write_bytes(path, data: bytes, overwrite: bool = True) -> Path:
    """Write `data` to `path` as a new file renamed into place (a link there is replaced, never
    written through). overwrite=False: FileExistsError if anything is at `path`."""
    return _atomic(path, lambda f: f.write(data), overwrite)


def atomic_write_text(path, text: str, overwrite: bool = True, encoding: str = "utf-8") -> Path:
    """`atomic_write_bytes` of `text` encoded."""
    return atomic_write_bytes(path, text.encode(encoding), overwrite)


def save_figure(fig, path, overwrite: bool = True, **savefig_options) -> Path:
    """fig.savefig into a new file renamed into place; the format from the suffix (png, pdf,
    svg; png without one)."""
    path = Path(path)
    fmt = savefig_options.pop("format", None) or path.suffix[1:].lower() or "png"
    return _atomic(path, lambda f: fig.savefig(f, format=fmt, **savefig_options), overwrite)


def _sha(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def _plain_name(k) -> bool:
    return isinstance(k, str) and "/" not in k and "\\" not in k and k not in ("", ".", "..")


_LEFTOVER = re.compile(re.escape(TEMP_PREFIX) + r"[a-z0-9_]{8}\.tmp|"
                       + re.escape(STAGING_PREFIX) + r"(?:(?P<pid>[0-9]+)-)?[a-z0-9_]{8}")


def _leftover(p: Path) -> bool:
    """A temporary file or staging folder of a ccik run (the names tempfile gives them), whether
    or not that run still goes on."""
    return bool(_LEFTOVER.fullmatch(p.name)) and not p.is_symlink() and (p.is_file() or p.is_dir())


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):  # another user's process, or a platform without kill(0)
        return True
    return True


def _dead_leftover(p: Path) -> bool:
    """A leftover of a run that has ended (killed): a staging folder whose process is gone (one
    without a process id counts as dead), or a temporary file (written only
    while the folder's lock is held)."""
    m = _LEFTOVER.fullmatch(p.name)
    if not m or not _leftover(p):
        return False
    return not (m.group("pid") and _alive(int(m.group("pid"))))


@contextlib.contextmanager
def _folder_lock(folder: Path, timeout: float = 600.0):
    """An exclusive lock (flock) on `folder` itself (no lock file is left behind); waits up to
    `timeout` s for another run's lock, then TimeoutError. A platform without flock: no lock."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    import time

    fd = os.open(folder, os.O_RDONLY)
    try:
        deadline = time.monotonic() + timeout
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                    raise
                if time.monotonic() > deadline:
                    raise TimeoutError(f"{folder}: another ccik run holds its lock for over {timeout:g} s") from None
                time.sleep(0.02)
        yield
    finally:
        os.close(fd)  # (releases the lock)


def failed_name(name: str) -> str:
    """The name a failed run writes a file under when a good result holds `name`:
    `circle.json` -> `circle.failed.json`, `report` -> `report.failed`."""
    p = Path(name)
    return p.stem + ".failed" + p.suffix if p.suffix else name + ".failed"


def _check_stamp(folder: Path, option: str) -> None:
    """A stamp that is a link (or not a file) is not ours: refused, whatever --force says."""
    path = folder / STAMP
    if not (path.exists() or path.is_symlink()):
        return
    what = ("a symbolic link" if path.is_symlink() else "not a regular file" if not path.is_file()
            else "a file with other hard links" if path.stat().st_nlink > 1 else None)
    if what:
        raise FolderNotOwnedError(f"{option} {folder}: its {STAMP} is {what}, not a stamp ccik wrote; ccik never "
                                  f"writes through it (remove {path}, or choose another folder)")


def _stamp(folder: Path, command: str) -> tuple[dict[str, str], set[str], set[str]]:
    """({name: sha256} of the files `command` wrote into `folder` before, names of the folders
    it created there, names of the files written by failed runs), empty if it wrote none."""
    path = folder / STAMP
    if not path.is_file() or path.is_symlink():
        return {}, set(), set()
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}, set(), set()
    if not isinstance(data, dict) or data.get("command") != command or not isinstance(data.get("files"), dict):
        return {}, set(), set()
    files = {k: v for k, v in data["files"].items() if _plain_name(k) and isinstance(v, str)}
    dirs, bad = data.get("folders", []), data.get("failed", [])
    return (files, {k for k in dirs if _plain_name(k)} if isinstance(dirs, list) else set(),
            {k for k in bad if k in files} if isinstance(bad, list) else set())


@contextlib.contextmanager
def _sigint_deferred():
    """Ctrl-C waits until the block is done (main thread, POSIX): files are moved all together."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


class OutputFolder:
    """`with OutputFolder(path, "ccik compare", option="--out") as out:` ... write files in `out`.

    The constructor checks (and raises FolderNotOwnedError, or ValueError for a path that is a
    file) without creating anything, so call it before long work. Entering creates the folder
    and returns a private staging folder inside it; leaving without an error moves what was
    written there into `path` (replacing the files of the same names) and records it in the
    stamp beside the files of the command's earlier runs. Leaving with an error (Ctrl-C
    included) discards the staged files: the folder keeps its earlier state. Sub-folders the
    command created count as its own; what is inside them is the business of whatever wrote it
    (e.g. a codegen folder with its own manifest, which may be written in `path` directly)."""

    def __init__(self, path, command: str, force: bool = False, option: str = "--out",
                 names: tuple[str, ...] = ()):
        """names: the files the run will write; any of them that is there as a folder or a
        symbolic link (which --force could not replace, or would write through) is refused now."""
        if str(path).strip() == "":
            raise ValueError(f"{option} is empty: give a folder name")
        self.path, self.command, self.force, self.option = Path(path), command, force, option
        if self.path.is_symlink() and not self.path.exists():
            raise ValueError(f"{option} {self.path} is a symbolic link to nothing ({os.readlink(self.path)}); "
                             "give a folder (remove the link, or choose another name)")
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
        self._failed_files: set[str] = set()
        self._staging: Path | None = None
        self.foreign: list[str] = []
        self.failed = False  # set by the caller: the run completed but its verdict failed
        self.kept: list[str] = []  # after a failed run: the earlier good files it did not replace
        self.moved: dict[str, Path] = {}  # after leaving: staged name -> where the file went
        if not self.path.is_dir():
            return
        _check_stamp(self.path, option)
        self._ours, self._dirs, self._failed_files = _stamp(self.path, command)
        foreign = []
        for p in sorted(self.path.iterdir()):
            if p.name == STAMP or _leftover(p) or self.owns(p.name):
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

    def owns(self, name: str) -> bool:
        """`name` in the folder is a file this command wrote there, unchanged since."""
        p = self.path / name
        return (name in self._ours and p.is_file() and not p.is_symlink()
                and self._ours[name] == _sha(p))

    def _good(self, name: str) -> bool:
        """`name` is a file of an earlier successful run, unchanged since."""
        return name not in self._failed_files and self.owns(name)

    def name_for(self, name: str) -> str:
        """The name a top-level file `name` gets in the folder: `failed_name(name)` when this run
        is marked failed and a good result holds `name`, else `name`."""
        return failed_name(name) if self.failed and self._good(name) else name

    def _reread_stamp(self) -> None:
        """Under the lock: the stamp as it is now (a run that ended meanwhile may have added files)."""
        _check_stamp(self.path, self.option)
        ours, dirs, bad = _stamp(self.path, self.command)
        for name, digest in self._ours.items():  # names known at the check, kept
            ours.setdefault(name, digest)
        self._ours, self._dirs, self._failed_files = ours, self._dirs | dirs, bad

    def __enter__(self) -> Path:
        self._created = not self.path.exists()
        self.path.mkdir(parents=True, exist_ok=True)
        _check_stamp(self.path, self.option)  # (again: the folder may have changed since the check)
        with _folder_lock(self.path):
            for p in self.path.iterdir():
                if _dead_leftover(p):
                    shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
            self._dirs_before = {p.name for p in self.path.iterdir() if p.is_dir()} - self._dirs
            self._staging = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{os.getpid()}-", dir=self.path))
        return self._staging

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            with _folder_lock(self.path), _sigint_deferred():
                self._reread_stamp()
                if exc_type is None:
                    self._commit()
                elif self._new_folders():  # e.g. a codegen folder written in place: ours still
                    self._write_stamp({n: d for n, d in self._ours.items() if self.owns(n)})
        finally:
            shutil.rmtree(self._staging, ignore_errors=True)
            if exc_type is not None and self._created:
                with contextlib.suppress(OSError):
                    self.path.rmdir()  # a new folder left empty: as if never made

    def _new_folders(self) -> set[str]:
        return {p.name for p in self.path.iterdir() if p.is_dir() and not p.is_symlink()
                and p.name not in self._dirs_before and not _leftover(p)}

    def _commit(self) -> None:
        staged = _walk(self._staging)
        names = {rel: Path(self.name_for(rel.name)) if len(rel.parts) == 1 else rel for rel in staged}
        self.kept = sorted(rel.name for rel, new in names.items() if new != rel)
        for rel in staged:
            rel = names[rel]  # refuse before moving anything: the files appear all together
            target = self.path / rel
            for parent in list(reversed(target.relative_to(self.path).parents))[1:]:
                d = self.path / parent
                if d.is_symlink() or (d.exists() and not d.is_dir()):
                    raise FolderNotOwnedError(f"{self.option} {self.path}: {parent} is not a folder ccik can "
                                              f"write into (a link or a file); nothing was written")
            if target.is_symlink() or (target.exists() and not target.is_file()):
                raise FolderNotOwnedError(f"{self.option} {self.path}: {rel} there is a link or a folder; "
                                          f"{self.command} writes a file of that name; nothing was written")
        written = {}
        for rel in staged:
            source, target = self._staging / rel, self.path / names[rel]
            if len(rel.parts) == 1:
                written[names[rel].name] = _sha(source)
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(source, target)
            self.moved[str(rel)] = target
        files = {n: (d or _sha(self.path / n)) for n, d in self._ours.items() if n not in written and self.owns(n)}
        files.update(written)
        bad = (self._failed_files - set(written)) | (set(written) if self.failed else set())
        self._write_stamp(files, bad)

    def _write_stamp(self, files: dict[str, str], failed: set[str] | None = None) -> None:
        folders = sorted(d for d in self._dirs | self._new_folders() if (self.path / d).is_dir())
        failed = sorted((self._failed_files if failed is None else failed) & set(files))
        atomic_write_text(self.path / STAMP, json.dumps({"command": self.command, "files": dict(sorted(files.items())),
                                                         "folders": folders, "failed": failed}, indent=1) + "\n")

    def final(self, path) -> Path:
        """Where a file written at `path` in the staging folder ends up."""
        p = Path(path)
        if self._staging is not None and p.is_relative_to(self._staging):
            rel = p.relative_to(self._staging)
            return self.path / (self.name_for(rel.name) if len(rel.parts) == 1 else rel)
        return p


def _walk(root: Path) -> list[Path]:
    """Files under `root`, relative to it (links skipped: nothing a ccik run writes)."""
    out = []
    for dirpath, dirnames, filenames in os.walk(root):
        base = Path(dirpath).relative_to(root)
        out += [base / f for f in sorted(filenames) if not (Path(dirpath) / f).is_symlink()]
    return sorted(out)
