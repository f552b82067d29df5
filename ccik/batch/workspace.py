"""`ccik.batch.workspace`: the reachable tip workspace of a robot and its volume.

Samples lie within every limit: length limits intersected with the pressure limits, and each
inextensible section's sum l1 + l2 + l3 = 3·L0 (kept exact). method="explore" (the default)
spends 10 % of the samples uniformly and grows the rest from the samples in the least-visited
voxels (random steps and jumps to actuator limits); "sobol" and "uniform" sample the box only.

The volume estimator (`Workspace.volume`) is V = h³ · #{voxel centres the tip provably reaches},
on the lattice of voxels of edge h (`resolution`; default: total rest length / 10, 84 mm on
octarm, 8 mm on tdcr2). The candidates are the voxels that hold a sample and their 26
neighbours; each centre is solved by the batch IK (position only, tolerance CENTRE_TOL = 1e-6 m,
CENTRE_RESTARTS) seeded by a sample of the voxel it came from, and each reached centre's
neighbours become candidates seeded by its solution until none is reached (a flood fill bounded by
the reach sphere). A centre counts only if FK of its solution lies within CENTRE_TOL of it and the
solution is within every limit. This is the midpoint rule for the volume of the reachable set W:
it converges to |W| as h → 0 (error of the order of W's surface area times h), and at a fixed h it
depends on the samples only through the seeds, so it settles with few samples: on octarm at 84 mm,
2.92 m³ with 10⁴, 10⁵ and 10⁶ samples (changes below 0.2 %), while the count of voxels that
hold a sample (`sampled_volume`, reported beside it) still grows by 8 % from 10⁵ to 10⁶ samples
(the outer voxels that W only clips are hit ever more rarely). It misses a reachable centre only
where IK fails from every start, or a piece of W that no sample and no reached neighbour leads to;
it is a lower bound of the centre count, never counting an unreached centre. For a workspace
thinner than h (tendon arms with few sections) it is far below `sampled_volume`, which then counts
every voxel the thin set touches. `Workspace.convergence` is V with the first n/10, n/3 and all n
samples as seeds; `relative_change` is |V(n) − V(n/10)| / V(n).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..outputs import save_figure
from .evaluate import fk as batch_fk
from .ik import solve_ik as batch_solve_ik

METHODS = ("explore", "sobol", "uniform")
RESOLUTION_PER_LENGTH = 1 / 10  # default voxel edge: total rest length / 10
# Accepted resolutions h, with the reach ρ (the sum of each section's longest actuator, a bound on
# |tip|): h ≤ ρ/4 (coarser voxels than that hold the whole workspace in a few centres: no volume),
# and h ≥ ρ/2¹⁹ (a voxel index, its neighbours included, must fit the 21 bits per axis of a key).
MAX_RESOLUTION_PER_REACH = 1 / 4
MIN_RESOLUTION_PER_REACH = 2.0 ** -19
MAX_SAMPLES = 10_000_000  # ~130 bytes per sample (lengths, tip, axis, voxel): 1.3 GB on octarm
# explore: the share of global samples, the rounds of growth, the step [share of each actuator's
# range] and the chance that a child's actuator jumps to one of its limits.
EXPLORE_GLOBAL, EXPLORE_ROUNDS, EXPLORE_STEP, EXPLORE_SNAP = 0.1, 8, 0.2, 0.3


def _unit_samples(n: int, d: int, method: str, seed: int) -> np.ndarray:
    if method == "sobol":
        from scipy.stats import qmc

        m = max(0, math.ceil(math.log2(max(n, 1))))
        return qmc.Sobol(d, scramble=True, seed=seed).random_base2(m)[:n]
    return np.random.default_rng(seed).random((n, d))


def sample_actuator_space(robot, n_samples: int, *, seed: int = 0, method: str = "sobol") -> np.ndarray:
    """(n_samples, n) actuator lengths [m] within every limit of `robot`.

    Extensible sections: uniform in the feasible box. Inextensible sections: (l1, l2) uniform on
    the polygon of their sum plane (`sum_polygon`: l3 = 3·L0 − l1 − l2 within its limits too),
    sampled directly, so a narrow polygon (limits close to L0, a section pinned straight) costs
    nothing more; an empty one is a ValueError. method "sobol" (scrambled, scipy) or "uniform"
    (numpy.random.default_rng(seed)).
    """
    seed = check_seed(seed)
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if method == "sobol":
        try:
            import scipy.stats  # noqa: F401
        except ImportError:
            method = "uniform"
    n_samples = check_samples(n_samples)
    if not robot.standard_layout:
        return _sample_arcs(robot, n_samples, method, seed)
    b = robot.feasible_length_bounds
    lo, hi = b[:, 0], b[:, 1]
    n = robot.n_actuators
    polygons = {i: sum_polygon(robot, i) for i, s in enumerate(robot.sections) if not s.extensible}
    U = _unit_samples(n_samples, n, method, seed)
    Q = lo + U * (hi - lo)
    for i, triangles in polygons.items():
        Q[:, 3 * i:3 * i + 2] = _in_triangles(triangles, U[:, 3 * i], U[:, 3 * i + 1])
        Q[:, 3 * i + 2] = 3 * robot.sections[i].rest_length - Q[:, 3 * i] - Q[:, 3 * i + 1]
        # (rounding of the sum may step 1 ulp past a limit)
        Q[:, 3 * i:3 * i + 3] = np.clip(Q[:, 3 * i:3 * i + 3], lo[3 * i:3 * i + 3], hi[3 * i:3 * i + 3])
    return Q


MAX_REJECTION_ROUNDS = 64


def _sample_arcs(robot, n_samples: int, method: str, seed: int) -> np.ndarray:
    """Robots with m ≠ 3 actuators or routed tendons: lengths on the consistency rows, from arc
    parameters (s_i, θ_i cos β_i, θ_i sin β_i) uniform in a box that covers every in-limit arc
    (Robot.lengths_from_arcs), the samples outside the limits rejected (uniform on the feasible
    set); a ValueError when too few land inside."""
    b = robot.feasible_length_bounds
    X, C = robot.arc_parameters_map(), robot.consistency_rows()
    G = np.linalg.solve(np.vstack([X, C]), np.eye(robot.n_actuators))[:, :X.shape[0]]
    mid, half = b.mean(axis=1), 0.5 * (b[:, 1] - b[:, 0])
    # x = X·q over the box: centre X·mid, half-width |X|·half (a box holding every in-limit x)
    xc, xh = X @ mid, np.abs(X) @ half
    for i, s in enumerate(robot.sections):
        if not s.extensible:
            xc[3 * i], xh[3 * i] = s.rest_length, 0.0
    out, have = [], 0
    for r in range(MAX_REJECTION_ROUNDS):
        U = _unit_samples(max(4 * n_samples, 64), X.shape[0], method, seed + r)
        Q = (xc - xh + 2 * xh * U) @ G.T
        inside = np.all((Q >= b[:, 0]) & (Q <= b[:, 1]), axis=1)
        out.append(Q[inside])
        have += int(inside.sum())
        if have >= n_samples:
            return np.vstack(out)[:n_samples]
    raise ValueError(f"robot '{robot.name}': fewer than {n_samples} of the sampled arcs lie within the limits")


def sum_polygon(robot, i: int) -> np.ndarray:
    """The feasible (l1, l2) of inextensible section i, l3 = 3·L0 − l1 − l2 within its limits too,
    as a fan of triangles (T, 3, 2) [m] (a segment or a point gives degenerate triangles), or a
    ValueError when no lengths within the limits meet the sum."""
    b = robot.feasible_length_bounds[3 * i:3 * i + 3]
    total = 3 * robot.sections[i].rest_length
    (a1, b1), (a2, b2), (a3, b3) = b
    # the box [a1, b1] x [a2, b2] cut by total - b3 <= l1 + l2 <= total - a3 (Sutherland-Hodgman)
    poly = [(a1, a2), (b1, a2), (b1, b2), (a1, b2)]
    for sign, limit in ((1.0, total - a3), (-1.0, -(total - b3))):  # sign·(l1 + l2) <= limit
        cut = []
        for k in range(len(poly)):
            p, q = poly[k], poly[(k + 1) % len(poly)]
            fp, fq = sign * (p[0] + p[1]) - limit, sign * (q[0] + q[1]) - limit
            if fp <= 0:
                cut.append(p)
            if (fp < 0 < fq) or (fq < 0 < fp):
                t = fp / (fp - fq)
                cut.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
        poly = cut
        if not poly:
            raise ValueError(f"section {i + 1} (inextensible): no lengths within the limits {b.tolist()} m add up "
                             f"to 3·L0 = {total:g} m; the robot has no feasible configuration")
    P = np.array(poly, dtype=float)
    if len(P) < 3:
        P = np.concatenate([P, np.repeat(P[-1:], 3 - len(P), axis=0)])
    return np.stack([np.repeat(P[:1], len(P) - 2, axis=0), P[1:-1], P[2:]], axis=1)


def _in_triangles(triangles: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Points (N, 2) uniform on the union of `triangles` (T, 3, 2) from unit samples u, v (N,):
    u picks a triangle by area and is reused within it (keeps Sobol points well spread); a
    degenerate set (all areas zero: a segment or a point) is sampled along its triangles' edges."""
    A, B, C = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    area = 0.5 * np.abs((B[:, 0] - A[:, 0]) * (C[:, 1] - A[:, 1]) - (B[:, 1] - A[:, 1]) * (C[:, 0] - A[:, 0]))
    scale = max(float(np.abs(triangles).max()), 1e-300)
    if not area.sum() > 1e-24 * scale ** 2:  # a segment (or a point): uniform along its longest edge
        E = np.concatenate([np.stack([A, B], 1), np.stack([B, C], 1), np.stack([A, C], 1)])
        e = E[np.argmax(np.linalg.norm(E[:, 1] - E[:, 0], axis=1))]
        return e[0] + u[:, None] * (e[1] - e[0])
    cdf = np.cumsum(area) / area.sum()
    k = np.minimum(np.searchsorted(cdf, u, side="right"), len(area) - 1)
    lower = np.concatenate([[0.0], cdf[:-1]])[k]
    w = np.clip((u - lower) / np.maximum(cdf[k] - lower, 1e-300), 0.0, 1.0)
    flip = w + v > 1  # fold the unit square onto the triangle
    w, v = np.where(flip, 1 - w, w), np.where(flip, 1 - v, v)
    return A[k] + w[:, None] * (B[k] - A[k]) + v[:, None] * (C[k] - A[k])


def check_samples(n_samples) -> int:
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
        raise ValueError(f"n_samples must be a positive integer, got {n_samples!r}")
    if n_samples > MAX_SAMPLES:
        raise ValueError(f"n_samples must be at most {MAX_SAMPLES:.0e} (about 130 bytes each in memory), "
                         f"got {n_samples:.3g}")
    return int(n_samples)


def check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def reach(robot) -> float:
    """A bound on |tip| [m]: the sum of each section's longest actuator length (with m ≠ 3 or
    routed tendons: of each section's longest arc length s_i = (X·q)_i over the length box)."""
    b = robot.feasible_length_bounds
    if not robot.standard_layout:
        X = robot.arc_parameters_map()[0::3]
        mid, half = b.mean(axis=1), 0.5 * (b[:, 1] - b[:, 0])
        longest = X @ mid + np.abs(X) @ half
        return float(sum(s.rest_length if not s.extensible else longest[i] for i, s in enumerate(robot.sections)))
    return float(sum(b[robot.section_slice(i), 1].max() for i in range(robot.n_sections)))


def check_resolution(robot, resolution, name: str = "resolution") -> float:
    """`resolution` [m] as a float within [reach/2¹⁹, reach/4], or a ValueError naming `name`,
    the robot's reach and that range."""
    rho = reach(robot)
    lo, hi = MIN_RESOLUTION_PER_REACH * rho, MAX_RESOLUTION_PER_REACH * rho
    if isinstance(resolution, (bool, np.bool_)) or not isinstance(resolution, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a length [m], got {resolution!r}")
    h = float(resolution)
    if not (math.isfinite(h) and lo <= h <= hi):
        raise ValueError(f"{name} {resolution!r} m is outside {lo:.3g}..{hi:.3g} m for {robot.name} (reach "
                         f"{rho:.4g} m): coarser than reach/4 leaves no measurable volume, finer than reach/2^19 "
                         f"cannot be indexed (the voxel edge is in metres: 84 mm is 0.084)")
    return h


def voxel_volume(points: np.ndarray, resolution: float) -> tuple[float, int]:
    """(volume [m³], occupied voxel count) of points (N, 3) [m] on a grid of edge resolution [m]."""
    if len(points) == 0:
        return 0.0, 0
    count = int(np.unique(np.floor(points / resolution).astype(np.int64), axis=0).shape[0])
    return count * resolution ** 3, count


def _voxel_keys(points: np.ndarray, resolution: float) -> np.ndarray:
    return _keys(np.floor(points / resolution).astype(np.int64))


def explore_actuator_space(model, n_samples: int, resolution: float, *, seed: int = 0, workers=None, client=None,
                           chunk_size=None, progress=False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(actuator lengths (N, n) [m], tip positions (N, 3) [m], tip z axes (N, 3)): 10 % uniform
    samples, then rounds of children of the samples in rarely visited voxels (weight 1/count²),
    each a random step of EXPLORE_STEP of every actuator's range or, with chance EXPLORE_SNAP per
    actuator, a jump to a limit; clipped to the limits, inextensible sums kept exact (a child that
    would leave l3's limits keeps its parent's section)."""
    robot = model.robot
    rng = np.random.default_rng(seed)
    b = robot.feasible_length_bounds
    lo, hi = b[:, 0], b[:, 1]
    n = robot.n_actuators
    # Non-standard robots (m ≠ 3, routing): children moved back onto the equality rows instead
    inext = [i for i, s in enumerate(robot.sections) if not s.extensible] if robot.standard_layout else []
    rows = None if robot.standard_layout else robot.sum_constraints()
    n0 = max(1, min(n_samples, int(EXPLORE_GLOBAL * n_samples)))

    def tips(Q):
        T = batch_fk(model, Q, workers=workers, client=client, chunk_size=chunk_size)
        return np.ascontiguousarray(T[:, :3, 3]), np.ascontiguousarray(T[:, :3, 2])

    Q = np.empty((n_samples, n))
    P = np.empty((n_samples, 3))
    Z = np.empty((n_samples, 3))
    Q[:n0] = sample_actuator_space(robot, n0, seed=seed, method="uniform")
    P[:n0], Z[:n0] = tips(Q[:n0])
    counted = 0
    done = n0
    # Visits per voxel: a dense grid over the reach sphere when it is small, else sparse keys.
    reach_m = reach(robot)
    side = int(2 * math.ceil(reach_m / resolution) + 3)
    cell = np.empty(n_samples, dtype=np.int64)
    if side ** 3 <= 1 << 24:
        visits = np.zeros(side ** 3, dtype=np.int64)
        half = side // 2

        def counter(Pn):
            i = np.clip(np.floor(Pn / resolution).astype(np.int64) + half, 0, side - 1)
            lin = (i[:, 0] * side + i[:, 1]) * side + i[:, 2]
            cell[counted:counted + len(Pn)] = lin
            visits[:] += np.bincount(lin, minlength=side ** 3)
            return visits
    else:
        def counter(Pn):
            k = _voxel_keys(P[:counted + len(Pn)], resolution)
            _, inv, cnt = np.unique(k, return_inverse=True, return_counts=True)
            cell[:counted + len(Pn)] = inv
            return cnt
    for r in range(EXPLORE_ROUNDS):
        m = (n_samples - n0) // EXPLORE_ROUNDS if r < EXPLORE_ROUNDS - 1 else n_samples - done
        if m <= 0:
            continue
        cells = counter(P[counted:done])
        counted = done
        w = 1.0 / np.square(cells[cell[:done]].astype(float))
        parents = Q[:done][rng.choice(done, size=m, p=w / w.sum())]
        C = parents + EXPLORE_STEP * (hi - lo) * rng.standard_normal((m, n))
        u = rng.random((m, n))  # u < SNAP: jump to a limit, the lower one when u < SNAP / 2
        C = np.clip(C, lo, hi, out=C)
        C = np.where(u < EXPLORE_SNAP, np.where(u < EXPLORE_SNAP / 2, lo, hi), C)
        for i in inext:
            s = robot.sections[i]
            c = slice(3 * i, 3 * i + 3)
            C[:, 3 * i + 2] = 3 * s.rest_length - C[:, 3 * i] - C[:, 3 * i + 1]
            bad = (C[:, 3 * i + 2] < lo[3 * i + 2]) | (C[:, 3 * i + 2] > hi[3 * i + 2])
            C[bad, c] = parents[bad, c]
        if rows is not None:
            A, rhs = rows
            C -= (C @ A.T - rhs) @ np.linalg.pinv(A).T  # the nearest point on the rows
            bad = np.any((C < lo) | (C > hi), axis=1)
            C[bad] = parents[bad]
        Q[done:done + m] = C
        P[done:done + m], Z[done:done + m] = tips(C)
        done += m
        if progress is True:
            sys.stderr.write(f"\rworkspace: {done}/{n_samples} samples")
            sys.stderr.flush()
    if progress is True:
        sys.stderr.write("\n")
    return Q, P, Z


_KEY_OFFSET = 1 << 20
NEIGHBOURS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)])
CENTRE_TOL = 1e-6  # [m]: a voxel centre counts when IK reaches it this closely (checked by FK)
MAX_CENTRES = 400_000  # IK solves per volume; beyond this the resolution is refused as too fine
CENTRE_RESTARTS = 1  # IK restarts per voxel centre, beyond the seed from a sample (2 finds 0.2 % more on octarm)


def _keys(idx: np.ndarray) -> np.ndarray:
    """One int64 per voxel index (21 bits per axis). Indices beyond ±2²⁰ would alias another
    voxel: refused (check_resolution keeps them within ±(2¹⁹ + 2))."""
    if idx.size and np.abs(idx).max() >= _KEY_OFFSET:
        raise ValueError("voxel index beyond the key range: the resolution is too fine for this reach")
    i = idx + _KEY_OFFSET
    return (i[..., 0] << 42) | (i[..., 1] << 21) | i[..., 2]


def _unkeys(keys: np.ndarray) -> np.ndarray:
    mask = (1 << 21) - 1
    return np.stack([(keys >> 42) & mask, (keys >> 21) & mask, keys & mask], axis=-1) - _KEY_OFFSET


def reachable_centres(model, actuator_lengths: np.ndarray, points: np.ndarray, resolution: float, *,
                      workers=None, client=None, max_rounds: int = 1000) -> tuple[np.ndarray, np.ndarray, int]:
    """Voxel centres (M, 3) [m] that the tip provably reaches, with the actuator lengths (M, n) [m]
    that reach each one, and the number of centres tried.

    Candidates are the voxels holding a sample and their 26 neighbours; each is solved by IK
    (position only, tolerance CENTRE_TOL, CENTRE_RESTARTS restarts), seeded with the first sample in
    the voxel it came from. Each reached centre's neighbours become candidates,
    seeded with its solution, until no new centre is reached (a flood fill of the reachable
    centres, bounded by the reach sphere). A centre counts only if FK of the IK solution lies within
    CENTRE_TOL of it and the solution is within every limit: the count is a certified lower bound
    of the centres in the workspace; it misses a reachable centre only where IK fails from every
    start, or a piece of workspace no sample and no reached neighbour leads to."""

    robot = model.robot
    h = float(resolution)
    b = robot.feasible_length_bounds
    A, sums = robot.sum_constraints()
    reach = float(sum(b[robot.section_slice(i), 1].max() for i in range(robot.n_sections)))
    occ_keys, first = np.unique(_keys(np.floor(points / h).astype(np.int64)), return_index=True)
    occ_q = actuator_lengths[first]
    if 4 * len(occ_keys) > MAX_CENTRES:  # each sampled voxel brings itself and its rim: refuse before any IK
        raise ValueError(f"resolution {h:g} m is too fine: the samples alone hold {len(occ_keys)} voxels, and the "
                         f"volume would need more than {MAX_CENTRES} IK solves; pass a coarser resolution")

    def spread(src_keys, src_q):
        """Candidates: src voxels and their neighbours (keys, seeds), unique, inside the reach sphere."""
        I = _unkeys(src_keys)
        nk = np.concatenate([src_keys] + [_keys(I + o) for o in NEIGHBOURS])
        nq = np.concatenate([np.arange(len(src_keys))] * (len(NEIGHBOURS) + 1))
        u, at = np.unique(nk, return_index=True)
        centre = (_unkeys(u) + 0.5) * h
        inside = np.linalg.norm(centre, axis=1) <= reach + h
        return u[inside], src_q[nq[at[inside]]]

    tried = np.empty(0, dtype=np.int64)
    got_keys, got_q = [], []
    cand_keys, cand_q = spread(occ_keys, occ_q)
    for _ in range(max_rounds):
        new = ~np.isin(cand_keys, tried)
        cand_keys, cand_q = cand_keys[new], cand_q[new]
        if len(cand_keys) == 0:
            break
        if len(tried) + len(cand_keys) > MAX_CENTRES:
            raise ValueError(f"resolution {h:g} m is too fine: the volume would need more than {MAX_CENTRES} "
                             "IK solves (voxel centres); pass a coarser resolution")
        tried = np.union1d(tried, cand_keys)
        centres = (_unkeys(cand_keys) + 0.5) * h
        res = batch_solve_ik(model, centres, cand_q, workers=workers, client=client, progress=False,
                             restarts=CENTRE_RESTARTS, tol_position=CENTRE_TOL)
        q = res.q
        ok = np.asarray(res.success, dtype=bool) & np.all(np.isfinite(q), axis=1)
        if ok.any():
            tip = batch_fk(model, q[ok], workers=workers, client=client)[:, :3, 3]
            certified = np.linalg.norm(tip - centres[ok], axis=1) <= CENTRE_TOL * (1 + 1e-9)
            certified &= np.all((q[ok] >= b[:, 0] - 1e-12) & (q[ok] <= b[:, 1] + 1e-12), axis=1)
            if A.shape[0]:
                certified &= np.abs(q[ok] @ A.T - sums).max(axis=1) <= 1e-9
            ok[np.flatnonzero(ok)[~certified]] = False
        got_keys.append(cand_keys[ok])
        got_q.append(q[ok])
        if not ok.any():
            break
        cand_keys, cand_q = spread(cand_keys[ok], q[ok])
    keys_in = np.concatenate(got_keys) if got_keys else np.empty(0, dtype=np.int64)
    q_in = np.concatenate(got_q) if got_q else np.empty((0, robot.n_actuators))
    o = np.argsort(keys_in)
    return (_unkeys(keys_in[o]) + 0.5) * h, q_in[o], int(len(tried))


@dataclass
class Workspace:
    """Sampled reachable workspace. points: (N, 3) tip positions [m]; directions: (N, 3) tip z
    axes; actuator_lengths: (N, n) [m]; volume [m³]: resolution³ × the number of voxel centres
    (edge `resolution` [m]) the tip provably reaches (`centres`, (M, 3) [m]); voxels: that number;
    sampled_volume [m³]: resolution³ × the voxels holding a sample (sampled_voxels); convergence:
    list of (samples, volume [m³]) with the first n/10, n/3 and all n samples as seeds;
    sampled_convergence: the same for sampled_volume."""

    robot_name: str
    model_name: str
    actuator_lengths: np.ndarray
    points: np.ndarray
    directions: np.ndarray
    resolution: float
    volume: float
    voxels: int
    convergence: list = field(default_factory=list)
    method: str = "sobol"
    time_s: float = 0.0
    centres: np.ndarray | None = None
    sampled_volume: float = 0.0
    sampled_voxels: int = 0
    sampled_convergence: list = field(default_factory=list)
    centres_tried: int = 0

    @property
    def bounds(self) -> np.ndarray:
        """(3, 2) min and max of the tip positions [m]."""
        return np.stack([self.points.min(axis=0), self.points.max(axis=0)], axis=1)

    @property
    def relative_change(self) -> float | None:
        """|V(n) − V(n/10)| / V(n): the volume's change over the last tenfold of samples (seeds)."""
        if len(self.convergence) < 2 or not self.convergence[-1][1]:
            return None
        return abs(self.convergence[-1][1] - self.convergence[0][1]) / self.convergence[-1][1]

    def summary(self) -> dict:
        return {"robot": self.robot_name, "model": self.model_name, "samples": int(len(self.points)),
                "method": self.method, "resolution_m": self.resolution,
                "estimator": "voxel centres reached by IK (certified by FK), times resolution^3",
                "volume_m3": self.volume, "voxels": self.voxels, "centres_tried": self.centres_tried,
                "convergence": [{"samples": s, "volume_m3": v} for s, v in self.convergence],
                "relative_change_last_decade": self.relative_change,
                "sampled_volume_m3": self.sampled_volume, "sampled_voxels": self.sampled_voxels,
                "sampled_convergence": [{"samples": s, "volume_m3": v} for s, v in self.sampled_convergence],
                "bounds_m": self.bounds.tolist(), "time_s": self.time_s}

    def dexterity(self, resolution: float | None = None, bins: int = 8) -> tuple[np.ndarray, np.ndarray]:
        """Per occupied voxel, the fraction of the sphere of tip directions reached (0–1), from
        the sampled tip z axes binned on `bins` × 2·`bins` equal-area cells (cos θ × φ).
        Returns (voxel centres (M, 3) [m], fraction (M,))."""
        if resolution is None:
            h = self.resolution
        else:
            if isinstance(resolution, (bool, np.bool_)) or not isinstance(resolution, (int, float, np.integer,
                                                                                       np.floating)):
                raise ValueError(f"resolution must be a length [m], got {resolution!r}")
            h = float(resolution)
            extent = float(np.abs(self.points).max()) if len(self.points) else 0.0
            if not (math.isfinite(h) and h > 0 and extent / h < 2.0 ** 19):
                raise ValueError(f"resolution must be a positive length [m] above {extent * 2.0 ** -19:.3g} m "
                                 f"(tips up to {extent:.4g} m from the base), got {resolution!r}")
        if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)) or bins < 1:
            raise ValueError(f"bins must be a positive integer, got {bins!r}")
        keys = _keys(np.floor(self.points / h).astype(np.int64))
        z = self.directions
        ct = np.clip(((z[:, 2] + 1) / 2 * bins).astype(np.int64), 0, bins - 1)
        ph = np.clip(((np.arctan2(z[:, 1], z[:, 0]) + np.pi) / (2 * np.pi) * 2 * bins).astype(np.int64),
                     0, 2 * bins - 1)
        cell = ct * 2 * bins + ph
        pairs = np.unique(np.stack([keys, cell], axis=1), axis=0)
        vox, counts = np.unique(pairs[:, 0], return_counts=True)
        centres = (_unkeys(vox) + 0.5) * h
        return centres, counts / (2 * bins * bins)

    def plot(self, path, max_points: int = 8000, overwrite: bool = False) -> Path:
        """Figure with the point cloud (at most max_points of it) and three sections (xy, xz, yz
        through the centroid) of the reached voxel centres, written to `path` (png, pdf, svg).
        Refuses to replace an existing file unless overwrite=True (never a folder)."""
        path = Path(path)
        if path.is_dir():
            raise ValueError(f"{path} is a folder; give a file name for the figure")
        if (path.exists() or path.is_symlink()) and not overwrite:
            raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
        if not path.parent.is_dir():
            raise ValueError(f"{path}: the folder {path.parent} does not exist")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        P = self.points
        step = max(1, len(P) // max_points)
        fig = Figure(figsize=(11, 9))  # no pyplot: the user's backend (a notebook's) is left alone
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(2, 2, 1, projection="3d")
        ax.scatter(P[::step, 0], P[::step, 1], P[::step, 2], s=0.5, alpha=0.3)
        ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]")
        ax.set_title(f"{self.robot_name} / {self.model_name}: {len(P)} samples, "
                     f"{self.volume:.4g} m³ at {self.resolution * 1e3:.3g} mm")
        h = self.resolution
        centre = P.mean(axis=0)
        for k, (a, b, c, name) in enumerate(((0, 1, 2, "xy"), (0, 2, 1, "xz"), (1, 2, 0, "yz"))):
            axk = fig.add_subplot(2, 2, k + 2)
            # the reached voxel centres (the volume's voxels) in the layer nearest the centroid
            C = self.centres if self.centres is not None and len(self.centres) else P
            near = np.abs(C[:, c] - centre[c]) <= h / 2
            Q = C[near]
            if len(Q):
                ia = np.floor(Q[:, a] / h).astype(int)
                ib = np.floor(Q[:, b] / h).astype(int)
                grid = np.zeros((ib.max() - ib.min() + 1, ia.max() - ia.min() + 1))
                grid[ib - ib.min(), ia - ia.min()] = 1
                axk.imshow(grid, origin="lower", cmap="Blues", vmin=0, vmax=1.5, interpolation="nearest",
                           extent=(ia.min() * h, (ia.max() + 1) * h, ib.min() * h, (ib.max() + 1) * h))
            axes = "xyz"
            axk.set_xlabel(f"{axes[a]} [m]"), axk.set_ylabel(f"{axes[b]} [m]")
            axk.set_title(f"{name} section at {axes[c]} = {centre[c]:.3f} m (voxels of {h * 1e3:.3g} mm)")
            axk.set_aspect("equal")
        fig.tight_layout()
        return save_figure(fig, path, overwrite=overwrite, dpi=110)


def workspace(model, n_samples: int, *, seed: int = 0, method: str = "explore", resolution: float | None = None,
              workers: int | None = None, client=None, chunk_size: int | None = None,
              progress=False, convergence: bool = True) -> Workspace:
    """Sample n_samples actuator configurations within every limit, evaluate the tips (in chunks,
    on threads or a cluster), and measure the reachable volume: resolution³ × the voxel centres
    the tip provably reaches (`reachable_centres`), voxels of edge `resolution` [m] (default:
    total rest length / 10). With convergence=True the same volume is measured with the first
    n/10 and n/3 of the samples as seeds, so the convergence in the sample count is reported."""

    t0 = time.perf_counter()
    robot = model.robot
    if resolution is None:
        resolution = RESOLUTION_PER_LENGTH * float(sum(s.rest_length for s in robot.sections))
    resolution = check_resolution(robot, resolution)
    n_samples = check_samples(n_samples)
    seed = check_seed(seed)
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    resolution = float(resolution)

    if method == "explore":
        Q, points, directions = explore_actuator_space(model, n_samples, resolution, seed=seed, workers=workers,
                                                       client=client, chunk_size=chunk_size, progress=progress)
    else:
        Q = sample_actuator_space(robot, n_samples, seed=seed, method=method)
        T = batch_fk(model, Q, workers=workers, client=client, chunk_size=chunk_size, progress=progress)
        points, directions = np.ascontiguousarray(T[:, :3, 3]), np.ascontiguousarray(T[:, :3, 2])
    sizes = [n_samples]
    if convergence:
        sizes = sorted({m for m in (n_samples // 10, n_samples // 3) if 1 <= m < n_samples}) + [n_samples]
    conv, sconv = [], []
    for m in sizes:
        c, cq, tried = reachable_centres(model, Q[:m], points[:m], resolution, workers=workers, client=client)
        conv.append((m, len(c) * resolution ** 3))
        sconv.append((m, voxel_volume(points[:m], resolution)[0]))
    sampled_volume, sampled_voxels = voxel_volume(points, resolution)
    used = method
    if method == "sobol":
        try:
            import scipy.stats  # noqa: F401
        except ImportError:
            used = "uniform"
    return Workspace(robot.name, model.name, Q, points, directions, resolution, len(c) * resolution ** 3, len(c),
                     conv, used, time.perf_counter() - t0, c, sampled_volume, sampled_voxels, sconv, tried)
