"""`ccik demo`: everything ccik does, on one robot, in under a minute.

1. the seed paper's model comparison (short form; on a robot other than the paper's OctArm,
   the four models against the 50-digit exact arc on sampled in-limit configurations);
2. IK for a handful of targets with every model, and how much their answers disagree;
3. circle tracking with the QP controller (on octarm: the bundled circle, pressure limits
   active; on another robot: a circle about the base axis sized to it);
4. the C controller generated, compiled and run against the Python one (skipped without a
   C compiler, with a note).

Steps 3 and 4 use one model (`model`, default Allen); steps 1 and 2 use all four.

Writes report.md and its figures into the output folder; prints a concise summary.
"""

from __future__ import annotations

import os
import shlex
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from . import codegen
from .codegen.folder import plan
from .compare import DISPLAY, require, run_comparison
from .compare.figures import backbones, stability
from .compare.stability import QUICK_DISTANCES, sweep
from .compiled import compiler
from .control import ResolvedRateController, Trajectory, load_trajectory, track
from .errors import SingularConfigurationError
from .ik import solve_ik
from .ik.qp import project
from .model import MODEL_NAMES, make_model
from .outputs import OutputFolder, atomic_write_text, save_figure
from .robot_file import load_robot

IK_TARGETS = 5
PSI = 6894.757293168361


@dataclass
class DemoResult:
    """Numbers of each step (SI units), the report path and the wall time [s]."""

    robot: str
    out_dir: Path
    model: str = "allen"
    model_options: dict = field(default_factory=dict)
    compare: dict = field(default_factory=dict)
    ik: dict = field(default_factory=dict)
    tracking: dict = field(default_factory=dict)
    codegen: dict = field(default_factory=dict)
    tracking_note: str = ""
    figures: dict = field(default_factory=dict)
    force: bool = False  # write beside other files (the output folder and step 4's codegen folder)
    robot_arg: str | None = None  # --robot as given (a bundled name or a path), for the "Reproduce:" commands
    report: Path | None = None
    runtime_s: float = 0.0


def _progress(message: str) -> None:
    print(f"[ccik demo] {message}", file=sys.stderr, flush=True)


def run_demo(robot="octarm", out_dir="out/demo", progress=_progress, model: str = "allen",
             model_options: dict | None = None, force: bool = False) -> DemoResult:
    """Run the four steps on `robot` (a name, path or Robot) and write out_dir/report.md.
    `model` (with `model_options`) is the controller's model in steps 3 and 4. out_dir must be
    new, empty or an earlier demo's (ccik.outputs; force=True writes beside other files)."""
    t0 = time.perf_counter()
    folder = OutputFolder(out_dir, "ccik demo", force=force, option="output folder")
    existing = Path(out_dir) / "c_controller"
    if existing.exists() and not force:  # step 4's codegen folder: its own rule, checked now, not at step 4
        plan(existing, {}, ())
    robot_arg = str(robot) if isinstance(robot, (str, Path)) else None
    robot = load_robot(robot) if not hasattr(robot, "sections") else robot
    make_model(robot, model, **(model_options or {}))  # a bad name or option fails now, not after step 2
    with folder as staged:  # the figures and report.md, moved into the folder together at the end
        result = DemoResult(robot=robot.name, out_dir=folder.path, model=model,
                            model_options=dict(model_options or {}), force=force, robot_arg=robot_arg)
        # step 4 writes its codegen folder in place (it has its own manifest): a run that fails or
        # is interrupted removes it if this run created it, so the folder is left as it was
        created = not (existing.exists() or existing.is_symlink())
        try:
            for step, fn in ((1, _compare), (2, _inverse_kinematics), (3, _tracking), (4, _codegen)):
                progress(f"step {step}/4: {fn.__doc__.splitlines()[0]}")
                fn(robot, staged, result, progress)
            result.runtime_s = time.perf_counter() - t0
            result.report = folder.final(_write_report(result, staged))
        except BaseException:
            if created and existing.is_dir() and not existing.is_symlink():
                shutil.rmtree(existing, ignore_errors=True)
            raise
    return result


def _is_paper_robot(robot) -> bool:
    return _is_paper_robot_name(robot.name) and robot.has_pressure.all()


def _is_paper_robot_name(name: str) -> bool:
    return name == "octarm"


def _compare(robot, out, result, progress):
    """model comparison against the exact arc (short form)"""
    if not _is_paper_robot(robot):
        return _compare_sampled(robot, out, result, progress)
    cmp = run_comparison(robot, None, quick=True, cost=False, progress=lambda m: progress("  " + m))
    f = cmp.findings()
    acc = cmp.accuracy
    exact = {m: float(np.max(d)) for m, d in acc.from_exact.items()}
    result.compare = {"findings": f, "max_distance_from_exact_arc_m": exact, "configurations": len(acc.configurations),
                      "source": "the seed paper's Tables I-II"}
    result.figures["backbones"] = str(backbones(cmp, robot, out / "backbones.png").name)
    if cmp.stability is not None:
        result.figures["stability"] = str(stability(cmp, out / "stability.png").name)


COMPARE_SAMPLES = 6


def feasible_samples(robot, n: int, rng) -> np.ndarray:
    """(n, n_actuators) random lengths [m] within every limit, on the inextensible sums."""
    b = robot.feasible_length_bounds
    A, rhs = robot.sum_constraints()
    Q = b[:, 0] + rng.random((n, robot.n_actuators)) * (b[:, 1] - b[:, 0])
    if A.shape[0]:
        Q = np.array([project(q, b[:, 0], b[:, 1], A, rhs) for q in Q])
    return Q


def _compare_sampled(robot, out, result, progress):
    """The four models against the 50-digit exact arc on sampled configurations (any robot)."""
    require("mpmath", "the 50-digit reference arc")
    from .truth import exact_arc as reference  # optional: mpmath (the report extra)

    Q = feasible_samples(robot, COMPARE_SAMPLES, np.random.default_rng(11))
    models = {name: make_model(robot, name) for name in demo_models(robot)}
    # the reference takes the standard-layout lengths (Robot.model_map: exact on the consistent subspace)
    P = robot.model_map
    Qv = Q if P is None else Q @ P.T
    exact = np.array([reference.to_numpy(reference.tip_pose(q, robot.geometry))[:3, 3] for q in Qv])
    tips = {name: np.array([m.fk(q)[:3, 3] for q in Q]) for name, m in models.items()}
    off = {name: float(np.max(np.linalg.norm(p - exact, axis=1))) for name, p in tips.items()}
    progress(f"  accuracy: {COMPARE_SAMPLES} sampled in-limit configurations, robot {robot.name}")
    findings = {"jones_vs_allen_max_m": float(np.max(np.linalg.norm(tips["jones"] - tips["allen"], axis=1)))}
    result.compare = {"findings": findings, "max_distance_from_exact_arc_m": off, "configurations": COMPARE_SAMPLES,
                      "source": "random in-limit configurations"}
    try:
        _sampled_backbones(robot, models, Q, out / "backbones.png")
        result.figures["backbones"] = "backbones.png"
        if P is not None:
            progress("  stability sweep skipped: it bends three-actuator sections")
            return
        progress("  stability: sweep towards straight against the 50-digit reference")
        b = robot.feasible_length_bounds
        width = float(np.min(b[:, 1] - b[:, 0]))  # the sweep bends within the feasible box
        st = sweep(robot, models, [d for d in QUICK_DISTANCES if d <= 0.5 * width])
        options = {name: dict(m.options) for name, m in models.items()}
        label = lambda name: (f"Godage (N={options['godage']['order']})" if name == "godage"  # noqa: E731
                              else DISPLAY.get(name, name))
        shim = SimpleNamespace(stability=st, model_options=options, label=label,  # what the figure reads
                               sweep_label=lambda key: label(key) if key in options else key)
        result.figures["stability"] = stability(shim, out / "stability.png").name
    except ImportError as exc:  # pragma: no cover - matplotlib is a dependency of the report extra
        progress(f"  figures skipped: {exc}")


def _sampled_backbones(robot, models, Q, path: Path, points_per_section: int = 24):
    require("matplotlib", "the figures")
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # optional: the report extra
    from matplotlib.figure import Figure

    from .truth import exact_arc as reference  # optional: mpmath (the report extra)

    n = min(len(Q), 3)
    fig = Figure(figsize=(5.4 * n, 5.6))  # no pyplot: the user's matplotlib backend is left alone
    FigureCanvasAgg(fig)
    for k in range(n):
        ax = fig.add_subplot(1, n, k + 1, projection="3d")
        P = robot.model_map
        pts = reference.backbone(Q[k] if P is None else P @ Q[k], robot.geometry, points_per_section)
        ax.plot(*pts.T, color="k", lw=6, alpha=0.25, label="exact arc (50-digit)")
        for name, model in models.items():
            ax.plot(*model.backbone(Q[k], points_per_section).T, lw=1.4, label=name)
        ax.set_title(f"configuration {k + 1}", fontsize=10)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
    fig.axes[0].legend(fontsize=8, loc="upper left")
    fig.suptitle(f"Backbones of sampled in-limit configurations, robot {robot.name}", fontsize=13)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def demo_models(robot) -> tuple:
    """The constant-curvature models that take the robot: Walker–Frazelle needs three actuators
    per section (docs/conventions.md)."""
    if all(s.m == 3 and s.relative_angles is None and s.actuator_radii is None for s in robot.sections):
        return MODEL_NAMES
    return tuple(name for name in MODEL_NAMES if name != "walker_frazelle")


def _ik_targets(robot, n: int) -> np.ndarray:
    """Reachable targets: tips of random in-limit configurations under the exact arc (Allen)."""
    Q = feasible_samples(robot, n, np.random.default_rng(2024))
    allen = make_model(robot, "allen")
    return np.array([allen.fk(q)[:3, 3] for q in Q])


def _inverse_kinematics(robot, out, result, progress):
    """IK for a handful of position targets with every model"""
    targets = _ik_targets(robot, IK_TARGETS)
    exact = make_model(robot, "allen")
    rows = []
    names = demo_models(robot)
    for name in names:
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
    for name in names:
        mine = [x for x in rows if x["model"] == name]
        by_model[name] = {
            "solved": sum(x["success"] for x in mine),
            "median_time_s": float(np.median([x["time_s"] for x in mine])),
            "max_exact_arc_error_m": float(max(x["exact_arc_error_m"] for x in mine)),
        }
    q_allen = np.array([x["q"] for x in rows if x["model"] == "allen"])
    spread = {name: float(np.max(np.abs(np.array([x["q"] for x in rows if x["model"] == name]) - q_allen)))
              for name in names}
    result.ik = {"targets": targets, "by_model": by_model, "max_q_difference_vs_allen_m": spread,
                 "statuses": {f"{x['model']}#{x['target']}": x["status"] for x in rows if not x["success"]}}


def demo_circle(robot):
    """The tracking circle: the bundled one on the paper's octarm; otherwise a circle about the
    base axis through the tip of a gently bent in-limit configuration, one turn at 1 rad/s."""
    if _is_paper_robot(robot):
        return load_trajectory("circle")
    lo, hi = robot.feasible_length_bounds.T
    if not robot.standard_layout:  # one gentle arc per section, on the consistency rows
        q = robot.lengths_from_arcs([(s.rest_length, 0.25 * _bend_cap(robot, i), 0.0)
                                     for i, s in enumerate(robot.sections)])
    else:
        q = lo + np.tile([0.6, 0.3, 0.3], robot.n_sections) * (hi - lo)
    for i, sec in enumerate(robot.sections if robot.standard_layout else ()):
        if not sec.extensible:  # bend about the rest length, keeping l1 + l2 + l3 = 3·L0
            k = slice(3 * i, 3 * i + 3)
            q[k] = sec.rest_length + 0.2 * (hi[k] - lo[k]).min() * np.array([2.0, -1.0, -1.0]) / 2
    tip = make_model(robot, "allen").fk(np.clip(q, lo, hi))[:3, 3]
    radius = float(np.hypot(tip[0], tip[1]))
    ramp = 1.0
    return Trajectory(
        name="circle", kind="circle", duration=2 * np.pi + 2 * ramp, ramp=ramp, dt=0.01, robot=robot.name,
        description=f"circle about the base axis, radius {radius * 1e3:.1f} mm at 1 rad/s",
        params={"center": [0.0, 0.0, float(tip[2])], "radius": radius, "axis": [0.0, 0.0, 1.0],
                "start_direction": [tip[0] / radius, tip[1] / radius, 0.0], "speed": radius},
    )


def _bend_cap(robot, i: int) -> float:
    """A bend [rad] of section i that its own length range allows (routed: shared with the
    proximal sections it runs through)."""
    b = robot.feasible_length_bounds[robot.section_slice(i)]
    s = robot.sections[i]
    reach = i + 1 if s.tendon_routing == "base" else 1
    return 0.5 * float(np.min(b[:, 1] - b[:, 0])) / (reach * float(np.max(s.radii)))


def _start(robot, model):
    """None (start at rest), or rest lengths bent very slightly where `model`'s Jacobian is
    singular at exactly equal lengths (Jones, Walker–Frazelle): a controller cannot start there."""
    try:
        model.jacobian(robot.rest_lengths)
        return None
    except SingularConfigurationError:
        pass
    lo, hi = robot.feasible_length_bounds.T
    if not robot.standard_layout:
        return robot.lengths_from_arcs([(s.rest_length, 1e-3 * _bend_cap(robot, i), 0.0)
                                        for i, s in enumerate(robot.sections)])
    q = robot.rest_lengths.copy()
    for i, sec in enumerate(robot.sections):
        k = slice(3 * i, 3 * i + 3)
        d = 1e-3 * float((hi[k] - lo[k]).min())
        q[k] += d * (np.array([2.0, -1.0, -1.0]) if not sec.extensible else np.array([1.0, 0.0, 0.0]))
    return np.clip(q, lo, hi)


def _tracking(robot, out, result, progress):
    """circle tracking with the QP controller"""
    model = make_model(robot, result.model, **result.model_options)
    trajectory = demo_circle(robot)
    ctrl = ResolvedRateController(model, dt=0.01)
    q0 = _start(robot, model)
    if q0 is not None:
        result.tracking_note = (f"started {np.max(np.abs(q0 - robot.rest_lengths)) * 1e6:.0f} µm off straight: "
                                f"model {model.name}'s Jacobian is singular at exactly equal lengths")
        progress("  " + result.tracking_note)
    res = track(model, trajectory, ctrl, q0=q0)
    s = res.summary()
    result.tracking = s
    result.figures["tracking"] = Path(res.plot(out / "tracking.png")).name
    progress(f"  RMS error {s['rms_error_m'] * 1e6:.1f} um after {s['transient_s']:.0f} s, "
             f"{s['violation_count']} limit violations")


def _codegen(robot, out, result, progress):
    """C controller: generate, compile, run against the Python controller"""
    if compiler() is None:
        result.codegen = {"skipped": "no C compiler found (set $CC or install gcc); step 4 skipped"}
        progress("  " + result.codegen["skipped"])
        return
    model = make_model(robot, result.model, **result.model_options)
    folder = result.out_dir / "c_controller"  # in place, not staged: the codegen folder has its own manifest
    codegen.generate(model, folder, what=("fk", "jacobian", "ik", "controller"), force=result.force)
    lib = codegen.load(folder)
    ctrl = ResolvedRateController(model, dt=0.01, solver="daqp")  # exact QP solutions: the reference
    c_ctrl = lib.controller_like(ctrl)
    trajectory = demo_circle(robot)
    rng = np.random.default_rng(7)
    b = robot.feasible_length_bounds
    worst, n = 0.0, 200
    t_c, t_py = [], []
    for k, q in enumerate(feasible_samples(robot, n, rng)):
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
        which = "paper" if c.get("source", "").startswith("the seed") else "sampled in-limit"
        lines.append(f"1. model comparison, {c['configurations']} {which} configurations: Jones vs Allen max "
                     f"{f['jones_vs_allen_max_m']:.1e} m; distance from the exact arc: "
                     + ", ".join(f"{m} {v:.1e} m" for m, v in c["max_distance_from_exact_arc_m"].items()))
    if r.ik:
        lines.append(f"2. IK, {IK_TARGETS} position targets: " + "; ".join(
            f"{m} {v['solved']}/{IK_TARGETS} solved, {v['median_time_s'] * 1e6:.0f} us, true-arc error "
            f"{v['max_exact_arc_error_m']:.1e} m" for m, v in r.ik["by_model"].items()))
    t = r.tracking
    if t:
        pressure = (f"pressure limits active on {t['pressure_limit_active_fraction'] * 100:.0f} % of steps, "
                    if "pressure_limit_active_fraction" in t else "")
        lines.append(f"3. circle tracking ({_model_label(r)}): RMS {t['rms_error_m'] * 1e6:.1f} um "
                     f"(max {t['max_error_m'] * 1e6:.1f} um) after {t['transient_s']:.0f} s, {pressure}"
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


def _model_label(r: DemoResult) -> str:
    opts = ", ".join(f"{k}={v}" for k, v in r.model_options.items())
    return f"model {r.model}{' (' + opts + ')' if opts else ''}"


def _model_flags(r: DemoResult) -> str:
    flags = f"--model {shlex.quote(r.model)}"
    for key, value in r.model_options.items():
        flags += f" --{key} {shlex.quote(str(value))}"
    return flags


def _robot_flag(r: DemoResult) -> str:
    """--robot as the demo was given it, quoted for a shell: a bundled name as it is, a path made
    absolute (the command then works from any folder, the report's included); else the name."""
    arg = r.robot_arg if r.robot_arg is not None else r.robot
    if Path(arg).suffix or Path(arg).exists():  # a path, as load_robot reads it (ccik.bundled.resolve)
        arg = os.path.abspath(arg)
    return f"--robot {shlex.quote(arg)}"


def _write_report(r: DemoResult, staged: Path) -> Path:
    """report.md into `staged` (the run's staging folder); returns its path there."""
    md = ["# ccik demo", "", f"Robot `{r.robot}`, {r.runtime_s:.0f} s. Reproduce: `ccik demo {_robot_flag(r)} "
          f"{_model_flags(r)} --out {shlex.quote(os.path.abspath(r.out_dir))}`.", "", "## Summary", ""]
    md += [f"- {line}" for line in summary_lines(r)[1:]]
    if r.compare.get("source", "").startswith("the seed"):
        md += ["", "## 1. The seed paper's model comparison (short form)", "",
               "Backbones of the 11 configurations of the seed's Tables I–II, four models over the exact arc "
               "(50-digit reference). Full study: `ccik compare --out DIR`.", ""]
    else:
        md += ["", "## 1. The four models against the exact arc (short form)", "",
               f"Backbones of {r.compare.get('configurations', 0)} random in-limit configurations of `{r.robot}`, "
               "four models over the exact arc (50-digit reference). The seed paper's Tables I–II are OctArm "
               "pressures: `ccik compare --robot R --configs FILE` runs the full study on your configurations.", ""]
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
        if _is_paper_robot_name(r.robot):
            what = "Circle of radius 5 cm at 5 cm/s"
            again = f"`ccik track circle {_robot_flag(r)} {_model_flags(r)} --out DIR`"
        else:
            what = "A circle about the base axis sized to the robot (`ccik.demo.demo_circle`), one turn at 1 rad/s"
            again = f"`ccik demo {_robot_flag(r)} {_model_flags(r)} --out DIR`"
        pressure = (f"pressure limits active on {t['pressure_limit_active_fraction'] * 100:.0f} % of the steps, "
                    if "pressure_limit_active_fraction" in t else "")
        md += ["", f"## 3. Circle tracking with the QP resolved-rate controller ({_model_label(r)})", "",
               f"{what}, dt = {t['dt']} s. RMS error {t['rms_error_m'] * 1e6:.1f} µm after "
               f"{t['transient_s']:.0f} s, {pressure}{t['violation_count']} limit violations. Reproduce: {again}."
               + (f" The run {r.tracking_note}." if r.tracking_note else ""), ""]
        if "tracking" in r.figures:
            md.append(f"![tracking]({r.figures['tracking']})")
    g = r.codegen
    md += ["", "## 4. Generated C controller", ""]
    if g.get("skipped"):
        md.append(f"Skipped: {g['skipped']}.")
    elif g:
        md.append(f"Generated into `{g['folder']}` (its own Makefile, header, main.c and README). On {g['states']} "
                  f"random states the C controller step matches the Python controller (daqp) to "
                  f"{g['max_q_next_difference_m']:.1e} m. Reproduce: `ccik codegen {_robot_flag(r)} "
                  f"{_model_flags(r)} --out DIR`.")
    return atomic_write_text(staged / "report.md", "\n".join(md) + "\n")
