"""Plain numpy exact constant-curvature FK (equal to the Allen model, conventions.md) and the
scipy IK baseline: `scipy.optimize.least_squares(method="trf")` with bounds and a
finite-difference Jacobian.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def section_transform(l, L0, d, offset):
    """Exact arc of one section: R (3,3), p (3,)."""
    s = (l[0] + l[1] + l[2]) / 3.0
    u = (l[1] - l[2]) / (d * math.sqrt(3.0))
    v = (s - l[0]) / d
    th = math.hypot(u, v)
    if th < 1e-12:
        R, p = np.eye(3), np.array([0.0, 0.0, s])
    else:
        k = np.array([u, v, 0.0]) / th
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R = np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * (K @ K)
        cb, sb = v / th, -u / th
        p = (s / th) * np.array([(1 - math.cos(th)) * cb, (1 - math.cos(th)) * sb, math.sin(th)])
    if offset:
        Z = _rz(offset)
        R, p = Z @ R @ Z.T, Z @ p
    return R, p


def fk(robot, q):
    """Tip pose (4, 4) for actuator lengths q [m]."""
    R, p = np.eye(3), np.zeros(3)
    for i, sec in enumerate(robot.sections):
        Ri, pi = section_transform(q[3 * i:3 * i + 3], sec.rest_length, sec.radius, sec.offset)
        p = p + R @ pi
        R = R @ Ri
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def rotation_error(R, Rt):
    c = np.clip(0.5 * (np.trace(R @ Rt.T) - 1.0), -1.0, 1.0)
    return math.acos(c)


def solve_ik_scipy(robot, target, q0, weight=1.0, tol=1e-12, max_nfev=2000):
    """(q, success-relevant residuals) with least_squares on [p − p*; w·vec(R − R*)/√2] and,
    for inextensible sections, the sum constraint as a weighted residual row."""
    b = robot.feasible_length_bounds
    A, rhs = robot.sum_constraints()
    target = np.asarray(target, dtype=float)
    pose = target.shape == (4, 4)

    def residual(q):
        T = fk(robot, q)
        parts = [T[:3, 3] - (target[:3, 3] if pose else target)]
        if pose:
            parts.append(weight / math.sqrt(2.0) * (T[:3, :3] - target[:3, :3]).ravel())
        if A.shape[0]:
            parts.append(1e3 * (A @ q - rhs))
        return np.concatenate(parts)

    q0 = np.clip(q0, b[:, 0], b[:, 1])
    sol = least_squares(residual, q0, bounds=(b[:, 0], b[:, 1]), method="trf", jac="2-point",
                        xtol=tol, ftol=tol, gtol=tol, max_nfev=max_nfev)
    return sol
