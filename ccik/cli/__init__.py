"""The `ccik` command line. Each subcommand lives in its own module `ccik/cli/<name>.py`
with `register(subparsers)`; the subcommand's handler returns the exit code. Every command
imports every subcommand's module to register it, so those modules import the packages their
handler uses (the controller, the comparison, the viewer, ...) inside the handler: `ccik fk`
does not load the controller.

Exit codes: 0 success; 1 an error (one line on stderr); 2 a usage error (argparse); 3 `ccik ik`
found no solution within the tolerances (it prints the closest point it found); 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import re
import sys
import warnings
from pathlib import Path

_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|nan)$", re.IGNORECASE)

SUBCOMMANDS = ("demo", "fk", "ik", "compare", "track", "codegen", "calibrate", "bench", "batch-ik", "workspace", "view")


class Parser(argparse.ArgumentParser):
    """No abbreviated options: `--order 4` must never be read as `--orders 4`."""

    def __init__(self, *args, **kwargs):
        from .common import HelpFormatter

        kwargs.setdefault("allow_abbrev", False)
        kwargs.setdefault("formatter_class", HelpFormatter)  # --help shows the defaults
        super().__init__(*args, **kwargs)
        # argparse takes "-1e-3" for an option (its matcher knows only -1 and -1.5); no ccik option
        # looks like a number, so every such word is a value.
        self._negative_number_matcher = _NEGATIVE_NUMBER


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    parser = Parser(prog="ccik", description="Kinematics and control of multisection continuum robots.",
                    epilog="Exit codes: 0 ok, 1 error, 2 usage error, 3 `ccik ik` found no solution.")
    parser.add_argument("--version", action="version", version=f"ccik {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name in SUBCOMMANDS:
        module = f"ccik.cli.{name.replace('-', '_')}"  # `batch-ik` lives in batch_ik.py
        if importlib.util.find_spec(module) is not None:
            importlib.import_module(module).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """The command line: the exit code. Ctrl-C at any time (while the subcommands' modules are
    imported too) prints one line, `ccik: interrupted`, and gives 130."""
    try:
        return _main(argv)
    except KeyboardInterrupt:
        print("ccik: interrupted", file=sys.stderr)
        return 130


def entry() -> None:
    """The console script (`ccik`, `python -m ccik`): main(), then exit. After Ctrl-C the process
    ends at once (os._exit), without waiting for worker threads still inside a C loop (the
    interpreter's shutdown would join them, and a second Ctrl-C there shows a traceback)."""
    try:
        code = main()
    except KeyboardInterrupt:  # pragma: no cover - between main's handler and here
        code = 130
    if code == 130:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # pragma: no cover
                pass
        os._exit(130)
    sys.exit(code)


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    from .common import one_line_warning

    try:
        with warnings.catch_warnings():
            warnings.showwarning = one_line_warning  # "ccik: warning: ...", not a source line
            return int(args.handler(args) or 0)
    except KeyboardInterrupt:
        print("ccik: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return _quiet_broken_pipe()
    except Exception as exc:  # one line, not a traceback; CCIK_DEBUG=1 shows it
        if os.environ.get("CCIK_DEBUG", "").strip().lower() not in ("", "0", "false", "no", "off"):
            raise
        kind = "error" if isinstance(exc, (ValueError, ArithmeticError, OSError, RuntimeError)) else type(exc).__name__
        message = " ".join(str(exc).split()) or type(exc).__name__
        print(f"ccik: {kind}: {_name_the_cache(exc) or message}", file=sys.stderr)
        return 1


def _quiet_broken_pipe() -> int:
    """The reader of our stdout went away (`ccik bench | head -1`): stop without a message. stdout
    is pointed at /dev/null so that the interpreter's final flush does not complain either."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # pragma: no cover - stdout without a file descriptor
        pass
    return 141  # 128 + SIGPIPE, what a shell reports for a command killed by the closed pipe


def _name_the_cache(exc: Exception) -> str | None:
    """An OSError inside $CCIK_CACHE_DIR: say that the folder comes from that variable."""
    base = os.environ.get("CCIK_CACHE_DIR")
    filename = getattr(exc, "filename", None)
    if not (isinstance(exc, OSError) and base and filename):
        return None
    try:
        inside = Path(os.path.abspath(filename)).is_relative_to(os.path.abspath(base))
    except (TypeError, ValueError):  # pragma: no cover
        return None
    if not inside:
        return None
    return (f"cannot use the compiled-kernel cache CCIK_CACHE_DIR={base}: {exc.strerror or exc} ({filename}); "
            "set CCIK_CACHE_DIR to a writable folder, or unset it for the default ~/.cache/ccik")


if __name__ == "__main__":  # pragma: no cover
    entry()
