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
import json
import os
import shutil
import subprocess
import tempfile
import sys
import threading
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from .models.chain import Kind, SymbolicKinematics

CFLAGS = ("-O2", "-fPIC", "-shared", "-std=c99")
_lock = threading.Lock()
_loaded: dict[str, "Kernels"] = {}
# No factor here: `ccik bench fk` measures it and README.md quotes it (docs/figures/figures.json).
NO_COMPILER_WARNING = ("ccik: no C compiler found; evaluating models with CasADi's virtual machine, "
                       "many times slower per call than compiled C (`ccik bench fk` measures it). Install gcc "
                       "or set $CC (unset CCIK_NO_COMPILE) for the compiled path.")

WRAPPER = r"""
/* ccik wrapper: input checks and batching around the CasADi-generated functions above. */
#include <math.h>
#define CCIK_NQ {nq}
#define CCIK_NG {ng}

/* 0 if every length is finite and positive, else 1 + index of the first bad one. */
static int ccik_check_lengths(const casadi_real *q) {{
  int i;
  for (i = 0; i < CCIK_NQ; ++i) if (!(q[i] > 0.0) || !isfinite(q[i])) return i + 1;
  return 0;
}}

/* 0 if all finite, else −(1 + index of the first non-finite entry). */
static int ccik_check_output(const casadi_real *x, int n) {{
  int i;
  for (i = 0; i < n; ++i) if (!isfinite(x[i])) return -(i + 1);
  return 0;
}}

int ccik_fk(const casadi_real *q, const casadi_real *geometry, casadi_real *tip_pose) {{
  const casadi_real *arg[{fk_arg}]; casadi_real *res[{fk_res}];
  casadi_int iw[{fk_iw} + 1]; casadi_real w[{fk_w} + 1];
  int bad = ccik_check_lengths(q);
  if (bad) return bad;
  arg[0] = q; arg[1] = geometry; res[0] = tip_pose;
  {fk_name}(arg, res, iw, w, 0);
  return ccik_check_output(tip_pose, 16);
}}

/* Returns −(1 + 16 + j) when Jacobian entry j (row-major) is not finite. */
int ccik_fk_jacobian(const casadi_real *q, const casadi_real *geometry, casadi_real *tip_pose,
                     casadi_real *jacobian) {{
  const casadi_real *arg[{fj_arg}]; casadi_real *res[{fj_res}];
  casadi_int iw[{fj_iw} + 1]; casadi_real w[{fj_w} + 1];
  int bad = ccik_check_lengths(q);
  if (bad) return bad;
  arg[0] = q; arg[1] = geometry; res[0] = tip_pose; res[1] = jacobian;
  {fj_name}(arg, res, iw, w, 0);
  bad = ccik_check_output(tip_pose, 16);
  if (bad) return bad;
  bad = ccik_check_output(jacobian, 6 * CCIK_NQ);
  return bad ? bad - 16 : 0;
}}

/* N configurations, row-major (N, NQ) → (N, 16). Non-finite results are left for the caller. */
void ccik_fk_batch(long n, const casadi_real *q, const casadi_real *geometry, casadi_real *tip_pose) {{
  const casadi_real *arg[{fk_arg}]; casadi_real *res[{fk_res}];
  casadi_int iw[{fk_iw} + 1]; casadi_real w[{fk_w} + 1];
  long k;
  arg[1] = geometry;
  for (k = 0; k < n; ++k) {{
    arg[0] = q + k * CCIK_NQ; res[0] = tip_pose + 16 * k;
    {fk_name}(arg, res, iw, w, 0);
  }}
}}

/* fk_batch with every check of ccik_fk: −1 when all N rows are fine, else the first bad row
 * (its inputs not finite and positive, or its pose not finite); rows after it are not computed. */
long ccik_fk_batch_checked(long n, const casadi_real *q, const casadi_real *geometry, casadi_real *tip_pose) {{
  long k;
  for (k = 0; k < n; ++k)
    if (ccik_fk(q + k * CCIK_NQ, geometry, tip_pose + 16 * k)) return k;
  return -1;
}}

/* N configurations → tip poses (N, 16) and Jacobians (N, 6·NQ); rc[k] as ccik_fk_jacobian's. */
void ccik_fk_jacobian_batch(long n, const casadi_real *q, const casadi_real *geometry, casadi_real *tip_pose,
                            casadi_real *jacobian, int *rc) {{
  long k;
  for (k = 0; k < n; ++k)
    rc[k] = ccik_fk_jacobian(q + k * CCIK_NQ, geometry, tip_pose + 16 * k, jacobian + 6 * CCIK_NQ * k);
}}
"""


def compiler() -> str | None:
    """The C compiler to use ($CC, else cc or gcc on PATH), or None."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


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


def kernel_source(sym: SymbolicKinematics) -> str:
    fk, fj = sym.fk_rowmajor, sym.fk_jacobian
    return casadi_source([fk, fj]) + WRAPPER.format(
        nq=fk.size1_in(0), ng=fk.size1_in(1),
        fk_name=fk.name(), fk_arg=fk.sz_arg(), fk_res=fk.sz_res(), fk_iw=fk.sz_iw(), fk_w=fk.sz_w(),
        fj_name=fj.name(), fj_arg=fj.sz_arg(), fj_res=fj.sz_res(), fj_iw=fj.sz_iw(), fj_w=fj.sz_w(),
    )


def build_shared_library(source: str, name: str, extra_flags: tuple[str, ...] = ()) -> Path:
    """Compile C source to a shared library in the cache (reused when the source is unchanged).

    Each library has a sidecar recording its size and SHA-256; a cached file that does not match
    it (truncated by a full disk or a killed copy, or without a record) is rebuilt, with one warning."""
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set $CC or install cc/gcc)")
    flags = CFLAGS + tuple(extra_flags)
    digest = hashlib.sha256((source + "\0" + cc + "\0" + " ".join(flags)).encode()).hexdigest()[:20]
    out_dir = cache_dir()
    out_dir.mkdir(parents=True, exist_ok=True)  # an OSError names the folder (the CLI adds the variable)
    lib = out_dir / f"{name}_{digest}.so"
    sidecar = _sidecar(lib)
    if lib.exists() or sidecar.exists():
        # Verified by size and SHA-256 from the sidecar, never by loading: mapping a truncated
        # library in-process can kill the interpreter with SIGBUS.
        problem = _damaged(lib)
        if problem is None:
            return lib
        # No record (a cache from an older ccik, or another process between its two renames) or no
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
        proc = subprocess.run([cc, *flags, "-o", tmp_lib.name, src.name, "-lm"], capture_output=True, text=True,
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


PARTIAL_WRAPPER = r"""
/* ccik partial kernels: parts of fk_jacobian, from the same CasADi expressions (CasADi keeps only
 * the nodes an output needs, so every entry is computed by the same operations as there). */
#include <math.h>
#define CCIK_NQ {nq}

static int ccik_check_lengths(const casadi_real *q) {{
  int i;
  for (i = 0; i < CCIK_NQ; ++i) if (!(q[i] > 0.0) || !isfinite(q[i])) return i + 1;
  return 0;
}}

/* Tip position and rows 0-2 of the Jacobian: writes T[3], T[7], T[11] and J[0 .. 3 NQ) only, the
 * entries a position-target IK reads.  Return codes as ccik_fk_jacobian's (for those entries). */
int ccik_fk_position_jacobian(const casadi_real *q, const casadi_real *geometry, casadi_real *T,
                              casadi_real *J) {{
  const casadi_real *arg[{fp_arg}]; casadi_real *res[{fp_res}];
  casadi_int iw[{fp_iw} + 1]; casadi_real w[{fp_w} + 1];
  casadi_real p[3];
  int i, bad = ccik_check_lengths(q);
  if (bad) return bad;
  arg[0] = q; arg[1] = geometry; res[0] = p; res[1] = J;
  {fp_name}(arg, res, iw, w, 0);
  T[3] = p[0]; T[7] = p[1]; T[11] = p[2];
  for (i = 0; i < 3; ++i) if (!isfinite(p[i])) return -(1 + 4 * i + 3);
  for (i = 0; i < 3 * CCIK_NQ; ++i) if (!isfinite(J[i])) return -(1 + 16 + i);
  return 0;
}}

/* N configurations (N, NQ) -> Jacobians (N, 6 NQ) only; rc[k] as ccik_fk_jacobian's for row k
 * (0, 1 + index of a bad length, or -(1 + 16 + j) for a non-finite entry j). */
void ccik_jacobian_batch(long n, const casadi_real *q, const casadi_real *geometry, casadi_real *jacobian,
                         int *rc) {{
  const casadi_real *arg[{jo_arg}]; casadi_real *res[{jo_res}];
  casadi_int iw[{jo_iw} + 1]; casadi_real w[{jo_w} + 1];
  long k;
  int i, bad;
  arg[1] = geometry;
  for (k = 0; k < n; ++k) {{
    casadi_real *Jk = jacobian + 6 * CCIK_NQ * k;
    bad = ccik_check_lengths(q + k * CCIK_NQ);
    if (!bad) {{
      arg[0] = q + k * CCIK_NQ; res[0] = Jk;
      {jo_name}(arg, res, iw, w, 0);
      for (i = 0; i < 6 * CCIK_NQ; ++i) if (!isfinite(Jk[i])) {{ bad = -(1 + 16 + i); break; }}
    }}
    rc[k] = bad;
  }}
}}
"""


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
    return casadi_source([fp, jo]) + PARTIAL_WRAPPER.format(
        nq=fp.size1_in(0),
        fp_name=fp.name(), fp_arg=fp.sz_arg(), fp_res=fp.sz_res(), fp_iw=fp.sz_iw(), fp_w=fp.sz_w(),
        jo_name=jo.name(), jo_arg=jo.sz_arg(), jo_res=jo.sz_res(), jo_iw=jo.sz_iw(), jo_w=jo.sz_w(),
    )


@dataclass
class PartialKernels:
    """ctypes entry points of one Kind's partial kernels (PARTIAL_WRAPPER)."""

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


BAKED_WRAPPER = r"""
/* ccik baked position kernel: ccik_fk_position_jacobian with one robot's geometry folded into the
 * generated code as constants (the geometry argument is ignored). */
#include <math.h>
#define CCIK_NQ {nq}

int ccik_fk_position_jacobian_baked(const casadi_real *q, const casadi_real *geometry, casadi_real *T,
                                    casadi_real *J) {{
  const casadi_real *arg[{fp_arg}]; casadi_real *res[{fp_res}];
  casadi_int iw[{fp_iw} + 1]; casadi_real w[{fp_w} + 1];
  casadi_real p[3];
  int i;
  (void)geometry;
  for (i = 0; i < CCIK_NQ; ++i) if (!(q[i] > 0.0) || !isfinite(q[i])) return i + 1;
  arg[0] = q; res[0] = p; res[1] = J;
  {fp_name}(arg, res, iw, w, 0);
  T[3] = p[0]; T[7] = p[1]; T[11] = p[2];
  for (i = 0; i < 3; ++i) if (!isfinite(p[i])) return -(1 + 4 * i + 3);
  for (i = 0; i < 3 * CCIK_NQ; ++i) if (!isfinite(J[i])) return -(1 + 16 + i);
  return 0;
}}
"""

_baked: dict[str, ctypes._CFuncPtr | None] = {}
# sqrt inlined as one instruction (correctly rounded either way: the same values, no errno).
BAKED_FLAGS = ("-fno-math-errno",)


def load_baked_position_kernel(sym: SymbolicKinematics, geometry) -> ctypes._CFuncPtr | None:
    """ccik_fk_position_jacobian for one robot's `geometry` folded in as constants (as `ccik
    codegen` does): fewer instructions, since CasADi evaluates the geometry-only subexpressions
    at generation. Built per robot at first use and cached on disk; None without a compiler or if
    the build fails. Callers check it against the generic kernel before relying on it."""
    import numpy as np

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
                source = casadi_source([f]) + BAKED_WRAPPER.format(
                    nq=n, fp_name=f.name(), fp_arg=f.sz_arg(), fp_res=f.sz_res(), fp_iw=f.sz_iw(), fp_w=f.sz_w())
                path = build_shared_library(source, f"ccik_baked_{sym.kind.model}_{sym.kind.n_sections}s", BAKED_FLAGS)
                lib = ctypes.CDLL(str(path))
                fn = lib.ccik_fk_position_jacobian_baked
                fn.argtypes = [ctypes.c_void_p] * 4
                fn.restype = ctypes.c_int
            except (OSError, RuntimeError):
                fn = None
        _baked[key] = fn
        return fn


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


_fastcall = None
_fastcall_tried = False
CSRC = Path(__file__).resolve().parent / "csrc"


def load_fastcall():
    """The `ccik_fastcall` extension module (csrc/ccik_fastcall.c), built at first use beside the
    kernels; None where it cannot be built (no compiler, no Python or numpy headers), and then
    Model uses ctypes. CCIK_NO_FASTCALL=1 disables it."""
    global _fastcall, _fastcall_tried
    with _lock:
        if _fastcall_tried:
            return _fastcall
        _fastcall_tried = True
        if compiler() is None or os.environ.get("CCIK_NO_COMPILE") or os.environ.get("CCIK_NO_FASTCALL"):
            return None
        try:
            import importlib.machinery
            import importlib.util
            import sysconfig

            import numpy as np

            include = sysconfig.get_paths().get("include")
            if not include or not (Path(include) / "Python.h").exists():
                return None
            source = (f"/* python {sys.version.split()[0]} {sys.implementation.cache_tag} "
                      f"numpy {np.__version__} */\n" + (CSRC / "ccik_fastcall.c").read_text())
            path = build_shared_library(source, "ccik_fastcall", ("-I", include, "-I", np.get_include()))
            loader = importlib.machinery.ExtensionFileLoader("ccik_fastcall", str(path))
            spec = importlib.util.spec_from_file_location("ccik_fastcall", str(path), loader=loader)
            module = importlib.util.module_from_spec(spec)
            loader.exec_module(module)
            _fastcall = module
        except Exception:  # any build or load problem: the ctypes path works everywhere
            _fastcall = None
        return _fastcall
