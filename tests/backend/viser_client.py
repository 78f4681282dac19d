"""A browser stand-in for the 3D view's viser server: a WebSocket client that connects with viser's
protocol, reports a camera as viser's page does once it draws (viser counts a client as connected
from its first camera message), and reads (and drops) what the server sends."""

from __future__ import annotations

import asyncio
import threading
import time

import msgspec
import viser
from viser._messages import ViewerCameraMessage


class ViserClient:
    def __init__(self, port: int) -> None:
        self._url = f"ws://127.0.0.1:{port}/"
        self._stop = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)

    async def _run(self) -> None:
        from websockets.asyncio.client import connect

        protocol = f"viser-v{viser.__version__}"
        camera = ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.35, 1.25, 0.62), fov=1.0, near=0.01, far=100.0,
            image_height=480, image_width=640, look_at=(0.0, 0.0, 0.5), up_direction=(0.0, 0.0, 1.0),
        )  # fmt: skip
        async with connect(self._url, subprotocols=[protocol], max_size=None) as ws:  # type: ignore[list-item]
            await ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
            while not self._stop.is_set():
                try:
                    await asyncio.wait_for(ws.recv(), 0.1)
                except TimeoutError:
                    continue

    def __enter__(self) -> ViserClient:
        self._thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=3.0)


def wait_for_clients(server: viser.ViserServer, count: int = 1, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while len(server.get_clients()) < count:
        assert time.monotonic() < deadline, f"no viser client connected within {timeout_s} s"
        time.sleep(0.01)
