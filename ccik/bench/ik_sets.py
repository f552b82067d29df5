"""Benchmark problem sets for IK, generated deterministically (fixed seeds).

Every reachable target comes from the FK of an in-limit configuration, so it is exactly
reachable by the model that generated it. `problems/ik/generate.py` writes small copies of
these sets as JSON; `ccik bench ik` regenerates them at any size.

Sets: octarm_position, octarm_pose, tdcr2_pose, octarm_near_straight, octarm_near_limit,
octarm_unreachable, the CRVisToolkit protocol crvis_{2,3}seg_{ext,inext}, and tdcr4_position
(four routed tendons per section: uniform samples projected onto the consistency rows).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..model import make_model
from ..robot import Robot, Section
from ..robot_file import load_robot
from ..ik.qp import project

SETS = ("octarm_position", "octarm_pose", "tdcr2_pose", "octarm_near_straight", "octarm_near_limit",
        "octarm_unreachable", "crvis_2seg_ext", "crvis_2seg_inext", "crvis_3seg_ext", "crvis_3seg_inext",
        "tdcr4_position")
SEEDS = {name: 1000 + i for i, name in enumerate(SETS)}

# CRVisToolkit IK benchmark protocol (University of Toronto Continuum Robotics Lab).
CRVIS_D = 0.005                      # m, actuator radius chosen for l_k = s − θ·d·cos(ψ_k − φ)
CRVIS_THETA = (0.0, math.pi / 2)
CRVIS_LENGTH = (0.04, 0.06)          # m
CRVIS_P = (0.01, 0.05, 0.1, 0.2, 0.3)


@dataclass
class ProblemSet:
    name: str
    robot: str                        # bundled robot name, or "crvis"
    kind: str                         # "position" or "pose"
    targets: np.ndarray               # (N, 3) or (N, 4, 4)
    reachable: bool = True
    q_true: np.ndarray | None = None  # (N, n) the configurations the targets came from
    starts: np.ndarray | None = None  # (N, S, n) prescribed starts (CRVis protocol)
    robots: list = field(default_factory=list)  # per-target Robot (CRVis inextensible)
    extensible: bool = True


def _uniform(rng, robot, N):
    b = robot.feasible_length_bounds
    Q = b[:, 0] + rng.random((N, robot.n_actuators)) * (b[:, 1] - b[:, 0])
    A, rhs = robot.sum_constraints()
    if A.shape[0]:
        Q = np.array([project(q, b[:, 0], b[:, 1], A, rhs) for q in Q])
    return Q


def arc_lengths(s, theta, phi, d, offset=0.0):
    psi = offset + np.arange(3) * 2 * math.pi / 3
    return s - theta * d * np.cos(psi - phi)


def crvis_robot(n_sections: int, extensible: bool, lengths=None) -> Robot:
    """The protocol's arm: sections of arc length in [0.04, 0.06] m (inextensible: the given
    lengths), actuators at d = 5 mm, limits covering every arc with θ ≤ π/2."""
    margin = CRVIS_THETA[1] * CRVIS_D * 1.0001
    sections = []
    for i in range(n_sections):
        if extensible:
            L0, lim = 0.05, (CRVIS_LENGTH[0] - margin, CRVIS_LENGTH[1] + margin)
        else:
            L0 = float(lengths[i])
            lim = (L0 - margin, L0 + margin)
        sections.append(Section(rest_length=L0, radius=CRVIS_D, extensible=extensible, length_limits=lim,
                                name=f"segment{i + 1}"))
    return Robot(sections, name=f"crvis_{n_sections}seg_{'ext' if extensible else 'inext'}")


def _crvis(name, N, rng):
    ns = int(name.split("_")[1][0])
    extensible = name.endswith("_ext")
    th = rng.uniform(*CRVIS_THETA, (N, ns))
    ph = rng.uniform(-math.pi, math.pi, (N, ns))
    s = rng.uniform(*CRVIS_LENGTH, (N, ns))
    robots, Q, starts, targets = [], [], [], []
    model_cache = {}
    for k in range(N):
        robot = crvis_robot(ns, extensible, s[k])
        q = np.concatenate([arc_lengths(s[k, i], th[k, i], ph[k, i], CRVIS_D) for i in range(ns)])
        st = []
        # one independent uniform configuration
        th0, ph0 = rng.uniform(*CRVIS_THETA, ns), rng.uniform(-math.pi, math.pi, ns)
        s0 = rng.uniform(*CRVIS_LENGTH, ns) if extensible else s[k]
        st.append(np.concatenate([arc_lengths(s0[i], th0[i], ph0[i], CRVIS_D) for i in range(ns)]))
        for p in CRVIS_P:  # five Gaussian perturbations of the target
            tp = np.clip(th[k] + rng.normal(0, p * math.pi / 2, ns), *CRVIS_THETA)
            pp = ph[k] + rng.normal(0, p * 2 * math.pi, ns)
            sp = np.clip(s[k] + rng.normal(0, p * 0.02, ns), *CRVIS_LENGTH) if extensible else s[k]
            st.append(np.concatenate([arc_lengths(sp[i], tp[i], pp[i], CRVIS_D) for i in range(ns)]))
        key = tuple(robot.geometry)
        model = make_model(robot, "allen")
        targets.append(model.fk(q, allow_outside_limits=True))
        robots.append(robot)
        Q.append(q)
        starts.append(np.array(st))
        model_cache[key] = model
    return ProblemSet(name, "crvis", "pose", np.array(targets), True, np.array(Q), np.array(starts), robots,
                      extensible)


def generate(name: str, N: int) -> ProblemSet:
    """Problem set `name` with N targets (the same first targets for any N ≥ ... is not
    promised; the set is a function of (name, N))."""
    if name not in SETS:
        raise ValueError(f"unknown problem set {name!r}; choose one of {', '.join(SETS)}")
    if not (isinstance(N, int) and N > 0):
        raise ValueError(f"N must be a positive integer, got {N!r}")
    rng = np.random.default_rng(SEEDS[name])
    if name.startswith("crvis"):
        return _crvis(name, N, rng)
    robot_name = name.split("_")[0]
    robot = load_robot(robot_name)
    model = make_model(robot, "allen")
    b = robot.feasible_length_bounds
    n = robot.n_actuators
    if name in ("octarm_position", "octarm_pose", "tdcr2_pose", "tdcr4_position"):
        Q = _uniform(rng, robot, N)
    elif name == "octarm_near_straight":
        # all three lengths of a section equal up to 1e-9..1e-4 m
        Q = np.empty((N, n))
        for i in range(robot.n_sections):
            rows = slice(3 * i, 3 * i + 3)
            lo, hi = b[rows, 0].max(), b[rows, 1].min()
            c = lo + 1e-4 + rng.random((N, 1)) * (hi - lo - 2e-4)
            Q[:, rows] = c + 10.0 ** rng.uniform(-9, -4, (N, 1)) * rng.uniform(-1, 1, (N, 3))
    elif name == "octarm_near_limit":
        Q = _uniform(rng, robot, N)
        at = rng.random((N, n)) < 0.4
        side = rng.random((N, n)) < 0.5
        gap = 10.0 ** rng.uniform(-12, -6, (N, n))
        Q = np.where(at & side, b[:, 0] + gap * (rng.random((N, n)) < 0.5), Q)
        Q = np.where(at & ~side, b[:, 1] - gap * (rng.random((N, n)) < 0.5), Q)
    elif name == "octarm_unreachable":
        # beyond the longest possible tip distance (the sum of the longest arc lengths)
        reach = sum(b[3 * i: 3 * i + 3, 1].max() for i in range(robot.n_sections))
        u = rng.normal(size=(N, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        r = reach * rng.uniform(1.02, 1.5, (N, 1))
        return ProblemSet(name, robot_name, "position", u * r, reachable=False)
    T = model.fk_batch(Q)
    kind = "pose" if name.endswith("_pose") else "position"
    targets = T if kind == "pose" else T[:, :3, 3]
    return ProblemSet(name, robot_name, kind, targets, True, Q)


def to_json(ps: ProblemSet) -> dict:
    out = {"name": ps.name, "robot": ps.robot, "kind": ps.kind, "reachable": ps.reachable,
           "model": "allen", "seed": SEEDS[ps.name], "n": int(len(ps.targets)),
           "targets": ps.targets.tolist()}
    if ps.q_true is not None:
        out["q_true"] = ps.q_true.tolist()
    if ps.starts is not None:
        out["starts"] = ps.starts.tolist()
        out["segment_lengths"] = [[s.rest_length for s in r.sections] for r in ps.robots]
        out["extensible"] = ps.extensible
    return out
