"""A TCP forwarder on loopback that can cut a zenoh link as a Wi-Fi dropout does: `cut()` stops moving
bytes both ways on the open connections (they stay open, nothing arrives, as when the radio link is gone and
TCP keeps retransmitting) and refuses new ones; `heal()` lets the held bytes through again.

Threads and sockets, no asyncio: one thread runs a selector over the listening socket and every pair of
sockets, so the process under test sees an ordinary TCP peer.
"""

from __future__ import annotations

import logging
import selectors
import socket
import threading

log = logging.getLogger(__name__)

CHUNK = 65536


class LinkProxy:
    def __init__(self, upstream: tuple[str, int], name: str = "link") -> None:
        """Forwards connections made to `endpoint` to `upstream` (host, port)."""
        self.upstream = upstream
        self.name = name
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._listener.setblocking(False)
        self.port = self._listener.getsockname()[1]
        self._sel = selectors.DefaultSelector()
        self._sel.register(self._listener, selectors.EVENT_READ)
        self._peer: dict[socket.socket, socket.socket] = {}
        self._cut = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.refused = 0
        self.forwarded_bytes = 0
        self._thread = threading.Thread(target=self._run, name=f"proxy-{name}", daemon=True)

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def start(self) -> LinkProxy:
        self._thread.start()
        return self

    def cut(self) -> None:
        with self._lock:
            self._cut.set()
            for sock in self._peer:
                self._sel.unregister(sock)
        log.info("sil event=link_cut name=%s connections=%d", self.name, len(self._peer) // 2)

    def heal(self) -> None:
        with self._lock:
            self._cut.clear()
            for sock in self._peer:
                self._sel.register(sock, selectors.EVENT_READ)
        log.info("sil event=link_healed name=%s", self.name)

    @property
    def is_cut(self) -> bool:
        return self._cut.is_set()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        with self._lock:
            for sock in list(self._peer):
                sock.close()
            self._peer.clear()
        self._listener.close()
        self._sel.close()

    def _accept(self) -> None:
        try:
            client, _ = self._listener.accept()
        except BlockingIOError:
            return
        if self._cut.is_set():
            client.close()  # no route to the other side
            self.refused += 1
            return
        try:
            server = socket.create_connection(self.upstream, timeout=1.0)
        except OSError:
            client.close()
            return
        for sock in (client, server):
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        with self._lock:
            self._peer[client], self._peer[server] = server, client
            if not self._cut.is_set():
                self._sel.register(client, selectors.EVENT_READ)
                self._sel.register(server, selectors.EVENT_READ)

    def _drop(self, sock: socket.socket) -> None:
        with self._lock:
            other = self._peer.pop(sock, None)
            pair = [sock] + ([other] if other is not None else [])
            if other is not None:
                self._peer.pop(other, None)
            for s in pair:
                if not self._cut.is_set():
                    try:
                        self._sel.unregister(s)
                    except (KeyError, ValueError):
                        pass
                s.close()

    def _forward(self, sock: socket.socket) -> None:
        try:
            data = sock.recv(CHUNK)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self._drop(sock)
            return
        other = self._peer.get(sock)
        if other is None:
            return
        try:
            other.setblocking(True)  # loopback: a full buffer drains in microseconds
            other.sendall(data)
            other.setblocking(False)
            self.forwarded_bytes += len(data)
        except OSError:
            self._drop(sock)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                events = self._sel.select(timeout=0.05)
            except (OSError, ValueError):
                continue
            for key, _ in events:
                sock = key.fileobj
                if sock is self._listener:
                    self._accept()
                elif sock in self._peer and not self._cut.is_set():
                    self._forward(sock)
