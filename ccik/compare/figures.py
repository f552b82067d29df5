"""Figures of a ComparisonResult (PNG: bare matplotlib Figures with the Agg canvas; pyplot untouched).

Each figure stands on its own: titles say what is compared against what, axes carry units, and
differences too small to see at the robot's scale are written on the plot.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..model import make_model
from ..robot import Robot
from .configs import input_text
from .orders import THRESHOLDS
from .stability import EPS

STYLE = {  # model → line style; drawn in this order so the exact models stay visible on top
    "exact": dict(color="0.6", lw=6, alpha=0.5, ls="-"),
    "godage": dict(color="tab:green", lw=1.8, ls=":"),
    "walker_frazelle": dict(color="tab:red", lw=1.8, ls="-."),
    "jones": dict(color="tab:blue", lw=2.2, ls="-"),
    "allen": dict(color="tab:orange", lw=1.6, ls="--"),
    "jones (printed radicand)": dict(color="tab:purple", lw=1.6, ls="-"),
    "jones (rewritten)": dict(color="tab:cyan", lw=1.6, ls="--"),
    "allen (printed)": dict(color="tab:brown", lw=1.6, ls=":"),
}
MARKERS = {"jones": "o", "godage": "s", "allen": "^", "walker_frazelle": "D", "jones (printed radicand)": "v",
           "jones (rewritten)": "P", "allen (printed)": "<"}
FLOOR = 1e-18  # where exact zeros are drawn on log axes


class _Figures:
    """figure() and subplots() as pyplot's, but bare Figures with their own Agg canvas: matplotlib's
    global state (pyplot's figures, the backend a notebook chose) is left alone."""

    @staticmethod
    def figure(**options):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(**options)
        FigureCanvasAgg(fig)
        return fig

    @classmethod
    def subplots(cls, nrows: int = 1, ncols: int = 1, *, squeeze: bool = True, **options):
        fig = cls.figure(**options)
        return fig, fig.subplots(nrows, ncols, squeeze=squeeze)


def _plt() -> type[_Figures]:
    from . import require

    require("matplotlib", "the figures")
    return _Figures


def _save(fig, path) -> None:
    from ..outputs import save_figure

    save_figure(fig, path, dpi=90)  # a new file renamed into place


def length_text(x: float) -> str:
    """A length [m] as a short label in a 1-2-5 friendly unit: '10 µm', '2 mm', '0.5 m'."""
    if x == 0:
        return "0"
    for unit, scale in (("m", 1.0), ("cm", 1e-2), ("mm", 1e-3), ("µm", 1e-6), ("nm", 1e-9), ("pm", 1e-12)):
        if abs(x) >= scale * (1 - 1e-9):
            return f"{x / scale:.3g} {unit}"
    return f"{x:.0e} m"


def decade_text(v: float) -> str:
    """A decade of metres in one notation for every tick of a log axis: '1e-13 m', '1e-2 m', '1 m'."""
    k = round(math.log10(v))
    return "1 m" if k == 0 else f"1e{k:d} m"


def log_length_axis(axis, lo: float, hi: float) -> None:
    """Decade ticks on a log axis of lengths [m], all labelled in metres ('1e-6 m', '1e-2 m': one
    notation over the whole axis); no minor labels."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, LogLocator, NullFormatter

    decades = [10.0 ** k for k in range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)]
    step = max(1, len(decades) // 8)
    axis.set_major_locator(FixedLocator(decades[::step]))
    axis.set_major_formatter(FuncFormatter(lambda v, _pos: decade_text(v)))
    axis.set_minor_locator(LogLocator(subs=(2, 5)) if step == 1 else FixedLocator([]))
    axis.set_minor_formatter(NullFormatter())


def log_ratio_axis(axis, lo: float, hi: float) -> None:
    """Decade ticks on a log axis of dimensionless values, labelled '1e-12'."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    decades = [10.0 ** k for k in range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)]
    step = max(1, len(decades) // 10)
    axis.set_major_locator(FixedLocator(decades[::step]))
    axis.set_major_formatter(FuncFormatter(lambda v, _pos: "1" if v == 1 else f"1e{round(math.log10(v)):d}"))
    axis.set_minor_formatter(NullFormatter())


def nice_length(x: float) -> float:
    """The largest 1-2-5 length ≤ x [m]."""
    k = math.floor(math.log10(x))
    for m in (5, 2, 1):
        if m * 10.0 ** k <= x:
            return m * 10.0 ** k
    return 10.0 ** k


def _label(result, name: str) -> str:
    return result.sweep_label(name)


def _dev(x: float) -> str:
    return "0" if x < 1e-30 else (length_text(x) if x >= 1e-9 else f"{x:.0e} m")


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
    from ..truth import exact_arc

    plt = _plt()
    from matplotlib.ticker import MaxNLocator

    cs = result.configs
    n = len(cs.configurations)
    ncols = 4 if n > 6 else min(n, 3)
    nrows = math.ceil((n + 1) / ncols)
    fig = plt.figure(figsize=(5.4 * ncols, 5.4 * nrows))
    models = {m: make_model(robot, m, **result.model_options[m]) for m in result.model_options}
    axes3d = []
    for k, (c, q) in enumerate(zip(cs.configurations, result.lengths)):
        ax = fig.add_subplot(nrows, ncols, k + 1, projection="3d")
        curves = {"exact": exact_arc.backbone(q, robot.geometry, points_per_section)}
        for m, model in models.items():
            curves[m] = model.backbone(q, points_per_section, allow_outside_limits=True)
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
        dev = [f"{short[m]} {_dev(off[m][k])}" for m in short if m in off]
        exact_models = [m for m in ("jones", "allen") if m in off]
        if exact_models:
            dev.append(f"Jones/Allen {_dev(max(off[m][k] for m in exact_models))}")
        ax.set_title(f"{c.name} ({c.group})\n{input_text(c, cs)}\n"
                     f"off the exact arc: {', '.join(dev)}", fontsize=9)
        axes3d.append((ax, k))
    ax = fig.add_subplot(nrows, ncols, n + 1)
    ax.axis("off")
    handles, labels = fig.axes[0].get_legend_handles_labels()
    ax.legend(handles, labels, loc="upper center", fontsize=12, title="model", title_fontsize=12, frameon=False)
    ax.text(0.5, 0.02, f"robot: {result.robot}\nblack dots: section joints; markers: tips\n"
            "Jones and Allen coincide with the exact arc; WF = Walker-Frazelle\n"
            "inset (upper left of each panel): each model's tip minus the exact tip\n"
            "(grey ring, at the centre), magnified: see its scale bar; its horizontal axis is\n"
            "the deviation's component along the horizontal (x-y) direction of the largest\n"
            "deviation, its vertical axis the z component.\n"
            "Markers: ○ Jones, □ Godage, △ Allen, ◆ Walker-Frazelle",
            ha="center", fontsize=10, transform=ax.transAxes)
    fig.suptitle(f"Backbones of the {n} configurations, robot {result.robot}: the four models over the exact arc",
                 fontsize=15)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    for ax, k in axes3d:
        _deviation_inset(fig, ax, result, k)
    _save(fig, path)
    return path


def _deviation_inset(fig, ax, result, k: int) -> None:
    """Inset at the lower right of a backbone panel: tip_model − tip_exact of every model in a
    vertical plane (horizontal component along the largest deviation, vertical = z), magnified."""
    acc = result.accuracy
    exact = acc.exact_tips[k]
    deltas = {m: acc.tips[m][k] - exact for m in acc.tips}
    largest = max(deltas.values(), key=np.linalg.norm)
    h = largest[:2] / np.linalg.norm(largest[:2]) if np.linalg.norm(largest[:2]) > 0 else np.array([1.0, 0.0])
    pos = ax.get_position()
    inset = fig.add_axes([pos.x0 + 0.01 * pos.width, pos.y1 - 0.33 * pos.height, 0.3 * pos.width, 0.3 * pos.height])
    size = float(np.linalg.norm(largest))
    inset.scatter([0], [0], s=110, facecolor="none", edgecolor=STYLE["exact"]["color"], lw=2, zorder=1)
    for m, d in deltas.items():
        color = STYLE.get(m, {}).get("color", "k")
        hollow = m in ("jones", "allen")
        inset.scatter([float(d[:2] @ h)], [float(d[2])], s=45 if hollow else 30, marker=MARKERS.get(m, "o"),
                      facecolor="none" if hollow else color, edgecolor=color, zorder=3 if hollow else 2)
    lim = 1.4 * max(size, 1e-12)
    inset.set_xlim(-lim, lim)
    inset.set_ylim(-lim, lim)
    inset.set_aspect("equal")
    inset.set_xticks([])
    inset.set_yticks([])
    if size < 1e-12:
        inset.text(0.5, 0.1, "all within 1 pm", ha="center", fontsize=7, transform=inset.transAxes)
    else:
        bar = nice_length(0.8 * size)
        inset.plot([-lim * 0.9, -lim * 0.9 + bar], [-lim * 0.8, -lim * 0.8], color="k", lw=2)
        inset.text(-lim * 0.9, -lim * 0.7, length_text(bar), fontsize=7)
    inset.set_title("tip − exact tip", fontsize=7, pad=2)
    for side in inset.spines.values():
        side.set_color("0.5")


def _equal_3d(ax, pts):
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, half = (lo + hi) / 2, max((hi - lo).max() / 2, 0.05)
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - half, c + half)
    if lo[2] >= 0 and hi[2] <= 2 * half:  # start the vertical axis at the base when that fits
        ax.set_zlim(0, 2 * half)
    ax.set_box_aspect((1, 1, 1))


def _rounding_floor(result) -> float:
    """[m] distances below this are float64 rounding of the tip: 4ε·max|p| over the configurations."""
    return 4 * EPS * float(np.abs(result.accuracy.exact_tips).max())


def accuracy(result, path: Path) -> Path:
    """Per configuration and per Table III group: distance from the exact arc, with the rounding
    floor marked; beside it the seed's Table III (and ccik's errors against measured tips, if given)."""
    from .differences import PAPER_COLUMNS, PAPER_NAMES, PAPER_TABLE3_CM, _is_paper

    plt = _plt()
    acc = result.accuracy
    names = acc.configurations
    paper = _is_paper(result)
    panels = 2 + (paper or result.measured is not None)
    fig, axes = plt.subplots(1, panels, figsize=(7.5 * panels, 7.0))
    floor = _rounding_floor(result)
    zero_at, top = floor / 30, 1.0
    ax = axes[0]
    x = np.arange(len(names))
    for j, m in enumerate(acc.from_exact):
        y = np.where(acc.from_exact[m] > 0, acc.from_exact[m], zero_at)
        ax.semilogy(x + (j - 1.5) * 0.1, y, ls="none", marker=MARKERS[m], ms=8, color=STYLE[m]["color"],
                    label=result.label(m))
    _floor_band(ax, floor, zero_at)
    ax.set_xticks(x, names, rotation=45)
    ax.set_ylabel("tip distance from the exact arc")
    ax.set_ylim(zero_at / 3, top)
    log_length_axis(ax.yaxis, zero_at, top)
    _zero_tick(ax, zero_at)
    ax.set_title("Each configuration: tip distance from the exact arc")
    # below the axes: inside, a long label (e.g. the printed span's) would cover the largest markers
    ax.legend(fontsize=9, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
    ax.grid(True, which="major", alpha=0.3)
    ax = axes[1]
    _group_bars(ax, result, acc.table_exact, scale=1.0, log=True, zero_at=zero_at,
                ylabel="mean tip distance from the exact arc", title="Table III layout: mean distance from the exact arc")
    _floor_band(ax, floor, zero_at)
    log_length_axis(ax.yaxis, zero_at, top)
    _zero_tick(ax, zero_at)
    if paper or result.measured is not None:
        ax = axes[2]
        cols = list(PAPER_COLUMNS)
        ours_cols = ["CFG 1", "CFG 2-4", "CFG 5-11", "Total w/o control"]
        models = [m for m in PAPER_TABLE3_CM if m in acc.table_exact]
        ours = result.measured.table if result.measured is not None else acc.table_exact
        what = "error against the measured tips" if result.measured is not None else "distance from the exact arc"
        width = 0.8 / len(models)
        xc = np.arange(len(cols))
        for j, m in enumerate(models):
            off = (j - (len(models) - 1) / 2) * width
            if paper:
                ax.bar(xc + off, PAPER_TABLE3_CM[m], width, color=STYLE[m]["color"], alpha=0.45,
                       label=f"{PAPER_NAMES[m]}: seed")
            v = np.array([ours[m].get(c, np.nan) for c in ours_cols]) * 100
            ax.bar(xc + off, v, width * 0.45, color=STYLE[m]["color"], edgecolor="k", lw=0.6,
                   label=f"{result.label(m)}: ccik")
        ax.set_xticks(xc, [c if c != "Total" else "Total\n(= CFG 2-11)" for c in cols])
        ax.set_ylabel("mean Euclidean error [cm]")
        ax.set_title(f"seed's Table III (wide, pale; against its measurements)\nbeside ccik's {what} (narrow)",
                     fontsize=11)
        ax.legend(fontsize=8, ncol=2, loc="upper left")
        ax.set_ylim(0, 1.45 * max(max(v) for v in PAPER_TABLE3_CM.values()))
        largest = max(float(np.nanmax([ours[m].get(c, np.nan) for c in ours_cols])) for m in models)
        ax.text(0.99, 0.97, f"ccik's largest: {length_text(largest)}", ha="right", va="top", fontsize=10,
                transform=ax.transAxes)
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(f"Accuracy of the four models on {len(names)} configurations, robot {result.robot}: grey band = "
                 f"float64 rounding (below 4ε·|p| = {length_text(floor)}), exact zeros on the '0' line", fontsize=13)
    fig.tight_layout()
    _save(fig, path)
    return path


def _floor_band(ax, floor: float, zero_at: float) -> None:
    ax.axhspan(zero_at / 3, floor, color="0.88", zorder=0)
    ax.text(0.01, floor * 1.3, f"rounding floor 4ε·|p| = {length_text(floor)}", ha="left", va="bottom",
            fontsize=8, color="0.35", transform=ax.get_yaxis_transform())


def _zero_tick(ax, zero_at: float) -> None:
    ticks = [t for t in ax.get_yticks() if t > zero_at * 1.5]
    ax.set_yticks([zero_at] + ticks, ["0"] + [decade_text(t) for t in ticks])


def _group_bars(ax, result, table, scale, log, ylabel, title, zero_at=FLOOR):
    cols = result.columns
    models = list(table)
    width = 0.8 / len(models)
    x = np.arange(len(cols))
    for j, m in enumerate(models):
        v = np.array([table[m][c] for c in cols]) * scale
        if log:
            v = np.where(v > 0, v, zero_at)
        ax.bar(x + (j - (len(models) - 1) / 2) * width, v, width, color=STYLE[m]["color"], label=result.label(m),
               bottom=zero_at / 3 if log else 0)
    if log:
        ax.set_yscale("log")
        ax.set_ylim(zero_at / 3, 1)
    else:
        top = max((np.nanmax([table[m][c] for c in cols]) for m in models), default=0) * scale
        ax.set_ylim(0, 1.3 * top if top > 0 else 1)
    ax.set_xticks(x, cols)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=9, ncol=2, loc="upper left")
    ax.grid(True, axis="y", alpha=0.3)


def stability(result, path: Path) -> Path:
    """Relative tip and Jacobian errors against the 50-digit arc as every section nears straight,
    and the tip error in metres beside the size of the bend itself."""
    plt = _plt()
    st = result.stability
    d = np.array(st.distances)
    x_equal = 1e-17  # where "exactly equal" is drawn
    xs = np.where(d > 0, d, x_equal)
    fig, axes = plt.subplots(1, 3, figsize=(22, 7.2))
    box = dict(facecolor="white", edgecolor="none", alpha=0.8, pad=1)
    ticks = [10.0 ** -k for k in range(1, 16, 2)] + [x_equal]
    tick_labels = [f"1e-{k}" for k in range(1, 16, 2)] + ["0\n(equal)"]
    for ax, what, title in zip(axes[:2], ("fk", "jacobian"), ("tip position", "Jacobian")):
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
        ax.axhspan(2.0, 300, color="mistyrose", zorder=0)
        ax.text(0.2, 1.3e2, "× = singular: SingularConfigurationError raised (the formula gives NaN)",
                fontsize=8, va="center")
        ax.axvline(3e-17, color="0.5", lw=0.8)
        ax.set_xticks(ticks, tick_labels)
        ax.set_xlim(0.3, 5e-18)  # decreasing: left to right the arm approaches straight
        ax.set_ylim(FLOOR / 2, 300)
        log_ratio_axis(ax.yaxis, FLOOR / 2, 300)
        ax.set_xlabel("actuator length difference δ in every section [m]  (towards straight →)")
        ax.set_ylabel(f"relative error of the {title} (max norm)")
        ax.set_title(f"{title}: relative error against the 50-digit exact arc")
        ax.grid(True, which="major", alpha=0.3)
    ax = axes[2]
    bend = np.array(st.bend_offset)
    ax.loglog(xs[d > 0], bend[d > 0], color="k", lw=2.5, alpha=0.35,
              label="effect of the sections' lateral offsets (1 − cos θ)/κ on the tip")
    for m in st.points:
        err = np.array(st.tip_error_m(m))
        style = {k: v for k, v in STYLE[m].items() if k in ("color", "ls")}
        ax.loglog(xs, np.where(np.isfinite(err), np.maximum(err, 1e-20), np.nan), marker=MARKERS[m], ms=6, lw=1.6,
                  **style)
    rs = getattr(result, "radicand", None)
    if rs is not None and rs.finite_at:  # finite values of the printed radicand where the sweep refuses NaN
        pts = [(d, e) for d, e in zip(rs.distances, rs.tip_error) if math.isfinite(e)]
        ax.scatter([d for d, _ in pts], [max(e, 1e-20) for _, e in pts], s=40, facecolors="none",
                   edgecolors=STYLE["jones (printed radicand)"]["color"], marker="v", zorder=4,
                   label=f"{_label(result, rs.label)}, evaluated literally ({len(rs.nan_at)} of "
                         f"{len(rs.distances)} distances NaN)")
    ax.text(1e-8, 1e-4, "a model on the grey line has lost the\nlateral offset of every section entirely\n(kept only the rotations)",
            fontsize=9, bbox=box)
    ax.axvline(3e-17, color="0.5", lw=0.8)
    ax.set_xticks(ticks, tick_labels)
    ax.set_xlim(0.3, 5e-18)
    ax.set_ylim(1e-20, 1)
    log_length_axis(ax.yaxis, 1e-20, 1)
    ax.set_xlabel("actuator length difference δ in every section [m]  (towards straight →)")
    ax.set_ylabel("tip error (max norm) [length]")
    ax.set_title("tip error in metres, beside the bend's lateral offsets")
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=9, loc="lower left")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=10, frameon=False)
    fig.suptitle("Numerical stability as the configuration approaches straight "
                 "(below 1e-18 drawn at 1e-18; Godage and Walker-Frazelle include their approximation error)",
                 fontsize=13)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    _save(fig, path)
    return path


def godage_orders(result, path: Path) -> Path:
    """Godage's tip error against its truncation order N (configurations and workspace corners),
    its FK time in C, and its instruction counts, in separate panels."""
    plt = _plt()
    st = result.orders
    N = np.array(st.orders)
    timed = bool(st.fk_batch_ns)
    fig, axes = plt.subplots(1, 3 if timed else 2, figsize=(22 if timed else 15, 6.8), squeeze=False)
    axes = axes[0]
    ax = axes[0]
    ax.semilogy(N, np.maximum(st.max_error, FLOOR), "o-", color="tab:green", label="max over the configurations")
    ax.semilogy(N, np.maximum(st.mean_error, FLOOR), "s--", color="tab:olive", label="mean over the configurations")
    if st.workspace_max_error:
        ax.semilogy(N, np.maximum(st.workspace_max_error, FLOOR), "D-", color="tab:brown",
                    label=f"max over the {st.n_corners} workspace corners")
    for (name, tol), color in zip(THRESHOLDS.items(), ("tab:red", "tab:purple")):
        ax.axhline(tol, color=color, lw=1, ls=":")
        order = st.order_for(tol, workspace=bool(st.workspace_max_error))
        nice = name.replace("um", "µm")
        where = "workspace" if st.workspace_max_error else "configurations"
        ax.text(N.min(), tol * 1.4, f"{nice} on the {where}: N = {order}" if order else f"{nice}: not reached",
                color=color, fontsize=10)
    n0 = result.godage_order
    if N.min() <= n0 <= N.max():
        ax.axvline(n0, color="k", lw=1, ls="--")
        ax.text(n0 + 0.2, 3, f"compared N = {n0}", fontsize=10)
    # low enough for every curve and both thresholds (texts outside the axes break the layout)
    lo = max(FLOOR, min(min(st.mean_error), min(THRESHOLDS.values())) / 3)
    ax.set_ylim(lo, 20)
    log_length_axis(ax.yaxis, lo, 20)
    ax.set_xlabel("truncation order N (total degree of the Taylor polynomials)")
    ax.set_ylabel("tip distance from the exact arc")
    ax.set_title("Accuracy: configurations and workspace corners")
    ax.set_xticks(N[:: max(1, len(N) // 20)])
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, fontsize=9, frameon=False)
    if timed:
        ax = axes[1]
        ns, p25, p75 = map(np.array, (st.fk_batch_ns, st.fk_batch_p25, st.fk_batch_p75))
        ax.errorbar(N, ns, yerr=[ns - p25, p75 - ns], fmt="o-", color="tab:green", capsize=3,
                    label="Godage fk (median, p25-p75)")
        cs = result.cost
        if cs is not None:
            for m, c in cs.models.items():
                if m in STYLE and m != "godage":
                    ax.axhline(c.fk_ns, color=STYLE[m]["color"], ls=STYLE[m]["ls"], lw=1.2,
                               label=f"{result.label(m)} fk")
        ax.set_ylim(0, 1.3 * max(ns.max(), max((c.fk_ns for m, c in (cs.models.items() if cs else [])
                                                 if m in STYLE), default=0)))
        from .forms import GODAGE_SHAPE_MATRIX

        if cs is not None and GODAGE_SHAPE_MATRIX in cs.models:
            ax.text(0.02, 0.97, f"{result.label(GODAGE_SHAPE_MATRIX)}: {cs.models[GODAGE_SHAPE_MATRIX].fk_ns:.0f} ns "
                    "(off this scale)", transform=ax.transAxes, va="top", fontsize=10)
        ax.set_xlabel("truncation order N")
        ax.set_ylabel("time per FK in C [ns] (fk_batch)")
        ax.set_title(f"FK time in C: {st.n_timing_configs} random configurations, {st.timing_rounds} rounds")
        ax.set_xticks(N[:: max(1, len(N) // 20)])
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3, fontsize=9, frameon=False)
    ax = axes[-1]
    ax.plot(N, st.fk_operations, "o-", color="tab:green", label="FK")
    ax.plot(N, st.operations, "s--", color="tab:green", alpha=0.6, label="FK + Jacobian")
    ax.set_ylim(0, 1.15 * max(st.operations))
    ax.set_xlabel("truncation order N")
    ax.set_ylabel("instructions in the expression graph")
    ax.set_title("Operation count (machine-independent)")
    ax.set_xticks(N[:: max(1, len(N) // 20)])
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, fontsize=9, frameon=False)
    fig.suptitle("Godage mode-shape model (Horner form) against its truncation order", fontsize=13)
    fig.tight_layout()
    _save(fig, path)
    return path


def walker_frazelle_direction(result, path: Path) -> Path:
    """Walker-Frazelle's bending-direction and tip errors against the bending direction of one
    section, for the default span π/3 and the seed's printed 1 rad."""
    plt = _plt()
    sp = result.spans
    beta = np.degrees(sp.sweep_beta)
    fig, axes = plt.subplots(1, 2, figsize=(15, 5.8))
    styles = {"pi/3": dict(color="tab:red", ls="-"), "paper": dict(color="tab:purple", ls="--")}
    names = {"pi/3": "span π/3 (ccik default)", "paper": "span 1 rad (seed's printed eq. 15)"}
    for lab, v in sp.spans.items():
        axes[0].plot(beta, np.degrees(v.sweep_direction_error), lw=1.8, label=names.get(lab, lab), **styles.get(lab, {}))
        axes[1].plot(beta, np.array(v.sweep_tip_error) * 1e3, lw=1.8, label=names.get(lab, lab), **styles.get(lab, {}))
    name = result.robot_object.sections[sp.sweep_section].name or f"section {sp.sweep_section}"
    for ax in axes:
        for k in range(7):
            ax.axvline(60 * k, color="0.6", lw=0.6, ls=":")
        ax.set_xticks(range(0, 361, 60))
        ax.set_xlabel(f"bending direction β of the {name} section [deg] (dotted: towards or away from an actuator)")
        ax.set_xlim(0, 360)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=9)
    axes[0].set_ylabel("bending-direction error [deg]")
    axes[0].set_title("direction error of the section's bending plane")
    axes[1].set_ylabel("arm tip distance from the exact arc [mm]")
    axes[1].set_title("tip error of the whole arm (other sections straight)")
    for ax in axes:
        ax.set_ylim(0, None)
    fig.suptitle(f"Walker-Frazelle against the bending direction: {name} section bent by "
                 f"{math.degrees(sp.sweep_bend):.0f}°; with π/3 exact every 30°: at r ∈ {{0, 1}} (dotted) and, "
                 "by symmetry, at r = 1/2",
                 fontsize=12)
    fig.tight_layout()
    _save(fig, path)
    return path


def sensitivity(result, path: Path) -> Path:
    """Table III means (distance from the exact arc) under ±10 % geometry changes, and how far the
    exact tip moves."""
    plt = _plt()
    se = result.sensitivity
    col = "CFG 5-11" if "CFG 5-11" in result.columns else result.columns[-1]
    variants = [("nominal", None)] + [(f"{p} ×{f:g}", (p, f)) for p in se.parts for f in se.factors]
    fig, axes = plt.subplots(1, 2, figsize=(15, 5.6))
    x = np.arange(len(variants))
    width = 0.8 / max(1, len(se.models))
    for j, m in enumerate(se.models):
        v = [se.nominal[m][col] if key is None else se.distance[key][m][col] for _, key in variants]
        axes[0].bar(x + (j - (len(se.models) - 1) / 2) * width, np.maximum(v, 1e-18), width,
                    color=STYLE.get(m, {}).get("color", "0.5"), label=result.label(m))
    axes[0].set_yscale("log")
    lo = max(1e-18, min(min(se.nominal[m][col] for m in se.models) / 10, 1e-6))
    axes[0].set_ylim(lo, 1e-1)
    log_length_axis(axes[0].yaxis, lo, 1e-1)
    axes[0].set_xticks(x, [v[0] for v in variants], rotation=30)
    axes[0].set_ylabel(f"{col} mean tip distance from the exact arc")
    axes[0].set_title(f"Table III {col} mean, one part of the geometry changed")
    axes[0].legend(fontsize=9)
    axes[0].grid(True, axis="y", alpha=0.3)
    keys = [key for _, key in variants[1:]]
    axes[1].bar(np.arange(len(keys)), [se.exact_shift_mean[k] * 100 for k in keys], 0.6, color="0.5",
                label="mean over the configurations")
    axes[1].plot(np.arange(len(keys)), [se.exact_shift_max[k] * 100 for k in keys], "kv", label="max")
    axes[1].set_xticks(np.arange(len(keys)), [v[0] for v in variants[1:]], rotation=30)
    axes[1].set_ylabel("displacement of the exact tip [cm]")
    axes[1].set_title("How far the exact tip moves (same pressures)")
    axes[1].legend(fontsize=9)
    axes[1].grid(True, axis="y", alpha=0.3)
    fig.suptitle("Sensitivity to the illustrative geometry (±10 %); muscle layout assumed: actuator k at "
                 "(k−1)·120°, offsets as in the robot file", fontsize=12)
    fig.tight_layout()
    _save(fig, path)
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
    if result.spans is not None:
        jobs.append(("walker_frazelle_direction", lambda p: walker_frazelle_direction(result, p)))
    if result.sensitivity is not None and result.sensitivity.distance:
        jobs.append(("sensitivity", lambda p: sensitivity(result, p)))
    for key, job in jobs:
        say(f"figure {key}.png")
        job(out / f"{key}.png")
        made[key] = f"{key}.png"
    return made
