"""Drawing an ObstacleScene for TrackingResult.plot: backbone snapshots and obstacles in 3-D,
and the clearance over time against min_distance (matplotlib axes given by the caller)."""

from __future__ import annotations

import numpy as np


def _basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors orthogonal to `axis` and to each other."""
    a = axis / np.linalg.norm(axis)
    e1 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def _sphere(ax, c, r, mm, colour, n=18):
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2 + 1))
    ax.plot_surface((c[0] + r * np.cos(u) * np.sin(v)) * mm, (c[1] + r * np.sin(u) * np.sin(v)) * mm,
                    (c[2] + r * np.cos(v)) * mm, color=colour, alpha=0.3, linewidth=0, shade=True)


def scene_points(scene) -> np.ndarray:
    """(M, 3) [m] the corners of the spheres' and capsules' bounding boxes (every waypoint of a
    moving sphere), for the axes' extent; planes are unbounded and left out."""
    pts = [np.zeros((0, 3))]
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    for s in scene.spheres:
        for c in (s.centers if s.times is not None else [s.center]):
            pts.append(c + s.radius * corners)
    for cap in scene.capsules:
        pts += [cap.a + cap.radius * corners, cap.b + cap.radius * corners]
    return np.vstack(pts)


def draw_backbones(ax, backbones: np.ndarray, times: np.ndarray, mm: float) -> None:
    """Backbones (S, M, 3) [m] at `times` [s], light (first) to dark (last)."""
    shades = np.linspace(0.75, 0.15, len(backbones))
    for P, t, g in zip(backbones, times, shades):
        ax.plot(*(P.T * mm), color=(g, g, g), lw=1.6, label=f"backbone t = {t:g} s")


def draw_obstacles(ax, scene, t: float, centre: np.ndarray, half: float, mm: float) -> None:
    """The scene's obstacles at time t [s] (a moving sphere's centre path dotted); a plane as a
    square of side 2·half [mm] around the projection of `centre` [mm] onto it."""
    for j, (c, r) in enumerate(scene.spheres_at(t)):
        _sphere(ax, c, r, mm, "C3")
        ax.text(*(c * mm), f"{j}", color="C3", fontsize=8)
        if scene.spheres[j].times is not None:
            ax.plot(*(scene.spheres[j].centers.T * mm), "C3:", lw=1)
    off = len(scene.spheres)
    for j, cap in enumerate(scene.capsules):
        d = cap.b - cap.a
        e1, e2 = _basis(d)
        s, phi = np.meshgrid(np.linspace(0, 1, 2), np.linspace(0, 2 * np.pi, 18))
        X = cap.a[:, None, None] + d[:, None, None] * s + cap.radius * (
            e1[:, None, None] * np.cos(phi) + e2[:, None, None] * np.sin(phi))
        ax.plot_surface(*(X * mm), color="C1", alpha=0.3, linewidth=0)
        for end in (cap.a, cap.b):
            _sphere(ax, end, cap.radius, mm, "C1", 12)
        ax.text(*((cap.a + cap.b) / 2 * mm), f"{off + j}", color="C1", fontsize=8)
    off += len(scene.capsules)
    for j, pl in enumerate(scene.planes):
        e1, e2 = _basis(pl.normal)
        o = centre / mm - ((centre / mm - pl.point) @ pl.normal) * pl.normal
        a, b = np.meshgrid([-1.0, 1.0], [-1.0, 1.0])
        X = o[:, None, None] + (half / mm) * (e1[:, None, None] * a + e2[:, None, None] * b)
        ax.plot_surface(*(X * mm), color="C2", alpha=0.15, linewidth=0)
        ax.text(*(o * mm), f"{off + j} (plane)", color="C2", fontsize=8)


def plot_clearance(ax, result, mm: float) -> None:
    """Each obstacle's clearance and the smallest over time [mm] against min_distance; the steps
    where an obstacle's row was active marked along the bottom."""
    sc, C = result.obstacles, result.clearance
    tq = np.arange(C.shape[0]) * result.dt
    md = sc.min_distance * mm
    if C.shape[1]:
        for j, label in enumerate(sc.labels):
            ax.plot(tq, C[:, j] * mm, lw=0.9, alpha=0.8, label=label)
        worst = C.min(axis=1) * mm
        ax.plot(tq, worst, "k", lw=1.6, label="smallest")
        top = min(float(C.max()) * mm, max(4.0 * md, 2.0 * float(worst.max()), md + 1.0))
        lo = min(float(worst.min()), md) - 0.05 * max(top - min(float(worst.min()), md), 1e-3)
        ax.set_ylim(lo, top)
        limited = result.obstacle_limited.any(axis=1)
        if limited.any():
            ax.plot(result.t[limited], np.full(int(limited.sum()), lo), "|", color="C3", ms=6,
                    label="an obstacle row active")
    ax.axhline(md, color="r", ls="--", lw=1.0, label=f"min_distance {md:g} mm")
    ob = result.obstacle_summary()
    ax.set_title(f"clearance ({ob['sample_points_per_section']} backbone points per section): min "
                 f"{ob['min_clearance_m'] * mm:.4g} mm at t = {ob['min_clearance_t_s']:g} s; "
                 f"{ob['violating_states']} states below min_distance", fontsize=9)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance to the obstacle [mm]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
