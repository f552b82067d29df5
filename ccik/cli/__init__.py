"""The `ccik` command line. Each subcommand lives in its own module `ccik/cli/<name>.py`
with `register(subparsers)`; the subcommand's handler returns the exit code."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys

SUBCOMMANDS = ("demo", "fk", "ik", "compare", "track", "codegen", "bench", "batch", "workspace")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ccik", description="Kinematics and control of multisection continuum robots."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        if importlib.util.find_spec(f"ccik.cli.{name}") is not None:
            importlib.import_module(f"ccik.cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    try:
        return int(args.handler(args) or 0)
    except KeyboardInterrupt:
        print("ccik: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # one line, not a traceback; CCIK_DEBUG=1 shows it
        if os.environ.get("CCIK_DEBUG"):
            raise
        kind = "error" if isinstance(exc, (ValueError, ArithmeticError, OSError, RuntimeError)) else type(exc).__name__
        message = " ".join(str(exc).split()) or type(exc).__name__
        print(f"ccik: {kind}: {message}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
