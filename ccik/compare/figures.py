"""Figures of a ComparisonResult (PNG, matplotlib with the headless Agg backend).

Each figure stands on its own: titles say what is compared against what, axes carry units, and
differences too small to see at the robot's scale are written on the plot.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..model import make_model
from ..robot import Robot
from .configs import pressure_text
from .orders import THRESHOLDS
from .stability import EPS

STYLE = {  # model → line style; drawn in this order so the exact models stay visible on top
    "exact": dict(color="0.6", lw=6, alpha=0.5, ls="-"),
    "godage": dict(color="tab:green", lw=1.8, ls=":"),
    "walker_frazelle": dict(color="tab:red", lw=1.8, ls="-."),
    "jones": dict(color="tab:blue", lw=2.2, ls="-"),
    "allen": dict(color="tab:orange", lw=1.6, ls="--"),
    "jones (printed radicand)": dict(color="tab:purple", lw=1.6, ls="-"),
}
MARKERS = {"jones": "o", "godage": "s", "allen": "^", "walker_frazelle": "D", "jones (printed radicand)": "v"}
FLOOR = 1e-18  # where exact zeros are drawn on log axes


def _plt():
    from . import require

    mpl = require("matplotlib", "the figures")
    mpl.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(result, name: str) -> str:
    return result.label(name) if name in result.model_options else name.replace("jones", "Jones")


def _cm(x: float) -> str:
    if x < 1e-30:
        return "0"
    if x >= 1e-3:
        return f"{x * 100:.2g} cm"
    if x >= 1e-6:
        return f"{x * 1e3:.2g} mm"
    return f"{x:.0e} m"


def backbones(result, robot: Robot, path: Path, points_per_section: int = 24) -> Path:
    """Each configuration's backbone in 3D, the four models over the exact arc."""
    from .. import exact_arc

    plt = _plt()
    from matplotlib.ticker import MaxNLocator

    cs = result.configs
    n = len(cs.configurations)
    ncols = 4 if n > 6 else min(n, 3)
    nrows = math.ceil((n + 1) / ncols)
    fig = plt.figure(figsize=(5.4 * ncols, 5.4 * nrows))
    models = {m: make_model(robot, m, **result.model_options[m]) for m in result.model_options}
    for k, (c, q) in enumerate(zip(cs.configurations, result.lengths)):
        ax = fig.add_subplot(nrows, ncols, k + 1, projection="3d")
        curves = {"exact": exact_arc.backbone(q, robot.geometry, points_per_section)}
        for m, model in models.items():
            curves[m] = model.backbone(q, points_per_section)
        for m in STYLE:
            if m in curves:
                pts = curves[m]
                label = "exact arc (50-digit)" if m == "exact" else result.label(m)
                ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], label=label, **STYLE[m])
                ax.scatter(*pts[-1], color=STYLE[m]["color"], s=18 if m != "exact" else 60,
                           marker=MARKERS.get(m, "o"), depthshade=False)
        # section joints of the exact arc
        joints = curves["exact"][::points_per_section]
        ax.scatter(joints[:, 0], joints[:, 1], joints[:, 2], color="k", s=12, depthshade=False)
        _equal_3d(ax, np.vstack(list(curves.values())))
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.view_init(elev=18, azim=-55)
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            axis.set_major_locator(MaxNLocator(5))
            axis.label.set_size(9)
        ax.tick_params(labelsize=8)
        off = result.accuracy.from_exact
        short = {"godage": "Godage", "walker_frazelle": "WF"}
        dev = [f"{short[m]} {_cm(off[m][k])}" for m in short if m in off]
        exact_models = [m for m in ("jones", "allen") if m in off]
        if exact_models:
            dev.append(f"Jones/Allen {_cm(max(off[m][k] for m in exact_models))}")
        ax.set_title(f"{c.name} ({c.group})\n{pressure_text(c.pressures_in_unit, cs.pressure_unit, cs.muscles)}\n"
                     f"tip off the exact arc: {', '.join(dev)}", fontsize=9.5)
    ax = fig.add_subplot(nrows, ncols, n + 1)
    ax.axis("off")
    handles, labels = fig.axes[0].get_legend_handles_labels()
    ax.legend(handles, labels, loc="center", fontsize=12, title="model", title_fontsize=12, frameon=False)
    ax.text(0.5, 0.02, f"robot: {result.robot}\nblack dots: section joints; markers: tips\n"
            "Jones and Allen coincide with the exact arc;\nWF = Walker-Frazelle",
            ha="center", fontsize=10, transform=ax.transAxes)
    fig.suptitle(f"Backbones of the {n} configurations, robot {result.robot}: the four models over the exact arc",
                 fontsize=15)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _equal_3d(ax, pts):
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, half = (lo + hi) / 2, max((hi - lo).max() / 2, 0.05)
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - half, c + half)
    if lo[2] >= 0 and hi[2] <= 2 * half:  # start the vertical axis at the base when that fits
        ax.set_zlim(0, 2 * half)
    ax.set_box_aspect((1, 1, 1))


def accuracy(result, path: Path) -> Path:
    """Per configuration and per Table III group: distance from the exact arc (and, when given,
    error against the measured tips)."""
    plt = _plt()
    acc = result.accuracy
    names = acc.configurations
    panels = 3 if result.measured is not None else 2
    fig, axes = plt.subplots(1, panels, figsize=(7.5 * panels, 5.5))
    ax = axes[0]
    x = np.arange(len(names))
    for j, m in enumerate(acc.from_exact):
        y = np.maximum(acc.from_exact[m], FLOOR)
        ax.semilogy(x + (j - 1.5) * 0.08, y, ls="none", marker=MARKERS[m], ms=8, color=STYLE[m]["color"],
                    label=result.label(m))
    ax.axhspan(FLOOR / 2, 1e-15, color="0.9", zorder=0, label="float64 rounding (< 1e-15 m)")
    ax.set_xticks(x, names, rotation=45)
    ax.set_ylabel("tip distance from the exact arc [m]")
    ax.set_ylim(FLOOR / 2, 1)
    ax.set_title("Each configuration: tip distance from the exact arc")
    ax.legend(fontsize=9, loc="upper left")
    ax.grid(True, which="major", alpha=0.3)
    _group_bars(axes[1], result, acc.table_exact, scale=1.0, log=True,
                ylabel="mean tip distance from the exact arc [m]",
                title="Table III layout: mean distance from the exact arc")
    if result.measured is not None:
        _group_bars(axes[2], result, result.measured.table, scale=100.0, log=False,
                    ylabel="mean Euclidean error against measured tips [cm]",
                    title="Table III: error against the measurements")
    fig.suptitle(f"Accuracy of the four models on {len(names)} configurations, robot {result.robot} "
                 "(exact zeros drawn at 1e-18 m)", fontsize=14)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _group_bars(ax, result, table, scale, log, ylabel, title):
    cols = result.columns
    models = list(table)
    width = 0.8 / len(models)
    x = np.arange(len(cols))
    for j, m in enumerate(models):
        v = np.array([table[m][c] for c in cols]) * scale
        if log:
            v = np.maximum(v, FLOOR)
        ax.bar(x + (j - (len(models) - 1) / 2) * width, v, width, color=STYLE[m]["color"], label=result.label(m))
    if log:
        ax.set_yscale("log")
        ax.set_ylim(FLOOR / 2, 1)
        ax.axhline(1e-15, color="0.5", lw=0.8, ls=":")
    else:
        top = max((np.nanmax([table[m][c] for c in cols]) for m in models), default=0) * scale
        ax.set_ylim(0, 1.3 * top if top > 0 else 1)
    ax.set_xticks(x, cols)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=9, ncol=2, loc="upper left")
    ax.grid(True, axis="y", alpha=0.3)


def stability(result, path: Path) -> Path:
    """Relative tip and Jacobian errors against the 50-digit arc as every section nears straight."""
    plt = _plt()
    st = result.stability
    d = np.array(st.distances)
    x_equal = 1e-17  # where "exactly equal" is drawn
    xs = np.where(d > 0, d, x_equal)
    fig, axes = plt.subplots(1, 2, figsize=(15, 6.8))
    box = dict(facecolor="white", edgecolor="none", alpha=0.8, pad=1)
    for ax, what, title in zip(axes, ("fk", "jacobian"), ("tip position", "Jacobian")):
        top = 3.0
        for m, pts in st.points.items():
            err = np.array([getattr(p, f"{what}_error") for p in pts])
            status = [getattr(p, f"{what}_status") for p in pts]
            ok = np.array([s == "ok" for s in status])
            y = np.where(ok, np.maximum(err, FLOOR), np.nan)
            style = {k: v for k, v in STYLE[m].items() if k in ("color", "ls")}
            ax.loglog(xs, y, marker=MARKERS[m], ms=6, lw=1.6, label=_label(result, m), **style)
            if (~ok).any():
                ax.scatter(xs[~ok], np.full((~ok).sum(), top), marker="x", s=70, color=style["color"], zorder=5)
            top *= 2.2  # stagger the singular markers of different models
        ax.axhline(EPS, color="k", lw=0.8, ls=":")
        ax.text(3e-17, EPS * 1.5, "ε = 2.2e-16", ha="right", fontsize=8, bbox=box)
        ax.axhline(1e-12, color="k", lw=0.8, ls="--")
        ax.text(3e-17, 1.5e-12, "1e-12", ha="right", fontsize=8, bbox=box)
        ax.axhspan(2.0, 300, color="mistyrose", zorder=0)
        ax.text(0.2, 1.3e2, "× = singular: SingularConfigurationError raised (the formula gives NaN)",
                fontsize=8, va="center")
        ax.axvline(3e-17, color="0.5", lw=0.8)
        ticks = [10.0 ** -k for k in range(1, 16, 2)] + [x_equal]
        ax.set_xticks(ticks, [f"1e-{k}" for k in range(1, 16, 2)] + ["0\n(equal)"])
        ax.set_xlim(0.3, 5e-18)  # decreasing: left to right the arm approaches straight
        ax.set_ylim(FLOOR / 2, 300)
        ax.set_xlabel("actuator length difference δ in every section [m]  (towards straight →)")
        ax.set_ylabel(f"relative error of the {title}")
        ax.set_title(f"{title}: error against the 50-digit exact arc")
        ax.grid(True, which="major", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=10, frameon=False)
    fig.suptitle("Numerical stability as the configuration approaches straight "
                 "(relative errors in the max norm; below 1e-18 drawn at 1e-18)", fontsize=13)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _order_cost_axis(ax, N, ylabel: str, title: str) -> None:
    """Common layout of the cost-against-order panels."""
    ax.set_ylim(0, None)
    ax.set_xlabel("truncation order N")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.set_xticks(N[:: max(1, len(N) // 20)])
    ax.grid(True, alpha=0.3)


def godage_orders(result, path: Path) -> Path:
    """Godage's tip error and cost against its truncation order N."""
    plt = _plt()
    st = result.orders
    N = np.array(st.orders)
    fig, axes = plt.subplots(1, 3 if st.fk_ns else 1, figsize=(21 if st.fk_ns else 8, 6.2), squeeze=False)
    axes = axes[0]
    ax = axes[0]
    ax.semilogy(N, np.maximum(st.max_error, FLOOR), "o-", color="tab:green", label="max over configurations")
    ax.semilogy(N, np.maximum(st.mean_error, FLOOR), "s--", color="tab:olive", label="mean over configurations")
    for (name, tol), color in zip(THRESHOLDS.items(), ("tab:red", "tab:purple")):
        ax.axhline(tol, color=color, lw=1, ls=":")
        order = st.order_for(tol)
        nice = name.replace("um", "µm")
        note = f"{nice}: N = {order}" if order else f"{nice}: not reached"
        ax.text(N.max(), tol * 1.6, note, ha="right", color=color, fontsize=11)
        if order:
            ax.axvline(order, color=color, lw=0.8, ls=":")
    ax.set_xlabel("truncation order N (total degree of the Taylor polynomials)")
    ax.set_ylabel("tip distance from the exact arc [m]")
    ax.set_title(f"Accuracy on the {len(result.accuracy.configurations)} configurations")
    ax.set_xticks(N[:: max(1, len(N) // 20)])
    ax.grid(True, which="major", alpha=0.3)
    ax.legend()
    if st.fk_ns:
        ax = axes[1]
        ax.plot(N, st.fk_batch_ns, "o-", color="tab:green", label="Godage fk")
        for m, c in result.cost.items():
            if m != "godage":
                ax.axhline(c.fk_batch["median"], color=STYLE[m]["color"], ls=STYLE[m]["ls"], lw=1.2,
                           label=f"{result.label(m)} fk")
        _order_cost_axis(ax, N, "time per FK evaluation in C [ns] (median, fk_batch)",
                         "Cost of the compiled kernel (no Python overhead)")
        ax2 = ax.twinx()
        ax2.plot(N, st.operations, ":", color="0.3", label="operations in fk + Jacobian (right axis)")
        ax2.set_ylabel("operations in the fk + Jacobian expression graph")
        ax2.set_ylim(0, None)
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        ax.legend(h1 + h2, l1 + l2, fontsize=9, loc="lower right")
        ax = axes[2]
        ax.plot(N, st.fk_ns, "s-", color="tab:green", label="Godage fk")
        ax.plot(N, st.fk_jacobian_ns, "^-.", color="tab:green", label="Godage fk + Jacobian")
        if "allen" in result.cost:
            c = result.cost["allen"]
            ax.axhline(c.fk["median"], color="tab:orange", ls="-", lw=1.2, label="Allen fk")
            ax.axhline(c.fk_jacobian["median"], color="tab:orange", ls="-.", lw=1.2, label="Allen fk + Jacobian")
        _order_cost_axis(ax, N, "time per call from Python [ns] (median)",
                         "Cost of one call from Python (model.fk, model.fk_jacobian)")
        ax.legend(fontsize=9, loc="lower right")
    fig.suptitle("Godage mode-shape model: accuracy and cost against the truncation order "
                 "(shared machine: timings are noisy)", fontsize=13)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_figures(result, out_dir: str | Path, progress=None) -> dict[str, str]:
    """All figures that the result has data for; returns {key: file name} inside out_dir."""
    robot = result.robot_object
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda _m: None)
    made = {}
    jobs = [("backbones", lambda p: backbones(result, robot, p)), ("accuracy", lambda p: accuracy(result, p))]
    if result.stability is not None:
        jobs.append(("stability", lambda p: stability(result, p)))
    if result.orders is not None:
        jobs.append(("godage_orders", lambda p: godage_orders(result, p)))
    for key, job in jobs:
        say(f"figure {key}.png")
        job(out / f"{key}.png")
        made[key] = f"{key}.png"
    return made
