"""The seed's Table III after calibration: each model's errors on measured configurations that
its calibration did not see (`ccik compare --measured FILE --calibrate [DATA]`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .fit import calibrate
from .measurements import Measurements

# Few measured configurations (the seed has 11): a small set, base position included because
# hand measurements rarely share the model's origin exactly.
LEAVE_ONE_OUT_PARAMETERS = ("base_position", "rest_length", "gain")


@dataclass
class CalibratedTable3:
    """errors: model → (k,) held-out tip errors [m] after calibration, on `configurations`;
    table: model → Table III column → mean [m]; before: the uncalibrated table; method text."""

    configurations: list[str]
    errors: dict[str, np.ndarray]
    table: dict[str, dict[str, float]]
    before: dict[str, dict[str, float]]
    method: str
    failures: dict[str, str]

    def to_dict(self) -> dict:
        return {"configurations": self.configurations, "errors_m": self.errors, "table_m": self.table,
                "before_m": self.before, "method": self.method, "failures": self.failures}

    def text(self, columns: list[str]) -> str:
        lines = [f"Table III after calibration ({self.method}), mean Euclidean error [cm]: before -> after",
                 f"{'model':<26s}" + "".join(f"{c:>20s}" for c in columns)]
        for label, row in self.table.items():
            cells = "".join(f"{self.before[label].get(c, np.nan) * 100:9.2f} -> {row.get(c, np.nan) * 100:6.2f}"
                            for c in columns)
            lines.append(f"{label:<26s}{cells}")
        lines += [f"  {label}: {why}" for label, why in self.failures.items()]
        return "\n".join(lines) + "\n"


def calibrated_table3(comparison, data: Measurements | None = None, parameters=None, progress=None) -> CalibratedTable3:
    """Table III of each model of `comparison` (a ccik.compare ComparisonResult with measured
    tips) after calibrating that model.

    data: calibration samples in the frame of the measured tips (robot base frame); each model
    is fitted to them and evaluated on the measured configurations, none of which it saw.
    Without data: leave-one-out over the measured configurations (each predicted by a fit to
    the others) with `parameters` (default base_position, rest_length, gain).
    """
    from ..compare.accuracy import table3

    say = progress or (lambda msg: None)
    measured = comparison.measured
    if measured is None:
        raise ValueError("--calibrate needs measured tips (--measured FILE or measured_tip in the configurations)")
    configs, robot = comparison.configs, comparison.robot_object
    rows = [configs.names.index(n) for n in measured.configurations]
    P = np.array([configs.configurations[i].pressures for i in rows])
    tips = measured.measured_tips
    if data is None and len(rows) < 4:  # say so once, instead of a table of NaN
        raise ValueError(f"--calibrate: leave-one-out calibration needs at least 4 measured configurations, got "
                         f"{len(rows)}; measure more or give calibration data (--calibrate FILE)")
    errors, failures, method = {}, {}, ""
    for label in measured.errors:
        name = label if label in comparison.model_options else None
        if name is None:
            continue
        opts = comparison.model_options[name]
        say(f"calibrating {name}")
        try:
            errors[name], method = _held_out_errors(name, opts, robot, data, parameters, P, tips, rows, measured,
                                                    failures)
        except (ValueError, ArithmeticError) as exc:
            failures[name] = str(exc)
            errors[name] = np.full(len(rows), np.nan)
    return CalibratedTable3(
        configurations=list(measured.configurations), errors=errors,
        table={k: table3(v, configs, rows) for k, v in errors.items()},
        before={k: measured.table[k] for k in errors}, method=method, failures=failures,
    )


def _held_out_errors(name, opts, robot, data, parameters, P, tips, rows, measured, failures):
    """(held-out errors (k,) [m], method text) of model `name` after calibration."""
    if data is not None:
        result = calibrate(robot, data, model=name, parameters=parameters, **opts)
        if not result.ok:
            failures[name] = result.message
        method = f"fitted to {len(data)} samples of {data.source}, evaluated on the {len(rows)} measured configurations"
        return np.linalg.norm(result.predict(pressures=P) - tips, axis=1), method
    if len(rows) < 4:
        raise ValueError(f"leave-one-out calibration needs at least 4 measured configurations, got {len(rows)}")
    chosen = parameters or LEAVE_ONE_OUT_PARAMETERS
    errors = np.empty(len(rows))
    failed = []
    for k in range(len(rows)):
        train = [j for j in range(len(rows)) if j != k]
        sub = Measurements(pressures=P[train], tip_positions=tips[train], source="measured configurations")
        result = calibrate(robot, sub, model=name, parameters=chosen, base_pose=np.eye(4), cv_folds=0, **opts)
        if not result.ok:  # every failed fold is named (its error stays in the mean, flagged)
            failed.append(f"{measured.configurations[k]} left out: {result.message}")
        errors[k] = np.linalg.norm(result.predict(pressures=P[k:k + 1])[0] - tips[k])
    if failed:
        failures[name] = f"{len(failed)} of {len(rows)} leave-one-out fits failed: " + " | ".join(failed)
    method = f"leave-one-out over the {len(rows)} measured configurations, parameters {', '.join(chosen)}"
    return errors, method
