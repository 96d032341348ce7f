"""An on-path TCP relay for tests: it forwards bytes both ways, keeps a copy of
everything it saw, and can flip bytes going towards the router.

It knows nothing of zenoh or TLS: it is the attacker on the wire.
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable

# flip(chunk, seen_so_far_on_this_connection) -> the index of the byte to flip, or None
Flipper = Callable[[bytes, int], "int | None"]


def _shutdown(s: socket.socket) -> None:
    try:
        s.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass


class Relay:
    """Listens on 127.0.0.1:port and relays each connection to target_port."""

    def __init__(self, target_port: int, flip: Flipper | None = None) -> None:
        self.target_port, self.flip = target_port, flip
        self.captured = bytearray()
        self.connections = 0
        self.flipped = 0
        self._lock = threading.Lock()
        self._server = socket.create_server(("127.0.0.1", 0))
        self.port = self._server.getsockname()[1]
        self._sockets: list[socket.socket] = []
        self._pumps: list[threading.Thread] = []
        self._closed = False
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self._closed:
            try:
                client, _ = self._server.accept()
            except OSError:
                return
            try:
                upstream = socket.create_connection(("127.0.0.1", self.target_port))
            except OSError:
                client.close()
                continue
            pumps = [threading.Thread(target=self._pump, args=(client, upstream, True), daemon=True),
                     threading.Thread(target=self._pump, args=(upstream, client, False), daemon=True)]
            with self._lock:
                self.connections += 1
                self._sockets += [client, upstream]
                self._pumps += pumps
            for pump in pumps:
                pump.start()

    def _pump(self, source: socket.socket, sink: socket.socket, to_router: bool) -> None:
        seen = 0
        try:
            while True:
                chunk = source.recv(65536)
                if not chunk:
                    break
                with self._lock:
                    self.captured += chunk
                index = self.flip(chunk, seen) if to_router and self.flip else None
                seen += len(chunk)
                if index is not None:
                    altered = bytearray(chunk)
                    altered[index] ^= 0x01
                    chunk = bytes(altered)
                    with self._lock:
                        self.flipped += 1
                sink.sendall(chunk)
        except OSError:
            pass
        finally:
            for s in (source, sink):
                _shutdown(s)

    def close(self) -> None:
        """Shut every link, wait for the pumps, then free the sockets: a descriptor
        closed under a pump's recv could be reused by zenoh's next socket."""
        self._closed = True
        _shutdown(self._server)
        self._server.close()
        with self._lock:
            sockets, pumps = list(self._sockets), list(self._pumps)
        for s in sockets:
            _shutdown(s)
        for pump in pumps:
            pump.join(timeout=5.0)
        for s in sockets:
            s.close()

    def __enter__(self) -> Relay:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
