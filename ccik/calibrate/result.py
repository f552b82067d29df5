"""`CalibrationResult`: the fitted robot and measurement frame, errors, parameters and reports."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..robot import Robot
from .adequacy import Adequacy
from .identifiability import Identifiability


@dataclass(frozen=True)
class ParameterEstimate:
    """One row of the parameter table, SI units. status: "fitted", "fixed: unidentifiable",
    "set from the data: l1 + l2 + l3 = 3·L0" (an inextensible section's L0 given length data) or
    "not selected"; standard_error is NaN unless fitted; change_percent relative to nominal."""

    name: str
    unit: str
    nominal: float
    fitted: float
    standard_error: float
    change_percent: float
    status: str


def _rms(residuals) -> float:
    return float(np.sqrt(np.mean(np.sum(np.asarray(residuals) ** 2, axis=1))))


@dataclass
class CalibrationResult:
    """robot: the fitted Robot (None if the fitted values do not make a valid robot); base_pose
    (4, 4): the robot's base in the measurement frame; marker_offset (3,) [m]: the marker in the
    tip frame. Residuals are predicted − measured tips (N, 3) [m] in the measurement frame; the
    "before" ones use the nominal robot with the initial frame (the rigid alignment of its tips)."""

    robot: Robot | None
    input_robot: Robot
    base_pose: np.ndarray
    marker_offset: np.ndarray
    model: str
    model_options: dict
    input_kind: str
    parameters: list[ParameterEstimate]
    theta: np.ndarray
    layout: object
    rotation_guess: np.ndarray
    functions: object
    residuals_before: np.ndarray
    residuals_after: np.ndarray
    cv_errors: np.ndarray | None
    cv_folds: int
    cv_note: str
    identifiability: Identifiability
    ok: bool
    status: str
    message: str
    iterations: int
    fit_seconds: float
    loss: str
    loss_scale: float | None
    measured: np.ndarray
    data_source: str
    n_samples: int
    notes: list[str] = field(default_factory=list)
    n_distinct: int = 0  # distinct commands (repeats of an identical command count once)
    adequacy: Adequacy | None = None  # can the model class explain the data (ccik.calibrate.adequacy)
    implausible: list[str] = field(default_factory=list)  # parameters moved implausibly far, named

    # --- errors [m] ---------------------------------------------------------------------
    @property
    def rms_before(self) -> float:
        return _rms(self.residuals_before)

    @property
    def rms_after(self) -> float:
        return _rms(self.residuals_after)

    @property
    def max_before(self) -> float:
        return float(np.linalg.norm(self.residuals_before, axis=1).max())

    @property
    def max_after(self) -> float:
        return float(np.linalg.norm(self.residuals_after, axis=1).max())

    @property
    def cv_rms(self) -> float:
        """k-fold cross-validated RMS tip error [m] (NaN when cross-validation was skipped)."""
        if self.cv_errors is None or not np.isfinite(self.cv_errors).any():
            return float("nan")
        return float(np.sqrt(np.nanmean(self.cv_errors**2)))  # a failed fold is named in cv_note

    @property
    def fitted_parameters(self) -> dict[str, float]:
        return {p.name: p.fitted for p in self.parameters if p.status == "fitted"}

    @property
    def standard_errors(self) -> dict[str, float]:
        return {p.name: p.standard_error for p in self.parameters if p.status == "fitted"}

    @property
    def marker_rotation(self) -> np.ndarray:
        """(3, 3) the marker body's orientation in the tip frame (identity unless fitted)."""
        from .measurement_model import rotation_matrix

        return rotation_matrix([self.theta[self.layout.index(f"marker_rotation[{a}]")] for a in "xyz"])

    # --- prediction ----------------------------------------------------------------------
    def predict(self, inputs=None, *, pressures=None, lengths=None, allow_outside_limits: bool = False) -> np.ndarray:
        """Marker positions (N, 3) [m] in the measurement frame for new inputs (N, n): pressures
        [Pa] or lengths [m], the kind the calibration data used. Inputs outside the robot's
        pressure or length limits raise ValueError unless allow_outside_limits=True."""
        given = {"inputs": inputs, "pressures": pressures, "lengths": lengths}
        given = {k: v for k, v in given.items() if v is not None}
        if len(given) != 1:
            raise ValueError(f"predict: give one array of {self.input_kind} (N, n)")
        (key, value), = given.items()
        if key not in ("inputs", self.input_kind):
            raise ValueError(f"predict: this calibration used {self.input_kind}, got {key}")
        U = np.array(value, dtype=float)
        if U.ndim == 1:
            U = U[None, :]
        n = self.input_robot.n_actuators
        if U.ndim != 2 or U.shape[1] != n:
            raise ValueError(f"predict: {self.input_kind} must have shape (N, {n}), got {U.shape}")
        if not np.isfinite(U).all():
            raise ValueError(f"predict: {self.input_kind} must be finite")
        if U.shape[0] == 0:
            return np.zeros((0, 3))
        if not allow_outside_limits:
            robot = self.input_robot  # the limits the measurements were checked against
            lim = robot.pressure_limits if self.input_kind == "pressures" else robot.length_limits
            out = np.argwhere((U < lim[:, 0] - 1e-12 * np.abs(lim[:, 0])) | (U > lim[:, 1] + 1e-12 * np.abs(lim[:, 1])))
            if out.size:
                r, c = out[0]
                raise ValueError(f"predict: {self.input_kind}[{r}, {c}] = {U[r, c]:g} is outside the robot's limits "
                                 f"[{lim[c, 0]:g}, {lim[c, 1]:g}] (SI); pass allow_outside_limits=True to extrapolate")
        return self.functions.positions(U, self.theta, self.rotation_guess)

    # --- reports -------------------------------------------------------------------------
    def summary(self) -> str:
        mm = 1e3
        lines = [
            f"calibration of {self.input_robot.name} ({self.model}) on {self.n_samples} samples"
            + (f" ({self.n_distinct} distinct commands)" if self.n_distinct and self.n_distinct != self.n_samples else "")
            + f" from {self.data_source}",
            f"  status: {'ok' if self.ok else 'FAILED'} ({self.status}: {self.message}), "
            f"{self.iterations} iterations, {self.fit_seconds:.3g} s, loss {self.loss}"
            + (f" (scale {self.loss_scale * mm:.3g} mm)" if self.loss != "linear" and self.loss_scale else ""),
            f"  RMS tip error before {self.rms_before * mm:.3f} mm (max {self.max_before * mm:.3f}), "
            f"after {self.rms_after * mm:.3f} mm (max {self.max_after * mm:.3f})",
            f"  {self.cv_folds}-fold cross-validated RMS {self.cv_rms * mm:.3f} mm" if self.cv_folds
            else f"  cross-validation skipped{': ' + self.cv_note if self.cv_note else ''}",
            f"  identifiability: {self.identifiability.message}",
        ]
        if self.adequacy is not None:
            lines.append("  adequacy: " + "; ".join(self.adequacy.lines()))
        if self.cv_note and self.cv_folds:
            lines.append(f"  note: {self.cv_note}")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines) + "\n"

    def parameter_table(self) -> str:
        """Markdown table: nominal, fitted, standard error, change [%]."""
        rows = ["| parameter | unit | nominal | fitted | std. error | change % | status |",
                "|---|---|---|---|---|---|---|"]
        for p in self.parameters:
            if p.status == "not selected":
                continue
            se = f"{p.standard_error:.3g}" if np.isfinite(p.standard_error) else "-"
            ch = f"{p.change_percent:+.2f}" if np.isfinite(p.change_percent) else "-"
            rows.append(f"| {p.name} | {p.unit} | {p.nominal:.6g} | {p.fitted:.6g} | {se} | {ch} | {p.status} |")
        if any(p.name.startswith("base_rotation") and p.status != "not selected" for p in self.parameters):
            rows.append("")
            rows.append("base_rotation is a rotation vector applied after the initial base-pose guess (its "
                        "nominal 0 is that guess), not the base's absolute rotation: the fitted base frame is "
                        "`base_pose`.")
        return "\n".join(rows) + "\n"

    def to_dict(self) -> dict:
        return {
            "ok": self.ok, "status": self.status, "message": self.message, "model": self.model,
            "model_options": self.model_options, "n_samples": self.n_samples, "input_kind": self.input_kind,
            "rms_before_m": self.rms_before, "rms_after_m": self.rms_after, "max_before_m": self.max_before,
            "max_after_m": self.max_after, "cv_rms_m": self.cv_rms, "cv_folds": self.cv_folds,
            "n_distinct": self.n_distinct,
            "adequacy": None if self.adequacy is None else self.adequacy.to_dict(),
            "implausible_parameters": list(self.implausible),
            "iterations": self.iterations, "fit_seconds": self.fit_seconds, "loss": self.loss,
            "loss_scale_m": self.loss_scale,
            "identifiability": {
                "rank": self.identifiability.rank, "n_selected": self.identifiability.n_selected,
                "condition_number": self.identifiability.condition_number,
                "unidentifiable": self.identifiability.unidentifiable,
                "confounded_with": self.identifiability.confounded_with,
                "message": self.identifiability.message,
            },
            "base_pose": self.base_pose.tolist(), "marker_offset_m": self.marker_offset.tolist(),
            "marker_rotation": self.marker_rotation.tolist(),
            "parameters": [p.__dict__ for p in self.parameters if p.status != "not selected"],
        }

    def save(self, path, overwrite: bool = False, allow_failed: bool = False) -> Path:
        """The fitted robot as a TOML robot file (the input file's units), loadable by
        ccik.load_robot, with a comment block on the data and the errors. `path` is a file name
        ending in .toml (a name without a suffix gets .toml); another suffix or an existing
        folder is a ValueError (give a file name inside it). Refuses to overwrite an existing
        file unless overwrite=True, and a failed fit (ok=False) unless allow_failed=True (the
        file then says FAILED in its comments), as `ccik calibrate` writes no robot for one."""
        from .robot_toml import write_robot_toml

        if self.robot is None:
            raise ValueError(f"no fitted robot to save: {self.message}")
        if not self.ok and not allow_failed:
            raise ValueError(f"the calibration failed ({self.status}: {self.message}); refusing to save its robot "
                             "(pass allow_failed=True to save it anyway, for diagnosis)")
        path = Path(path)
        if path.is_dir():
            raise ValueError(f"{path} is a folder; give the robot file's name, e.g. {path / 'robot_calibrated.toml'}")
        if path.suffix == "":
            path = path.with_suffix(".toml")
            if path.is_dir():
                raise ValueError(f"{path} is a folder; give the robot file's name")
        elif path.suffix.lower() != ".toml":
            raise ValueError(f"{path}: a robot file's name must end in .toml, got {path.suffix!r}")
        return write_robot_toml(self, path, overwrite=overwrite)

    def plot(self, path, overwrite: bool = False) -> Path:
        """Residuals before and after (per sample and histogram) and measured vs predicted tips
        in 3-D, as one PNG. Refuses to overwrite an existing file unless overwrite=True. Needs
        matplotlib (its global backend is not changed)."""
        from .figures import plot_calibration

        return plot_calibration(self, Path(path), overwrite=overwrite)
