"""Compiled evaluation of the symbolic models: CasADi-generated C, built once and cached on disk.

CasADi's generic Python call costs tens of microseconds; a ctypes call into the same expressions
compiled to C, on preallocated buffers, costs well under one. The C source is generated from the
CasADi Functions (never written by hand), wrapped by a few lines that check the input and loop
over batches, compiled with the system C compiler, and cached under a hash of the source:

    $CCIK_CACHE_DIR, else $XDG_CACHE_HOME/ccik, else ~/.cache/ccik

Without a C compiler, `load_kernels` returns None and callers fall back to CasADi's virtual
machine (with one warning).
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.machinery
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import threading
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from .models.chain import Kind, SymbolicKinematics

CFLAGS = ("-fPIC", "-shared", "-std=c99")
# The optimisation of a generated source by its size [characters], unless the caller names one:
# -O2; -O1 for a large source (the rod model's kernel, ~2 MB: half the compile time of -O2 for a
# call a few per cent slower); -O0 for a huge one (minutes at -O1, for a call still far below a
# control period).
OPTIMISATION_BY_SIZE = ((1_000_000, ("-O2",)), (4_000_000, ("-O1",)), (None, ("-O0",)))
CSRC = Path(__file__).resolve().parent / "csrc"  # the hand-written C: the one home of its path
_lock = threading.Lock()
_loaded: dict[str, "Kernels"] = {}
# No factor here: `ccik bench fk` measures it and README.md quotes it (docs/figures/figures.json).
NO_COMPILER_WARNING = ("ccik: no C compiler found; evaluating models with CasADi's virtual machine, "
                       "many times slower per call than compiled C (`ccik bench fk` measures it). Install gcc "
                       "or set $CC (unset CCIK_NO_COMPILE) for the compiled path.")

def compiler() -> str | None:
    """The C compiler to use ($CC, else cc or gcc on PATH), or None."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


_supported: dict[tuple[str, str], bool] = {}


def supported_flags(flags: tuple[str, ...]) -> tuple[str, ...]:
    """The flags of `flags` that the compiler accepts (each tried once per compiler and process
    on an empty translation unit): for optional ones such as -fno-semantic-interposition, which
    an older clang refuses."""
    cc = compiler()
    out = []
    for flag in flags:
        key = (cc or "", flag)
        if key not in _supported:
            ok = False
            if cc is not None:
                with tempfile.TemporaryDirectory() as tmp:
                    src = Path(tmp) / "probe.c"
                    src.write_text("")
                    try:
                        ok = subprocess.run([cc, flag, "-Werror", "-c", "-o", str(Path(tmp) / "probe.o"), str(src)],
                                            capture_output=True, timeout=60).returncode == 0
                    except (OSError, subprocess.TimeoutExpired):
                        ok = False
            _supported[key] = ok
        if _supported[key]:
            out.append(flag)
    return tuple(out)


def cache_dir() -> Path:
    base = os.environ.get("CCIK_CACHE_DIR")
    if base:
        return Path(base)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "ccik"


def casadi_source(functions: list[ca.Function], casadi_real: str = "double") -> str:
    """C source of CasADi Functions, generated in memory."""
    cg = ca.CodeGenerator("ccik_generated.c", {"with_header": False, "casadi_real": casadi_real})
    for f in functions:
        cg.add(f)
    return cg.dump()


def _kernels_source(variant: str, functions: dict[str, ca.Function]) -> str:
    """One variant of csrc/ccik_kernels.c ("FULL", "PARTIAL" or "BAKED") after the CasADi source of
    `functions` (macro prefix -> Function), with the macros it reads: self-contained C text."""
    first = next(iter(functions.values()))
    lines = [f"#define CCIK_KERNELS_{variant} 1", f"#define CCIK_NQ {first.size1_in(0)}"]
    if first.n_in() > 1:
        lines.append(f"#define CCIK_NG {first.size1_in(1)}")
    for prefix, f in functions.items():
        lines += [f"#define CCIK_{prefix} {f.name()}", f"#define CCIK_{prefix}_ARG {f.sz_arg()}",
                  f"#define CCIK_{prefix}_RES {f.sz_res()}", f"#define CCIK_{prefix}_IW {f.sz_iw()}",
                  f"#define CCIK_{prefix}_W {f.sz_w()}"]
    return (casadi_source(list(functions.values())) + "\n" + "\n".join(lines) + "\n"
            + (CSRC / "ccik_kernels.c").read_text())


def kernel_source(sym: SymbolicKinematics) -> str:
    """C text of sym's FK and FK + Jacobian kernels with their checks and batches (self-contained)."""
    return _kernels_source("FULL", {"FK": sym.fk_rowmajor, "FJ": sym.fk_jacobian})


@dataclass(frozen=True)
class ObjectSource:
    """C that many libraries link, compiled to a position-independent object file in the cache
    (verified and reused like the libraries) only when a library that links it has to be
    compiled: a verified library never needs its object (a read-only cache keeps working)."""

    source: str
    name: str
    flags: tuple[str, ...] = ("-O2",)

    @property
    def build_flags(self) -> tuple[str, ...]:
        return ("-c", "-fPIC", "-std=c99") + tuple(self.flags)


def optimisation_flags(size: int) -> tuple[str, ...]:
    """The optimisation flag of a source of `size` characters (OPTIMISATION_BY_SIZE)."""
    return next(flags for limit, flags in OPTIMISATION_BY_SIZE if limit is None or size < limit)


def build_shared_library(source: str, name: str, extra_flags: tuple[str, ...] = (),
                         objects: tuple[ObjectSource, ...] = ()) -> Path:
    """Compile C source to a shared library in the cache (reused when the source is unchanged),
    linked with `objects` (compiled, once, into the cache when the library is), at the
    optimisation that extra_flags names, else at optimisation_flags(len(source)).

    Each library has a sidecar recording its size and SHA-256; a cached file that does not match
    it (truncated by a full disk or a killed copy, or without a record) is rebuilt, with one warning."""
    level = () if any(f.startswith("-O") for f in extra_flags) else optimisation_flags(len(source))
    return _build(source, name, level + CFLAGS + tuple(extra_flags), ".so", objects)


def build_program(source: str, name: str, flags: tuple[str, ...] = ("-O2",)) -> Path:
    """Compile C source with a main() to an executable in the cache, as build_shared_library
    does a library (C99, linked with -lm; `flags` for the optimisation and include folders)."""
    return _build(source, name, ("-std=c99",) + tuple(flags), "")


def _digest(source: str, cc: str, flags: tuple[str, ...], objects: tuple[ObjectSource, ...] = ()) -> str:
    # a library's key holds its objects' keys (their sources and flags)
    key = "\0".join([source, cc, " ".join(flags),
                     *(f"{o.name}_{_digest(o.source, cc, o.build_flags)}.o" for o in objects)])
    return hashlib.sha256(key.encode()).hexdigest()[:20]


def _build(source: str, name: str, flags: tuple[str, ...], suffix: str,
           objects: tuple[ObjectSource, ...] = ()) -> Path:
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set $CC or install cc/gcc)")
    digest = _digest(source, cc, flags, objects)
    out_dir = cache_dir()
    out_dir.mkdir(parents=True, exist_ok=True)  # an OSError names the folder (the CLI adds the variable)
    lib = out_dir / f"{name}_{digest}{suffix}"
    sidecar = _sidecar(lib)
    if lib.exists() or sidecar.exists():
        # Verified by size and SHA-256 from the sidecar, never by loading: mapping a truncated
        # library in-process can kill the interpreter with SIGBUS.
        problem = _damaged(lib)
        if problem is None:
            return lib
        # No record (a library copied without it, or another process between its two renames) or no
        # library: rebuilt quietly. A record that the file contradicts is damage: say so once.
        if problem not in (_NO_RECORD, _NO_LIBRARY):
            _warn_once(f"damaged:{lib}:{problem}",
                       f"ccik: the cached library {lib} could not be verified ({problem}); rebuilt it.")
        for path in (sidecar, lib):
            try:
                path.unlink()
            except FileNotFoundError:
                pass
    with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
        src = Path(tmp) / f"{name}.c"
        src.write_text(source)
        tmp_lib = Path(tmp) / lib.name
        # relative names, run in the temporary folder: the object records the source file name,
        # so that concurrent builds of one source give identical bytes (and match either sidecar)
        built = [_build(o.source, o.name, o.build_flags, ".o") for o in objects]
        libs = [] if "-c" in flags else [*(str(p.resolve()) for p in built), "-lm"]
        proc = subprocess.run([cc, *flags, "-o", tmp_lib.name, src.name, *libs], capture_output=True, text=True,
                              cwd=tmp)
        if proc.returncode != 0:
            raise RuntimeError(f"C compilation of {name} failed:\n{proc.stderr[-2000:]}")
        data = tmp_lib.read_bytes()
        tmp_sidecar = Path(tmp) / sidecar.name
        tmp_sidecar.write_text(json.dumps({"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}))
        # Both atomic, library first: a process that reads in between sees an old or missing
        # sidecar, fails verification and rebuilds; it never loads an unverified file.
        os.replace(tmp_lib, lib)
        os.replace(tmp_sidecar, sidecar)
    return lib


_NO_RECORD = "no size and hash record"
_NO_LIBRARY = "the library is missing"


def _sidecar(lib: Path) -> Path:
    """The JSON record {size, sha256} of a built library, written after the build."""
    return lib.with_name(lib.name + ".sha256.json")


def _damaged(lib: Path) -> str | None:
    """Why the cached library fails verification against its sidecar, or None when it matches."""
    try:
        record = json.loads(_sidecar(lib).read_text())
        size, digest = int(record["size"]), str(record["sha256"])
    except FileNotFoundError:
        return _NO_RECORD
    except (OSError, ValueError, KeyError, TypeError):
        return "its size and hash record is unreadable"
    try:
        data = lib.read_bytes()
    except FileNotFoundError:
        return _NO_LIBRARY
    except OSError as exc:
        return f"unreadable: {exc.strerror or exc}"
    if len(data) != size:
        return f"{len(data)} bytes, built with {size}"
    if hashlib.sha256(data).hexdigest() != digest:
        return "its SHA-256 differs from the one recorded at build time"
    return None


_warned_keys: set[str] = set()


def _warn_once(key: str, message: str) -> None:
    """One RuntimeWarning per key and process, attributed to the caller's code (the first frame
    outside ccik), so that no ccik source line is printed with it."""
    if key in _warned_keys:
        return
    _warned_keys.add(key)
    package = str(Path(__file__).resolve().parent)
    frame = sys._getframe(1)
    while frame is not None and (frame.f_code.co_filename.startswith(package)
                                 or frame.f_code.co_filename.startswith("<frozen")):
        frame = frame.f_back
    if frame is None or frame.f_code.co_filename.endswith(("/bin/ccik", "runpy.py")):
        # the command line: one plain line, no source location
        sys.stderr.write(message.replace("ccik: ", "ccik: warning: ", 1) + "\n")
        return
    warnings.warn_explicit(message, RuntimeWarning, frame.f_code.co_filename, frame.f_lineno, module="ccik",
                           registry={}, module_globals=None)


@dataclass
class Kernels:
    """ctypes entry points of one compiled Kind."""

    library: ctypes.CDLL
    fk: ctypes._CFuncPtr
    fk_jacobian: ctypes._CFuncPtr
    fk_batch: ctypes._CFuncPtr
    fk_jacobian_batch: ctypes._CFuncPtr
    fk_batch_checked: ctypes._CFuncPtr


def load_kernels(sym: SymbolicKinematics) -> Kernels | None:
    """Compiled kernels for sym's Kind, built at first use; None (with one warning) without a compiler."""
    key = sym.kind.key
    with _lock:
        if key in _loaded:
            return _loaded[key]
        if compiler() is None or os.environ.get("CCIK_NO_COMPILE"):
            _warn_once("no-compiler", NO_COMPILER_WARNING)
            return None
        path = build_shared_library(kernel_source(sym), f"ccik_{sym.kind.model}_{sym.kind.n_sections}s")
        lib = ctypes.CDLL(str(path))
        vp = ctypes.c_void_p
        for fname, argtypes, restype in (("ccik_fk", [vp] * 3, ctypes.c_int),
                                         ("ccik_fk_jacobian", [vp] * 4, ctypes.c_int),
                                         ("ccik_fk_batch", [ctypes.c_long] + [vp] * 3, None),
                                         ("ccik_fk_jacobian_batch", [ctypes.c_long] + [vp] * 5, None),
                                         ("ccik_fk_batch_checked", [ctypes.c_long] + [vp] * 3, ctypes.c_long)):
            fn = getattr(lib, fname)
            fn.argtypes = argtypes
            fn.restype = restype
        kernels = Kernels(lib, lib.ccik_fk, lib.ccik_fk_jacobian, lib.ccik_fk_batch, lib.ccik_fk_jacobian_batch,
                          lib.ccik_fk_batch_checked)
        _loaded[key] = kernels
        return kernels


def partial_functions(sym: SymbolicKinematics) -> tuple[ca.Function, ca.Function]:
    """(position: (q, geometry) -> (tip position (3), Jacobian rows 0-2 row-major (3n)),
    jacobian: (q, geometry) -> Jacobian row-major (6n)): outputs of sym.fk_jacobian, on the same
    SX graph (no re-simplification), so their entries equal fk_jacobian's bit for bit."""
    fj = sym.fk_jacobian
    x = fj.sx_in()
    T, J = fj.call(x)
    n = fj.size1_in(0)
    name = fj.name()
    position = ca.Function(f"{name}_pos", x, [ca.vertcat(T[3], T[7], T[11]), J[0:3 * n]])
    jacobian = ca.Function(f"{name}_jac", x, [J])
    return position, jacobian


def partial_kernel_source(sym: SymbolicKinematics) -> str:
    fp, jo = partial_functions(sym)
    return _kernels_source("PARTIAL", {"FP": fp, "JO": jo})


@dataclass
class PartialKernels:
    """ctypes entry points of one Kind's partial kernels (csrc/ccik_kernels.c, CCIK_KERNELS_PARTIAL)."""

    library: ctypes.CDLL
    fk_position_jacobian: ctypes._CFuncPtr
    jacobian_batch: ctypes._CFuncPtr


_partial: dict[str, PartialKernels | None] = {}


def load_partial_kernels(sym: SymbolicKinematics) -> PartialKernels | None:
    """The position-only FK + Jacobian and the Jacobian-only batch kernel of sym's Kind, in a
    library of their own built at first use (so that models that never need them never compile
    them); None without a compiler, with CCIK_NO_COMPILE set, or if the build fails (callers then
    use the full fk_jacobian kernel). Also None for a model whose fk_jacobian is not an SX graph
    (the rod model's solve, an MX graph): slicing its outputs would expand the whole solve into
    one flat SX graph, a C file that takes minutes and gigabytes to compile, to save nothing."""
    key = sym.kind.key
    with _lock:
        if key in _partial:
            return _partial[key]
        out = None
        if (sym.fk_jacobian.is_a("SXFunction") and compiler() is not None
                and not os.environ.get("CCIK_NO_COMPILE")):
            try:
                path = build_shared_library(partial_kernel_source(sym),
                                            f"ccik_partial_{sym.kind.model}_{sym.kind.n_sections}s")
                lib = ctypes.CDLL(str(path))
                vp = ctypes.c_void_p
                lib.ccik_fk_position_jacobian.argtypes = [vp] * 4
                lib.ccik_fk_position_jacobian.restype = ctypes.c_int
                lib.ccik_jacobian_batch.argtypes = [ctypes.c_long] + [vp] * 4
                lib.ccik_jacobian_batch.restype = None
                out = PartialKernels(lib, lib.ccik_fk_position_jacobian, lib.ccik_jacobian_batch)
            except (OSError, RuntimeError):
                out = None
        _partial[key] = out
        return out


_baked: dict[str, ctypes._CFuncPtr | None] = {}
# sqrt inlined as one instruction (correctly rounded either way: the same values, no errno).
BAKED_FLAGS = ("-fno-math-errno",)


def load_baked_position_kernel(sym: SymbolicKinematics, geometry) -> ctypes._CFuncPtr | None:
    """ccik_fk_position_jacobian for one robot's `geometry` folded in as constants (as `ccik
    codegen` does): fewer instructions, since CasADi evaluates the geometry-only subexpressions
    at generation. Built per robot at first use and cached on disk; None without a compiler or if
    the build fails. Callers check it against the generic kernel before relying on it."""
    g = np.ascontiguousarray(geometry, dtype=float)
    key = sym.kind.key + ":" + g.tobytes().hex()
    with _lock:
        if key in _baked:
            return _baked[key]
        fn = None
        if (sym.fk_jacobian.is_a("SXFunction") and compiler() is not None  # as load_partial_kernels
                and not os.environ.get("CCIK_NO_COMPILE")):
            try:
                n = sym.fk_jacobian.size1_in(0)
                q = ca.SX.sym("q", n)
                T, J = sym.fk_jacobian(q, ca.DM(g))
                f = ca.Function(f"{sym.fk_jacobian.name()}_baked", [q],
                                [ca.densify(ca.vertcat(T[3], T[7], T[11])), ca.densify(J[0:3 * n])], {"cse": True})
                source = _kernels_source("BAKED", {"FP": f})
                path = build_shared_library(source, f"ccik_baked_{sym.kind.model}_{sym.kind.n_sections}s", BAKED_FLAGS)
                lib = ctypes.CDLL(str(path))
                fn = lib.ccik_fk_position_jacobian_baked
                fn.argtypes = [ctypes.c_void_p] * 4
                fn.restype = ctypes.c_int
            except (OSError, RuntimeError):
                fn = None
        _baked[key] = fn
        return fn


def compiled_function(f: ca.Function, flags: tuple[str, ...] = ()) -> ca.Function | None:
    """f as compiled C: its CasADi C built once into the cache (build_shared_library, at `flags`
    or the optimisation by size) and loaded as a CasADi external Function with f's name and
    signature. None without a C compiler, with $CCIK_NO_COMPILE set, or if the build or load
    fails: callers then evaluate f itself (CasADi's virtual machine)."""
    if compiler() is None or os.environ.get("CCIK_NO_COMPILE"):
        return None
    try:
        return ca.external(f.name(), str(build_shared_library(casadi_source([f]), f.name(), tuple(flags))))
    except (RuntimeError, OSError):
        return None


_libraries: dict[str, ctypes.CDLL | None] = {}
_library_lock = threading.Lock()


def load_c_library(name: str, source, declare, quiet: bool = False) -> ctypes.CDLL | None:
    """The shared library `name`, built once per process from source() -> (C text, extra
    compiler flags) through build_shared_library (cached on disk by the text's hash), with its
    functions' ctypes signatures set by declare(lib). None without a C compiler or with
    $CCIK_NO_COMPILE set (callers then use their Python path); a build or load error raises,
    or with quiet=True gives None too."""
    with _library_lock:  # held through the build: one build per library and process
        if name not in _libraries:
            lib = None
            if compiler() is not None and not os.environ.get("CCIK_NO_COMPILE"):
                try:
                    text, flags = source()
                    lib = ctypes.CDLL(str(build_shared_library(text, name, tuple(flags))))
                    declare(lib)
                except (OSError, RuntimeError, subprocess.CalledProcessError):
                    if not quiet:
                        raise
                    lib = None
            _libraries[name] = lib
        return _libraries[name]


def csrc_source(files: tuple[str, ...], headers: tuple[str, ...] = ()) -> tuple[str, tuple[str, ...]]:
    """(C text, compiler flags) of csrc/ files, one after the other, built with -I csrc/: the text
    starts with a hash of the headers they include, so that a header change rebuilds the library."""
    tag = hashlib.sha256("".join((CSRC / h).read_text() for h in headers).encode()).hexdigest()[:16]
    return f"/* headers {tag} */\n" + "\n".join((CSRC / f).read_text() for f in files), ("-I", str(CSRC))


_extensions: dict[str, object] = {}


def load_extension(name: str, file: str, headers: tuple[str, ...] = (), disable: str | None = None):
    """The CPython extension module `name` built from csrc/`file` (with numpy's C API) at first use
    and cached like the kernels; None where it cannot be built or loaded (no compiler, no Python
    or numpy headers, $CCIK_NO_COMPILE, or the variable `disable` set): callers then use their
    ctypes or Python path. One attempt per name and process."""
    with _lock:
        if name in _extensions:
            return _extensions[name]
        _extensions[name] = None
        if compiler() is None or os.environ.get("CCIK_NO_COMPILE") or (disable and os.environ.get(disable)):
            return None
        include = sysconfig.get_paths().get("include")
        if not include or not (Path(include) / "Python.h").exists():
            return None
        try:
            text, flags = csrc_source((file,), headers)
            # the interpreter and numpy versions in the text: another Python builds its own
            source = f"/* python {sys.version.split()[0]} {sys.implementation.cache_tag} numpy {np.__version__} */\n" + text
            path = build_shared_library(source, name, ("-I", include, "-I", np.get_include(), *flags))
            loader = importlib.machinery.ExtensionFileLoader(name, str(path))
            spec = importlib.util.spec_from_file_location(name, str(path), loader=loader)
            module = importlib.util.module_from_spec(spec)
            loader.exec_module(module)
        except Exception:  # any build or load problem: the caller's other path works everywhere
            return None
        _extensions[name] = module
        return module


def load_fastcall():
    """The `ccik_fastcall` extension module (csrc/ccik_fastcall.c), built at first use beside the
    kernels; None where it cannot be built (no compiler, no Python or numpy headers), and then
    Model uses ctypes. CCIK_NO_FASTCALL=1 disables it."""
    return load_extension("ccik_fastcall", "ccik_fastcall.c", disable="CCIK_NO_FASTCALL")
