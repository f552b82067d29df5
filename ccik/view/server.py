"""Starting and stopping the viser server: the optional dependency, the port, quiet output."""

from __future__ import annotations

import contextlib
import errno
import importlib
import importlib.util
import io
import os
import socket
import sys
import webbrowser

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080  # with port=None the first free port from here up is taken


class ViewError(RuntimeError):
    """The view cannot start (viser missing, the port in use): one line, for the user."""


def require_viser():
    """The viser module, or ViewError saying how to install it."""
    if importlib.util.find_spec("viser") is None:
        raise ViewError("the 3-D view needs viser: pip install 'ccik[view]'")
    return importlib.import_module("viser")


def port_in_use(host: str, port: int) -> bool:
    """True if `port` on `host` cannot be bound now (SO_REUSEADDR as the server itself sets, so a
    socket in TIME_WAIT does not count). ViewError if `host` is no address of this machine."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            if exc.errno in (errno.EADDRNOTAVAIL, errno.EAFNOSUPPORT):
                raise ViewError(f"host {host}: not an address of this machine ({exc.strerror}); "
                                "use 127.0.0.1, or 0.0.0.0 for every interface") from None
            return True
    return False


def _check_host(host: str) -> str:
    if not isinstance(host, str) or not host.strip():
        raise ValueError("host must be an address such as 127.0.0.1")
    try:
        socket.getaddrinfo(host, None)
    except socket.gaierror as exc:
        raise ViewError(f"host {host!r}: not an address of this machine ({exc.strerror})") from None
    return host


def start(host: str = DEFAULT_HOST, port: int | None = None, label: str = "ccik"):
    """A running viser.ViserServer on host:port. port=None: the first free port from
    DEFAULT_PORT up. An explicit port that is in use is a ViewError (viser itself would move
    silently to the next port)."""
    viser = require_viser()
    host = _check_host(host)
    if port is not None:
        if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
            raise ValueError(f"port must be a whole number in 1..65535, got {port!r}")
        if port_in_use(host, port):
            raise ViewError(f"port {port} on {host} is in use (another `ccik view`?); choose another with "
                            "--port, or leave --port out to take a free one")
    else:
        port_in_use(host, 0)  # only that the host is ours: viser would try 1000 ports and hang
    with quiet():
        server = viser.ViserServer(host=host, port=DEFAULT_PORT if port is None else port, label=label,
                                   verbose=False)
    if port is not None and server.get_port() != port:  # taken between our check and viser's bind
        stop(server)
        raise ViewError(f"port {port} on {host} is in use; choose another with --port")
    return server


def stop(server) -> None:
    with quiet():
        server.stop()


@contextlib.contextmanager
def quiet():
    """viser prints a banner at start and a line at stop: ccik prints its own one line."""
    with contextlib.redirect_stdout(io.StringIO()):
        yield


def url(server, host: str) -> str:
    shown = "localhost" if host in ("0.0.0.0", "::") else (f"[{host}]" if ":" in host else host)
    return f"http://{shown}:{server.get_port()}"


def can_open_browser() -> bool:
    """A graphical browser can be opened here: a display on Linux, always on macOS and Windows.
    Without one, webbrowser would start a text-mode browser in this terminal."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or os.environ.get("BROWSER"))


def open_browser(address: str) -> bool:
    if not can_open_browser():
        return False
    try:
        return bool(webbrowser.open(address))
    except Exception:  # a broken browser setup is not the view's failure
        return False
