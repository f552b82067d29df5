"""Can the fitted model class explain the data? Evidence that does not need a guessed noise level.

Three tests, each on the fitted residuals r (predicted − measured tips [m]):

- **Lack of fit against pure error.** Repeated identical commands measure the noise without any
  model: the pooled within-group variance σ²_pe = Σ_g Σ_i ‖y_i − ȳ_g‖² / (3(N − G)) per
  coordinate (G distinct commands). The residual sum of squares splits into that pure error and
  the lack of fit Σ_g n_g ‖r̄_g‖² on 3G − p degrees of freedom; their ratio is F-distributed for
  an adequate model (the classical regression lack-of-fit test). The tail is Paulson's normal
  approximation of F, so SciPy is not needed.
- **Neighbouring residuals.** Noise is independent from sample to sample, model error is smooth:
  neighbouring configurations then err alike. The statistic is the mean inner product of each
  distinct command's residual with those of its k = 5 nearest neighbours (neighbours by the
  fitted model's tip position, a function of the command: in the 9-D command space samples are
  too sparse to have near neighbours), over the mean squared residual (a Moran's I over the
  k-nearest-neighbour graph). Its null distribution is that of the same graph with the residuals
  permuted among the commands; the verdict uses the standardised value z = (I − mean) / sd from
  that distribution's exact mean and variance (permutation_moments). The fit itself makes
  neighbouring residuals slightly anti-correlated (r = (I − H)ε), so the null is conservative.
- **Cross-validated against in-sample RMS.** For a linear least-squares fit of p parameters to m
  coordinates, E[in-sample SS] = σ²(m − p) and a held-out coordinate errs by σ²(1 + p/m_train):
  the expected ratio is √((1 + p/m_train)/(1 − p/m)). Far above it (RATIO_FACTOR times) means
  model error or overfitting.

**Floors.** Measurements are recorded to a finite resolution, so the data cannot measure a noise
or a model error below it (noise_floor): the larger of a rounding floor (ROUNDING_ULPS units in
the last place of the largest coordinate: exact duplicate rows average back only to that), the
resolution the data show (the coordinates lie on a grid of step q, a tracker's or a file's
rounding: q/√12, the standard deviation of rounding to it) and a resolution the caller gives.
Repeats whose scatter is at or below the floor do not measure the noise (no lack-of-fit test);
above it, the rounding variance floor² is added to the pure error, since repeats of one true
position round alike and miss it. The cross-validated/in-sample ratio and the neighbour test
are not judged when the residuals are below MODEL_ERROR_FLOOR or MODEL_ERROR_FLOOR_NOISE times
the floor: a ratio of two rounding-level numbers is not evidence.

The thresholds below are the documented choices; each test reports its statistic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# Lack of fit: an adequate model exceeds this F tail probability only by chance (one in 10⁴).
LACK_OF_FIT_P = 1e-4
# Pure-error degrees of freedom below this: too few repeats to estimate the noise.
MIN_PURE_ERROR_DOF = 6
# Neighbour correlation: standardised against the permutation null; 4 is a one-sided normal tail
# of 3e-5 (the permutation null is near normal for tens of commands or more).
NEIGHBOURS = 5
NEIGHBOUR_Z = 4.0
MIN_DISTINCT_FOR_NEIGHBOURS = 12
# Cross-validated RMS more than this factor above the ratio the parameter count predicts.
RATIO_FACTOR = 2.0
# The rounding floor of averaging: this many units in the last place of the largest coordinate.
ROUNDING_ULPS = 16
# Residuals (RMS per sample [m]) below the larger of these are not judged by the neighbour and
# cross-validation tests: below a micrometre, or a few times the measurement floor.
MODEL_ERROR_FLOOR = 1e-6
MODEL_ERROR_FLOOR_NOISE = 3.0


@dataclass
class Adequacy:
    """The evidence on whether the model class explains the data (SI units).

    n_distinct: distinct commands; repeat_noise [m] per coordinate from repeated commands, with
    the floor's variance added (NaN without repeats, or with repeats at the floor) on repeat_dof
    degrees of freedom; lack_of_fit_F and its tail probability;
    neighbour_correlation (Moran's I of the residuals over the 5-nearest-neighbour graph) and its
    z against the permutation null; noise_floor [m] (see the module docstring) and
    repeats_at_floor (the repeats scatter at or below it: they measure no noise); cv_ratio (cross-validated over in-sample RMS) and the ratio
    the parameter count predicts; evidence: one sentence per test that fired.
    """

    n_distinct: int
    noise_floor: float = 0.0
    repeats_at_floor: bool = False
    repeat_noise: float = float("nan")
    repeat_dof: int = 0
    lack_of_fit_F: float = float("nan")
    lack_of_fit_p: float = float("nan")
    lack_of_fit_dof: tuple[int, int] = (0, 0)
    neighbour_correlation: float = float("nan")
    neighbour_z: float = float("nan")
    cv_ratio: float = float("nan")
    cv_ratio_expected: float = float("nan")
    evidence: list[str] = field(default_factory=list)

    @property
    def inadequate(self) -> bool:
        return bool(self.evidence)

    def to_dict(self) -> dict:
        # the floor is what repeated commands are compared with: without repeats it measures nothing
        return {"n_distinct": self.n_distinct, "noise_floor_m": self.noise_floor if self.repeat_dof else None,
                "repeats_at_floor": self.repeats_at_floor, "repeat_noise_m": self.repeat_noise, "repeat_dof": self.repeat_dof,
                "lack_of_fit_F": self.lack_of_fit_F, "lack_of_fit_p": self.lack_of_fit_p,
                "lack_of_fit_dof": list(self.lack_of_fit_dof), "neighbour_correlation": self.neighbour_correlation,
                "neighbour_z": self.neighbour_z, "cv_ratio": self.cv_ratio,
                "cv_ratio_expected": self.cv_ratio_expected, "evidence": list(self.evidence),
                "inadequate": self.inadequate}

    def lines(self) -> list[str]:
        """One line per statistic, for the summary and the report."""
        mm = 1e3
        out = [f"{self.n_distinct} distinct commands"]
        if self.repeat_dof:
            out.append(f"noise from repeated commands: {self.repeat_noise * mm:.3g} mm per coordinate "
                       f"({self.repeat_dof} degrees of freedom)")
            if math.isfinite(self.lack_of_fit_F):
                out.append(f"lack of fit against it: F = {self.lack_of_fit_F:.3g} on {self.lack_of_fit_dof[0]}, "
                           f"{self.lack_of_fit_dof[1]} degrees of freedom (tail probability "
                           f"{self.lack_of_fit_p:.2g}; threshold {LACK_OF_FIT_P:g})")
        elif self.repeats_at_floor:
            out.append(f"repeated commands scatter at or below the measurement floor ({self.noise_floor * mm:.3g} mm): "
                       "they do not measure the noise (no lack-of-fit test)")
        else:
            out.append("no repeated commands: the noise is not measured by the data")
        if math.isfinite(self.neighbour_z):
            out.append(f"neighbouring residuals: correlation {self.neighbour_correlation:+.3f}, z = "
                       f"{self.neighbour_z:.2f} against the residuals permuted among the commands (threshold {NEIGHBOUR_Z:g})")
        if math.isfinite(self.cv_ratio):
            out.append(f"cross-validated / in-sample RMS {self.cv_ratio:.3g} (the parameter count predicts "
                       f"{self.cv_ratio_expected:.3g}; threshold {RATIO_FACTOR:g}× that)")
        return out


# Commands closer than this fraction of each input column's largest magnitude in every column
# are one command (a pressure sensor's resolution is about 1e-3 of full scale): jitter below it
# is not new information about the model, only a repeat.
COMMAND_RELATIVE_TOLERANCE = 1e-4


def command_groups(inputs: np.ndarray, relative_tolerance: float = COMMAND_RELATIVE_TOLERANCE
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(labels (N,), first (G,)): the distinct command each sample repeats, and the first sample
    of each distinct command, in order of first appearance. Two commands are the same when
    every column differs by at most relative_tolerance times that column's largest magnitude;
    chains of such neighbours are one command."""
    U = np.ascontiguousarray(np.asarray(inputs, dtype=float))
    U = U.reshape(U.shape[0], -1)
    if U.shape[0] == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    tol = relative_tolerance * np.max(np.abs(U), axis=0)
    tol = np.where(tol > 0, tol, 1.0)  # an all-zero column separates nothing
    V = U / tol  # same command: Chebyshev distance ≤ 1 in these units
    parent = np.arange(U.shape[0])

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    order = np.argsort(V[:, 0], kind="stable")
    Vs = V[order]
    for a in range(len(order)):
        b = a + 1
        while b < len(order) and Vs[b, 0] - Vs[a, 0] <= 1.0:
            if np.max(np.abs(Vs[b] - Vs[a])) <= 1.0:
                ra, rb = root(order[a]), root(order[b])
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
            b += 1
    roots = np.array([root(i) for i in range(U.shape[0])])
    _, first, labels = np.unique(roots, return_index=True, return_inverse=True)
    labels = np.asarray(labels).ravel()
    order = np.argsort(first)  # relabel by first appearance: stable, readable
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return rank[labels], np.sort(first)


def noise_from_repeats(tips: np.ndarray, labels: np.ndarray) -> tuple[float, int]:
    """(σ [m] per coordinate, degrees of freedom) of the pooled within-group scatter of the
    measured tips of repeated identical commands; (NaN, 0) without repeats."""
    Y = np.asarray(tips, dtype=float)
    G = int(labels.max()) + 1 if labels.size else 0
    dof = Y.shape[1] * (Y.shape[0] - G)
    if dof <= 0:
        return float("nan"), 0
    means = np.zeros((G, Y.shape[1]))
    np.add.at(means, labels, Y)
    means /= np.bincount(labels, minlength=G)[:, None]
    ss = float(np.sum((Y - means[labels]) ** 2))
    return math.sqrt(ss / dof), int(dof)


def resolution_of(values: np.ndarray) -> float:
    """The step q [same unit] of the grid the values lie on (the smallest non-zero spacing of
    the distinct values of each column, when every spacing is a whole multiple of it), the
    largest over the columns; 0 when the values are not on a grid (continuous data)."""
    Y = np.asarray(values, dtype=float)
    Y = Y.reshape(Y.shape[0], -1) if Y.ndim > 1 else Y[:, None]
    tiny = ROUNDING_ULPS * np.finfo(float).eps * max(float(np.max(np.abs(Y))) if Y.size else 0.0, 1e-300)
    best = 0.0
    for column in Y.T:
        v = np.unique(column[np.isfinite(column)])
        d = np.diff(v)
        d = d[d > tiny]  # spacings at rounding level are the same value
        if d.size < 2:
            continue
        q = float(d.min())
        k = d / q
        if np.all(np.abs(k - np.round(k)) <= 1e-3 + 1e-9 * k):
            best = max(best, q)
    return best


def noise_floor(tips: np.ndarray, resolution: float | None = None) -> float:
    """The smallest noise [m] per coordinate that the measured tips (N, 3) can show: the larger
    of ROUNDING_ULPS ulps of the largest coordinate, the data's own grid step / √12 and a given
    resolution (the tracker's step [m]) / √12."""
    Y = np.asarray(tips, dtype=float)
    rounding = ROUNDING_ULPS * np.finfo(float).eps * (float(np.max(np.abs(Y))) if Y.size else 0.0)
    q = max(resolution_of(Y), float(resolution or 0.0))
    return max(rounding, q / math.sqrt(12.0))


def f_tail(F: float, d1: int, d2: int) -> float:
    """P(X ≥ F) for X ~ F(d1, d2), by Paulson's cube-root normal approximation (accurate to a
    few per cent of the tail for d1, d2 ≥ 3, which is all the verdict needs)."""
    if not (F > 0) or d1 <= 0 or d2 <= 0:
        return 1.0
    a, b = 2.0 / (9.0 * d1), 2.0 / (9.0 * d2)
    c = F ** (1.0 / 3.0)
    z = ((1.0 - b) * c - (1.0 - a)) / math.sqrt(b * c * c + a)
    return 0.5 * math.erfc(z / math.sqrt(2.0))


def lack_of_fit(residuals: np.ndarray, labels: np.ndarray, n_params: int, pure_ss: float, pure_dof: int):
    """(F, tail probability, (df_lof, df_pe)) of the lack-of-fit test, or NaNs if undefined."""
    r = np.asarray(residuals, dtype=float)
    G = int(labels.max()) + 1
    means = np.zeros((G, r.shape[1]))
    np.add.at(means, labels, r)
    counts = np.bincount(labels, minlength=G)
    means /= counts[:, None]
    ss_lof = float(np.sum(counts[:, None] * means**2))
    df_lof = r.shape[1] * G - n_params
    if df_lof <= 0 or pure_dof <= 0 or pure_ss <= 0:
        return float("nan"), float("nan"), (max(df_lof, 0), pure_dof)
    F = (ss_lof / df_lof) / (pure_ss / pure_dof)
    return F, f_tail(F, df_lof, pure_dof), (df_lof, pure_dof)


def neighbour_correlation(residuals: np.ndarray, positions: np.ndarray, k: int = NEIGHBOURS) -> tuple[float, float]:
    """(I, z): Moran's I of residuals (G, c) over the k-nearest-neighbour graph of positions
    (G, d), and its standardised value z = (I − E)/sd under the permutation null (the residuals
    shuffled among the commands), from that distribution's exact mean and variance."""
    r = np.asarray(residuals, dtype=float)
    X = np.asarray(positions, dtype=float)
    G = r.shape[0]
    k = min(k, G - 1)
    if k < 1 or G < 4:
        return float("nan"), float("nan")
    a, b = np.repeat(np.arange(G), k), nearest_neighbours(X / np.maximum(X.std(axis=0), 1e-300), k).ravel()
    r = r - r.mean(axis=0)
    norms2 = np.sum(r * r, axis=1)
    den = float(norms2.sum()) / G
    if den <= 0:
        return float("nan"), float("nan")
    Z = float(np.sum(r[a] * r[b]))
    mean, var = permutation_moments(r, a, b)
    E = a.size * den
    return Z / E, (Z - mean) / math.sqrt(var) if var > 0 else float("nan")


def nearest_neighbours(X: np.ndarray, k: int, chunk: int = 1024) -> np.ndarray:
    """(G, k) indices of each row's k nearest other rows of X (G, d), Euclidean; in blocks of
    rows, so memory stays O(chunk · G)."""
    G = X.shape[0]
    sq = np.sum(X * X, axis=1)
    out = np.empty((G, k), dtype=int)
    for start in range(0, G, chunk):
        rows = slice(start, min(start + chunk, G))
        D = sq[rows, None] + sq[None, :] - 2.0 * (X[rows] @ X.T)  # squared distances
        D[np.arange(D.shape[0]), np.arange(start, start + D.shape[0])] = np.inf
        out[rows] = np.argpartition(D, k - 1, axis=1)[:, :k]
    return out


def permutation_moments(r: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(mean, variance) of Z = Σ_e ⟨r_π(a_e), r_π(b_e)⟩ over the uniform random permutations π
    of the G rows of r (centred, (G, c)), for directed edges a_e ≠ b_e without duplicates.

    Z = Σ_{i≠j} s_ij y_ij with s = (w + wᵀ)/2 (w: the edge indicator) and y_ij = ⟨r_i, r_j⟩, both
    symmetric with zero diagonal. Splitting the pairs of index pairs in E[Z²] by how many
    indices they share (Mantel 1967; Hubert's quadratic assignment): with S0 = Σ s, A1 = Σ s²,
    A2 = Σ_i (Σ_j s_ij)², and Y0, B1, B2 the same sums of y,
    E[Z] = S0·Y0/(n)₂ and E[Z²] = 2A1B1/(n)₂ + 4(A2 − A1)(B2 − B1)/(n)₃
    + (S0² − 2A1 − 4(A2 − A1))(Y0² − 2B1 − 4(B2 − B1))/(n)₄, (n)_m the falling factorials.
    """
    G = r.shape[0]
    n2, n3, n4 = G * (G - 1), G * (G - 1) * (G - 2), G * (G - 1) * (G - 2) * (G - 3)
    # the graph's sums
    S0 = float(a.size)
    edges = set(zip(a.tolist(), b.tolist()))
    mutual = sum((j, i) in edges for i, j in edges)
    A1 = mutual + 0.5 * (a.size - mutual)
    row = 0.5 * (np.bincount(a, minlength=G) + np.bincount(b, minlength=G))
    A2 = float(np.sum(row**2))
    # the residuals' sums (zero diagonal of y; the rows of a centred r sum to −‖r_i‖²)
    norms2 = np.sum(r * r, axis=1)
    gram = r.T @ r
    Y0 = float(np.sum(r.sum(axis=0) ** 2) - norms2.sum())
    B1 = float(np.sum(gram * gram) - np.sum(norms2**2))
    rowsum = r @ r.sum(axis=0) - norms2
    B2 = float(np.sum(rowsum**2))
    mean = S0 * Y0 / n2
    second = (2.0 * A1 * B1 / n2 + 4.0 * (A2 - A1) * (B2 - B1) / n3
              + (S0**2 - 2.0 * A1 - 4.0 * (A2 - A1)) * (Y0**2 - 2.0 * B1 - 4.0 * (B2 - B1)) / n4)
    return mean, max(second - mean**2, 0.0)


def expected_cv_ratio(n_coordinates: int, n_params: int, folds: int) -> float:
    """√((1 + p/m_train)/(1 − p/m)): the cross-validated over in-sample RMS of a linear
    least-squares fit of p parameters to m coordinates with k folds (NaN if p ≥ m)."""
    m, p = float(n_coordinates), float(n_params)
    if p >= m or folds < 2:
        return float("nan")
    m_train = m * (folds - 1) / folds
    return math.sqrt((1.0 + p / m_train) / (1.0 - p / m))


def measured_noise(tips, labels, resolution: float | None = None) -> tuple[float, int, float]:
    """(σ [m] per coordinate, degrees of freedom, floor [m]): the noise that repeated commands
    measure, with the rounding variance floor² added, or (NaN, 0, floor) when there are too few
    repeats or they scatter at or below the floor (noise_floor): they then measure no noise."""
    floor = noise_floor(tips, resolution)
    sigma, dof = noise_from_repeats(tips, labels)
    if dof < MIN_PURE_ERROR_DOF or not sigma > floor:
        return float("nan"), 0, floor
    return math.sqrt(sigma**2 + floor**2), dof, floor


def assess(tips, residuals, predicted, labels, n_params: int, cv_rms: float, rms_after: float,
           folds: int, resolution: float | None = None) -> Adequacy:
    """The evidence for measured tips (N, 3), residuals (N, 3) and predictions (N, 3) [m], with
    the distinct-command labels (N,), the number of fitted parameters, the CV result and the
    tracker's resolution [m] if known (the floor is never below the data's own grid)."""
    tips = np.asarray(tips, dtype=float)
    G = int(labels.max()) + 1
    sigma, dof, floor = measured_noise(tips, labels, resolution)
    out = Adequacy(n_distinct=G, noise_floor=floor)
    out.repeats_at_floor = dof == 0 and noise_from_repeats(tips, labels)[1] >= MIN_PURE_ERROR_DOF
    judged = max(MODEL_ERROR_FLOOR, MODEL_ERROR_FLOOR_NOISE * math.sqrt(3.0) * floor)  # per-sample RMS [m]
    mm = 1e3
    if dof:
        out.repeat_noise, out.repeat_dof = sigma, dof
        F, p, dfs = lack_of_fit(residuals, labels, n_params, sigma**2 * dof, dof)
        out.lack_of_fit_F, out.lack_of_fit_p, out.lack_of_fit_dof = F, p, dfs
        if math.isfinite(p) and p < LACK_OF_FIT_P:
            lof = math.sqrt(max(F, 0.0)) * sigma
            out.evidence.append(
                f"the residuals at distinct commands ({lof * mm:.3g} mm per coordinate, lack-of-fit mean square) are "
                f"{math.sqrt(F):.3g} times the noise that repeated commands measure ({sigma * mm:.3g} mm; F = {F:.3g} "
                f"on {dfs[0]}, {dfs[1]} degrees of freedom, tail probability {p:.2g} < {LACK_OF_FIT_P:g})")
    if G >= MIN_DISTINCT_FOR_NEIGHBOURS and rms_after > judged:
        counts = np.bincount(labels, minlength=G)
        rbar = np.zeros((G, 3))
        np.add.at(rbar, labels, np.asarray(residuals, float)[:, :3])
        rbar /= counts[:, None]
        pbar = np.zeros((G, 3))
        np.add.at(pbar, labels, np.asarray(predicted, float))
        pbar /= counts[:, None]
        I, z = neighbour_correlation(rbar, pbar)
        out.neighbour_correlation, out.neighbour_z = I, z
        if math.isfinite(z) and z > NEIGHBOUR_Z:
            out.evidence.append(
                f"neighbouring configurations have correlated residuals (correlation {I:+.2f} with the "
                f"{min(NEIGHBOURS, G - 1)} nearest, z = {z:.1f} against the permuted residuals, threshold "
                f"{NEIGHBOUR_Z:g}): a smooth error of the model, not noise")
    if folds and math.isfinite(cv_rms) and rms_after > 0 and cv_rms > judged:
        expected = expected_cv_ratio(3 * G, n_params, folds)
        out.cv_ratio, out.cv_ratio_expected = cv_rms / rms_after, expected
        if math.isfinite(expected) and out.cv_ratio > RATIO_FACTOR * expected:
            out.evidence.append(
                f"the cross-validated RMS ({cv_rms * mm:.3g} mm) is {out.cv_ratio:.3g} times the in-sample RMS "
                f"({rms_after * mm:.3g} mm), where {n_params} parameters on {G} distinct commands predict "
                f"{expected:.3g}: model error or overfitting")
    return out
