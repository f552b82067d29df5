"""Generated C for a controller built with tasks (ResolvedRateController(model, dt, tasks=[...],
constraints=[...])): the same assembled CasADi Function as the Python controller, the same stage
driver (csrc/ccik_stages.c) and csrc/ccik_qp.c; task targets and obstacle parameters are inputs.

    ccik.codegen.generate_task_controller(ctrl, "out/")   (or ccik.codegen.generate(model, "out/",
                                                            controller=ctrl))
    lib = ccik.codegen.tasks.build_task_controller("out/")  # cc → out/<prefix>_tasks.so
    c = TaskControllerC("out/", ctrl)                        # a ctypes binding, for checks

Files: ccik_real.h, ccik_qp.{h,c}, ccik_stages.{h,c} (copied), ccik_tasks.c (the generated
Function, the driver's glue, the robot's static limits; templates/tasks_controller.c.in),
ccik_tasks.h (sizes, parameter layout, `ccik_tasks_step`), README.md and the folder manifest;
with a prefix P every exported name and file carries it as in generate (P_tasks_step,
P-tasks.c, ...). Double precision only: precision="float" is refused. The limit box, sum targets and user row
bounds are outputs of the assembled Function (as in Python); the robot's static rate box is
baked; a q-dependent rate limit (nonlinear pressure maps) is refused.
"""

from __future__ import annotations

import ctypes
import json
import os
import re
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ..compiled import CSRC, casadi_source, compiler
from ..control.assemble import limit_data_values
from . import folder
from .conventions import WARN_CFLAGS, Generated, apply_prefix, check_prefix, parse_what, render
from .folder import MANIFEST

COPIED = ("ccik_real.h", "ccik_qp.h", "ccik_qp.c", "ccik_stages.h", "ccik_stages.c")
SOURCES = ("ccik_qp.c", "ccik_stages.c", "ccik_tasks.c")

def _carray(values) -> str:
    vals = [float(v) for v in np.asarray(values, dtype=float).ravel()]
    if not vals:
        return "0"
    return ", ".join("INFINITY" if v == np.inf else "-INFINITY" if v == -np.inf else repr(v) for v in vals)


def _stages(controller):
    st = getattr(controller, "_stages", None)
    if st is None:
        raise ValueError("controller: a ResolvedRateController built with tasks= (or configuration-dependent "
                         "constraints=); the default controller's C is ccik.codegen.generate(..., what='controller')")
    if controller.limits.dynamic:
        raise ValueError("controller: the generated task controller bakes static limits; this robot has a "
                         "q-dependent rate limit (a nonlinear pressure map)")
    return st


# CasADi's C, made clean under the folder's strict warnings: a real used as a condition is
# compared with 0 (clang's -Wfloat-conversion), INFINITY (a float) is cast to casadi_real
# (-Wdouble-promotion), and the parameters a printed function leaves unused are cast to void.
_CASADI_FIXES = (
    (re.compile(r"\((a\d+)\?"), r"(\1!=0?"),
    (re.compile(r"\(!(a\d+)\)"), r"(\1==0)"),
    (re.compile(r"#define casadi_inf INFINITY\b"), "#define casadi_inf ((casadi_real)INFINITY)"),
)
_CASADI_DEFINITION = re.compile(r"^((?:static |CASADI_SYMBOL_EXPORT )[^;\n]*?\b\w+\(([^()]*)\) \{)$", re.MULTILINE)


def _strict_casadi(text: str) -> str:
    """CasADi's printed C with the changes of _CASADI_FIXES (the same arithmetic)."""
    for pattern, repl in _CASADI_FIXES:
        text = pattern.sub(repl, text)

    def unused(m: re.Match) -> str:
        names = [p.split()[-1].lstrip("*") for p in m.group(2).split(",") if p.strip() not in ("", "void")]
        names = [n for n in names if n in ("arg", "res", "iw", "w", "mem")]
        return m.group(1) + "".join(f" (void){n};" for n in names)

    return _CASADI_DEFINITION.sub(unused, text)


def _check_options(precision, what) -> None:
    """The options of ccik.codegen.generate that a task-controller folder cannot honour, refused by name."""
    if precision != "double":
        raise ValueError(f"precision: the task controller is generated in double only (its CasADi Function "
                         f"and the stage driver are double), got {precision!r}; use precision='double' "
                         "(the fk/jacobian/ik/controller folders also take 'float')")
    if what is not None:
        if parse_what(what) != ("fk", "jacobian"):
            raise ValueError(f"what: a task-controller folder holds the task controller only, got {what!r}; "
                             "generate the fk/jacobian/ik/controller parts into another folder with another prefix")


def sources(controller, prefix: str = "ccik") -> dict[str, bytes]:
    """The folder's files (name → bytes), manifest excluded, every exported name carrying prefix."""
    st = _stages(controller)
    a, L, n = st.assembly, controller.limits, controller.n
    head = limit_data_values(L, controller.model)
    m_eq, m_u = L.S.shape[0], L.C.shape[0]
    f, m = a.function, a.margin
    files = {name: (CSRC / name).read_bytes() for name in COPIED}
    tasks = ", ".join(type(t).__name__ for t in st.tasks)
    common = dict(ROBOT=controller.model.robot.name, N=n, DT=repr(float(controller.dt)), TASKS=tasks)
    files["ccik_tasks.c"] = render(
        "tasks_controller.c.in", **common, CASADI=_strict_casadi(casadi_source([f, m])),
        M_EQ=m_eq, M_U=m_u, N_HEAD=head.shape[0], N_HEAD1=max(head.shape[0], 1), LIMIT_HEAD=_carray(head),
        N_TASK=a.n_task_params, N_TASK1=max(a.n_task_params, 1), TASK_DEFAULTS=_carray(st.task_parameters()),
        N_CONFIG=st._config.shape[0], CONFIG=_carray(st._config), NS=len(a.stages),
        M_STAGE=", ".join(str(f.size1_out(3 * k + 2)) for k in range(len(a.stages))),
        F=f.name(), M=m.name(), F_ARG=f.sz_arg(), F_RES=f.sz_res(), F_IW=f.sz_iw(), F_W=f.sz_w(), N_OUT=f.n_out(),
        M_ARG=m.sz_arg(), M_RES=m.sz_res(), M_IW=m.sz_iw(), M_W=m.sz_w(),
        N_E=f.size1_out(3 * len(a.stages)), M_H=len(a.row_labels)).encode()
    if a.n_user_rows != m_u:  # the glue's m_u is the assembly's; LimitSet's C holds the same rows
        raise RuntimeError(f"task controller: {a.n_user_rows} user rows in the assembly, {m_u} in the limits")
    offs = []
    for t, (s_t, s_f), (s_w, s_k) in zip(st.tasks, a.param_slices, a.tuning_slices):
        name = "".join(ch if ch.isalnum() else "_" for ch in type(t).__name__).upper()
        k = len(offs)
        offs.append(f"#define CCIK_TASKS_TASK{k}_TARGET {s_t.start} /* {type(t).__name__}: {t.n_parameters} */\n"
                    f"#define CCIK_TASKS_TASK{k}_FEEDFORWARD {s_f.start} /* {name} */\n"
                    f"#define CCIK_TASKS_TASK{k}_WEIGHT {s_w.start}\n#define CCIK_TASKS_TASK{k}_GAIN {s_k.start}")
    for j, c in enumerate(st.climits):
        offs.append(f"#define CCIK_TASKS_LIMIT{j}_PARAMS {a.limit_param_layout[j].start} "
                    f"/* {type(c).__name__}: {c.n_parameters} */")
    lim_off = min([a.limit_param_layout[j].start for j in range(len(st.climits))] or [a.n_limit_params])
    files["ccik_tasks.h"] = render(
        "tasks_controller.h.in", **common, N_TASK=a.n_task_params, N_LIM=a.n_limit_params, LIM_OFF=lim_off,
        N_E=st._e.shape[0], N_ACTIVE=st._active.size, OFFSETS="\n".join(offs)).encode()
    files["README.md"] = render("tasks_README.md.in", **common, PREFIX=prefix, WARNFLAGS=WARN_CFLAGS,
                                 SOURCES=" ".join(SOURCES)).encode()
    return apply_prefix(files, prefix)


def generate_task_controller(controller, out_dir, force: bool = False, prefix: str = "ccik",
                             precision: str = "double", what=None):
    """Write the task controller's C folder (module docstring) into out_dir. The folder rules of
    ccik.codegen.generate hold: only a new, empty or ccik-written folder unless force. prefix:
    as generate's (every exported name and file carries it). precision: "double" only; what:
    None (or generate's default): other values are refused by name rather than ignored."""
    _stages(controller)
    check_prefix(prefix)
    _check_options(precision, what)
    out = folder.check_out_dir(out_dir)
    folder.plan(out, {}, (), force=force)
    files = sources(controller, prefix)
    names = [next(iter(apply_prefix({s: b""}, prefix))) for s in SOURCES]
    manifest = {"generator": "ccik.codegen.tasks", "prefix": prefix, "precision": "double",
                "robot": controller.model.robot.name, "sources": names,
                "what": ["tasks"], "n_actuators": controller.n, "dt": float(controller.dt),
                "files": {name: folder.sha256(data) for name, data in files.items()}}
    files[MANIFEST] = json.dumps(manifest, indent=2).encode()
    stale, products = folder.plan(out, files, names, force=force, prefix=prefix)
    removed = folder.write(out, files, stale, products)
    return Generated(out, tuple(names), ("tasks",), "double", controller.n, tuple(files), tuple(removed))


def _folder_layout(out: Path) -> tuple[str, list[str]]:
    """(prefix, sources) of a generated task-controller folder, from its manifest."""
    try:
        manifest = json.loads((out / MANIFEST).read_text())
        prefix, names = manifest.get("prefix", "ccik"), manifest["sources"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        raise ValueError(f"out_dir {out}: no readable task-controller manifest ({MANIFEST}); generate it first") from None
    if manifest.get("generator") != "ccik.codegen.tasks" or not isinstance(prefix, str) \
            or not isinstance(names, list) or not all(isinstance(s, str) and "/" not in s for s in names):
        raise ValueError(f"out_dir {out}: {MANIFEST} is not a task-controller folder's")
    return prefix, names


def build_task_controller(out_dir) -> Path:
    """Compile the folder's sources into out_dir/<prefix>_tasks.so (a new file renamed into place)."""
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set $CC or install cc/gcc)")
    out = Path(out_dir)
    prefix, names = _folder_layout(out)
    target = out / f"{prefix}_tasks.so"
    if target.is_symlink():
        raise ValueError(f"{target} is a link; not writing through it")
    with tempfile.TemporaryDirectory(dir=out) as tmp:
        lib = Path(tmp) / target.name
        proc = subprocess.run([cc, "-O1", "-std=c99", "-fPIC", "-shared", "-o", str(lib),
                               *[str(out / s) for s in names], "-lm"], capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"C compilation of {out} failed:\n{proc.stderr[-2000:]}")
        os.replace(lib, target)
    return target


class TaskControllerC:
    """A ctypes binding of a built task-controller folder (for checks against the Python one):
    step(q, p_task, p_lim) → (dq, status). p_lim's constraint entries are the caller's."""

    def __init__(self, out_dir, n: int, n_task: int, n_lim: int):
        prefix, _ = _folder_layout(Path(out_dir))
        self.lib = ctypes.CDLL(str(Path(out_dir) / f"{prefix}_tasks.so"))
        work_size, iwork_size = getattr(self.lib, f"{prefix}_tasks_work_size"), getattr(self.lib, f"{prefix}_tasks_iwork_size")
        work_size.restype = iwork_size.restype = ctypes.c_size_t
        self.work = np.zeros(work_size())
        self.iwork = np.zeros(iwork_size(), np.intc)
        self.n, self.dq, self.info = n, np.zeros(n), np.zeros(8)
        self.p_lim = np.zeros(n_lim)
        self.limit_params = getattr(self.lib, f"{prefix}_tasks_limit_params")
        self.limit_params.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        self.f = getattr(self.lib, f"{prefix}_tasks_step")
        self.f.argtypes = [ctypes.c_void_p] * 9
        self.f.restype = ctypes.c_int

    def step(self, q, p_task, p_lim=None):
        q = np.ascontiguousarray(q, dtype=float)
        p_task = np.ascontiguousarray(p_task, dtype=float)
        if p_lim is not None:
            self.p_lim[:] = p_lim
        st = self.f(q.ctypes.data, p_task.ctypes.data if p_task.size else None, self.p_lim.ctypes.data,
                    self.dq.ctypes.data, None, None, self.info.ctypes.data, self.work.ctypes.data,
                    self.iwork.ctypes.data)
        return self.dq.copy(), int(st)
