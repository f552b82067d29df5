"""report.md of a calibration (the output folder rule is ccik.outputs, used by `ccik calibrate`)."""

from __future__ import annotations


def report_markdown(result, figure: str | None, robot_file: str | None, command: str = "") -> str:
    mm = 1e3
    r = result
    lines = [
        f"# Calibration of {r.input_robot.name} ({r.model})" + ("" if r.ok else ": FAILED"),
        "",
        *([] if r.ok else [f"**FAILED: {r.message}.** No fitted robot file was written; the numbers below "
                           "are those of the failed fit, for diagnosis only.", ""]),
        f"Data: `{r.data_source}`, {r.n_samples} samples of {r.input_kind}"
        + (f" ({r.n_distinct} distinct commands)" if r.n_distinct and r.n_distinct != r.n_samples else "")
        + f". Loss: {r.loss}"
        + (f" (scale {r.loss_scale * mm:.3g} mm)" if r.loss != "linear" and r.loss_scale else "") + ".",
        (f"Command: `{command}`" if command else ""),
        "",
        f"**Status: {'ok' if r.ok else 'FAILED'}** ({r.status}: {r.message}); {r.iterations} iterations, "
        f"{r.fit_seconds:.3g} s.",
        "",
        "| tip error [mm] | RMS | max |",
        "|---|---|---|",
        f"| before (nominal robot, aligned frame) | {r.rms_before * mm:.3f} | {r.max_before * mm:.3f} |",
        f"| after (in sample) | {r.rms_after * mm:.3f} | {r.max_after * mm:.3f} |",
    ]
    if r.cv_folds:
        cv = r.cv_errors * mm
        lines.append(f"| held out ({r.cv_folds}-fold cross-validation) | {r.cv_rms * mm:.3f} | {cv.max():.3f} |")
    else:
        lines += ["", f"Cross-validation skipped{': ' + r.cv_note if r.cv_note else ''}."]
    if r.adequacy is not None:
        lines += ["", "## Can the model explain the data?", "",
                  *[f"- {line}" for line in r.adequacy.lines()], ""]
        lines += (["Evidence that it cannot:", "", *[f"- {e}" for e in r.adequacy.evidence], ""]
                  if r.adequacy.evidence else ["No test found a model error.", ""])
    if r.implausible:
        lines += ["Parameters that moved implausibly far from the robot file:", "",
                  *[f"- {m}" for m in r.implausible], ""]
    lines += ["", "## Identifiability", "", r.identifiability.message, "",
              *[f"Note: {n}." for n in r.notes], "",
              "## Parameters", "", "SI units; standard errors from the Jacobian and the residual variance.", "",
              r.parameter_table(), "## Measurement frame", "",
              "Base pose of the robot in the measurement frame:", "", "```"]
    lines += ["  ".join(f"{v: .6f}" for v in row) for row in r.base_pose]
    lines += ["```", "", f"Marker offset in the tip frame [m]: {', '.join(f'{v:.6f}' for v in r.marker_offset)}", ""]
    if robot_file:
        lines += [f"Fitted robot file: `{robot_file}` (loadable with `ccik.load_robot`).", ""]
    if figure:
        lines += [f"![calibration]({figure})", ""]
    return "\n".join(lines)
