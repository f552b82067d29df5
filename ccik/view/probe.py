"""Count what a view streams, as a browser tab receives it: `python -m ccik.view.probe URL`.

A websocket client speaks viser's protocol (subprotocol viser-v<version>; each frame: 8-byte
size, 8-byte compressed size, zstd-compressed msgpack {"messages": [...]}, then binary buffers),
announces itself with one camera message (viser counts a tab as connected from then on) and
counts the scene updates of the arm's backbone node per second. This is how the view's stream
rate is measured (tests/test_view.py).
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time

BACKBONE_NODE = "/ccik/arm/backbone"


def _camera_message():
    from viser import _messages

    m = _messages.ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(1.0, -1.0, 1.0), fov=1.3, near=0.01,
                                      far=100.0, image_height=600, image_width=800, look_at=(0.0, 0.0, 0.0),
                                      up_direction=(0.0, 0.0, 1.0))
    import msgspec

    return msgspec.msgpack.encode({"type": type(m).__name__, **m.as_serializable_dict()})


def _messages_of(frame: bytes) -> list:
    import msgspec
    import zstandard

    size = int.from_bytes(frame[:8], "little")
    csize = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + csize], max_output_size=size)
    return msgspec.msgpack.decode(inner).get("messages", [])


async def _count(ws_url: str, seconds: float, node: str, connect_timeout: float, start_after: float):
    import websockets
    import viser

    times = []
    async with websockets.connect(ws_url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
                                  open_timeout=connect_timeout, compression=None) as ws:
        await ws.send(_camera_message())
        deadline = time.monotonic() + connect_timeout + start_after  # for the first update
        t_start = t_end = None
        while True:
            now = time.monotonic()
            left = (t_end if t_end is not None else deadline) - now
            if left <= 0:
                break
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=left)
            except asyncio.TimeoutError:
                break
            except websockets.ConnectionClosed:  # the server stopped: the count so far stands
                break
            now = time.monotonic()
            if not isinstance(frame, bytes):
                continue
            if any(m.get("type") == "SceneNodeUpdateMessage" and m.get("name") == node for m in _messages_of(frame)):
                if t_start is None:  # the window opens at the first update (after start_after)
                    t_start = now + start_after
                    t_end = t_start + seconds
                if now >= t_start:
                    times.append(now)
    return times


async def _first_frame(ws_url: str, timeout: float, linger: float):
    import websockets
    import viser

    async with websockets.connect(ws_url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
                                  open_timeout=timeout, compression=None) as ws:
        await ws.send(_camera_message())
        messages = _messages_of(await asyncio.wait_for(ws.recv(), timeout=timeout))
        end = time.monotonic() + linger  # stay a moment: the server registers the tab on our camera
        while (left := end - time.monotonic()) > 0:
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=left)
            except (asyncio.TimeoutError, websockets.ConnectionClosed):
                break
            if isinstance(frame, bytes):
                messages += _messages_of(frame)
        return messages


def first_frame(url: str, timeout: float = 10.0, linger: float = 1.0) -> list:
    """Connect as a tab does, read the first frame (the scene so far) and what comes within
    `linger` [s], and close the tab. Returns the messages (dicts with "type" and, for scene
    nodes, "name")."""
    ws_url = url.replace("http://", "ws://").replace("https://", "wss://")
    return asyncio.run(_first_frame(ws_url, timeout, linger))


def count_updates(url: str, seconds: float = 3.0, node: str = BACKBONE_NODE, connect_timeout: float = 10.0,
                  start_after: float = 0.0) -> list:
    """The receive times [s, monotonic] of the updates of scene node `node` that a client of
    the view at `url` (http:// or ws://) gets during `seconds`, counted from `start_after` [s]
    after the first such update (which must come within connect_timeout + start_after)."""
    ws_url = url.replace("http://", "ws://").replace("https://", "wss://")
    return asyncio.run(_count(ws_url, seconds, node, connect_timeout, start_after))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m ccik.view.probe", description=__doc__.splitlines()[0])
    p.add_argument("url", help="the view's address, e.g. http://127.0.0.1:8080")
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--wait", type=float, default=0.0, help="seconds to skip after the first update")
    args = p.parse_args(argv)
    times = count_updates(args.url, args.seconds, start_after=args.wait)
    print(f"{len(times)} backbone updates in {args.seconds:g} s: {len(times) / args.seconds:.1f} per second")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
