"""The far-target rule of solve_ik, shared by every path (single calls, batches, the baked kernel).

A target farther than FAR_FACTOR × (1 + the longest possible robot) from the base is solved as
the point in its direction at that distance: the same closest configuration, but |r|² stays
finite (a 1e300 m target would overflow it) and LM's steps keep their scale. The position error
reported is then measured to the real target (`true_position_error`).
"""

from __future__ import annotations

import math

import numpy as np

FAR_FACTOR = 1e6  # robot lengths beyond which a target is solved in its direction


def far_distance(ub: np.ndarray) -> float:
    """The clamp distance [m] for upper length limits `ub` (n,) [m]."""
    return FAR_FACTOR * (1.0 + float(np.sum(ub)))


def solved_position(p: np.ndarray, far: float) -> tuple[np.ndarray, bool]:
    """(the position solved for target position p (3,) [m], whether it was clamped to `far`)."""
    distance = math.hypot(*p)
    if not distance > far:
        return p, False
    if math.isinf(distance):  # |p| beyond the largest double: its direction from p scaled down first
        p = p / float(np.max(np.abs(p)))
        distance = math.hypot(*p)
    return p / distance * far, True


def solved_positions(P: np.ndarray, far: float) -> tuple[np.ndarray, np.ndarray]:
    """`solved_position` row by row for P (N, 3) [m]: (the positions solved, a copy where any
    row was clamped; the indices of the clamped rows)."""
    # |p| ≤ √3·max|p_i| < 2·max|p_i|: only rows with max|p_i| > far / 2 can be beyond far, and
    # only those are measured (by the single-target rule itself, so the rows are its results).
    candidates = np.flatnonzero(np.max(np.abs(P), axis=1) > 0.5 * far) if P.size else np.zeros(0, int)
    clamped = []
    out = P
    for k in candidates:
        p, is_far = solved_position(P[k], far)
        if is_far:
            if out is P:
                out = P.copy()
            out[k] = p
            clamped.append(k)
    return out, np.array(clamped, dtype=int)


def true_position_error(model, q: np.ndarray, p: np.ndarray) -> float:
    """|tip(q) − p| [m] for a clamped target p (3,) [m], from the model's FK at q (within limits)."""
    return math.hypot(*(model.fk(q)[:3, 3] - p))
