"""The gravity hypothesis for Table III's zero-pressure error: could the arm's own weight explain it?

Every constant-curvature model is 3.3–3.6 cm off the real OctArm in the unactuated CFG 1, whatever
the model, which points to something no kinematic model has. This study takes the rod model
("cosserat") as the arm, with the constant-curvature arc (Allen's, exact) as the model, and asks:

1. which bending stiffness EI, for a stated weight per length, makes the unactuated arm's tip sag
   by 3.3 cm and by 3.6 cm (the spread of the four models' CFG 1 errors);
2. whether that EI is physically plausible for McKibben-muscle sections (stated assumptions);
3. what the same rod then predicts for CFG 2–11: the tip distance between the rod and the arc,
   the error an otherwise perfect constant-curvature model would show, beside the paper's.

Assumptions, stated in the report: gravity perpendicular to the unactuated arm (a straight arm
hanging along gravity does not sag at all, so the hypothesis needs a horizontal mounting or a
large tilt); the weight per length of each section fixed (WEIGHTS_N_PER_M) and the stiffness in
fixed ratios between sections (STIFFNESS_RATIO), one scale fitted; the stiffness independent of
pressure (pressurised McKibben muscles stiffen, so CFG 2–11 sag would be smaller than predicted).
Under self-weight alone only w/EI enters the rod equations (scaling both leaves the shape
unchanged), so what is determined is w/EI; EI follows from an assumed weight.

It is a hypothesis with numbers, not a measurement: the seed publishes no per-configuration tips.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..model import make_model
from ..robot import Robot

TARGETS_CM = (3.3, 3.6)  # the four models' CFG 1 errors in Table III span 3.3–3.6 cm
# Assumed weight per rest length [N/m], base to tip: about 1.4, 0.9 and 0.5 kg/m (nine McKibben
# muscles with braid, end plates, fittings and air lines; the rod-truth setup). The
# study's conclusion is about w/EI; these only turn it into an EI.
WEIGHTS_N_PER_M = (14.0, 9.0, 5.0)
STIFFNESS_RATIO = (4.0, 2.0, 1.0)  # EI base : mid : tip (muscle diameters shrink towards the tip)
LATERAL_DIRECTIONS = {"+x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0), "+y": (0.0, 1.0, 0.0), "-y": (0.0, -1.0, 0.0)}
# Plausibility: a section of three McKibben muscles (rubber bladder in a braided sleeve) at radius
# d from the backbone. Rubber Young's modulus 1–10 MPa (natural rubber / latex, literature range);
# bladder outer radius 1.0–1.5 cm, wall 1.5–3 mm. Bending: each tube's own E·I (no coupling) for
# the lower bound, plus the muscles' axial stiffness about the section axis, E·A·d²/2 per muscle
# pair sum (fully coupled by the rings) for the upper bound. Unpressurised; pressure raises it.
RUBBER_MODULUS_PA = (1e6, 10e6)
TUBE_RADIUS_M = (0.010, 0.015)
TUBE_WALL_M = (0.0015, 0.003)


@dataclass
class GravityCase:
    """The rod that sags by target_cm in CFG 1, for lateral gravity along `direction`."""

    target_cm: float
    direction: str
    stiffness: tuple  # EI per section [N·m²]
    weight_over_stiffness: tuple  # w/EI per section [1/m³]
    errors_cm: dict  # configuration name → |p_rod − p_arc| [cm]
    group_means_cm: dict  # Table III column → mean [cm]


@dataclass
class GravityStudy:
    cases: list
    weights: tuple
    stiffness_range: tuple  # (low, high) plausible EI per section [N·m²], unpressurised estimate
    paper_cm: dict  # Table III column → the paper's Allen error [cm]
    columns: list
    axial_sag_cm: float  # CFG 1 sag with gravity along the arm (hanging): none
    notes: list = field(default_factory=list)


def plausible_stiffness(robot: Robot) -> list[tuple[float, float]]:
    """(low, high) EI [N·m²] per section from the stated McKibben assumptions (module doc)."""
    out = []
    for s in robot.sections:
        lo_E, hi_E = RUBBER_MODULUS_PA
        r_lo, r_hi = TUBE_RADIUS_M
        t_lo, t_hi = TUBE_WALL_M
        I_lo = math.pi * r_lo ** 3 * t_lo  # thin-walled tube
        I_hi = math.pi * r_hi ** 3 * t_hi
        A_hi = 2 * math.pi * r_hi * t_hi
        low = 3 * lo_E * I_lo
        high = 3 * hi_E * (I_hi + A_hi * s.radius ** 2 / 2)
        out.append((low, high))
    return out


def _sag(robot, lengths, scale, direction, weights) -> np.ndarray:
    """Tips (m, 3) of the rod with EI = scale·STIFFNESS_RATIO under lateral gravity."""
    rod = make_model(robot, "cosserat", bending_stiffness=[scale * r for r in STIFFNESS_RATIO],
                     linear_weight=list(weights), gravity_direction=direction)
    return np.array([rod.fk(q)[:3, 3] for q in lengths])


def gravity_study(robot: Robot, configs, lengths: np.ndarray, arc_tips: np.ndarray, paper_cm: dict,
                  columns: list, directions=("+x", "+y"), weights=WEIGHTS_N_PER_M) -> GravityStudy:
    """The study on `configs` (CFG 1 first and straight); arc_tips (m, 3) the exact arc's tips [m]."""
    if robot.n_sections != len(STIFFNESS_RATIO):
        raise ValueError(f"the gravity study assumes {len(STIFFNESS_RATIO)} sections, robot '{robot.name}' has "
                         f"{robot.n_sections}")
    names = [c.name for c in configs.configurations]
    control_groups = {g.name for g in configs.groups if g.control}
    control = [i for i, c in enumerate(configs.configurations) if c.group in control_groups]
    if not control:
        raise ValueError("the gravity study needs a control (unactuated) configuration")
    k0 = control[0]
    cases = []
    for target in TARGETS_CM:
        for d in directions:
            direction = LATERAL_DIRECTIONS[d]

            def sag_cm(scale):
                tip = _sag(robot, lengths[k0:k0 + 1], scale, direction, weights)[0]
                return float(np.linalg.norm(tip - arc_tips[k0])) * 100

            lo, hi = 0.5, 500.0  # EI scale [N·m²]: sag decreases with stiffness
            for _ in range(40):  # bisection on log scale to 1e-10 relative
                mid = math.sqrt(lo * hi)
                lo, hi = (mid, hi) if sag_cm(mid) > target else (lo, mid)
            scale = math.sqrt(lo * hi)
            tips = _sag(robot, lengths, scale, direction, weights)
            err = np.linalg.norm(tips - arc_tips, axis=1) * 100
            errors = dict(zip(names, (float(e) for e in err)))
            means = {}
            for g in configs.groups:
                means[g.title] = float(np.mean(err[configs.members(g.name)]))
            means["Total"] = float(np.mean(err))
            actuated = [i for i in range(len(names)) if configs.configurations[i].group not in control_groups]
            if actuated:
                means["Actuated"] = float(np.mean(err[actuated]))
            stiffness = tuple(scale * r for r in STIFFNESS_RATIO)
            cases.append(GravityCase(target, d, stiffness, tuple(w / e for w, e in zip(weights, stiffness)),
                                     errors, means))
    hanging = _sag(robot, lengths[k0:k0 + 1], 1.0, (0.0, 0.0, 1.0), weights)[0]
    return GravityStudy(cases, tuple(weights), tuple(plausible_stiffness(robot)), paper_cm, columns,
                        float(np.linalg.norm(hanging - arc_tips[k0])) * 100)


def _cm(x) -> str:
    return f"{x:8.2f} " if x is not None else f"{'-':>8s} "


def to_dict(study: GravityStudy) -> dict:
    from dataclasses import asdict

    return asdict(study)


def gravity_lines(study: GravityStudy | None) -> list[str]:
    """The report section (plain text)."""
    if study is None:
        return []
    out = ["Gravity hypothesis for the CFG 1 error (a hypothesis, with the numbers of this run)",
           f"  model: the rod model ('cosserat') as the arm, the exact arc as the model; weight "
           f"{'/'.join(f'{w:g}' for w in study.weights)} N/m (base/mid/tip, assumed), EI in the ratio "
           f"{'/'.join(f'{r:g}' for r in STIFFNESS_RATIO)}, gravity across the unactuated arm, EI independent of pressure",
           f"  gravity along the arm (hanging or upright) sags CFG 1 by {study.axial_sag_cm:.2g} cm: the hypothesis "
           "needs a gravity component across the arm (horizontal mounting or a large tilt)"]
    header = f"  {'CFG 1 sag':>9s} {'gravity':>7s} {'EI base/mid/tip [N·m²]':>24s} {'w/EI [1/m³]':>20s} " + \
             " ".join(f"{c:>9s}" for c in study.columns)
    out.append(header)
    for c in study.cases:
        out.append(f"  {c.target_cm:7.1f}cm {c.direction:>7s} {'/'.join(f'{e:.2f}' for e in c.stiffness):>24s} "
                   f"{'/'.join(f'{v:.2f}' for v in c.weight_over_stiffness):>20s} "
                   + " ".join(_cm(c.group_means_cm.get(col)) for col in study.columns))
    out.append(f"  {'paper (Allen), measured':>43s} {'':>20s} "
               + " ".join(_cm(study.paper_cm.get(col)) for col in study.columns))
    lo = [a for a, _ in study.stiffness_range]
    hi = [b for _, b in study.stiffness_range]
    need = [c.stiffness for c in study.cases]
    need_lo = [min(n[i] for n in need) for i in range(len(lo))]
    need_hi = [max(n[i] for n in need) for i in range(len(lo))]
    inside = all(l <= a and b <= h for l, h, a, b in zip(lo, hi, need_lo, need_hi))
    # only w/EI is determined: the weight factor that brings every needed EI under the upper bound
    factor = min(h / b for h, b in zip(hi, need_hi))
    out.append("  plausibility: unpressurised McKibben sections (3 rubber tubes, E 1–10 MPa, radius 1.0–1.5 cm, wall "
               "1.5–3 mm; own bending to fully coupled about the section axis) give EI "
               + ", ".join(f"{a:.2g}–{b:.2g}" for a, b in zip(lo, hi)) + " N·m² (base/mid/tip); needed "
               + ", ".join(f"{a:.2f}–{b:.2f}" for a, b in zip(need_lo, need_hi)) + " N·m² with the assumed weights: "
               + ("inside the range" if inside else
                  f"above the estimate; inside it if the weights are at most {factor:.2f}× the assumed "
                  f"({'/'.join(f'{w * factor:.1f}' for w in study.weights)} N/m), since only w/EI is determined"))
    if study.cases:
        c = study.cases[0]
        cols = [col for col in study.columns if col not in ("CFG 1", "Total")
                and col in c.group_means_cm and col in study.paper_cm]
        comparison = "; ".join(f"{col}: {c.group_means_cm[col]:.1f} cm predicted vs {study.paper_cm[col]:.1f} cm measured"
                               for col in cols)
        out.append(f"  prediction for the actuated configurations (CFG 1 sag {c.target_cm:g} cm, gravity {c.direction}): "
                   f"{comparison}. Per configuration [cm]: "
                   + ", ".join(f"{k} {v:.1f}" for k, v in c.errors_cm.items()))
        lo_case = min(study.cases, key=lambda x: x.target_cm)
        hi_case = max(study.cases, key=lambda x: x.target_cm)
        for col in cols:
            a, b, m = lo_case.group_means_cm[col], hi_case.group_means_cm[col], study.paper_cm[col]
            if min(a, b) <= m <= max(a, b) or abs(m - 0.5 * (a + b)) <= 0.15 * m:
                verdict = "consistent with the sag alone (within 15 %)"
            elif m > max(a, b):
                verdict = (f"the sag explains {100 * max(a, b) / m:.0f} % at most; the rest needs another cause "
                           "(kinematics, the muscles' maps, or the frame)")
            else:
                verdict = "the sag predicts more than measured (pressurised muscles are stiffer, which lowers it)"
            out.append(f"  {col}: predicted {min(a, b):.2f}–{max(a, b):.2f} cm, measured {m:.1f} cm: {verdict}")
    return out
