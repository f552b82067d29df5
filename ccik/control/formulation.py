"""The controller's QP, exactly: a function of (q, FK, J, reference, limits), in two stages.

Notation: n actuators, q [m] the current actuator lengths, T = FK(q) (4×4, base frame) with
position p and rotation R, J = ∂(p, θ)/∂q (6×n; rows 3–5 are ω with Ṙ = [ω]×R, base frame),
dt [s] the control period. The decision variable is δq [m]; the command is q⁺ = q + δq.

Task error and desired velocity
    position reference:  e = p_ref − p (3),          J_t = J[0:3],  W = w_p·I₃
    pose reference:      e = (p_ref − p, e_o) (6),   J_t = J,       W = diag(w_p·I₃, w_o·I₃)
        e_o = log(R_ref·Rᵀ)^∨ ∈ ℝ³, |e_o| ≤ π  (base frame; exp([e_o]×)·R = R_ref)
    v* = v_ff + K·e with K = diag(K_p·I₃ [, K_o·I₃]) [1/s]; v_ff = (v_ref [, ω_ref]).

Constraints, the same in both stages (see ccik.control.limits)
    box          lo ≤ δq ≤ hi,  lo = clip(q_lo − q, r_lo, r_hi),  hi = clip(q_hi − q, r_lo, r_hi)
                 q_lo, q_hi: length bounds ∩ pressure bounds (exact length images);
                 r_lo, r_hi: the rate box, ∩ of ±(length rate)·dt and the pressure-rate image
                 (affine maps: ±gain·ṗ_max·dt). Outside [q_lo, q_hi] the rate wins, so the
                 box lies on the side that moves back towards the limits.
    equalities   S δq = t,  t = clip(b − S q, S·lo, S·hi)   (inextensible sums, S q⁺ = b)
    rows         c_lo − C q ≤ C δq ≤ c_hi − C q             (user constraints on q⁺), each side
                 moved to the row's reach over the box [Σ min(C_rj·lo_j, C_rj·hi_j), Σ max(...)]
                 when it lies beyond it: a state off a row moves back at the rate limits

Stage 1, the task (`build_qp`)
    min ½‖J_t δq − dt·v*‖²_W + ½λ‖δq‖²      ⇒  H₁ = J_tᵀ W J_t + λ·I,  g₁ = −dt·J_tᵀ W v*
Stage 2, the posture, lexicographic (`posture_qp`; only if μ > 0)
    min ½μ‖δq + K_r·dt·(q − q_rest)‖² + ½λ‖δq‖²  s.t.  J_t δq = J_t δq₁ and the constraints above
    ⇒  H₂ = (μ + λ)·I,  g₂ = μ·K_r·dt·(q − q_rest); the m = 3 or 6 task rows join the equalities,
    made orthonormal to the sums and to each other in the scaled problem; a task row whose part
    independent of the rows before it is below 1e-6 (normalised) is implied by them and dropped
    (it carries < 1e-6 of the step's tip motion; kept, such rows left the optimum 1e-6 m
    uncertain in the redundant directions on a tendon arm). Each QP is solved cold.
    K_r (posture_gain, default 0.1 /s) asks for a posture motion of K_r·dt of the way to q_rest
    per step. It must be slow: a null-space motion δn is tip-neutral only to first order, its
    second-order tip drift ~ ‖∂²p/∂q²‖·‖δn‖² is an error that the feedback K then has to remove.
    With K_r·dt = 1 (the posture of the pre-0.2 cost, in effect) the motion uses the whole rate box
    each step and that drift reaches 0.5 mm on circles far from rest; with 0.1 /s it is < 1 µm.
    δq₁ is feasible for stage 2, so stage 2 always has a solution, and it moves the tip exactly
    as stage 1 does: the posture uses only the motions that leave the task unchanged (the null
    space of J_t within the limits) and never trades tip accuracy for posture. If stage 2 is not
    solved the step keeps δq₁ (ControlStep.status is still that of stage 1).

The damping λ (default 1e-6 m⁻²) bounds the step near singularities. It is the only bias left
in the tip motion: along a singular direction of J_t with value σ (J_tᵀWJ_t's eigenvalue σ²),
stage 1 achieves the fraction σ²/(σ² + λ) of the requested motion. Where J is well conditioned
(σ ≳ 0.1 on the bundled robots) that is a relative error < 1e-4 per step, which the feedback
K·e removes (steady state: ~2·1e-4 of one step's motion, ≪ 1 nm at dt = 10 ms). Near a
singularity (σ² ≲ λ) the step in that direction shrinks instead of blowing up.

Why lexicographic, not a null-space projector or one weighted QP. Measured by `ccik bench control`
(octarm, compiled step; 6 reachable circles far from rest, radius 2–5 cm, 2–5 cm/s, RMS after 1 s;
and the change of one step's tip motion J·δq caused by the posture, 300 random states in the
limits, many at a bound; the machine was shared, so step times are indicative):
    variant          circles: worst RMS   tip motion change, max   step median
    lexicographic    0.82 µm              8.9e-19 m (rounding)     7.4 µs
    nullspace        0.82 µm              8.3e-11 m                7.8 µs
    weighted         534 µm               9.4e-6 m                 9.4 µs
  - weighted (one QP with ½μ‖q + δq − q_rest‖² beside the task; ccik < 0.2): biased wherever q is
    far from q_rest;
  - null space (one QP, ½μ‖N(δq + K_r·dt·(q − q_rest))‖², N = I − J_t⁺J_t): unbiased while no limit
    is active; an active bound couples the null space back into the task (small: 8e-11 m), and N
    needs a regularised J_t⁺ at singular J;
  - lexicographic: exact by construction whenever the QPs are solved, defined at singularities,
    no slower (the second QP has a diagonal cost). Chosen as the default (option
    secondary="lexicographic"; "nullspace" and "weighted" stay selectable for comparison).

Scaled problem, the one every backend receives (ccik.control.qp, csrc/ccik_rr.c)
    u = δq / s with s the per-actuator scale (the rate box half-width, else the length span);
    each stage's cost (sHs, s∘g) is divided by its largest diagonal entry; a stage without a
    Tikhonov term (λ = 0 in stage 1) gets 1e-12 on the normalised diagonal (keeps H₁ positive
    definite when J_t has a null space); each equality or user row is divided by its 2-norm.
    None of this changes the solution (beyond that 1e-12 term when λ = 0).

Solution and guarantee
    δq* = argmin, then q⁺ = q + P(δq*) with P the exact Euclidean projection onto {box, S δq = t}
    (ccik.control.limits.project). For an exact solver P is the identity up to rounding; for an
    iterative one (OSQP) it removes the solver's tolerance from the limits, so q⁺ satisfies the
    length, pressure, length-rate, pressure-rate and sum limits to rounding (≤ 1e-12 m).

The default backend ("ccik") is csrc/ccik_rr.c, the same function that the generated C
controller calls: the two controllers are one algorithm with two bindings. Other backends'
answers are certified (ccik.control.qp.certify) before they count as solved: the active set
they exhibit is solved exactly and must pass the KKT test with sign-constrained multipliers,
or their own KKT residual r must bound the distance to the optimum, ‖r‖/σ_min(H) ≤ 1e-9 in
scaled units (a small residual alone is not enough: σ_min ~ 1e-9 with the default damping).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .limits import LimitSet
from .reference import Reference, orientation_error, so3_exp


@dataclass(frozen=True)
class Weights:
    """QP parameters (the posture term enters stage 2 only, see the module docstring). gain K_p, orientation_gain K_o [1/s]; position_weight w_p [1/m²],
    orientation_weight w_o [1/rad²]; damping λ and rest_weight μ [1/m²]; q_rest [m]."""

    gain: float
    orientation_gain: float
    position_weight: float
    orientation_weight: float
    damping: float
    rest_weight: float
    q_rest: np.ndarray
    posture_gain: float = 0.1  # K_r [1/s]: the posture stage asks for δq = −K_r·dt·(q − q_rest)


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
    Jt: np.ndarray | None = None  # the task rows J_t (3 or 6, n)
    tikhonov: float = 1.0  # the cost's multiple of I (λ, or μ + λ); 0: the scaled QP is regularised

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


SATURATION_MARGIN = 10.0  # csrc/ccik_rr.c RR_SAT


def saturation_factor(v_ff: np.ndarray, e: np.ndarray, gain: float, Jb: np.ndarray, box: np.ndarray,
                      dt: float) -> float:
    """f ∈ [0, 1]: the commanded task velocity v = v_ff + K·e of one block (position or
    orientation rows Jb (3, n)) is used as f·v. f < 1 when |dt·v| exceeds SATURATION_MARGIN times
    the largest displacement a step in the box can make, D = Σ_j |Jb[:, j]|·max(|lo_j|, |hi_j|):
    then |dt·f·v| = 10·D. Such a command saturates the step anyway (the rate limits bind); the
    clip keeps a reference 1e50 m away from overflowing the QP data, so the step is the correct
    saturated one. Overflow-safe (computed with the inputs normalised by their largest entry);
    the same formula as csrc/ccik_rr.c (rr_task_velocity)."""
    sig = max(float(np.max(np.abs(v_ff))), float(np.max(np.abs(e))))
    if not (sig > 1e-30 and math.isfinite(sig)):
        return 1.0
    w = v_ff / sig + gain * (e / sig)
    nw = math.sqrt(float(w @ w))
    D = SATURATION_MARGIN * float(np.sqrt((Jb * Jb).sum(axis=0)) @ np.maximum(np.abs(box[0]), np.abs(box[1])))
    if dt * nw > D / sig:
        return D / (dt * nw) / sig
    return 1.0


def saturate_reference(T: np.ndarray, J: np.ndarray, reference: Reference, weights: Weights, box: np.ndarray,
                       dt: float) -> Reference:
    """The reference whose task velocity is the saturated one (saturation_factor) at tip pose T:
    position T_p + f·e_p with velocity f·v_ff, and orientation exp(f_o·e_o)·R with angular velocity
    f_o·ω_ff. Returns `reference` itself when nothing saturates."""
    ep = reference.position - T[:3, 3]
    f = saturation_factor(reference.velocity, ep, weights.gain, J[:3], box, dt)
    fo, eo = 1.0, None
    if reference.orientation is not None:
        eo = orientation_error(reference.orientation, T[:3, :3])
        fo = saturation_factor(reference.angular_velocity, eo, weights.orientation_gain, J[3:6], box, dt)
    if f == 1.0 and fo == 1.0:
        return reference
    pos = T[:3, 3] + f * ep
    if reference.orientation is None:
        return Reference(pos, velocity=f * reference.velocity)
    R = so3_exp(fo * eo) @ T[:3, :3] if fo != 1.0 else reference.orientation
    return Reference(pos, R, f * reference.velocity, fo * reference.angular_velocity)


def build_qp(q: np.ndarray, T: np.ndarray, J: np.ndarray, reference: Reference, weights: Weights,
             limits: LimitSet, dt: float, secondary: str = "lexicographic") -> QP:
    """Stage 1 of one controller step (module docstring), in dense numpy, unscaled: the reference
    statement used by the Python backends and `ResolvedRateController.qp`. With secondary =
    "weighted" or "nullspace" the posture term is added here (single-QP variants)."""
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
    H.ravel()[:: n + 1] += weights.damping
    g = Jt.T @ wv
    mu = weights.rest_weight
    if mu and secondary == "weighted":
        H.ravel()[:: n + 1] += mu
        g += mu * (q - weights.q_rest)
    elif mu and secondary == "nullspace":
        M = Jt @ Jt.T
        M.ravel()[:: M.shape[0] + 1] += 1e-12 * np.trace(M) + 1e-300
        N = np.eye(n) - Jt.T @ np.linalg.solve(M, Jt)
        H += mu * N
        g += mu * weights.posture_gain * dt * (N @ (q - weights.q_rest))
    box = limits.delta_bounds(q).copy()
    t = limits.sum_targets(q, box) if limits.S.shape[0] else limits.b
    r_lo, r_hi = limits.row_bounds(q, box) if limits.C.shape[0] else (limits.c_lo, limits.c_hi)
    tik = weights.damping + (mu if secondary == "weighted" else 0.0)
    return QP(H, g, box, limits.S, t, limits.C, r_lo, r_hi, e, Jt, tik)


def posture_qp(q: np.ndarray, task: QP, dq1: np.ndarray, weights: Weights, dt: float) -> QP:
    """Stage 2 (module docstring): min ½μ‖δq + K_r·dt·(q − q_rest)‖² + ½λ‖δq‖² with the task
    motion J_t δq = J_t δq₁ of stage 1's solution dq1 added to the equalities."""
    n = q.shape[0]
    H = np.eye(n) * (weights.rest_weight + weights.damping)
    g = (weights.rest_weight * weights.posture_gain * dt) * (q - weights.q_rest)
    S = np.vstack([task.S, task.Jt])
    t = np.concatenate([task.t, task.Jt @ dq1])
    return QP(H, g, task.box, S, t, task.C, task.r_lo, task.r_hi, task.error, task.Jt,
              weights.rest_weight + weights.damping)
