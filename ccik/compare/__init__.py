"""Rerun the seed paper's comparison of the four forward models on any robot.

    from ccik.compare import run_comparison
    result = run_comparison("octarm")              # the paper's 11 configurations
    result = run_comparison(robot, configs, measured="tips.csv", quick=True)

`run_comparison` returns a ComparisonResult: accuracy against the exact arc (a 50-digit
reference) and between models, Table III against measured tips when given, the near-straight
stability sweep, compiled-path cost, and Godage's accuracy and cost against its order.
`ccik compare` prints it, writes it as JSON, or writes figures and a report.md.

Needs mpmath (the reference) at run time, and matplotlib for the figures; neither is imported
by `import ccik`.
"""

from __future__ import annotations

import importlib.util
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..model import make_model
from ..robot import Robot
from ..robot_file import load_robot
from .accuracy import AccuracyResult, MeasuredResult, compare_accuracy, compare_measured, table3, table3_columns
from .configs import (PAPER_CONFIGS, Configuration, ConfigurationSet, ConfigFileError, Group, load_configurations,
                      load_measured)
from .cost import ModelCost, model_cost
from .orders import DEFAULT_ORDERS, QUICK_ORDERS, THRESHOLDS, OrderStudy, order_study
from .stability import DISTANCES, QUICK_DISTANCES, StabilityResult, sweep

# The four models of the comparison, in the seed's order, with their display names.
MODELS = ("jones", "godage", "allen", "walker_frazelle")
DISPLAY = {"jones": "Jones", "godage": "Godage", "allen": "Allen", "walker_frazelle": "Walker-Frazelle"}
JONES_PRINTED = "jones (printed radicand)"  # the stability sweep's extra variant


def require(module: str, purpose: str):
    """Import `module` or raise an ImportError that says what it is for and how to get it."""
    if importlib.util.find_spec(module) is None:
        raise ImportError(f"ccik compare needs {module} for {purpose}: pip install {module} (or ccik[report])")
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
    cost: dict[str, ModelCost] = field(default_factory=dict)
    orders: OrderStudy | None = None
    runtime_s: float = 0.0
    machine: dict = field(default_factory=dict)
    robot_object: Robot | None = field(default=None, repr=False)  # the Robot compared

    @property
    def columns(self) -> list[str]:
        return table3_columns(self.configs)

    def label(self, name: str) -> str:
        if name == "godage":
            return f"Godage (N={self.model_options['godage']['order']})"
        return DISPLAY.get(name, name)

    def findings(self) -> dict:
        """The headline numbers the issue's acceptance asks for."""
        acc = self.accuracy
        out = {
            "jones_vs_allen_max_m": float(acc.pairwise["jones vs allen"].max()),
            "jones_straight_sections": dict(zip(acc.configurations, acc.jones_straight_sections)),
            "max_distance_from_exact_m": {m: float(acc.from_exact[m].max()) for m in acc.from_exact},
        }
        if self.stability is not None:
            st = self.stability
            out["stability_worst"] = {
                m: {"fk": st.worst(m, "fk"), "jacobian": st.worst(m, "jacobian"),
                    "singular_at_m": [p[0] for p in st.singular_at(m)]}
                for m in st.points
            }
        if self.orders is not None:
            out["godage_order_for"] = {k: self.orders.order_for(v) for k, v in THRESHOLDS.items()}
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
                "items": [{"name": c.name, "group": c.group, "pressures": c.pressures_in_unit,
                           "pressures_pa": c.pressures, "actuator_lengths_m": q}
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
                "table3_error_m": ms.table, "missing": ms.missing,
            }
        if self.stability is not None:
            d["stability"] = {
                "distances_m": self.stability.distances, "lengths_m": self.stability.lengths,
                "models": {m: [{**vars(p), "fk_digits_lost": p.fk_digits_lost,
                                "jacobian_digits_lost": p.jacobian_digits_lost} for p in pts]
                           for m, pts in self.stability.points.items()},
            }
        if self.cost:
            d["cost_ns"] = {m: vars(c) for m, c in self.cost.items()}
        if self.orders is not None:
            d["godage_orders"] = {**vars(self.orders),
                                  "order_for": {k: self.orders.order_for(v) for k, v in THRESHOLDS.items()}}
        return d


def _resolve(robot, configs) -> tuple[Robot, ConfigurationSet]:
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
    return robot, configs


def configuration_lengths(robot: Robot, configs: ConfigurationSet) -> np.ndarray:
    """(m, n) actuator lengths [m] from each configuration's pressures."""
    out = []
    for c in configs.configurations:
        if c.pressures.size != robot.n_actuators:
            raise ValueError(f"configuration {c.name!r} has {c.pressures.size} pressures; robot "
                             f"'{robot.name}' has {robot.n_actuators} actuators")
        try:
            out.append(robot.lengths_from_pressures(c.pressures))
        except ValueError as exc:
            raise ValueError(f"configuration {c.name!r}: {exc}") from None
    return np.array(out)


def run_comparison(robot: Robot | str | None = None, configs: ConfigurationSet | str | Path | None = None, *,
                   measured: dict | str | Path | None = None, godage_order: int = 8, quick: bool = False,
                   stability: bool = True, cost: bool = True, orders=None, distances=None,
                   progress=None) -> ComparisonResult:
    """Run the comparison. robot/configs: objects, names or paths (default: the paper's
    configurations on the robot they name, octarm). measured: {name: (3,) [m]} or a CSV/TOML file;
    measured tips inside the configuration file are used too. quick: a short form for demos
    (7 stability distances, fewer timing calls, no Godage order study). orders: Godage orders to
    study (default 1–20; () to skip). progress: callable taking one line of text.
    """
    require("mpmath", "the 50-digit reference arc")
    from ..models.godage import check_options as check_godage

    for order in (orders or ()):
        check_godage(order=order)  # fail now, not after the other parts
    t_start = time.perf_counter()
    say = progress or (lambda _msg: None)
    robot, configs = _resolve(robot, configs)
    lengths = configuration_lengths(robot, configs)
    models = {name: make_model(robot, name, **({"order": godage_order} if name == "godage" else {}))
              for name in MODELS}
    say(f"accuracy: {len(configs.configurations)} configurations, robot {robot.name}")
    accuracy = compare_accuracy(robot, configs, models, lengths)
    result = ComparisonResult(
        robot=robot.name, robot_description=robot.description, configs=configs, lengths=lengths,
        model_options={name: dict(m.options) for name, m in models.items()}, accuracy=accuracy,
        robot_object=robot,
    )
    tips = configs.measured()
    if measured is not None:
        extra = measured if isinstance(measured, dict) else load_measured(measured, configs.names)
        tips.update({str(k): np.asarray(v, dtype=float).reshape(3) for k, v in extra.items()})
    if tips:
        result.measured = compare_measured(accuracy, configs, tips)
    if stability:
        say("stability: sweep towards straight against the 50-digit reference")
        swept = {"jones": models["jones"], JONES_PRINTED: make_model(robot, "jones", radicand="expanded"),
                 **{k: v for k, v in models.items() if k != "jones"}}
        result.stability = sweep(robot, swept, distances or (QUICK_DISTANCES if quick else DISTANCES), progress=say)
    if cost:
        from ..bench import machine_info

        result.machine = machine_info()
        q_time = lengths[int(np.argmax(np.ptp(lengths.reshape(len(lengths), -1, 3), axis=2).sum(axis=1)))]
        for name, m in models.items():
            say(f"cost: {name}")
            result.cost[name] = model_cost(m, q_time, calls=2000 if quick else 20000,
                                           batch_size=2000 if quick else 20000)
    if orders is None:
        orders = () if quick else DEFAULT_ORDERS
    if len(orders):
        say(f"godage orders {min(orders)}..{max(orders)} (a new order compiles a kernel once, ~1 s)")
        result.orders = order_study(robot, lengths, accuracy.exact_tips, orders, timing=cost, progress=say)
    result.runtime_s = time.perf_counter() - t_start
    return result


__all__ = [
    "run_comparison", "ComparisonResult", "AccuracyResult", "MeasuredResult", "StabilityResult", "OrderStudy",
    "ModelCost", "Configuration", "ConfigurationSet", "ConfigFileError", "Group", "load_configurations",
    "load_measured", "configuration_lengths", "table3", "MODELS", "PAPER_CONFIGS",
]
