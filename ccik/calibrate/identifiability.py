"""Which parameters the data can separate: rank and condition of the parameter Jacobian.

Columns are normalised to unit length (so units do not matter), then taken one by one in the
layout's priority order; a column that lies within `tolerance` (relative) of the span of the
columns kept before it cannot be separated from them, and is fixed. The report names it and the
parameters it is confounded with.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .parameters import ParameterLayout

DEFAULT_TOLERANCE = 1e-6


@dataclass
class Identifiability:
    """rank and condition number (of the unit-column Jacobian of the parameters that were fitted),
    the unidentifiable parameters (fixed at nominal) with what each is confounded with."""

    rank: int
    n_selected: int
    condition_number: float
    condition_number_selected: float  # all selected parameters, before fixing (inf if rank-deficient)
    unidentifiable: list[str] = field(default_factory=list)
    confounded_with: dict[str, list[str]] = field(default_factory=dict)
    poorly_determined: dict[str, float] = field(default_factory=dict)  # name → standard error / scale
    notes: list[str] = field(default_factory=list)  # what the model's structure leaves unidentifiable

    @property
    def message(self) -> str:
        return self._message() + "".join(f" {n}" for n in self.notes)

    def _message(self) -> str:
        if not self.unidentifiable:
            return (f"all {self.n_selected} selected parameters are identifiable "
                    f"(rank {self.rank}, condition number {self.condition_number:.3g})")
        parts = []
        for name in self.unidentifiable:
            others = self.confounded_with.get(name, [])
            if name in self.poorly_determined:
                parts.append(f"{name} (standard error {self.poorly_determined[name]:.3g} times its scale"
                             + (f"; correlated with {', '.join(others)}" if others else "") + ")")
                continue
            parts.append(f"{name} (" + (f"cannot be separated from {', '.join(others)}" if others
                                        else "has no effect on these data") + ")")
        return (f"{len(self.unidentifiable)} of {self.n_selected} selected parameters cannot be identified from "
                f"these data and are fixed at their nominal values: " + "; ".join(parts)
                + f". Rank {self.rank}, condition number of the rest {self.condition_number:.3g}.")


def analyse(J: np.ndarray, selected, layout: ParameterLayout,
            tolerance: float = DEFAULT_TOLERANCE) -> tuple[np.ndarray, Identifiability]:
    """(indices kept, report) for the Jacobian J (m, P) of every layout parameter (with the
    prior's rows, if any, which make their parameters determined)."""
    selected = list(selected)
    # Columns as the effect of a typical change of each parameter [m], before any factorisation:
    # SI columns differ by up to 1e18 (m/Pa² against Pa), which would drown the small ones.
    J = _reduced(J * layout.scales)
    # "No effect" is relative to the largest effect of any parameter of the robot, selected or not.
    big = max(np.linalg.norm(J, axis=0).max(initial=0.0), 1e-300)
    order = layout.priority(selected)
    kept, basis, dropped, confounded = [], np.zeros((J.shape[0], 0)), [], {}
    for i in order:
        n = np.linalg.norm(J[:, i])
        if n <= 1e-14 * big:
            dropped.append(i)
            confounded[layout.names[i]] = []
            continue
        col = J[:, i] / n
        residual = col - basis @ (basis.T @ col)
        residual -= basis @ (basis.T @ residual)  # re-orthogonalise: tolerances near 1e-8 need it
        rnorm = np.linalg.norm(residual)
        if rnorm > tolerance:
            kept.append(i)
            basis = np.column_stack([basis, residual / max(rnorm, 1e-300)])
        else:
            dropped.append(i)
            A = J[:, kept] / np.linalg.norm(J[:, kept], axis=0)
            coef = np.linalg.lstsq(A, col, rcond=None)[0]
            weight = np.abs(coef)
            confounded[layout.names[i]] = [layout.names[kept[k]] for k in np.argsort(-weight)
                                           if weight[k] > 0.05 * weight.max()][:6]
    kept = sorted(kept)
    report = Identifiability(
        rank=len(kept), n_selected=len(selected),
        condition_number=_condition(J[:, kept]), condition_number_selected=_condition(J[:, selected]),
        unidentifiable=[layout.names[i] for i in sorted(dropped)],
        confounded_with=confounded,
        notes=_rod_notes(layout, selected, [layout.names[i] for i in sorted(dropped)]),
    )
    return np.array(kept, dtype=int), report


def _rod_notes(layout: ParameterLayout, selected, fixed: list[str]) -> list[str]:
    """The rod model's structural non-identifiability, by name: under self-weight alone (no tip
    force fitted) its shape depends on the weights w and the stiffnesses EI only through their
    ratios, and its weight per section is w·L0 while the lengths fix only L0 − gain·p_ref."""
    if layout.model != "cosserat":
        return []
    groups = {layout.parameters[i].group for i in selected}
    if "tip_force" in groups or not {"bending_stiffness", "linear_weight"} <= groups:
        return []
    weights = [n for n in fixed if n.startswith("linear_weight[")]
    refs = [n for n in fixed if n.startswith(("reference_pressure[", "muscle_reference_pressure["))]
    note = ("Under self-weight alone only the ratios of weight to bending stiffness (w/EI per section, "
            "w·L0 the section's weight) are identifiable: scaling every linear_weight and bending_stiffness "
            "together changes nothing, so the fitted values are meaningful only as ratios"
            + (f"; {', '.join(weights)} fixed at the nominal value as that scale" if weights else "") + ".")
    if refs:
        note += (f" {', '.join(refs)} fixed: with rest_length they set the lengths only through L0 − gain·p_ref, "
                 "and the weight through w·L0, which linear_weight carries.")
    return [note]


def _condition(A: np.ndarray) -> float:
    if A.shape[1] == 0:
        return 1.0
    norms = np.linalg.norm(A, axis=0)
    if np.any(norms == 0):
        return float("inf")
    s = np.linalg.svd(A / norms, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


def _reduced(J: np.ndarray) -> np.ndarray:
    """A (P, P) matrix B with BᵀB = JᵀJ (S·Vᵀ of the SVD, backward stable): everything here
    depends on J only through JᵀJ, and the small matrix is much cheaper to work on."""
    if J.shape[0] <= J.shape[1] or not np.isfinite(J).all():
        return J
    _, S, Vt = np.linalg.svd(J, full_matrices=False)
    return S[:, None] * Vt
