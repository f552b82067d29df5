"""Independent high-precision reference: the exact constant-curvature arc in mpmath.

Written from the geometry in docs/conventions.md (arc length = mean actuator length, l_k =
s − θ·d·cos(ψ_k − β)), not from ccik's model code, and evaluated with DIGITS significant digits.
Used by the tests and, at run time, by `ccik compare` (which needs mpmath).

Inputs are float lengths [m] taken as exact binary values, so the reference is the exact arc of
exactly the numbers a float64 model sees.
"""

from __future__ import annotations

try:
    import mpmath as mp
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise ImportError(
        "ccik.truth.exact_arc needs mpmath (the 50-digit reference of ccik compare): pip install mpmath"
    ) from exc
import numpy as np

DIGITS = 50
mp.mp.dps = max(mp.mp.dps, DIGITS)  # kept for callers that build mpf values themselves


def digits():
    """Work at DIGITS, or more if the caller already raised the precision."""
    return mp.workdps(max(mp.mp.dps, DIGITS))


def arc_parameters(l1, l2, l3, d):
    """(s, θ, β) of the exact arc through three actuators at angles 0, 2π/3, 4π/3."""
    with digits():
        l1, l2, l3, d = (mp.mpf(x) for x in (l1, l2, l3, d))
        s = (l1 + l2 + l3) / 3
        # θ·cos β and θ·sin β from l_k = s − θ d cos(ψ_k − β), by projection on cos ψ_k, sin ψ_k,
        # with the exact values cos ψ_k = (1, −1/2, −1/2), sin ψ_k = (0, √3/2, −√3/2), so that equal
        # lengths give exactly θ = 0.
        c = -(2 / (3 * d)) * (l1 - (l2 + l3) / 2)
        s_ = -(2 / (3 * d)) * (mp.sqrt(3) / 2) * (l2 - l3)
        theta = mp.sqrt(c * c + s_ * s_)
        beta = mp.atan2(s_, c) if theta != 0 else mp.mpf(0)
        return s, theta, beta


# The arithmetic is on nested lists of mpf, not mpmath matrices: the same formulas, at a fraction
# of the cost (an mp.matrix operation costs more in bookkeeping than in arithmetic at 50 digits).
def _matmul(A, B):
    """A·B of 3×3 row lists (mpf)."""
    Bt = list(zip(*B))
    return [[mp.fdot(row, col) for col in Bt] for row in A]


def _apply(R, v):
    """R·v of a 3×3 row list and a 3-list (mpf)."""
    return [mp.fdot(row, v) for row in R]


def _eye3():
    one, zero = mp.mpf(1), mp.mpf(0)
    return [[one, zero, zero], [zero, one, zero], [zero, zero, one]]


def _arc(s, theta, beta):
    """(R rows, p) of the exact arc as lists of mpf (arc_transform)."""
    if theta == 0:
        return _eye3(), [mp.mpf(0), mp.mpf(0), s]
    sb, cb = mp.sin(beta), mp.cos(beta)
    # R = I + sin θ·K + (1 − cos θ)·K² (Rodrigues) about the axis (−sin β, cos β, 0), whose
    # K = [[0, 0, cb], [0, 0, sb], [−cb, −sb, 0]] gives K² = [[−cb², −cb·sb, 0], [−sb·cb, −sb², 0],
    # [0, 0, −(cb² + sb²)]], written out: the zeros of K cost nothing.
    versine = 2 * mp.sin(theta / 2) ** 2  # 1 − cos θ without cancellation at tiny θ
    st = mp.sin(theta)
    cc, ss, cs = cb * cb, sb * sb, cb * sb
    R = [[1 - versine * cc, -versine * cs, st * cb],
         [-versine * cs, 1 - versine * ss, st * sb],
         [-st * cb, -st * sb, 1 - versine * (cc + ss)]]
    rho = s / theta
    return R, [rho * versine * cb, rho * versine * sb, rho * st]


def arc_transform(s, theta, beta):
    """(R, p) of the exact arc: rotation θ about (−sin β, cos β, 0) (mp 3×3 and 3×1)."""
    with digits():
        R, p = _arc(s, theta, beta)
        return mp.matrix(R), mp.matrix(p)


def _sections(q, geometry):
    """Per section (s, θ, β + offset) of the exact arcs, q as mpf."""
    for i in range(len(q) // 3):
        d, offset = mp.mpf(float(geometry[4 * i + 1])), mp.mpf(float(geometry[4 * i + 2]))
        s, theta, beta = arc_parameters(q[3 * i], q[3 * i + 1], q[3 * i + 2], d)
        yield s, theta, beta + offset  # offset rotates the actuators, hence β


def tip_pose(q, geometry):
    """Exact tip pose (mp 4×4) of a chain; geometry = (L0, d, ψ0, n_disks) per section."""
    with digits():
        q = [x if isinstance(x, mp.mpf) else mp.mpf(float(x)) for x in q]
        R, p = _eye3(), [mp.mpf(0)] * 3
        for s, theta, beta in _sections(q, geometry):
            Ri, pi = _arc(s, theta, beta)
            p = [a + b for a, b in zip(p, _apply(R, pi))]
            R = _matmul(R, Ri)
        T = mp.eye(4)
        for a in range(3):
            for b in range(3):
                T[a, b] = R[a][b]
            T[a, 3] = p[a]
        return T


def backbone(q, geometry, points_per_section: int = 20) -> np.ndarray:
    """(1 + n_sections·points_per_section, 3) float points [m] of the exact backbone, base first."""
    with digits():
        q = [mp.mpf(float(x)) for x in q]
        R, p = _eye3(), [mp.mpf(0)] * 3
        points = [[0.0, 0.0, 0.0]]
        for s, theta, beta in _sections(q, geometry):
            for k in range(1, points_per_section + 1):
                xi = mp.mpf(k) / points_per_section
                _, px = _arc(xi * s, xi * theta, beta)
                points.append([float(a + b) for a, b in zip(p, _apply(R, px))])
            Ri, pi = _arc(s, theta, beta)
            p = [a + b for a, b in zip(p, _apply(R, pi))]
            R = _matmul(R, Ri)
        return np.array(points)


def jacobian(q, geometry, h=None):
    """(6, n) reference Jacobian: central differences at DIGITS digits (truncation error ~h²).

    Rows 0–2 ∂p/∂q, rows 3–5 ω with Ṙ = [ω]×R, base frame.
    """
    with digits():
        h = mp.mpf("1e-20") if h is None else mp.mpf(h)
        q = [mp.mpf(float(x)) for x in q]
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
    with digits():
        ref = reference_mp
        rows, cols = ref.rows, ref.cols
        err = max(abs(mp.mpf(float(value[a, b])) - ref[a, b]) for a in range(rows) for b in range(cols))
        scale = max(abs(ref[a, b]) for a in range(rows) for b in range(cols))
        return float(err / scale)
