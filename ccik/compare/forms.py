"""The other evaluation of Jones's and Allen's formulas, for the stability study.

ccik's `jones` keeps the seed's eq. 1 as printed: its lateral offset (1 − cos sκ)/κ cancels
near straight. ccik's `allen` writes eq. 10's ζ = sin θ/θ and γ = (cos θ − 1)/θ² as series in
θ². To tell what is intrinsic to each model from what is only evaluation order, the study also
sweeps the other evaluation of each:

- "allen (printed)": eq. 10 literally, θ = √(u² + v²), ζ = sin θ/θ, γ = (cos θ − 1)/θ²
  (0/0 at θ = 0, where the literal formula gives NaN);
- "jones (rewritten)": Jones with (1 − cos sκ) written 2 sin²(sκ/2), nothing else changed
  (the stable radicand, the same arc length and the straight limit at exactly equal lengths,
  as ccik's `jones`).

Both are chained as ccik's models are (actuator offset by conjugation with R_z(ψ0)), built in
CasADi and evaluated by its virtual machine: fk and jacobian have the interface the sweep uses.
"""

from __future__ import annotations

import re
from types import SimpleNamespace

import casadi as ca
import numpy as np

from ..errors import SingularConfigurationError
from ..models.arc import SQRT3, rot_z, translation_z
from ..robot import ACTUATORS_PER_SECTION, GEOMETRY_PER_SECTION, Robot

ALLEN_PRINTED = "allen (printed)"
JONES_REWRITTEN = "jones (rewritten)"
GODAGE_SHAPE_MATRIX = "godage (shape matrix)"  # the cost table's extra variant


def allen_printed_section(l1, l2, l3, d):
    """Seed eqs. 10–13 evaluated as printed (one section, actuator 1 at angle 0)."""
    s = (l1 + l2 + l3) / 3  # eq. 13
    u = (l2 - l3) / (d * SQRT3)  # eq. 11
    v = (s - l1) / d  # eq. 12
    theta = ca.sqrt(u * u + v * v)
    zeta = ca.sin(theta) / theta
    gamma = (ca.cos(theta) - 1) / theta**2
    return ca.vertcat(
        ca.horzcat(gamma * v * v + 1, -gamma * u * v, zeta * v, -gamma * s * v),
        ca.horzcat(-gamma * u * v, gamma * u * u + 1, -zeta * u, gamma * s * u),
        ca.horzcat(-zeta * v, zeta * u, ca.cos(theta), zeta * s),
        ca.horzcat(0, 0, 0, 1),
    )


def jones_rewritten_section(l1, l2, l3, d, n_disks, arc_length="auto"):
    """ccik's Jones section (eqs. 1–4, stable radicand) with 1 − cos sκ as 2 sin²(sκ/2)."""
    g = ((l1 - l2) ** 2 + (l2 - l3) ** 2 + (l3 - l1) ** 2) / 2
    kappa = 2 * ca.sqrt(g) / (d * (l1 + l2 + l3))
    phi = ca.atan2(SQRT3 * (l2 + l3 - 2 * l1), 3 * (l2 - l3))
    s_mean = (l1 + l2 + l3) / 3
    if arc_length != "mean":  # the n-disk arc length, as ccik.models.jones
        half_angle = ca.sqrt(g) / (3 * n_disks * d)
        trig = ca.sin(half_angle) if arc_length == "sin" else ca.asin(half_angle)
        s = ca.if_else(n_disks > 0, n_disks * d * (l1 + l2 + l3) / ca.sqrt(g) * trig, s_mean)
    else:
        s = s_mean
    c, s_ = ca.cos(phi), ca.sin(phi)
    ck, sk = ca.cos(s * kappa), ca.sin(s * kappa)
    versine = 2 * ca.sin(0.5 * s * kappa) ** 2  # = 1 − cos sκ, without the cancellation
    H = ca.vertcat(
        ca.horzcat(c, -s_ * ck, s_ * sk, s_ * versine / kappa),
        ca.horzcat(s_, c * ck, -c * sk, -c * versine / kappa),
        ca.horzcat(0, sk, ck, sk / kappa),
        ca.horzcat(0, 0, 0, 1),
    )
    bent = H @ rot_z(-phi)
    return ca.if_else(ca.logic_and(l1 == l2, l2 == l3), translation_z(s_mean), bent)


class FormModel:
    """One of the forms above chained over the robot's sections: fk (4, 4) and jacobian (6, n)
    (rows 0–2 ∂p/∂q, rows 3–5 ω with Ṙ = [ω]×R, base frame) raise SingularConfigurationError
    where the formula gives no finite value, as ccik's models do; `symbolic.fk_jacobian` gives
    the raw values (row-major T and J) without that check."""

    def __init__(self, robot: Robot, form: str, arc_length: str = "auto"):
        if form not in (ALLEN_PRINTED, JONES_REWRITTEN):
            raise ValueError(f"form must be {ALLEN_PRINTED!r} or {JONES_REWRITTEN!r}, got {form!r}")
        self.robot, self.name = robot, form
        self.geometry = np.ascontiguousarray(robot.geometry, dtype=float)
        n = robot.n_actuators
        q = ca.SX.sym("q", n)
        geometry = ca.SX.sym("geometry", GEOMETRY_PER_SECTION * robot.n_sections)
        R, p = ca.SX.eye(3), ca.SX.zeros(3, 1)
        for i in range(robot.n_sections):
            l = q[ACTUATORS_PER_SECTION * i: ACTUATORS_PER_SECTION * (i + 1)]
            g = geometry[GEOMETRY_PER_SECTION * i: GEOMETRY_PER_SECTION * (i + 1)]
            if form == ALLEN_PRINTED:
                T0 = allen_printed_section(l[0], l[1], l[2], g[1])
            else:
                T0 = jones_rewritten_section(l[0], l[1], l[2], g[1], g[3], arc_length)
            Rz = rot_z(g[2])[:3, :3]  # actuator offset ψ0: conjugate
            R_i, p_i = Rz @ T0[:3, :3] @ Rz.T, Rz @ T0[:3, 3]
            p = p + R @ p_i
            R = R @ R_i
        dp = ca.jacobian(p, q)
        dR = ca.jacobian(ca.vec(R), q)
        omega = []
        for j in range(n):
            W = ca.reshape(dR[:, j], 3, 3) @ R.T  # skew-symmetric for a rotation
            omega.append(0.5 * ca.vertcat(W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]))
        J = ca.vertcat(dp, ca.horzcat(*omega))
        T = ca.vertcat(ca.horzcat(R, p), ca.horzcat(ca.SX.zeros(1, 3), ca.SX.ones(1, 1)))
        f = ca.Function("form_" + "_".join(re.findall(r"[a-z]+", form)), [q, geometry], [ca.vec(T.T), ca.vec(J.T)])
        self.symbolic = SimpleNamespace(fk_jacobian=f)

    def _evaluate(self, q):
        T, J = self.symbolic.fk_jacobian(np.asarray(q, dtype=float), self.geometry)
        n = self.robot.n_actuators
        return np.array(T, dtype=float).reshape(4, 4), np.array(J, dtype=float).reshape(6, n)

    def _check(self, value: np.ndarray, what: str) -> np.ndarray:
        if not np.isfinite(value).all():
            raise SingularConfigurationError(self.name, -1, f"{what} not finite")
        return value

    # A study form evaluates wherever it is asked (the stability sweep goes outside the limits):
    # the flag is accepted for the Model interface and changes nothing.
    def fk(self, q, allow_outside_limits: bool = True) -> np.ndarray:
        return self._check(self._evaluate(q)[0], "tip pose")

    def jacobian(self, q, allow_outside_limits: bool = True) -> np.ndarray:
        return self._check(self._evaluate(q)[1], "Jacobian")


__all__ = ["ALLEN_PRINTED", "JONES_REWRITTEN", "FormModel", "allen_printed_section", "jones_rewritten_section"]
