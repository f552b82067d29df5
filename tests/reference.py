"""Independent high-precision reference: the exact constant-curvature arc in mpmath.

Written from the geometry in conventions.md (arc length = mean actuator length, l_k =
s − θ·d·cos(ψ_k − β)), not from ccik's code, and evaluated with 50 significant digits.
"""

from __future__ import annotations

import mpmath as mp
import numpy as np

mp.mp.dps = 50


def _rot_z(a):
    c, s = mp.cos(a), mp.sin(a)
    return mp.matrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def arc_parameters(l1, l2, l3, d):
    """(s, θ, β) of the exact arc through three actuators at angles 0, 2π/3, 4π/3."""
    s = (l1 + l2 + l3) / 3
    # θ·cos β and θ·sin β from l_k = s − θ d cos(ψ_k − β), solved by projection on cos ψ_k, sin ψ_k.
    c = -(2 / (3 * d)) * sum(l * mp.cos(2 * mp.pi * k / 3) for k, l in enumerate((l1, l2, l3)))
    s_ = -(2 / (3 * d)) * sum(l * mp.sin(2 * mp.pi * k / 3) for k, l in enumerate((l1, l2, l3)))
    theta = mp.sqrt(c * c + s_ * s_)
    beta = mp.atan2(s_, c) if theta != 0 else mp.mpf(0)
    return s, theta, beta


def arc_transform(s, theta, beta):
    """(R, p) of the exact arc: rotation θ about (−sin β, cos β, 0)."""
    if theta == 0:
        return mp.eye(3), mp.matrix([0, 0, s])
    axis = [-mp.sin(beta), mp.cos(beta), mp.mpf(0)]
    K = mp.matrix([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = mp.eye(3) + mp.sin(theta) * K + (1 - mp.cos(theta)) * K * K
    rho = s / theta
    p = mp.matrix([rho * (1 - mp.cos(theta)) * mp.cos(beta), rho * (1 - mp.cos(theta)) * mp.sin(beta),
                   rho * mp.sin(theta)])
    return R, p


def tip_pose(q, geometry):
    """Exact tip pose (mp 4×4) of a chain; geometry = (L0, d, ψ0, n_disks) per section."""
    q = [mp.mpf(x) if not isinstance(x, mp.mpf) else x for x in q]
    R, p = mp.eye(3), mp.matrix([0, 0, 0])
    for i in range(len(q) // 3):
        d, offset = mp.mpf(geometry[4 * i + 1]), mp.mpf(geometry[4 * i + 2])
        s, theta, beta = arc_parameters(q[3 * i], q[3 * i + 1], q[3 * i + 2], d)
        Ri, pi = arc_transform(s, theta, beta + offset)  # offset rotates the actuators, hence β
        p = p + R * pi
        R = R * Ri
    T = mp.eye(4)
    for a in range(3):
        for b in range(3):
            T[a, b] = R[a, b]
        T[a, 3] = p[a]
    return T


def jacobian(q, geometry, h=mp.mpf("1e-20")):
    """(6, n) reference Jacobian: central differences at 50 digits (truncation error ~h²)."""
    q = [mp.mpf(x) for x in q]
    T0 = tip_pose(q, geometry)
    R0 = T0[:3, :3]
    J = mp.matrix(6, len(q))
    for j in range(len(q)):
        qp, qm = list(q), list(q)
        qp[j] += h
        qm[j] -= h
        Tp, Tm = tip_pose(qp, geometry), tip_pose(qm, geometry)
        dT = (Tp - Tm) / (2 * h)
        W = dT[:3, :3] * R0.T
        for a in range(3):
            J[a, j] = dT[a, 3]
        J[3, j], J[4, j], J[5, j] = W[2, 1], W[0, 2], W[1, 0]
    return J


def to_numpy(M) -> np.ndarray:
    return np.array(M.tolist(), dtype=float)


def relative_error(value: np.ndarray, reference_mp) -> float:
    """max |value − ref| / max |ref|, with the difference taken in high precision."""
    ref = reference_mp
    rows, cols = ref.rows, ref.cols
    err = max(abs(mp.mpf(float(value[a, b])) - ref[a, b]) for a in range(rows) for b in range(cols))
    scale = max(abs(ref[a, b]) for a in range(rows) for b in range(cols))
    return float(err / scale)
