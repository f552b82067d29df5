"""The seed's printed variants of two models, beside the forms ccik uses by default.

Walker–Frazelle: eq. 15 as printed interpolates the bending direction over a span of 1 rad;
ccik's default is π/3, exact at r = 0 and r = 1 (docs/conventions.md). Compared by the bending
direction error [rad] of each section (the angle between the model's and the exact bending
plane, in the section's base frame) and the tip distance [m] from the exact arc, on random
in-limit configurations and, for the figure, against the bending direction of one section.

Jones: eq. 2 is the arc length of an n-disk section; the seed prints it with sin, Jones & Walker
(2006) with arcsin. Both tend to the mean length as n → ∞ and differ from it, and so from the
exact arc of a continuous backbone (Allen), by about s·g/(54·n²·d²). Compared on the
comparison's configurations with each section given n spacer disks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..model import make_model
from ..robot import Robot
from .accuracy import exact_tip_positions

SPANS = {"pi/3": math.pi / 3, "paper": "paper"}  # label → walker_frazelle span option
JONES_DISK_COUNTS = (3, 10)
JONES_FORMS = {"sin": "sin (seed's eq. 2)", "arcsin": "arcsin (Jones & Walker 2006)"}


def section_direction_errors(robot: Robot, model, Q: np.ndarray) -> np.ndarray:
    """(N, n_sections) |bending-plane angle error| [rad] of each section against the exact arc.
    Straight sections (no bend) give 0."""
    allen = make_model(robot, "allen")
    out = np.zeros((len(Q), robot.n_sections))
    for k, q in enumerate(Q):
        A, B = model.section_transforms(q, True), allen.section_transforms(q, True)
        for i in range(robot.n_sections):
            a, b = A[i, :2, 3], B[i, :2, 3]
            if np.linalg.norm(b) < 1e-12 * robot.sections[i].rest_length:
                continue
            out[k, i] = abs(math.atan2(a[0] * b[1] - a[1] * b[0], float(a @ b)))
    return out


@dataclass
class SpanResult:
    label: str
    span: object  # the option value
    direction_error_max: float  # [rad] over random configurations and sections
    direction_error_mean: float  # [rad]
    tip_error_max: float  # [m] over random configurations
    tip_error_mean: float  # [m]
    config_tip_error_max: float  # [m] on the comparison's configurations
    sweep_direction_error: list[float] = field(default_factory=list)  # [rad] against sweep_beta
    sweep_tip_error: list[float] = field(default_factory=list)  # [m]


@dataclass
class WalkerFrazelleSpans:
    n_random: int
    sweep_beta: list[float]  # [rad] bending direction of the swept section
    sweep_bend: float  # [rad] its bending angle
    sweep_section: int
    spans: dict[str, SpanResult]


def bending_direction_sweep(robot: Robot, section: int = 0, n: int = 361) -> tuple[np.ndarray, np.ndarray, float]:
    """(β (n,) [rad], lengths (n, n_actuators) [m], bend θ [rad]): section `section` bent at the
    largest angle that fits its limits in every direction, the others at rest."""
    s = robot.sections[section]
    bounds = robot.feasible_length_bounds[3 * section : 3 * section + 3]
    psi = s.actuator_angles
    mid = float(np.clip(bounds.mean(), bounds[:, 0].max(), bounds[:, 1].min()))
    arc = mid if s.extensible else s.rest_length
    # l_k = s − θ·d·cos(ψ_k − β) must stay in [lo, hi] for every β: θ·d ≤ min(s − lo, hi − s)
    theta = 0.98 * min(arc - bounds[:, 0].max(), bounds[:, 1].min() - arc) / s.radius
    beta = np.linspace(0, 2 * math.pi, n)
    Q = np.tile(robot.feasible_length_bounds.mean(axis=1), (n, 1))
    for j, other in enumerate(robot.sections):
        if not other.extensible:
            Q[:, 3 * j : 3 * j + 3] = other.rest_length
    Q[:, 3 * section : 3 * section + 3] = arc - theta * s.radius * np.cos(psi[None, :] - beta[:, None])
    return beta, Q, theta


def walker_frazelle_spans(robot: Robot, Q_random: np.ndarray, lengths: np.ndarray, exact_tips: np.ndarray,
                          spans: dict = SPANS) -> WalkerFrazelleSpans:
    """Both spans on random configurations, the comparison's configurations and a direction sweep."""
    exact_random = exact_tip_positions(robot, Q_random)
    beta, Q_sweep, theta = bending_direction_sweep(robot)
    exact_sweep = exact_tip_positions(robot, Q_sweep)
    out = WalkerFrazelleSpans(n_random=len(Q_random), sweep_beta=beta.tolist(), sweep_bend=float(theta),
                              sweep_section=0, spans={})
    for label, span in spans.items():
        m = make_model(robot, "walker_frazelle", span=span)
        dir_err = section_direction_errors(robot, m, Q_random)
        tip_err = np.linalg.norm(m.fk_batch(Q_random, allow_outside_limits=True)[:, :3, 3] - exact_random, axis=1)
        cfg_err = np.linalg.norm(m.fk_batch(lengths, allow_outside_limits=True)[:, :3, 3] - exact_tips, axis=1)
        sweep_tip = np.linalg.norm(m.fk_batch(Q_sweep, allow_outside_limits=True)[:, :3, 3] - exact_sweep, axis=1)
        sweep_dir = section_direction_errors(robot, m, Q_sweep)[:, 0]
        out.spans[label] = SpanResult(label, span, float(dir_err.max()), float(dir_err[dir_err > 0].mean())
                                      if (dir_err > 0).any() else 0.0, float(tip_err.max()), float(tip_err.mean()),
                                      float(cfg_err.max()), sweep_dir.tolist(), sweep_tip.tolist())
    return out


def with_disks(robot: Robot, n_disks: int) -> Robot:
    """The same robot with every section given `n_disks` spacer disks."""
    return replace(robot, sections=[replace(s, n_disks=int(n_disks)) for s in robot.sections],
                   name=f"{robot.name} ({n_disks} disks)")


@dataclass
class JonesArcLengths:
    disk_counts: list[int]
    # form ("sin"/"arcsin") → disk count → per configuration distance from the exact arc [m]
    distance: dict[str, dict[int, list[float]]]

    def span(self, form: str, n: int) -> tuple[float, float]:
        """(min, max) distance [m] over the bent configurations (straight ones are exact)."""
        d = np.array(self.distance[form][n])
        bent = d[d > 1e-12]
        return (float(bent.min()), float(bent.max())) if bent.size else (0.0, 0.0)


def jones_arc_lengths(robot: Robot, lengths: np.ndarray, exact_tips: np.ndarray,
                      disk_counts=JONES_DISK_COUNTS) -> JonesArcLengths:
    """Jones with the n-disk arc length (sin and arcsin forms) against the continuous-backbone
    exact arc, for each disk count."""
    counts = [int(n) for n in disk_counts]
    if any(n < 1 for n in counts):
        raise ValueError(f"disk counts must be positive integers, got {list(disk_counts)}")
    out = JonesArcLengths(disk_counts=counts, distance={f: {} for f in JONES_FORMS})
    for n in counts:
        disked = with_disks(robot, n)
        for form in JONES_FORMS:
            m = make_model(disked, "jones", arc_length=form)
            tips = np.array([m.fk(q, allow_outside_limits=True)[:3, 3] for q in lengths])
            out.distance[form][n] = np.linalg.norm(tips - exact_tips, axis=1).tolist()
    return out
