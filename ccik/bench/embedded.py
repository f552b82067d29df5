"""`ccik bench embedded`: the generated C on an emulated Cortex-M4F, bare metal.

Each entry point of a generated folder (double, and float) is linked alone into a bare-metal
program (ccik/csrc/bench/embedded: start-up, SysTick, semihosting) for `qemu-system-arm -M
mps2-an386 -icount shift=0`, in which one instruction is one nanosecond of virtual time, so the
SysTick (processor clock) counts instructions; a loop of a known instruction count calibrates
the ticks. Per entry point: the text it adds to the program (linked with --gc-sections, against
the same program calling nothing), the worst stack of its call (stack painting), and the
instructions per call (BENCH_N calls). The IK is also measured on a set of IK_SET_SIZE targets
(tips of seeded random in-limit configurations, each solved once from the example's start), since
its cost depends on the target: converged count, median and largest instructions, worst stack and
largest error. Every qemu run is bounded by a timeout.

`python -m ccik.bench.embedded --write FILE` writes the table as JSON; the figures shipped in
ccik/codegen/embedded_figures.json (the generated README's) come from that command.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..codegen import generate
from ..codegen.generate import example_motion, ik_example
from ..compiled import CSRC

HERE = CSRC / "bench" / "embedded"
M4F_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16")
OPT = "-Os"
QEMU_TIMEOUT_S = 120.0
QEMU = ("qemu-system-arm", "-M", "mps2-an386", "-icount", "shift=0", "-nographic", "-monitor", "none",
        "-serial", "none", "-semihosting-config", "enable=on,target=native", "-kernel")
ENTRIES = ("fk", "jacobian", "fk_jacobian", "controller_step", "ik_solve_position")
IK_SET_SIZE = 40
IK_SET_SEED = 20261222


@dataclass(frozen=True)
class Row:
    robot: str
    precision: str
    entry: str
    text_bytes: int      # code + read-only data the entry point adds (gc-sections)
    stack_bytes: int     # worst stack of one call (painted words overwritten)
    instructions: float  # per call (SysTick, calibrated)
    status: int          # the call's return code (0: ok)
    soft_double: bool    # the linked program calls __aeabi_d* (software double)
    position_error: float | None  # IK: |p - p*| [m] of the solve on the target (else None)
    instructions_per_tick: float  # calibration: 40 on mps2-an386 (25 MHz SysTick, 1 ns per instruction)


@dataclass(frozen=True)
class IKSet:
    """`ccik_ik_solve_position` on IK_SET_SIZE seeded random reachable targets, one solve each."""

    robot: str
    precision: str
    targets: int
    converged: int                 # return code 0
    median_instructions: float
    max_instructions: float
    worst_stack_bytes: int
    max_position_error: float      # [m], |p - p*| by the library's own FK, over every target (to 1e-9 m)
    max_iterations: int


def ik_set_targets(model, size: int = IK_SET_SIZE, seed: int = IK_SET_SEED) -> np.ndarray:
    """(size, 3) [m]: tips of uniform random in-limit configurations (sums and rows held)."""
    from .ik_sets import _uniform

    Q = _uniform(np.random.default_rng(seed), model.robot, size)
    return np.array([model.fk(q)[:3, 3] for q in Q])


def missing_tools() -> str | None:
    """None when arm-none-eabi-gcc and qemu-system-arm are on PATH, else what is missing."""
    need = {"arm-none-eabi-gcc": "gcc-arm-none-eabi libnewlib-arm-none-eabi",
            "qemu-system-arm": "qemu-system-arm"}
    gone = [f"{tool} (Debian package: {pkg})" for tool, pkg in need.items() if shutil.which(tool) is None]
    return "missing " + ", ".join(gone) if gone else None


def _c_list(values) -> str:
    return "{" + ", ".join(repr(float(v)) for v in np.ravel(values)) + "}"


def _entry_header(entry: str | None, model, precision: str) -> str:
    """bench_entry.h: the data, set-up and call of one entry point (None: calls nothing)."""
    _, q = example_motion(model)
    lines = ['#include "ccik.h"', "#define BENCH_N 20u"]
    data = f"static const ccik_real q[CCIK_NQ] = {_c_list(q)}; static ccik_real T[16], J[6 * CCIK_NQ];"
    setup, call = "", "0"
    if entry == "fk":
        call = "ccik_fk(q, T)"
    elif entry == "jacobian":
        call = "ccik_jacobian(q, J)"
    elif entry == "fk_jacobian":
        call = "ccik_fk_jacobian(q, T, J)"
    elif entry == "controller_step":
        tip = model.fk(q)[:3, 3] + np.array([1e-3, 0.0, 0.0])  # 1 mm away: a step that moves
        data += (" static ccik_controller ctrl; static ccik_reference ref; static ccik_controller_result res;"
                 " static ccik_real qn[CCIK_NQ];")
        setup = (f"ccik_controller_init(&ctrl, (ccik_real)0.01); ref.position[0] = (ccik_real){float(tip[0])!r}; "
                 f"ref.position[1] = (ccik_real){float(tip[1])!r}; ref.position[2] = (ccik_real){float(tip[2])!r};")
        call = "ccik_controller_step(&ctrl, q, &ref, qn, &res)"
    elif entry == "ik_solve_position":
        p, q0 = ik_example(model)
        data += (f" static const ccik_real p[3] = {_c_list(p)}; static ccik_real qs[CCIK_NQ];"
                 " static ccik_ik_workspace ws; static ccik_ik_info info;")
        if q0 is not None:
            data += f" static const ccik_real q0[CCIK_NQ] = {_c_list(q0)};"
        call = f"ccik_ik_solve_position(p, {'NULL' if q0 is None else 'q0'}, qs, &info, &ws)"
        lines.append('#define BENCH_REPORT bench_put_u("error_pm ", (uint32_t)(info.position_error * (ccik_real)1e12)); '
                     'bench_put_u("iterations ", (uint32_t)info.iterations);')
        P = ik_set_targets(model)
        data += f" static const ccik_real P[{len(P)}][3] = {{{', '.join(_c_list(p) for p in P)}}};"
        lines += [f"#define BENCH_SET_N {len(P)}u",
                  f"#define BENCH_SET_CALL(k) ccik_ik_solve_position(P[k], {'NULL' if q0 is None else 'q0'}, qs, &info, &ws)",
                  '#define BENCH_SET_REPORT(k) bench_put_u("set_error_nm ", (uint32_t)(info.position_error * '
                  '(ccik_real)1e9)); bench_put_u("set_iterations ", (uint32_t)info.iterations);']
    else:
        data += " (void)q; (void)T; (void)J;"
    lines += [f"#define BENCH_DATA {data}", f"#define BENCH_SETUP {setup}", f"#define BENCH_CALL {call}"]
    return "\n".join(lines) + "\n"


def _build(folder: Path, work: Path, entry: str | None, model, precision: str) -> Path:
    work.mkdir(parents=True, exist_ok=True)
    (work / "bench_entry.h").write_text(_entry_header(entry, model, precision))
    manifest = json.loads((folder / "ccik_codegen.json").read_text())
    sources = [str(folder / s) for s in manifest["sources"]]
    elf = work / "bench.elf"
    cmd = ["arm-none-eabi-gcc", "-std=c99", OPT, *M4F_FLAGS, "-ffunction-sections", "-fdata-sections",
           "-I", str(work), "-I", str(folder), str(HERE / "startup.c"), str(HERE / "harness.c"), *sources,
           "-T", str(HERE / "link.ld"), "-nostartfiles", "--specs=nosys.specs", "-Wl,--gc-sections",
           "-lm", "-o", str(elf)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"arm-none-eabi-gcc failed for {entry or 'the empty program'}:\n{proc.stderr[-2000:]}")
    return elf


def _text_size(elf: Path) -> int:
    out = subprocess.run(["arm-none-eabi-size", "-A", str(elf)], capture_output=True, text=True, check=True).stdout
    return sum(int(line.split()[1]) for line in out.splitlines() if line.startswith((".text", ".ARM.exidx")))


def _soft_double(elf: Path) -> bool:
    out = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    return any(line.split()[-1].startswith("__aeabi_d") for line in out.splitlines() if line.strip())


def _run_qemu(elf: Path) -> dict[str, int]:
    try:
        proc = subprocess.run([*QEMU, str(elf)], capture_output=True, text=True, timeout=QEMU_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"qemu did not finish {elf.name} within {QEMU_TIMEOUT_S:.0f} s") from None
    values = {}
    for line in (proc.stdout + proc.stderr).splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[1].isdigit():
            if parts[0].startswith("set_"):  # one line per input of the set
                values.setdefault(parts[0], []).append(int(parts[1]))
            else:
                values[parts[0]] = int(parts[1])
    if proc.returncode != 0 or "ticks" not in values:
        raise RuntimeError(f"qemu run of {elf} failed (exit {proc.returncode}): {proc.stdout[-500:]}{proc.stderr[-500:]}")
    return values


def measure(model, precision: str, entries=ENTRIES, work=None, ik_sets: list | None = None) -> list[Row]:
    """The rows for one model in one precision (the IK set's figures appended to `ik_sets`)."""
    what = "fk,jacobian,controller,ik"
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(work or tmp)
        folder = root / f"{model.robot.name}-{precision}"
        generate(model, folder, what=what, precision=precision, force=True)
        base = _text_size(_build(folder, root / "empty", None, model, precision))
        rows = []
        for entry in entries:
            elf = _build(folder, root / entry, entry, model, precision)
            v = _run_qemu(elf)
            per_tick = v["calib_insns"] / v["calib_ticks"]
            rows.append(Row(model.robot.name, precision, entry, _text_size(elf) - base, v["stack"],
                            v["ticks"] * per_tick / v["calls"], v["rc"], _soft_double(elf),
                            v["error_pm"] * 1e-12 if "error_pm" in v else None, per_tick))
            if "set_ticks" in v and ik_sets is not None:
                ins = np.array(v["set_ticks"]) * per_tick
                ik_sets.append(IKSet(model.robot.name, precision, len(ins), sum(rc == 0 for rc in v["set_rc"]),
                                     float(np.median(ins)), float(ins.max()), max(v["set_stack"]),
                                     max(v["set_error_nm"]) * 1e-9, max(v["set_iterations"])))
        return rows


def table(rows) -> str:
    lines = [f"{'robot':8s} {'precision':9s} {'entry point':20s} {'text [B]':>9s} {'stack [B]':>9s} "
             f"{'instructions':>12s}  status  soft-double  IK error [m]"]
    for r in rows:
        lines.append(f"{r.robot:8s} {r.precision:9s} {r.entry:20s} {r.text_bytes:9d} {r.stack_bytes:9d} "
                     f"{r.instructions:12.0f}  {r.status:6d}  {'yes' if r.soft_double else 'no':11s}  "
                     f"{'' if r.position_error is None else f'{r.position_error:.2e}'}")
    return "\n".join(lines)


def run(args) -> dict:
    from ..model import make_model
    from ..robot_file import load_robot

    why = missing_tools()
    if why:
        print(f"skipped: {why}; `ccik bench embedded` needs both (nothing was measured)")
        return {"skipped": why}
    robot = load_robot(getattr(args, "robot", None) or "octarm")
    model = make_model(robot, "allen")
    print(f"target: qemu-system-arm -M mps2-an386 (Cortex-M4F) -icount shift=0; arm-none-eabi-gcc {OPT} "
          f"{' '.join(M4F_FLAGS)}; instructions counted, not timed (no cycle model)")
    sets: list[IKSet] = []
    rows = measure(model, "double", ik_sets=sets) + measure(model, "float", ik_sets=sets)
    print(table(rows))
    for s in sets:
        print(f"ik_solve_position on {s.targets} random reachable targets ({s.precision}): {s.converged}/{s.targets} "
              f"converged; instructions median {s.median_instructions:.0f}, max {s.max_instructions:.0f}; worst "
              f"stack {s.worst_stack_bytes} B; largest error "
              f"{'below 1e-9' if s.max_position_error == 0 else f'{s.max_position_error:.1e}'} m; up to {s.max_iterations} "
              "iterations")
    return {"rows": [asdict(r) for r in rows], "ik_sets": [asdict(s) for s in sets], "flags": [OPT, *M4F_FLAGS]}


def main(argv=None) -> int:
    import argparse

    from ..outputs import atomic_write_text

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", default="octarm")
    p.add_argument("--write", metavar="FILE", help="write the rows as JSON (the generated README's figures)")
    args = p.parse_args(argv)
    result = run(args)
    if "skipped" in result:
        return 1
    if args.write:
        atomic_write_text(args.write, json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.write}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
