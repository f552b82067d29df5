"""The result of one controller step: `ControlStep`, and `TaskStep` for controllers built with tasks."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

STATUSES = ("solved", "recovering", "inaccurate", "max_iter", "infeasible", "error", "model_error")


@dataclass(slots=True)
class ControlStep:
    """Result of one controller step.

    q_next: commanded actuator lengths [m] (satisfies every length, pressure, rate and sum limit
        when q does; from a q outside them it moves back at the rate limits; from a q more than
        one length span outside a length limit, e.g. 1e200 m, it is q clipped to the limits and
        projected onto the sums, status "error", rate limits not applied).
    dq: q_next − q [m]. pressures: at q_next [Pa], None if the robot has no pressure model.
    error: the tip task's error at the input state, (3,) [m] or (6,) [m, rad] (position, then
        the rotation vector log(R_ref Rᵀ) of the orientation error).
    position_error [m]; orientation_error [rad], None for position references (as IKResult).
    status: "solved" (every stage's QP solved exactly, or certified by qp.certify);
        "recovering": solved, but q was outside a length/pressure bound, a sum constraint or a
        user row by more than 1e-9 m: q_next moves back towards the limits at the rate limits;
        "inaccurate" or "max_iter": the solver's iterate (not at the optimum), projected onto
        the limits; "infeasible", "error" (QP not solved, not solved within the step's
        time_limit (Python backends), or non-finite data) or "model_error" (the model's data
        were not finite at q): fallback step = projection of δq = 0, i.e. hold, or move back
        towards the limits.
    iterations: QP solver iterations, all stages (0 if unknown). solve_time: the step's solve [s]
        (for the default backend: the whole compiled call: model, every stage, projection).
    posture_skipped: a later stage (the posture) was due but its answer was not applied (its QP
        was not solved): q_next is the tip stage's step, without the posture's motion.
    limited: (stage, labels of the limits active at its optimum) for each stage where a bound or
        row was active ("length bound a3", "rate limit a0", "row 1", "obstacle 2 (sphere)
        section 1 segment 4").
    """

    q_next: np.ndarray
    dq: np.ndarray
    pressures: np.ndarray | None
    error: np.ndarray
    position_error: float
    orientation_error: float | None
    status: str
    iterations: int
    solve_time: float
    posture_skipped: bool = False
    limited: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """The QP was solved ("solved" or "recovering")."""
        return self.status == "solved" or self.status == "recovering"


@dataclass(slots=True)
class TaskStep(ControlStep):
    """ControlStep of a controller built with tasks= or configuration-dependent constraints.

    error / position_error / orientation_error: of the tip task (the first Tip* task; NaN if none).
    task_errors: each task's error at q (in the order given). stages_solved: how many stages
    were solved and applied. margin: min over the configuration-dependent rows of h(q⁺) [m]
    (the certified clearance beyond min_distance), None without such rows. shortened: the
    fraction of the solved step commanded (1: the full step). resolves: the re-solves with
    tightened configuration-dependent rows (0: the first solve kept its margins)."""

    task_errors: list = field(default_factory=list)
    stages_solved: int = 0
    margin: float | None = None
    shortened: float = 1.0
    resolves: int = 0


def norm3(a: float, b: float, c: float) -> float:
    """|(a, b, c)| as the C step computes it (csrc/ccik_fastcall.c, norm3), so that both paths
    report the same bits: scaled by the largest entry (no overflow or underflow)."""
    m = max(abs(a), abs(b), abs(c))
    if not (0 < m < math.inf):
        return math.hypot(a, b, c)  # 0, inf or NaN
    a, b, c = a / m, b / m, c / m
    return m * math.sqrt(a * a + b * b + c * c)
