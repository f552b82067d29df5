"""`CalibrationProblem`: the residuals of one calibration's data set and their fit.

Parameters θ are in SI units (ccik.calibrate.parameters); the fit works in scaled coordinates
x = (θ − nominal) / scale. Residuals: tip position errors [m] in the measurement frame, with
measured marker orientations the rotation error [rad] times orientation_weight [m/rad], and a
prior's rows (θ − nominal) · noise / σ [m].
"""

from __future__ import annotations

import math

import numpy as np

from .measurement_model import MeasurementFunctions
from .parameters import ParameterLayout
from .solver import SolverResult, levenberg_marquardt, robust_rho


class FitOutcome:
    """One least-squares fit: θ [SI] at its end and the solver's stopping state and cost."""

    def __init__(self, theta, result):
        self.theta = theta
        self.converged = result.converged
        self.status = result.status
        self.message = result.message
        self.iterations = result.iterations
        self.cost = result.cost


class CalibrationProblem:
    """The residuals of one data set for a choice of free parameters, in scaled coordinates."""

    def __init__(self, functions: MeasurementFunctions, layout: ParameterLayout, inputs, tips, prior, noise,
                 rotations=None, orientation_weight: float = 0.1):
        self.functions, self.layout = functions, layout
        self.inputs, self.tips = inputs, tips
        # Measured marker orientations (N, 3, 3), if poses were given: 3 more residuals per sample,
        # the rotation error [rad] times orientation_weight [m/rad].
        self.rotations, self.orientation_weight = rotations, orientation_weight
        self.group = 3 if rotations is None else 6
        self.nominal = layout.nominal
        self.rotation_guess = np.eye(3)
        self.scales = layout.scales
        self.prior_sigma = {}
        for key, sigma in (prior or {}).items():
            sigma = float(sigma)
            if not (math.isfinite(sigma) and sigma > 0):
                raise ValueError(f"prior[{key!r}] must be a positive standard deviation, got {sigma}")
            for i in layout.select([key]):
                self.prior_sigma[int(i)] = sigma
        self.prior_indices = sorted(self.prior_sigma)
        self.noise = noise
        self.lower, self.upper = layout.lower, layout.upper

    def jacobian(self, theta, rows=None) -> np.ndarray:
        """(group·N + n_prior, P): the data Jacobian [m/SI] (orientation rows included) of the
        samples `rows` (default all) and the prior's rows in the same units, for the
        identifiability analysis."""
        U, Y = (self.inputs, self.tips) if rows is None else (self.inputs[rows], self.tips[rows])
        Rm = None if self.rotations is None else self.rotations if rows is None else self.rotations[rows]
        _, J = self.data_rows(U, Y, Rm, theta)
        return self.with_prior_rows(J)

    def data_rows(self, U, Y, Rm, theta):
        """(r (N, group), J (N, group, P)) of the data at θ [SI]."""
        y, J = self.functions.positions_and_jacobian(U, theta, self.rotation_guess)
        if Rm is None:
            return y - Y, J
        R, dR = self.functions.orientations_and_jacobian(U, theta, self.rotation_guess)
        w = self.orientation_weight
        M = np.einsum("nji,njk->nik", Rm, R)  # R_measuredᵀ R_predicted
        e = 0.5 * np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]], axis=1)
        dM = np.einsum("nji,njkp->nikp", Rm, dR)
        de = 0.5 * np.stack([dM[:, 2, 1] - dM[:, 1, 2], dM[:, 0, 2] - dM[:, 2, 0], dM[:, 1, 0] - dM[:, 0, 1]], axis=1)
        return np.concatenate([y - Y, w * e], axis=1), np.concatenate([J, w * de], axis=1)

    def with_prior_rows(self, J: np.ndarray) -> np.ndarray:
        """(rows + n_prior, P): a data Jacobian [m/SI] and the prior's rows in the same units."""
        J = J.reshape(-1, J.shape[-1])
        if not self.prior_indices:
            return J
        rows = np.zeros((len(self.prior_indices), J.shape[1]))
        for r, i in enumerate(self.prior_indices):
            rows[r, i] = self.noise / self.prior_sigma[i]
        return np.vstack([J, rows])

    def residuals(self, theta, rows=None) -> np.ndarray:
        """(N, 3) tip position errors [m] (predicted − measured, measurement frame) at θ [SI] of the
        samples `rows` (default all)."""
        U = self.inputs if rows is None else self.inputs[rows]
        Y = self.tips if rows is None else self.tips[rows]
        return self.functions.positions(U, theta, self.rotation_guess) - Y

    def scaled_objective(self, kept, theta_base, rows):
        """(fun, theta_of, N) for the free parameters `kept`, the others held at theta_base [SI]:
        fun(x) → (residuals [m] with the prior's rows, their Jacobian in x), theta_of(x) → θ [SI],
        x = (θ[kept] − nominal[kept]) / scale; N the samples `rows` (None: all)."""
        U = self.inputs if rows is None else self.inputs[rows]
        Y = self.tips if rows is None else self.tips[rows]
        Rm = None if self.rotations is None else self.rotations if rows is None else self.rotations[rows]
        s = self.scales[kept]
        prior = [(k, i) for k, i in enumerate(kept) if i in self.prior_sigma]

        def theta_of(x):
            theta = theta_base.copy()
            theta[kept] = self.nominal[kept] + s * x
            return theta

        def fun(x):
            theta = theta_of(x)
            r, J = self.data_rows(U, Y, Rm, theta)
            r = r.ravel()
            Jx = J.reshape(r.size, -1)[:, kept] * s
            if prior:
                w = np.array([self.noise / self.prior_sigma[i] for _, i in prior])
                rp = w * np.array([theta[i] - self.nominal[i] for _, i in prior])
                Jp = np.zeros((len(prior), len(kept)))
                for row, (k, _) in enumerate(prior):
                    Jp[row, k] = w[row] * s[k]
                r, Jx = np.concatenate([r, rp]), np.vstack([Jx, Jp])
            return r, Jx

        return fun, theta_of, U.shape[0]

    def fit(self, kept, theta_start, loss, scale, max_iterations, time_limit, say, rows=None) -> FitOutcome:
        """Bounded Levenberg–Marquardt on the parameters `kept` from theta_start [SI], with the robust
        loss at scale [m], at most max_iterations and time_limit [s]; say: progress lines (all
        samples only)."""
        if len(kept) == 0:  # every selected parameter was fixed: nothing is left to fit
            return FitOutcome(theta_start.copy(), SolverResult(np.zeros(0), float("nan"), 0, 0, False, "unidentifiable",
                                                         "no selected parameter can be identified from these data"))
        fun, theta_of, n = self.scaled_objective(kept, theta_start, rows)
        s = self.scales[kept]
        x0 = (theta_start[kept] - self.nominal[kept]) / s
        lo = (self.lower[kept] - self.nominal[kept]) / s
        hi = (self.upper[kept] - self.nominal[kept]) / s
        report = None if rows is not None else (lambda it, cost: say(f"iteration {it}: cost {cost:.6g}"))
        result = levenberg_marquardt(fun, x0, lo, hi, self.group, n, loss, scale, max_iterations, time_limit,
                                     progress=report)
        return FitOutcome(theta_of(result.x), result)

    def standard_errors(self, theta, kept, loss, scale) -> dict[int, float]:
        """{index: standard error [SI]} from the Jacobian and the residual variance (weighted by
        the robust loss's weights at the solution)."""
        cov = self.covariance(theta, kept, loss, scale)
        if cov is None:
            return {}
        se = np.sqrt(np.maximum(np.diag(cov), 0.0)) * self.scales[kept]
        return {int(i): float(v) for i, v in zip(kept, se)}

    def covariance(self, theta, kept, loss, scale, sigma: float | None = None, rows=None) -> np.ndarray | None:
        """Covariance of the scaled free parameters (θ − nominal)/scale, or None without
        degrees of freedom. sigma [m]: the noise per coordinate, for σ²·(JᵀWJ)⁻¹ before a fit.
        Without it, the robust (sandwich) covariance A⁻¹BA⁻¹ at the solution: A = Σ wᵢJᵢᵀJᵢ (the
        IRLS weights wᵢ of the loss) and B = Σ wᵢ²(Jᵢᵀrᵢ)(Jᵢᵀrᵢ)ᵀ over samples, so position and
        orientation rows each count with their own scatter and down-weighted outliers do not
        inflate it; scaled by m/(m − P) for the degrees of freedom. rows: the samples (default all)."""
        fun, _, n = self.scaled_objective(kept, theta, rows)
        x = (theta[kept] - self.nominal[kept]) / self.scales[kept]
        r, J = fun(x)
        g = self.group
        _, drho = robust_rho((r[: g * n].reshape(n, g) ** 2).sum(axis=1), loss, scale)
        w = np.concatenate([np.repeat(drho, g), np.ones(r.size - g * n)])
        dof = g * n - len(kept)
        if dof <= 0:
            return None
        A = J.T @ (J * w[:, None])
        Ainv = np.linalg.pinv(A)
        if sigma is not None:
            return Ainv * sigma**2
        Jd = J[: g * n].reshape(n, g, -1)
        grad = np.einsum("ngk,ng->nk", Jd, r[: g * n].reshape(n, g)) * drho[:, None]
        B = grad.T @ grad
        if r.size > g * n:  # prior rows: pseudo-observations with the noise's variance
            Jp = J[g * n:]
            B += Jp.T @ Jp * self.noise**2
        return Ainv @ B @ Ainv * (g * n / dof)
