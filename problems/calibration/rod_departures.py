"""Which of octarm_rod.csv's two departures from the rod model leaves its lack of fit.

    PYTHONPATH=. .venv/bin/python problems/calibration/rod_departures.py

The rod set's simulator (generate.py, rod_tips) has a curvature varying ±15 % along each
section and an EI growing with pressure; the rod model has neither. This script makes the same
commands (seed 2027, 10 of 80 repeated 3 times), tracker frame and 0.3 mm noise with one
departure at a time and calibrates the rod model on each (no cross-validation): if the
curvature's variation alone leaves a lack of fit, no pressure-dependent stiffness could make the
rod model adequate on the rod set.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import ccik
from ccik.calibrate import Measurements
from ccik.calibrate.fit import calibrate
from ccik.calibrate.measurement_model import rotation_matrix
from ccik.calibrate.synthetic import sample_pressures

sys.path.insert(0, str(Path(__file__).resolve().parent))
import generate as g  # noqa: E402


def main():
    robot = ccik.load_robot("octarm")
    P = sample_pressures(robot, 80, np.random.default_rng(2027))
    P = np.vstack([P, np.repeat(P[:10], 2, axis=0)])
    R = rotation_matrix(g.TRACKER_BASE_ROTATION)
    noise = np.random.default_rng(5).normal(0.0, 3e-4, size=(len(P), 3))
    for label, kw in (("curvature variation only (EI constant)", dict(stiffening=0.0)),
                      ("pressure-dependent EI only (uniform curvature)", dict(variation=0.0))):
        tips = g.rod_tips(robot, P, **kw) @ R.T + np.asarray(g.TRACKER_BASE_POSITION) + noise
        res = calibrate(robot, Measurements(pressures=P, tip_positions=tips), model="cosserat", cv_folds=0,
                        time_limit=600)
        a = res.adequacy
        print(f"{label}: {res.status}, RMS {res.rms_after * 1e3:.3f} mm, lack of fit F = {a.lack_of_fit_F:.3g} "
              f"(tail {a.lack_of_fit_p:.2g}) against {a.repeat_noise * 1e3:.3f} mm per coordinate from the repeats, "
              f"neighbour z = {a.neighbour_z:.2f}", flush=True)


if __name__ == "__main__":
    main()
