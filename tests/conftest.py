import os
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))


@pytest.fixture(scope="session")
def octarm():
    import ccik

    return ccik.load_robot("octarm")


@pytest.fixture(scope="session")
def tdcr2():
    import ccik

    return ccik.load_robot("tdcr2")


def random_lengths(robot, n, rng, margin=0.0):
    """n random in-limit actuator-length vectors (n, n_actuators)."""
    b = robot.feasible_length_bounds
    lo, hi = b[:, 0] + margin, b[:, 1] - margin
    return lo + rng.random((n, robot.n_actuators)) * (hi - lo)


def arc_lengths(s, theta, beta, d, offset=0.0):
    """Actuator lengths of an exact arc (conventions.md): l_k = s − θ·d·cos(ψ_k − β)."""
    psi = offset + np.arange(3) * 2 * np.pi / 3
    return s - theta * d * np.cos(psi - beta)
