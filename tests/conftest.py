import os
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))


@pytest.fixture(scope="session")
def octarm():
    import ccik

    return ccik.load_robot("octarm")


@pytest.fixture(scope="module")
def allen(octarm):
    """The Allen model of the OctArm, one per test module (tests may change its state)."""
    import ccik

    return ccik.make_model(octarm, "allen")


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


def run_in_threads(fn, n_items: int, n_threads: int = 4) -> list:
    """[fn(0), ..., fn(n_items - 1)] computed by n_threads threads at once (item i on thread
    i mod n_threads); re-raises the first exception a thread met."""
    out, errors = [None] * n_items, []

    def run(idx):
        try:
            for i in idx:
                out[i] = fn(i)
        except Exception as exc:  # noqa: BLE001 - handed to the caller
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(range(k, n_items, n_threads),)) for k in range(n_threads)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    return out
