"""Benchmarks: `ccik bench NAME` runs `ccik.bench.NAME.run(args)`.

Each benchmark prints the machine, medians and percentiles, and ratios against a baseline that
is measured in the same run. Shared helpers live here.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from ..machine import machine_info

BENCHMARKS = ("fk", "ik", "control", "codegen", "calibrate", "batch", "qp", "embedded")
LABEL_WIDTH = 56


def print_machine(info: dict | None = None) -> None:
    info = info or machine_info()
    libs = ", ".join(f"{k} {v}" for k, v in info.items() if k not in ("cpu", "cores", "python", "platform") and v)
    print(f"machine: {info['cpu']}, {info['cores']} cores, Python {info['python']}; {libs}")


def per_call_times(fn: Callable[[], object], calls: int = 20000, batch: int = 100) -> np.ndarray:
    """Seconds per call, one sample per batch of `batch` calls (timer overhead amortised)."""
    for _ in range(min(batch, calls)):
        fn()  # warm up
    samples = []
    for _ in range(max(1, calls // batch)):
        t0 = time.perf_counter()
        for _ in range(batch):
            fn()
        samples.append((time.perf_counter() - t0) / batch)
    return np.array(samples)


def summary(seconds) -> dict:
    """median, p5, p95, p99 (same unit as the input) and the sample count."""
    s = np.asarray(seconds, dtype=float)
    return {
        "median": float(np.median(s)),
        "p5": float(np.percentile(s, 5)),
        "p95": float(np.percentile(s, 95)),
        "p99": float(np.percentile(s, 99)),
        "n": int(s.size),
    }


def format_row(label: str, stats: dict, scale: float = 1e6, unit: str = "us", baseline: dict | None = None) -> str:
    """One table row: median, p5, p95, p99 (scaled), and the ratio baseline/this."""
    ratio = ""
    if baseline is not None:
        ratio = f"  {baseline['median'] / stats['median']:8.1f}x"
    numbers = (f" {stats['median'] * scale:10.3f} {stats['p5'] * scale:10.3f} "
               f"{stats['p95'] * scale:10.3f} {stats['p99'] * scale:10.3f} {unit}{ratio}")
    if len(label) > LABEL_WIDTH:  # a long label gets its own line, so the columns stay aligned
        return label + "\n" + " " * LABEL_WIDTH + numbers
    return f"{label:<{LABEL_WIDTH}s}" + numbers


def header(unit: str = "us", with_ratio: bool = True) -> str:
    return (f"{'':<{LABEL_WIDTH}s} {'median':>10s} {'p5':>10s} {'p95':>10s} {'p99':>10s}"
            + ("      speed-up vs baseline" if with_ratio else ""))
