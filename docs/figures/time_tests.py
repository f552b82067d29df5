"""Time the test suite and record it in docs/figures/test_time.txt (README.md quotes its first line).

    python docs/figures/time_tests.py [COMMAND ...]     (default: make test; `make test-timed`)

Runs COMMAND, counts the tests from pytest's last line, and writes e.g.
    6 min 2 s wall for 812 tests (Intel Xeon, 2 cores)
then refreshes the README's figure (make_figures.py test_time). For the README's statement,
run it as the README says: in a fresh clone with an empty HOME, `python docs/figures/time_tests.py bash .ci/run`.
"""

from __future__ import annotations

import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def machine() -> str:
    name = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{name}, {os.cpu_count()} cores"


def main(argv: list[str]) -> int:
    command = argv or ["make", "test"]
    t0 = time.perf_counter()
    proc = subprocess.run(command, cwd=HERE.parent.parent, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    wall = time.perf_counter() - t0
    sys.stdout.write(proc.stdout)
    if proc.returncode != 0:
        print(f"time_tests: `{' '.join(command)}` failed (exit {proc.returncode}); test_time.txt not changed",
              file=sys.stderr)
        return proc.returncode
    counts = re.findall(r"(\d+) (passed|skipped)", proc.stdout)
    tests = sum(int(n) for n, _ in counts)
    minutes, seconds = divmod(round(wall), 60)
    line = f"{minutes} min {seconds} s wall for {tests} tests ({machine()})"
    tmp = HERE / ".test_time.txt.new"
    tmp.write_text(f"{line}\ncommand: {' '.join(command)}\ndate: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}\n")
    os.replace(tmp, HERE / "test_time.txt")
    print(f"time_tests: {line}", file=sys.stderr)
    return subprocess.run([sys.executable, str(HERE / "make_figures.py"), "test_time"]).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
