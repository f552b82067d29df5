"""Godage's mode-shape model against its truncation order N: accuracy and cost.

The seed calls the model "computationally intensive" because the mode shape functions need a
fairly high degree to be accurate over the whole configuration space. This quantifies both
sides: the tip distance [m] from the exact arc on the comparison's configurations and on the
corners of the workspace (one or two actuators at full extension in every section: the largest
bends the arm can make, where the truncation error is largest), the number of instructions of
the FK and FK + Jacobian expression graphs, and ns per FK in C, timed interleaved across orders
in rounds on random in-limit configurations (ccik.compare.cost). Each new order compiles a new C
kernel the first time (about a second; cached on disk).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from ..model import make_model
from ..models.godage import DEFAULT_ORDER, WORKSPACE_TOLERANCE
from ..robot import Robot
from .accuracy import exact_tip_positions, tip_positions
from .cost import cost_study

DEFAULT_ORDERS = tuple(range(1, 21))
QUICK_ORDERS = (1, 2, 4, 6, 8, 10, 12, 16, 20)
THRESHOLDS = {"1 mm": 1e-3, "1 um": 1e-6}  # [m]
# Per section: which actuators are at full extension (the others at their shortest).
CORNER_PATTERNS = ((1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (0, 1, 1), (1, 0, 1))
MAX_CORNERS = 6 ** 5


def workspace_corners(robot: Robot) -> np.ndarray:
    """(6^n_sections, n) lengths [m]: every combination of one or two actuators per section at
    the top of their feasible range and the others at the bottom (for a muscle arm: one or two
    muscles at full pressure in every section). An inextensible section keeps l1 + l2 + l3 = 3·L0:
    its pattern is centred and scaled as far as the limits allow."""
    if 6 ** robot.n_sections > MAX_CORNERS:
        raise ValueError(f"robot '{robot.name}' has {robot.n_sections} sections: {6 ** robot.n_sections} corners "
                         f"is more than the {MAX_CORNERS} this study evaluates")
    bounds = robot.feasible_length_bounds
    per_section = []
    for i, s in enumerate(robot.sections):
        lo, hi = bounds[3 * i : 3 * i + 3, 0], bounds[3 * i : 3 * i + 3, 1]
        rows = []
        for pattern in CORNER_PATTERNS:
            h = np.array(pattern, dtype=float)
            if s.extensible:
                rows.append(np.where(h > 0, hi, lo))
            else:
                u = h - h.mean()
                with np.errstate(divide="ignore", invalid="ignore"):
                    room = np.where(u > 0, (hi - s.rest_length) / u, np.where(u < 0, (lo - s.rest_length) / u, np.inf))
                rows.append(s.rest_length + room.min() * u)
        per_section.append(rows)
    return np.array([np.concatenate(c) for c in itertools.product(*per_section)])


@dataclass
class OrderStudy:
    orders: list[int]
    max_error: list[float]  # [m], max over configurations of the tip distance from the exact arc
    mean_error: list[float]  # [m]
    errors: list[list[float]]  # [order][configuration] [m]
    workspace_max_error: list[float] = field(default_factory=list)  # [m], max over the workspace corners
    n_corners: int = 0
    fk_operations: list[int] = field(default_factory=list)  # instructions of the FK graph
    operations: list[int] = field(default_factory=list)  # instructions of the FK + Jacobian graph
    fk_batch_ns: list[float] = field(default_factory=list)  # median ns per configuration in C
    fk_batch_p25: list[float] = field(default_factory=list)
    fk_batch_p75: list[float] = field(default_factory=list)
    n_timing_configs: int = 0
    timing_rounds: int = 0

    def order_for(self, tolerance: float, workspace: bool = False) -> int | None:
        """Smallest scanned order whose max error, and that of every larger scanned order, is at
        most `tolerance` [m]; None if no scanned order reaches it. workspace: on the corners."""
        errors = self.workspace_max_error if workspace else self.max_error
        best = None
        for order, err in zip(reversed(self.orders), reversed(errors)):
            if not err <= tolerance:
                break
            best = order
        return best


def workspace_order_study(robot: Robot, orders, tolerance: float = WORKSPACE_TOLERANCE) -> dict:
    """Godage's largest tip distance [m] from the exact arc over the workspace corners at each
    order, and the smallest order that meets `tolerance` there (the default order's criterion)."""
    Q = workspace_corners(robot)
    exact = exact_tip_positions(robot, Q)
    errors = {}
    for order in orders:
        tips = make_model(robot, "godage", order=int(order)).fk_batch(Q, allow_outside_limits=True)[:, :3, 3]
        errors[int(order)] = float(np.linalg.norm(tips - exact, axis=1).max())
    met = [o for o in sorted(errors) if all(errors[p] <= tolerance for p in errors if p >= o)]
    return {"corners": Q, "max_error": errors, "order": met[0] if met else None, "tolerance": tolerance}


def order_study(robot: Robot, lengths: np.ndarray, exact_tips: np.ndarray, orders=DEFAULT_ORDERS,
                timing: bool = True, timing_configs: np.ndarray | None = None, rounds: int = 15,
                workspace: bool = True, progress=None) -> OrderStudy:
    """Godage at each order on configurations `lengths` (m, n) [m] with exact tips (m, 3) [m];
    timing on `timing_configs` (N, n) [m], interleaved across orders in `rounds` rounds."""
    orders = [int(o) for o in orders]
    if not orders:
        raise ValueError("orders must not be empty")
    study = OrderStudy(orders=orders, max_error=[], mean_error=[], errors=[])
    models = {}
    for order in orders:
        model = models[order] = make_model(robot, "godage", order=order)
        e = np.linalg.norm(tip_positions(model, lengths) - exact_tips, axis=1)
        study.errors.append(e.tolist())
        study.max_error.append(float(e.max()))
        study.mean_error.append(float(e.mean()))
        study.fk_operations.append(int(model.symbolic.fk.n_instructions()))
        study.operations.append(int(model.symbolic.fk_jacobian.n_instructions()))
        if progress:
            progress(f"godage order {order}: max tip error {e.max():.2e} m")
    if workspace:
        ws = workspace_order_study(robot, orders)
        study.workspace_max_error = [ws["max_error"][o] for o in orders]
        study.n_corners = len(ws["corners"])
    if timing and timing_configs is not None:
        cs = cost_study(models, timing_configs, rounds=rounds)
        study.fk_batch_ns = [cs.models[o].fk_ns for o in orders]
        study.fk_batch_p25 = [cs.models[o].fk_ns_p25 for o in orders]
        study.fk_batch_p75 = [cs.models[o].fk_ns_p75 for o in orders]
        study.n_timing_configs, study.timing_rounds = cs.n_configs, cs.rounds
    return study


def order_text(study: OrderStudy, tolerance: float, workspace: bool = False) -> str:
    """'N = 7', or, when the scan skipped the orders just below the one found, the range the
    threshold lies in ('N between 5 and 8 (…)'), or 'not reached in the scanned orders'."""
    order = study.order_for(tolerance, workspace)
    if order is None:
        return "not reached in the scanned orders"
    below = [o for o in study.orders if o < order]
    if order == 1 or (below and max(below) == order - 1):
        return f"N = {order}"
    low = max(below) + 1 if below else 1
    return (f"N between {low} and {order} (N = {order} meets it; orders {low}–{order - 1} were not scanned, "
            f"scan them with --orders {low}-{order})")


def fmt_order(order: int | None) -> str:
    return "not reached" if order is None else str(order)


# Geometry variants for the order Godage would need to reproduce a given error: actuator radius
# and arm length (rest length, limits and gain together, ccik.compare.sensitivity) scaled.
GEOMETRY_RADIUS_FACTORS = (0.8, 0.9, 1.0, 1.1, 1.2)
GEOMETRY_LENGTH_FACTORS = (0.9, 1.0, 1.1)


@dataclass
class OrderGeometryStudy:
    """Godage's mean tip distance [m] from the exact arc over `column` of Table III, per order,
    on the robot with its radius and length scaled: means[(radius factor, length factor)][order]."""

    column: str
    orders: list[int]
    means: dict[tuple, dict[int, float]] = field(default_factory=dict)

    def highest_order_at_least(self, key: tuple, threshold: float) -> int | None:
        """Largest scanned order whose mean is at least `threshold` [m] (None if none)."""
        at_least = [o for o, m in self.means[key].items() if m >= threshold]
        return max(at_least) if at_least else None

    def to_dict(self) -> dict:
        return {"column": self.column, "orders": self.orders,
                "mean_m": {f"radius x{a:g}, length x{b:g}": v for (a, b), v in self.means.items()}}


def order_geometry_study(robot: Robot, configs, lengths_of, orders, column: str,
                         radius_factors=GEOMETRY_RADIUS_FACTORS,
                         length_factors=GEOMETRY_LENGTH_FACTORS) -> OrderGeometryStudy:
    """Godage's Table III mean over `column` at each order, on every radius × length variant of
    the robot (the same pressures; configurations given as lengths scale with the arm).
    lengths_of(robot, configs): the configurations' actuator lengths."""
    from dataclasses import replace

    from .accuracy import table3
    from .sensitivity import scaled_robot

    study = OrderGeometryStudy(column=column, orders=[int(o) for o in orders])
    for a in radius_factors:
        for b in length_factors:
            r = robot if a == 1.0 else scaled_robot(robot, "radius", a)
            cs = configs
            if b != 1.0:
                r = scaled_robot(r, "length", b)
                cs = replace(configs, configurations=tuple(
                    c if c.lengths is None else replace(c, lengths=c.lengths * b) for c in configs.configurations))
            Q = lengths_of(r, cs)
            exact = exact_tip_positions(r, Q)
            study.means[(a, b)] = {
                o: table3(np.linalg.norm(tip_positions(make_model(r, "godage", order=o), Q) - exact, axis=1), cs)[column]
                for o in study.orders}
    return study


__all__ = ["OrderStudy", "OrderGeometryStudy", "order_geometry_study", "order_study", "order_text", "workspace_corners", "workspace_order_study", "DEFAULT_ORDER"]
