"""Computational cost of the models: the compiled FK kernel timed on random configurations.

Method (the machine may be shared, so single timings are noise): draw `n_configs` (≥ 1,000)
random in-limit configurations; in each of `rounds` rounds, time `fk_batch` over all of them (in
chunks of CHUNK, keeping the median chunk) for every model in turn, the order rotating from round
to round, so that every model sees the same background load. A model's cost is the median over
rounds of ns per configuration, with
the interquartile range as its spread. Models are ranked pairwise by the rounds themselves: A is
cheaper than B when A was faster in at least RANK_FRACTION of the rounds (a paired comparison,
insensitive to load that changes between rounds); otherwise they tie.

Machine-independent counts come with it: the number of instructions of the FK and of the FK +
Jacobian expression graphs (what the generated C executes, up to the compiler's optimisation).
Time from Python (one ctypes call per evaluation) is not reported: it measures call overhead.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..model import Model
from ..robot import Robot

RANK_FRACTION = 0.8  # fraction of rounds a model must win to rank as cheaper
CHUNK = 250  # configurations per timed fk_batch call


@dataclass
class ModelCost:
    """One model's cost. Times in ns per configuration inside one fk_batch call."""

    fk_ns: float  # median over rounds
    fk_ns_p25: float
    fk_ns_p75: float
    fk_ns_rounds: list[float]  # one value per round
    fk_operations: int  # instructions in the FK expression graph
    fk_jacobian_operations: int  # instructions in the FK + Jacobian expression graph

    @property
    def spread(self) -> float:
        """Interquartile range relative to the median."""
        return (self.fk_ns_p75 - self.fk_ns_p25) / self.fk_ns


@dataclass
class CostStudy:
    n_configs: int
    rounds: int
    models: dict[str, ModelCost] = field(default_factory=dict)
    beats: dict[str, dict[str, float]] = field(default_factory=dict)  # A → B → fraction of rounds A < B

    def ranking(self) -> list[list[str]]:
        """Models from cheapest to dearest, as groups of ties (see RANK_FRACTION)."""
        names = sorted(self.models, key=lambda m: self.models[m].fk_ns)
        groups: list[list[str]] = []
        for m in names:
            if groups and any(self.beats[a][m] < RANK_FRACTION for a in groups[-1]):
                groups[-1].append(m)
            else:
                groups.append([m])
        return groups


def random_configurations(robot: Robot, n: int, seed: int = 0) -> np.ndarray:
    """(n, n_actuators) lengths [m], uniform in the feasible length box; an inextensible
    section's lengths are shifted to keep l1 + l2 + l3 = 3·L0 and redrawn until within limits."""
    rng = np.random.default_rng(seed)
    bounds = robot.feasible_length_bounds
    Q = rng.uniform(bounds[:, 0], bounds[:, 1], size=(n, robot.n_actuators))
    for i, s in enumerate(robot.sections):
        if s.extensible:
            continue
        rows = slice(3 * i, 3 * i + 3)
        lo, hi = bounds[rows, 0], bounds[rows, 1]
        for k in range(n):
            for _ in range(1000):
                q = Q[k, rows] - Q[k, rows].mean() + s.rest_length
                if np.all(q >= lo) and np.all(q <= hi):
                    break
                Q[k, rows] = rng.uniform(lo, hi)
            else:
                raise ValueError(f"robot '{robot.name}': cannot draw lengths of inextensible section {i}")
            Q[k, rows] = q
    return Q


def cost_study(models: dict[str, Model], Q: np.ndarray, rounds: int = 21) -> CostStudy:
    """Time fk_batch over the configurations Q (N, n) [m] for every model, interleaved in rounds."""
    Q = np.ascontiguousarray(Q, dtype=float)
    if Q.ndim != 2 or Q.shape[0] < 1:
        raise ValueError("Q must be a non-empty (N, n) array of configurations")
    if rounds < 3:
        raise ValueError(f"rounds must be at least 3, got {rounds}")
    names = list(models)
    for m in models.values():
        m.fk_batch(Q)  # warm up, and fail here (not mid-timing) on a configuration a model refuses
    # Each round times every model on the whole set in chunks of CHUNK configurations and keeps the
    # median chunk: a chunk that the scheduler preempted (other processes on a shared machine)
    # then does not set the round's value, while the per-call overhead stays below ~5 ns per
    # configuration.
    chunks = [np.ascontiguousarray(Q[k : k + CHUNK]) for k in range(0, Q.shape[0], CHUNK)]
    times = {m: [] for m in names}
    for r in range(rounds):
        order = names[r % len(names):] + names[: r % len(names)]
        for m in order:
            per_chunk = []
            for chunk in chunks:
                t0 = time.perf_counter()
                models[m].fk_batch(chunk, allow_outside_limits=True)
                per_chunk.append((time.perf_counter() - t0) / chunk.shape[0] * 1e9)
            times[m].append(float(np.median(per_chunk)))
    study = CostStudy(n_configs=Q.shape[0], rounds=rounds)
    for m in names:
        t = np.array(times[m])
        sym = models[m].symbolic
        study.models[m] = ModelCost(
            fk_ns=float(np.median(t)), fk_ns_p25=float(np.percentile(t, 25)), fk_ns_p75=float(np.percentile(t, 75)),
            fk_ns_rounds=t.tolist(), fk_operations=int(sym.fk.n_instructions()),
            fk_jacobian_operations=int(sym.fk_jacobian.n_instructions()))
    for a in names:
        study.beats[a] = {b: float(np.mean(np.array(times[a]) < np.array(times[b]))) for b in names if b != a}
    return study
