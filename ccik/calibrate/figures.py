"""The calibration figure: residuals before and after, per sample and as histograms, and the
measured against the predicted tips in 3-D."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_calibration(result, path: Path, overwrite: bool = False) -> Path:
    """Write the figure to `path` (.png added without a suffix); refuses an existing file unless
    overwrite=True. Uses a bare Figure with the Agg canvas: matplotlib's global state (pyplot,
    the backend) is left alone."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise RuntimeError("CalibrationResult.plot needs matplotlib: pip install matplotlib") from None
    path = Path(path)
    if path.suffix == "":
        path = path.with_suffix(".png")
    if (path.exists() or path.is_symlink()) and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
    mm = 1e3
    before = np.linalg.norm(result.residuals_before, axis=1) * mm
    after = np.linalg.norm(result.residuals_after, axis=1) * mm
    fig = Figure(figsize=(13, 4.2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 3, 1)
    k = np.arange(len(before))
    ax.semilogy(k, before, "o", ms=3, label=f"before (RMS {result.rms_before * mm:.3g} mm)")
    ax.semilogy(k, after, "o", ms=3, label=f"after (RMS {result.rms_after * mm:.3g} mm)")
    if result.cv_errors is not None:
        ax.semilogy(k, result.cv_errors * mm, "x", ms=3, label=f"held out, {result.cv_folds}-fold "
                                                              f"(RMS {result.cv_rms * mm:.3g} mm)")
    ax.set_xlabel("sample")
    ax.set_ylabel("tip error [mm]")
    ax.legend(fontsize=7)
    ax.set_title(f"{result.input_robot.name}, {result.model}: tip errors")
    ax = fig.add_subplot(1, 3, 2)
    hi = max(before.max(), after.max(), 1e-6)
    bins = np.geomspace(max(min(after.min(), before.min()), 1e-4 * hi), hi, 30)
    ax.hist(before, bins=bins, alpha=0.6, label="before")
    ax.hist(after, bins=bins, alpha=0.6, label="after")
    ax.set_xscale("log")
    ax.set_xlabel("tip error [mm]")
    ax.set_ylabel("samples")
    ax.legend(fontsize=7)
    ax.set_title("histogram")
    ax = fig.add_subplot(1, 3, 3, projection="3d")
    m = result.measured * mm
    p = (result.measured + result.residuals_after) * mm
    b = (result.measured + result.residuals_before) * mm
    ax.scatter(b[:, 0], b[:, 1], b[:, 2], s=6, alpha=0.4, label="predicted (nominal)")
    ax.scatter(m[:, 0], m[:, 1], m[:, 2], s=10, label="measured")
    ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=10, marker="x", label="predicted (fitted)")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.legend(fontsize=7)
    ax.set_title("measurement frame")
    fig.tight_layout()
    from ..outputs import save_figure

    return save_figure(fig, path, overwrite=overwrite, dpi=110)
