"""Godage's mode-shape model against its truncation order N: accuracy and cost.

The seed calls the model "computationally intensive" because the mode shape functions need a
fairly high degree to be accurate over the whole configuration space. This quantifies both
sides on the comparison's configurations: the largest tip distance [m] from the exact arc, and
ns per FK and FK + Jacobian evaluation, for each order. Each new order compiles a new C kernel
the first time (about a second; cached on disk under ~/.cache/ccik).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model import make_model
from ..robot import Robot
from .accuracy import tip_positions
from .cost import model_cost

DEFAULT_ORDERS = tuple(range(1, 21))
QUICK_ORDERS = (1, 2, 4, 6, 8, 10, 12, 16, 20)
THRESHOLDS = {"1 mm": 1e-3, "1 um": 1e-6}  # [m]


@dataclass
class OrderStudy:
    orders: list[int]
    max_error: list[float]  # [m], max over configurations of the tip distance from the exact arc
    mean_error: list[float]  # [m]
    errors: list[list[float]]  # [order][configuration] [m]
    fk_ns: list[float] = field(default_factory=list)  # median ns per fk call from Python
    fk_jacobian_ns: list[float] = field(default_factory=list)
    fk_batch_ns: list[float] = field(default_factory=list)  # median ns per configuration in C
    operations: list[int] = field(default_factory=list)  # size of the fk_jacobian expression graph

    def order_for(self, tolerance: float) -> int | None:
        """Smallest scanned order whose max error, and that of every larger scanned order, is at
        most `tolerance` [m]; None if no scanned order reaches it."""
        best = None
        for order, err in zip(reversed(self.orders), reversed(self.max_error)):
            if not err <= tolerance:
                break
            best = order
        return best


def order_study(robot: Robot, lengths: np.ndarray, exact_tips: np.ndarray, orders=DEFAULT_ORDERS,
                calls: int = 5000, timing: bool = True, progress=None) -> OrderStudy:
    """Godage at each order on configurations `lengths` (m, n) [m] with exact tips (m, 3) [m]."""
    orders = [int(o) for o in orders]
    if not orders:
        raise ValueError("orders must not be empty")
    study = OrderStudy(orders=orders, max_error=[], mean_error=[], errors=[])
    # Time at a bent configuration (the one farthest from straight): the cost does not depend on q
    # beyond branch choices, and this avoids any special-cased straight path.
    q_time = lengths[int(np.argmax(np.ptp(lengths.reshape(len(lengths), -1, 3), axis=2).sum(axis=1)))]
    for order in orders:
        model = make_model(robot, "godage", order=order)
        e = np.linalg.norm(tip_positions(model, lengths) - exact_tips, axis=1)
        study.errors.append(e.tolist())
        study.max_error.append(float(e.max()))
        study.mean_error.append(float(e.mean()))
        study.operations.append(int(model.symbolic.fk_jacobian.n_instructions()))
        if timing:
            cost = model_cost(model, q_time, calls=calls, batch_size=5000)
            study.fk_ns.append(cost.fk["median"])
            study.fk_jacobian_ns.append(cost.fk_jacobian["median"])
            study.fk_batch_ns.append(cost.fk_batch["median"])
        if progress:
            progress(f"godage order {order}: max tip error {e.max():.2e} m")
    return study


def fmt_order(order: int | None) -> str:
    return "not reached" if order is None else str(order)

