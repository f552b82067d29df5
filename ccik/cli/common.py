"""Arguments and output helpers shared by the subcommands."""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import time

import numpy as np

from ..model import MODEL_NAMES
from ..units import PRESSURE_UNITS


class HelpFormatter(argparse.HelpFormatter):
    """--help shows each option's default: "(default: X)" appended unless the help text already
    says its default (or there is none to say: None, False, a suppressed one)."""

    @staticmethod
    def _says_default(action) -> bool:
        d = action.default
        return bool(action.option_strings) and not (d is None or d is False or d is argparse.SUPPRESS
                                                    or isinstance(action, (argparse._HelpAction,
                                                                           argparse._VersionAction)))

    def _format_action(self, action):
        if not action.help and self._says_default(action):  # an option without help text: its default
            action = copy.copy(action)
            action.help = "(default: %(default)s)"
        return super()._format_action(action)

    def _get_help_string(self, action):
        text = (action.help or "").strip()
        if "default" in text or not self._says_default(action):
            return text
        d = action.default
        shown = ",".join(map(str, d)) if isinstance(d, (list, tuple)) else str(d)
        return f"{text} (default: {shown.replace('%', '%%')})".lstrip()


def one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """warnings.showwarning of the command line: `ccik: warning: ...` on one line, without the
    source line and the category (installed by ccik.cli.main, not at import of the library)."""
    text = " ".join(str(message).split())
    text = text[len("ccik: "):] if text.startswith("ccik: ") else text
    text = text[len("warning: "):] if text.startswith("warning: ") else text
    print(f"ccik: warning: {text}", file=sys.stderr if file is None else file)


def add_robot_model_args(parser, model: bool = True, robot_default: str | None = "octarm",
                         robot_help: str | None = None, model_help: str | None = None, extra_models=()):
    """--robot, and with `model` also --model, --order (Godage) and --span (Walker–Frazelle):
    the arguments every command takes (README, command line)."""
    parser.add_argument("--robot", default=robot_default,
                        help=robot_help or f"bundled robot name or path to a robot TOML (default: {robot_default})")
    if model:
        parser.add_argument("--model", default="allen", choices=tuple(MODEL_NAMES) + tuple(extra_models),
                            help=model_help or "forward model (default: allen)")
        parser.add_argument("--order", type=positive_int("--order"), default=None, metavar="N",
                            help="Godage truncation order N (with --model godage)")
        parser.add_argument("--span", default=None, metavar="RAD|paper",
                            help="Walker-Frazelle span [rad] or 'paper' (with --model walker_frazelle)")


def whole_number(flag: str, minimum: int = 1):
    """argparse type: an integer ≥ minimum, with an error message naming the flag."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} needs a whole number, got {text!r}") from None
        if value < minimum:
            what = "a positive whole number" if minimum == 1 else f"a whole number >= {minimum}"
            raise argparse.ArgumentTypeError(f"{flag} needs {what}, got {value}")
        return value

    parse.__name__ = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"
    return parse


def positive_int(flag: str):
    """argparse type: an integer ≥ 1, with an error message naming the flag."""
    return whole_number(flag, 1)


def parse_span(text: str):
    """--span: a number of radians or 'paper'."""
    if text == "paper":
        return "paper"
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"--span needs a number of radians or 'paper', got {text!r}") from None


def model_options(args) -> dict:
    """make_model options from --order and --span (each refused with any other --model)."""
    opts = {}
    if getattr(args, "order", None) is not None:
        if args.model != "godage":
            raise ValueError("--order applies to --model godage only")
        opts["order"] = args.order
    if getattr(args, "span", None) is not None:
        if args.model != "walker_frazelle":
            raise ValueError("--span applies to --model walker_frazelle only")
        opts["span"] = parse_span(args.span)
    return opts


def check_out_folder(path: str, option: str = "--out") -> None:
    """Before any work: a folder option that names a link to nothing or a file is refused, one
    line naming the option."""
    import os
    from pathlib import Path

    p = Path(path)
    if p.is_symlink() and not p.exists():
        raise ValueError(f"{option} {p} is a symbolic link to nothing ({os.readlink(p)}); give a folder "
                         "(remove the link, or choose another name)")
    if p.exists() and not p.is_dir():
        raise ValueError(f"{option} {p} is a file, not a folder")


def robot_and_model(args):
    """(Robot, Model) from --robot, --model and the model options."""
    from ..model import make_model
    from ..robot_file import load_robot

    robot = load_robot(args.robot if args.robot is not None else "octarm")
    return robot, make_model(robot, args.model, **model_options(args))


def pressure_factor(robot) -> float:
    """SI factor of the robot file's declared pressure unit."""
    return PRESSURE_UNITS[robot.pressure_unit]


def format_pressures(values_pa, robot) -> str:
    """Pressures in the robot file's unit, fixed-point with the same decimals for all (a value
    that rounds to zero prints as 0, not as 1.38874e-05)."""
    f = pressure_factor(robot)
    v = np.asarray(values_pa, dtype=float) / f
    span = float(np.nanmax(np.abs(v))) if v.size else 0.0
    decimals = 3 if span >= 1 else 6
    return " ".join(f"{x:.{decimals}f}".replace("-0." + "0" * decimals, "0." + "0" * decimals) for x in v)


def to_jsonable(x):
    """Recursively convert numpy values to JSON; non-finite floats become null."""
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def dump_json(obj) -> str:
    return json.dumps(to_jsonable(obj), indent=2, allow_nan=False)


SCHEDULER_TIMEOUT_S = 10.0  # connecting to --scheduler and its first reply [s]


def parse_scheduler(address: str) -> tuple[str, int]:
    """(host, port) of a --scheduler address `tcp://host:port` (or `host:port`), or a ValueError."""
    text = address.strip()
    if not text:
        raise ValueError("--scheduler is empty: give a Dask scheduler address such as tcp://host:8786, or leave "
                         "--scheduler out to run on this machine")
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    if scheme != "tcp":
        raise ValueError(f"--scheduler {address}: only tcp:// scheduler addresses are supported, such as "
                         f"tcp://host:8786 (got {scheme}://)")
    host, colon, port = rest.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host  # [IPv6]:port
    if not colon or not host or "/" in rest or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(f"--scheduler {address}: expected tcp://HOST:PORT, such as tcp://host:8786")
    return host, int(port)


def _probe_scheduler(address: str, host: str, port: int, timeout: float) -> None:
    """A Dask scheduler greets a new connection at once with a small handshake frame (an 8-byte
    little-endian length, then the frames). Anything else (no answer, a web server's reply, a
    refused connection) is refused here, within `timeout`, before Dask reads it (a dashboard
    port never answers; an HTTP reply read as a frame length asks for exabytes)."""
    import socket

    deadline = time.monotonic() + timeout
    try:
        sock = socket.create_connection((host, port), timeout=timeout)
    except OSError as exc:
        raise ValueError(f"--scheduler {address}: cannot connect ({exc.strerror or exc})") from None
    head = b""
    try:
        while len(head) < 8:
            left = deadline - time.monotonic()
            if left <= 0:
                raise socket.timeout
            sock.settimeout(left)
            chunk = sock.recv(8 - len(head))
            if not chunk:
                break
            head += chunk
    except (socket.timeout, TimeoutError):
        raise ValueError(f"--scheduler {address}: no Dask scheduler answered within {timeout:g} s (a Dask "
                         "dashboard or another service on that port?)") from None
    except OSError as exc:
        raise ValueError(f"--scheduler {address}: the connection failed ({exc.strerror or exc})") from None
    finally:
        sock.close()
    size = int.from_bytes(head, "little") if len(head) == 8 else 0
    if not 0 < size <= 1 << 20:
        shown = head[:8].decode("latin-1").encode("unicode_escape").decode()
        raise ValueError(f"--scheduler {address}: this is not a Dask scheduler (it answered {shown!r}; the "
                         "scheduler port is usually 8786, the dashboard's 8787)")


def _identity(url: str, timeout: float) -> dict:
    """The server's identity (its "type": Scheduler, Worker, ...), asked within `timeout` [s]."""
    import asyncio

    from distributed.core import rpc

    async def ask():
        r = rpc(url, timeout=timeout)
        try:
            return await asyncio.wait_for(r.identity(), timeout)
        finally:
            await r.close_rpc()

    return asyncio.run(ask())


def dask_client(address: str | None):
    """A dask.distributed Client for --scheduler ADDRESS with at least one worker, or None
    without --scheduler. Every failure is a ValueError naming --scheduler and the address, in
    bounded time (SCHEDULER_TIMEOUT_S to connect, ccik.batch.engine.WORKER_WAIT_S for a worker)."""
    if address is None:
        return None
    if not isinstance(address, str):
        raise ValueError(f"--scheduler must be an address such as tcp://host:8786, got {address!r}")
    host, port = parse_scheduler(address)
    try:
        from distributed import Client
    except ImportError:
        raise ValueError("--scheduler needs dask.distributed: pip install 'ccik[distributed]'") from None
    from ..batch import engine

    _probe_scheduler(address, host, port, SCHEDULER_TIMEOUT_S)
    url = f"tcp://[{host}]:{port}" if ":" in host else f"tcp://{host}:{port}"
    try:  # a Dask worker speaks the same protocol: only a scheduler takes a client
        kind = _identity(url, SCHEDULER_TIMEOUT_S).get("type")
    except Exception as exc:
        raise ValueError(f"--scheduler {address}: no Dask scheduler answered ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split())[:200]})") from None
    if kind != "Scheduler":
        raise ValueError(f"--scheduler {address}: this is a Dask {kind or 'service'}, not the scheduler (its "
                         "address is printed by `dask scheduler`, usually port 8786)")
    try:
        client = Client(url, timeout=f"{SCHEDULER_TIMEOUT_S}s", set_as_default=False)
    except Exception as exc:  # OSError, TimeoutError, a malformed reply: all one line
        raise ValueError(f"--scheduler {address}: cannot connect ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split())[:200]})") from None
    try:
        engine.check_client(client)
    except BaseException as exc:
        client.close()
        if isinstance(exc, ValueError):
            raise ValueError(f"--scheduler {address}: {exc}") from None
        raise
    return client
