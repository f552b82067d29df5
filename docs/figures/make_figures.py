"""Regenerate the figures README.md quotes, and put them into README.md.

    python docs/figures/make_figures.py [SOURCE ...]     (`make docs-figures` runs every source)
    python docs/figures/make_figures.py --readme         only rewrite README.md from figures.json

Each SOURCE runs one command and stores its figures in docs/figures/figures.json as
{key: {"text": as quoted, "value": number, "command": the command that made it}}:
    compare    ccik compare --out docs/figures  (also writes compare.txt, report.md and the PNGs)
    circle     ccik track circle --json
    bench_fk   ccik bench fk --quick --json FILE  (timings: on an idle machine)
    test_time  reads docs/figures/test_time.txt (written by `make test-timed`)
Then every phrase of QUOTES in README.md gets the stored text in its {key} slots (each key once
per phrase); a phrase that is not found is an error (the README was edited: update QUOTES). tests/test_readme.py checks that the
README's figures equal figures.json's, with the same QUOTES.

To quote a new figure: add a key to a source (or a new source) and a phrase to QUOTES, then run
this script for that source.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
FIGURES = HERE / "figures.json"
TEST_TIME = HERE / "test_time.txt"
README = ROOT / "README.md"
TEST_TIME_PLACEHOLDER = "[to be measured on the final commit: make test-timed]"

# README phrases with {key} slots. Spaces match any whitespace (line breaks included).
QUOTES = [
    "run): Godage N = 9 {compare_ns_godage}, Allen {compare_ns_allen}, Jones {compare_ns_jones}, "
    "Walker–Frazelle {compare_ns_walker_frazelle}, and Godage's explicit",
    "{compare_ns_shape_matrix} ns, {compare_shape_matrix_vs_horner}× the Horner form ccik uses",
    "the instruction counts do not ({compare_ops_godage}, {compare_ops_allen}, {compare_ops_jones}, "
    "{compare_ops_walker_frazelle} and {compare_ops_shape_matrix}: Godage's and Allen's are within 5 %",
    "Pressure limits are active on {circle_pressure_limit_active_pct} % of the circle's steps",
    "virtual machine through `FunctionBuffer`, {bench_fk_no_compiler_slowdown}× slower per call than compiled C",
    "| {bench_fk_no_compiler_us} µs: {bench_fk_no_compiler_slowdown}× the compiled call |",
    "the first compilation of every kernel into an empty cache, on this 2-core VM: {test_time}. Neither",
]
_SLOT = re.compile(r"\{([a-z0-9_]+)\}")
_LINE_SLOTS = {"test_time"}


def phrase_regex(phrase: str) -> re.Pattern:
    """The phrase as a regex: literal text, any whitespace for a space, a named group per slot."""
    out, pos = [], 0
    for m in _SLOT.finditer(phrase):
        out.append(r"\s+".join(re.escape(w) for w in phrase[pos:m.start()].split(" ")))
        # a figure is one word (a test time one line): a slot never spans more of the README
        word = r"[^\n]+?" if m.group(1) in _LINE_SLOTS else r"[^\s|]+?"
        out.append(f"(?P<{m.group(1)}>{word})")
        pos = m.end()
    out.append(r"\s+".join(re.escape(w) for w in phrase[pos:].split(" ")))
    return re.compile("".join(out), re.S)


def _match(readme: str, phrase: str) -> re.Match:
    m = phrase_regex(phrase).search(readme)
    if m is None:
        raise KeyError(f"README.md no longer has the phrase {phrase!r} (update QUOTES in docs/figures/make_figures.py)")
    return m


def quoted(readme: str) -> dict[str, str]:
    """{key: text} of every slot of QUOTES in the README text; KeyError naming a missing phrase."""
    found = {}
    for phrase in QUOTES:
        found.update(_match(readme, phrase).groupdict())
    return found


def rewrite_readme(readme: str, figures: dict) -> str:
    """The README with every slot of QUOTES holding its figure's text (the README's own line
    breaks kept)."""
    for phrase in QUOTES:
        m = _match(readme, phrase)
        for key in sorted((k for k in m.groupdict() if k in figures), key=m.start, reverse=True):
            readme = readme[:m.start(key)] + figures[key]["text"] + readme[m.end(key):]
    return readme


# --- sources --------------------------------------------------------------------------------
def _cli(args: list[str]) -> str:
    from ccik.cli import main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(args)
    if rc != 0:
        raise SystemExit(f"`ccik {' '.join(args)}` exited with {rc}")
    return buf.getvalue()


def source_compare() -> dict:
    """`ccik compare --out docs/figures`: its text (compare.txt), report, figures, and cost figures."""
    import ccik.compare as comparison
    from ccik.compare import GODAGE_SHAPE_MATRIX

    captured = {}
    run = comparison.run_comparison

    def keep(*args, **kwargs):  # the CLI's own result, so that the text and the figures are one run
        captured["result"] = run(*args, **kwargs)
        return captured["result"]

    comparison.run_comparison = keep
    try:
        text = _cli(["compare", "--out", str(HERE), "--force"])
    finally:
        comparison.run_comparison = run
    _write(HERE / "compare.txt", text)
    cs = captured["result"].cost
    command = "ccik compare --out docs/figures"
    names = {"godage": "godage", "allen": "allen", "jones": "jones", "walker_frazelle": "walker_frazelle",
             "shape_matrix": GODAGE_SHAPE_MATRIX}
    out = {}
    for key, model in names.items():
        c = cs.models[model]
        out[f"compare_ns_{key}"] = _fig(round(c.fk_ns), f"{c.fk_ns:.0f}", command)
        out[f"compare_ops_{key}"] = _fig(int(c.fk_operations), str(int(c.fk_operations)), command)
    ratio = cs.models[GODAGE_SHAPE_MATRIX].fk_ns / cs.models["godage"].fk_ns
    out["compare_shape_matrix_vs_horner"] = _fig(ratio, f"{ratio:.1f}", command)  # as report.md
    return out


def source_circle() -> dict:
    command = "ccik track circle --json"
    with tempfile.TemporaryDirectory() as tmp:
        summary = json.loads(_cli(["track", "circle", "--json", "--out", tmp]))
    pct = 100 * summary["pressure_limit_active_fraction"]
    return {"circle_pressure_limit_active_pct": _fig(pct, f"{pct:.1f}", command)}


def source_bench_fk() -> dict:
    """Timings: run it on an idle machine (the load average is recorded with the figures)."""
    command = f"ccik bench fk --quick --json FILE (load average {os.getloadavg()[0]:.1f} at the start)"
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fk.json"
        _cli(["bench", "fk", "--quick", "--json", str(path)])
        data = json.loads(path.read_text())
    row = _find(data, "no_compiler_slowdown")
    slow = row["no_compiler_slowdown"]
    us = row["fk_jacobian_no_compiler"]["median"] * 1e6
    return {"bench_fk_no_compiler_slowdown": _fig(slow, f"{slow:.0f}", command),
            "bench_fk_no_compiler_us": _fig(us, f"{us:.1f}", command)}


def source_test_time() -> dict:
    """The first line of test_time.txt (`make test-timed`), or the placeholder."""
    text = TEST_TIME.read_text().splitlines()[0].strip() if TEST_TIME.exists() else TEST_TIME_PLACEHOLDER
    return {"test_time": _fig(None, text, "make test-timed (bash .ci/run in a fresh clone, timed)")}


SOURCES = {"compare": source_compare, "circle": source_circle, "bench_fk": source_bench_fk,
           "test_time": source_test_time}


def _find(data, key):
    """The first dict (depth first, the Allen row first) holding `key`."""
    if isinstance(data, dict):
        if key in data:
            return data
        for k in sorted(data, key=lambda k: k != "allen"):
            hit = _find(data[k], key)
            if hit is not None:
                return hit
    elif isinstance(data, list):
        for v in data:
            hit = _find(v, key)
            if hit is not None:
                return hit
    return None


def _fig(value, text: str, command: str) -> dict:
    return {"value": value, "text": text, "command": command}


def _write(path: Path, text: str):
    """A new file renamed into place (never written through a link)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)


def load_figures() -> dict:
    return json.loads(FIGURES.read_text()) if FIGURES.exists() else {}


def main(argv: list[str]) -> int:
    readme_only = "--readme" in argv
    names = [a for a in argv if a != "--readme"] or ([] if readme_only else list(SOURCES))
    unknown = [n for n in names if n not in SOURCES]
    if unknown:
        raise SystemExit(f"unknown source(s) {', '.join(unknown)}; choose from {', '.join(SOURCES)}")
    figures = load_figures()
    for name in names:
        print(f"[docs-figures] {name}", file=sys.stderr, flush=True)
        figures.update(SOURCES[name]())
        _write(FIGURES, json.dumps(figures, indent=1, sort_keys=True) + "\n")  # after each source
    _write(README, rewrite_readme(README.read_text(), figures))
    print(f"[docs-figures] wrote {FIGURES.relative_to(ROOT)} and the README's figures", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
