"""Table III after calibrating each model, with every fold shown (`ccik compare --calibrate`).

Each model is calibrated (ccik.calibrate) and evaluated on measured configurations its fit did
not see: leave-one-out over the measured configurations (one fold per configuration), or one fit
to separate calibration data (one fold holding out every configuration). A fold whose fit failed
(ok=False) still predicts its held-out configurations; its error enters the "every fold" mean,
flagged, and the "ok folds" mean leaves it out. A fold whose calibration raised predicts
nothing. An "every fold" mean that includes a failed fold is marked '!' in the text; a model
whose every fold failed after fitting has no calibrated result (`all_failed`; `ccik compare`
exits 1); one whose every calibration was refused shows 'n/a' and is named as a failure. Each failed fold is listed with its status, its in-sample RMS and its held-out error,
and each mean says over how many folds it is taken. Lengths in m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..calibrate.table3 import LEAVE_ONE_OUT_PARAMETERS
from .accuracy import table3


@dataclass
class Fold:
    """One calibration: the configurations it held out and predicted, and how the fit went."""

    model: str
    held_out: list[str]  # configuration names evaluated by this fold
    ok: bool
    status: str  # the calibration's status, or "raised" when it gave no result
    message: str
    rms_after: float  # in-sample RMS tip error of the fit [m] (NaN if it raised)
    errors: list[float]  # held-out tip errors [m], one per held_out (NaN if no prediction)

    @property
    def predicted(self) -> bool:
        return all(math.isfinite(e) for e in self.errors)


@dataclass
class CalibratedComparison:
    """errors: model → (k,) held-out errors [m] on `configurations` (NaN where no prediction);
    table: Table III of every fold that predicted; table_ok: of the ok folds only; before: the
    uncalibrated table."""

    configurations: list[str]
    method: str
    folds: dict[str, list[Fold]]
    errors: dict[str, np.ndarray]
    table: dict[str, dict[str, float]]
    table_ok: dict[str, dict[str, float]]
    before: dict[str, dict[str, float]]
    labels: dict[str, str] = field(default_factory=dict)  # model → display name

    @property
    def failures(self) -> dict[str, str]:
        """model → one line naming each of its failed folds (models with none are absent)."""
        out = {}
        for m, folds in self.folds.items():
            bad = [f for f in folds if not f.ok]
            if bad:
                out[m] = "; ".join(f"{', '.join(f.held_out)} held out: {f.status}: {f.message}" for f in bad)
        return out

    def includes_failed(self, model: str) -> bool:
        """Whether `model`'s 'every fold' means include a failed fold's predictions."""
        return any(not f.ok and f.predicted for f in self.folds[model])

    @property
    def all_failed(self) -> list[str]:
        """The models none of whose folds calibrated ok, though some fitted and predicted: their
        'after' numbers are all of failed fits. A model whose every calibration was refused
        (raised, e.g. a Jacobian not finite at straight sections) predicts nothing ('n/a') and is
        named among the failures, not here."""
        return [m for m, folds in self.folds.items()
                if folds and not any(f.ok for f in folds) and any(f.predicted for f in folds)]

    def fold_counts(self, model: str) -> tuple[int, int, int]:
        """(folds, folds that predicted, ok folds) of `model`."""
        folds = self.folds[model]
        return len(folds), sum(f.predicted for f in folds), sum(f.ok for f in folds)

    def to_dict(self) -> dict:
        return {"configurations": self.configurations, "method": self.method, "errors_m": self.errors,
                "table_m": self.table, "table_ok_folds_m": self.table_ok, "before_m": self.before,
                "failures": self.failures, "all_folds_failed": self.all_failed,
                "after_includes_failed_folds": {m: self.includes_failed(m) for m in self.folds},
                "folds": {m: [vars(f) for f in folds] for m, folds in self.folds.items()}}

    def text(self, columns: list[str]) -> str:
        lines = [f"Table III after calibration ({self.method}), mean Euclidean error [cm]: before -> after "
                 "(every fold that predicted) [ok folds only]",
                 f"{'model':<26s}" + "".join(f"{c:>26s}" for c in columns)]
        cm = lambda x: "   n/a" if not math.isfinite(x) else f"{x * 100:6.2f}"  # noqa: E731
        marked = False
        for m, row in self.table.items():
            # '!': the 'after' mean includes predictions of failed fits (not a valid calibrated error)
            mark = "!" if self.includes_failed(m) else ""
            marked |= bool(mark)
            cells = "".join(f"{cm(self.before[m].get(c, np.nan)):>9s} -> "
                            f"{cm(row.get(c, np.nan)) + (mark if math.isfinite(row.get(c, np.nan)) else '')} "
                            f"[{cm(self.table_ok[m].get(c, np.nan))}]" for c in columns)
            lines.append(f"{self.labels.get(m, m):<26s}{cells}")
        if marked:
            lines.append("'!': this 'after' mean includes folds whose calibration FAILED (their predictions, for "
                         "diagnosis); '[ ]' is over the ok folds only")
        lines.append("Folds (a fold = one calibration; its held-out configurations are predicted by a fit that did "
                     "not see them):")
        for m, folds in self.folds.items():
            n, predicted, ok = self.fold_counts(m)
            head = f"  {self.labels.get(m, m)}: {ok} of {n} folds ok"
            if ok == 0:
                head += "; every fold FAILED: no calibrated result" + (
                    ", the 'after' numbers (marked '!') are of failed fits" if predicted else "")
            elif predicted < n:
                head += f"; 'after' is over the {predicted} folds that predicted" if predicted else \
                        "; no fold predicted: no 'after' mean"
            elif ok < n:
                head += f"; 'after' includes the {n - ok} failed fold{'s' if n - ok > 1 else ''}, '[ ]' leaves " \
                        f"{'them' if n - ok > 1 else 'it'} out"
            lines.append(head)
            raised: dict[str, list[str]] = {}  # folds that gave no result, grouped by their message
            for f in folds:
                if f.ok:
                    continue
                if f.status == "raised":
                    raised.setdefault(f.message, []).extend(f.held_out)
                    continue
                err = ", ".join("no prediction" if not math.isfinite(e) else f"{e * 100:.2f} cm" for e in f.errors)
                rms = "n/a" if not math.isfinite(f.rms_after) else f"{f.rms_after * 1e3:.3g} mm"
                lines.append(f"    FAILED fold, {', '.join(f.held_out)} held out: status {f.status}, in-sample RMS "
                             f"{rms}, held-out error {err}: {f.message}")
            for message, held in raised.items():
                lines.append(f"    FAILED fold{'s' if len(held) > 1 else ''}, {', '.join(held)} held out: the "
                             f"calibration raised, no prediction: {message}")
        return "\n".join(lines) + "\n"


def _fit(robot, data, name, opts, parameters, P_held, tips_held, held_names, **kwargs) -> Fold:
    from ..calibrate.fit import calibrate

    try:
        result = calibrate(robot, data, model=name, parameters=parameters, **kwargs, **opts)
    except (ValueError, ArithmeticError) as exc:
        return Fold(name, held_names, False, "raised", str(exc), math.nan, [math.nan] * len(held_names))
    errors = np.linalg.norm(result.predict(pressures=P_held) - tips_held, axis=1)
    return Fold(name, held_names, bool(result.ok), result.status, result.message, float(result.rms_after),
                [float(e) for e in errors])


def calibrated_comparison(comparison, data=None, parameters=None, progress=None) -> CalibratedComparison:
    """Table III of each model of `comparison` (a ComparisonResult with measured tips) after
    calibrating that model, fold by fold.

    data: calibration samples (ccik.calibrate.Measurements) in the frame of the measured tips
    (robot base frame): one fit per model, evaluated on every measured configuration. Without
    data: leave-one-out over the measured configurations with `parameters` (default
    base_position, rest_length, gain)."""
    from ..calibrate.measurements import Measurements

    say = progress or (lambda msg: None)
    measured = comparison.measured
    if measured is None:
        raise ValueError("--calibrate needs measured tips (--measured FILE or measured_tip in the configurations)")
    configs, robot = comparison.configs, comparison.robot_object
    rows = [configs.names.index(n) for n in measured.configurations]
    names = list(measured.configurations)
    P = np.array([configs.configurations[i].pressures for i in rows])
    tips = measured.measured_tips
    if data is None and len(rows) < 4:  # say so once, instead of a table of NaN
        raise ValueError(f"--calibrate: leave-one-out calibration needs at least 4 measured configurations, got "
                         f"{len(rows)}; measure more or give calibration data (--calibrate FILE)")
    chosen = parameters or (None if data is not None else LEAVE_ONE_OUT_PARAMETERS)
    if data is not None:
        method = f"fitted to {len(data)} samples of {data.source}, evaluated on the {len(rows)} measured configurations"
    else:
        method = f"leave-one-out over the {len(rows)} measured configurations, parameters {', '.join(chosen)}"
    folds, errors = {}, {}
    for name in measured.errors:
        if name not in comparison.model_options:
            continue
        opts = comparison.model_options[name]
        say(f"calibrating {name}")
        if data is not None:
            model_folds = [_fit(robot, data, name, opts, chosen, P, tips, names)]
        else:
            model_folds = []
            for k in range(len(rows)):
                train = [j for j in range(len(rows)) if j != k]
                sub = Measurements(pressures=P[train], tip_positions=tips[train], source="measured configurations")
                model_folds.append(_fit(robot, sub, name, opts, chosen, P[k:k + 1], tips[k:k + 1], [names[k]],
                                        base_pose=np.eye(4), cv_folds=0))
        folds[name] = model_folds
        by_name = {c: (e, f.ok) for f in model_folds for c, e in zip(f.held_out, f.errors)}
        errors[name] = np.array([by_name[c][0] for c in names])
    table, table_ok = {}, {}
    for name, e in errors.items():
        ok = np.array([any(f.ok for f in folds[name] if c in f.held_out) for c in names])
        have = np.isfinite(e)
        table[name] = _means(e, have, configs, rows)
        table_ok[name] = _means(e, have & ok, configs, rows)
    return CalibratedComparison(
        configurations=names, method=method, folds=folds, errors=errors, table=table, table_ok=table_ok,
        before={k: measured.table[k] for k in errors}, labels={k: comparison.label(k) for k in errors})


def _means(errors: np.ndarray, keep: np.ndarray, configs, rows) -> dict[str, float]:
    """Table III over the kept rows (a column with none kept is NaN)."""
    kept = [r for r, k in zip(rows, keep) if k]
    if not kept:
        return {c: math.nan for c in table3(np.zeros(len(rows)), configs, rows)}
    return table3(errors[keep], configs, kept)


__all__ = ["CalibratedComparison", "Fold", "calibrated_comparison", "LEAVE_ONE_OUT_PARAMETERS"]
