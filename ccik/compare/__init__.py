"""Rerun the seed paper's comparison of the four forward models on any robot.

    from ccik.compare import run_comparison
    result = run_comparison("octarm")              # the paper's 11 configurations
    result = run_comparison(robot, configs, measured="tips.csv", quick=True)

`run_comparison` returns a ComparisonResult: accuracy against the exact arc (a 50-digit
reference, ccik.truth.exact_arc) and between models, Table III against measured tips when given, the
near-straight stability sweep, the compiled FK's cost on random configurations, Godage's accuracy
and cost against its order (on the configurations and the workspace corners), the seed's printed
variants (Walker–Frazelle's span, Jones's n-disk arc length), the sensitivity of Table III to the
illustrative geometry, and, from all of these, where this reproduction and the paper differ
(ccik.compare.differences). `ccik compare` prints it, writes it as JSON, or writes figures and a
report.md.

Needs mpmath (the reference) at run time, and matplotlib for the figures; neither is imported
by `import ccik`.
"""

from __future__ import annotations

import importlib.util
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..machine import machine_info
from ..model import make_model
from ..models.godage import DEFAULT_ORDER as GODAGE_DEFAULT_ORDER
from ..robot import Robot
from ..robot_file import load_robot
from .accuracy import AccuracyResult, MeasuredResult, compare_accuracy, compare_measured, table3, table3_columns
from .configs import (PAPER_CONFIGS, Configuration, ConfigurationSet, ConfigFileError, Group, load_configurations,
                      load_measured)
from .differences import PAPER_COLUMNS, PAPER_TABLE3_CM
# (by another name: ccik.compare.differences stays the module)
from .differences import differences as difference_statements
from .cost import CostStudy, ModelCost, cost_study, random_configurations
from .forms import ALLEN_PRINTED, GODAGE_SHAPE_MATRIX, JONES_REWRITTEN, FormModel
from .orders import DEFAULT_ORDERS, QUICK_ORDERS, THRESHOLDS, OrderGeometryStudy, OrderStudy, order_geometry_study, order_study
from .sensitivity import SensitivityStudy, sensitivity_study
from .stability import (DISTANCES, QUICK_DISTANCES, RADICAND_DISTANCES, LiteralSweep, StabilityResult, literal_sweep,
                        sweep)
from .variants import JONES_DISK_COUNTS, JonesArcLengths, WalkerFrazelleSpans, jones_arc_lengths, walker_frazelle_spans

# The four models of the comparison, in the seed's order, with their display names.
MODELS = ("jones", "godage", "allen", "walker_frazelle")
DISPLAY = {"jones": "Jones", "godage": "Godage", "allen": "Allen", "walker_frazelle": "Walker-Frazelle"}
JONES_PRINTED = "jones (printed radicand)"  # the stability sweep's extra variant
ORDER_GEOMETRY_COLUMN = "CFG 5-11"  # the seed's bending column, where its Godage is far off
ORDER_GEOMETRY_MAX = 10  # orders above this are far below any centimetre error: not rescanned per geometry
N_RANDOM = 1000  # random in-limit configurations for the cost and Walker–Frazelle studies


def require(module: str, purpose: str, command: str = "ccik compare"):
    """Import `module` or raise an ImportError that says what it is for and how to get it."""
    if importlib.util.find_spec(module) is None:
        raise ImportError(f"{command} needs {module} for {purpose}: pip install {module} (or ccik[report])")
    return importlib.import_module(module)


@dataclass
class ComparisonResult:
    """Everything `ccik compare` computes. Lengths and positions in m, times in ns."""

    robot: str
    robot_description: str
    configs: ConfigurationSet
    lengths: np.ndarray  # (m, n) actuator lengths [m] from the pressures
    model_options: dict[str, dict]  # model name → options used
    accuracy: AccuracyResult
    measured: MeasuredResult | None = None
    stability: StabilityResult | None = None
    cost: CostStudy | None = None
    orders: OrderStudy | None = None
    spans: WalkerFrazelleSpans | None = None
    jones_arcs: JonesArcLengths | None = None
    sensitivity: SensitivityStudy | None = None
    radicand: LiteralSweep | None = None  # Jones's printed radicand evaluated literally, many δ
    order_geometry: OrderGeometryStudy | None = None  # Godage's CFG 5-11 mean by order and geometry
    calibrated: object | None = None  # ccik.compare.calibrated.CalibratedComparison, when asked for
    gravity: "GravityStudy | None" = None  # the gravity hypothesis for CFG 1 (ccik.compare.gravity)
    runtime_s: float = 0.0
    machine: dict = field(default_factory=dict)
    robot_object: Robot | None = field(default=None, repr=False)  # the Robot compared

    @property
    def columns(self) -> list[str]:
        return table3_columns(self.configs)

    def label(self, name: str) -> str:
        if name == "godage":
            return f"Godage (N={self.model_options['godage']['order']})"
        if name == GODAGE_SHAPE_MATRIX:
            return f"Godage (N={self.godage_order}, shape matrix)"
        if name == "walker_frazelle":
            span = self.model_options.get(name, {}).get("span", math.pi / 3)
            if span == "paper":
                return "Walker-Frazelle (span 1 rad)"
            if isinstance(span, (int, float)) and not math.isclose(float(span), math.pi / 3, rel_tol=1e-12):
                return f"Walker-Frazelle (span {float(span):.4g} rad)"
        if name == "jones" and self.model_options.get(name, {}).get("arc_length", "auto") not in ("auto", "mean"):
            return f"Jones ({self.model_options['jones']['arc_length']} arc)"
        return DISPLAY.get(name, name)

    def sweep_label(self, key: str) -> str:
        """Label of a stability-sweep line: a compared model, or a formula in its other evaluation
        (ccik.compare.forms); Jones and Allen say which evaluation they are when both are swept."""
        fixed = {ALLEN_PRINTED: "Allen (printed)", JONES_REWRITTEN: "Jones (rewritten)",
                 JONES_PRINTED: "Jones (printed radicand)"}
        if key in fixed:
            return fixed[key]
        swept = self.stability.points if self.stability is not None else {}
        base = self.label(key) if key in self.model_options else key
        if key == "jones" and JONES_REWRITTEN in swept:
            return base + " (printed)"
        if key == "allen" and ALLEN_PRINTED in swept:
            return base + " (rewritten)"
        return base

    @property
    def godage_order(self) -> int:
        return int(self.model_options.get("godage", {}).get("order", GODAGE_DEFAULT_ORDER))

    def findings(self) -> dict:
        """The headline numbers the issue's acceptance asks for."""
        acc = self.accuracy
        out = {
            "jones_straight_sections": dict(zip(acc.configurations, acc.jones_straight_sections)),
            "max_distance_from_exact_m": {m: float(acc.from_exact[m].max()) for m in acc.from_exact},
        }
        if "jones vs allen" in acc.pairwise:
            out["jones_vs_allen_max_m"] = float(acc.pairwise["jones vs allen"].max())
        if self.stability is not None:
            st = self.stability
            out["stability_worst"] = {
                m: {"fk": st.worst(m, "fk"), "jacobian": st.worst(m, "jacobian"),
                    "singular_at_m": [p[0] for p in st.singular_at(m)]}
                for m in st.points
            }
        if self.orders is not None:
            out["godage_order_for"] = {k: self.orders.order_for(v) for k, v in THRESHOLDS.items()}
            if self.orders.workspace_max_error:
                out["godage_order_for_workspace"] = {k: self.orders.order_for(v, workspace=True)
                                                     for k, v in THRESHOLDS.items()}
        return out

    def to_dict(self) -> dict:
        """Every number, as plain Python / numpy values (JSON via ccik.cli.common.to_jsonable)."""
        acc = self.accuracy
        names = acc.configurations
        d = {
            "robot": self.robot, "robot_description": self.robot_description,
            "configurations": {
                "name": self.configs.name, "source": self.configs.source, "pressure_unit": self.configs.pressure_unit,
                "groups": [vars(g) for g in self.configs.groups],
                "length_unit": self.configs.length_unit,
                "items": [{"name": c.name, "group": c.group, "pressures": c.pressures_in_unit,
                           "pressures_pa": c.pressures, "lengths": c.lengths_in_unit, "actuator_lengths_m": q}
                          for c, q in zip(self.configs.configurations, self.lengths)],
            },
            "models": self.model_options,
            "accuracy": {
                "exact_tip_m": dict(zip(names, acc.exact_tips)),
                "tip_m": {m: dict(zip(names, t)) for m, t in acc.tips.items()},
                "distance_from_exact_m": {m: dict(zip(names, e)) for m, e in acc.from_exact.items()},
                "pairwise_distance_m": {p: dict(zip(names, e)) for p, e in acc.pairwise.items()},
                "table3_distance_from_exact_m": acc.table_exact,
                "jones_straight_limit_sections": dict(zip(names, acc.jones_straight_sections)),
                "jones_jacobian": dict(zip(names, acc.jones_jacobian)),
            },
            "findings": self.findings(),
            "runtime_s": self.runtime_s, "machine": self.machine,
        }
        if self.measured is not None:
            ms = self.measured
            d["measured"] = {
                "measured_tip_m": dict(zip(ms.configurations, ms.measured_tips)),
                "error_m": {m: dict(zip(ms.configurations, e)) for m, e in ms.errors.items()},
                "table3_error_m": ms.table, "missing": ms.missing, "warnings": ms.warnings,
            }
        if self.stability is not None:
            d["stability"] = {
                "distances_m": self.stability.distances, "lengths_m": self.stability.lengths,
                "tip_scale_m": self.stability.tip_scale, "lateral_offset_effect_m": self.stability.bend_offset,
                "tip_error_m": {m: self.stability.tip_error_m(m) for m in self.stability.points},
                "models": {m: [{**vars(p), "fk_digits_lost": p.fk_digits_lost,
                                "jacobian_digits_lost": p.jacobian_digits_lost} for p in pts]
                           for m, pts in self.stability.points.items()},
            }
        if self.cost is not None:
            d["cost"] = {"n_configs": self.cost.n_configs, "rounds": self.cost.rounds,
                         "models": {m: vars(c) for m, c in self.cost.models.items()},
                         "ranking": self.cost.ranking(), "beats": self.cost.beats}
        if self.orders is not None:
            d["godage_orders"] = {**vars(self.orders),
                                  "order_for": {k: self.orders.order_for(v) for k, v in THRESHOLDS.items()}}
        if self.spans is not None:
            d["walker_frazelle_spans"] = {**vars(self.spans), "spans": {k: vars(v) for k, v in self.spans.spans.items()}}
        if self.jones_arcs is not None:
            d["jones_arc_lengths"] = vars(self.jones_arcs)
        if self.sensitivity is not None:
            d["sensitivity"] = self.sensitivity.to_dict()
        if self.radicand is not None:
            d["printed_radicand_literal"] = vars(self.radicand)
        if self.order_geometry is not None:
            d["godage_order_by_geometry"] = self.order_geometry.to_dict()
        if self.calibrated is not None:
            d["calibrated"] = self.calibrated.to_dict()
        if self.gravity is not None:
            from .gravity import to_dict as gravity_dict

            d["gravity_hypothesis"] = gravity_dict(self.gravity)
        d["differences"] = [vars(s) for s in difference_statements(self)]
        return d


def resolve_inputs(robot, configs) -> tuple[Robot, ConfigurationSet]:
    """The robot and the configuration set of a comparison, from objects, bundled names or paths
    (None: the paper's set and its robot); ValueError naming the argument otherwise."""
    default = configs is None
    if configs is None or isinstance(configs, (str, Path)):
        configs = load_configurations(PAPER_CONFIGS if configs is None else configs)
    elif not isinstance(configs, ConfigurationSet):
        raise ValueError(f"configs must be a ConfigurationSet or a path, got {type(configs).__name__}")
    if robot is None:
        robot = configs.robot or "octarm"
    if isinstance(robot, (str, Path)):
        robot = load_robot(robot)
    elif not isinstance(robot, Robot):
        raise ValueError(f"robot must be a ccik.Robot, a bundled robot name or a path, got {type(robot).__name__}")
    other = [i for i, s in enumerate(robot.sections) if s.m != 3]
    if other:
        # the seed comparison (its models, Walker–Frazelle's ordering, its sampled configurations)
        # is of three-actuator sections
        raise ValueError(f"robot: the model comparison is of three-actuator sections; robot '{robot.name}' has "
                         f"{robot.sections[other[0]].m} actuators in section {other[0]}: compare models on it with "
                         "ccik fk --model, or ccik calibrate --model")
    if default:
        n_given = configs.configurations[0].inputs.size
        if n_given != robot.n_actuators:
            reason = f"the paper's configurations give {n_given} pressures, robot '{robot.name}' has " \
                     f"{robot.n_actuators} actuators"
        elif any(s.actuators is None for s in robot.sections):
            reason = f"robot '{robot.name}' has no pressure actuator model to map the paper's pressures"
        else:
            reason = ""
        if reason:
            configs = sampled_configurations(robot, reason=reason)
    return robot, configs


def configuration_lengths(robot: Robot, configs: ConfigurationSet) -> np.ndarray:
    """(m, n) actuator lengths [m]: each configuration's lengths, or its pressures mapped to lengths."""
    out = []
    for c in configs.configurations:
        kind = "pressures" if c.pressures is not None else "actuator lengths"
        if c.inputs.size != robot.n_actuators:
            hint = ("" if configs.source == "<sampled>" else
                    f"; write a configuration file for this robot ({robot.n_actuators} `pressures` or `lengths` per "
                    "configuration) and pass it with --configs, or leave --configs out to compare on sampled "
                    "in-limit configurations")
            raise ValueError(f"configuration {c.name!r} has {c.inputs.size} {kind}; robot "
                             f"'{robot.name}' has {robot.n_actuators} actuators{hint}")
        try:
            if c.pressures is not None:
                out.append(robot.lengths_from_pressures(c.pressures))
            else:
                out.append(robot.check_lengths(c.lengths))
        except ValueError as exc:
            raise ValueError(f"configuration {c.name!r}: {exc}") from None
    return np.array(out, dtype=float)


N_SAMPLED = 10  # bent configurations sampled when the paper's configurations do not fit the robot


def sampled_configurations(robot: Robot, n: int = N_SAMPLED, seed: int = 0, reason: str = "") -> ConfigurationSet:
    """The rest configuration (every actuator at its section's rest length: straight) as a control
    case, and `n` random in-limit configurations (ccik.compare.cost.random_configurations): what
    the comparison runs on for a robot the paper's configuration file does not fit."""
    rest = np.repeat([s.rest_length for s in robot.sections], 3)
    Q = random_configurations(robot, n, seed=seed)
    items = [Configuration("REST", "rest", None, None, None, rest, rest)]
    items += [Configuration(f"S{k + 1}", "sampled", None, None, None, q, q) for k, q in enumerate(Q)]
    return ConfigurationSet(
        name=f"{robot.name}_sampled", configurations=tuple(items),
        groups=(Group("rest", "rest", "every actuator at its rest length (control)", control=True),
                Group("sampled", f"S1-S{n}", f"random in-limit configurations (seed {seed})")),
        length_unit="m", robot=robot.name, source="<sampled>",
        description=f"sampled: the rest configuration and {n} random in-limit configurations of robot "
                    f"'{robot.name}' (seed {seed})" + (f", since {reason}" if reason else ""),
    )


def run_comparison(robot: Robot | str | None = None, configs: ConfigurationSet | str | Path | None = None, *,
                   measured: dict | str | Path | None = None, godage_order: int | None = None,
                   models=None, span="pi/3", jones_arc_length: str = "auto", jones_disks=JONES_DISK_COUNTS,
                   quick: bool = False, stability: bool = True, cost: bool = True, orders=None, distances=None,
                   variants: bool = True, sensitivity: bool = True, n_random: int = N_RANDOM,
                   cost_rounds: int | None = None, progress=None, gravity: bool | None = None) -> ComparisonResult:
    """Run the comparison. robot/configs: objects, names or paths (default: the paper's
    configurations on the robot they name, octarm). measured: {name: (3,) [m]} or a CSV/TOML file;
    measured tips inside the configuration file are used too. models: names to compare (default
    all four). godage_order (default ccik.models.godage.DEFAULT_ORDER), span ("pi/3", "paper" or
    rad) and jones_arc_length set the compared models' options. jones_disks: disk counts for the
    study of Jones's printed n-disk arc length (() to skip). quick: a short form for demos (7
    stability distances, fewer timing rounds, no Godage order study). orders: Godage orders to
    study (default 1–20; () to skip). n_random: random configurations for the cost table and the
    Walker–Frazelle spans (at least 1,000 unless quick). progress: callable taking one line of text.
    gravity: the gravity hypothesis for the control configuration with the rod model
    (ccik.compare.gravity; default: unless quick, for 3-section robots with a control group).
    """
    require("mpmath", "the 50-digit reference arc")
    from ..models.godage import check_options as check_godage

    godage_order = GODAGE_DEFAULT_ORDER if godage_order is None else godage_order
    check_godage(order=godage_order)
    for order in (orders or ()):
        check_godage(order=order)  # fail now, not after the other parts
    names = _model_names(models)
    if span == "pi/3":
        span = math.pi / 3
    if isinstance(n_random, bool) or not isinstance(n_random, int) or n_random < (10 if quick else 1000):
        raise ValueError(f"n_random must be an integer ≥ {10 if quick else 1000}, got {n_random!r}")
    t_start = time.perf_counter()
    say = progress or (lambda _msg: None)
    robot, configs = resolve_inputs(robot, configs)
    if jones_arc_length in ("sin", "arcsin") and "jones" in names and not any(s.n_disks for s in robot.sections):
        raise ValueError(f"--jones-arc {jones_arc_length} (jones_arc_length): robot '{robot.name}' has no spacer "
                         "disks (n_disks = 0 in every section), so the n-disk arc length does not apply and Jones "
                         "would be unchanged; use --jones-arc auto or mean, or --jones-disks N,M for the study of "
                         "the n-disk form with N and M disks per section")
    lengths = configuration_lengths(robot, configs)
    options = {"godage": {"order": godage_order}, "walker_frazelle": {"span": span},
               "jones": {"arc_length": jones_arc_length}, "allen": {}}
    compared = {name: make_model(robot, name, **options[name]) for name in names}
    say(f"accuracy: {len(configs.configurations)} configurations, robot {robot.name}")
    accuracy = compare_accuracy(robot, configs, compared, lengths)
    result = ComparisonResult(
        robot=robot.name, robot_description=robot.description, configs=configs, lengths=lengths,
        model_options={name: dict(m.options) for name, m in compared.items()}, accuracy=accuracy,
        robot_object=robot,
    )
    tips = _measured_tips(configs, measured)
    if tips:
        result.measured = compare_measured(accuracy, configs, tips,
                                           robot_length=sum(sec.rest_length for sec in robot.sections))
        for warning in result.measured.warnings:
            say(warning)
    if stability:
        _stability(result, robot, compared, jones_arc_length, distances, quick, say)
    Q_random = random_configurations(robot, n_random) if (cost or variants) else None
    if cost:
        result.machine = machine_info()
        timed = dict(compared)
        if "godage" in compared:
            say(f"cost: compiling Godage's shape-matrix form at N = {godage_order} (cached after the first run)")
            timed[GODAGE_SHAPE_MATRIX] = make_model(robot, "godage", order=godage_order, form="shape_matrix")
        rounds = cost_rounds or (7 if quick else 31)
        say(f"cost: fk in C on {n_random} random configurations, {len(timed)} models interleaved in {rounds} rounds")
        result.cost = cost_study(timed, Q_random, rounds=rounds)
    if orders is None:
        orders = () if quick else DEFAULT_ORDERS
    if len(orders):
        say(f"godage orders {min(orders)}..{max(orders)} (a new order compiles a kernel once, ~1 s)")
        result.orders = order_study(robot, lengths, accuracy.exact_tips, orders, timing=cost,
                                    timing_configs=Q_random, rounds=cost_rounds or 15, progress=say)
        if "godage" in compared and ORDER_GEOMETRY_COLUMN in table3_columns(configs):
            say("godage orders on the geometry variants (radius and length scaled)")
            result.order_geometry = order_geometry_study(
                robot, configs, configuration_lengths, [o for o in orders if o <= ORDER_GEOMETRY_MAX],
                ORDER_GEOMETRY_COLUMN)
    if variants:
        say("variants: Walker-Frazelle span pi/3 and 1 rad; Jones n-disk arc length (sin, arcsin)")
        result.spans = walker_frazelle_spans(robot, Q_random, lengths, accuracy.exact_tips)
        if len(jones_disks):
            result.jones_arcs = jones_arc_lengths(robot, lengths, accuracy.exact_tips, jones_disks)
    if sensitivity:
        say("sensitivity: Table III means with the geometry changed by ±10 %")
        result.sensitivity = sensitivity_study(robot, configs, lengths_of=configuration_lengths,
                                               options=options, names=[n for n in names if n in ("godage", "walker_frazelle")] or names,
                                               measured=tips or None)
    if gravity is None:
        gravity = not quick and robot.n_sections == 3 and any(g.control for g in configs.groups)
    if gravity:
        from .gravity import gravity_study

        say("gravity hypothesis: the rod model ('cosserat') sagging the unactuated arm by 3.3-3.6 cm")
        result.gravity = gravity_study(robot, configs, lengths, accuracy.exact_tips,
                                       dict(zip(PAPER_COLUMNS, PAPER_TABLE3_CM["allen"])), result.columns)
    result.runtime_s = time.perf_counter() - t_start
    return result


def _measured_tips(configs: ConfigurationSet, measured) -> dict[str, np.ndarray]:
    """Measured tip positions [m] by configuration name: the configuration file's, and those of
    `measured` (a dict or a file) over them."""
    tips = configs.measured()
    if measured is not None:
        extra = measured if isinstance(measured, dict) else load_measured(measured, configs.names)
        tips.update({str(k): np.asarray(v, dtype=float).reshape(3) for k, v in extra.items()})
    return tips


def _stability(result, robot: Robot, compared: dict, jones_arc_length, distances, quick: bool, say) -> None:
    """The stability sweep towards straight (Jones and Allen each as printed and rewritten) and
    Jones's printed radicand evaluated literally, into `result`."""
    say("stability: sweep towards straight against the 50-digit reference")
    # Jones and Allen each in both evaluations: as printed and rewritten (ccik.compare.forms)
    swept = {}
    for name, model in compared.items():
        if name == "allen":
            swept[ALLEN_PRINTED] = FormModel(robot, ALLEN_PRINTED)
        swept[name] = model
        if name == "jones":
            swept[JONES_REWRITTEN] = FormModel(robot, JONES_REWRITTEN, arc_length=jones_arc_length)
            swept[JONES_PRINTED] = make_model(robot, "jones", radicand="expanded", arc_length=jones_arc_length)
    result.stability = sweep(robot, swept, distances or (QUICK_DISTANCES if quick else DISTANCES), progress=say)
    if "jones" in compared:
        say("stability: Jones's printed radicand evaluated literally at many distances")
        result.radicand = literal_sweep(robot, swept[JONES_PRINTED], JONES_PRINTED,
                                        RADICAND_DISTANCES)


def _model_names(models) -> tuple[str, ...]:
    if models is None:
        return MODELS
    if isinstance(models, str):
        models = [m.strip() for m in models.split(",") if m.strip()]
    models = list(models)
    unknown = [m for m in models if m not in MODELS]
    if unknown or not models:
        raise ValueError(f"models: unknown or empty {unknown or models!r}; choose from {', '.join(MODELS)}")
    return tuple(m for m in MODELS if m in models)  # the seed's order, no duplicates


__all__ = [
    "run_comparison", "ComparisonResult", "AccuracyResult", "MeasuredResult", "StabilityResult", "OrderStudy",
    "ModelCost", "CostStudy", "Configuration", "ConfigurationSet", "ConfigFileError", "Group", "load_configurations",
    "load_measured", "configuration_lengths", "sampled_configurations", "table3", "MODELS", "PAPER_CONFIGS",
]
