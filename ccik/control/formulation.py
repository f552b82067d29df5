"""The controller's QP, exactly: one function of (q, FK, J, reference, limits).

Notation: n actuators, q [m] the current actuator lengths, T = FK(q) (4×4, base frame) with
position p and rotation R, J = ∂(p, θ)/∂q (6×n; rows 3–5 are ω with Ṙ = [ω]×R, base frame),
dt [s] the control period. The decision variable is δq [m]; the command is q⁺ = q + δq.

Task error and desired velocity
    position reference:  e = p_ref − p (3),          J_t = J[0:3],  W = w_p·I₃
    pose reference:      e = (p_ref − p, e_o) (6),   J_t = J,       W = diag(w_p·I₃, w_o·I₃)
        e_o = log(R_ref·Rᵀ)^∨ ∈ ℝ³, |e_o| ≤ π  (base frame; exp([e_o]×)·R = R_ref)
    v* = v_ff + K·e with K = diag(K_p·I₃ [, K_o·I₃]) [1/s]; v_ff = (v_ref [, ω_ref]).

Cost (the issue's)   ½‖J_t δq − dt·v*‖²_W + ½λ‖δq‖² + ½μ‖q + δq − q_rest‖²
    ⇒  H = J_tᵀ W J_t + (λ + μ)·I,    g = −dt·J_tᵀ W v* + μ·(q − q_rest)
    (the constant term is dropped; H is positive definite because λ + μ > 0).

Constraints (see ccik.control.limits)
    box          lo ≤ δq ≤ hi,  lo = clip(q_lo − q, r_lo, r_hi),  hi = clip(q_hi − q, r_lo, r_hi)
                 q_lo, q_hi: length bounds ∩ pressure bounds (exact length images);
                 r_lo, r_hi: the rate box, ∩ of ±(length rate)·dt and the pressure-rate image
                 (affine maps: ±gain·ṗ_max·dt). Outside [q_lo, q_hi] the rate wins, so the
                 box lies on the side that moves back towards the limits.
    equalities   S δq = t,  t = clip(b − S q, S·lo, S·hi)   (inextensible sums, S q⁺ = b)
    rows         c_lo − C q ≤ C δq ≤ c_hi − C q             (user constraints on q⁺)

Solution and guarantee
    δq* = argmin, then q⁺ = q + P(δq*) with P the exact Euclidean projection onto {box, S δq = t}
    (ccik.control.limits.project). For an exact solver P is the identity up to rounding; for an
    iterative one (OSQP) it removes the solver's tolerance from the limits, so q⁺ satisfies the
    length, pressure, length-rate, pressure-rate and sum limits to rounding (≤ 1e-12 m).

A port (e.g. generated C) that builds (H, g, lo, hi, S, t, C, c_lo − Cq, c_hi − Cq) this way and
solves the QP exactly reproduces `ResolvedRateController(..., solver="daqp")` to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .limits import LimitSet
from .reference import Reference, orientation_error


@dataclass(frozen=True)
class Weights:
    """QP parameters. gain K_p, orientation_gain K_o [1/s]; position_weight w_p [1/m²],
    orientation_weight w_o [1/rad²]; damping λ and rest_weight μ [1/m²]; q_rest [m]."""

    gain: float
    orientation_gain: float
    position_weight: float
    orientation_weight: float
    damping: float
    rest_weight: float
    q_rest: np.ndarray


@dataclass
class QP:
    """min ½ δqᵀH δq + gᵀδq  s.t.  lo ≤ δq ≤ hi,  S δq = t,  r_lo ≤ C δq ≤ r_hi."""

    H: np.ndarray
    g: np.ndarray
    box: np.ndarray  # (2, n): rows lo, hi
    S: np.ndarray
    t: np.ndarray
    C: np.ndarray
    r_lo: np.ndarray
    r_hi: np.ndarray
    error: np.ndarray  # the task error e at q (3 or 6)

    @property
    def lo(self) -> np.ndarray:
        return self.box[0]

    @property
    def hi(self) -> np.ndarray:
        return self.box[1]


def task_error(T: np.ndarray, reference: Reference) -> np.ndarray:
    """e = p_ref − p, and for poses e_o = log(R_ref Rᵀ)^∨ stacked below it."""
    ep = reference.position - T[:3, 3]
    if reference.orientation is None:
        return ep
    return np.concatenate([ep, orientation_error(reference.orientation, T[:3, :3])])


def build_qp(q: np.ndarray, T: np.ndarray, J: np.ndarray, reference: Reference, weights: Weights,
             limits: LimitSet, dt: float) -> QP:
    """The QP of one controller step (module docstring), in dense numpy: the reference. The
    controller's OSQP hot path writes the same data without building it (ccik.control.fastpath,
    tested equal to this); the qpsolvers backends, user rows and `ResolvedRateController.qp` use it."""
    n = q.shape[0]
    ep = reference.position - T[:3, 3]
    wp = weights.position_weight
    if reference.orientation is None:
        e, Jt = ep, J[:3]
        wv = (-dt * wp) * (reference.velocity + weights.gain * ep)  # −dt·W·v*
        H = (wp * Jt).T @ Jt
    else:
        eo = orientation_error(reference.orientation, T[:3, :3])
        e, Jt = np.concatenate([ep, eo]), J
        w = np.repeat([wp, weights.orientation_weight], 3)
        v = np.concatenate([reference.velocity + weights.gain * ep,
                            reference.angular_velocity + weights.orientation_gain * eo])
        wv = (-dt * w) * v
        H = (w[:, None] * Jt).T @ Jt
    H.ravel()[:: n + 1] += weights.damping + weights.rest_weight
    g = Jt.T @ wv
    g += weights.rest_weight * (q - weights.q_rest)
    box = limits.delta_bounds(q).copy()
    t = limits.sum_targets(q, box) if limits.S.shape[0] else limits.b
    r_lo, r_hi = limits.row_bounds(q) if limits.C.shape[0] else (limits.c_lo, limits.c_hi)
    return QP(H, g, box, limits.S, t, limits.C, r_lo, r_hi, e)
