"""The data of one stage's QP (`QP`) and the default controller's tuning (`Tuning`).

The QP itself is stated once, by the assembler (ccik.control.assemble): each stage's H, g, box,
sums and rows are outputs of one CasADi Function. `QP` carries one stage's data to the Python
backends (ccik.control.qp.scaled_problem, QpsolversBackend) and to `ResolvedRateController.qp`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Tuning:
    """The default controller's gains and weights (its tip and posture tasks): gain K_p,
    orientation_gain K_o [1/s]; position_weight w_p [1/m²], orientation_weight w_o [1/rad²];
    damping λ (every stage's Tikhonov term) and rest_weight μ [1/m²]; q_rest [m]; posture_gain K_r."""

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
    error: np.ndarray  # the stage's task errors e at q
    Jt: np.ndarray | None = None  # the stage's task rows (their Jacobian)
    tikhonov: float = 1.0  # the cost's multiple of I (λ, or μ + λ); 0: the scaled QP is regularised

    @property
    def lo(self) -> np.ndarray:
        return self.box[0]

    @property
    def hi(self) -> np.ndarray:
        return self.box[1]
