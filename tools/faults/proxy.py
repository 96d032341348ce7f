"""A TCP proxy for one zenoh link that drops, delays and cuts its traffic.

Kernel netem is not available here, so a robot whose link is to be degraded
connects to this proxy instead of the router. The proxy forwards each
direction as whole zenoh batches: on a stream link (TCP, TLS) zenoh prefixes
every batch with its length as 2 little-endian bytes, so the proxy reads
frame by frame and acts on frames, never on a cut half of one.

* ``delay`` + uniform ``jitter``: each frame is delivered at the time it
  arrived plus delay + U(-jitter, jitter), never before the frame ahead of
  it (TCP keeps order, so jitter shows as bunching, not reordering).
* ``loss``: each frame is dropped with that probability. This is loss as the
  application sees it (zenoh does not retransmit over TCP); it is harsher
  than packet loss under TCP, which only delays. The first HANDSHAKE_FRAMES
  frames of a connection are never dropped, so a link can always open.
* ``cut``: like a pulled cable. Nothing is delivered while it lasts; what was
  sent waits and arrives when the cut ends, if neither end has given up on
  the connection by then (zenoh does after its lease); new connections are
  accepted by the kernel but go nowhere until the cut ends.

The faults apply to both directions and can change at any time
(`set_faults`); they are counted in `stats`.
"""

from __future__ import annotations

import asyncio
import random
import socket
import threading
import time
from dataclasses import dataclass

# InitSyn/InitAck/OpenSyn/OpenAck and the first declarations.
HANDSHAKE_FRAMES = 8


@dataclass(frozen=True)
class LinkFaults:
    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    cut: bool = False

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss <= 1.0:
            raise ValueError(f"loss must be in [0, 1], got {self.loss}")
        if self.delay_s < 0 or self.jitter_s < 0 or self.jitter_s > self.delay_s:
            raise ValueError(f"need 0 <= jitter <= delay, got delay {self.delay_s}, jitter {self.jitter_s}")


class FaultProxy:
    """Listens on 127.0.0.1 (or `host`) and forwards every connection to `upstream`."""

    def __init__(self, upstream: tuple[str, int], host: str = "127.0.0.1", port: int = 0,
                 seed: int = 0) -> None:
        self.upstream = upstream
        self.host = host
        self.faults = LinkFaults()
        self.stats = {"frames": 0, "dropped": 0, "delayed": 0, "connections": 0}
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._uncut: asyncio.Event | None = None  # set while the link is not cut
        self._loop = asyncio.new_event_loop()
        self._server: asyncio.Server | None = None
        self._started = threading.Event()
        self._thread = threading.Thread(target=self._serve, args=(host, port), daemon=True,
                                        name="fault-proxy")
        self._thread.start()
        if not self._started.wait(10.0):
            raise RuntimeError("fault proxy did not start")
        assert self._server is not None  # _serve sets it before it sets _started
        self.port: int = self._server.sockets[0].getsockname()[1]

    @property
    def endpoint(self) -> str:
        return f"tcp/{self.host}:{self.port}"

    def set_faults(self, faults: LinkFaults) -> None:
        with self._lock:
            self.faults = faults
        self._loop.call_soon_threadsafe(self._apply_cut, faults.cut)

    def close(self) -> None:
        if self._loop.is_running():
            self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=5.0)

    def __enter__(self) -> FaultProxy:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the event loop thread --

    @property
    def _link_up(self) -> asyncio.Event:
        # Made by _serve on the loop thread before the loop runs any callback or coroutine.
        assert self._uncut is not None
        return self._uncut

    def _apply_cut(self, cut: bool) -> None:
        if cut:
            self._link_up.clear()
        else:
            self._link_up.set()

    def _serve(self, host: str, port: int) -> None:
        asyncio.set_event_loop(self._loop)
        self._uncut = asyncio.Event()
        self._uncut.set()
        self._server = self._loop.run_until_complete(
            asyncio.start_server(self._connection, host, port, reuse_address=True))
        self._started.set()
        try:
            self._loop.run_forever()
        finally:
            self._server.close()
            for task in asyncio.all_tasks(self._loop):
                task.cancel()
            self._loop.run_until_complete(asyncio.sleep(0))
            self._loop.close()

    async def _connection(self, down_reader: asyncio.StreamReader, down_writer: asyncio.StreamWriter) -> None:
        self.stats["connections"] += 1
        await self._link_up.wait()
        try:
            up_reader, up_writer = await asyncio.open_connection(*self.upstream)
        except OSError:
            down_writer.close()
            return
        for writer in (down_writer, up_writer):
            writer.get_extra_info("socket").setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        pumps = [asyncio.ensure_future(self._pump(down_reader, up_writer)),
                 asyncio.ensure_future(self._pump(up_reader, down_writer))]
        await asyncio.wait(pumps, return_when=asyncio.FIRST_COMPLETED)
        for task in pumps:
            task.cancel()
        for writer in (down_writer, up_writer):
            writer.close()

    async def _pump(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        """Read frames, decide each one's fate, and deliver in order at its due time."""
        queue: asyncio.Queue = asyncio.Queue()
        sender = asyncio.ensure_future(self._deliver(queue, writer))
        last_due, count = 0.0, 0
        try:
            while True:
                header = await reader.readexactly(2)
                frame = header + await reader.readexactly(int.from_bytes(header, "little"))
                count += 1
                with self._lock:
                    faults = self.faults
                    self.stats["frames"] += 1
                    drop = count > HANDSHAKE_FRAMES and self._rng.random() < faults.loss
                    jitter = self._rng.uniform(-faults.jitter_s, faults.jitter_s) if faults.jitter_s else 0.0
                    if drop:
                        self.stats["dropped"] += 1
                    elif faults.delay_s:
                        self.stats["delayed"] += 1
                if drop:
                    continue
                last_due = max(last_due, time.monotonic() + faults.delay_s + jitter)
                queue.put_nowait((last_due, frame))
        except (asyncio.IncompleteReadError, ConnectionError):
            await queue.put(None)
            await sender
        finally:
            sender.cancel()

    async def _deliver(self, queue: asyncio.Queue, writer: asyncio.StreamWriter) -> None:
        while True:
            item = await queue.get()
            if item is None:
                return
            due, frame = item
            wait = due - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
            await self._link_up.wait()
            writer.write(frame)
            await writer.drain()
