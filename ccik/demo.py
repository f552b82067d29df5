"""`ccik demo`: everything ccik does, on one robot, in under a minute.

1. the seed paper's model comparison (short form);
2. IK for a handful of targets with every model, and how much their answers disagree;
3. circle tracking with the QP controller while pressure limits are active;
4. the C controller generated, compiled and run against the Python one (skipped without a
   C compiler, with a note).

Writes report.md and its figures into the output folder; prints a concise summary.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .model import MODEL_NAMES, make_model
from .robot_file import load_robot

IK_TARGETS = 5
PSI = 6894.757293168361


@dataclass
class DemoResult:
    """Numbers of each step (SI units), the report path and the wall time [s]."""

    robot: str
    out_dir: Path
    compare: dict = field(default_factory=dict)
    ik: dict = field(default_factory=dict)
    tracking: dict = field(default_factory=dict)
    codegen: dict = field(default_factory=dict)
    figures: dict = field(default_factory=dict)
    report: Path | None = None
    runtime_s: float = 0.0


def _progress(message: str) -> None:
    print(f"[ccik demo] {message}", file=sys.stderr, flush=True)


def run_demo(robot="octarm", out_dir="out/demo", progress=_progress) -> DemoResult:
    """Run the four steps on `robot` (a name, path or Robot) and write out_dir/report.md."""
    t0 = time.perf_counter()
    robot = load_robot(robot) if not hasattr(robot, "sections") else robot
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    result = DemoResult(robot=robot.name, out_dir=out)
    for step, fn in ((1, _compare), (2, _inverse_kinematics), (3, _tracking), (4, _codegen)):
        progress(f"step {step}/4: {fn.__doc__.splitlines()[0]}")
        fn(robot, out, result, progress)
    result.runtime_s = time.perf_counter() - t0
    result.report = _write_report(result)
    return result


def _compare(robot, out, result, progress):
    """model comparison on the seed paper's 11 configurations (short form)"""
    from .compare import run_comparison
    from .compare.figures import backbones, stability

    paper = robot.name == "octarm"
    cmp = run_comparison(robot, None if paper else _single_configs(robot), quick=True, cost=False,
                         progress=lambda m: progress("  " + m))
    f = cmp.findings()
    acc = cmp.accuracy
    exact = {m: float(np.max(d)) for m, d in acc.from_exact.items()}
    result.compare = {"findings": f, "max_distance_from_exact_arc_m": exact, "configurations": len(acc.configurations)}
    result.figures["backbones"] = str(backbones(cmp, robot, out / "backbones.png").name)
    if cmp.stability is not None:
        result.figures["stability"] = str(stability(cmp, out / "stability.png").name)


def _single_configs(robot):  # pragma: no cover - only for robots other than the paper's
    raise ValueError("the demo's comparison uses the seed paper's OctArm configurations; use --robot octarm, "
                     "or `ccik compare --robot R --configs FILE` for another robot")


def _ik_targets(robot, n: int) -> np.ndarray:
    """Reachable targets: tips of random in-limit configurations under the exact arc (Allen)."""
    rng = np.random.default_rng(2024)
    b = robot.feasible_length_bounds
    Q = b[:, 0] + rng.random((n, robot.n_actuators)) * (b[:, 1] - b[:, 0])
    allen = make_model(robot, "allen")
    return np.array([allen.fk(q)[:3, 3] for q in Q])


def _inverse_kinematics(robot, out, result, progress):
    """IK for a handful of position targets with every model"""
    from .ik import solve_ik

    targets = _ik_targets(robot, IK_TARGETS)
    exact = make_model(robot, "allen")
    rows = []
    for name in MODEL_NAMES:
        model = make_model(robot, name)
        for k, p in enumerate(targets):
            r = solve_ik(model, p)
            # What the robot really does with model `name`'s answer: the exact arc at r.q.
            actual = exact.fk(r.q)[:3, 3]
            rows.append({"model": name, "target": k, "success": bool(r.success), "time_s": r.time_s,
                         "position_error_m": float(r.position_error),
                         "exact_arc_error_m": float(np.linalg.norm(actual - p)), "status": r.status,
                         "q": r.q})
        progress(f"  {name}: {sum(x['success'] for x in rows if x['model'] == name)}/{IK_TARGETS} solved")
    by_model = {}
    for name in MODEL_NAMES:
        mine = [x for x in rows if x["model"] == name]
        by_model[name] = {
            "solved": sum(x["success"] for x in mine),
            "median_time_s": float(np.median([x["time_s"] for x in mine])),
            "max_exact_arc_error_m": float(max(x["exact_arc_error_m"] for x in mine)),
        }
    q_allen = np.array([x["q"] for x in rows if x["model"] == "allen"])
    spread = {name: float(np.max(np.abs(np.array([x["q"] for x in rows if x["model"] == name]) - q_allen)))
              for name in MODEL_NAMES}
    result.ik = {"targets": targets, "by_model": by_model, "max_q_difference_vs_allen_m": spread,
                 "statuses": {f"{x['model']}#{x['target']}": x["status"] for x in rows if not x["success"]}}


def _tracking(robot, out, result, progress):
    """circle tracking with the QP controller (pressure limits active)"""
    from .control import ResolvedRateController, load_trajectory, track

    model = make_model(robot, "allen")
    trajectory = load_trajectory("circle")
    ctrl = ResolvedRateController(model, dt=0.01)
    res = track(model, trajectory, ctrl)
    s = res.summary()
    result.tracking = s
    result.figures["tracking"] = Path(res.plot(out / "tracking.png")).name
    progress(f"  RMS error {s['rms_error_m'] * 1e6:.1f} um after {s['transient_s']:.0f} s, "
             f"{s['violation_count']} limit violations")


def _codegen(robot, out, result, progress):
    """C controller: generate, compile, run against the Python controller"""
    from .compiled import compiler

    if compiler() is None:
        result.codegen = {"skipped": "no C compiler found (set $CC or install gcc); step 4 skipped"}
        progress("  " + result.codegen["skipped"])
        return
    try:
        from . import codegen
    except ImportError as exc:  # pragma: no cover
        result.codegen = {"skipped": f"code generation unavailable: {exc}"}
        return
    from .control import ResolvedRateController, load_trajectory

    model = make_model(robot, "allen")
    folder = out / "c_controller"
    codegen.generate(model, folder, what=("fk", "jacobian", "ik", "controller"))
    lib = codegen.load(folder)
    ctrl = ResolvedRateController(model, dt=0.01, solver="daqp")  # exact QP solutions: the reference
    c_ctrl = lib.controller_like(ctrl)
    trajectory = load_trajectory("circle")
    rng = np.random.default_rng(7)
    b = robot.feasible_length_bounds
    worst, n = 0.0, 200
    t_c, t_py = [], []
    for k in range(n):
        q = b[:, 0] + rng.random(robot.n_actuators) * (b[:, 1] - b[:, 0])
        ref = trajectory.reference(k * 0.05)
        t = time.perf_counter()
        py = ctrl.step(q, ref)
        t_py.append(time.perf_counter() - t)
        t = time.perf_counter()
        c = c_ctrl.step(q, ref.position, ref.velocity)
        t_c.append(time.perf_counter() - t)
        worst = max(worst, float(np.max(np.abs(c.q_next - py.q_next))))
    result.codegen = {"folder": str(folder), "states": n, "max_q_next_difference_m": worst,
                      "python_step_median_s": float(np.median(t_py)),
                      "c_step_via_ctypes_median_s": float(np.median(t_c))}
    progress(f"  C vs Python controller on {n} states: max |Δq_next| = {worst:.1e} m")


def summary_lines(r: DemoResult) -> list[str]:
    lines = [f"ccik demo on robot '{r.robot}' ({r.runtime_s:.0f} s), report: {r.report}"]
    c = r.compare
    if c:
        f = c["findings"]
        lines.append(f"1. model comparison, {c['configurations']} paper configurations: Jones vs Allen max "
                     f"{f['jones_vs_allen_max_m']:.1e} m; distance from the exact arc: "
                     + ", ".join(f"{m} {v:.1e} m" for m, v in c["max_distance_from_exact_arc_m"].items()))
    if r.ik:
        lines.append(f"2. IK, {IK_TARGETS} position targets: " + "; ".join(
            f"{m} {v['solved']}/{IK_TARGETS} solved, {v['median_time_s'] * 1e6:.0f} us, true-arc error "
            f"{v['max_exact_arc_error_m']:.1e} m" for m, v in r.ik["by_model"].items()))
    t = r.tracking
    if t:
        lines.append(f"3. circle tracking: RMS {t['rms_error_m'] * 1e6:.1f} um (max {t['max_error_m'] * 1e6:.1f} um) "
                     f"after {t['transient_s']:.0f} s, pressure limits active on "
                     f"{t.get('pressure_limit_active_fraction', 0) * 100:.0f} % of steps, "
                     f"{t['violation_count']} limit violations, step median {t['step_time_s']['median'] * 1e6:.0f} us")
    g = r.codegen
    if g.get("skipped"):
        lines.append(f"4. C controller: skipped ({g['skipped']})")
    elif g:
        lines.append(f"4. C controller on {g['states']} states: max |q_next(C) - q_next(Python)| = "
                     f"{g['max_q_next_difference_m']:.1e} m; step {g['c_step_via_ctypes_median_s'] * 1e6:.1f} us "
                     f"(C through ctypes, with the reference update) vs {g['python_step_median_s'] * 1e6:.0f} us "
                     f"(Python, daqp)")
    return lines


def _write_report(r: DemoResult) -> Path:
    md = ["# ccik demo", "", f"Robot `{r.robot}`, {r.runtime_s:.0f} s. Reproduce: `ccik demo --robot {r.robot} "
          f"--out {r.out_dir}`.", "", "## Summary", ""]
    md += [f"- {line}" for line in summary_lines(r)[1:]]
    md += ["", "## 1. The seed paper's model comparison (short form)", "",
           "Backbones of the 11 configurations of the seed's Tables I–II, four models over the exact arc "
           "(50-digit reference). Full study: `ccik compare --out DIR`.", ""]
    if "backbones" in r.figures:
        md.append(f"![backbones]({r.figures['backbones']})")
    if "stability" in r.figures:
        md += ["", "Numerical stability towards the straight configuration:", "",
               f"![stability]({r.figures['stability']})"]
    if r.ik:
        md += ["", "## 2. Inverse kinematics with every model", "",
               f"{IK_TARGETS} reachable position targets (tips of random in-limit configurations of the exact arc). "
               "Each model solves them; the last column is where the exact arc really puts the tip with that "
               "model's answer, i.e. the model's own error seen through IK.", "",
               "| model | solved | median time | true-arc tip error (max) | max abs(q − q_allen) |", "|---|---|---|---|---|"]
        for m, v in r.ik["by_model"].items():
            md.append(f"| {m} | {v['solved']}/{IK_TARGETS} | {v['median_time_s'] * 1e6:.0f} µs | "
                      f"{v['max_exact_arc_error_m']:.1e} m | {r.ik['max_q_difference_vs_allen_m'][m]:.1e} m |")
        if r.ik["statuses"]:
            md += ["", "Unsolved: " + "; ".join(f"{k}: {v}" for k, v in r.ik["statuses"].items())]
    if r.tracking:
        t = r.tracking
        md += ["", "## 3. Circle tracking with the QP resolved-rate controller", "",
               f"Circle of radius 5 cm at 5 cm/s, dt = {t['dt']} s. RMS error {t['rms_error_m'] * 1e6:.1f} µm after "
               f"{t['transient_s']:.0f} s, pressure limits active on {t.get('pressure_limit_active_fraction', 0) * 100:.0f} % "
               f"of the steps, {t['violation_count']} limit violations. Reproduce: `ccik track circle --out DIR`.", ""]
        if "tracking" in r.figures:
            md.append(f"![tracking]({r.figures['tracking']})")
    g = r.codegen
    md += ["", "## 4. Generated C controller", ""]
    if g.get("skipped"):
        md.append(f"Skipped: {g['skipped']}.")
    elif g:
        md.append(f"Generated into `{g['folder']}` (its own Makefile, header, main.c and README). On {g['states']} "
                  f"random states the C controller step matches the Python controller (daqp) to "
                  f"{g['max_q_next_difference_m']:.1e} m. Reproduce: `ccik codegen --robot {r.robot} --model allen "
                  f"--out DIR`.")
    path = r.out_dir / "report.md"
    path.write_text("\n".join(md) + "\n")
    return path
